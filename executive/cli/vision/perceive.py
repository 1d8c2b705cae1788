"""``screwdrive perceive holes|station IMAGE --part PART``: perception on one image, for debugging.

The ``--json`` output is a contract (see ``holes_json`` / ``station_json``). Exit codes: 0 ok,
1 perception found nothing or failed, 2 bad input (unreadable image, bad part file). Errors are
printed as ``error: ...`` on stderr, never as a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from screwdrive.executive.cli.args import finite_float, positive_float
from screwdrive.executive.cli.exit import Exit
from screwdrive.spec.errors import UserError


class BadInput(UserError):
    """Bad command-line input: exit 2."""


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``perceive`` with its ``holes`` and ``station`` subcommands."""
    p = subparsers.add_parser(
        "perceive", help="run perception on one image (debugging)",
        description="Run one perception step on a single image and print what it found.")
    sub = p.add_subparsers(dest="perceive_command", metavar="STEP")
    p.set_defaults(func=lambda args: (p.print_help(), Exit.INVALID)[1])

    h = sub.add_parser(
        "holes", help="detect screw holes and register the CAD pattern (arm camera image)",
        description="Detect holes in an arm camera image and map every CAD hole into it. "
                    "Convention: the image looks down at the part's top face; an unrotated part has "
                    "+x along +u and +y along -v (up).")
    _common(h)
    h.add_argument("--expect-rotation", type=finite_float, default=None, metavar="DEG",
                   help="the part's rotation in the image, counter-clockwise as seen, degrees "
                        "(breaks the symmetry of symmetric hole patterns)")
    h.add_argument("--radius-px", type=positive_float, default=None,
                   help="expected hole radius in pixels (default: estimated from the image)")
    h.set_defaults(func=run_holes)

    s = sub.add_parser(
        "station", help="tilt and height of the part's top edge (station camera image)",
        description="Detect the part (ONNX model named in the part file, or the classical "
                    "segmenter), find its top edge and report its tilt (positive when it rises "
                    "to the right, before any calibration offset).")
    _common(s)
    s.add_argument("--model", default=None, help="YOLO-seg ONNX model (overrides the part file's)")
    s.add_argument("--cell", default=None, help="cell file whose station camera took the image (default: the "
                                                "default cell): its calibration says where the part can be")
    s.add_argument("--camera", default=None, help="the station camera (e.g. c1); default: each of the cell's "
                                                  "cameras is tried and the best-supported answer kept; 'none': "
                                                  "an image from no cell camera (no camera model: the gates on "
                                                  "where the part can be are skipped)")
    s.set_defaults(func=run_station)
    return p


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("image", metavar="IMAGE", help="image file (PNG, JPEG, ...)")
    p.add_argument("--part", required=True, help="part file (trees/parts/NAME.yaml) or a part name")
    p.add_argument("--method", choices=("paper", "default"), default=None,
                   help="algorithm: the paper's or the project's default (default: the part file's)")
    p.add_argument("--json", action="store_true", help="print JSON (the contract) instead of text")
    p.add_argument("--save-overlay", metavar="PNG", default=None, help="draw what was found into PNG")


def _load_part(spec: str):
    from screwdrive.perception.part import load_part
    from screwdrive.spec.schema import SpecError

    path = Path(spec)
    if not path.exists() and not spec.endswith((".yaml", ".yml")):
        from screwdrive.trees import trees_root

        path = trees_root() / "parts" / f"{spec}.yaml"
    if not path.is_file():
        raise BadInput(f"part file {spec!r} not found")
    try:
        return load_part(path)
    except SpecError as e:
        raise BadInput(f"bad part file:\n{e}") from e
    except (OSError, ValueError, TypeError) as e:
        raise BadInput(f"bad part file {path}: {e}") from e


