"""Station-camera pose: tilt and height of the part's top edge (paper Section 4.2.1, Algorithm 1).

API
---
``estimate_station_pose(image, detector=None, settings=StationSettings(), method="default",
label="part") -> StationEstimate``; ``detector`` is a ``YoloSegDetector`` (anything with
``detect(image) -> list[Detection]``) or None for the classical segmenter.
``paper_edges(gray, box)``, ``robust_edges(gray, box, mask)``, ``fit_line_ls``, ``fit_line_robust``.

- ``paper``: ROI = box; per column the position of max |I(p+1) - I(p)|; least-squares line
  y = m x + c; theta = atan(m) + delta_cal; height from the mean edge row of a vertical slice at
  the box centre, h = k1 (y_ref - y_mean) + k2.
- ``default``: per column a smoothed signed gradient searched only inside the mask's vertical
  extent (clutter outside the part cannot win), the lowest strong edge above the mask bottom (the
  top edge of the face towards the camera, not the far edge of a visible top face nor the jaws),
  sub-pixel peak by a parabola, then RANSAC and a least-squares refit on the inliers so glints
  and clutter do not bend the line; height from the fitted line at the box centre.

``tilt_deg`` is the edge's angle in the image, positive when it rises to the right, before the
calibration offset; ``theta_cal_deg = tilt_deg + delta_cal_deg``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from screwdrive.perception.detector import Detection
from screwdrive.perception.holes import to_gray
from screwdrive.perception.segment import segment_part

METHODS = ("paper", "default")


@dataclass(frozen=True)
class StationSettings:
    """Calibration and tuning of Algorithm 1 (one camera)."""

    delta_cal_deg: float = 0.0  # eq. 10 offset
    k1: float = 1.0  # mm per px
    k2: float = 0.0  # mm
    y_ref: float = 0.0  # px
    slice_fraction: float = 0.1  # paper: width of the vertical slice, as a fraction of the box
    side_margin_fraction: float = 0.05  # default: columns dropped at each side of the box
    ransac_px: float = 1.0
    ransac_iters: int = 200
    smooth_sigma: float = 1.0


@dataclass
class StationEstimate:
    """Result of Algorithm 1 on one station image."""

    status: str  # "ok" | "failed"
    message: str
    method: str
    label: str = ""
    box: tuple[int, int, int, int] = (0, 0, 0, 0)
    tilt_deg: float = float("nan")
    theta_cal_deg: float = float("nan")
    edge_y_px: float = float("nan")
    height_mm: float = float("nan")
    line: tuple[float, float] = (float("nan"), float("nan"))  # y = m x + c, image px
    edge_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    detection: Detection | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)


def paper_edges(gray: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """Algorithm 1 step 3: per column of I[B], the row of max |I(p+1) - I(p)| -> Nx2 (x, y)."""
    x0, y0, x1, y1 = box
    roi = gray[y0:y1, x0:x1].astype(np.int16)
    if roi.shape[0] < 2 or roi.shape[1] < 2:
        return np.zeros((0, 2))
    G = np.abs(np.diff(roi, axis=0))
    p = G.argmax(0)
    return np.column_stack([np.arange(x0, x1, dtype=float), y0 + p + 0.5])  # between rows p and p+1


def robust_edges(gray: np.ndarray, box: tuple[int, int, int, int], mask: np.ndarray | None,
                 s: StationSettings | None = None) -> np.ndarray:
    """Sub-pixel top-edge points per column, searched inside the mask's extent -> Nx2 (x, y)."""
    s = s or StationSettings()
    x0, y0, x1, y1 = box
    w = x1 - x0
    m = int(round(s.side_margin_fraction * w))
    xa, xb = x0 + m, x1 - m
    pad = 6
    ya, yb = max(y0 - pad, 1), min(y1 + pad, gray.shape[0] - 1)
    roi: np.ndarray = gray[ya:yb, xa:xb].astype(np.float32)
    if roi.shape[0] < 5 or roi.shape[1] < 2:
        return np.zeros((0, 2))
    roi = cv2.GaussianBlur(roi, (0, 0), sigmaX=0.01 + s.smooth_sigma, sigmaY=s.smooth_sigma)
    G = np.abs(np.diff(roi, axis=0))  # G[i] sits between rows i and i+1: y = ya + i + 0.5
    rows = np.arange(G.shape[0])[:, None]
    if mask is not None:
        mm = mask[ya:yb, xa:xb]
        has = mm.any(0)
        top = np.where(has, mm.argmax(0), 0)
        bottom = np.where(has, mm.shape[0] - 1 - mm[::-1].argmax(0), G.shape[0])
        band = (rows >= top[None, :] - 4) & (rows <= bottom[None, :] - 5)
    else:
        band = np.ones_like(G, bool)
    Gb = np.where(band, G, 0.0)
    # local maxima above 40% of the column's strongest edge; keep the lowest one
    peak = np.zeros_like(Gb, bool)
    peak[1:-1] = (Gb[1:-1] >= Gb[:-2]) & (Gb[1:-1] > Gb[2:])
    strong = peak & (Gb >= 0.4 * Gb.max(0, keepdims=True)) & (Gb > 3.0)
    ok = strong.any(0)
    i = np.where(ok, G.shape[0] - 1 - strong[::-1].argmax(0), 0)
    cols = np.nonzero(ok & (i > 0) & (i < G.shape[0] - 1))[0]
    i = i[cols]
    g0, g1, g2 = G[i - 1, cols], G[i, cols], G[i + 1, cols]
    den = g0 - 2 * g1 + g2
    off = np.where(den < 0, 0.5 * (g0 - g2) / np.where(den == 0, -1, den), 0.0)
    y = ya + i + 0.5 + np.clip(off, -0.5, 0.5)
    return np.column_stack([xa + cols.astype(float), y])


