"""``screwdrive calibrate angle|tcp`` (paper 4.3): fit samples, print residuals, write a cell file.

Sample files (CSV with a header):

- angle: ``camera,alpha_ws_deg,alpha_cam_deg`` (inclinometer vs the camera's Alg. 1 tilt before
  the offset); eq. 10 gives ``delta_j`` per camera -> ``calibration.stations.<cam>.delta_cal_deg``.
- tcp: ``pc_x_mm,pc_y_mm,pc_z_mm,ptcp_x_mm,ptcp_y_mm,ptcp_z_mm`` (a point in the camera frame and
  the same point in the TCP frame, touched); eq. 12 by Levenberg-Marquardt ->
  ``calibration.T_F_C`` and ``calibration.T_F_TCP``. Eq. 12 only constrains the product
  F_H_TCP^-1 F_H_C (the points never see the flange), so a weak prior keeps both near the cell's
  CAD values and the product takes the correction; C_H_TCP (eq. 11) is what is determined.
- tcp, joint (what ``simulate_tcp`` writes, ``screwdrive calibrate plan`` lists the poses):
  ``JOINT_HEADER``: the point in the camera frame, the flange pose where the camera saw it and the
  flange pose where the tip touched it, at another orientation. Fitting F_H_C and the tip's
  translation together removes eq. 12's gauge; per-point residuals over ``MAX_RESIDUAL_MM`` and
  an ill-conditioned Jacobian are reported with what to re-do, and the cell is then not written.

- touchup (``JOINT_HEADER`` too, after tcp): a seated reference part's holes viewed from the
  cycle's view pose and touched keeping that orientation; the camera-seen point minus the touched
  tip, through the cell's calibration, is the arm's local error, fitted affine over the part
  (``perception.calibration.fit_local_accuracy``) -> ``calibration.accuracy_map``.

``simulate_*`` make such files on the twin by running the procedure (devices/sim/calibration_procedure).
Writing a cell that runs on the twin also pins the twin's truth (``geometry.twin_truth``), so the
calibrated nominal values are what changes, not the truth they were calibrated against.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from screwdrive.spec.errors import UserError

if TYPE_CHECKING:
    from screwdrive.devices.cell import Cell, CellFile
    from screwdrive.devices.sim.world import SimWorld

ANGLE_HEADER = ["camera", "alpha_ws_deg", "alpha_cam_deg"]
TCP_HEADER = ["pc_x_mm", "pc_y_mm", "pc_z_mm", "ptcp_x_mm", "ptcp_y_mm", "ptcp_z_mm"]
# The joint procedure: the point in the camera frame, then the flange pose at the view and at the
# touch as the UR reports it with its TCP set to zero (x, y, z in mm, rotation vector in rad).
_POSE = ["x_mm", "y_mm", "z_mm", "rx_rad", "ry_rad", "rz_rad"]
JOINT_HEADER = ["pc_x_mm", "pc_y_mm", "pc_z_mm"] + [f"view_{c}" for c in _POSE] + [f"touch_{c}" for c in _POSE]
#: A point whose residual exceeds this is re-done (about four times the rms scatter on the twin: the
#: camera's depth error 0.04 mm, a touch centred to 0.02 mm, the arm's repeatability).
MAX_RESIDUAL_MM = 0.2


class CalibrationInputError(UserError, ValueError):
    pass


def _joint_samples(rows) -> np.ndarray:
    """The joint procedure's CSV rows as numbers, every one finite."""
    try:
        A = np.array([[float(r[h]) for h in JOINT_HEADER] for r in rows])
    except (ValueError, TypeError) as exc:
        raise CalibrationInputError(f"bad number in the samples: {exc}") from exc
    if not np.all(np.isfinite(A)):
        raise CalibrationInputError("the samples hold a non-finite number")
    return A


def _write_joint_csv(out: Path, rows) -> None:
    """Rows of the joint procedure's columns (``JOINT_HEADER``) as the CSV its fits read."""
    from screwdrive.executive.studies.cell_edit import write_atomic

    write_atomic(out, ",".join(JOINT_HEADER) + "\n" + "".join(",".join(f"{v:.6f}" for v in r) + "\n" for r in rows))


