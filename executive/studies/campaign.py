"""Campaigns on the twin: N seeded cycles -> the paper's Tables 1-3, Fig. 8, Sec. 6.4.

One cycle is ``run_tree`` with a fresh seed (so a fresh placement, docking error, image noise and
arm noise; the cell's calibration residual is a property of the cell and stays). Each cycle is
reduced in its own process to a plain dict (``measure_cycle``) so cycles spread over processes
(``--jobs``); ``aggregate`` turns the dicts into the report (``campaign_report`` writes it).

What is measured, and against which truth (the twin's ``SimWorld``):

- Table 1: IoU of the station detector's mask with the renderer's true mask, per camera.
- Table 2: |estimated - true| roll and pitch. The true tilt follows the paper's eqs. 14-16: the
  normal of the plane through three true part points (the top-face corners standing in for the
  markers M6, M7, M8), its angles to the WS x and y axes; roll = theta_ref,y - 90 deg,
  pitch = 90 deg - theta_ref,x.
- Table 3 / Fig. 8: the attained position is the true screwdriver tip at contact (truth record
  ``AttemptTruth.tip_P_mm``: true flange pose x true T_F_TCP), mapped into the paper's local frame
  (eqs. 21-24) built from the same three true part points; the reference is the CAD hole in that
  frame. ISO 9283 accuracy and repeatability (eqs. 18-20) per hole over every tightening attempt.
- Tables 2-3 "as measured": the same figures through the paper's measurement chain, a simulated
  OptoTrak (``executive/studies/measurement.py``): noisy markers build the frames, a touch probe's
  fitted tip is the attained position. These, not the truth, are what compare with the paper.
- Sec. 6.4: insertions = tightenings, successes = OK tightenings; plus holes OK per cycle.
- Cycle time (virtual), and the time parallel station perception saves: the station branch's
  virtual duration (lights + capture) plus its measured compute time, minus what of it was not
  hidden behind driving and docking.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from screwdrive.devices.clock import Clock
    from screwdrive.executive.studies.executors import Executor, TaskRun


def marker_points_mm(part) -> np.ndarray:
    """Three true part points standing in for the paper's markers M6, M7, M8 (part frame, mm).

    M7 (origin) and M6 (x axis) are the top face's -y corners; M8 sits on the side face below M7,
    so eq. 22 puts the local y axis in the top face (along part -y) and z into the part: the local
    x-y plane is the screwing surface, as in the paper's Fig. 8.
    """
    xs = [p[0] for p in part.top_face.outline_mm]
    ys = [p[1] for p in part.top_face.outline_mm]
    z = part.screw_surface_z_mm
    x0, x1, y0 = min(xs), max(xs), min(ys)
    return np.array([[x1, y0, z], [x0, y0, z], [x0, y0, z - part.body.height_mm]], float)


def top_face_points_mm(part) -> np.ndarray:
    """Three top-face corners (a, centre, b) for the plane normal of eq. 14."""
    xs = [p[0] for p in part.top_face.outline_mm]
    ys = [p[1] for p in part.top_face.outline_mm]
    z = part.screw_surface_z_mm
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    return np.array([[x1, y0, z], [x0, y0, z], [x0, y1, z]], float)


def _apply(T: np.ndarray, pts_mm: np.ndarray) -> np.ndarray:
    P = np.asarray(pts_mm, float).reshape(-1, 3) / 1000.0
    return (P @ T[:3, :3].T + T[:3, 3]) * 1000.0


def tilt_from_points(a: np.ndarray, c: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) of the plane through three points given in WS, by the paper's eqs. 14-16."""
    from screwdrive.perception.metrics import normal_angles, plane_normal

    n = plane_normal(a, c, b)  # eq. 14
    if n[2] < 0:
        n = -n
    tx, ty = normal_angles(n)  # eqs. 15-16 with the WS axes as the reference directions
    return ty - 90.0, 90.0 - tx


def true_tilt_deg(T_WS_P: np.ndarray, part) -> tuple[float, float]:
    """(roll, pitch) of the part's top plane in WS by the paper's eqs. 14-16 (from three points)."""
    a, c, b = _apply(T_WS_P, top_face_points_mm(part))
    return tilt_from_points(a, c, b)


