"""Executors: ``--executor`` parsing and checks, what is shipped to Ray workers, the local pool's
order; on a local Ray instance (2 CPUs): the same 20-cycle campaign report as the local pool, a
scenario matrix, and a worker killed mid-run whose cycle is re-run and counted."""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time

import pytest

from screwdrive.executive.cli.main import main as cli_main
from screwdrive.executive.studies import campaign, executors
from screwdrive.executive.studies.executors import LOCAL, Executor, ExecutorError, parse_executor, plan_shipment
from screwdrive.trees import trees_root

TREE = str(trees_root() / "assembly_object_1.yaml")
RAY = Executor("ray")

#: Figures that hold the wall clock (this process's compute time), not the seed: never compared.
WALL = {"wall_s", "executor", "station_compute_ms", "station_branch_s", "parallel_saving_s"}


def _seeded(d):
    """``d`` without its wall-clock figures, recursively."""
    if isinstance(d, dict):
        return {k: _seeded(v) for k, v in d.items() if k not in WALL}
    if isinstance(d, list):
        return [_seeded(v) for v in d]
    return d


# ------------------------------------------------------------------------------ no Ray needed

def test_parse_executor():
    assert parse_executor("local") == LOCAL
    assert parse_executor("ray") == Executor("ray", None)
    assert parse_executor("ray:head:6379") == Executor("ray", "head:6379")
    assert parse_executor("ray:ray://head:10001").address == "ray://head:10001"
    assert parse_executor("ray:head:6379").label == "ray:head:6379"
    for bad in ("", "dask", "local:x", "ray:", "RAY"):
        with pytest.raises(ExecutorError, match="executor"):
            parse_executor(bad)


def test_a_bad_executor_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli_main(["campaign", TREE, "--out", str(tmp_path), "--executor", "dask"])
    assert e.value.code == 2 and "expected local, ray or ray:ADDRESS" in capsys.readouterr().err


def test_ray_without_ray_installed_is_one_clear_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    scen = str(trees_root() / "scenarios" / "nok_retry.yaml")
    for argv in (["campaign", TREE, "--cycles", "2", "--out", str(tmp_path / "c"), "--executor", "ray"],
                 ["capability", TREE, "--cycles", "2", "--out", str(tmp_path / "k"), "--executor", "ray:h:6379"],
                 ["test", TREE, "--scenarios", scen, "--executor", "ray"],
                 ["bench", "executors", "--cycles", "2"]):
        assert cli_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "needs Ray" in err[0] and "screwdrive[cluster]" in err[0], err
    assert not (tmp_path / "c").exists()


def test_shipped_files_go_by_name_own_files_in_the_working_dir(tmp_path):
    own = tmp_path / "variants" / "mine.yaml"
    cell = tmp_path / "cells" / "line3.yaml"
    for f in (own, cell):
        f.parent.mkdir(parents=True)
        f.write_text("x: 1\n")
    ship = plan_shipment(RAY, [TREE, str(own), str(cell), None, "cells/emulated"])
    assert ship.portable(TREE) == "assembly_object_1.yaml"  # every worker has its own installed copy
    assert ship.working_dir == str(tmp_path.resolve())
    assert ship.portable(str(own)) == "variants/mine.yaml" and ship.portable(str(cell)) == "cells/line3.yaml"
    assert ship.portable("cells/emulated") == "cells/emulated" and ship.portable(None) is None
    assert plan_shipment(RAY, [TREE]).working_dir is None
    local = plan_shipment(LOCAL, [TREE, str(own)])  # the local pool shares this file system
    assert local.working_dir is None and local.portable(str(own)) == str(own)


def _square(x: int) -> int:
    time.sleep(0.05 * (x % 3))  # finish out of order
    return x * x


def test_local_pool_returns_results_in_item_order():
    seen: list[int] = []
    ran = executors.run_tasks(_square, list(range(7)), jobs=2, on_lost=lambda i, r: -1,
                              on_done=lambda n, total, i, r: seen.append(n), start_method="fork")
    assert ran.results == [x * x for x in range(7)] and seen == list(range(1, 8))
    assert ran.stats.executor == "local" and ran.stats.retried == 0 and ran.stats.workers == 2


# ------------------------------------------------------------------------------ on a local Ray instance