def _twin(cell: str | None, seed: int = 0) -> tuple[Path, CellFile, Cell, SimWorld]:
    """(cell path, cell file, cell, its simulated world): the twin a calibration is simulated on."""
    from screwdrive.devices.cell import default_cell_path, load_cell, read_cell_file
    from screwdrive.devices.clock import VirtualClock
    from screwdrive.devices.sim.probe import twin_world

    path = Path(cell) if cell else default_cell_path()
    c = load_cell(path, VirtualClock(), seed=seed)
    world = twin_world(c)
    if world is None:
        raise CalibrationInputError(f"{path}: not a twin cell (no sim devices): nothing to simulate")
    return path, read_cell_file(path), c, world


def simulate_angle(cell: str | None, out: Path, n: int = 10, seed: int = 0, method: str = "default",
                   max_yaw_deg: float = 2.0) -> int:
    """Eq. 10 on the twin: N tilted placements, each camera's Alg. 1 tilt vs the inclinometer; the
    jig turns the part by up to ``max_yaw_deg`` too (the placement's yaw range), recorded in
    ``yaw_deg`` so the yaw coupling is fitted with the offset."""
    from screwdrive.devices.sim.calibration_procedure import angle_observations
    from screwdrive.perception.station import estimate_for_camera

    _, cf, c, world = _twin(cell)
    obs = angle_observations(world, {k: s.measures for k, s in cf.calibration.stations.items()}, n, seed=seed,
                             max_yaw_deg=max_yaw_deg)
    rows = 0
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*ANGLE_HEADER, "yaw_deg"])
        for o in obs:
            # held to where this camera can see the part, like the cycle's estimates: an
            # observation the gates do not vouch for is not a calibration sample
            est = estimate_for_camera(o.image, cf.calibration, o.camera, c.part, None, method, delta_cal_deg=0.0)
            if est.status == "ok":
                w.writerow([o.camera, f"{o.alpha_ws_deg:.1f}", f"{est.tilt_deg:.5f}", f"{o.yaw_deg:.1f}"])
                rows += 1
    return rows


def simulate_tcp(cell: str | None, out: Path, n: int = 25, seed: int = 0) -> int:
    """The joint procedure on the twin: ``touch_plan(n)`` viewed and touched, one row per point."""
    from screwdrive.devices.sim.calibration_procedure import joint_observations
    from screwdrive.perception.calibration import touch_plan

    _, _, _, world = _twin(cell)
    rows = joint_observations(world, touch_plan(max(n, 4)), seed=seed)
    _write_joint_csv(out, rows)
    return len(rows)


def touchup_points(cf: CellFile, part, n: int) -> tuple[list[str], np.ndarray]:
    """The touch-up's plan: the seated reference part's hole centres (WS, m), in turn, ``n`` touches
    in all (each hole re-imaged and re-touched on every round): the holes span the extent the
    screwing needs, at its height, and a tip centres itself in a chamfered hole."""
    T_WS_P = cf.calibration.T_WS_P_nominal(part)
    ids = [part.hole_ids[i % len(part.hole_ids)] for i in range(n)]
    pts = np.array([T_WS_P[:3, :3] @ part.hole(h).position_m + T_WS_P[:3, 3] for h in ids])
    return ids, pts


def simulate_touchup(cell: str | None, out: Path, n: int = 24, seed: int = 0) -> int:
    """The touch-up on the twin (devices/sim/calibration_procedure.touchup_observations)."""
    from screwdrive.devices.sim.calibration_procedure import touchup_observations

    _, cf, c, world = _twin(cell)
    _, pts = touchup_points(cf, c.part, n)
    rows = touchup_observations(world, pts, seed=seed)
    _write_joint_csv(out, rows)
    return len(rows)


#: A touch-up point whose residual from the fitted map exceeds this is re-done (about four times
#: the twin's per-touch scatter: the camera's depth 0.04 mm, the centring 0.02 mm, repeatability).
TOUCHUP_MAX_RESIDUAL_MM = 0.15


