"""What the tracer logs from the blackboard and the cell: images with overlays, the 3D world,
scalars. Every adapter is duck-typed on attributes (the behaviours' result types evolve) and
logs only what it finds; the tracer catches anything that still goes wrong.

Only tracer modules import rerun (DESIGN.md, layering).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import rerun as rr
from screwdrive.behaviours import keys

JPEG_QUALITY = 85
MAX_BLACKBOARD_ARRAY = 16  # arrays larger than this are summarised by shape, not logged
IDLE_EVERY = 5  # ticks between pose queries of a device that stands still
TRUTH_EVERY = 20  # ticks between reads of the twin's truth


# -- small helpers ------------------------------------------------------------------------------
def first_attr(obj: Any, names: Iterable[str], default: Any = None) -> Any:
    """The first of ``names`` that ``obj`` has (attribute or mapping key) and is not None."""
    if obj is None:
        return default
    for name in names:
        value = obj.get(name) if isinstance(obj, dict) else getattr(obj, name, None)
        if callable(value) and not isinstance(value, np.ndarray) and name.endswith("()"):
            value = value()
        if value is not None:
            return value
    return default


def as_pose(value: Any) -> np.ndarray | None:
    """A 4x4 homogeneous matrix, or None."""
    if value is None:
        return None
    for attr in ("T", "matrix", "T_C_P", "pose"):  # wrappers like PlanePose
        if not isinstance(value, np.ndarray) and hasattr(value, attr):
            value = getattr(value, attr)
            break
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    return a if a.shape == (4, 4) else None


def as_points2d(value: Any) -> np.ndarray | None:
    if value is None:
        return None
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if a.ndim == 2 and a.shape[1] >= 2 and len(a):
        return a[:, :2]
    return None


def transform(T: np.ndarray) -> rr.Transform3D:
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])


def pose_summary(T: np.ndarray) -> dict[str, Any]:
    from scipy.spatial.transform import Rotation

    return {"xyz_m": [float(x) for x in T[:3, 3]],
            "rpy_deg": [float(x) for x in Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)]}


def scalar_fields(obj: Any) -> dict[str, Any]:
    """The plain (number / string / bool) fields of a dataclass-like object."""
    out: dict[str, Any] = {}
    items = obj.items() if isinstance(obj, dict) else getattr(obj, "__dict__", {}).items()
    for k, v in items:
        if k.startswith("_"):
            continue
        if isinstance(v, (bool, int, float, str, np.floating, np.integer)):
            out[k] = v.item() if isinstance(v, np.generic) else v
        elif hasattr(v, "value") and isinstance(v.value, str):  # enums
            out[k] = v.value
    return out


def fingerprint(value: Any) -> Any:
    """Cheap change detection for a blackboard value (not a deep hash: large arrays by identity)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.ndarray):
        return value.tobytes() if value.size <= MAX_BLACKBOARD_ARRAY else (id(value), value.shape)
    if isinstance(value, dict):
        return tuple((k, fingerprint(v) if isinstance(v, (bool, int, float, str)) else _obj_print(v))
                     for k, v in value.items())
    if isinstance(value, (list, tuple)):
        if len(value) <= 64:
            return (len(value),) + tuple(x if x is None or isinstance(x, (bool, int, float, str)) else _obj_print(x)
                                         for x in value)
        return (id(value), len(value))
    return _obj_print(value)


