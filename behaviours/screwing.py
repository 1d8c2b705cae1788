"""Screwing every hole: iterate the registered holes, approach, tighten, retract.

The cycle's record (``ctx.record``) is the state here: a hole it has as done is never screwed
again, an attempt is recorded before the screwdriver starts and its result before ``screw``
reports, and an attempt interrupted mid-tightening is re-checked against the controller's last
result before anything else happens to that hole.
"""

from __future__ import annotations

from dataclasses import field, replace
from typing import Literal

import numpy as np
import py_trees
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.frames import flange_for, offset_along_tool, pose_distance
from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.device_job import DeviceJob, P, Step
from screwdrive.behaviours.framework.gated import GatedDecorator
from screwdrive.behaviours.framework.registry import NodeParams, attach_ports, register
from screwdrive.behaviours.results import HoleResult
from screwdrive.devices.interfaces import DeviceError, JobState, TighteningResult
from screwdrive.perception.part import HoleSettings, Part, Program
from screwdrive.spec.schema import Invalid, NonNegative, Positive, ordered

#: A hole whose verdict is one of these is finished for this cycle.
FINISHED = ("ok", "nok", "operator")
AT_POSE_M, AT_POSE_RAD = 2e-4, 2e-3  # "already there" tolerance of motion leaves


def _results(bb) -> dict[str, HoleResult]:
    return dict(bb.get(keys.HOLE_RESULTS)) if bb.exists(keys.HOLE_RESULTS) else {}


def _update_result(bb, hole_id: str, **changes) -> None:
    # A new dict of new results: whoever read the previous ones (the tracer) keeps what it read.
    results = _results(bb)
    results[hole_id] = replace(results.get(hole_id) or HoleResult(hole_id), **changes)
    bb.set(keys.HOLE_RESULTS, results)


def _deepest_failure(node: py_trees.behaviour.Behaviour) -> str:
    """The message of the deepest failed node under ``node`` that said why (a leaf's "screwdriver:
    link down", not a retry decorator's "final failure"): what the record keeps for the hole."""
    best = node.feedback_message
    current: py_trees.behaviour.Behaviour | None = node
    while current is not None:
        if current.feedback_message and current.status == Status.FAILURE:
            best = current.feedback_message
        failed = [c for c in getattr(current, "children", []) if c.status == Status.FAILURE]
        current = failed[-1] if failed else None
    return best


def hole_plan(part: Part | None, holes: list[str] | None = None,
              overrides: dict[str, HoleSettings] | None = None) -> dict[str, HoleSettings]:
    """The holes to screw, in order (``holes``, else every hole of the part in its file's order),
    each with its settings: the tree's override over the part file's."""
    order = list(holes) if holes is not None else (part.hole_ids if part is not None else [])
    out = {}
    for h in order:
        base = part.hole(h).settings if part is not None and h in part.hole_ids else HoleSettings()
        out[h] = (overrides or {}).get(h, HoleSettings()).over(base)
    return out


def _window_text(low: float | None, high: float | None) -> str:
    return f"[{'-' if low is None else f'{low:g}'}, {'-' if high is None else f'{high:g}'}] N·m"


def current_settings(bb, hole_id: str) -> HoleSettings:
    """The hole's settings from /holes/plan (all None outside a for_each_hole)."""
    plan = bb.get(keys.HOLE_PLAN) if bb.exists(keys.HOLE_PLAN) else None
    return (plan or {}).get(hole_id) or HoleSettings()


@register("for_each_hole", kind="decorator", reads=(keys.HOLE_TARGETS,),
          writes=(keys.CURRENT_HOLE, keys.HOLE_PLAN, keys.HOLE_RESULTS, keys.PHASE), category="screwing")
