"""Shared helpers for the device tests: a sim cell on a virtual clock, run-to-completion."""

from __future__ import annotations

import numpy as np

from screwdrive.devices.cell import load_cell
from screwdrive.devices.clock import VirtualClock
from screwdrive.devices.sim.scenario import Scenario, loads_scenario
from screwdrive.perception.geometry import compose, invert, make_pose


def run(clock: VirtualClock, job, step: float = 0.1, limit: float = 600.0):
    """Advance virtual time until the job leaves 'running'; return its final state."""
    t_end = clock.now() + limit
    while job.poll().status == "running":
        if clock.now() > t_end:
            raise AssertionError(f"job still running after {limit} s: {job.poll()}")
        clock.advance(step)
    return job.poll()


def make_cell(seed: int = 1, scenario: Scenario | str | None = None):
    clock = VirtualClock()
    if isinstance(scenario, str):
        scenario = loads_scenario(scenario)
    return load_cell(None, clock, seed=seed, scenario=scenario), clock


def arrive(cell, clock) -> None:
    assert run(clock, cell.base.navigate("ws1")).status == "succeeded"
    assert run(clock, cell.base.dock("ws1")).status == "succeeded"


def flange_over_hole(cell, hole_id: str, offset_mm=(0.0, 0.0, 0.0), true_tool: bool = True) -> np.ndarray:
    """T_B_F putting the (true or nominal) TCP on a hole of the TRUE part, offset in the hole frame."""
    w = cell.probe.world
    hole = w.part.hole(hole_id)
    T_P_H = make_pose(np.diag([1.0, -1.0, -1.0]), hole.position_m + np.array(offset_mm) / 1000.0)
    T_B_TCP = compose(w.T_B_P(cell.base.pose()), T_P_H)
    T_F_TCP = w.T_F_TCP if true_tool else w.geometry.T_F_TCP
    return compose(T_B_TCP, invert(T_F_TCP))
