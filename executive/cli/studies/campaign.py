"""``screwdrive campaign | capability | calibrate`` (issue 7). Wire into executive/cli.py with
``campaign_cli.add_parser(subparsers)``. Exit 0 when a command completes (targets missed or not:
the report says), 2 on bad input; never a traceback."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from screwdrive.executive.run.session import resolve_tree_path

EXIT_OK, EXIT_BAD = 0, 2


def _err(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return EXIT_BAD


def _check_tree(args) -> str | None:
    """Resolve ``args.tree`` like `screwdrive run` does (a path or a shipped tree's name)."""
    args.tree = str(resolve_tree_path(args.tree))
    if not Path(args.tree).is_file():
        return f"no tree file {args.tree!r}"
    return None


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("campaign", help="N seeded twin cycles -> the paper's Tables 1-3, Fig. 8, Sec. 6.4",
                              description="Run N full cycles on the twin, each with a fresh placement and "
                                          "docking error, and write DIR/report.json, report.md and plots.")
    p.add_argument("tree")
    p.add_argument("--cycles", type=int, default=50)
    p.add_argument("--seed", type=int, default=0, help="first seed (cycles use seed..seed+N-1)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--baseline", choices=["paper"], default=None, help="also run the paper's methods, same seeds")
    p.add_argument("--jobs", type=int, default=1, help="processes (default 1)")
    p.add_argument("--cell", default=None, help="cell file (default: the tree's / the twin)")
    p.add_argument("--attribute", action="store_true",
                   help="error budget: repeat with one noise source on at a time")
    p.add_argument("--attribute-cycles", type=int, default=None, help="cycles per source (default: --cycles)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_campaign)

    c = subparsers.add_parser("capability", help="predicted insertion success per screw size and ISO 273 fit")
    c.add_argument("tree")
    c.add_argument("--screws", default="M2,M2.5,M3,M4,M5")
    c.add_argument("--fits", default="fine,medium,coarse")
    c.add_argument("--cycles", type=int, default=20)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--jobs", type=int, default=1)
    c.add_argument("--cell", default=None)
    c.add_argument("--chamfer", choices=["scale", "part", "none"], default="scale",
                   help="chamfer diameter: the part file's scaled with the screw (default), as is, or none")
    c.add_argument("--from-campaign", default=None, help="reuse DIR/cycles.json of a campaign instead of running")
    c.add_argument("--out", required=True)
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=cmd_capability)

    k = subparsers.add_parser("calibrate", help="paper 4.3: angle offsets (eq. 10), camera/TCP transform (eq. 12)")
    ks = k.add_subparsers(dest="what", required=True)
    a = ks.add_parser("angle", help="eq. 10 from camera angle vs inclinometer samples")
    a.add_argument("samples", help="CSV: camera,alpha_ws_deg,alpha_cam_deg")
    t = ks.add_parser("tcp", help="eqs. 11-12 (Levenberg-Marquardt) from camera vs touched TCP points")
    t.add_argument("samples", help="CSV: pc_x_mm,pc_y_mm,pc_z_mm,ptcp_x_mm,ptcp_y_mm,ptcp_z_mm")
    for sp in (a, t):
        sp.add_argument("--cell", default=None, help="cell whose nominal values seed and receive the result")
        sp.add_argument("--write-cell", default=None, help="write the cell with the result here")
        sp.add_argument("--simulate", type=int, default=None, metavar="N",
                        help="twin: first write SAMPLES by simulating the procedure with N samples")
        sp.add_argument("--seed", type=int, default=0)
        sp.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_calibrate_angle)
    t.set_defaults(func=cmd_calibrate_tcp)


# ------------------------------------------------------------------------------ campaign

