"""The runner's hold hook: called before every tick, and a hold (a pause) does not leave the
tick rate trying to catch up with a burst of ticks afterwards."""

from __future__ import annotations

import py_trees
import pytest
from py_trees.common import Status

from screwdrive.executive.run.runner import Runner


class FakeWallClock:
    """A wall clock whose time moves only when the test (or a sleep) moves it; records each sleep's target."""

    is_virtual = False

    def __init__(self) -> None:
        self.t = 0.0
        self.targets: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.targets.append(t)
        self.t = max(self.t, t)


def test_a_hold_restarts_the_tick_schedule_instead_of_catching_up():
    clock = FakeWallClock()
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.TickCounter("T", duration=5,
                                                                        completion_status=Status.SUCCESS))
    calls = []

    def hold() -> bool:
        calls.append(tree.count)
        if tree.count == 2:  # a 60 s pause before the third tick
            clock.t += 60.0
            return True
        return False

    result = Runner(tree, clock, rate_hz=10, hold=hold).run()
    assert result.outcome == "success" and calls == list(range(result.ticks))  # before every tick
    # after the pause every tick still waits its period: no target lies in the past when it is set
    resumed_at = 0.2 + 60.0
    after = clock.targets[2:]
    assert after == pytest.approx([resumed_at + 0.1 * k for k in range(1, len(after) + 1)])


def test_no_hold_is_asked_once_a_stop_is_requested():
    clock = FakeWallClock()
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.Running("R"))
    runner = Runner(tree, clock, rate_hz=10)
    asked = []
    runner.hold = lambda: asked.append(tree.count) or False
    runner.post_tick.append(lambda t: runner.stop.request("SIGINT") if t.count == 3 else None)
    result = runner.run()
    assert result.outcome == "interrupted" and asked == list(range(result.ticks))  # none after the stop


def _pause_before_tick(clock: FakeWallClock, tree, tick: int, seconds: float):
    def hold() -> bool:
        if tree.count == tick:
            clock.t += seconds
            return True
        return False
    return hold


def test_a_pause_does_not_count_against_the_time_limit():
    # an operator's ten-minute pause on a real cell must not end a run limited to 30 s of run time
    clock = FakeWallClock()
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.TickCounter("T", duration=100,
                                                                        completion_status=Status.SUCCESS))
    result = Runner(tree, clock, rate_hz=10, max_time_s=30.0, hold=_pause_before_tick(clock, tree, 5, 600.0)).run()
    assert result.outcome == "success" and result.ticks == 101


def test_the_time_limit_still_counts_the_time_run():
    clock = FakeWallClock()
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.Running("R"))
    result = Runner(tree, clock, rate_hz=10, max_time_s=3.0, hold=_pause_before_tick(clock, tree, 5, 600.0)).run()
    assert result.outcome == "time_limit" and result.ticks == 31  # 3 s of ticks, the pause aside
