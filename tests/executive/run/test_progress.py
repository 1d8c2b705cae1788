"""Progress lines from the observer's changes: leaves starting and failing, the safety check's "no" kept quiet."""

from __future__ import annotations

import io

import py_trees
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.registry import NoParams
from screwdrive.behaviours.safety import SafetyStopped
from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.run.progress import Progress
from screwdrive.executive.run.runner import Runner


class AllClear(SafetyStopped):
    """The real safety condition's class, answering "clear" without a cell."""

    def update(self) -> Status:
        self.feedback_message = "clear"
        return Status.FAILURE


class Steps(py_trees.behaviour.Behaviour):
    def __init__(self, name: str, ticks: int, end: Status):
        super().__init__(name)
        self.ticks, self.end, self.n = ticks, end, 0

    def update(self) -> Status:
        self.n += 1
        self.feedback_message = f"step {self.n}"
        return Status.RUNNING if self.n < self.ticks else self.end


def test_lines_for_leaves_that_start_or_fail_but_not_for_the_safety_condition():
    py_trees.blackboard.Blackboard.clear()
    py_trees.blackboard.Blackboard.set(keys.PHASE, "screw 1/2")
    clock = VirtualClock()
    # Named like any other node: what keeps it quiet is its class, not its name.
    safety = AllClear("Tighten", NoParams(), Context(clock=clock))
    cycle = py_trees.composites.Sequence("cycle", memory=True, children=[
        Steps("Approach", 3, Status.SUCCESS), Steps("Screw", 2, Status.FAILURE)])
    root = py_trees.composites.Selector("cell", memory=False, children=[safety, cycle])
    tree = py_trees.trees.BehaviourTree(root)
    out = io.StringIO()
    runner = Runner(tree, clock, rate_hz=10)
    runner.subscribe(Progress(clock, out))
    result = runner.run()
    assert result.outcome == "failure"
    assert out.getvalue().splitlines() == [
        "[    0.00 s] RUNNING  Approach [screw 1/2] — step 1",  # once, though it runs three ticks
        "[    0.20 s] RUNNING  Screw [screw 1/2] — step 1",
        "[    0.30 s] FAILURE  Screw [screw 1/2] — step 2",
    ]


class FailsThenMovesOn(py_trees.behaviour.Behaviour):
    """A leaf that fails on its second tick, after which, in the same tick, a later node moves the
    phase on (as the hole loop does when its child fails): the failure belongs to the old phase."""

    def __init__(self):
        super().__init__("Tighten")
        self.n = 0

    def update(self) -> Status:
        self.n += 1
        self.feedback_message = "hole 3 NOK: TORQUE_LOW"
        return Status.RUNNING if self.n < 2 else Status.FAILURE


class NextHole(py_trees.behaviour.Behaviour):
    def update(self) -> Status:
        py_trees.blackboard.Blackboard.set(keys.PHASE, "hole 4 (4 of 8)")
        return Status.SUCCESS


def test_a_failure_names_the_phase_it_happened_in_not_the_next_one():
    py_trees.blackboard.Blackboard.clear()
    py_trees.blackboard.Blackboard.set(keys.PHASE, "hole 3 (3 of 8)")
    clock = VirtualClock()
    tighten = FailsThenMovesOn()
    root = py_trees.composites.Sequence("loop", memory=True, children=[
        py_trees.decorators.FailureIsSuccess("absorb", tighten), NextHole("advance"),
        Steps("Approach", 2, Status.SUCCESS)])
    out = io.StringIO()
    runner = Runner(py_trees.trees.BehaviourTree(root), clock, rate_hz=10)
    runner.subscribe(Progress(clock, out))
    runner.run()
    lines = out.getvalue().splitlines()
    assert lines[1] == "[    0.10 s] FAILURE  Tighten [hole 3 (3 of 8)] — hole 3 NOK: TORQUE_LOW", lines
    assert lines[2].startswith("[    0.10 s] RUNNING  Approach [hole 4 (4 of 8)]"), lines


class Tightens(py_trees.behaviour.Behaviour):
    """A device leaf's words as DeviceJob writes them: a sub-state and its share done."""

    WORDS = ("screwdriver: selecting (0%)", "screwdriver: selecting (60%)", "screwdriver: tightening (3%)",
             "screwdriver: tightening (50%)", "screwdriver: tightening (97%)")

    def __init__(self):
        super().__init__("Tighten")
        self.n = 0

    def update(self) -> Status:
        if self.n == len(self.WORDS):
            return Status.SUCCESS
        self.feedback_message = self.WORDS[self.n]
        self.n += 1
        return Status.RUNNING


def test_a_running_leaf_gets_a_line_per_sub_state_without_its_share_done():
    py_trees.blackboard.Blackboard.clear()
    clock = VirtualClock()
    out = io.StringIO()
    runner = Runner(py_trees.trees.BehaviourTree(Tightens()), clock, rate_hz=10)
    runner.subscribe(Progress(clock, out))
    runner.run()
    assert out.getvalue().splitlines() == [
        "[    0.00 s] RUNNING  Tighten — screwdriver: selecting",  # not "(0%)": the share when it began
        "[    0.20 s]          Tighten — screwdriver: tightening",  # the next sub-state, once
    ]


def test_safety_stops_and_clearances_get_lines_of_their_own():
    from screwdrive.behaviours.results import SafetyEvent
    from screwdrive.executive.run.observer import StatusObserver

    py_trees.blackboard.Blackboard.clear()
    clock = VirtualClock()
    out = io.StringIO()
    progress = Progress(clock, out)
    tree = py_trees.trees.BehaviourTree(Steps("Hold", 100, Status.SUCCESS))
    StatusObserver.attach(tree).subscribe(progress)
    # tick n runs at (n - 1) * 0.1 s: a scanner stop seen in tick 2, cleared in tick 4, then an arm stop
    story = {2: [SafetyEvent("base_scanner", 0.1, 2, message="field violated")],
             4: [SafetyEvent("base_scanner", 0.1, 2, 0.1, 2, 0.3, "field violated")],
             5: [SafetyEvent("base_scanner", 0.1, 2, 0.1, 2, 0.3, "field violated"),
                 SafetyEvent("arm_protective_stop", 0.4, 5, message="protective stop")]}
    for n in range(1, 7):
        if n in story:
            py_trees.blackboard.Blackboard.set(keys.SAFETY_EVENTS, story[n])
        tree.tick()
        clock.advance(0.1)
    assert out.getvalue().splitlines() == [
        "[    0.00 s] RUNNING  Hold — step 1",
        "[    0.10 s] SAFETY STOP: base scanner at 0.10 s — field violated",
        "[    0.30 s] SAFETY CLEARED: base scanner, cleared after 0.20 s",
        "[    0.40 s] SAFETY STOP: arm protective stop at 0.40 s — protective stop",
    ]
