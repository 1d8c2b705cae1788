"""Station-camera pose: tilt and height of the part's top edge (paper Section 4.2.1, Algorithm 1).

API
---
``estimate_station_pose(image, detector=None, settings=StationSettings(), method="default",
label="part", intrinsics=None, view=None, limits=None, expected_label=None) -> StationEstimate``;
``detector`` is a ``YoloSegDetector`` (anything with ``detect(image) -> list[Detection]``) or None;
``view`` is where the calibrated camera puts the part (``screwdrive.perception.evidence.view``).
``paper_edges(gray, box)``, ``robust_edges(gray, box, mask)``, ``fit_line_ls``, ``fit_line_robust``.

- ``paper``: ROI = the detector's box (without a detector, the classical segmenter's); per column
  the position of max |I(p+1) - I(p)|; least-squares line y = m x + c; theta = atan(m) + delta_cal;
  height from the mean edge row of a vertical slice at the box centre, h = k1 (y_ref - y_mean) + k2.
  No gates, as published: it is ``ok`` whenever it found a line (``advisory``: what the gates say).
- ``default`` with a ``view``: the edge is searched only in the band where the camera model puts
  the near top edge (``screwdrive.perception.evidence.edges.band_edges``: colour gradient of either
  polarity, lowest strong peak, sub-pixel), then RANSAC and a least-squares refit. When a straight
  edge runs lower in the band than that line (``lowest_band_line``: a faint part edge under a
  stronger edge of something behind it), the search starts from it instead. The line is then
  refined by a blurred step fitted to every pixel of a strip about it
  (``screwdrive.perception.evidence.edge_fit``: levels per column and channel, clipped pixels left
  out, the slope's standard error from block-averaged column offsets, a second step just above
  modelled when the strip holds one), and the columns whose own step lies on the line are its
  support; then fitted again over as far as the edge runs beyond the sure width. The height from
  the line at the middle of the part's columns. Without a detector the band is the ROI (no
  segmentation). Then the gates of ``screwdrive.perception.evidence.gates``: ``ok`` only when all
  pass, else ``suspect`` with the reasons; ``failed`` when there is no number at all.
- ``default`` without a ``view`` (an image from no known camera): per column a smoothed gradient
  searched only inside the mask's vertical extent, the lowest strong edge above the mask bottom,
  sub-pixel, RANSAC; the gates that need no camera model still apply.

``tilt_deg`` is the edge's angle in the image, positive when it rises to the right, before the
calibration offset; ``theta_cal_deg = tilt_deg + delta_cal_deg``.

Lens distortion: given the camera's calibrated ``intrinsics`` (OpenCV's k1 k2 p1 p2 k3), the edge
points are undistorted (``cv2.undistortPoints`` back to pixels of the same K) before the line fit
and the height's mean row, in both methods: a straight edge is straight only through the ideal
pinhole, and the webcam's barrel/pincushion would otherwise bend the fitted line. Without
intrinsics (or with zero distortion) the points are used as found.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from screwdrive.perception.detector import Detection
from screwdrive.perception.evidence.edge_fit import StepEdgeFit, edge_extent, fit_step_edge
from screwdrive.perception.evidence.edges import BandLine, band_edges, band_gradient, lowest_band_line
from screwdrive.perception.evidence.gates import StationLimits, box_measures, check_estimate, height_window
from screwdrive.perception.evidence.view import ExpectedView, view_for_camera
from screwdrive.perception.geometry import CameraIntrinsics, undistort_pixels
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
    band_sigma_u: float = 3.0  # band edges: smoothing along the edge (noise) ...
    band_sigma_v: float = 0.5  # ... and across it (little: a clipped face's plateau would bias the peak)
    band_k_noise: float = 3.5  # band edges: a peak must exceed this many times the band's noise
    edge_fit: bool = True  # default with a camera model: refine the line by a step fitted to the strip
    edge_fit_half_px: int = 5  # the strip's half height about the first line
    edge_fit_margin_px: float = 4.0  # columns left out at each end of the sure width
    line_k_noise: float = 3.0  # a straight edge across the band must exceed this many times its noise
    lower_edge_px: float = 2.0  # a straight edge this far below the column peaks' line replaces it
    edge_fit_two_steps: bool = True  # the step fit may model a second straight edge just above the part's
    edge_fit_grow: bool = True  # refit over as far as the edge runs beyond the sure width


@dataclass
class StationEstimate:
    """Result of Algorithm 1 on one station image."""

    status: str  # "ok" | "suspect" (a number that must not be used) | "failed" (no number)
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
    reasons: tuple[str, ...] = ()  # why it is not ok, one per failed gate
    measures: dict[str, float] = field(default_factory=dict)  # what the gates weighed
    advisory: tuple[str, ...] = ()  # paper method: what the gates would have said (it has none)
    camera: str = ""  # which station camera's model it was held to, when the caller says
    view: ExpectedView | None = None  # where the camera model put the part (for overlays)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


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


def _pick_detection(dets: list[Detection], view: ExpectedView | None) -> Detection:
    """The best detection, or (with a camera model) the one that lies most where the part can be:
    an object elsewhere must not be mistaken for the part because it scored higher."""
    if view is None or len(dets) == 1:
        return dets[0]
    return max(dets, key=lambda d: (box_measures(d.box, view.part_box, view.core_box)["core_cover"], d.score))


def _fit_measures(pts: np.ndarray, inl: np.ndarray, m: float, c: float, corr_px: float) -> dict[str, float]:
    """Residual, inlier ratio and the slope's standard error (deg). Neighbouring points are not
    independent (the gradient is smoothed along the edge over ``corr_px``), so the error counts one
    sample per 2 sqrt(pi) corr_px columns."""
    r = (pts[:, 1] - (m * pts[:, 0] + c)) / np.sqrt(1 + m * m)
    ri, xi = (r[inl], pts[inl, 0]) if inl.any() else (r, pts[:, 0])
    rms = float(np.sqrt(np.mean(ri ** 2)))
    sxx = float(np.sum((xi - xi.mean()) ** 2))
    se = rms / np.sqrt(max(sxx, 1e-9)) * np.sqrt(max(1.0, 2.0 * np.sqrt(np.pi) * corr_px))
    return {"rms_px": rms, "inlier_ratio": float(inl.mean()), "tilt_sigma_deg": float(np.degrees(se))}


def estimate_station_pose(image: np.ndarray, detector=None, settings: StationSettings | None = None,
                          method: str = "default", label: str = "part",
                          intrinsics: CameraIntrinsics | None = None, view: ExpectedView | None = None,
                          limits: StationLimits | None = None,
                          expected_label: str | None = None) -> StationEstimate:
    """Algorithm 1 on one station image (see the module docstring); ``intrinsics``: undistort the
    edge points with the calibrated lens model before fitting. ``view``: where the camera model
    puts the part (``screwdrive.perception.evidence.view``): the default method searches the edge only
    there, and the gates hold the detection to it. ``limits``: the gates' thresholds;
    ``expected_label``: the variant's part, which the detector's label must be."""
    if method not in METHODS:
        raise ValueError(f"unknown station method {method!r}; expected one of {', '.join(METHODS)}")
    s = settings or StationSettings()
    lim = limits or StationLimits()
    gray = to_gray(image)
    bgr = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    t0 = time.perf_counter()
    if detector is None:
        if view is not None and method == "default":  # the camera model is the ROI: no segmentation
            dets = [_view_detection(view, label, gray.shape)]
        else:
            det0 = segment_part(bgr, label)
            dets = [det0] if det0 is not None else []
    else:
        dets = detector.detect(bgr)
    t1 = time.perf_counter()
    timings = {"detect": (t1 - t0) * 1000.0}
    if not dets:
        return StationEstimate("failed", "no part found in the station image", method, timings_ms=timings,
                               reasons=("no part found in the station image",))
    det = _pick_detection(dets, view)
    H, W = gray.shape
    x0, y0, x1, y1 = det.int_box
    box = (max(x0, 0), max(y0, 0), min(x1, W), min(y1, H))
    est = StationEstimate("failed", "", method, det.label, box, detection=det, timings_ms=timings, view=view)

    def fail(msg: str) -> StationEstimate:
        est.status, est.message, est.reasons = "failed", msg, (msg,)
        return est

    if box[2] - box[0] < 10 or box[3] - box[1] < 4:
        return fail(f"the detected box {box} is too small to find an edge")
    measures: dict[str, float] = {}
    if view is not None and detector is not None:
        measures.update(box_measures(det.box, view.part_box, view.core_box))
    gradient = None  # the band's gradient (default with a camera model), shared by both edge searches
    if method == "paper":
        pts = undistort_pixels(paper_edges(gray, box), intrinsics)
        if len(pts) < 2:
            est.edge_points = pts
            return fail("no edge points")
        m, c = fit_line_ls(pts)
        inl = np.ones(len(pts), bool)
        # Step 5: vertical slice near the centre of B, mean edge row
        xc = 0.5 * (box[0] + box[2])
        half = max(1, int(round(s.slice_fraction * (box[2] - box[0]) / 2)))
        sl = (int(xc) - half, box[1], int(xc) + half + 1, box[3])
        ys = undistort_pixels(paper_edges(gray, sl), intrinsics)[:, 1]
        y_mean = float(ys.mean())
        measures["coverage"] = float(len(pts)) / max(box[2] - box[0], 1)
    else:
        if view is not None:
            gradient = band_gradient(bgr, view, s.band_sigma_u, s.band_sigma_v)
            measures["band_p90_dn"] = _band_level(gray, view)
            be = band_edges(gradient, k_noise=s.band_k_noise)
            raw, searched = be.points, max(be.columns_searched, 1)
            contrast, noise = be.contrast, be.noise
        else:
            raw = robust_edges(gray, box, det.mask, s)
            searched = max(int(round((box[2] - box[0]) * (1 - 2 * s.side_margin_fraction))), 1)
            contrast, noise = np.zeros(0), float("nan")
        pts = undistort_pixels(raw, intrinsics)
        if len(pts) < max(10, lim.min_points if view is not None else 10):
            est.edge_points = pts
            return fail(f"only {len(pts)} edge points along the top edge")
        m, c, inl = fit_line_robust(pts, s.ransac_px, s.ransac_iters)
        xc = 0.5 * (view.sure_u[0] + view.sure_u[1]) if view is not None else 0.5 * (box[0] + box[2])
        y_mean = m * xc + c
        measures["coverage"] = float(inl.sum()) / searched
        if len(contrast) == len(pts) and inl.any():
            med = float(np.median(contrast[inl]))
            measures["contrast_dn"] = med
            if np.isfinite(noise) and noise > 0:
                measures["snr"] = med / noise
    measures.update(_fit_measures(pts, inl, m, c, s.band_sigma_u if method == "default" else 0.5))
    if method == "default" and view is not None and s.edge_fit:
        first = (m, c)
        lowest = lowest_band_line(gradient, view, s.line_k_noise)
        if lowest is not None and intrinsics is not None and any(intrinsics.dist):
            ends = np.array([[u, lowest.m * u + lowest.c] for u in view.sure_u])
            (ua, va), (ub, vb) = undistort_pixels(ends, intrinsics)
            lowest = BandLine((vb - va) / (ub - ua), va - (vb - va) / (ub - ua) * ua, lowest.score, lowest.noise)
        if lowest is not None and (lowest.m * xc + lowest.c) - (m * xc + c) > s.lower_edge_px:
            # a straight edge runs below the one the column peaks chose: the part's silhouette is
            # the lowest edge, so what they chose lies behind the part
            first = (lowest.m, lowest.c)
        fit = fit_step_edge(bgr, first, (view.sure_u[0] + s.edge_fit_margin_px, view.sure_u[1] - s.edge_fit_margin_px),
                            s.edge_fit_half_px, intrinsics, two_steps=s.edge_fit_two_steps)
        if fit is None:
            est.edge_points, est.inliers = pts, inl
            return fail("no straight step fits the image around the edge points")
        coverage = fit.support * fit.columns / searched  # of the sure width, whatever is fitted next
        if s.edge_fit_grow:
            fit = _grown(bgr, fit, view, intrinsics, s)
        m, c = fit.m, fit.c
        y_mean = m * xc + c
        measures.update({"coverage": coverage, "inlier_ratio": fit.support,
                         "rms_px": fit.offset_rms_px, "tilt_sigma_deg": fit.slope_sigma_deg,
                         "second_step": float(fit.second_step)})
    theta = float(np.degrees(np.arctan(m)))
    est.timings_ms["edges_fit"] = (time.perf_counter() - t1) * 1000.0
    est.line = (m, c)
    est.tilt_deg = -theta  # image v points down: a line rising to the right has m < 0
    est.theta_cal_deg = est.tilt_deg + s.delta_cal_deg
    est.edge_y_px = float(y_mean)
    est.height_mm = s.k1 * (s.y_ref - y_mean) + s.k2
    est.edge_points, est.inliers = pts, inl
    measures["theta_cal_deg"] = est.theta_cal_deg
    measures["height_mm"] = est.height_mm
    if view is not None:
        ends = np.array([[u, m * u + c] for u in view.sure_u])
        if intrinsics is not None and any(intrinsics.dist):  # the band is in raw pixels
            ends = intrinsics.project(intrinsics.ray(ends))
        measures["line_in_band"] = float(view.inside_band(ends).all())
    report = check_estimate(measures, lim, det.label, expected_label)
    est.measures = report.measures
    if method == "paper":
        # The paper's Algorithm 1 has no gates: it answers whenever it found a line, so that it can
        # be measured as published; what the gates would have said is kept beside it.
        est.status, est.message = "ok", ""
        est.advisory = report.reasons
        return est
    est.status, est.reasons, est.message = report.status, report.reasons, report.message
    return est


def estimate_for_camera(image: np.ndarray, calibration, camera: str, part, detector=None, method: str = "default",
                        delta_cal_deg: float | None = None) -> StationEstimate:
    """``estimate_station_pose`` of an image from one of a cell's station cameras, held to that
    camera's model: its Alg. 1 constants and lens, the band where it can see the nominally seated
    ``part``, the heights a seated part can have and the variant's label. ``calibration`` is a cell
    file's ``Calibration``; ``delta_cal_deg`` overrides the camera's eq. 10 offset (0 when
    calibrating it)."""
    spec = calibration.stations[camera]
    view = view_for_camera(calibration, camera, part)
    limits = StationLimits(height_mm=height_window(calibration.T_WS_P_nominal(part), part, lever_mm=view.depth_half_mm))
    delta = spec.delta_cal_deg if delta_cal_deg is None else delta_cal_deg
    est = estimate_station_pose(image, detector, StationSettings(delta, spec.k1, spec.k2, spec.y_ref_px), method,
                                label=part.label, intrinsics=spec.intrinsics.intrinsics, view=view, limits=limits,
                                expected_label=part.label)
    est.camera = camera
    return est


def _band_level(gray: np.ndarray, view: ExpectedView) -> float:
    """The 90th percentile of the grey levels in the band over the sure width (raw pixels): how much
    of the camera's range the scene about the edge uses."""
    H, W = gray.shape
    r0, r1 = max(int(view.row_lo.min()), 0), min(int(np.ceil(view.row_hi.max())) + 1, H)
    u0, u1 = max(int(view.sure_u[0]), 0), min(int(np.ceil(view.sure_u[1])) + 1, W)
    band = gray[r0:r1, u0:u1]
    return float(np.percentile(band, 90)) if band.size else float("nan")