def _read_image(path: str) -> np.ndarray:
    """The image at ``path`` as 8-bit gray or BGR; :class:`BadInput` for anything else. Its size is
    read from the header and checked against the pixel limit first, so a small file declaring a
    huge image (a decompression bomb) is refused without being decoded."""
    from screwdrive.perception.image_limits import ImageTooLarge, check_image_file

    p = Path(path)
    if not p.is_file():
        raise BadInput(f"image {path!r} does not exist")
    try:
        check_image_file(p)
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    except ImageTooLarge as e:
        raise BadInput(str(e)) from None
    except OSError as e:
        raise BadInput(f"cannot read image {path!r}: {e.strerror or e}") from None
    except cv2.error as e:  # OpenCV's own pixel limit, or a decoder that gave up
        raise BadInput(f"cannot decode image {path!r}: {str(e).strip().splitlines()[-1]}") from None
    if img is None:
        raise BadInput(f"cannot read image {path!r} (not an image, or an unsupported format)")
    if img.size == 0 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3, 4)):
        raise BadInput(f"image {path!r} has an unusable shape {img.shape}")
    if img.dtype == np.uint16:
        img = (img // 256).astype(np.uint8)
    if img.dtype != np.uint8:
        raise BadInput(f"image {path!r} has unsupported pixel type {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if min(img.shape[:2]) < 16:
        raise BadInput(f"image {path!r} is too small ({img.shape[1]}x{img.shape[0]} px)")
    return img


def _guard(fn):
    def run(args) -> int:
        try:
            return fn(args)
        except BadInput as e:
            print(f"error: {e}", file=sys.stderr)
            return Exit.INVALID
        except Exception as e:  # a debugging tool must never show a traceback
            print(f"error: {type(e).__name__}: {e}", file=sys.stderr)
            return Exit.FAILED
    run.__doc__ = fn.__doc__
    return run


def holes_json(dets, reg) -> dict:
    """The ``perceive holes --json`` contract."""
    return {
        "detections": [{"u": round(d.u, 4), "v": round(d.v, 4), "r": round(d.r, 3)} for d in dets.holes],
        "holes": [{"id": hid, "u": round(float(u), 4), "v": round(float(v), 4)}
                  for hid, (u, v) in zip(reg.hole_ids, reg.holes_px, strict=False)] if reg.status != "failed"
        else [],
        "rms_px": None if not np.isfinite(reg.rms_px) else round(float(reg.rms_px), 4),
        "mm_per_px": None if not np.isfinite(reg.mm_per_px) else round(float(reg.mm_per_px), 6),
        "status": reg.status,
        "message": reg.message,
        "candidate_rotations_deg": [round(float(a), 3) for a in reg.candidate_rotations_deg],
    }


@_guard
def run_holes(args) -> int:
    """``perceive holes``."""
    from screwdrive.perception.holes import HoleDetectionError, detect_holes
    from screwdrive.perception.registration import Registration, register_holes

    part = _load_part(args.part)
    if not part.holes:
        raise BadInput(f"part {part.name} has no holes")
    img = _read_image(args.image)
    method = args.method or part.perception.method
    try:
        dets = detect_holes(img, part, method, expected_radius_px=args.radius_px)
    except HoleDetectionError as e:
        raise BadInput(str(e)) from e
    if len(dets) == 0:
        reg = Registration("failed", dets.message or "no holes found", method, hole_ids=part.hole_ids)
    else:
        reg = register_holes(dets, part, method, args.expect_rotation)
    out = holes_json(dets, reg)
    if args.save_overlay:
        _overlay_holes(img, dets, reg, args.save_overlay)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{len(dets)} detections, registration {reg.status}"
              + (f": {reg.message}" if reg.message else ""))
        for d in out["holes"]:
            print(f"  hole {d['id']}: u={d['u']:.2f} v={d['v']:.2f}")
        if out["rms_px"] is not None:
            print(f"  rms {out['rms_px']:.3f} px, {out['mm_per_px']} mm/px, rotation {reg.rotation_deg:.2f} deg")
    return Exit.OK if reg.status == "ok" else Exit.FAILED


def station_json(est) -> dict:
    """The ``perceive station --json`` contract."""
    def f(x, nd=4):
        return None if not np.isfinite(x) else round(float(x), nd)
    return {
        "label": est.label,
        "box": [int(v) for v in est.box],
        "tilt_deg": f(est.tilt_deg, 5),
        "edge_y_px": f(est.edge_y_px),
        "edge_points": int(len(est.edge_points)),
        "status": est.status,
        "message": est.message,
        "reasons": list(est.reasons),
        "camera": est.camera or None,
    }


_RANK = {"ok": 0, "suspect": 1, "failed": 2}


def _station_on_cell(img, detector, method: str, part, cell_path: str | None, camera: str | None):
    """Algorithm 1 with the cell's camera model (expected region, gates, calibration, undistortion):
    on ``camera``, or on each station camera, keeping the best-supported estimate (ok over suspect
    over failed, then the detection whose width is nearest that camera's view of the part, then
    the edge covering most of it)."""
    from screwdrive.devices.cell import default_cell_path, read_cell_file
    from screwdrive.perception.station import estimate_for_camera
    from screwdrive.spec.schema import SpecError

    try:
        cal = read_cell_file(Path(cell_path) if cell_path else default_cell_path()).calibration
    except (SpecError, OSError) as e:
        raise BadInput(f"bad cell file: {e}") from e
    cams = [camera] if camera else sorted(cal.stations)
    unknown = [c for c in cams if c not in cal.stations]
    if unknown:
        raise BadInput(f"no station camera {unknown[0]!r} in the cell (has {', '.join(sorted(cal.stations))})")
    best = None
    for cam in cams:
        spec = cal.stations[cam]
        intr = spec.intrinsics.intrinsics
        if (intr.width, intr.height) != (img.shape[1], img.shape[0]):
            continue  # not this camera's image size: its model says nothing about this image
        est = estimate_for_camera(img, cal, cam, part, detector, method)
        # the cameras see faces of different widths: the detection's width tells them apart
        width = (abs((est.box[2] - est.box[0]) - est.view.edge_width_px)
                 if detector is not None and est.view is not None else 0.0)
        key = (_RANK.get(est.status, 3), width, -float(est.measures.get("coverage", 0.0)))
        if best is None or key < best[0]:
            best = (key, est)
    return None if best is None else best[1]


@_guard
def run_station(args) -> int:
    """``perceive station``."""
    from screwdrive.perception.detector import DetectorError, YoloSegDetector
    from screwdrive.perception.station import estimate_station_pose

    part = _load_part(args.part)
    img = _read_image(args.image)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    method = args.method or part.perception.method
    model = args.model or part.detector_path()
    detector = None
    if model:
        try:
            detector = YoloSegDetector(model)
        except DetectorError as e:
            raise BadInput(str(e)) from e
    if args.camera == "none":
        est = estimate_station_pose(img, detector, method=method, label=part.label, expected_label=part.label)
    else:
        est = _station_on_cell(img, detector, method, part, args.cell, args.camera)
    if est is None:  # no camera of the cell takes images of this size: no camera model to hold it to
        est = estimate_station_pose(img, detector, method=method, label=part.label, expected_label=part.label)
        if est.status == "ok":
            est.status, est.reasons = "suspect", ("no station camera of the cell matches the image size: "
                                                  "the part's place could not be checked",)
            est.message = est.reasons[0]
    out = station_json(est)
    if args.save_overlay:
        _overlay_station(img, est, args.save_overlay)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"station {est.status}" + (f": {est.message}" if est.message else ""))
        if est.status != "failed":
            print(f"  {est.label} box {out['box']}, tilt {est.tilt_deg:.4f} deg, edge y {est.edge_y_px:.2f} px "
                  f"({out['edge_points']} edge points" + (f", camera {est.camera}" if est.camera else "") + ")")
    return Exit.OK if est.status == "ok" else Exit.FAILED