def cmd_campaign(args: argparse.Namespace) -> int:
    from screwdrive.executive.studies import campaign
    from screwdrive.executive.studies import report as campaign_report

    if (e := _check_tree(args)) or args.cycles < 2 or args.jobs < 1:
        return _err(e or "--cycles must be >= 2 (repeatability needs two attempts), --jobs >= 1")
    stream = None if args.quiet else sys.stderr
    try:
        rep, per = campaign.run_campaign(args.tree, args.cycles, args.seed, args.jobs, args.baseline, args.cell,
                                         stream=stream)
        if args.attribute:
            att = campaign.attribute(args.tree, args.attribute_cycles or args.cycles, args.seed, args.jobs,
                                     args.cell, stream=stream)
            rep["attribution"] = att
            rep["dominant_source"] = att["dominant"]
        files = campaign_report.write(rep, per, Path(args.out))
    except Exception as exc:  # noqa: BLE001 - bad files surface here (SpecError etc.): no traceback
        return _err(f"{type(exc).__name__}: {exc}")
    print(f"{rep['cycles']} cycles, {rep['successes']}/{rep['insertions']} tightenings OK "
          f"({rep['holes_ok']}/{rep['holes_planned']} holes), wall {rep['wall_s']:.1f} s -> {args.out}: "
          + ", ".join(files))
    for m in campaign_report.targets_check(rep):
        print(f"  target missed: {m}")
    return EXIT_OK


# ------------------------------------------------------------------------------ capability

def cmd_capability(args: argparse.Namespace) -> int:
    from screwdrive.executive.studies import campaign
    from screwdrive.perception.part import FITS, ISO_273_CLEARANCE_MM

    if e := _check_tree(args):
        return _err(e)
    screws = [s.strip() for s in args.screws.split(",") if s.strip()]
    fits = [f.strip() for f in args.fits.split(",") if f.strip()]
    bad = [s for s in screws if s not in ISO_273_CLEARANCE_MM] + [f for f in fits if f not in FITS]
    if bad or not screws or not fits:
        return _err(f"unknown screw size / fit: {', '.join(bad) or '(none given)'}; sizes "
                    f"{', '.join(ISO_273_CLEARANCE_MM)}, fits {', '.join(FITS)}")
    try:
        part = campaign.load_part_for(args.tree, args.cell)
        if args.from_campaign:
            cycles = json.loads((Path(args.from_campaign) / "cycles.json").read_text())
            cs = next(iter(cycles.values()))
        else:
            specs = [campaign.CycleSpec(args.tree, s, "default", args.cell) for s in
                     range(args.seed, args.seed + args.cycles)]
            cs = campaign.run_cycles(specs, args.jobs, "capability", None if args.quiet else sys.stderr)
        from screwdrive.devices.sim.noise import load_noise_profile

        eng = load_noise_profile().screwdriver.engagement_mm.value
        atts = [a for c in cs for a in c["attempts"]]
        rows = campaign.capability(atts, screws, fits, part, eng, args.chamfer)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "capability.json").write_text(json.dumps({"tree": args.tree, "cycles": len(cs), "contacts": len(atts),
                                                         "chamfer": args.chamfer, "rows": rows}, indent=1))
        md = ["# Capability: predicted insertion success per screw size and ISO 273 fit", "",
              f"{len(atts)} true contacts from {len(cs)} cycles of `{args.tree}` (default pipeline), replayed "
              f"against each hole (eq. 25 with the chamfer, chamfer `{args.chamfer}`, tilt x {eng} mm engagement).",
              "", "| screw | " + " | ".join(fits) + " |", "|---|" + "---|" * len(fits)]
        for s in screws:
            cells = []
            for f in fits:
                r = next(r for r in rows if r["screw"] == s and r["fit"] == f)
                cells.append(f"{100 * r['success']:.1f} % (D_h {r['hole_mm']}, Δmax {r['allowance_mm']:.2f})")
            md.append(f"| {s} | " + " | ".join(cells) + " |")
        (out / "capability.md").write_text("\n".join(md) + "\n")
        _capability_plot(rows, screws, fits, out / "capability.png")
        print("\n".join(md[4:]))
    except Exception as exc:  # noqa: BLE001
        return _err(f"{type(exc).__name__}: {exc}")
    return EXIT_OK


