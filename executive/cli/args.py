"""Argument helpers every command shares: ``--set`` overrides, checked numeric flags and the usage error."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from typing import Any

from screwdrive.spec.errors import UserError


class UsageError(UserError):
    """A command-line argument that cannot be used."""


def _number(text: str, kind: type[float] | type[int]) -> float:
    """``text`` as a number written in ASCII: Python would also read other scripts' digits
    (``'١٢'`` is 12), which a person checking a command line cannot be expected to read."""
    try:
        if not text.isascii():
            raise ValueError(text)
        return kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"expected {what} (ASCII digits), got {text!r}") from None


def positive_float(text: str) -> float:
    """argparse ``type=`` for a time or a rate: a finite number > 0. ``nan`` would pass every
    comparison and so disable a limit, ``inf`` would freeze the virtual clock, 0 would silently
    mean the default."""
    value = _number(text, float)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse ``type=`` for a count (cycles, jobs, repeats): an integer >= 1."""
    value = int(_number(text, int))
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


#: The fastest tick: a tree polls its devices, it does not servo them (UR's own RTDE loop is 500 Hz).
#: Faster virtual rates only stretch a run: at 1e9 Hz a 70 s cycle is 7e10 ticks.
MAX_TICK_HZ = 1000.0


def tick_rate(text: str) -> float:
    """argparse ``type=`` for a tick rate in Hz: finite, > 0 and at most :data:`MAX_TICK_HZ`."""
    value = positive_float(text)
    if value > MAX_TICK_HZ:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_TICK_HZ:g} Hz, got {text!r}")
    return value


def non_negative_float(text: str) -> float:
    """argparse ``type=`` for a finite number >= 0 (a wait where 0 means "no limit")."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """argparse ``type=`` for any finite number (NaN and inf are refused)."""
    value = _number(text, float)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


#: The largest seed: what the journal's SQLite INTEGER holds (and numpy's generators accept).
MAX_SEED = 2**63 - 1


def seed(text: str) -> int:
    """argparse ``type=`` for a seed: an integer 0..2**63-1 (a negative or larger seed cannot be
    journaled or drawn from)."""
    value = int(_number(text, int))
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must lie in 0..{MAX_SEED}, got {text!r}")
    return value


def add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a top-level tree parameter (repeatable); VALUE is read as YAML")


def overrides(pairs: Sequence[str] | None) -> dict[str, Any]:
    """``--set NAME=VALUE`` pairs as a dict; a malformed pair is a :class:`UsageError`."""
    from screwdrive.executive.tree.loader import parse_override

    out: dict[str, Any] = {}
    for text in pairs or ():
        try:
            name, value = parse_override(text)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        out[name] = value
    return out
