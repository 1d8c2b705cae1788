"""``screwdrive campaign TREE [--out DIR]``: N seeded twin cycles -> the paper's Tables 1-3, Fig. 8,
Sec. 6.4. Exit 0 when the campaign completes (targets missed or not: the report says)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from screwdrive.executive.cli.args import positive_int
from screwdrive.executive.cli.args import seed as seed_arg
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.cli.studies.common import (
    INPUT_ERRORS,
    add_executor_argument,
    executor_problem,
    fail,
    resolve_tree,
)


def run(args: argparse.Namespace) -> int:
    from screwdrive.executive.studies import campaign
    from screwdrive.executive.studies import report as campaign_report

    if (e := resolve_tree(args)) or args.cycles < 2 or args.jobs < 1:
        return fail(e or "--cycles must be >= 2 (repeatability needs two attempts), --jobs >= 1")
    if e := executor_problem(args):
        return fail(e)
    stream = None if args.quiet else sys.stderr
    if args.out is None:
        args.out = str(Path("runs") / f"campaign-{Path(args.tree).stem}-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        rep, per = campaign.run_campaign(args.tree, args.cycles, args.seed, args.jobs, args.baseline, args.cell,
                                         stream=stream, executor=args.executor)
        if args.attribute:
            att = campaign.attribute(args.tree, args.attribute_cycles or args.cycles, args.seed, args.jobs,
                                     args.cell, stream=stream, executor=args.executor)
            rep["attribution"] = att
            rep["dominant_source"] = att["dominant"]
        files = campaign_report.write(rep, per, Path(args.out))
    except INPUT_ERRORS as exc:
        return fail(f"{type(exc).__name__}: {exc}")
    print(f"{rep['cycles']} cycles, {rep['successes']}/{rep['insertions']} tightenings OK "
          f"({rep['holes_ok']}/{rep['holes_planned']} holes), wall {rep['wall_s']:.1f} s{_ran_on(rep)} -> "
          f"{args.out}: " + ", ".join(files))
    for m in campaign_report.targets_check(rep):
        print(f"  target missed: {m}")
    return Exit.OK


def _ran_on(rep: dict) -> str:
    """`` on ray (2 retried)``: where the cycles ran, when not on the local pool."""
    if rep.get("executor", "local") == "local":
        return ""
    extra = [f"{rep[k]} {k}" for k in ("retried", "lost") if rep.get(k)]
    return f" on {rep['executor']}" + (f" ({', '.join(extra)})" if extra else "")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("campaign", help="N seeded twin cycles -> the paper's Tables 1-3, Fig. 8, Sec. 6.4",
                              description="Run N full cycles on the twin, each with a fresh placement and "
                                          "docking error, and write DIR/report.json, report.md and plots.")
    p.add_argument("tree")
    p.add_argument("--cycles", type=positive_int, default=50)
    p.add_argument("--seed", type=seed_arg, default=0, help="first seed (cycles use seed..seed+N-1)")
    p.add_argument("--out", default=None,
                   help="output directory (default: runs/campaign-TREE-YYYYMMDD-HHMMSS, as run puts its runs)")
    p.add_argument("--baseline", choices=["paper"], default=None, help="also run the paper's methods, same seeds")
    p.add_argument("--jobs", type=positive_int, default=1, help="processes (default 1)")
    add_executor_argument(p)
    p.add_argument("--cell", default=None, help="cell file (default: the tree's / the twin)")
    p.add_argument("--attribute", action="store_true",
                   help="error budget: repeat with one noise source on at a time")
    p.add_argument("--attribute-cycles", type=positive_int, default=None, help="cycles per source (default: --cycles)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