def local_positions(T_WS_P: np.ndarray, part, tips_P_mm: np.ndarray, hole_P_mm: np.ndarray):
    """Attained tips and the CAD reference in the paper's local frame (eqs. 21-24), mm."""
    from screwdrive.perception.metrics import local_frame, to_local

    m6, m7, m8 = _apply(T_WS_P, marker_points_mm(part))
    T = local_frame(m6, m7, m8)  # local -> WS (mm)
    one = np.ndim(tips_P_mm) == 1
    a, r = to_local(T, _apply(T_WS_P, tips_P_mm)), to_local(T, _apply(T_WS_P, hole_P_mm))
    return (a[0], r[0]) if one else (a, r)


# ------------------------------------------------------------------------------ one cycle

#: How far the tree's approach presses the tip beyond the surface (subtrees/screw_hole.yaml's
#: approach_hole.press_mm default): the commanded contact point, which is the ISO 9283 reference.
PRESS_MM = 0.5


@dataclass(frozen=True)
class CycleSpec:
    tree: str
    seed: int
    method: str = "default"
    cell: str | None = None
    noise: dict | None = None  # a partial noise-profile override (scenario style)
    max_time_s: float = 900.0


class _Timeline:
    """Post-tick handler: virtual times at which the station branch and the drive branch finish."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.first: dict[str, float] = {}
        self.done: dict[str, float] = {}

    def __call__(self, tree) -> None:
        import py_trees

        t = self.clock.now()
        for node in tree.root.iterate():
            if node.name in ("Capture and estimate", "Drive and dock", "Capture station images"):
                if node.status == py_trees.common.Status.RUNNING:
                    self.first.setdefault(node.name, t)
                elif node.status == py_trees.common.Status.SUCCESS:
                    self.first.setdefault(node.name, t)
                    self.done.setdefault(node.name, t)


def measure_cycle(spec: CycleSpec) -> dict:
    """Run one cycle and reduce it to a plain dict (picklable, JSON-able)."""
    import py_trees

    from screwdrive.behaviours import keys
    from screwdrive.devices.sim.scenario import Scenario
    from screwdrive.executive.testing.harness import run_tree
    from screwdrive.perception.metrics import mask_iou

    scenario = Scenario(name="campaign", noise=spec.noise or {})
    holder: dict[str, Any] = {}

    def hook(session, runner):
        tl = _Timeline(session.clock)
        runner.post_tick.append(tl)
        holder["timeline"] = tl
        holder["calibration"] = session.cell.calibration

        def grab(tree):  # the blackboard is cleared when the session closes: copy what we need now
            st = py_trees.blackboard.Blackboard.storage
            for k in (keys.STATION_ESTIMATES, keys.STATION_FRAMES, keys.STATION_POSE, keys.STATION_CHECK):
                if k in st:
                    holder[k] = st[k]
        runner.post_tick.append(grab)

    wall0 = time.perf_counter()
    res = run_tree(spec.tree, cell=spec.cell, seed=spec.seed, overrides={"method": spec.method},
                   scenario=scenario, max_time_s=spec.max_time_s, session_hook=hook)
    wall = time.perf_counter() - wall0
    world = res.twin
    part = world.part
    out: dict[str, Any] = {"seed": spec.seed, "method": spec.method, "status": res.status,
                           "time_s": float(res.time_s), "wall_s": wall,
                           "holes_ok": sum(h["result"] == "ok" for h in res.summary["holes"]),
                           "holes": len(res.summary["holes"]), "double_screws": res.summary.get("double_screws", 0)}
    # Table 1: IoU per camera
    iou, compute_ms = {}, 0.0
    ests, frames = holder.get(keys.STATION_ESTIMATES, {}), holder.get(keys.STATION_FRAMES, {})
    for cam, est in sorted(ests.items()):
        fr = frames.get(cam)
        if est.detection is not None and fr is not None and getattr(fr, "truth", None) is not None:
            iou[cam] = mask_iou(est.detection.mask, fr.truth.mask)
        compute_ms += float(sum(est.timings_ms.values())) if est.timings_ms else 0.0
    out["iou"] = iou
    out["station_image_tilt"] = _image_tilt_errors(ests, frames, holder.get("calibration"))
    # Table 2: tilt errors against the true plane (eqs. 14-17)
    roll_t, pitch_t = true_tilt_deg(world.T_WS_P, part)
    pose = holder.get(keys.STATION_POSE)
    out["tilt_true"] = [roll_t, pitch_t]
    out["tilt_est"] = None if pose is None else [float(pose.roll_deg), float(pose.pitch_deg)]
    check = holder.get(keys.STATION_CHECK)  # the station tilt refined by the registered yaw, and its self-check
    # refined in the reference's convention (the normal's angles to the WS axes, eqs. 15-16)
    refined = None if check is None else (check.refined_ws_deg or check.refined_deg)
    out["tilt_refined"] = None if refined is None else [float(v) for v in refined]
    out["tilt_refined_part"] = None if check is None else [float(v) for v in check.refined_deg]
    out["yaw_registered"] = None if check is None else float(check.yaw_deg)
    out["tilt_arm"] = None if check is None else [float(v) for v in check.arm_deg]
    out["station_check_ok"] = None if check is None else bool(check.ok)
    # Table 3: attained tips in the local frame
    attempts = []
    holes = {h.id: h for h in part.holes}
    hole_ids = [h.id for h in part.holes]
    H = np.array([[h.x_mm, h.y_mm, h.z_mm] for h in part.holes], float)
    for a in world.attempts:
        if a.tip_P_mm is None:
            continue
        tip = np.asarray(a.tip_P_mm, float)
        hid = a.hole if a.hole is not None else hole_ids[int(np.argmin(np.linalg.norm(H[:, :2] - tip[:2], axis=1)))]
        ref_P = H[hole_ids.index(hid)] - np.array([0.0, 0.0, PRESS_MM])  # commanded contact point
        loc, ref = local_positions(world.T_WS_P, part, tip, ref_P)
        attempts.append({"hole": hid, "ok": bool(a.ok), "code": a.code, "local_mm": [float(v) for v in loc],
                         "ref_mm": [float(v) for v in ref], "lateral_mm": float(a.lateral_mm),
                         "tilt_deg": float(a.tilt_deg), "axial_mm": float(a.axial_mm),
                         "misalignment_mm": float(a.misalignment_mm), "allowance_mm": float(a.allowance_mm)})
    del holes
    out["attempts"] = attempts
    # the same cycle as the paper's OptoTrak would have measured it (Tables 2-3 "as measured")
    out["tilt_meas"] = None
    opt = world.profile.optotrak
    if opt is not None:
        from screwdrive.devices.sim.devices.optotrak import Optotrak
        from screwdrive.executive.studies.measurement import measure_cycle as optotrak_cycle

        recorded = [a for a in world.attempts if a.tip_P_mm is not None]
        meas = optotrak_cycle(Optotrak(opt, world.rng["optotrak"]), part, world.T_WS_P, world.geometry.T_WS_P,
                              world.geometry.T_WS_G,
                              [(np.asarray(a.tip_P_mm, float), np.asarray(a.tool_axis_P or (0.0, 0.0, -1.0), float))
                               for a in recorded])
        out["tilt_meas"] = list(meas.tilt_deg)
        for row, loc in zip(attempts, meas.local_mm, strict=True):
            row["local_meas_mm"] = list(loc)
    # cycle time and what the parallel station branch saved
    tl = holder.get("timeline")
    t_st0 = tl.first.get("Capture and estimate") if tl else None
    t_st1 = tl.done.get("Capture and estimate") if tl else None
    t_dr1 = tl.done.get("Drive and dock") if tl else None
    if t_st0 is not None and t_st1 is not None and t_dr1 is not None:
        branch = (t_st1 - t_st0) + compute_ms / 1000.0
        exposed = max(0.0, t_st1 - t_dr1)
        out["station_branch_s"] = branch
        out["parallel_saving_s"] = max(0.0, branch - exposed)
    else:
        out["station_branch_s"] = out["parallel_saving_s"] = None
    out["station_compute_ms"] = compute_ms
    return out


class _TruthBox:
    """A detector that returns the twin's true part box and mask: the paper's method with a perfect
    segmenter, to tell the model's share of its error from the method's own."""

    def __init__(self, label: str, truth) -> None:
        self.label, self.truth = label, truth

    def detect(self, image) -> list:
        from screwdrive.perception.detector import Detection

        x0, y0, x1, y1 = self.truth.box
        return [Detection(self.label, 1.0, (float(x0), float(y0), float(x1 + 1), float(y1 + 1)), self.truth.mask)]


def _image_tilt_errors(ests: dict, frames: dict, calibration) -> dict[str, dict[str, float]]:
    """Per station camera: the true edge tilt in the image, the cycle's estimate's error, and (for
    the paper's method) the error of the same method on the same image with the true box as its ROI."""
    from screwdrive.perception.station import StationSettings, estimate_station_pose

    out: dict[str, dict[str, float]] = {}
    for cam, est in sorted(ests.items()):
        fr = frames.get(cam)
        truth = getattr(fr, "truth", None)
        if fr is None or truth is None or not np.isfinite(est.tilt_deg):
            continue
        row = {"true_deg": float(truth.tilt_deg), "error_deg": float(est.tilt_deg - truth.tilt_deg)}
        if est.method == "paper" and calibration is not None and cam in calibration.stations:
            spec = calibration.stations[cam]
            ref = estimate_station_pose(fr.image, _TruthBox(est.label, truth), StationSettings(), "paper",
                                        label=est.label, intrinsics=spec.intrinsics.intrinsics)
            if np.isfinite(ref.tilt_deg):
                row["true_box_error_deg"] = float(ref.tilt_deg - truth.tilt_deg)
        out[cam] = row
    return out


# ------------------------------------------------------------------------------ many cycles

def progress(done: int, total: int, t0: float, label: str = "", stream=sys.stderr) -> None:
    """A one-line stderr progress bar (no dependency)."""
    if stream is None:
        return
    width = 30
    frac = done / total if total else 1.0
    el = time.perf_counter() - t0
    eta = el / done * (total - done) if done else 0.0
    bar = "#" * int(round(width * frac)) + "-" * (width - int(round(width * frac)))
    stream.write(f"\r{label:<10} [{bar}] {done}/{total}  {el:5.1f}s elapsed, ~{eta:4.0f}s left")
    if done == total:
        stream.write("\n")
    stream.flush()


def _worker_init() -> None:
    try:
        import cv2

        cv2.setNumThreads(1)
    except Exception:  # noqa: BLE001 - OpenCV optional here
        pass


def run_cycles(specs: list[CycleSpec], jobs: int = 1, label: str = "", stream=sys.stderr,
               on_result: Callable[[dict], None] | None = None, executor: Executor | None = None) -> list[dict]:
    """Run the cycles (in ``jobs`` processes when > 1, or on ``executor``); results in the order of ``specs``."""
    return cycle_run(specs, jobs, label, stream, on_result, executor).results


def cycle_run(specs: list[CycleSpec], jobs: int = 1, label: str = "", stream=sys.stderr,
              on_result: Callable[[dict], None] | None = None, executor: Executor | None = None) -> TaskRun:
    """``run_cycles`` with how they ran (executor, workers, retried and lost cycles)."""
    from screwdrive.executive.studies import executors

    executor = executor or executors.LOCAL
    ship = executors.plan_shipment(executor, [p for s in specs for p in (s.tree, s.cell)])
    work = [replace(s, tree=ship.portable(s.tree) or s.tree, cell=ship.portable(s.cell)) for s in specs]
    t0 = time.perf_counter()
    progress(0, len(specs), t0, label, stream)

    def done(n: int, total: int, _i: int, r: dict) -> None:
        progress(n, total, t0, label, stream)
        if on_result is not None:
            on_result(r)

    return executors.run_tasks(_safe_measure, work, jobs=jobs, executor=executor, on_lost=_failed, on_done=done,
                               initializer=_worker_init, start_method="spawn", working_dir=ship.working_dir)


def _safe_measure(spec: CycleSpec) -> dict:
    try:
        return measure_cycle(spec)
    except Exception as exc:  # noqa: BLE001 - one broken cycle is a reported cycle, not a crash
        return _failed(spec, f"{type(exc).__name__}: {exc}")


def _failed(spec: CycleSpec, error: str) -> dict:
    return {"seed": spec.seed, "method": spec.method, "status": "error", "error": error,
            "time_s": math.nan, "wall_s": 0.0, "holes_ok": 0, "holes": 0, "iou": {}, "tilt_true": None,
            "tilt_est": None, "tilt_meas": None, "attempts": [], "station_branch_s": None,
            "parallel_saving_s": None, "station_compute_ms": 0.0, "double_screws": 0}


# ------------------------------------------------------------------------------ aggregation

def _ms(values: Iterable[float]) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if v.size == 0:
        return {"mean": None, "sd": None, "n": 0}
    return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if v.size > 1 else 0.0, "n": int(v.size),
            "max": float(v.max())}


