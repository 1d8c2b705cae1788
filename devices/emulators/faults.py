"""Fault switches: the emulators' dataclasses of injectable faults, set by name.

Names come from tests, ``screwdrive emulate`` flags and the MiR emulator's ``POST
/_emulator/faults``, so an unknown one is the user's typo and is said as such, with the names
that exist, instead of being set as a new attribute nobody reads.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any

from screwdrive.spec.errors import UserError


class UnknownFaultError(UserError, ValueError):
    """A fault switch the emulator does not have. A ``ValueError`` too, so the MiR emulator's
    HTTP endpoint still answers it with 400."""


def set_fault_switches(faults: Any, changes: Mapping[str, object], emulator: str) -> None:
    """Set the named fields of the ``faults`` dataclass, each cast to its current value's type
    (JSON and flags give ``"3"`` or ``1`` where an ``int`` or ``bool`` is meant). All names are
    checked before any is set, so a typo leaves the switches as they were."""
    known = [f.name for f in fields(faults)]
    unknown = [k for k in changes if k not in known]
    if unknown:
        raise UnknownFaultError(f"unknown {emulator} emulator fault {unknown[0]!r} (known: {', '.join(known)})")
    for k, v in changes.items():
        setattr(faults, k, type(getattr(faults, k))(v))