def fit_touchup(rows: list[dict], cell_path: str | None = None,
                max_residual_mm: float = TOUCHUP_MAX_RESIDUAL_MM) -> dict:
    """The local accuracy map from touch-up rows (``JOINT_HEADER``), through the cell's calibrated
    camera and tip: per touch, the point the camera saw minus the tip the controller's pose puts on
    it, fitted affine in the tip's position (``perception.calibration.fit_local_accuracy``)."""
    from screwdrive.devices.cell import default_cell_path, read_cell_file
    from screwdrive.perception.calibration import fit_local_accuracy

    A = _joint_samples(rows)
    cf = read_cell_file(Path(cell_path) if cell_path else default_cell_path())
    F_H_C, t_tcp = cf.calibration.T_F_C.T, cf.calibration.T_F_TCP.T[:3, 3]
    seen, tip = [], []
    for r in A:
        Tv, Tt = _ur_pose(r[3:9]), _ur_pose(r[9:15])
        seen.append((Tv @ F_H_C @ np.append(r[:3] / 1000.0, 1.0))[:3])
        tip.append(Tt[:3, :3] @ t_tcp + Tt[:3, 3])
    P, E = np.array(tip), np.array(seen) - np.array(tip)
    try:
        m = fit_local_accuracy(P, E)
    except ValueError as exc:
        raise CalibrationInputError(f"touch-up refused: {exc}") from exc
    res_mm = np.linalg.norm(m.residuals_m, axis=1) * 1000
    redo = [int(i) for i in np.flatnonzero(res_mm > max_residual_mm)]
    warnings = [f"touch {i + 1} (CSV line {i + 2}): residual {res_mm[i]:.3f} mm > {max_residual_mm:g} mm: re-seat the "
                "tip in the hole (bit seated, no contact force), re-image it, replace the row and fit again"
                for i in redo]
    if m.directions < 3:
        note = "the touches lie in a plane: the map holds along its normal (screw at the touched height)"
    else:
        note = "the touches span a volume"
    return {"map": m, "n": len(A), "residuals_mm": res_mm, "redo": redo, "warnings": warnings, "note": note,
            "max_residual_mm": max_residual_mm, "errors_mm": np.linalg.norm(E, axis=1) * 1000}


def accuracy_spec(m, n: int) -> dict:
    """A fitted LocalAccuracyMap as the cell file's ``calibration.accuracy_map``."""
    r = lambda v, d=7: [round(float(x), d) for x in v]  # noqa: E731
    return {"origin_m": r(m.origin_m), "offset_mm": r(m.offset_m * 1000, 5),
            "gradient": [r(row, 6) for row in m.gradient], "lo_m": r(m.lo_m), "hi_m": r(m.hi_m),
            "tool_turn": "view", "n": int(n), "rms_mm": round(m.rms_m * 1000, 5)}


def tcp_header(path: Path) -> list[str]:
    """The joint procedure's header when the file has its columns, else eq. 12's."""
    try:
        with open(path, newline="") as fh:
            first = next(csv.reader(fh), [])
    except OSError as exc:
        raise CalibrationInputError(f"{path}: {exc.strerror}") from exc
    return JOINT_HEADER if all(h in first for h in JOINT_HEADER) else TCP_HEADER


def read_csv(path: Path, header: list[str]) -> list[dict]:
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise CalibrationInputError(f"{path}: {exc.strerror}") from exc
    if not rows:
        raise CalibrationInputError(f"{path}: no samples")
    missing = [h for h in header if h not in rows[0]]
    if missing:
        raise CalibrationInputError(f"{path}: missing column(s) {', '.join(missing)}; expected {','.join(header)}")
    return rows


def fit_angle(rows: list[dict]) -> dict[str, dict]:
    """Eq. 10 per camera: delta, N, residuals (alpha_ws - (alpha_cam + delta)). With a ``yaw_deg``
    column that varies (placements at several yaws), ``alpha_ws - alpha_cam = delta + k yaw`` is
    fitted instead: k is the camera's yaw coupling (the edge seen in perspective), which the cycle
    removes once the arm has registered the part's yaw."""
    from screwdrive.perception.calibration import angular_offset

    out = {}
    for cam in sorted({r["camera"] for r in rows}):
        mine = [r for r in rows if r["camera"] == cam]
        try:
            ws = np.array([float(r["alpha_ws_deg"]) for r in mine])
            cm = np.array([float(r["alpha_cam_deg"]) for r in mine])
            yaw = np.array([float(r.get("yaw_deg") or 0.0) for r in mine])
        except ValueError as exc:
            raise CalibrationInputError(f"camera {cam}: {exc}") from exc
        if not (np.all(np.isfinite(ws)) and np.all(np.isfinite(cm)) and np.all(np.isfinite(yaw))):
            raise CalibrationInputError(f"camera {cam}: a non-finite angle in the samples")
        k = None
        if len(ws) >= 3 and float(np.ptp(yaw)) >= 0.5:
            A = np.c_[np.ones_like(yaw), yaw]
            (d, k), *_ = np.linalg.lstsq(A, ws - cm, rcond=None)
            d, k = float(d), float(k)
            res = ws - (cm + d + k * yaw)
        else:
            d = angular_offset(ws, cm)
            res = ws - (cm + d)
        out[cam] = {"delta_cal_deg": d, "n": int(len(ws)), "rms_deg": float(np.sqrt(np.mean(res ** 2))),
                    "max_abs_deg": float(np.max(np.abs(res)))}
        if k is not None:
            out[cam]["yaw_coupling"] = k
    return out


