"""Screw-hole detection in the arm camera image (paper Section 4.2.2, first half).

API
---
``detect_holes(image, part=None, method="default", intrinsics=None, expected_radius_px=None,
settings=HoleSettings()) -> HoleDetections``

- ``paper``: grayscale -> binarise (Otsu) -> Gaussian blur -> Hough circles, centres as Hough
  gives them (on its half-pixel grid).
- ``default``: Hough circles on a downscaled, blurred image only *find* candidates; each one is
  then measured at full resolution: intensity profiles along rays from the candidate centre,
  sub-pixel gradient peaks (parabola through the three samples around the maximum), and an
  ellipse fit (``cv2.fitEllipseDirect``) with a residual-based rejection of bad edge points.
  Candidates without a clean closed edge are dropped.

The expected hole radius in pixels is taken from ``expected_radius_px`` if given, else estimated
from the image itself (round dark blobs of an Otsu binarisation), so both methods get the same
search range.

Bounded work: a Hough transform costs in proportion to the edge pixels it votes with, and an image
of noise is nearly all edges (one took minutes). So the edges the circle search would see are
counted first and an image with more than ``max_edge_px`` is not searched; more than
``max_candidates`` circles are not refined; and the whole detection stops at ``time_budget_s``.
Each of these returns no holes and a message saying which bound was hit (``status`` "failed"),
never a hang: a part has a handful of holes, so an image that needs more is not a picture of one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from screwdrive.perception.geometry import CameraIntrinsics
from screwdrive.perception.part import Part
from screwdrive.spec.errors import UserError

METHODS = ("paper", "default")


@dataclass(frozen=True)
class HoleDetection:
    """One detected hole: centre (u, v) and radius r in pixels (pixel centres at integers)."""

    u: float
    v: float
    r: float
    score: float = 1.0  # default method: fraction of rays with a valid edge


@dataclass(frozen=True)
class HoleDetections:
    """All holes found in one image."""

    holes: list[HoleDetection]
    image_size: tuple[int, int]  # (width, height)
    method: str
    radius_px: float  # the expected radius the search used
    message: str = ""

    @property
    def status(self) -> str:
        """``ok`` when holes were found, else ``failed`` (``message`` says why)."""
        return "ok" if self.holes else "failed"

    def centres(self) -> np.ndarray:
        return np.array([[h.u, h.v] for h in self.holes], dtype=float).reshape(-1, 2)

    def __len__(self) -> int:
        return len(self.holes)


@dataclass(frozen=True)
class HoleSettings:
    """Tuning of both hole detectors."""

    radius_tolerance: float = 0.35  # search radii r*(1 -+ tol)
    paper_blur_ksize: int = 9
    paper_blur_sigma: float = 2.0
    hough_param1: float = 100.0  # Canny high threshold
    hough_param2: float = 20.0  # accumulator threshold (paper chain)
    candidate_px: float = 10.0  # default: downscale so the radius is about this many pixels
    alt_param2: float = 0.75  # HOUGH_GRADIENT_ALT circle "perfectness"
    rays: int = 64
    min_edge_fraction: float = 0.7
    max_fit_rms_px: float = 1.0
    min_contrast: float = 15.0
    # Bounds on the work (module docstring). The shipped parts' twin images have under 20,000
    # edge pixels and 8 candidates; uniform noise has around 900,000 and would take minutes.
    max_edge_px: int = 80_000
    max_candidates: int = 40
    time_budget_s: float = 2.0
    extra: dict = field(default_factory=dict)


class HoleDetectionError(UserError, ValueError):
    """The image cannot be used for hole detection (wrong type, shape, empty)."""


class _OverBudget(Exception):
    """A bound of the search was hit; the message says which (returned as a failed detection)."""


class _Budget:
    """The detection's deadline, checked between steps and between candidates."""

    def __init__(self, seconds: float) -> None:
        self.seconds, self.deadline = seconds, time.monotonic() + seconds

    def check(self, doing: str) -> None:
        if time.monotonic() > self.deadline:
            raise _OverBudget(f"hole detection ran out of its time budget of {self.seconds:g} s ({doing})")


def _check_edges(edges: np.ndarray, s: HoleSettings) -> None:
    """Refuse a circle search whose Hough transform would vote with more than ``max_edge_px``."""
    n = cv2.countNonZero(edges)
    if n > s.max_edge_px:
        raise _OverBudget(f"too many edge pixels for the circle search ({n} > {s.max_edge_px}): image too noisy")


def _check_candidates(n: int, s: HoleSettings) -> None:
    if n > s.max_candidates:
        raise _OverBudget(f"too many candidate circles ({n} > {s.max_candidates}): image too noisy")