def _obj_print(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tobytes() if v.size <= MAX_BLACKBOARD_ARRAY else (id(v), v.shape)
    d = getattr(v, "__dict__", None)
    if d is None:
        return id(v)
    plain = tuple(x for x in d.values() if x is None or isinstance(x, (bool, int, float, str)))
    if len(plain) == len(d):  # all plain fields: equal values are the same value, whatever the object
        return (type(v).__name__,) + plain
    return (id(v),) + plain


def encode_jpeg(image: np.ndarray) -> bytes | None:
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    return buf.tobytes() if ok else None


def mask_outline(mask: Any) -> list[np.ndarray]:
    """Contours of a binary mask (a few hundred bytes instead of a full segmentation image)."""
    import cv2

    m = np.asarray(mask)
    if m.ndim != 2 or not m.size:
        return []
    contours, _ = cv2.findContours((m > 0).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return [np.vstack([c[:, 0, :], c[:1, 0, :]]).astype(np.float32) for c in contours if len(c) >= 3]


def as_box(value: Any) -> tuple[float, float, float, float] | None:
    """(x0, y0, x1, y1) from a tuple, an array or an object with x0/y0/x1/y1 (or x, y, w, h)."""
    if value is None:
        return None
    if hasattr(value, "x0"):
        return (float(value.x0), float(value.y0), float(value.x1), float(value.y1))
    if hasattr(value, "w") and hasattr(value, "x"):
        return (float(value.x), float(value.y), float(value.x + value.w), float(value.y + value.h))
    try:
        a = [float(x) for x in np.asarray(value, dtype=float).ravel()]
    except (TypeError, ValueError):
        return None
    return tuple(a[:4]) if len(a) >= 4 else None


def line_segment(line: Any, box: tuple | None, width: float) -> np.ndarray | None:
    """A fitted line as two image points: from endpoints, (vx, vy, x0, y0), or y = a x + b."""
    if line is None:
        return None
    ends = first_attr(line, ("endpoints", "points", "p"))
    if ends is not None:
        p = as_points2d(ends)
        if p is not None and len(p) >= 2:
            return p[:2]
    if hasattr(line, "slope") and hasattr(line, "intercept"):
        a, b = float(line.slope), float(line.intercept)
        x0, x1 = (box[0], box[2]) if box else (0.0, width)
        return np.array([[x0, a * x0 + b], [x1, a * x1 + b]])
    p = as_points2d(line)
    if p is not None and len(p) >= 2:
        return p[:2]
    try:
        v = np.asarray(line, dtype=float).ravel()
    except (TypeError, ValueError):
        return None
    x0, x1 = (box[0], box[2]) if box else (0.0, width)
    if v.size == 4:  # cv2.fitLine: vx, vy, x0, y0
        vx, vy, px, py = v
        if abs(vx) < 1e-12:
            return None
        return np.array([[x0, py + (x0 - px) * vy / vx], [x1, py + (x1 - px) * vy / vx]])
    if v.size == 2:  # y = a x + b
        a, b = v
        return np.array([[x0, a * x0 + b], [x1, a * x1 + b]])
    return None


# -- images -------------------------------------------------------------------------------------
class Images:
    """Camera frames (JPEG, once per new capture) and their overlays."""

    def __init__(self, rec: rr.RecordingStream):
        self.rec = rec
        self._seen: dict[str, Any] = {}
        self.captures: dict[str, int] = {}

    def frame(self, name: str, frame: Any) -> None:
        image = getattr(frame, "image", None)
        if image is None:
            return
        key = (getattr(frame, "seq", None), getattr(frame, "timestamp", None), id(image))
        if self._seen.get(name) == key:
            return
        self._seen[name] = key
        data = encode_jpeg(image)
        if data is None:
            return
        base = f"cameras/{name}"
        self.rec.log(f"{base}/image", rr.EncodedImage(contents=data, media_type="image/jpeg"))
        self.captures[name] = self.captures.get(name, 0) + 1
        self.rec.log(f"{base}/capture", rr.AnyValues(seq=int(getattr(frame, "seq", -1) or -1),
                                                     timestamp=float(getattr(frame, "timestamp", 0.0) or 0.0),
                                                     camera=str(getattr(frame, "camera", name))))
        truth = getattr(frame, "truth", None)
        if truth is not None:
            self.truth(base, truth)

    def truth(self, base: str, truth: Any) -> None:
        edge = first_attr(truth, ("edge_px",))
        if edge is not None:
            p = as_points2d(edge)
            if p is not None:
                self.rec.log(f"{base}/truth/edge", rr.LineStrips2D([p], colors=[0, 255, 0], radii=0.5))
        centres = first_attr(truth, ("hole_centres_px",))
        if isinstance(centres, dict) and centres:
            ids = list(centres)
            self.rec.log(f"{base}/truth/holes", rr.Points2D([centres[i] for i in ids], labels=ids,
                                                           colors=[0, 255, 0], radii=1.5))

    def station_estimate(self, name: str, est: Any) -> None:
        base = f"cameras/{name}"
        box = as_box(first_attr(est, ("box", "bbox", "box_px")))
        label = first_attr(est, ("label", "class_name", "name"))
        score = first_attr(est, ("score", "confidence"))
        if box is not None:
            text = f"{label}" + (f" {float(score):.2f}" if isinstance(score, (int, float)) else "") if label else None
            self.rec.log(f"{base}/box", rr.Boxes2D(array=[box], array_format=rr.Box2DFormat.XYXY,
                                                   labels=[text] if text else None, colors=[255, 200, 0]))
        mask = first_attr(est, ("mask",))
        if isinstance(mask, np.ndarray):
            strips = mask_outline(mask)
            if strips:
                self.rec.log(f"{base}/mask", rr.LineStrips2D(strips, colors=[0, 180, 255], radii=0.8))
        edge = as_points2d(first_attr(est, ("edge_points", "edge_px", "edges", "edge")))
        if edge is not None:
            self.rec.log(f"{base}/edge_points", rr.Points2D(edge, colors=[255, 60, 60], radii=1.0))
        width = float(mask.shape[1]) if isinstance(mask, np.ndarray) else 1000.0
        seg = line_segment(first_attr(est, ("line", "fitted_line", "edge_line", "fit")), box, width)
        if seg is not None:
            self.rec.log(f"{base}/line", rr.LineStrips2D([seg], colors=[255, 0, 255], radii=1.0))

    def detections(self, det: Any) -> None:
        holes = getattr(det, "holes", det if isinstance(det, (list, tuple)) else None)
        if holes is None:
            return
        uv = [(float(h.u), float(h.v)) for h in holes]
        r = [float(getattr(h, "r", 5.0)) for h in holes]
        self.rec.log("cameras/arm/detections", rr.Ellipses2D(centers=uv, half_sizes=[(x, x) for x in r],
                                                             colors=[255, 200, 0], line_radii=1.0))

    def registration(self, reg: Any, detections: Any) -> dict[str, float]:
        ids = list(getattr(reg, "hole_ids", []) or [])
        px = as_points2d(getattr(reg, "holes_px", None))
        if px is None or not ids:
            return {}
        self.rec.log("cameras/arm/cad_holes", rr.Points2D(px, labels=ids, colors=[0, 160, 255], radii=3.0,
                                                          show_labels=True))
        matches = getattr(reg, "matches", {}) or {}
        holes = getattr(detections, "holes", None) or []
        strips, residuals = [], {}
        for hid, j in matches.items():
            if hid in ids and 0 <= j < len(holes):
                a = px[ids.index(hid)]
                b = np.array([holes[j].u, holes[j].v], float)
                strips.append(np.vstack([a, b]))
                residuals[hid] = float(np.linalg.norm(a - b))
        self.rec.log("cameras/arm/residuals", rr.LineStrips2D(strips, colors=[255, 0, 0], radii=1.0))
        return residuals


# -- scalars ------------------------------------------------------------------------------------
def log_scalar(rec: rr.RecordingStream, path: str, value: Any) -> None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return
    if math.isfinite(v):
        rec.log(path, rr.Scalars(v))


def station_pose_scalars(rec: rr.RecordingStream, pose: Any) -> None:
    for names, path in ((("roll_deg", "alpha_deg", "alpha"), "plots/station/roll_deg"),
                        (("pitch_deg", "beta_deg", "beta"), "plots/station/pitch_deg"),
                        (("height_mm", "h_mm", "h"), "plots/station/height_mm")):
        log_scalar(rec, path, first_attr(pose, names))


def trace_xy(trace: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """(angle_deg, torque) arrays from an Nx2 array, a dict or an object with angle/torque arrays."""
    if trace is None:
        return None
    a = first_attr(trace, ("angle_deg", "angle", "angles"))
    t = first_attr(trace, ("torque_nm", "torque", "torques", "torque_cnm"))
    if a is not None and t is not None:
        a, t = np.asarray(a, float).ravel(), np.asarray(t, float).ravel()
    else:
        try:
            arr = np.asarray(trace, dtype=float)
        except (TypeError, ValueError):
            return None
        if arr.ndim != 2 or arr.shape[1] < 2 or not len(arr):
            return None
        if arr.shape[1] >= 3:  # screwdrive.devices.interfaces.TighteningResult: (t, torque_nm, angle_deg)
            a, t = arr[:, 2], arr[:, 1]
        else:  # (angle, torque)
            a, t = arr[:, 0], arr[:, 1]
    n = min(len(a), len(t))
    return (a[:n], t[:n]) if n else None


# -- the 3D world -------------------------------------------------------------------------------
CALIB_NAMES = {
    "T_M_B": ("T_M_B", "arm_base", "T_platform_arm"),
    "T_F_C": ("T_F_C", "camera", "arm_camera", "T_flange_camera"),
    "T_F_TCP": ("T_F_TCP", "tcp", "tool", "T_flange_tcp"),
}


def _call(obj: Any, name: str) -> Any:
    f = getattr(obj, name, None)
    if f is None:
        return None
    return f() if callable(f) else f


class World:
    """Poses from ``ctx.cell`` (when there is one), logged when they change.

    Entity tree (frames of DESIGN.md, Fig. 5)::

        world                       map frame (z up)
        world/base                  T_map_M   (MiR platform)
        world/base/arm              T_M_B     (arm base)
        world/base/arm/flange       T_B_F
        world/base/arm/flange/camera  T_F_C  (nominal calibration)
        world/base/arm/flange/tcp     T_F_TCP
        world/base/arm/station      T_B_WS, the workstation after a nominal dock (calibration)
        world/base/arm/part         estimated T_B_P; holes/ the CAD holes in it
        world/base/arm/holes/target   where the tip must touch (HOLE_TARGETS), attained/ where it did
        world/truth/<X>             the twin's ground truth T_map_X (e.g. P: the part, with holes/)
                                    (hide world/truth to see only what the robot believes)
    """

    def __init__(self, rec: rr.RecordingStream, ctx: Any, warn: Callable[[str, BaseException], None]):
        self.rec, self.ctx, self.warn = rec, ctx, warn
        self._last: dict[str, Any] = {}
        self._static_done = False
        self._axes: set[str] = set()
        self._n = 0
        self._moved: dict[str, int] = {}
        self.calib: dict[str, np.ndarray] = {}

    @property
    def cell(self) -> Any:
        return getattr(self.ctx, "cell", None)

    def _changed(self, key: str, value: Any) -> bool:
        old = self._last.get(key)
        if isinstance(value, np.ndarray):
            same = isinstance(old, np.ndarray) and old.shape == value.shape and np.array_equal(old, value)
        else:
            same = old == value
        if same:
            return False
        self._last[key] = value.copy() if isinstance(value, np.ndarray) else value
        return True

    def _pose(self, path: str, T: np.ndarray | None, axis: float = 0.1) -> bool:
        if T is None or not self._changed(path, T):
            return False
        if path not in self._axes:  # the frame's axes, once
            self._axes.add(path)
            self.rec.log(path, rr.TransformAxes3D(axis_length=axis), static=True)
        self.rec.log(path, transform(T))
        return True

    def static(self) -> None:
        self._static_done = True
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        cell = self.cell
        if cell is None:
            return
        calib = first_attr(cell, ("calibration", "calib", "extrinsics"))
        for key, names in CALIB_NAMES.items():
            T = as_pose(first_attr(calib, names)) if calib is not None else None
            if T is None:
                T = as_pose(first_attr(cell, names))
            if T is None:
                T = as_pose(first_attr(getattr(cell, "geometry", None), names))
            if T is not None:
                self.calib[key] = T
        T_B_WS = as_pose(first_attr(calib, ("T_B_WS",))) if calib is not None else None
        if T_B_WS is not None:  # the workstation where a nominal dock puts it
            self._pose("world/base/arm/station", T_B_WS, 0.1)
        self.rec.log("world/base/footprint", rr.Boxes3D(centers=[[0, 0, 0.18]], half_sizes=[[0.445, 0.295, 0.18]],
                                                        colors=[90, 90, 90, 80]), static=True)

    def tick(self) -> None:
        if not self._static_done:
            self.static()
        cell = self.cell
        if cell is None:
            return
        self._n += 1
        # Device pose queries cost (the twin's forward kinematics ~0.2 ms): every tick while a thing
        # moves, every IDLE_EVERY ticks while it stands still; the twin's truth every TRUTH_EVERY.
        for role, method, path, axis in (("base", "pose", "world/base", 0.3),
                                         ("arm", "flange_pose", "world/base/arm/flange", 0.08)):
            dev = getattr(cell, role, None)
            if dev is None or (self._n - self._moved.get(path, -99) > 2 and self._n % IDLE_EVERY):
                continue
            if self._pose(path, as_pose(_call(dev, method)), axis):
                self._moved[path] = self._n
        if self._n == 1:
            self._pose("world/base/arm", self.calib.get("T_M_B"), 0.15)
            self._pose("world/base/arm/flange/camera", self.calib.get("T_F_C"), 0.05)
            self._pose("world/base/arm/flange/tcp", self.calib.get("T_F_TCP"), 0.03)
        world = getattr(cell, "world", None)
        if world is not None and self._n % TRUTH_EVERY == 1:
            self.truth(world)

    def truth(self, world: Any) -> None:
        """Every ``T_map_X`` (attribute or zero-argument method) of the twin's world, as world/truth/X."""
        names = self._last.get("_truth_names")
        if names is None:
            names = [n for n in dir(world) if n.startswith("T_map_") or n.startswith("T_M_")]
            self._last["_truth_names"] = names
        for n in names:
            try:
                T = as_pose(_call(world, n))
            except Exception:  # noqa: BLE001 - a property of the twin may not be ready yet
                continue
            if T is None:
                continue
            frame = n.split("_", 2)[2]
            parent = "world/truth" if n.startswith("T_map_") else "world/truth/base"
            self._pose(f"{parent}/{frame}", T, 0.1)
            part = getattr(self.ctx, "part", None) or getattr(self.cell, "part", None)
            if frame == "P" and part is not None and "_truth_holes" not in self._last:
                self._last["_truth_holes"] = True
                self.rec.log(f"{parent}/P/holes", rr.Points3D(
                    [h.position_m for h in part.holes], labels=[h.id for h in part.holes],
                    radii=[h.diameter_mm / 2000.0 for h in part.holes], colors=[0, 200, 0]), static=True)

    def part_estimate(self, T_B_P: np.ndarray | None) -> None:
        part = getattr(self.ctx, "part", None)
        if T_B_P is None:
            return
        self._pose("world/base/arm/part", T_B_P, 0.05)
        if part is not None and not self._last.get("_part_holes"):
            self._last["_part_holes"] = True
            holes = part.holes
            self.rec.log("world/base/arm/part/holes", rr.Points3D(
                [h.position_m for h in holes], labels=[h.id for h in holes],
                radii=[h.diameter_mm / 2000.0 for h in holes], colors=[0, 160, 255]), static=True)

    def targets(self, targets: dict) -> None:
        ids, pts = [], []
        for hid, T in targets.items():
            T = as_pose(T)
            if T is not None:
                ids.append(str(hid))
                pts.append(T[:3, 3])
        if pts:
            self.rec.log("world/base/arm/holes/target", rr.Points3D(pts, labels=ids, colors=[255, 200, 0],
                                                                    radii=0.0015))

    def tcp_in_base(self) -> np.ndarray | None:
        arm = getattr(self.cell, "arm", None)
        T_B_F = as_pose(_call(arm, "flange_pose")) if arm is not None else None
        T_F_TCP = self.calib.get("T_F_TCP")
        if T_B_F is None:
            return None
        return T_B_F @ T_F_TCP if T_F_TCP is not None else T_B_F


BLACKBOARD_SPECIAL = {keys.STATION_FRAMES, keys.STATION_ESTIMATES, keys.ARM_FRAME, keys.HOLE_DETECTIONS,
                      keys.HOLE_REGISTRATION, keys.HOLE_TARGETS, keys.HOLE_RESULTS}