def fit_tcp(rows: list[dict], cell_path: str | None = None) -> dict:
    from screwdrive.devices.cell import default_cell_path, read_cell_file
    from screwdrive.perception.calibration import calibrate_camera_tcp

    try:
        P = np.array([[float(r[h]) for h in TCP_HEADER] for r in rows]) / 1000.0
    except ValueError as exc:
        raise CalibrationInputError(f"bad number in the samples: {exc}") from exc
    if len(P) < 3:
        raise CalibrationInputError("eq. 12 needs at least three point pairs")
    cf = read_cell_file(Path(cell_path) if cell_path else default_cell_path())
    F_H_TCP0 = cf.calibration.T_F_TCP.T
    sol = calibrate_camera_tcp(P[:, :3], P[:, 3:], cf.calibration.T_F_C.T, F_H_TCP0)
    T = np.linalg.inv(sol.F_H_TCP) @ sol.F_H_C  # TCP_H_C: the only thing eq. 12 determines
    # Gauge: any G with (G F_H_C, G F_H_TCP) fits equally, but the cycle uses each factor on its
    # own (camera view pose, flange target). Keep F_H_TCP at the cell's value and put the whole
    # correction into F_H_C = F_H_TCP0 TCP_H_C (the weak prior alone leaves the split arbitrary).
    F_H_C = F_H_TCP0 @ T
    res = (P[:, :3] @ T[:3, :3].T + T[:3, 3]) - P[:, 3:]
    return {"F_H_C": F_H_C, "F_H_TCP": F_H_TCP0, "C_H_TCP": np.linalg.inv(T), "n": int(len(P)),
            "rms_mm": sol.rms_m * 1000, "residuals_mm": np.linalg.norm(res, axis=1) * 1000, "success": sol.success}


def _ur_pose(row: np.ndarray) -> np.ndarray:
    from screwdrive.perception.geometry import make_pose

    return make_pose(Rotation.from_rotvec(row[3:6]), row[:3] / 1000.0)


