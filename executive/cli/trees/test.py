"""``screwdrive test TREE --scenarios DIR [--seeds 1-50] [--jobs K] [--junit PATH]``: a scenario
matrix on the twin.

Every scenario file (a folder's ``*.yaml``, or files) runs with every seed; each run is compared
with the scenario's ``expect:`` block (``screwdrive.executive.testing.assertions.failures``; no ``expect:`` means
success with every hole OK; no double screw and no motion during a stop are always checked).
Prints a table, one row per scenario with a mark per seed and the first failing reason; exit 0
if every run passed, 1 if any failed, 2 for invalid input (tree or scenario file, arguments).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from screwdrive.executive.cli.args import positive_float, positive_int
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.cli.studies.common import add_executor_argument, executor_problem
from screwdrive.executive.testing.matrix import matrix_run, scenario_files, seed_label, table, write_junit


def run(args: argparse.Namespace) -> int:
    from screwdrive.devices.sim.scenario import load_scenario
    from screwdrive.executive.run.session import resolve_tree_path
    from screwdrive.executive.studies.executors import ExecutorError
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
        if e := executor_problem(args):
            raise ValueError(e)
    except ValueError as exc:
        print(f"screwdrive test: {exc}", file=err)
        return Exit.INVALID
    tree = str(resolve_tree_path(args.tree))
    problems = []
    for check in [lambda: load_variant(tree, overrides)] + [lambda f=f: load_scenario(f) for f in files]:
        try:
            check()
        except SpecError as exc:
            problems.append(str(exc))
    if problems:  # every bad file at once, path:line:col
        print("\n".join(problems), file=err)
        return Exit.INVALID
    jobs = args.jobs
    print(f"screwdrive test {args.tree}: {len(files)} scenario(s) x {len(seeds)} seed(s) ({seed_label(seeds)}), "
          f"{len(files) * len(seeds)} runs, {jobs} job(s)" + _on(args.executor.label), file=err)

    def progress(done: int, total: int, c: dict) -> None:
        if not args.quiet:
            verdict = "pass" if c["passed"] else f"FAIL {c['reason']}"
            print(f"[{done:>{len(str(total))}}/{total}] {c['scenario']} seed {c['seed']}: {c['status']}, "
                  f"{c['time_s']:.1f} s ({c['wall_s']:.1f} s wall) {verdict}", file=err)

    t0 = time.perf_counter()
    try:
        ran = matrix_run(tree, files, seeds, jobs=jobs, overrides=overrides or None, cell=args.cell,
                         max_time_s=args.max_time, progress=progress, executor=args.executor)
    except ExecutorError as exc:  # a cluster that cannot be reached
        print(f"screwdrive test: {exc}", file=err)
        return Exit.INVALID
    results, stats = ran.results, ran.stats
    wall = time.perf_counter() - t0
    retried = f", {stats.retried} retried after a lost worker" if stats.retried else ""
    retried += f", {stats.lost} lost" if stats.lost else ""
    n_bad = sum(1 for c in results if not c["passed"])
    scen_bad = len({c["scenario"] for c in results if not c["passed"]})
    scen_all = len({c["scenario"] for c in results})
    if args.json:
        print(json.dumps({"tree": tree, "seeds": seeds, "wall_s": round(wall, 3), "executor": stats.executor,
                          "retried": stats.retried, "lost": stats.lost, "runs": results}))
    else:
        print(table(results, seeds))
        bad: dict[str, dict[str, Any]] = {}
        for c in results:
            if not c["passed"]:
                bad.setdefault(c["scenario"], c)
        if bad:
            print("first failure of each failing scenario:")
            for name, c in bad.items():
                print(f"  {name} seed {c['seed']}: " + "; ".join(c["reasons"]))
        print(f"{'FAILED' if n_bad else 'passed'}: {len(results) - n_bad} of {len(results)} runs passed, "
              f"{scen_all - scen_bad} of {scen_all} scenarios on every seed ({wall:.1f} s wall, {jobs} job(s)"
              f"{_on(stats.executor)}{retried})")
    if args.junit:
        write_junit(args.junit, args.tree, results, wall)
        print(f"junit: {args.junit}", file=err)
    return Exit.FAILED if n_bad else Exit.OK


def _on(label: str) -> str:
    return "" if label == "local" else f" on {label}"


def configure(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("tree", metavar="TREE", help="variant tree file (a path, or a shipped name)")
    p.add_argument("--scenarios", action="append", metavar="DIR|FILE",
                   help="scenario folder (its *.yaml) or file; repeatable (default: the shipped trees/scenarios)")
    p.add_argument("--seeds", default="0", metavar="LIST",
                   help="seeds: N, N-M, or a comma-separated mix like 1-20,25 (default 0)")
    p.add_argument("--jobs", "-j", type=positive_int, default=1, metavar="K",
                   help="parallel runs (processes; default 1)")
    add_executor_argument(p)
    p.add_argument("--junit", metavar="PATH", help="also write a JUnit XML report there (for CI)")
    p.add_argument("--cell", metavar="CELL", help="cell file (default: the tree's own, i.e. the twin)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a tree parameter (repeatable)")
    p.add_argument("--max-time", type=positive_float, default=900.0, metavar="S",
                   help="virtual-time limit of each run (default 900)")
    p.add_argument("--json", action="store_true", help="print every run as one JSON object instead of the table")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)
    return p


DESCRIPTION = ("Run a variant tree against a scenario matrix on the twin (every scenario x every seed) and "
               "print pass/fail per scenario and seed with the first failing reason. A scenario's `expect:` "
               "says what must happen (default: success, every hole OK). Exit 1 if any run fails.")


def add_parser(sub: argparse._SubParsersAction) -> None:
    configure(sub.add_parser("test", help="run a scenario matrix against a tree (pass/fail table, --junit)",
                             description=DESCRIPTION,
                             epilog="exit status: 0 every run passed, 1 a run failed, 2 invalid input, "
                                    "70 internal error"))