def fit_line_ls(pts: np.ndarray) -> tuple[float, float]:
    """Algorithm 1 step 4: min sum (y - (m x + c))^2."""
    m, c = np.polyfit(pts[:, 0], pts[:, 1], 1)
    return float(m), float(c)


def fit_line_robust(pts: np.ndarray, tol_px: float = 1.0, iters: int = 200,
                    seed: int = 0) -> tuple[float, float, np.ndarray]:
    """RANSAC on point pairs, then a least-squares refit on the inliers (twice)."""
    n = len(pts)
    rng = np.random.default_rng(seed)
    a = rng.integers(0, n, iters)
    b = rng.integers(0, n, iters)
    ok = np.abs(pts[a, 0] - pts[b, 0]) > 0.2 * np.ptp(pts[:, 0])
    a, b = a[ok], b[ok]
    if len(a) == 0:
        m, c = fit_line_ls(pts)
        return m, c, np.ones(n, bool)
    m = (pts[b, 1] - pts[a, 1]) / (pts[b, 0] - pts[a, 0])
    c = pts[a, 1] - m * pts[a, 0]
    res = np.abs(pts[None, :, 1] - (m[:, None] * pts[None, :, 0] + c[:, None])) / np.sqrt(1 + m[:, None] ** 2)
    k = int(np.argmax((res < tol_px).sum(1)))
    inl = res[k] < tol_px
    mm, cc = m[k], c[k]
    for _ in range(2):
        mm, cc = fit_line_ls(pts[inl])
        r = np.abs(pts[:, 1] - (mm * pts[:, 0] + cc)) / np.sqrt(1 + mm * mm)
        inl = r < max(tol_px, 3.0 * 1.4826 * np.median(r[inl]))
    return float(mm), float(cc), inl


def estimate_station_pose(image: np.ndarray, detector=None, settings: StationSettings | None = None,
                          method: str = "default", label: str = "part") -> StationEstimate:
    """Algorithm 1 on one station image (see the module docstring)."""
    if method not in METHODS:
        raise ValueError(f"unknown station method {method!r}; expected one of {', '.join(METHODS)}")
    s = settings or StationSettings()
    gray = to_gray(image)
    t0 = time.perf_counter()
    if detector is None:
        det = segment_part(image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), label)
        dets = [det] if det is not None else []
    else:
        dets = detector.detect(image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
    t1 = time.perf_counter()
    timings = {"detect": (t1 - t0) * 1000.0}
    if not dets:
        return StationEstimate("failed", "no part found in the station image", method, timings_ms=timings)
    det = dets[0]
    H, W = gray.shape
    x0, y0, x1, y1 = det.int_box
    box = (max(x0, 0), max(y0, 0), min(x1, W), min(y1, H))
    est = StationEstimate("failed", "", method, det.label, box, detection=det, timings_ms=timings)
    if box[2] - box[0] < 10 or box[3] - box[1] < 4:
        est.message = f"the detected box {box} is too small to find an edge"
        return est
    if method == "paper":
        pts = paper_edges(gray, box)
        if len(pts) < 2:
            est.message = "no edge points"
            return est
        m, c = fit_line_ls(pts)
        inl = np.ones(len(pts), bool)
        # Step 5: vertical slice near the centre of B, mean edge row
        xc = 0.5 * (box[0] + box[2])
        half = max(1, int(round(s.slice_fraction * (box[2] - box[0]) / 2)))
        sl = (int(xc) - half, box[1], int(xc) + half + 1, box[3])
        ys = paper_edges(gray, sl)[:, 1]
        y_mean = float(ys.mean())
    else:
        pts = robust_edges(gray, box, det.mask, s)
        if len(pts) < 10:
            est.message = f"only {len(pts)} edge points along the top edge"
            est.edge_points = pts
            return est
        m, c, inl = fit_line_robust(pts, s.ransac_px, s.ransac_iters)
        y_mean = m * 0.5 * (box[0] + box[2]) + c
    theta = float(np.degrees(np.arctan(m)))
    est.timings_ms["edges_fit"] = (time.perf_counter() - t1) * 1000.0
    est.status, est.line = "ok", (m, c)
    est.tilt_deg = -theta  # image v points down: a line rising to the right has m < 0
    est.theta_cal_deg = est.tilt_deg + s.delta_cal_deg
    est.edge_y_px = float(y_mean)
    est.height_mm = s.k1 * (s.y_ref - y_mean) + s.k2
    est.edge_points, est.inliers = pts, inl
    return est