def aggregate(cycles: list[dict], part) -> dict:
    """The report's figures from per-cycle dicts (see the module docstring)."""
    from screwdrive.perception.metrics import iso9283_position

    out: dict[str, Any] = {"cycles": len(cycles),
                           "cycles_completed": sum(c["status"] == "success" for c in cycles),
                           "cycles_all_holes_ok": sum(c["holes"] > 0 and c["holes_ok"] == c["holes"] for c in cycles)}
    atts = [a for c in cycles for a in c["attempts"]]
    out["insertions"] = len(atts)
    out["successes"] = sum(a["ok"] for a in atts)
    out["holes_planned"] = sum(len(part.holes) for _ in cycles)
    out["holes_ok"] = sum(c["holes_ok"] for c in cycles)
    out["first_attempt_success"] = None
    cams = sorted({k for c in cycles for k in c["iou"]})
    out["iou"] = {cam: _ms(c["iou"].get(cam) for c in cycles) for cam in cams}
    ex, ey = [], []
    for c in cycles:
        if c["tilt_est"] is not None and c["tilt_true"] is not None:
            ex.append(abs(c["tilt_est"][0] - c["tilt_true"][0]))
            ey.append(abs(c["tilt_est"][1] - c["tilt_true"][1]))
    out["tilt_error_deg"] = {"x": _ms(ex), "y": _ms(ey)}
    mx, my = [], []  # against the OptoTrak's measured plane (what the paper's Table 2 is)
    for c in cycles:
        if c["tilt_est"] is not None and c.get("tilt_meas") is not None:
            mx.append(abs(c["tilt_est"][0] - c["tilt_meas"][0]))
            my.append(abs(c["tilt_est"][1] - c["tilt_meas"][1]))
    out["tilt_error_meas_deg"] = {"x": _ms(mx), "y": _ms(my)} if mx else None
    rx = [abs(c["tilt_refined"][0] - c["tilt_true"][0]) for c in cycles if c.get("tilt_refined") and c["tilt_true"]]
    ry = [abs(c["tilt_refined"][1] - c["tilt_true"][1]) for c in cycles if c.get("tilt_refined") and c["tilt_true"]]
    out["tilt_error_refined_deg"] = {"x": _ms(rx), "y": _ms(ry)} if rx else None
    checks = [c["station_check_ok"] for c in cycles if c.get("station_check_ok") is not None]
    out["station_check_failed"] = int(sum(not ok for ok in checks)) if checks else None
    out["image_tilt"] = image_tilt_attribution(cycles)
    per_hole = []
    for h in part.holes:
        pts = np.array([a["local_mm"] for a in atts if a["hole"] == h.id], float).reshape(-1, 3)
        refs = np.array([a["ref_mm"] for a in atts if a["hole"] == h.id], float).reshape(-1, 3)
        row: dict[str, Any] = {"id": h.id, "n": int(len(pts)), "screw": h.screw, "fit": h.fit,
                               "allowance_mm": float(h.max_misalignment_mm)}
        if len(pts) >= 2:
            st = iso9283_position(pts, refs.mean(0))
            dev = pts - st.barycentre
            stxy = iso9283_position(np.c_[pts[:, :2], np.zeros(len(pts))], np.r_[refs.mean(0)[:2], 0.0])
            row.update(accuracy_mm=st.accuracy, repeatability_mm=st.repeatability,
                       accuracy_xy_mm=stxy.accuracy, repeatability_xy_mm=stxy.repeatability, d_mean_mm=st.d_mean,
                       s_d_mm=st.s_d, barycentre_mm=[float(v) for v in st.barycentre],
                       reference_mm=[float(v) for v in refs.mean(0)],
                       bias_mm=[float(v) for v in st.barycentre - refs.mean(0)],
                       sd_xyz_mm=[float(v) for v in dev.std(0, ddof=1)],
                       deviations_xy_mm=[[float(d[0]), float(d[1])] for d in dev])
        else:
            row.update(accuracy_mm=None, repeatability_mm=None)
        meas = np.array([a["local_meas_mm"] for a in atts if a["hole"] == h.id and "local_meas_mm" in a],
                        float).reshape(-1, 3)
        if len(meas) >= 2 and len(meas) == len(pts):
            sm = iso9283_position(meas, refs.mean(0))
            smxy = iso9283_position(np.c_[meas[:, :2], np.zeros(len(meas))], np.r_[refs.mean(0)[:2], 0.0])
            row.update(accuracy_meas_mm=sm.accuracy, repeatability_meas_mm=sm.repeatability,
                       accuracy_xy_meas_mm=smxy.accuracy, repeatability_xy_meas_mm=smxy.repeatability,
                       sd_xyz_meas_mm=[float(v) for v in (meas - sm.barycentre).std(0, ddof=1)],
                       bias_meas_mm=[float(v) for v in sm.barycentre - refs.mean(0)],
                       deviations_xy_meas_mm=[[float(d[0]), float(d[1])] for d in meas - sm.barycentre])
        per_hole.append(row)
    out["per_hole"] = per_hole
    out["cycle_time_s"] = _ms(c["time_s"] for c in cycles)
    out["parallel_saving_s"] = _ms(c["parallel_saving_s"] for c in cycles)
    out["station_branch_s"] = _ms(c["station_branch_s"] for c in cycles)
    out["errors"] = [{"seed": c["seed"], "error": c["error"]} for c in cycles if c.get("error")]
    out["statuses"] = {s: sum(c["status"] == s for c in cycles) for s in sorted({c["status"] for c in cycles})}
    out["double_screws"] = int(sum(c.get("double_screws", 0) for c in cycles))
    codes: dict[str, int] = {}
    for a in atts:
        codes[a["code"]] = codes.get(a["code"], 0) + 1
    out["codes"] = codes
    return out