class ForEachHole(GatedDecorator):
    """Runs its child once per hole to screw, with the hole's id in /holes/current: the holes of
    ``holes`` in that order (ids of the part; a subset still registers against the part's whole
    pattern), else every registered hole in the part file's order. Each hole is screwed with its
    own settings where given (``overrides`` in the tree over the hole's entry in the part file:
    ``program``, ``torque_window_nm`` [low, high], ``attempts``), published in /holes/plan for
    ``screw`` and the outermost ``retry`` below. Skips holes the cycle's record has as finished (ok,
    nok, or flagged for the operator), so a resumed cycle never redoes one. A child failure marks
    the hole NOK (in the record and /holes/results), or ``operator`` when it left a tightening of
    unknown outcome (an attempt still open); then ``on_failure: continue`` goes on with the next
    hole and ``stop`` fails the cycle. Succeeds once every hole is finished; its feedback names the
    holes that are not OK.

    Blackboard: reads /holes/targets; writes /holes/current, /holes/plan, /holes/results, /cycle/phase."""

    class Params(NodeParams):
        on_failure: Literal["continue", "stop"] = "continue"
        holes: list[str] | None = None  # the part's hole ids to screw, in order; None: every hole
        overrides: dict[str, HoleSettings] = field(default_factory=dict)  # hole id -> its settings

        def spec_check(self) -> list[Invalid]:
            """The ids themselves (known to the part, each once) are checked where the part is known."""
            if self.holes is not None and not self.holes:
                return [("holes", "holes: an empty list screws nothing; leave it out for every hole")]
            return []

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, params: Params, ctx: Context):
        super().__init__(name=name, child=child)
        self.params, self.ctx = params, ctx
        self.bb = attach_ports(self)
        self._order: list[str] = []
        self._current: str | None = None

    def initialise(self) -> None:
        targets = self.bb.get(keys.HOLE_TARGETS) if self.bb.exists(keys.HOLE_TARGETS) else {}
        holes = self.params.holes
        if holes is None and self.ctx.part is None:
            holes = list(targets)
        plan = hole_plan(self.ctx.part, holes, self.params.overrides)
        self.bb.set(keys.HOLE_PLAN, plan)
        self._order = [h for h in plan if h in targets]
        self._advance()

    def child_may_run(self) -> bool:
        """Not when no hole is left to do (a resumed cycle whose holes are all finished): the child
        would run without a current hole."""
        return self._current is not None

    def update(self) -> Status:
        if self._current is None:
            return self._verdict()
        status = self.decorated.status
        if status == Status.RUNNING:
            return Status.RUNNING
        if status == Status.FAILURE:
            if self.ctx.record.hole_status(self._current) not in FINISHED:
                reason = _deepest_failure(self.decorated) or "failed"
                if not self._flag_open_attempt(self._current, reason):
                    self._set_status(self._current, "nok", reason)
            if self.params.on_failure == "stop":
                self.feedback_message = f"hole {self._current} failed; stopping (on_failure: stop)"
                return Status.FAILURE
        elif status == Status.SUCCESS and self.ctx.record.hole_status(self._current) not in FINISHED:
            # The child succeeded without recording the hole (a tree without `screw`): trust it.
            self._set_status(self._current, "ok", "")
        self._advance()
        return Status.RUNNING if self._current is not None else self._verdict()

    # -- helpers ----------------------------------------------------------------------------
    def _set_status(self, hole_id: str, status: str, message: str) -> None:
        self.ctx.record.set_hole_status(hole_id, status, message)
        _update_result(self.bb, hole_id, result=status, message=message)

    def _flag_open_attempt(self, hole_id: str, reason: str) -> bool:
        """A hole given up on with an attempt still open (a tightening nobody knows the end of) is
        not NOK but ``operator``: it may hold a seated screw. True when it was flagged."""
        record = self.ctx.record
        open_attempt = record.open_attempt(hole_id)
        if open_attempt is None:
            return False
        message = "gave up with a tightening of unknown outcome: check the hole by hand"
        record.finish_attempt(open_attempt.id, "unknown", code="INTERRUPTED",
                              message=f"{reason}; the outcome is unknown", hole_status="operator",
                              hole_message=message)
        _update_result(self.bb, hole_id, result="operator", attempts=record.attempt_count(hole_id), message=message)
        return True

    def _advance(self) -> None:
        record = self.ctx.record
        self._current = next((h for h in self._order if record.hole_status(h) not in FINISHED), None)
        if self._current is not None:
            self.bb.set(keys.CURRENT_HOLE, self._current)
            k = self._order.index(self._current) + 1
            self.feedback_message = f"hole {self._current} ({k} of {len(self._order)})"
            self.bb.set(keys.PHASE, self.feedback_message)

    def _verdict(self) -> Status:
        self.bb.set(keys.PHASE, "holes done")
        statuses = {h: self.ctx.record.hole_status(h) for h in self._order}
        bad = [h for h, s in statuses.items() if s not in ("ok", None)]
        self.feedback_message = (f"{len(self._order) - len(bad)} of {len(self._order)} holes OK"
                                 + (f"; not OK: {', '.join(bad)}" if bad else ""))
        return Status.SUCCESS


