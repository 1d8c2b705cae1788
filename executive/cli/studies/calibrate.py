"""``screwdrive calibrate angle|tcp SAMPLES``: the paper's calibration procedures (Sec. 4.3): angle
offsets (eq. 10) and the camera-to-TCP transform (eqs. 11-12), from a CSV of samples the integrator
took on the cell (or simulated on the twin with ``--simulate N``)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from screwdrive.executive.cli.args import positive_float, positive_int
from screwdrive.executive.cli.args import seed as seed_arg
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.cli.studies.common import INPUT_ERRORS, fail


def run_angle(args: argparse.Namespace) -> int:
    from screwdrive.executive.studies import calibrate as cc

    # computed and written before anything is printed: a broken pipe cuts the report, not the cell
    try:
        lines = []
        if args.simulate is not None:
            n = cc.simulate_angle(args.cell, Path(args.samples), args.simulate, args.seed)
            lines.append(f"simulated the procedure on the twin: {n} samples -> {args.samples}")
        res = cc.fit_angle(cc.read_csv(Path(args.samples), cc.ANGLE_HEADER))
        for cam, r in res.items():
            coupling = (f", yaw coupling {r['yaw_coupling']:+.4f} deg/deg" if r.get("yaw_coupling") is not None
                        else "")
            lines.append(f"{cam}: delta_cal = {r['delta_cal_deg']:+.4f} deg{coupling} from {r['n']} samples; "
                         f"residual rms {r['rms_deg']:.4f} deg, max {r['max_abs_deg']:.4f} deg")
        if args.write_cell:
            cc.write_cell(args.cell, Path(args.write_cell), angle=res)
            lines.append(f"wrote calibration.stations.*.delta_cal_deg (and yaw_coupling) -> {args.write_cell}")
        if args.json:
            lines.append(json.dumps(res))
    except INPUT_ERRORS as exc:
        return fail(f"{type(exc).__name__}: {exc}")
    print("\n".join(lines), flush=True)
    return Exit.OK


def _tcp_lines(cc, r) -> list[str]:
    worst = float(r["residuals_mm"].max())
    if r.get("joint"):
        lines = [f"joint fit of F_H_C and t_TCP on {r['n']} viewed-and-touched points: rms {r['rms_mm']:.4f} mm, "
                 f"max {worst:.4f} mm (bound {r['max_residual_mm']:g} mm)"
                 f"{'' if r['success'] else ' (solver did not converge)'}",
                 f"  conditioning: Jacobian condition {r['condition']:.3g}, singular values "
                 + " ".join(f"{v:.3g}" for v in r["singular_values"]),
                 "  t_TCP 1-sigma (mm): " + " ".join(f"{v:.4f}" for v in r["sigma_t_TCP_mm"])
                 + "; camera translation 1-sigma (mm): " + " ".join(f"{v:.4f}" for v in r["sigma_t_C_mm"])]
    else:
        lines = [f"eq. 12 (LM) on {r['n']} point pairs: rms {r['rms_mm']:.4f} mm, max {worst:.4f} mm"
                 f"{'' if r['success'] else ' (solver did not converge)'}"]
    lines.append("  per point (mm): " + " ".join(f"{v:.4f}" for v in r["residuals_mm"]))
    for name in ("F_H_C", "F_H_TCP", "C_H_TCP"):
        lines.append(f"  {name}: {cc.pose_spec(r[name])}")
    if not r.get("joint"):
        lines.append("  note: eq. 12 constrains only F_H_TCP^-1 F_H_C; the split between the two follows the cell's "
                     "CAD prior (the joint procedure, `calibrate plan`, fits both)")
    lines += [f"warning: {w}" for w in r.get("warnings", [])]
    return lines


def _write_guarded(args: argparse.Namespace, warned: bool, write: Callable[[], object], what: str) -> list[str]:
    """Write the cell (``write``) when ``--write-cell`` asks for it, unless the fit warned and
    ``--force`` is absent; the line that says which happened."""
    if not args.write_cell:
        return []
    if warned and not args.force:
        return [f"not written: {args.write_cell} (re-do what the warnings say, or --force)"]
    write()
    return [f"wrote {what} -> {args.write_cell}"]


def _verdict(args: argparse.Namespace, warned: bool) -> int:
    """A fit that warned fails, unless its cell was written anyway on purpose (``--force``)."""
    return Exit.FAILED if warned and not (args.write_cell and args.force) else Exit.OK


def run_tcp(args: argparse.Namespace) -> int:
    from screwdrive.executive.studies import calibrate as cc

    # Everything is computed and the cell written before anything is printed: a reader that
    # leaves (a broken pipe) can cut the report short, never the cell.
    try:
        lines = []
        if args.simulate is not None:
            n = cc.simulate_tcp(args.cell, Path(args.samples), args.simulate, args.seed)
            lines.append(f"simulated the procedure on the twin: {n} points -> {args.samples}")
        samples = Path(args.samples)
        header = cc.tcp_header(samples)
        rows = cc.read_csv(samples, header)
        r = (cc.fit_tcp_joint(rows, args.cell, args.max_residual_mm or cc.MAX_RESIDUAL_MM) if header == cc.JOINT_HEADER
             else cc.fit_tcp(rows, args.cell))
        lines += _tcp_lines(cc, r)
        bad = bool(r.get("warnings"))
        lines += _write_guarded(args, bad, lambda: cc.write_cell(args.cell, Path(args.write_cell), tcp=r),
                                "calibration.T_F_C and calibration.T_F_TCP")
        if args.json:
            lines.append(json.dumps({"rms_mm": r["rms_mm"], "n": r["n"], "F_H_C": cc.pose_spec(r["F_H_C"]),
                                     "F_H_TCP": cc.pose_spec(r["F_H_TCP"]),
                                     "residuals_mm": [float(v) for v in r["residuals_mm"]],
                                     "condition": r.get("condition"), "redo": [i + 1 for i in r.get("redo", [])],
                                     "warnings": r.get("warnings", [])}))
    except INPUT_ERRORS as exc:
        return fail(f"{type(exc).__name__}: {exc}")
    print("\n".join(lines), flush=True)
    return _verdict(args, bad)


def run_touchup(args: argparse.Namespace) -> int:
    from screwdrive.executive.studies import calibrate as cc

    # computed and written before anything is printed: a broken pipe cuts the report, not the cell
    try:
        lines = []
        if args.simulate is not None:
            n = cc.simulate_touchup(args.cell, Path(args.samples), args.simulate, args.seed)
            lines.append(f"simulated the touch-up on the twin: {n} touches -> {args.samples}")
        r = cc.fit_touchup(cc.read_csv(Path(args.samples), cc.JOINT_HEADER), args.cell,
                           args.max_residual_mm or cc.TOUCHUP_MAX_RESIDUAL_MM)
        m = r["map"]
        grad = float(np.linalg.norm(m.gradient, 2))
        lines += [f"local accuracy map from {r['n']} touches over {m.directions} directions: e at the centre "
                  + " ".join(f"{v * 1000:+.4f}" for v in m.offset_m) + f" mm, gradient {grad * 1000:.3f} mm/m",
                  f"  measured error per touch {r['errors_mm'].mean():.4f} mm mean, {r['errors_mm'].max():.4f} max; "
                  f"left after the map: rms {m.rms_m * 1000:.4f} mm, max {r['residuals_mm'].max():.4f} mm "
                  f"(bound {r['max_residual_mm']:g} mm)",
                  f"  map 1-sigma {m.sigma_m * 1000:.4f} mm at the worst touched point; design condition "
                  f"{m.condition:.3g}; {r['note']}",
                  "  per touch (mm): " + " ".join(f"{v:.4f}" for v in r["residuals_mm"])]
        lines += [f"warning: {w}" for w in r["warnings"]]
        bad = bool(r["warnings"])
        lines += _write_guarded(args, bad, lambda: cc.write_cell(args.cell, Path(args.write_cell), accuracy=r),
                                "calibration.accuracy_map")
        if args.json:
            lines.append(json.dumps({"n": r["n"], "accuracy_map": cc.accuracy_spec(m, r["n"]),
                                     "residuals_mm": [float(v) for v in r["residuals_mm"]],
                                     "redo": [i + 1 for i in r["redo"]], "warnings": r["warnings"]}))
    except INPUT_ERRORS as exc:
        return fail(f"{type(exc).__name__}: {exc}")
    print("\n".join(lines), flush=True)
    return _verdict(args, bad)


def run_plan(args: argparse.Namespace) -> int:
    from screwdrive.executive.studies.calibrate import JOINT_HEADER
    from screwdrive.perception.calibration import touch_plan

    try:
        plan = touch_plan(args.points)
    except ValueError as exc:
        return fail(str(exc))
    print("Joint camera + tool-tip calibration: for each point of a plate at the workstation, view it with the arm "
          "camera, then touch it with the screwdriver tip at the touch orientation; record the point in the camera "
          "frame and both flange poses as the pendant shows them with the TCP set to zero "
          "(columns: " + ",".join(JOINT_HEADER) + "). Angles in degrees, from the cell's view orientation; "
          "the touch's from the flange at its view.")
    print(f"{'point':>5} {'view turn':>9} {'view tilt x,y':>14} {'in image x,y mm':>16} {'depth mm':>8} "
          f"{'touch turn':>10} {'touch tilt x,y':>15}")
    for i, p in enumerate(plan, 1):
        print(f"{i:>5} {p.view_turn_deg:>9.1f} {p.view_tilt_deg[0]:>6.1f},{p.view_tilt_deg[1]:>7.1f} "
              f"{p.view_offset_mm[0]:>7.1f},{p.view_offset_mm[1]:>8.1f} {p.view_depth_mm:>8.1f} "
              f"{p.touch_turn_deg:>10.1f} {p.touch_tilt_deg[0]:>7.1f},{p.touch_tilt_deg[1]:>7.1f}")
    return Exit.OK


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    k = subparsers.add_parser("calibrate", help="paper 4.3: angle offsets (eq. 10), camera/TCP transform (eq. 12)")
    ks = k.add_subparsers(dest="what", required=True)
    a = ks.add_parser("angle", help="eq. 10 from camera angle vs inclinometer samples")
    a.add_argument("samples", help="CSV: camera,alpha_ws_deg,alpha_cam_deg")
    t = ks.add_parser("tcp", help="camera and tool tip fitted together from viewed-and-touched points "
                                  "(`calibrate plan`), or eq. 12 from camera vs TCP point pairs")
    t.add_argument("samples", help="CSV: the joint procedure's columns (`calibrate plan`), or "
                                   "pc_x_mm,pc_y_mm,pc_z_mm,ptcp_x_mm,ptcp_y_mm,ptcp_z_mm (eq. 12)")
    t.add_argument("--max-residual-mm", type=positive_float, default=None, metavar="MM",
                   help="a point whose residual exceeds this is to be re-done (default 0.2)")
    t.add_argument("--force", action="store_true", help="write the cell even when the fit warns")
    u = ks.add_parser("touchup", help="the arm's local accuracy where it screws, from touches on a seated "
                                      "reference part at the screwing orientation (after `calibrate tcp`)")
    u.add_argument("samples", help="CSV: the joint procedure's columns, one row per hole centre viewed from the "
                                   "cycle's view pose and touched keeping that orientation")
    u.add_argument("--max-residual-mm", type=positive_float, default=None, metavar="MM",
                   help="a touch whose residual from the map exceeds this is to be re-done (default 0.15)")
    u.add_argument("--force", action="store_true", help="write the cell even when the fit warns")
    pl = ks.add_parser("plan", help="the poses of the joint camera + tool-tip procedure, for the integrator")
    pl.add_argument("--points", type=positive_int, default=25)
    pl.set_defaults(func=run_plan)
    for sp in (a, t, u):
        sp.add_argument("--cell", default=None, help="cell whose nominal values seed and receive the result")
        sp.add_argument("--write-cell", default=None, help="write the cell with the result here")
        sp.add_argument("--simulate", type=positive_int, default=None, metavar="N",
                        help="twin: first write SAMPLES by simulating the procedure with N samples")
        sp.add_argument("--seed", type=seed_arg, default=0)
        sp.add_argument("--json", action="store_true")
    a.set_defaults(func=run_angle)
    t.set_defaults(func=run_tcp)
    u.set_defaults(func=run_touchup)