def _grown(image: np.ndarray, fit: StepEdgeFit, view: ExpectedView, intrinsics: CameraIntrinsics | None,
           s: StationSettings) -> StepEdgeFit:
    """The step fit again over as far as the edge runs beyond the sure width (within the band's
    columns): the part usually shows more of its edge than every tolerated placement shares, and
    the slope's error falls as the edge's length to the power 1.5."""
    sure = (view.sure_u[0] + s.edge_fit_margin_px, view.sure_u[1] - s.edge_fit_margin_px)
    ua, ub = edge_extent(image, fit, sure, (float(view.columns[0]), float(view.columns[-1])), intrinsics,
                         s.edge_fit_half_px)
    ua, ub = ua + s.edge_fit_margin_px, ub - s.edge_fit_margin_px
    if ub - ua <= 1.05 * (sure[1] - sure[0]):
        return fit  # not worth a second fit
    wide = fit_step_edge(image, (fit.m, fit.c), (min(ua, sure[0]), max(ub, sure[1])), s.edge_fit_half_px,
                         intrinsics, two_steps=s.edge_fit_two_steps)
    return wide if wide is not None else fit


def _view_detection(view: ExpectedView, label: str, shape: tuple[int, int]) -> Detection:
    """The camera model's part box as a detection (no model): the ROI of both methods."""
    H, W = shape
    x0, y0, x1, y1 = view.part_box
    box = (max(x0, 0.0), max(y0, 0.0), min(x1, float(W)), min(y1, float(H)))
    mask = np.zeros((H, W), bool)
    mask[int(box[1]):int(np.ceil(box[3])), int(box[0]):int(np.ceil(box[2]))] = True
    return Detection(label, 1.0, box, mask)