def _capability_plot(rows, screws, fits, path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(7, 3.6))
    w = 0.8 / len(fits)
    for j, f in enumerate(fits):
        v = [100 * next(r for r in rows if r["screw"] == s and r["fit"] == f)["success"] for s in screws]
        ax.bar(np.arange(len(screws)) + j * w, v, w, label=f)
    ax.set_xticks(np.arange(len(screws)) + w * (len(fits) - 1) / 2, screws)
    ax.set_ylabel("predicted insertion success / %")
    ax.set_ylim(0, 105)
    ax.legend(title="ISO 273 fit", fontsize=8)
    ax.set_title("Which screws can this cell drive? (twin, eq. 25 with chamfer)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ------------------------------------------------------------------------------ calibrate

def _sim_samples(args, simulate) -> None:
    if args.simulate is not None:
        n = simulate(args.cell, Path(args.samples), args.simulate, args.seed)
        print(f"simulated the procedure on the twin: {n} samples -> {args.samples}")


def cmd_calibrate_angle(args: argparse.Namespace) -> int:
    from screwdrive.executive.studies import calibrate as cc

    try:
        _sim_samples(args, cc.simulate_angle)
        res = cc.fit_angle(cc.read_csv(Path(args.samples), cc.ANGLE_HEADER))
        for cam, r in res.items():
            print(f"{cam}: delta_cal = {r['delta_cal_deg']:+.4f} deg from {r['n']} samples; residual rms "
                  f"{r['rms_deg']:.4f} deg, max {r['max_abs_deg']:.4f} deg")
        if args.write_cell:
            cc.write_cell(args.cell, Path(args.write_cell), angle=res)
            print(f"wrote calibration.stations.*.delta_cal_deg -> {args.write_cell}")
        if args.json:
            print(json.dumps(res))
    except (cc.CalibrationInputError, ValueError, OSError) as exc:
        return _err(str(exc))
    except Exception as exc:  # noqa: BLE001
        return _err(f"{type(exc).__name__}: {exc}")
    return EXIT_OK


def cmd_calibrate_tcp(args: argparse.Namespace) -> int:
    from screwdrive.executive.studies import calibrate as cc

    try:
        _sim_samples(args, cc.simulate_tcp)
        r = cc.fit_tcp(cc.read_csv(Path(args.samples), cc.TCP_HEADER), args.cell)
        print(f"eq. 12 (LM) on {r['n']} point pairs: rms {r['rms_mm']:.4f} mm, max {r['residuals_mm'].max():.4f} mm"
              f"{'' if r['success'] else ' (solver did not converge)'}")
        print("  per point (mm): " + " ".join(f"{v:.4f}" for v in r["residuals_mm"]))
        for name in ("F_H_C", "F_H_TCP", "C_H_TCP"):
            print(f"  {name}: {cc.pose_spec(r[name])}")
        print("  note: eq. 12 constrains only F_H_TCP^-1 F_H_C; the split between the two follows the cell's CAD prior")
        if args.write_cell:
            cc.write_cell(args.cell, Path(args.write_cell), tcp=r)
            print(f"wrote calibration.T_F_C and calibration.T_F_TCP -> {args.write_cell}")
        if args.json:
            print(json.dumps({"rms_mm": r["rms_mm"], "n": r["n"], "F_H_C": cc.pose_spec(r["F_H_C"]),
                              "F_H_TCP": cc.pose_spec(r["F_H_TCP"])}))
    except (cc.CalibrationInputError, ValueError, OSError) as exc:
        return _err(str(exc))
    except Exception as exc:  # noqa: BLE001
        return _err(f"{type(exc).__name__}: {exc}")
    return EXIT_OK


def main(argv=None) -> int:  # standalone entry (until executive/cli.py wires add_parser)
    ap = argparse.ArgumentParser(prog="screwdrive")
    add_parser(ap.add_subparsers(dest="cmd", required=True))
    try:
        args = ap.parse_args(argv)
    except SystemExit as e:
        return EXIT_BAD if e.code else EXIT_OK
    return args.func(args)


if __name__ == "__main__":
    _ = tempfile
    sys.exit(main())
