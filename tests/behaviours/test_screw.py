"""`screw` against fake devices and a fake record: what an integrator relies on at one hole.

A hole recorded OK is never tightened again; an interrupted tightening is re-checked, never
blindly re-screwed; a NOK is retried only while the screw is not seated; preemption aborts the
rundown; the verdict is recorded before the leaf reports.
"""

from __future__ import annotations

import py_trees
import pytest
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.screwing import Screw
from tests.support.fakes import Rig, Rundown, get_blackboard, make_rig, set_blackboard, tick_until_done

HOLE = "1"


def screw_leaf(rig: Rig, **params) -> Screw:
    set_blackboard({keys.CURRENT_HOLE: HOLE})
    return Screw("Tighten", Screw.Params(program=params.pop("program", 2), **params), rig.ctx)


class VerdictAtReport(py_trees.visitors.VisitorBase):
    """Sees each node right after it is ticked: what the record holds when `screw` reports."""

    def __init__(self, rig: Rig):
        super().__init__(full=False)
        self.rig = rig
        self.seen: tuple[Status, str | None] | None = None

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        if isinstance(behaviour, Screw) and behaviour.status != Status.RUNNING and self.seen is None:
            self.seen = (behaviour.status, self.rig.record.hole_status(HOLE))


def test_a_good_tightening_is_recorded_ok_before_success():
    rig = make_rig(screw_polls=2)
    tree = py_trees.trees.BehaviourTree(screw_leaf(rig))
    watch = VerdictAtReport(rig)
    tree.add_visitor(watch)

    tick_until_done(tree)

    assert tree.root.status == Status.SUCCESS
    assert watch.seen == (Status.SUCCESS, "ok")  # recorded by the time the leaf reported
    # The attempt is opened before the screwdriver turns, and closed with the verdict in one write.
    assert rig.log == ["screwdriver.select_program 2", "record.start_attempt 1", "screwdriver.start",
                       "record.finish_attempt 1 ok verdict=ok"]
    (attempt,) = rig.record.attempts(HOLE)
    assert (attempt.state, attempt.program, attempt.result_seq_before, attempt.result_seq) == ("ok", 2, 0, 1)
    assert attempt.torque_nm == pytest.approx(1.2)
    result = get_blackboard(keys.HOLE_RESULTS)[HOLE]
    assert (result.result, result.attempts, result.code) == ("ok", 1, "OK")


def test_the_attempt_is_on_record_when_the_screwdriver_starts():
    rig = make_rig()
    seen = []
    rig.screwdriver.on_start = lambda: seen.append(rig.record.open_attempt(HOLE))
    tick_until_done(py_trees.trees.BehaviourTree(screw_leaf(rig)))
    assert seen and seen[0] is not None and seen[0].result_seq_before == 0


def test_a_hole_recorded_ok_is_never_screwed_again():
    rig = make_rig()
    rig.record.set_hole_status(HOLE, "ok")
    rig.log.clear()
    tree = py_trees.trees.BehaviourTree(screw_leaf(rig))

    assert tick_until_done(tree) == 1
    assert tree.root.status == Status.SUCCESS
    assert rig.screwdriver.starts == 0 and rig.log == []
    assert "already OK" in tree.root.feedback_message


@pytest.mark.parametrize("verdict", ["nok", "operator"])
def test_a_hole_with_a_bad_verdict_is_not_screwed_again(verdict):
    rig = make_rig()
    rig.record.set_hole_status(HOLE, verdict)
    tree = py_trees.trees.BehaviourTree(screw_leaf(rig))
    tick_until_done(tree)
    assert tree.root.status == Status.FAILURE
    assert rig.screwdriver.starts == 0
    assert verdict in tree.root.feedback_message


def test_a_nok_with_the_screw_not_seated_is_retried():
    rig = make_rig([Rundown(ok=False, torque_nm=0.2, code="LOW_TORQUE"), Rundown()])
    tree = py_trees.trees.BehaviourTree(py_trees.decorators.Retry("retry", screw_leaf(rig), num_failures=3))

    tick_until_done(tree)

    assert tree.root.status == Status.SUCCESS
    assert rig.screwdriver.starts == 2
    first, second = rig.record.attempts(HOLE)
    assert (first.state, first.code, second.state) == ("nok", "LOW_TORQUE", "ok")
    # The failed rundown left the hole without a verdict (still to do) until the retry settled it.
    assert "record.finish_attempt 1 nok" in rig.log
    assert rig.record.hole_status(HOLE) == "ok"
    assert get_blackboard(keys.HOLE_RESULTS)[HOLE].attempts == 2


