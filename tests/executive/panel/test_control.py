"""The panel's commands as the runner sees them: a pause holds the tree between ticks, resume goes
on, abort takes the SIGINT path, an acknowledgement is an operator channel, retry and skip decide
only on holes flagged ``operator``; each is journaled with who and when."""

from __future__ import annotations

import threading

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.journal import Journal
from screwdrive.executive.panel.control import CommandError, PanelControl, command
from screwdrive.executive.run.runner import Runner
from tests.support.waiting import wait_until

WHO = "ann"


class Forever(py_trees.behaviour.Behaviour):
    """RUNNING until told to stop; records terminate() (where a real leaf stops its device)."""

    def __init__(self) -> None:
        super().__init__("Forever")
        self.terminated: list[Status] = []

    def update(self) -> Status:
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        self.terminated.append(new_status)


@pytest.fixture
def journal(tmp_path):
    jr = Journal(tmp_path / "journal.sqlite", VirtualClock())
    jr.begin_cycle("v")
    yield jr
    jr.close()


def _setup(journal, leaf=None, speed=0.0):
    py_trees.blackboard.Blackboard.clear()
    tree = py_trees.trees.BehaviourTree(leaf or Forever())
    clock = journal.clock
    runner = Runner(tree, clock, rate_hz=20)
    control = PanelControl(clock=clock, tree=tree, journal=journal, stop=runner.stop, hole_ids=["1", "2", "3"],
                           speed=speed)
    runner.hold = control.hold
    return tree, runner, control


def test_pause_holds_the_tree_between_ticks_until_resumed(journal):
    tree, runner, control = _setup(journal, speed=50.0)  # paced: the operator's thread sees every state
    seen: dict[str, int] = {}

    def operator():
        try:
            assert wait_until(lambda: tree.count >= 3, 10)
            control.submit(command("pause", WHO))
            assert wait_until(lambda: control.paused, 10)
            seen["paused"] = tree.count
            # the run's thread is inside hold() now; give it many chances to tick if it were going to
            assert not wait_until(lambda: tree.count != seen["paused"], 0.5)
            seen["before_resume"] = tree.count
            control.submit(command("resume", WHO)).result(10)
            assert wait_until(lambda: tree.count >= seen["paused"] + 5, 10)
        finally:  # whatever happened, the run ends
            control.submit(command("abort", WHO))

    thread = threading.Thread(target=operator)
    thread.start()
    result = runner.run()
    thread.join(10)
    control.close()
    assert seen["before_resume"] == seen["paused"]
    actions = journal.operator_actions()
    assert [a["action"] for a in actions] == ["pause", "resume", "abort"]
    assert actions[0]["tick"] == actions[1]["tick"] == seen["paused"]
    assert actions[0]["at"] == actions[1]["at"]  # no virtual time passed while paused
    assert all(a["who"] == WHO and a["at_utc"].endswith("Z") for a in actions)
    assert result.outcome == "interrupted"


def test_abort_takes_the_sigint_path_and_stops_every_running_behaviour(journal):
    leaf = Forever()
    tree, runner, control = _setup(journal, leaf)
    runner.post_tick.append(lambda t: control.submit(command("abort", WHO, origin="10.0.0.9"))
                            if t.count == 3 else None)
    result = runner.run()
    control.close()
    assert result.outcome == "interrupted" and result.signal_name == "SIGINT" and Exit.for_run(result) == 130
    assert result.message == f"halted by the operator panel ({WHO})"
    assert leaf.terminated == [Status.INVALID]
    [abort] = journal.operator_actions()
    assert abort["action"] == "abort" and abort["origin"] == "10.0.0.9" and abort["outcome"].startswith("aborted")


def test_a_command_after_the_run_is_refused(journal):
    _, _, control = _setup(journal)
    control.close()
    answer = control.submit(command("pause", WHO)).result(1)
    assert not answer.ok and "ended" in answer.message


def test_acknowledge_is_an_operator_channel_from_its_clock_time(journal):
    _, _, control = _setup(journal)
    clock = journal.clock
    clock.advance(10.0)
    assert not control.acknowledged(0.0)
    future = control.submit(command("acknowledge", WHO))
    control.hold()
    assert future.result(1).ok
    assert control.acknowledged(10.0) and control.acknowledged(5.0) and not control.acknowledged(10.5)
    [ack] = journal.operator_actions()
    assert ack["action"] == "acknowledge" and ack["at"] == 10.0


def _flag(journal, hole):
    attempt = journal.start_attempt(hole, 1, np.eye(4), 0)
    journal.finish_attempt(attempt, "unknown", code="LINK_LOST", hole_status="operator")
    journal.increment_counter(f"retry:Cell/Cycle/Screw hole[hole {hole}]")


def test_retry_makes_an_operator_hole_to_do_again_with_a_fresh_budget(journal):
    _, _, control = _setup(journal)
    _flag(journal, "2")
    journal.increment_counter("retry:Cell/Cycle/Screw hole[hole 3]")
    journal.increment_counter("retry:Cell/Cycle/Screw hole[hole 12]")  # ends in "2]", another hole all the same
    future = control.submit(command("retry", WHO, hole_id="2"))
    control.hold()
    assert future.result(1).ok
    assert journal.hole_status("2") is None
    assert journal.counters() == {"retry:Cell/Cycle/Screw hole[hole 3]": 1,  # only hole 2's budget
                                  "retry:Cell/Cycle/Screw hole[hole 12]": 1}
    results = py_trees.blackboard.Blackboard.storage["/holes/results"]
    assert results["2"].result == "pending" and WHO in results["2"].message


def test_skip_gives_an_operator_hole_nok_and_refuses_other_holes(journal):
    _, _, control = _setup(journal)
    _flag(journal, "1")
    journal.set_hole_status("3", "ok")
    answers = [control.submit(command("skip", WHO, hole_id=h)) for h in ("1", "3", "2", "9")]
    control.hold()
    ok, done, todo, unknown = (f.result(1) for f in answers)
    assert ok.ok and journal.hole_status("1") == "nok"
    assert not done.ok and "is ok" in done.message and journal.hole_status("3") == "ok"
    assert not todo.ok and "still to do" in todo.message and journal.hole_status("2") is None
    assert not unknown.ok and "no hole" in unknown.message
    outcomes = [(a["hole_id"], a["outcome"].startswith("refused")) for a in journal.operator_actions()]
    assert outcomes == [("1", False), ("3", True), ("2", True), ("9", True)]  # refusals are journaled too


def test_pause_twice_and_resume_unpaused_are_refused_but_journaled(journal):
    _, _, control = _setup(journal)
    futures = [control.submit(command(a, WHO)) for a in ("resume", "pause", "pause", "resume")]
    control.hold()
    assert [f.result(1).ok for f in futures] == [False, True, False, True]
    assert len(journal.operator_actions()) == 4


@pytest.mark.parametrize(("action", "who", "hole", "words"), [
    ("dance", WHO, "", "unknown action"), ("pause", "", "", "who you are"), ("pause", "x" * 65, "", "who you are"),
    ("retry", WHO, "", "needs a hole")])
def test_a_bad_command_is_refused_before_it_is_queued(action, who, hole, words):
    with pytest.raises(CommandError, match=words):
        command(action, who, hole_id=hole)
