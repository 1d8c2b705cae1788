"""The twin's :class:`~screwdrive.devices.probe.TruthProbe`: the truth of one :class:`SimWorld`.

Production code (the cell, behaviours, the report) sees only the protocol. Twin-only code (the
studies, the crash-state store, device tests) may reach the whole world through ``SimProbe.world``
or :func:`twin_world`, which say so by their names.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from screwdrive.devices.probe import TruthEvent, TruthStats
from screwdrive.devices.sim.world import SimWorld


class SimProbe:
    """Reads the truth of ``world`` for whoever holds the cell; never changes it."""

    def __init__(self, world: SimWorld) -> None:
        self.world = world

    def misalignment_mm(self, hole: str) -> float | None:
        return self.world.last_misalignment_mm(hole)

    def allowance_mm(self, hole: str) -> float | None:
        for h in self.world.part.holes:
            if h.id == hole:
                return h.max_misalignment_mm
        return None

    def screwed_holes(self) -> frozenset[str]:
        return frozenset(self.world.screwed)

    def prescrewed_holes(self) -> frozenset[str]:
        return frozenset(self.world.scenario.screwed_holes)

    def stats(self) -> TruthStats:
        s = self.world.stats
        return TruthStats(double_screws=s.double_screws, motion_commands_during_stop=s.motion_commands_during_stop,
                          screws_started_during_stop=s.screws_started_during_stop, tightenings=s.tightenings)

    def events(self) -> Sequence[TruthEvent]:
        return tuple(self.world.events)

    def operator_acknowledged(self, since: float) -> bool:
        now = self.world.clock.now()
        return any(since <= t <= now for t in self.world.ack_times())

    def poses(self) -> Mapping[str, np.ndarray]:
        return {"P": self.world.T_map_P()}


def twin_world(holder: Any) -> SimWorld | None:
    """The :class:`SimWorld` behind a cell, a harness result or a probe; None when it is not the twin.

    For twin-only code that needs more than the probe offers (placement, faults, the random streams)."""
    probe = getattr(holder, "probe", holder)
    return probe.world if isinstance(probe, SimProbe) else None


def require_twin_world(holder: Any, what: str = "this") -> SimWorld:
    """:func:`twin_world`, or a ValueError saying that ``what`` needs the digital twin."""
    world = twin_world(holder)
    if world is None:
        raise ValueError(f"{what} needs the digital twin (a cell with simulated devices)")
    return world
