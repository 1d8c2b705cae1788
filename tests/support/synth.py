"""Small synthetic images with known sub-pixel truth, so perception tests never need the twin.

- ``hole_plate``: anti-aliased dark discs on a bright plate (known centres and radii).
- ``station_box``: a bright box whose top edge is a tilted straight line, on clutter.
"""

from __future__ import annotations

import cv2
import numpy as np


def _disc_coverage(shape, cu, cv, r, box):
    """Per-pixel coverage (0-1) of a disc in ``box`` (u0, v0, u1, v1), pixel centres at integers."""
    u0, v0, u1, v1 = box
    uu, vv = np.meshgrid(np.arange(u0, u1, dtype=np.float64), np.arange(v0, v1, dtype=np.float64))
    d = np.hypot(uu - cu, vv - cv)
    return np.clip(r - d + 0.5, 0.0, 1.0)


def hole_plate(width: int, height: int, centres: np.ndarray, radii, rng: np.random.Generator,
               plate=200.0, hole=40.0, blur_sigma=1.0, noise_sigma=2.0, gradient=0.0,
               bgr: bool = False) -> np.ndarray:
    """uint8 image of dark anti-aliased discs (``centres`` Nx2 in px, pixel centres at integers)."""
    img = np.full((height, width), plate, dtype=np.float64)
    if gradient:
        img += gradient * (np.arange(width)[None, :] / width - 0.5)
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (len(centres),))
    for (cu, cv), r in zip(np.asarray(centres, float), radii, strict=True):
        u0, v0 = max(int(cu - r - 3), 0), max(int(cv - r - 3), 0)
        u1, v1 = min(int(cu + r + 4), width), min(int(cv + r + 4), height)
        if u1 <= u0 or v1 <= v0:
            continue
        cov = _disc_coverage(img.shape, cu, cv, r, (u0, v0, u1, v1))
        img[v0:v1, u0:u1] = img[v0:v1, u0:u1] * (1 - cov) + hole * cov
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    img += rng.normal(0.0, noise_sigma, img.shape)
    out = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return cv2.cvtColor(out, cv2.COLOR_GRAY2BGR) if bgr else out


def pattern_to_image(points_mm: np.ndarray, px_per_mm: float, rotation_deg: float,
                     centre_px=(0.0, 0.0)) -> np.ndarray:
    """Map part-frame points (x right, y up, mm) into the image (v down), rotated CCW as seen."""
    t = np.radians(rotation_deg)
    x, y = np.asarray(points_mm, float)[:, 0], np.asarray(points_mm, float)[:, 1]
    u = centre_px[0] + px_per_mm * (np.cos(t) * x - np.sin(t) * y)
    v = centre_px[1] - px_per_mm * (np.sin(t) * x + np.cos(t) * y)
    return np.column_stack([u, v])


def station_box(width: int, height: int, tilt_deg: float, edge_y: float, rng: np.random.Generator,
                x0: float | None = None, x1: float | None = None, bottom: float | None = None,
                clutter: int = 30, noise_sigma=2.0, blur_sigma=0.8, glints: int = 0):
    """BGR image of a bright box whose top edge rises to the right by ``tilt_deg``.

    The edge passes through (width/2, edge_y). Returns (image, mask, box, edge line (m, c)) where
    the edge is v = m u + c in pixel-centre coordinates."""
    x0 = width * 0.2 if x0 is None else x0
    x1 = width * 0.8 if x1 is None else x1
    bottom = height * 0.9 if bottom is None else bottom
    img = np.full((height, width), 60.0)
    for _ in range(clutter):  # darker clutter behind the box
        a, b = rng.uniform(0, width, 2), rng.uniform(0, height, 2)
        cv2.rectangle(img, (int(a.min()), int(b.min())), (int(a.max()), int(b.max())),
                      float(rng.uniform(20, 110)), -1)
    m = -np.tan(np.radians(tilt_deg))
    c = edge_y - m * (width / 2.0)
    uu, vv = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    d = (vv - (m * uu + c)) * np.cos(np.radians(tilt_deg))  # signed distance below the edge
    cov = np.clip(d + 0.5, 0, 1) * np.clip(uu - x0 + 0.5, 0, 1) * np.clip(x1 - uu + 0.5, 0, 1)
    cov *= np.clip(bottom - vv + 0.5, 0, 1)
    box_val = 210.0 - 30.0 * (vv - edge_y) / height  # shaded face
    img = img * (1 - cov) + box_val * cov
    for _ in range(glints):  # small bright specks just above the edge
        gu = rng.uniform(x0 + 20, x1 - 20)
        gv = m * gu + c - rng.uniform(3, 12)
        cv2.circle(img, (int(gu), int(gv)), 2, 255.0, -1)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    img += rng.normal(0, noise_sigma, img.shape)
    gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    mask = cov > 0.5
    ys, xs = np.nonzero(mask)
    box = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR), mask, box, (m, c)