def image_tilt_attribution(cycles: list[dict]) -> dict[str, dict[str, Any]]:
    """Per station camera, where the image-plane tilt error comes from: its mean |error| with the
    cycle's ROI and with the true box (the paper's method only), and how it grows with the part's
    tilt (least-squares slope of |error| over |true tilt|, deg per deg; with its value at 0)."""
    out: dict[str, dict[str, Any]] = {}
    cams = sorted({cam for c in cycles for cam in (c.get("station_image_tilt") or {})})
    for cam in cams:
        rows = [c["station_image_tilt"][cam] for c in cycles if cam in (c.get("station_image_tilt") or {})]
        t = np.array([abs(r["true_deg"]) for r in rows])
        e = np.array([abs(r["error_deg"]) for r in rows])
        row: dict[str, Any] = {"n": len(rows), "error_deg": _ms(e)}
        if len(rows) >= 3 and np.ptp(t) > 0:
            slope, at0 = np.polyfit(t, e, 1)
            row.update(per_deg_of_tilt=float(slope), at_zero_tilt_deg=float(at0))
        boxed = [r for r in rows if "true_box_error_deg" in r]
        if boxed:
            tb = np.array([abs(r["true_box_error_deg"]) for r in boxed])
            row["true_box_error_deg"] = _ms(tb)
            tt = np.array([abs(r["true_deg"]) for r in boxed])
            if len(boxed) >= 3 and np.ptp(tt) > 0:  # the method's own growth, the model's box aside
                slope, at0 = np.polyfit(tt, tb, 1)
                row.update(true_box_per_deg_of_tilt=float(slope), true_box_at_zero_tilt_deg=float(at0))
        out[cam] = row
    return out


