"""Typed, ranged reading of the workstation link's settings (``station.yaml`` and ``station_tcp``).

Both ends read values a person typed into YAML, where ``token: 0123`` is an integer and
``port: 70000`` is a number like any other. A value of the wrong type or outside its range
is refused when the file is loaded, naming the key, so a server never starts with a setting
that fails every request and a client never retries a port no socket can have.
"""

from __future__ import annotations

import math
from typing import Any

from screwdrive.devices.station.protocol import StationConfigError


def _bad(where: str, key: str, value: Any, why: str) -> StationConfigError:
    return StationConfigError(f"{where}: `{key}: {value!r}` {why}")


def token_text(where: str, key: str, value: Any) -> str:
    """A shared secret: a non-empty string of encodable text (YAML reads ``token: 0123`` as a number,
    and a number would be compared as the text the other end typed, never matching)."""
    if not isinstance(value, str):
        raise _bad(where, key, value, f"must be a string, not {type(value).__name__} "
                                      '(quote it in the YAML: token: "…")')
    if not value:
        raise _bad(where, key, value, "must not be empty")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise _bad(where, key, value, "is not valid text (it contains a lone surrogate)") from None
    return value


def text(where: str, key: str, value: Any, choices: tuple[str, ...] = ()) -> str:
    """A non-empty string, one of ``choices`` when given."""
    if not isinstance(value, str) or not value:
        raise _bad(where, key, value, "must be a non-empty string")
    if choices and value not in choices:
        raise _bad(where, key, value, f"must be one of {', '.join(choices)}")
    return value


def integer(where: str, key: str, value: Any, lo: int, hi: int) -> int:
    """An integer in ``lo..hi``; a string of digits is read as one (``port: "5701"`` always worked),
    a bool or a fractional number is refused rather than truncated."""
    digits = isinstance(value, str) and value.strip().lstrip("+-").isdigit()
    if digits or (isinstance(value, float) and value.is_integer()):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise _bad(where, key, value, "cannot be read as int")
    if not lo <= value <= hi:
        raise _bad(where, key, value, f"is out of range ({lo}-{hi})")
    return value


def seconds(where: str, key: str, value: Any) -> float:
    """A duration: a finite number of seconds greater than zero (``inf`` would wait for ever,
    ``0`` would make every socket non-blocking)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _bad(where, key, value, "must be a number of seconds")
    if not math.isfinite(value) or value <= 0:
        raise _bad(where, key, value, "must be a finite number of seconds greater than 0")
    return float(value)


def flag(where: str, key: str, value: Any) -> bool:
    """A YAML boolean (``true``/``false``); the string ``"false"`` would otherwise read as true."""
    if not isinstance(value, bool):
        raise _bad(where, key, value, "must be true or false")
    return value


def optional_text(where: str, key: str, value: Any) -> str | None:
    return None if value is None else text(where, key, value)


def mapping(where: str, key: str, value: Any) -> dict:
    """A mapping whose values are mappings too (``cameras: {c1: {...}}``)."""
    if not isinstance(value, dict):
        raise _bad(where, key, value, "cannot be read as dict")
    for name, sub in value.items():
        if not isinstance(name, str) or not isinstance(sub, dict):
            raise _bad(where, f"{key}.{name}", sub, "must be a mapping of settings")
    return value


def pin(where: str, key: str, value: Any) -> int | str | None:
    """A GPIO pin as gpiozero takes it: a BCM number or a name like ``GPIO17``."""
    if value is None or (isinstance(value, str) and value):
        return value
    return integer(where, key, value, 0, 1023)
