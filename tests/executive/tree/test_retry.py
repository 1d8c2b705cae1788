"""The tree file's `retry`: py_trees' Retry whose failures are counted in the cycle's record, so a
run that is stopped and resumed (a new tree over the same record) continues the count."""

from __future__ import annotations

import textwrap

import py_trees
from py_trees.common import Status

from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.record import MemoryRecord
from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.tree.builtins import RecordedRetry
from screwdrive.executive.tree.loader import build_tree, load_variant


class Tries(py_trees.behaviour.Behaviour):
    """A child that fails (or succeeds) at once and counts how often it was started."""

    def __init__(self, name: str, outcomes: list[Status]):
        super().__init__(name=name)
        self.outcomes, self.started = list(outcomes), 0

    def initialise(self) -> None:
        self.started += 1

    def update(self) -> Status:
        return self.outcomes.pop(0) if self.outcomes else Status.FAILURE


def retry_tree(record: MemoryRecord, child: py_trees.behaviour.Behaviour, attempts: int = 3):
    ctx = Context(clock=VirtualClock(), record=record)
    root = py_trees.composites.Sequence("Cycle", memory=True, children=[RecordedRetry("Screw hole", child, attempts,
                                                                                      ctx)])
    return py_trees.trees.BehaviourTree(root)


def test_the_shipped_trees_retry_is_the_recorded_one(tmp_path):
    f = tmp_path / "v.yaml"
    f.write_text(textwrap.dedent("""
        variant: v
        tree:
          retry: {name: Again, attempts: 2, child: {failure: {}}}
        """))
    root = build_tree(load_variant(f), Context(clock=VirtualClock())).root
    assert isinstance(root, RecordedRetry) and root.num_failures == 2


def test_a_restarted_run_continues_the_count_instead_of_a_fresh_budget():
    record = MemoryRecord()
    before = Tries("try", [])
    tree = retry_tree(record, before)
    tree.tick()
    tree.tick()  # two failures: the retry is still RUNNING with one try left
    assert tree.root.status == Status.RUNNING and before.started == 2
    tree.root.stop(Status.INVALID)  # the run is stopped (--max-time, Ctrl-C) between tries

    after = Tries("try", [])
    resumed = retry_tree(record, after)  # the resumed run builds its tree anew over the same record
    while resumed.root.status != Status.FAILURE:
        resumed.tick()

    assert after.started == 1  # 2 + 1 = the budget of 3, not 2 + a fresh 3
    assert record.counters() == {"retry:Cycle/Screw hole": 3}


def test_a_budget_spent_before_the_restart_fails_at_once_without_another_try():
    record = MemoryRecord()
    for _ in range(3):
        record.increment_counter("retry:Cycle/Screw hole")
    child = Tries("try", [Status.SUCCESS])
    tree = retry_tree(record, child)
    tree.tick()
    assert tree.root.status == Status.FAILURE and child.started == 0
    assert "spent before this run" in tree.root.children[0].feedback_message


def test_a_success_resets_the_count():
    record = MemoryRecord()
    child = Tries("try", [Status.FAILURE, Status.SUCCESS])
    tree = retry_tree(record, child)
    tree.tick()
    tree.tick()
    assert tree.root.status == Status.SUCCESS and child.started == 2
    assert record.counter("retry:Cycle/Screw hole") == 0


def test_a_preemption_is_not_a_failure():
    record = MemoryRecord()
    child = py_trees.behaviours.Running("busy")
    tree = retry_tree(record, child)
    tree.tick()
    tree.root.stop(Status.INVALID)  # a safety stop preempts the running child
    assert record.counters() == {}