@dataclass
class CampaignResult:
    report: dict
    cycles: dict[str, list[dict]] = field(default_factory=dict)


# ------------------------------------------------------------------------------ campaign

def load_part_for(tree: str, cell: str | None = None):
    """The part a tree's cycles screw (one throw-away session, no ticks)."""
    from screwdrive.executive.run.session import open_session

    s = open_session(tree, cell=cell, seed=0, journal=":memory:")
    try:
        return s.part
    finally:
        s.close("interrupted", "part lookup")


def run_campaign(tree: str, cycles: int, seed: int = 0, jobs: int = 1, baseline: str | None = None,
                 cell: str | None = None, noise: dict | None = None, method: str = "default",
                 stream=sys.stderr, executor: Executor | None = None) -> tuple[dict, dict[str, list[dict]]]:
    """N cycles (seeds seed..seed+N-1) with ``method``, and the same seeds with ``baseline``."""
    t0 = time.perf_counter()
    part = load_part_for(tree, cell)
    seeds = list(range(seed, seed + cycles))
    specs = [CycleSpec(tree, s, method, cell, noise) for s in seeds]
    if baseline:
        specs += [CycleSpec(tree, s, baseline, cell, noise) for s in seeds]
    ran = cycle_run(specs, jobs, label=f"{method}" + (f"+{baseline}" if baseline else ""), stream=stream,
                    executor=executor)
    res = ran.results
    main = [r for r in res if r["method"] == method]
    rep = aggregate(main, part)
    rep.update(tree=str(tree), method=method, seeds=seeds, jobs=jobs, noise_override=noise or None,
               executor=ran.stats.executor, retried=ran.stats.retried, lost=ran.stats.lost)
    per = {method: main}
    if baseline:
        bl = [r for r in res if r["method"] == baseline]
        rep["baseline"] = aggregate(bl, part)
        rep["baseline"]["method"] = baseline
        per[baseline] = bl
    rep["wall_s"] = time.perf_counter() - t0
    return rep, per


