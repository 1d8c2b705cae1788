"""Classical contour segmenter: the station detector's fallback when a part file names no model.

API
---
``segment_part(image_bgr, label, min_area_fraction=0.002) -> Detection | None``

The part (bead-blasted aluminium) is a bright, colourless object; clutter is coloured or dark.
Unsaturated pixels brighter than a few thresholds (Otsu over the grey pixels, and two levels
between it and the brightest grey) are opened; the contour that is largest, most rectangular and
nearest the image centre becomes the detection (box and filled mask).
"""

from __future__ import annotations

import cv2
import numpy as np

from screwdrive.perception.detector import Detection


def segment_part(image: np.ndarray, label: str, min_area_fraction: float = 0.002,
                 max_saturation: int = 40) -> Detection | None:
    """The most likely part region of a BGR image, or None."""
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    h, w = image.shape[:2]
    k = 2 if max(h, w) > 1000 else 1
    small = cv2.resize(image, (w // k, h // k), interpolation=cv2.INTER_AREA) if k > 1 else image
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
    v = cv2.GaussianBlur(hsv[:, :, 2], (5, 5), 0)
    grey = hsv[:, :, 1] < max_saturation
    vals = v[grey] if grey.any() else v.ravel()
    otsu, _ = cv2.threshold(vals.reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    best, best_score = None, -np.inf
    min_area = min_area_fraction * small.shape[0] * small.shape[1]
    hi = float(np.percentile(vals, 99.5))
    for thr in (otsu, 0.5 * (otsu + hi), 0.25 * otsu + 0.75 * hi):  # the part is the brightest grey
        bright = ((v > thr) & grey).astype(np.uint8) * 255
        cand = cv2.morphologyEx(bright, cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
        contours, _ = cv2.findContours(cand, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        for c in contours:
            area = cv2.contourArea(c)
            if area < min_area:
                continue
            (_, _), (rw, rh), _ = cv2.minAreaRect(c)
            rectness = area / max(rw * rh, 1.0)  # a box face seen from the side is a quadrilateral
            if rectness < 0.55:
                continue
            x, y, bw, bh = cv2.boundingRect(c)
            sh, sw = small.shape[:2]
            if x <= 0 or y <= 0 or x + bw >= sw or y + bh >= sh:
                continue  # touches the frame: background, not an object in the gripper
            d = np.hypot(x + bw / 2 - small.shape[1] / 2, y + bh / 2 - small.shape[0] / 2) / max(small.shape)
            score = np.sqrt(area) * rectness ** 2 * (1.0 - d) ** 2
            if score > best_score:
                best, best_score = c, score
    if best is None:
        return None
    mask = np.zeros(small.shape[:2], np.uint8)
    cv2.drawContours(mask, [best], -1, 255, -1)
    if k > 1:
        mask = cv2.resize(mask, (w, h), interpolation=cv2.INTER_LINEAR)
    m = mask > 127
    ys, xs = np.nonzero(m)
    box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    return Detection(label, 1.0, box, m)
