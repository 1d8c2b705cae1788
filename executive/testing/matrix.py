"""A scenario matrix on the twin: every scenario file with every seed, each run judged by the
scenario's ``expect:`` block (``assertions.failures``), on one process or a pool; JUnit output."""

from __future__ import annotations

import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from screwdrive.executive.studies.executors import Executor, TaskRun


def scenario_files(args: Sequence[str] | None) -> list[Path]:
    """Folders (their ``*.yaml``, sorted) and files, in order, without repeats; shipped names work."""
    from screwdrive.executive.run.session import resolve_tree_path
    from screwdrive.trees import trees_root

    out: list[Path] = []
    for arg in args or [str(trees_root() / "scenarios")]:
        p = Path(arg)
        if not p.exists():
            p = resolve_tree_path(arg)
        if p.is_dir():
            found = sorted(p.glob("*.yaml")) + sorted(p.glob("*.yml"))
            if not found:
                raise ValueError(f"{arg}: no scenario files (*.yaml) in this folder")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise ValueError(f"{arg}: no such scenario file or folder")
    seen: set[Path] = set()
    unique: list[Path] = []
    for p in out:  # the first of each file, however it was named
        resolved = p.resolve()
        if resolved not in seen:
            seen.add(resolved)
            unique.append(p)
    return unique


def run_case(tree: str, scenario: str, seed: int, overrides: dict | None = None, cell: str | None = None,
             max_time_s: float = 900.0) -> dict[str, Any]:
    """One run of the matrix, as a plain (picklable, JSON-able) dict; never raises."""
    from screwdrive.devices.sim.scenario import load_scenario
    from screwdrive.executive.run.session import resolve_tree_path
    from screwdrive.executive.testing.assertions import failures
    from screwdrive.executive.testing.harness import run_tree

    t0 = time.perf_counter()
    name = Path(scenario).stem
    try:
        sc = load_scenario(resolve_tree_path(scenario))  # a shipped name on a Ray worker
        name = sc.name or name
        with tempfile.TemporaryDirectory(prefix="screwdrive-test-") as tmp:
            r = run_tree(tree, cell=cell, seed=seed, scenario=sc, overrides=overrides, journal=":memory:",
                         max_time_s=max_time_s, out_dir=tmp)
        reasons = failures(r)
        return {"scenario": name, "file": str(scenario), "seed": seed, "status": r.status, "passed": not reasons,
                "reason": reasons[0] if reasons else "", "reasons": reasons, "explain": r.explain(),
                "time_s": round(r.time_s, 3), "ticks": r.ticks, "wall_s": round(time.perf_counter() - t0, 3)}
    except Exception as exc:  # one broken run must not take the matrix down
        return {"scenario": name, "file": str(scenario), "seed": seed, "status": "error", "passed": False,
                "reason": f"error: {type(exc).__name__}: {exc}".splitlines()[0], "reasons": [str(exc)],
                "explain": "", "time_s": 0.0, "ticks": 0, "wall_s": round(time.perf_counter() - t0, 3)}


def _run_star(job: tuple) -> dict[str, Any]:
    return run_case(*job)


def _lost_case(job: tuple, reason: str) -> dict[str, Any]:
    """A run its executor could not carry out (a Ray worker lost on every try): an error case."""
    return {"scenario": Path(job[1]).stem, "file": str(job[1]), "seed": job[2], "status": "error", "passed": False,
            "reason": f"error: {reason}", "reasons": [reason], "explain": "", "time_s": 0.0, "ticks": 0,
            "wall_s": 0.0}


def run_matrix(tree: str, scenarios: Sequence[str | Path], seeds: Sequence[int], *, jobs: int = 1,
               overrides: dict | None = None, cell: str | None = None, max_time_s: float = 900.0,
               progress: Callable[[int, int, dict[str, Any]], None] | None = None,
               executor: Executor | None = None) -> list[dict[str, Any]]:
    """Every (scenario, seed) through ``run_case``, on ``jobs`` processes or ``executor``; results in
    matrix order. ``progress(done, total, case)`` is called as each run finishes."""
    return matrix_run(tree, scenarios, seeds, jobs=jobs, overrides=overrides, cell=cell, max_time_s=max_time_s,
                      progress=progress, executor=executor).results


