"""The status observer: each tick's status changes, computed once, handed to every subscriber."""

from __future__ import annotations

import py_trees
from py_trees.common import Status

from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.run.observer import StatusObserver, TickChanges, node_ids
from screwdrive.executive.run.runner import Runner


class Scripted(py_trees.behaviour.Behaviour):
    """Returns the scripted (status, feedback) of each tick, then the last one forever."""

    def __init__(self, name: str, script: list[tuple[Status, str]]):
        super().__init__(name)
        self.script, self.n = script, 0

    def update(self) -> Status:
        status, self.feedback_message = self.script[min(self.n, len(self.script) - 1)]
        self.n += 1
        return status


def changes_by_tick(ticks: list[TickChanges]) -> list[list[tuple]]:
    return [[(c.path, c.old, c.new, c.feedback) for c in t.changes] for t in ticks]


def test_exactly_the_changes_once_per_tick_with_feedback():
    a = Scripted("a", [(Status.RUNNING, "warming"), (Status.RUNNING, "warming"), (Status.SUCCESS, "done")])
    b = Scripted("b", [(Status.RUNNING, "1 of 2"), (Status.RUNNING, "2 of 2"), (Status.SUCCESS, "")])
    root = py_trees.composites.Parallel("root", policy=py_trees.common.ParallelPolicy.SuccessOnAll(),
                                        children=[a, b])
    tree = py_trees.trees.BehaviourTree(root)
    seen: list[TickChanges] = []
    StatusObserver.attach(tree).subscribe(seen.append)
    for _ in range(4):
        tree.tick()
    R, S = Status.RUNNING, Status.SUCCESS
    assert [t.tick for t in seen] == [1, 2, 3, 4]
    assert changes_by_tick(seen) == [
        [("root", None, R, ""), ("root/a", None, R, "warming"), ("root/b", None, R, "1 of 2")],  # all first seen
        [("root/b", R, R, "2 of 2")],  # only b's words changed
        [("root", R, S, ""), ("root/a", R, S, "done"), ("root/b", R, S, "")],
        [],  # ticked again, nothing new
    ]
    assert seen[1].changes[0].status_changed is False and seen[1].changes[0].old_feedback == "1 of 2"
    assert seen[0].structure_changed and not any(t.structure_changed for t in seen[1:])
    assert seen[0].root is root and seen[0].ids[id(b)] == "root/b"


def test_nodes_stopped_without_being_ticked_are_reported():
    """A reactive selector preempting its running branch: the branch's nodes go INVALID without a tick."""
    stop = Scripted("stop?", [(Status.FAILURE, "clear"), (Status.SUCCESS, "scanner")])
    work = Scripted("work", [(Status.RUNNING, "busy")])
    root = py_trees.composites.Selector("root", memory=False, children=[stop, work])
    tree = py_trees.trees.BehaviourTree(root)
    seen: list[TickChanges] = []
    StatusObserver.attach(tree).subscribe(seen.append)
    tree.tick()
    tree.tick()
    assert ("root/work", Status.RUNNING, Status.INVALID, "busy") in changes_by_tick(seen)[1]


def test_one_observer_per_tree_shared_by_runner_and_others():
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.TickCounter("T", duration=2,
                                                                        completion_status=Status.SUCCESS))
    first = StatusObserver.attach(tree)
    runner = Runner(tree, VirtualClock(), rate_hz=10)
    assert runner.observer is first and StatusObserver.attach(tree) is first
    assert [v for v in tree.visitors if isinstance(v, StatusObserver)] == [first]
    calls: list[int] = []

    def count(tick: TickChanges) -> None:
        calls.append(tick.tick)

    runner.subscribe(count)
    runner.subscribe(count)  # once is enough
    result = runner.run()
    assert calls == list(range(1, result.ticks + 1))


def test_a_node_added_between_ticks_is_reported_as_new():
    leaf = py_trees.behaviours.Success("x")
    root = py_trees.composites.Sequence("s", memory=False, children=[leaf])
    tree = py_trees.trees.BehaviourTree(root)
    seen: list[TickChanges] = []
    StatusObserver.attach(tree).subscribe(seen.append)
    tree.tick()
    root.add_child(py_trees.behaviours.Success("x"))  # a second "x": a distinct id
    tree.tick()
    assert seen[1].structure_changed
    assert changes_by_tick(seen)[1] == [("s/x#2", None, Status.SUCCESS, "success")]


def test_node_ids_are_unique_paths():
    root = py_trees.composites.Sequence("s", memory=False, children=[
        py_trees.behaviours.Success("x"), py_trees.decorators.Inverter("inv", py_trees.behaviours.Success("x")),
        py_trees.behaviours.Success("x")])
    assert list(node_ids(root).values()) == ["s", "s/x", "s/inv", "s/inv/x", "s/x#2"]
