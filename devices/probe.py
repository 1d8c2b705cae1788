"""The twin's window on the truth: what only a simulation can know, behind one optional interface.

A real cell has no probe (``Cell.probe is None``). On the twin, ``devices.sim`` provides one; the
cycle's record, the run report, the tracer and the integrator's harness read the truth through it and
never through the simulation's own types, so production code cannot come to depend on the twin.
Everything a probe hands out is a snapshot (frozen, or a fresh container): reading the truth can
never change it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class TruthStats:
    """Safety and quality counts only the twin can observe."""

    double_screws: int = 0
    motion_commands_during_stop: int = 0
    screws_started_during_stop: int = 0
    tightenings: int = 0  # rundowns the controller ran (OK, NOK and aborted alike)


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

    def misalignment_mm(self, hole: str) -> float | None:
        """True tip-to-hole distance at the last contact with ``hole`` (None: never touched)."""
        ...

    def allowance_mm(self, hole: str) -> float | None:
        """The largest misalignment at which a screw still engages ``hole`` in the simulated
        physics (None: no such hole), so a check can tell "reported OK" from "really within"."""
        ...

    def screwed_holes(self) -> frozenset[str]:
        """The holes that really hold a screw now (pre-screwed ones included)."""
        ...

    def prescrewed_holes(self) -> frozenset[str]:
        """The holes that already held a screw before the cycle began (a scenario's setting)."""
        ...

    def stats(self) -> TruthStats:
        """Counts of what must never happen (double screws, motion or screwing during a stop)."""
        ...

    def events(self) -> Sequence[TruthEvent]:
        """The world's event log, oldest first."""
        ...

    def operator_acknowledged(self, since: float) -> bool:
        """Did the simulated operator (a scenario's ``operator_ack`` events) acknowledge at a time in
        [since, now]? The twin's stand-in for an acknowledge button, asked when the cell's
        workstation has none of its own (a simulated world beside a real or emulated station)."""
        ...

    def poses(self) -> Mapping[str, np.ndarray]:
        """True 4x4 poses in the map frame, by frame name (``"P"``: the part), for drawing the truth
        beside what the robot believes."""
        ...