# ------------------------------------------------------------------------------ error budget

def noise_sources(profile=None) -> dict[str, dict]:
    """The profile's random sources, grouped as a user would improve them, each as the partial
    noise override that switches it OFF (spreads to scale 0, camera noise levels to 0)."""
    from screwdrive.devices.sim.noise import load_noise_profile

    p = profile or load_noise_profile()
    off = {"scale": 0.0}
    return {
        "placement": {"placement": {k: off for k in p.placement.__dataclass_fields__}},
        "docking": {"docking": {k: off for k in p.docking.__dataclass_fields__}},
        "arm repeatability": {"arm": {"repeatability_mm": off, "repeatability_deg": off}},
        "arm accuracy": {"arm": {"accuracy": None}},
        "floor tilt and settle": {"base": {"dock_settle": None}},
        "gripper compliance": {"gripper": None},
        "calibration residual": {"calibration": {k: off for k in p.calibration.__dataclass_fields__}},
        "camera noise": {"arm_camera": {"read_noise_e": {"value": 0.0}},
                         "station_camera": {"noise_sigma_dn": {"value": 0.0}}},
    }


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _sq_error(cycles: list[dict]) -> float:
    """Mean squared 3D error of attained tips against their reference (mm^2): bias^2 + spread^2."""
    e = [np.sum((np.asarray(a["local_mm"]) - np.asarray(a["ref_mm"])) ** 2) for c in cycles for a in c["attempts"]]
    return float(np.mean(e)) if e else math.nan