def fit_tcp_joint(rows: list[dict], cell_path: str | None = None,
                  max_residual_mm: float = MAX_RESIDUAL_MM) -> dict:
    """F_H_C and the tip's translation fitted together from viewed-and-touched points.

    The tool's rotation in the flange stays the cell's (a point touched by a tip says nothing
    about the bit's axis); the result says which points to re-do and whether the poses separated
    the camera from the tip (the Jacobian's condition number)."""
    from screwdrive.devices.cell import default_cell_path, read_cell_file
    from screwdrive.perception.calibration import CONDITION_WARN, calibrate_camera_tcp_joint

    A = _joint_samples(rows)
    if len(A) < 4:
        raise CalibrationInputError("the joint fit needs at least four points (nine unknowns)")
    cf = read_cell_file(Path(cell_path) if cell_path else default_cell_path())
    F_H_TCP0 = cf.calibration.T_F_TCP.T
    Tv = np.array([_ur_pose(r[3:9]) for r in A])
    Tt = np.array([_ur_pose(r[9:15]) for r in A])
    sol = calibrate_camera_tcp_joint(A[:, :3] / 1000.0, Tv, Tt, cf.calibration.T_F_C.T, F_H_TCP0[:3, 3],
                                     outlier_m=max_residual_mm / 1000.0)
    F_H_TCP = F_H_TCP0.copy()
    F_H_TCP[:3, 3] = sol.t_F_TCP
    res_mm = np.linalg.norm(sol.residuals_m, axis=1) * 1000
    redo = [int(i) for i in np.flatnonzero(res_mm > max_residual_mm)]
    warnings = []
    if not sol.well_conditioned:
        warnings.append(f"the poses do not separate the camera from the tool tip (condition {sol.condition:.3g} > "
                        f"{CONDITION_WARN:g}): touch at more orientations, turned up to +-30 deg about the tool "
                        "axis and tilted up to +-15 deg (`screwdrive calibrate plan`), not at more points")
    for i in redo:
        warnings.append(f"point {i + 1} (CSV line {i + 2}): residual {res_mm[i]:.3f} mm > {max_residual_mm:g} mm: "
                        "re-touch it (tip centred on the mark, bit seated, no contact force), re-image it (mark "
                        "whole and in focus, arm still), replace the row and fit again")
    return {"F_H_C": sol.F_H_C, "F_H_TCP": F_H_TCP, "C_H_TCP": np.linalg.inv(sol.F_H_C) @ F_H_TCP,
            "n": int(len(A)), "rms_mm": sol.rms_m * 1000, "residuals_mm": res_mm, "success": sol.success,
            "condition": sol.condition, "singular_values": sol.singular_values,
            "sigma_t_TCP_mm": sol.sigma_t_TCP_m * 1000, "sigma_t_C_mm": sol.sigma_t_C_m * 1000,
            "redo": redo, "warnings": warnings, "joint": True, "max_residual_mm": max_residual_mm}


def pose_spec(T: np.ndarray) -> dict:
    """A 4x4 pose as a cell file's {xyz, rpy_deg} (extrinsic x-y-z, as PoseSpec reads it)."""
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)
    return {"xyz": [round(float(v), 7) for v in T[:3, 3]], "rpy_deg": [round(float(v), 5) for v in rpy]}


def write_cell(src: str | None, dst: Path, angle: dict | None = None, tcp: dict | None = None,
               accuracy: dict | None = None) -> Path:
    """Write ``src`` (the default cell when None) with the calibration results to ``dst``.

    The source's text is edited, not re-dumped (``cell_edit``): its comments and layout are kept,
    relative paths stay relative (rewritten when ``dst`` is in another folder), and ``dst`` is
    replaced atomically after the result has been read back as a cell, so a failure leaves
    ``dst`` as it was. On a twin cell the current truth is pinned in ``geometry.twin_truth``
    first (see SimWorld), so the calibrated values do not move the truth.
    """
    from screwdrive.devices.cell import default_cell_path, read_cell_file
    from screwdrive.executive.studies.cell_edit import edit_values, rebased_paths, write_atomic
    from screwdrive.spec import schema

    sp = Path(src) if src else default_cell_path()
    data = schema.plain(schema.load(sp))  # the bounded reader every user file goes through
    text = sp.read_text(encoding="utf-8")
    edits: dict[tuple[str, ...], object] = dict(rebased_paths(text, sp, dst))
    sim = any(d.get("type") == "sim" for d in data.get("devices", {}).values())
    if tcp is not None and sim and not data.get("geometry", {}).get("twin_truth"):
        world = _twin(str(sp))[3]
        edits[("geometry", "twin_truth")] = {"T_F_C": pose_spec(world.T_F_C), "T_F_TCP": pose_spec(world.T_F_TCP)}
    if angle:
        for cam, r in angle.items():
            if cam not in data["calibration"]["stations"]:
                raise CalibrationInputError(f"{sp}: no station camera {cam!r} in the cell")
            edits[("calibration", "stations", cam, "delta_cal_deg")] = round(float(r["delta_cal_deg"]), 5)
            if r.get("yaw_coupling") is not None:
                edits[("calibration", "stations", cam, "yaw_coupling")] = round(float(r["yaw_coupling"]), 5)
    if tcp:
        edits[("calibration", "T_F_C")] = pose_spec(tcp["F_H_C"])
        edits[("calibration", "T_F_TCP")] = pose_spec(tcp["F_H_TCP"])
    if accuracy:
        edits[("calibration", "accuracy_map")] = accuracy_spec(accuracy["map"], accuracy["n"])
    out = edit_values(text, edits, where=str(sp))
    write_atomic(dst, out, check=read_cell_file)
    return dst