def test_a_seated_screw_outside_the_torque_window_is_nok_and_never_retried():
    rig = make_rig([Rundown(ok=True, torque_nm=3.0)])
    leaf = screw_leaf(rig, torque_min_nm=1.0, torque_max_nm=2.0)
    tree = py_trees.trees.BehaviourTree(py_trees.decorators.Retry("retry", leaf, num_failures=3))

    tick_until_done(tree)

    assert tree.root.status == Status.FAILURE
    assert rig.screwdriver.starts == 1  # tightening a seated screw again would be a double screw
    assert rig.record.hole_status(HOLE) == "nok"
    (attempt,) = rig.record.attempts(HOLE)
    assert (attempt.state, attempt.code) == ("nok", "TORQUE_WINDOW")


# -- interrupted tightenings ------------------------------------------------------------------
def open_attempt(rig: Rig, seq_before: int = 0) -> int:
    """An attempt left open, as a crash mid-tightening leaves it."""
    return rig.record.start_attempt(HOLE, 2, rig.targets[HOLE], seq_before)


def test_an_interrupted_tightening_with_a_newer_result_is_settled_without_screwing():
    rig = make_rig(seq=4)
    attempt = open_attempt(rig, seq_before=4)
    rig.screwdriver.set_last_result(Rundown(ok=True, torque_nm=1.3))  # finished while we were down
    tree = py_trees.trees.BehaviourTree(screw_leaf(rig))

    tick_until_done(tree)

    assert tree.root.status == Status.SUCCESS
    assert rig.screwdriver.starts == 0
    (recorded,) = rig.record.attempts(HOLE)
    assert (recorded.id, recorded.state, recorded.result_seq) == (attempt, "ok", 5)
    assert recorded.message == "re-checked after an interruption"
    assert rig.record.hole_status(HOLE) == "ok"


def test_an_interrupted_tightening_without_a_result_is_flagged_for_the_operator():
    rig = make_rig(seq=4)
    open_attempt(rig, seq_before=4)
    tree = py_trees.trees.BehaviourTree(py_trees.decorators.Retry("retry", screw_leaf(rig), num_failures=3))

    tick_until_done(tree)

    assert tree.root.status == Status.FAILURE
    assert rig.screwdriver.starts == 0  # never blindly re-screwed, not even by the retry
    assert rig.record.hole_status(HOLE) == "operator"
    (attempt,) = rig.record.attempts(HOLE)
    assert (attempt.state, attempt.code) == ("unknown", "INTERRUPTED")
    assert get_blackboard(keys.HOLE_RESULTS)[HOLE].result == "operator"


def test_an_interrupted_tightening_whose_persistent_counter_did_not_move_never_started():
    rig = make_rig(seq=4, result_counter_persists=True)
    open_attempt(rig, seq_before=4)
    tree = py_trees.trees.BehaviourTree(screw_leaf(rig))

    tick_until_done(tree)

    assert tree.root.status == Status.SUCCESS
    assert rig.screwdriver.starts == 1
    first, second = rig.record.attempts(HOLE)
    assert (first.state, first.code) == ("nok", "NOT_STARTED")
    assert second.state == "ok"


# -- preemption -------------------------------------------------------------------------------
def stop_on_second_tick() -> py_trees.behaviour.Behaviour:
    """A higher-priority branch that takes over on the second tick (a safety stop)."""
    return py_trees.behaviours.StatusQueue("stop", queue=[Status.FAILURE], eventually=Status.SUCCESS)


def test_preemption_aborts_the_rundown_and_a_re_entry_re_checks_it():
    rig = make_rig(seq=4, screw_polls=10)
    leaf = screw_leaf(rig)
    root = py_trees.composites.Selector("safety first", memory=False, children=[stop_on_second_tick(), leaf])
    tree = py_trees.trees.BehaviourTree(root)

    tree.tick()
    assert leaf.status == Status.RUNNING and rig.screwdriver.starts == 1
    tree.tick()

    assert leaf.status == Status.INVALID
    assert rig.screwdriver.jobs[0].cancelled and rig.screwdriver.aborts == 1
    # The controller gave no result for the aborted rundown: the attempt stays open ...
    assert rig.record.open_attempt(HOLE) is not None

    # ... and the next entry flags the hole instead of tightening it again.
    tree = py_trees.trees.BehaviourTree(screw_leaf(rig))
    tick_until_done(tree)
    assert tree.root.status == Status.FAILURE and rig.screwdriver.starts == 1
    assert rig.record.hole_status(HOLE) == "operator"


