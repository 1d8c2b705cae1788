"""The twin's window on the truth: what only a simulation can know, behind one optional interface.

A real cell has no probe (``Cell.probe is None``). On the twin, ``devices.sim`` provides one; the
cycle's record, the run report, the tracer and the integrator's harness read the truth through it and
never through the simulation's own types, so production code cannot come to depend on the twin.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol


@dataclass(frozen=True)
class TruthStats:
    """Safety and quality counts only the twin can observe."""

    double_screws: int = 0
    motion_commands_during_stop: int = 0
    screws_started_during_stop: int = 0


@dataclass(frozen=True)
class TruthEvent:
    """Something that happened in the simulated world (a stop, a fault, a double screw)."""

    t: float
    kind: str
    device: str = ""
    message: str = ""
    data: dict[str, Any] = field(default_factory=dict)


class TruthProbe(Protocol):
    """Ground truth of a simulated cycle, for records, reports, tracing and tests."""

    def misalignment_mm(self, hole: int) -> float | None:
        """True tip-to-hole distance at the last contact with ``hole`` (None: never touched)."""
        ...

    def stats(self) -> TruthStats:
        """Counts of what must never happen (double screws, motion or screwing during a stop)."""
        ...

    def events(self) -> Sequence[TruthEvent]:
        """The world's event log, oldest first."""
        ...