def to_gray(image: np.ndarray) -> np.ndarray:
    """uint8 grayscale view of a BGR/BGRA/gray image; raises HoleDetectionError if unusable."""
    if not isinstance(image, np.ndarray) or image.size == 0:
        raise HoleDetectionError("image is empty")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        gray = image
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    else:
        raise HoleDetectionError(f"image has shape {image.shape}; expected HxW, HxWx3 or HxWx4")
    if gray.dtype != np.uint8:
        if gray.dtype == np.uint16:
            gray = (gray >> 8).astype(np.uint8)
        elif np.issubdtype(gray.dtype, np.floating):
            scale = 255.0 if float(np.nanmax(gray)) <= 1.0 else 1.0
            gray = np.clip(gray * scale, 0, 255).astype(np.uint8)
        else:
            raise HoleDetectionError(f"image dtype {gray.dtype} is not supported (uint8, uint16, float)")
    if min(gray.shape) < 16:
        raise HoleDetectionError(f"image of {gray.shape[1]}x{gray.shape[0]} px is too small")
    return gray


def estimate_hole_radius_px(gray: np.ndarray) -> float | None:
    """Median radius of round dark blobs (Otsu binarisation of a downscaled copy), or None."""
    k = max(1, int(round(max(gray.shape) / 800)))
    small = cv2.resize(gray, (gray.shape[1] // k, gray.shape[0] // k), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (5, 5), 0)
    _, dark = cv2.threshold(small, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    _, _, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    h, w = small.shape
    # vectorised over the components: a speckled image has hundreds of thousands of them
    x, y, bw, bh, area = (stats[1:, i].astype(np.float64) for i in range(5))
    inside = (area >= 12) & (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h)
    aspect = bw / np.maximum(bh, 1)
    fill = area / np.maximum(bw * bh, 1)  # a disc fills pi/4 of its box
    round_ = inside & (aspect > 0.6) & (aspect < 1.67) & (fill > 0.6) & (fill < 0.9)
    if not round_.any():
        return None
    return float(np.median(np.sqrt(area[round_] / np.pi) * k))


def detect_holes(image: np.ndarray, part: Part | None = None, method: str = "default",
                 intrinsics: CameraIntrinsics | None = None, expected_radius_px: float | None = None,
                 settings: HoleSettings | None = None) -> HoleDetections:
    """Detect circular holes; ``method`` is ``paper`` or ``default`` (see the module docstring).

    ``part`` and ``intrinsics`` are accepted for the behaviours' uniform call; the radius search
    range comes from ``expected_radius_px`` or from the image."""
    if method not in METHODS:
        raise ValueError(f"unknown hole method {method!r}; expected one of {', '.join(METHODS)}")
    settings = settings or HoleSettings()
    budget = _Budget(settings.time_budget_s)
    gray = to_gray(image)
    size = (gray.shape[1], gray.shape[0])
    r = expected_radius_px or estimate_hole_radius_px(gray)
    if r is None:
        return HoleDetections([], size, method, 0.0, "no round dark blob found to size the hole search")
    try:
        if method == "paper":
            holes = _paper_hough(gray, r, settings)
        else:
            cands = _candidates(gray, r, settings)
            holes = []
            for i, c in enumerate(cands):
                budget.check(f"refined {i} of {len(cands)} candidates")
                h = refine_hole(gray, c, settings)
                if h is not None:
                    holes.append(h)
            holes = _dedupe(holes)
        budget.check("circle search")
    except _OverBudget as exc:
        return HoleDetections([], size, method, float(r), str(exc))
    return HoleDetections(holes, size, method, float(r), "" if holes else "no holes found")


def _paper_hough(gray: np.ndarray, r: float, s: HoleSettings) -> list[HoleDetection]:
    """Paper chain: grayscale -> binarise -> Gaussian blur -> Hough circles."""
    _, binary = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    blurred = cv2.GaussianBlur(binary, (s.paper_blur_ksize, s.paper_blur_ksize), s.paper_blur_sigma)
    _check_edges(cv2.Canny(blurred, s.hough_param1 / 2, s.hough_param1), s)  # the edges HOUGH_GRADIENT votes with
    circles = cv2.HoughCircles(blurred, cv2.HOUGH_GRADIENT, dp=1, minDist=1.5 * r,
                               param1=s.hough_param1, param2=s.hough_param2,
                               minRadius=int(r * (1 - s.radius_tolerance)),
                               maxRadius=int(np.ceil(r * (1 + s.radius_tolerance))))
    if circles is None:
        return []
    _check_candidates(len(circles[0]), s)
    return [HoleDetection(float(u), float(v), float(rr)) for u, v, rr in circles[0]]


def _candidates(gray: np.ndarray, r: float, s: HoleSettings) -> list[tuple[float, float, float]]:
    """Hough candidates on a downscaled copy, in full-resolution pixels."""
    k = max(1.0, r / s.candidate_px)
    small = cv2.resize(gray, (int(round(gray.shape[1] / k)), int(round(gray.shape[0] / k))),
                       interpolation=cv2.INTER_AREA) if k > 1 else gray
    small = cv2.GaussianBlur(small, (5, 5), 1.0)
    rs = r / k
    p1 = s.hough_param1 * 3
    # the edges HOUGH_GRADIENT_ALT votes with: Canny on Scharr derivatives
    dx, dy = cv2.Scharr(small, cv2.CV_16S, 1, 0), cv2.Scharr(small, cv2.CV_16S, 0, 1)
    _check_edges(cv2.Canny(dx, dy, p1 / 2, p1, L2gradient=True), s)
    circles = cv2.HoughCircles(small, cv2.HOUGH_GRADIENT_ALT, dp=1, minDist=1.5 * rs,
                               param1=p1, param2=s.alt_param2,
                               minRadius=max(2, int(rs * (1 - s.radius_tolerance))),
                               maxRadius=int(np.ceil(rs * (1 + s.radius_tolerance))))
    if circles is None:
        return []
    _check_candidates(len(circles[0]), s)
    sx, sy = gray.shape[1] / small.shape[1], gray.shape[0] / small.shape[0]
    # small-image pixel centre i covers full-res [i*k, (i+1)*k): centre (i + 0.5) * k - 0.5
    return [((u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5, rr * (sx + sy) / 2) for u, v, rr in circles[0]]


def _ray_edges(gray_f: np.ndarray, cu: float, cv_: float, r: float, n_rays: int,
               min_contrast: float):
    """Sub-pixel edge radius along ``n_rays`` rays; NaN where no clean edge."""
    ang = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    step = 0.25
    t = np.arange(0.45 * r, 1.55 * r + step, step)
    du, dv = np.cos(ang)[:, None], np.sin(ang)[:, None]
    mapx = (cu + du * t[None, :]).astype(np.float32)
    mapy = (cv_ + dv * t[None, :]).astype(np.float32)
    prof = cv2.remap(gray_f, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = cv2.GaussianBlur(prof, (0, 0), sigmaX=2.0, sigmaY=0.01)  # smooth along each ray only
    grad = np.gradient(prof, axis=1)
    inside, outside = np.median(prof[:, :4]), np.median(prof[:, -4:])
    if abs(outside - inside) < min_contrast:
        return ang, np.full(n_rays, np.nan)
    if outside < inside:  # bright hole on a dark plate
        grad = -grad
    i = np.argmax(grad[:, 1:-1], axis=1) + 1
    rows = np.arange(n_rays)
    g0, g1, g2 = grad[rows, i - 1], grad[rows, i], grad[rows, i + 1]
    denom = g0 - 2 * g1 + g2
    off = np.where(denom < 0, 0.5 * (g0 - g2) / np.where(denom == 0, -1, denom), 0.0)
    rad = t[i] + np.clip(off, -0.5, 0.5) * step
    ok = g1 > 0.3 * np.median(g1)
    rad[~ok] = np.nan
    return ang, rad


def refine_hole(gray: np.ndarray, candidate: tuple[float, float, float],
                settings: HoleSettings | None = None) -> HoleDetection | None:
    """Sub-pixel centre of one hole from a rough (u, v, r): radial gradient edges + ellipse fit."""
    s = settings or HoleSettings()
    cu, cv_, r = candidate
    h, w = gray.shape
    pad = int(1.7 * r) + 4
    u0, v0 = int(max(cu - pad, 0)), int(max(cv_ - pad, 0))
    u1, v1 = int(min(cu + pad + 1, w)), int(min(cv_ + pad + 1, h))
    if u1 - u0 < 8 or v1 - v0 < 8:
        return None
    roi = gray[v0:v1, u0:u1].astype(np.float32)
    lu, lv = cu - u0, cv_ - v0
    score = 0.0
    for _ in range(2):  # re-centre once: rays from a better centre cross the edge squarely
        ang, rad = _ray_edges(roi, lu, lv, r, s.rays, s.min_contrast)
        good = np.isfinite(rad)
        score = float(good.mean())
        if score < s.min_edge_fraction:
            return None
        pts = np.column_stack([lu + rad * np.cos(ang), lv + rad * np.sin(ang)])[good]
        for _ in range(2):  # fit, drop outlying edge points, refit
            (eu, ev), (a, b), _ = cv2.fitEllipseDirect(pts.astype(np.float32))
            d = np.hypot(pts[:, 0] - eu, pts[:, 1] - ev) - (a + b) / 4
            res = np.abs(d - np.median(d))
            keep = res < max(3 * 1.4826 * np.median(res), 0.3)
            if keep.sum() < 0.5 * s.rays or keep.all():
                break
            pts = pts[keep]
        rms = float(np.sqrt(np.mean(res[keep] ** 2))) if keep.any() else np.inf
        if rms > s.max_fit_rms_px or not (0.5 * r < (a + b) / 4 < 1.5 * r):
            return None
        lu, lv, r = float(eu), float(ev), float((a + b) / 4)
    return HoleDetection(lu + u0, lv + v0, r, score)


def _dedupe(holes: list[HoleDetection]) -> list[HoleDetection]:
    """Drop refined holes that converged onto another one (keep the higher score)."""
    out: list[HoleDetection] = []
    for hd in sorted(holes, key=lambda x: -x.score):
        if all(np.hypot(hd.u - o.u, hd.v - o.v) > 0.5 * min(hd.r, o.r) for o in out):
            out.append(hd)
    return out
