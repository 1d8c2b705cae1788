"""What every simulated device shares: the closed-form job, and halting a running motion.

A :class:`SimJob` computes its state from the clock each time it is polled, so it never needs a
thread; the base and the arm end their motions through :func:`halt` and :func:`cut_motion` alike,
so a stop is recorded and cancelled the same way on both.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from screwdrive.devices.interfaces import JobState
from screwdrive.devices.sim.world import SimWorld

LINK_DOWN = "LINK_DOWN"


class SimJob:
    """A job whose state comes from ``evaluate(t_now) -> JobState``; cancel freezes it."""

    def __init__(self, world: SimWorld, device: str, evaluate: Callable[[float], JobState],
                 on_cancel: Callable[[float], None] | None = None):
        self.world = world
        self.device = device
        self._evaluate = evaluate
        self._on_cancel = on_cancel
        self._final: JobState | None = None

    def poll(self) -> JobState:
        if self._final is not None:
            return self._final
        st = self._evaluate(self.world.clock.now())
        if st.done:
            self._final = st
        return st

    def cancel(self) -> None:
        if self._final is not None:
            return
        st = self.poll()
        if st.done:
            return
        t = self.world.clock.now()
        if self._on_cancel is not None:
            self._on_cancel(t)
        self._final = JobState("cancelled", st.progress, f"{self.device}: cancelled", "CANCELLED")

    def finish(self, state: JobState) -> None:
        """End the job from outside (stop(), a newer command)."""
        if self._final is None:
            self._final = state


def halt(device: Any, command: str) -> None:
    """Stop a moving sim device now (base or arm): the motion ends where it is, its job is cancelled
    with code STOPPED, and the halt time is recorded for the safety figures."""
    t = device.world.clock.now()
    device.world.stats.halt_times.append(t)
    device.world.log("halt", device.name, command)
    cut_motion(device, t, "stopped", "STOPPED")


def cut_motion(device: Any, t: float, why: str, code: str) -> None:
    """End a sim device's running motion where it is at ``t`` and cancel its job with ``code``
    (STOPPED by a halt, SUPERSEDED by a newer command)."""
    if device._job is not None:
        device._job.poll()
    if device._motion is not None:
        device._halt_at(t)
        if device._job is not None:
            device._job.finish(JobState("cancelled", 0.0, f"{device.name}: {why}", code))