class _HoleMotion(DeviceJob[P]):
    """Shared by approach_hole and retract: flange moves relative to the current hole's target.

    Generic in the leaf's schema like DeviceJob; the speed and acceleration of a move are passed
    in, since the two schemas share those fields without a common base class (a base would put
    them first in the node catalogue)."""

    def _target(self) -> np.ndarray:
        hole = self.bb.get(keys.CURRENT_HOLE)
        return self.bb.get(keys.HOLE_TARGETS)[hole]

    def _move(self, T_B_TCP: np.ndarray, speed: float, acceleration: float) -> Step:
        cell = self.ctx.require_cell()
        arm, T_F_TCP = cell.arm, cell.calibration.T_F_TCP.T
        return lambda: arm.move_l(flange_for(T_B_TCP, T_F_TCP), speed, acceleration)

    def _at(self, T_B_TCP: np.ndarray) -> bool:
        cell = self.ctx.require_cell()
        actual = cell.arm.tcp_pose(cell.calibration.T_F_TCP.T)
        dt, dr = pose_distance(actual, T_B_TCP)
        return dt < AT_POSE_M and dr < AT_POSE_RAD


@register("approach_hole", reads=(keys.CURRENT_HOLE, keys.HOLE_TARGETS), category="screwing")
class ApproachHole(_HoleMotion["ApproachHole.Params"]):
    """Moves the screwdriver tip to the current hole: first to ``approach_mm`` above it along the
    hole's axis, then straight down to contact (``press_mm`` beyond the surface compresses the
    bit's spring). After a failed attempt it always backs off and comes in again (re-approach).
    Already done when the tip is at contact and the hole has not been tried, or when the record has
    the hole as OK. Fails for a hole the record has as NOK or flagged for the operator. The paper
    moves between holes at 50 mm/s.

    Blackboard: reads /holes/current, /holes/targets."""

    class Params(NodeParams):
        approach_mm: Positive = 30.0
        press_mm: NonNegative = 0.5
        speed: Positive = 0.05
        acceleration: Positive = 0.5

    def steps(self) -> list[Step]:
        hole = self.bb.get(keys.CURRENT_HOLE)
        self._verdict = self.ctx.record.hole_status(hole)
        if self._verdict in FINISHED:
            return []
        target = self._target()
        contact = offset_along_tool(target, -self.params.press_mm / 1000.0)
        if self._at(contact) and self.ctx.record.attempt_count(hole) == 0:  # e.g. resumed while already in position
            return []
        pre = offset_along_tool(target, self.params.approach_mm / 1000.0)
        speed, acceleration = self.params.speed, self.params.acceleration
        return [self._move(pre, speed, acceleration), self._move(contact, speed, acceleration)]

    def nothing_to_do(self) -> Status:
        verdict = getattr(self, "_verdict", None)
        if verdict in ("nok", "operator"):
            self.feedback_message = f"hole {self.bb.get(keys.CURRENT_HOLE)} is {verdict}: not approached again"
            return Status.FAILURE
        return super().nothing_to_do()


@register("retract", reads=(keys.CURRENT_HOLE, keys.HOLE_TARGETS), category="screwing")
class Retract(_HoleMotion["Retract.Params"]):
    """Moves the screwdriver tip back out along the hole's axis to ``approach_mm`` above it.
    Already done when it is there.

    Blackboard: reads /holes/current, /holes/targets."""

    class Params(NodeParams):
        approach_mm: Positive = 30.0
        speed: Positive = 0.05
        acceleration: Positive = 0.5

    def steps(self) -> list[Step]:
        pre = offset_along_tool(self._target(), self.params.approach_mm / 1000.0)
        return [] if self._at(pre) else [self._move(pre, self.params.speed, self.params.acceleration)]


@register("screw", reads=(keys.CURRENT_HOLE, keys.HOLE_TARGETS, keys.HOLE_PLAN), writes=(keys.HOLE_RESULTS,),
          category="screwing")