def attribute(tree: str, cycles: int, seed: int = 0, jobs: int = 1, cell: str | None = None,
              method: str = "default", stream=sys.stderr, executor: Executor | None = None) -> dict:
    """Each source alone (all others off) on the same seeds; its share of the per-hole error.

    The share is of the mean squared tip error (bias² + scatter², i.e. what ΔL² and r² are made
    of) above the all-off floor; shares are normalised to 1 and are additive only as far as the
    sources are independent. Shot noise and blur stay on in every run (they are not noise levels
    of the profile but the sensor model), so the floor is not zero.
    """
    part = load_part_for(tree, cell)
    srcs = noise_sources()
    all_off: dict = {}
    for ov in srcs.values():
        all_off = _merge(all_off, ov)
    seeds = list(range(seed, seed + cycles))
    runs = {"all off": all_off}
    for name in srcs:
        others: dict = {}
        for o, ov in srcs.items():
            if o != name:
                others = _merge(others, ov)
        runs[name] = others
    specs = [CycleSpec(tree, s, method, cell, ov) for ov in runs.values() for s in seeds]
    res = run_cycles(specs, jobs, label="attribute", stream=stream, executor=executor)
    by = {name: res[i * len(seeds):(i + 1) * len(seeds)] for i, name in enumerate(runs)}
    floor = _sq_error(by["all off"])
    rows = []
    for name, cs in by.items():
        agg = aggregate(cs, part)
        acc = [h["accuracy_mm"] for h in agg["per_hole"] if h.get("accuracy_mm") is not None]
        rep_ = [h["repeatability_mm"] for h in agg["per_hole"] if h.get("repeatability_mm") is not None]
        rows.append({"source": name, "mse_mm2": _sq_error(cs), "accuracy_mm": float(np.mean(acc)) if acc else None,
                     "repeatability_mm": float(np.mean(rep_)) if rep_ else None, "insertions": agg["insertions"],
                     "successes": agg["successes"],
                     "tilt_error_deg": {ax: agg["tilt_error_deg"][ax]["mean"] for ax in ("x", "y")}})
    excess = {r["source"]: max(0.0, r["mse_mm2"] - floor) for r in rows if r["source"] != "all off"
              and math.isfinite(r["mse_mm2"])}
    tot = sum(excess.values())
    for r in rows:
        r["share"] = (excess.get(r["source"], 0.0) / tot if tot > 0 else None) if r["source"] != "all off" else None
    rows.sort(key=lambda r: -1.0 if r["source"] == "all off" else -(r["share"] or 0.0))
    rows = [r for r in rows if r["source"] == "all off"] + [r for r in rows if r["source"] != "all off"]
    dominant = next((r["source"] for r in rows if r["source"] != "all off"), None)
    return {"cycles_per_source": cycles, "floor_mse_mm2": floor, "sources": rows, "dominant": dominant,
            "note": "Share: of the mean squared tip error (bias² + scatter²) above the all-off floor, "
                    "each source alone on the same seeds. Shot noise and blur stay on throughout."}


