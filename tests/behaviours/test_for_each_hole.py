"""`for_each_hole` over the shipped per-hole subtree (approach, tighten, retract under a retry),
against fake devices and a fake record: which holes are screwed, in what order, and what is
recorded when one fails."""

from __future__ import annotations

import py_trees
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.screwing import ApproachHole, ForEachHole, Retract, Screw
from screwdrive.executive.tree.builtins import RecordedRetry
from tests.support.fakes import Rig, Rundown, get_blackboard, make_rig, tick_until_done


def screw_hole(rig: Rig, attempts: int = 3) -> py_trees.behaviour.Behaviour:
    """trees/subtrees/screw_hole.yaml, built by hand."""
    steps = py_trees.composites.Sequence("Approach, tighten, retract", memory=True, children=[
        ApproachHole("Approach", ApproachHole.Params(), rig.ctx),
        Screw("Tighten", Screw.Params(program=1, torque_min_nm=0.5, torque_max_nm=2.0), rig.ctx),
        Retract("Retract", Retract.Params(), rig.ctx),
    ])
    return RecordedRetry("Screw hole", steps, attempts, rig.ctx)  # what the tree file's `retry` builds


def every_hole(rig: Rig, on_failure: str = "continue", attempts: int = 3) -> py_trees.trees.BehaviourTree:
    return py_trees.trees.BehaviourTree(
        ForEachHole("Every hole", screw_hole(rig, attempts), ForEachHole.Params(on_failure=on_failure), rig.ctx))


def screwed_holes(rig: Rig) -> list[str]:
    return [a.hole_id for a in rig.record.attempts()]


def test_screws_every_hole_once_in_the_part_files_order():
    rig = make_rig()
    tree = every_hole(rig)

    tick_until_done(tree, limit=200)

    assert tree.root.status == Status.SUCCESS
    assert screwed_holes(rig) == rig.ctx.part.hole_ids
    assert all(rig.record.hole_status(h) == "ok" for h in rig.ctx.part.hole_ids)
    assert tree.root.feedback_message == "8 of 8 holes OK"
    results = get_blackboard(keys.HOLE_RESULTS)
    assert {h: r.result for h, r in results.items()} == dict.fromkeys(rig.ctx.part.hole_ids, "ok")


def test_a_hole_already_recorded_ok_is_skipped_and_never_screwed_again():
    rig = make_rig()
    rig.record.set_hole_status("1", "ok")
    rig.record.set_hole_status("4", "ok")
    visited = []
    tree = every_hole(rig)
    tree.add_post_tick_handler(lambda t: visited.append(get_blackboard(keys.CURRENT_HOLE)))

    tick_until_done(tree, limit=200)

    assert tree.root.status == Status.SUCCESS
    assert "1" not in screwed_holes(rig) and "4" not in screwed_holes(rig)
    assert rig.screwdriver.starts == 6
    assert "1" not in visited and "4" not in visited  # not even approached


def test_a_resumed_cycle_with_every_hole_finished_touches_nothing():
    rig = make_rig()
    for h in rig.ctx.part.hole_ids:
        rig.record.set_hole_status(h, "nok" if h == "2" else "ok")
    rig.log.clear()
    tree = every_hole(rig)

    assert tick_until_done(tree) == 1
    assert tree.root.status == Status.SUCCESS
    assert tree.root.decorated.status == Status.INVALID  # the per-hole subtree never ran
    assert rig.log == []
    assert tree.root.feedback_message == "7 of 8 holes OK; not OK: 2"


