"""The runner: one clock, rate, time limit, and halting that stops running behaviours."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import py_trees
from py_trees.common import Status

from screwdrive.devices.clock import VirtualClock, WallClock
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.run.runner import Runner


class Recorder(py_trees.behaviour.Behaviour):
    """RUNNING forever; records terminate() calls (where a real leaf stops its device)."""

    def __init__(self):
        super().__init__("Recorder")
        self.terminated: list[Status] = []

    def update(self):
        return Status.RUNNING

    def terminate(self, new_status):
        self.terminated.append(new_status)


def test_virtual_clock_advances_one_period_per_tick():
    clock = VirtualClock()
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.TickCounter("T", duration=9,
                                                                        completion_status=Status.SUCCESS))
    result = Runner(tree, clock, rate_hz=10).run()
    assert result.outcome == "success" and result.ticks == 10
    assert abs(result.time_s - 0.9) < 1e-9  # nine sleeps of 0.1 s between ten ticks


def test_time_limit_halts_running_behaviours():
    leaf = Recorder()
    result = Runner(py_trees.trees.BehaviourTree(leaf), VirtualClock(), rate_hz=20, max_time_s=2.0).run()
    assert result.outcome == "time_limit" and Exit.for_run(result) == 1
    assert result.time_s <= 2.0 + 1e-9 and result.ticks == 41  # ticks at 0, 0.05, ..., 2.0
    assert Status.INVALID in leaf.terminated


def test_stop_request_halts_and_reports_the_signal():
    leaf = Recorder()
    runner = Runner(py_trees.trees.BehaviourTree(leaf), VirtualClock(), rate_hz=20)
    runner.post_tick.append(lambda tree: runner.stop.request("SIGTERM") if tree.count >= 3 else None)
    result = runner.run()
    assert result.outcome == "interrupted" and Exit.for_run(result) == 128 + signal.SIGTERM
    assert leaf.terminated == [Status.INVALID]


def test_failure_reason_names_the_failed_node():
    class Fails(py_trees.behaviour.Behaviour):
        def update(self):
            self.feedback_message = "gripper open"
            return Status.FAILURE

    root = py_trees.composites.Sequence("Cycle", memory=True, children=[Fails("Check gripper")])
    result = Runner(py_trees.trees.BehaviourTree(root), VirtualClock()).run()
    assert result.outcome == "failure" and result.message == "Cycle/Check gripper: gripper open"


def test_wall_clock_holds_the_rate():
    tree = py_trees.trees.BehaviourTree(py_trees.behaviours.TickCounter("T", duration=4,
                                                                        completion_status=Status.SUCCESS))
    t0 = time.monotonic()
    result = Runner(tree, WallClock(), rate_hz=50).run()
    assert result.ticks == 5 and time.monotonic() - t0 >= 4 / 50 - 1e-3


def test_sigterm_to_the_cli_stops_the_tree_and_exits_nonzero(tmp_path):
    from screwdrive.trees import trees_root

    sim = (trees_root() / "cells" / "sim.yaml").read_text()
    (tmp_path / "cell.yaml").write_text(sim.replace("clock: auto", "clock: wall").replace(
        "part: ../parts/", f"part: {trees_root()}/parts/"))
    tree = tmp_path / "v.yaml"
    tree.write_text(textwrap.dedent("""
        variant: forever
        cell: cell.yaml
        tree: {wait: {seconds: 600}}
        """))
    proc = subprocess.Popen([sys.executable, "-m", "screwdrive.executive.cli", "run", str(tree), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    line = proc.stderr.readline()  # the first progress line: the tree is ticking
    assert "RUNNING" in line
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 128 + signal.SIGTERM
    assert json.loads(out)["status"] == "interrupted"
    assert "halted by SIGTERM" in err and "Traceback" not in err


def test_shipped_scenario_and_cell_names_resolve_without_their_folder():
    from screwdrive.executive.run.session import resolve_tree_path
    from screwdrive.trees import trees_root

    assert resolve_tree_path("nok_retry", "scenarios") == trees_root() / "scenarios" / "nok_retry.yaml"
    assert resolve_tree_path("scenarios/nok_retry", "scenarios") == trees_root() / "scenarios" / "nok_retry.yaml"
    assert resolve_tree_path("emulated", "cells") == trees_root() / "cells" / "emulated.yaml"
    assert resolve_tree_path("cells/emulated") == trees_root() / "cells" / "emulated.yaml"
