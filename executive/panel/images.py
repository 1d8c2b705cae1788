"""The last images with their overlays, as JPEG for the page: the arm image with the detected
holes (circles) and the registered CAD holes (their ids), each station image with the detected
part's box and its fitted top edge.

Drawn on the server's thread from the frames the state holds (images are never changed once a
camera has made them), only when the page asks, and kept until a newer frame replaces them.
"""

from __future__ import annotations

import threading
from typing import Any

import cv2
import numpy as np

MAX_WIDTH = 640
JPEG_QUALITY = 80
GREEN, ORANGE, CYAN = (60, 200, 60), (0, 140, 255), (255, 200, 0)  # BGR


def _bgr(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        top = float(img.max()) if img.size else 1.0
        img = np.clip(img.astype(float) * (255.0 / top if top > 255 else 1.0), 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    return np.ascontiguousarray(img[:, :, :3])


def arm_overlay(image: np.ndarray, detections: Any, registration: Any) -> np.ndarray:
    """The arm image with the detected holes (green) and the registered CAD holes (orange, with ids)."""
    out = _bgr(image).copy()
    thick = max(1, out.shape[1] // 400)
    for h in getattr(detections, "holes", None) or []:
        cv2.circle(out, (round(h.u), round(h.v)), max(2, round(h.r)), GREEN, thick, cv2.LINE_AA)
    ids = list(getattr(registration, "hole_ids", None) or [])
    px = np.asarray(getattr(registration, "holes_px", np.zeros((0, 2))), dtype=float).reshape(-1, 2)
    scale = max(0.5, out.shape[1] / 900)
    for hole_id, (u, v) in zip(ids, px, strict=False):
        if not (np.isfinite(u) and np.isfinite(v)):
            continue
        cv2.drawMarker(out, (round(u), round(v)), ORANGE, cv2.MARKER_CROSS, round(14 * scale), thick)
        cv2.putText(out, str(hole_id), (round(u) + round(8 * scale), round(v) - round(8 * scale)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.7 * scale, ORANGE, thick, cv2.LINE_AA)
    return out


def station_overlay(image: np.ndarray, estimate: Any) -> np.ndarray:
    """A station image with the part's box (cyan) and its fitted top edge (orange)."""
    out = _bgr(image).copy()
    thick = max(1, out.shape[1] // 400)
    box = getattr(estimate, "box", None)
    if box is not None and len(box) == 4 and box[2] > box[0] and box[3] > box[1]:
        x0, y0, x1, y1 = (int(v) for v in box)
        cv2.rectangle(out, (x0, y0), (x1, y1), CYAN, thick)
    m, c = getattr(estimate, "line", (float("nan"), float("nan")))
    if np.isfinite(m) and np.isfinite(c):
        w = out.shape[1]
        cv2.line(out, (0, round(c)), (w - 1, round(m * (w - 1) + c)), ORANGE, thick, cv2.LINE_AA)
    status = getattr(estimate, "status", "")
    if status:
        cv2.putText(out, status, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, ORANGE, 2, cv2.LINE_AA)
    return out


def jpeg(image: np.ndarray) -> bytes:
    if image.shape[1] > MAX_WIDTH:
        h = round(image.shape[0] * MAX_WIDTH / image.shape[1])
        image = cv2.resize(image, (MAX_WIDTH, h), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError("the image could not be encoded")
    return buf.tobytes()


class ImageCache:
    """name -> (frame seq, JPEG): each image is drawn once per new frame."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cache: dict[str, tuple[Any, bytes]] = {}

    def names(self, sources: dict[str, Any]) -> dict[str, int]:
        """The images there are now, name -> frame seq (the page reloads one when its seq changes)."""
        out = {}
        frame = sources.get("arm", (None,))[0]
        if frame is not None:
            out["arm"] = int(frame.seq)
        for cam, f in sorted((sources.get("station", ({}, {}))[0]).items()):
            out[f"station-{cam}"] = int(f.seq)
        return out

    def get(self, name: str, sources: dict[str, Any]) -> bytes | None:
        frame, draw = self._source(name, sources)
        if frame is None or draw is None:
            return None
        key = (frame.camera, frame.seq, id(frame))
        with self._lock:
            hit = self._cache.get(name)
            if hit is not None and hit[0] == key:
                return hit[1]
        data = jpeg(draw())
        with self._lock:
            self._cache[name] = (key, data)
        return data

    @staticmethod
    def _source(name: str, sources: dict[str, Any]) -> tuple[Any, Any]:
        if name == "arm":
            frame, detections, registration = sources.get("arm", (None, None, None))
            if frame is None:
                return None, None
            return frame, lambda: arm_overlay(frame.image, detections, registration)
        if name.startswith("station-"):
            frames, estimates = sources.get("station", ({}, {}))
            cam = name.removeprefix("station-")
            frame = frames.get(cam)
            if frame is None:
                return None, None
            return frame, lambda: station_overlay(frame.image, estimates.get(cam))
        return None, None