class Screw(DeviceJob["Screw.Params"]):
    """Tightens the current hole with controller ``program``. OK only when the controller says OK
    and the final torque is inside [torque_min_nm, torque_max_nm] (when given). A hole's own
    program or torque window in /holes/plan (for_each_hole's ``overrides``, the part file) wins.

    Already done when the cycle's record has the hole as OK. The attempt is recorded before the
    start and its result, with the hole's verdict, before this leaf reports. A seated screw outside
    the torque window is NOK for good; a rundown the controller failed (the screw is not seated) is
    left without a verdict, so a retry may screw the hole again. An attempt left open by a crash or
    a halt is first re-checked against the controller's last result: a newer result settles it; a
    controller whose result counter survives a restart (``result_counter_persists``) and has not
    moved never started; otherwise the outcome cannot be known and the hole is flagged for the
    operator instead of screwed again. A rundown whose link is lost (the job fails without a
    result) is settled the same way at once: by a newer controller result, else flagged for the
    operator with the attempt finished as ``unknown``. Preempted mid-tightening, it aborts the
    rundown.

    Blackboard: reads /holes/current, /holes/targets, /holes/plan; writes /holes/results."""

    class Params(NodeParams):
        # EDU 2AE-class controllers number programs 0-99, a K-DUCER 1-200; the controller refuses the rest
        program: Program
        torque_min_nm: Positive | None = None
        torque_max_nm: Positive | None = None

        def spec_check(self) -> list[Invalid]:
            """An inverted window would make every tightening NOK, for good (never retried)."""
            return ordered(self, "torque_min_nm", "torque_max_nm")

    def __init__(self, name: str, params: Params, ctx: Context):
        super().__init__(name, params, ctx)
        self._hole = ""
        self._attempt_id: int | None = None
        self._seq_before: int | None = None
        self._program = params.program
        self._window: tuple[float | None, float | None] = (params.torque_min_nm, params.torque_max_nm)

    # -- steps ------------------------------------------------------------------------------
    def steps(self) -> list[Step]:
        self._hole, self._attempt_id = self.bb.get(keys.CURRENT_HOLE), None
        own = current_settings(self.bb, self._hole)
        self._program = own.program if own.program is not None else self.params.program
        self._window = own.torque_window_nm or (self.params.torque_min_nm, self.params.torque_max_nm)
        record, driver = self.ctx.record, self.ctx.require_cell().screwdriver
        if record.hole_status(self._hole) == "ok":
            return []
        self._recheck_open_attempt()
        if record.hole_status(self._hole) in FINISHED:
            return []
        return [lambda: driver.select_program(self._program), self._start]

    def _start(self):
        driver = self.ctx.require_cell().screwdriver
        last = driver.last_result()
        self._seq_before = last.seq if last else 0
        target = self.bb.get(keys.HOLE_TARGETS)[self._hole]
        # Recorded before the screwdriver turns: a crash from here on leaves an open attempt that
        # the next entry re-checks instead of screwing blindly.
        self._attempt_id = self.ctx.record.start_attempt(self._hole, self._program, target, self._seq_before)
        return driver.start()

    def _recheck_open_attempt(self) -> None:
        record = self.ctx.record
        open_attempt = record.open_attempt(self._hole)
        if open_attempt is None:
            return
        driver = self.ctx.require_cell().screwdriver
        last = driver.last_result()
        before = open_attempt.result_seq_before or 0
        if last is not None and last.seq > before:
            self._record(open_attempt.id, last, recovered=True)
        elif getattr(driver, "result_counter_persists", False) and (last.seq if last else 0) == before:
            # The controller's own result counter (it survives our restart) has not moved, and a
            # controller that started a rundown always ends it with a result: it never started.
            record.finish_attempt(open_attempt.id, "nok", code="NOT_STARTED",
                                   message="interrupted before the screwdriver started (its result counter "
                                           "did not move)")
        else:
            record.finish_attempt(open_attempt.id, "unknown", code="INTERRUPTED",
                                   message="interrupted; the controller has no result for it",
                                   hole_status="operator",  # one transaction: the flag cannot be lost
                                   hole_message="tightening interrupted with no result: check the hole by hand")
            _update_result(self.bb, self._hole, result="operator", attempts=record.attempt_count(self._hole),
                           message="interrupted tightening, outcome unknown: operator must check")

    def terminate(self, new_status: Status) -> None:
        running = self._job is not None
        super().terminate(new_status)  # preempted: the tightening is aborted
        if new_status == Status.INVALID and running and self._attempt_id is not None:
            # Record what the controller made of the aborted rundown now, while we know which
            # attempt it was; without a result the attempt stays open and is re-checked on entry.
            try:
                last = self.ctx.require_cell().screwdriver.last_result()
            except DeviceError:
                last = None
            if last is not None and last.seq > (self._seq_before or 0):
                self._record(self._attempt_id, last, recovered=True)
            self._attempt_id = None

    def nothing_to_do(self) -> Status:
        status = self.ctx.record.hole_status(self._hole)
        if status == "ok":
            self.feedback_message = f"hole {self._hole} already OK"
            return Status.SUCCESS
        self.feedback_message = f"hole {self._hole} is {status}: not screwed again"
        return Status.FAILURE

    # -- outcome ----------------------------------------------------------------------------
    def finished(self, state: JobState) -> Status:
        result = state.result
        if self._attempt_id is None:  # the last job is always _start's, which records one
            self.feedback_message = f"hole {self._hole}: a tightening finished without a recorded attempt"
            return Status.FAILURE
        ok = self._record(self._attempt_id, result)
        if ok:
            self.feedback_message = f"hole {self._hole} OK: {result.torque_nm:.2f} N·m, {result.angle_deg:.0f}°"
            return Status.SUCCESS
        return Status.FAILURE

    def failed(self, state: JobState) -> None:
        if state.result is not None and self._attempt_id is not None:
            self._record(self._attempt_id, state.result)
        # Without a result (the link dropped) the attempt is still open: update() settles it.

    def update(self) -> Status:
        status = super().update()
        if status == Status.FAILURE and self._hole and self.ctx.record.open_attempt(self._hole) is not None:
            return self._settle_lost_attempt()
        return status

    def _settle_lost_attempt(self) -> Status:
        """This leaf is failing with the hole's attempt still open: the screwdriver's link was lost
        mid-rundown (or before the re-check could read the controller). A result the controller
        has since settles it; otherwise nobody knows whether the screw is seated, and the hole is
        flagged for the operator rather than left to a retry that could screw it twice."""
        record = self.ctx.record
        open_attempt = record.open_attempt(self._hole)
        if open_attempt is None:
            return Status.FAILURE
        self._attempt_id = None
        reason = self.feedback_message or "screwdriver failed"
        try:
            last = self.ctx.require_cell().screwdriver.last_result()
        except DeviceError:
            last = None
        if last is not None and last.seq > (open_attempt.result_seq_before or 0):
            return Status.SUCCESS if self._record(open_attempt.id, last, recovered=True) else Status.FAILURE
        # The outcome and the flag in one write: recorded apart, a crash could lose the flag.
        record.finish_attempt(open_attempt.id, "unknown", code="LINK_LOST",
                              message=f"{reason}; the controller has no result for it",
                              hole_status="operator",
                              hole_message="tightening lost with no result: check the hole by hand")
        _update_result(self.bb, self._hole, result="operator", attempts=record.attempt_count(self._hole),
                       message="tightening lost, outcome unknown: operator must check")
        self.feedback_message = f"hole {self._hole}: {reason}; outcome unknown, flagged for the operator"
        return Status.FAILURE

    def _record(self, attempt_id: int, result: TighteningResult, recovered: bool = False) -> bool:
        """Record a tightening result; True when it counts as OK (controller OK and in the window)."""
        low, high = self._window
        in_window = (low is None or result.torque_nm >= low) and (high is None or result.torque_nm <= high)
        ok = bool(result.ok and in_window)
        code = "TORQUE_WINDOW" if result.ok and not in_window else result.code
        attained, misalignment = self._attained()
        record = self.ctx.record
        # The verdict goes with the attempt's outcome in one step: recorded apart, a crash between
        # the two would leave a seated screw without its verdict, to be screwed again on resume.
        # A seated screw outside our torque window is NOK for quality control, never retried:
        # tightening it again would be a double screw.
        verdict = "ok" if ok else ("nok" if result.ok else None)
        record.finish_attempt(attempt_id, "ok" if ok else "nok", torque_nm=result.torque_nm,
                              angle_deg=result.angle_deg, code=code,
                              message="re-checked after an interruption" if recovered else "",
                              attained_pose=attained, misalignment_mm=misalignment, result_seq=result.seq,
                              hole_status=verdict,
                              hole_message="" if ok or verdict is None else
                              f"torque {result.torque_nm:.2f} N·m outside the window {_window_text(low, high)}")
        attempts = record.attempt_count(self._hole)
        _update_result(self.bb, self._hole, result="ok" if ok else "pending", attempts=attempts,
                       torque_nm=result.torque_nm, angle_deg=result.angle_deg, code=code,
                       misalignment_mm=misalignment, trace=tuple(result.trace))
        if not ok:
            self.feedback_message = f"hole {self._hole} NOK: {code} ({result.torque_nm:.2f} N·m)"
        return ok

    def _attained(self) -> tuple[np.ndarray | None, float | None]:
        """The TCP where the arm says it is, and (on the twin only) how far the true tip really
        was from the hole: the journal keeps both, so a report can set belief against truth."""
        cell = self.ctx.require_cell()
        try:
            attained = cell.arm.tcp_pose(cell.calibration.T_F_TCP.T)
        except DeviceError:
            attained = None
        misalignment = None
        if self.ctx.probe is not None:  # a real cell cannot know the truth: it stays None there
            misalignment = self.ctx.probe.misalignment_mm(self._hole)
        return attained, misalignment