# ------------------------------------------------------------------------------ capability

def capability(attempts: list[dict], screws: list[str], fits: list[str], part, engagement_mm: float,
               chamfer: str = "scale") -> list[dict]:
    """Predicted insertion success per screw size and ISO 273 fit from a campaign's true contacts.

    Each recorded contact's true lateral error and tool tilt are replayed against another hole:
    success when lateral + tan(tilt) * engagement <= eq. 25's allowance (D_h = max(ISO 273
    clearance, chamfer diameter)). ``chamfer``: ``scale`` = the part file's chamfer diameter
    scaled with the screw (5.1 mm for M4 -> 1.275 d), ``part`` = the part file's diameter as is,
    ``none`` = no chamfer. Assumes the positioning error does not depend on the hole size (the
    arm camera sees smaller holes with fewer pixels: not modelled here).
    """
    from screwdrive.perception.metrics import clopper_pearson
    from screwdrive.perception.part import clearance_diameter_mm, max_misalignment_mm, nominal_diameter_mm

    ref = part.holes[0]
    ratio = (ref.chamfer_mm or 0.0) / ref.screw_diameter_mm
    lat = np.array([a["lateral_mm"] for a in attempts], float)
    tilt = np.array([a["tilt_deg"] for a in attempts], float)
    mis = lat + np.tan(np.radians(tilt)) * engagement_mm
    rows = []
    for s in screws:
        d = nominal_diameter_mm(s)
        ch = {"scale": ratio * d, "part": ref.chamfer_mm or 0.0, "none": 0.0}[chamfer]
        for f in fits:
            D = clearance_diameter_mm(s, f)
            allow = max_misalignment_mm(D, d, ch)
            ok = int(np.sum(mis <= allow)) if len(mis) else 0
            p99 = float(np.percentile(mis, 99)) if len(mis) else None
            ci = clopper_pearson(ok, len(mis)) if len(mis) else (None, None)
            rows.append({"screw": s, "fit": f, "hole_mm": D, "chamfer_mm": round(ch, 3), "allowance_mm": allow,
                         "n": int(len(mis)), "successes": ok, "success": ok / len(mis) if len(mis) else None,
                         "success_ci95": list(ci), "misalignment_p99_mm": p99,
                         # how far the worst 1 % of contacts stay inside the allowance (negative: outside)
                         "margin_p99_mm": None if p99 is None else float(allow - p99)})
    return rows
