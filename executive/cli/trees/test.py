"""``screwdrive test TREE --scenarios DIR [--seeds 1-50] [--jobs K] [--junit PATH]``: a scenario
matrix on the twin.

Every scenario file (a folder's ``*.yaml``, or files) runs with every seed; each run is compared
with the scenario's ``expect:`` block (``screwdrive.executive.testing.assertions.failures``; no ``expect:`` means
success with every hole OK; no double screw and no motion during a stop are always checked).
Prints a table, one row per scenario with a mark per seed and the first failing reason; exit 0
if every run passed, 1 if any failed, 2 for invalid input (tree or scenario file, arguments).

Also runnable as ``python -m screwdrive.executive.cli.trees.test TREE --scenarios DIR ...``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_INVALID = 0, 1, 2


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
    return [p for p in out if not (p.resolve() in seen or seen.add(p.resolve()))]


def run_case(tree: str, scenario: str, seed: int, overrides: dict | None = None, cell: str | None = None,
             max_time_s: float = 900.0) -> dict[str, Any]:
    """One run of the matrix, as a plain (picklable, JSON-able) dict; never raises."""
    from screwdrive.devices.sim.scenario import load_scenario
    from screwdrive.executive.testing.assertions import failures
    from screwdrive.executive.testing.harness import run_tree

    t0 = time.perf_counter()
    name = Path(scenario).stem
    try:
        sc = load_scenario(scenario)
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


def run_matrix(tree: str, scenarios: Sequence[str | Path], seeds: Sequence[int], *, jobs: int = 1,
               overrides: dict | None = None, cell: str | None = None, max_time_s: float = 900.0,
               progress=None) -> list[dict[str, Any]]:
    """Every (scenario, seed) through ``run_case``, on ``jobs`` processes; results in matrix order.
    ``progress(done, total, case)`` is called as each run finishes."""
    work = [(str(tree), str(sc), seed, overrides, cell, max_time_s) for sc in scenarios for seed in seeds]
    results: list[dict] = []
    if jobs <= 1 or len(work) <= 1:
        for i, job in enumerate(work, 1):
            results.append(_run_star(job))
            if progress:
                progress(i, len(work), results[-1])
    else:
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        with ctx.Pool(min(jobs, len(work))) as pool:
            for i, case in enumerate(pool.imap_unordered(_run_star, work), 1):
                results.append(case)
                if progress:
                    progress(i, len(work), case)
    order = {(str(sc), seed): k for k, (_, sc, seed, *_rest) in enumerate(work)}
    return sorted(results, key=lambda c: order[(c["file"], c["seed"])])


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


def cmd_test(args: argparse.Namespace) -> int:
    from screwdrive.devices.sim.scenario import load_scenario
    from screwdrive.executive.run.session import resolve_tree_path
    from screwdrive.executive.testing.harness import parse_seeds
    from screwdrive.executive.tree.loader import load_variant, parse_override
    from screwdrive.spec.schema import SpecError

    err = sys.stderr
    try:
        seeds = parse_seeds(args.seeds)
        overrides = dict(parse_override(t) for t in args.set or ())
        files = scenario_files(args.scenarios)
        if args.jobs < 1:
            raise ValueError("--jobs must be >= 1")
    except ValueError as exc:
        print(f"screwdrive test: {exc}", file=err)
        return EXIT_INVALID
    tree = str(resolve_tree_path(args.tree))
    problems = []
    for check in [lambda: load_variant(tree, overrides)] + [lambda f=f: load_scenario(f) for f in files]:
        try:
            check()
        except SpecError as exc:
            problems.append(str(exc))
    if problems:  # every bad file at once, path:line:col
        print("\n".join(problems), file=err)
        return EXIT_INVALID
    jobs = args.jobs
    print(f"screwdrive test {args.tree}: {len(files)} scenario(s) x {len(seeds)} seed(s) ({seed_label(seeds)}), "
          f"{len(files) * len(seeds)} runs, {jobs} job(s)", file=err)

    def progress(done: int, total: int, c: dict) -> None:
        if not args.quiet:
            verdict = "pass" if c["passed"] else f"FAIL {c['reason']}"
            print(f"[{done:>{len(str(total))}}/{total}] {c['scenario']} seed {c['seed']}: {c['status']}, "
                  f"{c['time_s']:.1f} s ({c['wall_s']:.1f} s wall) {verdict}", file=err)

    t0 = time.perf_counter()
    results = run_matrix(tree, files, seeds, jobs=jobs, overrides=overrides or None, cell=args.cell,
                         max_time_s=args.max_time, progress=progress)
    wall = time.perf_counter() - t0
    n_bad = sum(1 for c in results if not c["passed"])
    scen_bad = len({c["scenario"] for c in results if not c["passed"]})
    scen_all = len({c["scenario"] for c in results})
    if args.json:
        print(json.dumps({"tree": tree, "seeds": seeds, "wall_s": round(wall, 3), "runs": results}))
    else:
        print(table(results, seeds))
        bad = {}
        for c in results:
            if not c["passed"]:
                bad.setdefault(c["scenario"], c)
        if bad:
            print("first failure of each failing scenario:")
            for name, c in bad.items():
                print(f"  {name} seed {c['seed']}: " + "; ".join(c["reasons"]))
        print(f"{'FAILED' if n_bad else 'passed'}: {len(results) - n_bad} of {len(results)} runs passed, "
              f"{scen_all - scen_bad} of {scen_all} scenarios on every seed ({wall:.1f} s wall, {jobs} job(s))")
    if args.junit:
        write_junit(args.junit, args.tree, results, wall)
        print(f"junit: {args.junit}", file=err)
    return EXIT_FAILED if n_bad else EXIT_OK


def configure(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("tree", metavar="TREE", help="variant tree file (a path, or a shipped name)")
    p.add_argument("--scenarios", action="append", metavar="DIR|FILE",
                   help="scenario folder (its *.yaml) or file; repeatable (default: the shipped trees/scenarios)")
    p.add_argument("--seeds", default="0", metavar="LIST",
                   help="seeds: N, N-M, or a comma-separated mix like 1-20,25 (default 0)")
    p.add_argument("--jobs", "-j", type=int, default=1, metavar="K", help="parallel runs (processes; default 1)")
    p.add_argument("--junit", metavar="PATH", help="also write a JUnit XML report there (for CI)")
    p.add_argument("--cell", metavar="CELL", help="cell file (default: the tree's own, i.e. the twin)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a tree parameter (repeatable)")
    p.add_argument("--max-time", type=float, default=900.0, metavar="S",
                   help="virtual-time limit of each run (default 900)")
    p.add_argument("--json", action="store_true", help="print every run as one JSON object instead of the table")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_test)
    return p


DESCRIPTION = ("Run a variant tree against a scenario matrix on the twin (every scenario x every seed) and "
               "print pass/fail per scenario and seed with the first failing reason. A scenario's `expect:` "
               "says what must happen (default: success, every hole OK). Exit 1 if any run fails.")


def add_parser(sub) -> None:
    configure(sub.add_parser("test", help="run a scenario matrix against a tree (pass/fail table, --junit)",
                             description=DESCRIPTION,
                             epilog="exit status: 0 every run passed, 1 a run failed, 2 invalid input"))


def main(argv: Sequence[str] | None = None) -> int:
    parser = configure(argparse.ArgumentParser(prog="screwdrive test", description=DESCRIPTION))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
