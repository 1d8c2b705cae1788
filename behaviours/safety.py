"""Safety stops (paper 4.1: the MiR's scanners halt navigation or manipulation).

The cell tree puts these in the first branch of a reactive selector, so a stop preempts the
cycle in the tick it is seen (every running leaf's ``terminate()`` cancels its job), motion is
halted in that same tick, and nothing else runs until the stop is cleared:

    selector (memory: false)
      sequence (memory: false) "safety hold": safety_stopped -> halt_motion -> wait_for_clear
      sequence (memory: true)  "cycle": ...

Fail-safe: a device whose safety state cannot be read counts as stopped.
"""

from __future__ import annotations

from typing import Literal

import py_trees
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.registry import NodeParams, attach_ports, register
from screwdrive.behaviours.results import SafetyEvent
from screwdrive.devices.interfaces import DeviceError


def read_stops(cell) -> dict[str, str]:
    """Active stops now, source -> message. A device that cannot answer is a stop (fail-safe)."""
    stops: dict[str, str] = {}
    try:
        base = cell.base.state()
        if base.safety_stop:
            stops["base_scanner"] = base.message or "a scanner field is violated"
        if base.mode == "emergency_stop":
            stops["base_emergency_stop"] = base.message or "base emergency stop"
    except DeviceError as exc:
        stops["base_unreachable"] = str(exc)
    try:
        arm = cell.arm.safety()
        if arm.emergency_stop:
            stops["arm_emergency_stop"] = arm.message or "arm emergency stop"
        elif arm.protective_stop:
            stops["arm_protective_stop"] = arm.message or "arm protective stop"
    except DeviceError as exc:
        stops["arm_unreachable"] = str(exc)
    return stops


@register("safety_stopped",
          writes=(keys.SAFETY_STOPPED, keys.SAFETY_SOURCE, keys.SAFETY_EVENTS), category="safety")
class SafetyStopped(py_trees.behaviour.Behaviour):
    """Condition: SUCCESS while any safety stop is active (base scanner field, base or arm
    emergency stop, arm protective stop, a device whose safety cannot be read), else FAILURE.
    Records each stop as a SafetyEvent when it begins and when it clears."""

    def __init__(self, name: str, params: NodeParams, ctx: Context):
        super().__init__(name=name)
        self.ctx = ctx
        self.bb = attach_ports(self)

    def update(self) -> Status:
        stops = read_stops(self.ctx.require_cell())
        events = list(self.bb.get(keys.SAFETY_EVENTS)) if self.bb.exists(keys.SAFETY_EVENTS) else []
        was = bool(self.bb.get(keys.SAFETY_STOPPED)) if self.bb.exists(keys.SAFETY_STOPPED) else False
        now = self.ctx.clock.now()
        if stops and not was:
            source = next(iter(stops))
            events.append(SafetyEvent(source, now, self.ctx.tick(), message="; ".join(stops.values())))
        elif not stops and was and events and events[-1].cleared_at is None:
            last = events[-1]
            events[-1] = SafetyEvent(last.source, last.started_at, last.started_tick, last.halted_at,
                                     last.halted_tick, now, last.message)
        self.bb.set(keys.SAFETY_EVENTS, events)
        self.bb.set(keys.SAFETY_STOPPED, bool(stops))
        self.bb.set(keys.SAFETY_SOURCE, ",".join(stops))
        if stops:
            self.feedback_message = "; ".join(f"{k}: {v}" for k, v in stops.items())
            return Status.SUCCESS
        self.feedback_message = "clear"
        return Status.FAILURE


def _moving(cell) -> bool:
    """Is the base or the arm moving now? A device that cannot be read counts as moving (fail-safe)."""
    try:
        return cell.arm.is_moving() or cell.base.state().mode in ("executing", "docking")
    except DeviceError:
        return True


@register("halt_motion", writes=(keys.SAFETY_EVENTS,), category="safety")
class HaltMotion(py_trees.behaviour.Behaviour):
    """Stops every moving device now: base motion paused, arm stopL, tightening aborted.
    Ticked every tick of a stop, it commands the halt in the stop's first tick and again only if a
    device is seen moving afterwards (a real cell's MiR and UR are not sent a stop every 50 ms).
    Always SUCCESS — a device that cannot be reached is logged, since its own safety controller
    has already stopped it."""

    def __init__(self, name: str, params: NodeParams, ctx: Context):
        super().__init__(name=name)
        self.ctx = ctx
        self.bb = attach_ports(self)

    def update(self) -> Status:
        cell = self.ctx.require_cell()
        events = list(self.bb.get(keys.SAFETY_EVENTS)) if self.bb.exists(keys.SAFETY_EVENTS) else []
        halted = bool(events) and events[-1].halted_at is not None
        if halted and not _moving(cell):
            self.feedback_message = "motion halted"
            return Status.SUCCESS
        problems = []
        for label, stop in (("base", cell.base.stop), ("arm", cell.arm.stop), ("screwdriver", cell.screwdriver.abort)):
            try:
                stop()
            except DeviceError as exc:
                problems.append(f"{label}: {exc}")
        if events and not halted:
            e = events[-1]
            events[-1] = SafetyEvent(e.source, e.started_at, e.started_tick, self.ctx.clock.now(), self.ctx.tick(),
                                     e.cleared_at, e.message)
            self.bb.set(keys.SAFETY_EVENTS, events)
        self.feedback_message = "motion halted" + (f" ({'; '.join(problems)})" if problems else "")
        return Status.SUCCESS


@register("wait_for_clear", category="safety")
class WaitForClear(py_trees.behaviour.Behaviour):
    """Holds (RUNNING) while a safety stop lasts; never succeeds, so the cycle resumes only when
    ``safety_stopped`` turns FAILURE on a later tick.

    Base scanner stops resume on their own when the field clears (``base: auto``). An arm
    protective stop stays latched until unlocked: with ``arm: operator`` the unlock waits for an
    operator acknowledgement given after the hold began (``ctx.operator_ack(since)``); with
    ``arm: auto`` it is unlocked as soon as the controller allows. Emergency stops always need a person to reset them.
    """

    class Params(NodeParams):
        base: Literal["auto", "operator"] = "auto"
        arm: Literal["auto", "operator"] = "operator"

    def __init__(self, name: str, params: Params, ctx: Context):
        super().__init__(name=name)
        self.params, self.ctx = params, ctx
        self._since = 0.0

    def initialise(self) -> None:
        self._since = self.ctx.clock.now()

    def update(self) -> Status:
        cell = self.ctx.require_cell()
        stops = read_stops(cell)
        if "arm_protective_stop" in stops and len(stops) == 1:
            acked = self.params.arm == "auto" or self.ctx.operator_ack(self._since)
            if not acked:
                self.feedback_message = "arm protective stop: waiting for the operator's acknowledgement"
            else:
                try:
                    unlocked = cell.arm.unlock_protective_stop()
                except DeviceError as exc:
                    unlocked, self.feedback_message = False, f"unlock failed: {exc}"
                else:
                    self.feedback_message = ("protective stop unlocked; resuming" if unlocked
                                             else "protective stop: cause still present")
            return Status.RUNNING
        if "base_scanner" in stops and self.params.base == "operator" and not self.ctx.operator_ack(self._since):
            self.feedback_message = "scanner field: waiting for the operator's acknowledgement"
            return Status.RUNNING
        self.feedback_message = "waiting for clearance: " + ", ".join(stops) if stops else "clear; resuming"
        return Status.RUNNING