def _write(path: str, img: np.ndarray) -> None:
    if not cv2.imwrite(path, img):
        raise BadInput(f"cannot write overlay {path!r}")


def _overlay_holes(img, dets, reg, path: str) -> None:
    out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    t = max(1, int(round(max(out.shape[:2]) / 800)))
    for d in dets.holes:  # detections: green circles
        cv2.circle(out, (int(round(d.u * 16)), int(round(d.v * 16))), int(round(d.r * 16)), (0, 200, 0), t,
                   cv2.LINE_AA, shift=4)
    if reg.status != "failed":
        colour = (0, 0, 255) if reg.status == "ok" else (0, 200, 255)
        for hid, (u, v) in zip(reg.hole_ids, reg.holes_px, strict=False):  # CAD holes: red crosses
            cv2.drawMarker(out, (int(round(u)), int(round(v))), colour, cv2.MARKER_CROSS, 12 * t, t)
            cv2.putText(out, hid, (int(u) + 8 * t, int(v) - 8 * t), cv2.FONT_HERSHEY_SIMPLEX, 0.6 * t, colour, t)
    cv2.putText(out, f"{reg.method}: {reg.status} rms {reg.rms_px:.2f}px", (10 * t, 30 * t),
                cv2.FONT_HERSHEY_SIMPLEX, 0.8 * t, (255, 0, 255), t)
    _write(path, out)


def _overlay_station(img, est, path: str) -> None:
    out = img.copy()
    x0, y0, x1, y1 = est.box
    cv2.rectangle(out, (x0, y0), (x1, y1), (255, 200, 0), 1)
    if est.detection is not None and est.detection.mask is not None:
        cnts, _ = cv2.findContours(est.detection.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, cnts, -1, (255, 0, 255), 1)
    pts = est.edge_points
    inl = est.inliers if len(est.inliers) == len(pts) else np.ones(len(pts), bool)
    for (x, y), ok in zip(pts, inl, strict=True):
        out[int(np.clip(round(y), 0, out.shape[0] - 1)), int(x)] = (0, 255, 0) if ok else (0, 0, 255)
    if est.view is not None:  # the band the camera model allows: yellow
        v = est.view
        for rows in (v.row_lo, v.row_hi):
            pl = np.column_stack([v.columns, rows]).round().astype(np.int32)
            cv2.polylines(out, [pl], False, (0, 220, 255), 1, cv2.LINE_AA)
    if est.status != "failed" and np.all(np.isfinite(est.line)):
        m, c = est.line
        colour = (0, 0, 255) if est.status == "ok" else (0, 140, 255)
        cv2.line(out, (x0, int(round(m * x0 + c))), (x1, int(round(m * x1 + c))), colour, 1, cv2.LINE_AA)
        cv2.putText(out, f"{est.method}: {est.status}, tilt {est.tilt_deg:.3f} deg, edge y {est.edge_y_px:.1f}",
                    (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, colour, 2)
    for k, reason in enumerate(est.reasons[:4]):
        cv2.putText(out, reason[:110], (10, 60 + 26 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 140, 255), 2)
    _write(path, out)