def matrix_run(tree: str, scenarios: Sequence[str | Path], seeds: Sequence[int], *, jobs: int = 1,
               overrides: dict | None = None, cell: str | None = None, max_time_s: float = 900.0,
               progress: Callable[[int, int, dict[str, Any]], None] | None = None,
               executor: Executor | None = None) -> TaskRun:
    """``run_matrix`` with how the runs ran (executor, workers, retried and lost runs)."""
    from screwdrive.executive.studies import executors

    executor = executor or executors.LOCAL
    work = [(str(tree), str(sc), seed, overrides, cell, max_time_s) for sc in scenarios for seed in seeds]
    ship = executors.plan_shipment(executor, [str(tree), cell, *map(str, scenarios)])
    sent = [(ship.portable(t), ship.portable(sc), seed, ov, ship.portable(c), mt) for t, sc, seed, ov, c, mt in work]

    def done(n: int, total: int, i: int, case: dict[str, Any]) -> None:
        case["file"] = work[i][1]  # the scenario as the caller named it, not as it was shipped
        if progress:
            progress(n, total, case)

    # fork keeps the pool's start-up cheap where it exists (a matrix is many short runs)
    return executors.run_tasks(_run_star, sent, jobs=jobs, executor=executor, on_lost=_lost_case, on_done=done,
                               start_method="fork", working_dir=ship.working_dir)


def seed_label(seeds: Sequence[int]) -> str:
    if list(seeds) == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 1:
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


def table(results: list[dict], seeds: Sequence[int], width: int = 150) -> str:
    """One row per scenario: passed/run, a mark per seed (. pass, F fail, E error), first failure."""
    rows: dict[str, list[dict]] = {}
    for c in results:
        rows.setdefault(c["scenario"], []).append(c)
    w = max([len("scenario")] + [len(s) for s in rows])
    marks_w = max(len(seeds), len("seeds " + seed_label(seeds)))
    lines = [f"{'scenario':<{w}}  {'passed':>7}  {('seeds ' + seed_label(seeds)):<{marks_w}}  first failure"]
    for name, cases in rows.items():
        marks = "".join("." if c["passed"] else ("E" if c["status"] == "error" else "F") for c in cases)
        bad = [c for c in cases if not c["passed"]]
        first = f"seed {bad[0]['seed']}: {bad[0]['reason']}" if bad else ""
        room = max(20, width - (w + 7 + marks_w + 6))
        if len(first) > room:
            first = first[:room - 1] + "…"
        passed = f"{len(cases) - len(bad)}/{len(cases)}"
        lines.append(f"{name:<{w}}  {passed:>7}  {marks:<{marks_w}}  {first}".rstrip())
    return "\n".join(lines)


def write_junit(path: str | Path, tree: str, results: list[dict], wall_s: float) -> None:
    """A JUnit XML report: one testsuite, one testcase per (scenario, seed)."""
    failed = sum(1 for c in results if not c["passed"] and c["status"] != "error")
    errors = sum(1 for c in results if c["status"] == "error")
    suite = ET.Element("testsuite", name=f"screwdrive test {tree}", tests=str(len(results)), failures=str(failed),
                       errors=str(errors), skipped="0", time=f"{wall_s:.3f}")
    variant = Path(tree).stem
    for c in results:
        case = ET.SubElement(suite, "testcase", classname=f"screwdrive.{variant}.{c['scenario']}",
                             name=f"{c['scenario']}[seed={c['seed']}]", time=f"{c['wall_s']:.3f}")
        if not c["passed"]:
            tag = "error" if c["status"] == "error" else "failure"
            el = ET.SubElement(case, tag, message=c["reason"], type=tag)
            el.text = "\n".join(c["reasons"]) + (f"\n\n{c['explain']}" if c["explain"] else "")
        props = ET.SubElement(case, "system-out")
        props.text = f"status {c['status']}, {c['time_s']} s virtual, {c['ticks']} ticks, scenario file {c['file']}"
    root = ET.Element("testsuites", tests=str(len(results)), failures=str(failed), errors=str(errors),
                      time=f"{wall_s:.3f}")
    root.append(suite)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