@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install '.[cluster]')")
    ray.init(num_cpus=2, address="local", include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def local_campaign():
    rep, per = campaign.run_campaign(TREE, 20, seed=0, jobs=2, stream=None)
    return rep, per


@pytest.mark.slow
def test_a_20_cycle_campaign_on_ray_gives_the_local_pools_report(ray_instance, local_campaign):
    rep_local, per_local = local_campaign
    rep_ray, per_ray = campaign.run_campaign(TREE, 20, seed=0, jobs=2, stream=None, executor=RAY)
    assert rep_ray["executor"] == "ray" and rep_local["executor"] == "local"
    assert rep_ray["retried"] == 0 and rep_ray["lost"] == 0
    assert rep_ray["seeds"] == list(range(20)) and rep_ray["cycles"] == 20
    assert _seeded(per_ray) == _seeded(per_local)  # every cycle, every attempt, in seed order
    assert _seeded(rep_ray) == _seeded(rep_local)  # every figure, per-hole accuracy and repeatability too


@pytest.mark.slow
def test_a_matrix_on_ray_gives_the_local_results(ray_instance):
    from screwdrive.executive.testing import matrix

    scen = [trees_root() / "scenarios" / "nok_retry.yaml", trees_root() / "scenarios" / "base_stop_docking.yaml"]
    here = matrix.run_matrix(TREE, scen, [0, 1], jobs=2)
    ran = matrix.matrix_run(TREE, scen, [0, 1], jobs=2, executor=RAY)
    assert ran.stats.executor == "ray" and ran.stats.tasks == 4
    assert [c["file"] for c in ran.results] == [str(s) for s in scen for _ in (0, 1)]  # as the caller named them
    assert _seeded(ran.results) == _seeded(here) and all(c["passed"] for c in ran.results)


@pytest.mark.slow
def test_a_task_whose_worker_dies_on_every_try_is_lost_not_a_crash(ray_instance):
    ran = executors.run_tasks(os._exit, [3], executor=RAY, on_lost=lambda item, why: f"lost {item}: {why}")
    assert ran.results[0].startswith(f"lost 3: lost on Ray after {executors.RETRIES} retries"), ran.results
    assert ran.stats.lost == 1 and ran.stats.retried == 1 and ran.stats.tasks == 1


@pytest.mark.slow
def test_bench_executors_prints_both_walls_and_agreement(ray_instance, capsys):
    import json

    assert cli_main(["bench", "executors", "--cycles", "2", "--jobs", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["same_results"] is True and out["cycles"] == 2 and out["ray_retried"] == 0
    assert out["local_s"] > 0 and out["ray_s"] > 0
    assert out["overhead_per_cycle_ms"] == pytest.approx(1000 * (out["ray_s"] - out["local_s"]) / 2)


def _running_ray_tasks() -> list[int]:
    """Pids of this test's Ray workers that are running a task now (Ray titles them ray::_ray_task)."""
    import psutil

    out = []
    for p in psutil.Process(os.getpid()).children(recursive=True):
        try:
            if " ".join(p.cmdline()).startswith("ray::_ray_task"):
                out.append(p.pid)
        except psutil.Error:
            continue
    return out


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_the_report_counts_it(ray_instance, local_campaign):
    _, per_local = local_campaign
    got: dict = {}

    def run():
        got["rep"], got["per"] = campaign.run_campaign(TREE, 4, seed=0, jobs=2, stream=None, executor=RAY)

    worker = threading.Thread(target=run)
    worker.start()
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and worker.is_alive() and time.monotonic() < deadline:
        pids = _running_ray_tasks()
        if pids:
            time.sleep(1.0)  # well into its cycle
            if pids[0] in _running_ray_tasks():
                os.kill(pids[0], signal.SIGKILL)
                killed = pids[0]
        time.sleep(0.1)
    worker.join(timeout=600)
    assert killed is not None, "no Ray worker was seen running a cycle"
    rep = got["rep"]
    assert rep["retried"] >= 1 and rep["lost"] == 0, rep
    assert rep["cycles"] == 4 and rep["statuses"] == {"success": 4}
    from screwdrive.executive.studies import report

    assert f"on ray, {rep['retried']} cycle(s) retried after a lost worker" in report.markdown(rep)
    # the re-run cycle is the same cycle: its seed decides it, not the worker it ran on
    assert _seeded(got["per"]["default"]) == _seeded(per_local["default"][:4])


def test_the_summary_line_names_a_ray_run_and_its_retries():
    from screwdrive.executive.cli.studies.campaign import _ran_on

    assert _ran_on({"executor": "local"}) == ""
    assert _ran_on({"executor": "ray:head:6379", "retried": 2, "lost": 0}) == " on ray:head:6379 (2 retried)"
