"""Draw docs/images/perception/station_gates.png: the default station estimate, with the shipped
model, on twin images in several looks and on spoilt ones (half the edge behind a board, the other
part checked as this one), each cropped about where the camera model puts the part.

    python scripts/station_figure.py docs/images/perception/station_gates.png [--world 6100]

Yellow: the band the camera model allows for the near top edge; magenta: the model's mask; cyan:
its box; red: the fitted line when ``ok``, orange when ``suspect``.
"""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

import cv2
import numpy as np

from screwdrive.dataset.train import HELD_OUT_LOOKS, twin_station_frames
from screwdrive.devices.cell import default_cell_path, read_cell_file
from screwdrive.perception.detector import YoloSegDetector
from screwdrive.perception.part import load_part
from screwdrive.perception.station import estimate_for_camera
from screwdrive.trees import trees_root

CAMERA = "c1"
PANEL_W, PANEL_H, HEADER = 640, 300, 84
YELLOW, MAGENTA, CYAN = (0, 220, 255), (255, 0, 255), (255, 200, 0)  # BGR
RED, ORANGE, GREEN = (0, 0, 255), (0, 140, 255), (80, 220, 80)


def _frame(world: int, part: str, look: str):
    for cam, image, truth in twin_station_frames(world, part, True, look):
        if cam == CAMERA:
            return image, truth
    raise SystemExit(f"the twin has no station camera {CAMERA!r}")


def _estimate(image, detector, part_name: str):
    return estimate_for_camera(image, read_cell_file(default_cell_path()).calibration, CAMERA,
                               load_part(trees_root() / "parts" / f"{part_name}.yaml"), detector)


def _panel(image, est, title: str, truth_tilt: float) -> np.ndarray:
    out = image.copy()
    v = est.view
    for rows in (v.row_lo, v.row_hi):
        cv2.polylines(out, [np.column_stack([v.columns, rows]).round().astype(np.int32)], False, YELLOW, 1, cv2.LINE_AA)
    if est.detection is not None and est.detection.mask is not None:
        cnts, _ = cv2.findContours(est.detection.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, cnts, -1, MAGENTA, 1, cv2.LINE_AA)
        x0, y0, x1, y1 = est.box
        cv2.rectangle(out, (x0, y0), (x1, y1), CYAN, 1)
    if est.status != "failed" and np.all(np.isfinite(est.line)):
        m, c = est.line
        u0, u1 = v.sure_u
        cv2.line(out, (int(u0), round(m * u0 + c)), (int(u1), round(m * u1 + c)), RED if est.ok else ORANGE, 2,
                 cv2.LINE_AA)
    bx0, by0, bx1, by1 = v.part_box
    cx, cy = 0.5 * (bx0 + bx1), 0.5 * (by0 + by1)
    scale = min(PANEL_W / (bx1 - bx0 + 80), PANEL_H / (by1 - by0 + 80))
    M = np.array([[scale, 0, PANEL_W / 2 - scale * cx], [0, scale, PANEL_H / 2 - scale * cy]])
    crop = cv2.warpAffine(out, M, (PANEL_W, PANEL_H), flags=cv2.INTER_AREA, borderValue=(0, 0, 0))
    head = np.zeros((HEADER, PANEL_W, 3), np.uint8)
    cv2.putText(head, title, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.75, (255, 255, 255), 2, cv2.LINE_AA)
    if est.ok:
        line, colour = f"ok  tilt error {est.tilt_deg - truth_tilt:+.3f} deg", GREEN
    else:
        line, colour = f"{est.status}: {est.reasons[0] if est.reasons else est.message}", ORANGE
    for k, text in enumerate(textwrap.wrap(line, 80)[:2]):
        cv2.putText(head, text, (10, 54 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    return np.vstack([head, crop])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="PNG to write")
    ap.add_argument("--world", type=int, default=6100, help="world seed of the twin images (default 6100)")
    args = ap.parse_args()
    detector = YoloSegDetector(str(trees_root() / "models" / "station_seg.onnx"), threads=1)
    panels = []
    for look in ("paper", "dark_anodised", "room_light", "warm_white_balance"):
        image, truth = _frame(args.world, "assembly_object_1", look)
        title = look + (" (held out)" if look in HELD_OUT_LOOKS else "")
        panels.append(_panel(image, _estimate(image, detector, "assembly_object_1"), title, truth.tilt_deg))
    image, truth = _frame(args.world, "assembly_object_1", "paper")
    x0, y0, x1, _ = truth.box
    image = image.copy()
    image[y0 - 60:y0 + 40, x0 - 20:(x0 + x1) // 2] = (96, 92, 90)  # a board in front of the left half
    panels.append(_panel(image, _estimate(image, detector, "assembly_object_1"), "half occluded", truth.tilt_deg))
    image, truth = _frame(args.world, "assembly_object_2", "paper")
    panels.append(_panel(image, _estimate(image, detector, "assembly_object_1"), "object 2 checked as object 1",
                         truth.tilt_deg))
    grid = np.vstack([np.hstack(panels[:3]), np.hstack(panels[3:])])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), grid):
        raise SystemExit(f"cannot write {args.out}")
    print(args.out)


if __name__ == "__main__":
    main()