def test_a_hole_that_keeps_failing_is_recorded_nok_with_the_reason_and_the_cycle_goes_on():
    # Hole 1's screw never seats; every later rundown is good.
    rig = make_rig([Rundown(ok=False, torque_nm=0.1, code="LOW_TORQUE")] * 2)
    tree = every_hole(rig, attempts=2)

    tick_until_done(tree, limit=200)

    assert tree.root.status == Status.SUCCESS
    assert rig.record.hole_status("1") == "nok"
    assert "LOW_TORQUE" in rig.record.verdicts()["1"].message  # the leaf's reason, not the retry's
    assert screwed_holes(rig).count("1") == 2
    assert all(rig.record.hole_status(h) == "ok" for h in rig.ctx.part.hole_ids[1:])
    assert tree.root.feedback_message == "7 of 8 holes OK; not OK: 1"
    assert get_blackboard(keys.HOLE_RESULTS)["1"].result == "nok"


def test_a_resumed_cycle_gives_a_hole_only_what_is_left_of_its_budget_and_the_next_a_full_one():
    # Five rundowns that do not seat the screw: hole 1's three tries, then hole 2's first two.
    rig = make_rig([Rundown(ok=False, torque_nm=0.1, code="LOW_TORQUE")] * 5)
    tree = every_hole(rig, attempts=3)
    while [a.state for a in rig.record.attempts("1")] != ["nok", "nok"]:
        tree.tick()
    tree.root.stop(Status.INVALID)  # the run stops between hole 1's second and third tries

    resumed = every_hole(rig, attempts=3)  # the resumed run: a new tree over the same record
    tick_until_done(resumed, limit=300)

    assert screwed_holes(rig).count("1") == 3  # 2 + the 1 left, not 2 + a fresh 3
    assert rig.record.hole_status("1") == "nok"
    assert [a.state for a in rig.record.attempts("2")] == ["nok", "nok", "ok"]  # its own budget
    assert rig.record.hole_status("2") == "ok"


class AbandonsATightening(py_trees.behaviour.Behaviour):
    """A per-hole child that fails with hole 1's attempt left open, as a `timeout` around `screw`
    leaves it when it gives up mid-rundown."""

    def __init__(self, rig: Rig):
        super().__init__("Abandons")
        self.rig = rig

    def update(self) -> Status:
        hole = get_blackboard(keys.CURRENT_HOLE)
        if hole == "1":
            self.rig.record.start_attempt(hole, 1, self.rig.targets[hole], 0)
            return Status.FAILURE
        return Status.SUCCESS


def test_a_hole_given_up_with_a_tightening_of_unknown_outcome_is_for_the_operator_not_nok():
    rig = make_rig()
    tree = py_trees.trees.BehaviourTree(
        ForEachHole("Every hole", AbandonsATightening(rig), ForEachHole.Params(), rig.ctx))

    tick_until_done(tree, limit=50)

    assert rig.record.hole_status("1") == "operator"
    (attempt,) = rig.record.attempts("1")
    assert attempt.state == "unknown"  # finished, not left `started`
    assert get_blackboard(keys.HOLE_RESULTS)["1"].result == "operator"
    assert tree.root.feedback_message == "7 of 8 holes OK; not OK: 1"


def test_on_failure_stop_ends_at_the_failed_hole():
    rig = make_rig([Rundown(ok=False, code="LOW_TORQUE")])
    tree = every_hole(rig, on_failure="stop", attempts=1)

    tick_until_done(tree, limit=200)

    assert tree.root.status == Status.FAILURE
    assert screwed_holes(rig) == ["1"]
    assert rig.record.hole_status("1") == "nok"
    assert "hole 1 failed" in tree.root.feedback_message


def test_preemption_cancels_the_rundown_of_the_current_hole():
    rig = make_rig(screw_polls=50)
    tree = every_hole(rig)
    for _ in range(6):
        tree.tick()
    assert rig.screwdriver.starts == 1 and rig.screwdriver.jobs[0].running

    tree.root.stop(Status.INVALID)  # as the runner halts a tree

    assert rig.screwdriver.jobs[0].cancelled and rig.screwdriver.aborts == 1
    assert all(node.status == Status.INVALID for node in tree.root.iterate())
    assert rig.record.open_attempt("1") is not None  # re-checked on the next entry