def test_preemption_records_the_result_the_controller_gave_the_aborted_rundown():
    rig = make_rig(screw_polls=10)
    rig.screwdriver.on_abort_result = Rundown(ok=False, torque_nm=0.4, code="ABORTED")
    leaf = screw_leaf(rig)
    tree = py_trees.trees.BehaviourTree(leaf)

    tree.tick()
    tree.root.stop(Status.INVALID)  # as the runner halts a tree (Ctrl-C, SIGTERM)

    assert rig.screwdriver.jobs[0].cancelled
    (attempt,) = rig.record.attempts(HOLE)
    assert (attempt.state, attempt.code) == ("nok", "ABORTED")
    assert rig.record.open_attempt(HOLE) is None
    assert rig.record.hole_status(HOLE) is None  # not seated: still to do


# -- a lost link ---------------------------------------------------------------------------------
def test_a_screwdriver_unplugged_mid_rundown_flags_the_hole_for_the_operator():
    rig = make_rig([Rundown(unplugged=True)], screw_polls=2)
    tree = py_trees.trees.BehaviourTree(py_trees.decorators.Retry("retry", screw_leaf(rig), num_failures=3))
    watch = VerdictAtReport(rig)
    tree.add_visitor(watch)

    tick_until_done(tree)

    assert tree.root.status == Status.FAILURE
    assert rig.screwdriver.starts == 1  # nobody knows whether it is seated: never screwed again
    assert watch.seen == (Status.FAILURE, "operator")  # flagged by the time the leaf reported
    (attempt,) = rig.record.attempts(HOLE)
    assert (attempt.state, attempt.code) == ("unknown", "LINK_LOST")  # finished, not left `started`
    assert rig.record.open_attempt(HOLE) is None
    assert rig.record.hole_status(HOLE) == "operator"
    assert get_blackboard(keys.HOLE_RESULTS)[HOLE].result == "operator"


def test_a_rundown_that_fails_without_a_result_flags_the_hole_for_the_operator():
    rig = make_rig([Rundown(result=False)])
    tree = py_trees.trees.BehaviourTree(screw_leaf(rig))
    tick_until_done(tree)
    assert tree.root.status == Status.FAILURE
    assert "link down" in tree.root.feedback_message
    assert rig.record.open_attempt(HOLE) is None
    assert [a.state for a in rig.record.attempts(HOLE)] == ["unknown"]
    assert rig.record.hole_status(HOLE) == "operator"


def test_a_lost_job_whose_controller_has_the_result_is_settled_by_it():
    # The job's link failed, but the controller finished the rundown and can be read.
    rig = make_rig([Rundown(result=False)])
    rig.screwdriver.on_start = lambda: rig.screwdriver.set_last_result(Rundown(ok=True, torque_nm=1.3))
    tree = py_trees.trees.BehaviourTree(screw_leaf(rig))
    tick_until_done(tree)
    assert tree.root.status == Status.SUCCESS
    (attempt,) = rig.record.attempts(HOLE)
    assert (attempt.state, attempt.result_seq) == ("ok", 1)
    assert rig.record.hole_status(HOLE) == "ok"


def test_a_re_check_that_cannot_reach_the_controller_flags_the_hole_for_the_operator():
    rig = make_rig(seq=4)
    open_attempt(rig, seq_before=4)  # a tightening interrupted by a crash
    rig.screwdriver.link_down = True  # ... and the screwdriver is unplugged on the restart
    tree = py_trees.trees.BehaviourTree(py_trees.decorators.Retry("retry", screw_leaf(rig), num_failures=3))
    tick_until_done(tree)
    assert tree.root.status == Status.FAILURE and rig.screwdriver.starts == 0
    assert [a.state for a in rig.record.attempts(HOLE)] == ["unknown"]
    assert rig.record.hole_status(HOLE) == "operator"
