"""``screwdrive capability TREE --out DIR``: predicted insertion success per screw size and ISO 273
fit, from the true contacts of twin cycles (eq. 25 with the chamfer)."""

from __future__ import annotations

import argparse
import json
import sys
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
    from screwdrive.perception.part import FITS, ISO_273_CLEARANCE_MM

    if e := resolve_tree(args) or executor_problem(args):
        return fail(e)
    screws = [s.strip() for s in args.screws.split(",") if s.strip()]
    fits = [f.strip() for f in args.fits.split(",") if f.strip()]
    bad = [s for s in screws if s not in ISO_273_CLEARANCE_MM] + [f for f in fits if f not in FITS]
    if bad or not screws or not fits:
        return fail(f"unknown screw size / fit: {', '.join(bad) or '(none given)'}; sizes "
                    f"{', '.join(ISO_273_CLEARANCE_MM)}, fits {', '.join(FITS)}")
    try:
        part = campaign.load_part_for(args.tree, args.cell)
        ran_on: dict = {}
        if args.from_campaign:
            cycles = json.loads((Path(args.from_campaign) / "cycles.json").read_text())
            cs = next(iter(cycles.values()))
        else:
            specs = [campaign.CycleSpec(args.tree, s, "default", args.cell) for s in
                     range(args.seed, args.seed + args.cycles)]
            ran = campaign.cycle_run(specs, args.jobs, "capability", None if args.quiet else sys.stderr,
                                     executor=args.executor)
            cs, ran_on = ran.results, {k: v for k, v in ran.stats.as_dict().items() if k != "tasks"}
        from screwdrive.devices.sim.noise import load_noise_profile

        eng = load_noise_profile().screwdriver.engagement_mm.value
        atts = [a for c in cs for a in c["attempts"]]
        rows = campaign.capability(atts, screws, fits, part, eng, args.chamfer)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "capability.json").write_text(json.dumps({"tree": args.tree, "cycles": len(cs), "contacts": len(atts),
                                                         "chamfer": args.chamfer, "rows": rows, **ran_on},
                                                        indent=1))
        md = ["# Capability: predicted insertion success per screw size and ISO 273 fit", "",
              f"{len(atts)} true contacts from {len(cs)} cycles of `{args.tree}` (default pipeline), replayed "
              f"against each hole (eq. 25 with the chamfer, chamfer `{args.chamfer}`, tilt x {eng} mm engagement).",
              "Each cell: success [95 % Clopper-Pearson interval], hole, allowance, margin = allowance − "
              "99th-percentile misalignment (mm).",
              "", "| screw | " + " | ".join(fits) + " |", "|---|" + "---|" * len(fits)]
        for s in screws:
            cells = []
            for f in fits:
                r = next(r for r in rows if r["screw"] == s and r["fit"] == f)
                lo, hi = r["success_ci95"]
                cells.append(f"{100 * r['success']:.1f} % [{100 * lo:.1f}–{100 * hi:.1f}] (D_h {r['hole_mm']}, "
                             f"Δmax {r['allowance_mm']:.2f}, margin {r['margin_p99_mm']:+.2f})")
            md.append(f"| {s} | " + " | ".join(cells) + " |")
        (out / "capability.md").write_text("\n".join(md) + "\n")
        from screwdrive.executive.studies.report import capability_plot

        capability_plot(rows, screws, fits, out / "capability.png")
        print("\n".join(md[3:]))
    except INPUT_ERRORS as exc:
        return fail(f"{type(exc).__name__}: {exc}")
    return Exit.OK


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    c = subparsers.add_parser("capability", help="predicted insertion success per screw size and ISO 273 fit")
    c.add_argument("tree")
    c.add_argument("--screws", default="M2,M2.5,M3,M4,M5")
    c.add_argument("--fits", default="fine,medium,coarse")
    c.add_argument("--cycles", type=positive_int, default=20)
    c.add_argument("--seed", type=seed_arg, default=0)
    c.add_argument("--jobs", type=positive_int, default=1)
    add_executor_argument(c)
    c.add_argument("--cell", default=None)
    c.add_argument("--chamfer", choices=["scale", "part", "none"], default="scale",
                   help="chamfer diameter: the part file's scaled with the screw (default), as is, or none")
    c.add_argument("--from-campaign", default=None, help="reuse DIR/cycles.json of a campaign instead of running")
    c.add_argument("--out", required=True)
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=run)
