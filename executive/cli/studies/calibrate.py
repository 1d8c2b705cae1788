"""``screwdrive calibrate angle|tcp SAMPLES``: the paper's calibration procedures (Sec. 4.3): angle
offsets (eq. 10) and the camera-to-TCP transform (eqs. 11-12), from a CSV of samples the integrator
took on the cell (or simulated on the twin with ``--simulate N``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from screwdrive.executive.cli.args import positive_int
from screwdrive.executive.cli.args import seed as seed_arg
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.cli.studies.common import INPUT_ERRORS, fail


def _sim_samples(args, simulate) -> None:
    if args.simulate is not None:
        n = simulate(args.cell, Path(args.samples), args.simulate, args.seed)
        print(f"simulated the procedure on the twin: {n} samples -> {args.samples}")


def run_angle(args: argparse.Namespace) -> int:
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
    except INPUT_ERRORS as exc:
        return fail(f"{type(exc).__name__}: {exc}")
    return Exit.OK


def run_tcp(args: argparse.Namespace) -> int:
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
    except INPUT_ERRORS as exc:
        return fail(f"{type(exc).__name__}: {exc}")
    return Exit.OK


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    k = subparsers.add_parser("calibrate", help="paper 4.3: angle offsets (eq. 10), camera/TCP transform (eq. 12)")
    ks = k.add_subparsers(dest="what", required=True)
    a = ks.add_parser("angle", help="eq. 10 from camera angle vs inclinometer samples")
    a.add_argument("samples", help="CSV: camera,alpha_ws_deg,alpha_cam_deg")
    t = ks.add_parser("tcp", help="eqs. 11-12 (Levenberg-Marquardt) from camera vs touched TCP points")
    t.add_argument("samples", help="CSV: pc_x_mm,pc_y_mm,pc_z_mm,ptcp_x_mm,ptcp_y_mm,ptcp_z_mm")
    for sp in (a, t):
        sp.add_argument("--cell", default=None, help="cell whose nominal values seed and receive the result")
        sp.add_argument("--write-cell", default=None, help="write the cell with the result here")
        sp.add_argument("--simulate", type=positive_int, default=None, metavar="N",
                        help="twin: first write SAMPLES by simulating the procedure with N samples")
        sp.add_argument("--seed", type=seed_arg, default=0)
        sp.add_argument("--json", action="store_true")
    a.set_defaults(func=run_angle)
    t.set_defaults(func=run_tcp)
