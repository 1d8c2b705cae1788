"""Polarity-agnostic top-edge points inside the band the camera model allows.

API
---
``band_gradient(image, view, smooth_sigma=1.0, sigma_y=None, side_margin_px=4) -> BandGradient | None``
``band_edges(band_gradient, rel=0.3, k_noise=6.0) -> BandEdges``
``lowest_band_line(band_gradient, view, k_line=3.0, ...) -> BandLine | None``

Per image column of the band (``screwdrive.perception.evidence.view.ExpectedView``), the vertical
colour gradient magnitude ``sqrt(sum_c (d I_c / dv)^2)`` after a small Gaussian: it does not care
whether the part is brighter or darker than what is behind it (a dark anodised part, a white
balance that makes part and wall the same grey but not the same colour), and only rows the edge
can occupy are searched, so the jaws, clutter and other objects outside the band cannot win. Of the
column's peaks above ``rel`` of its strongest and above ``k_noise`` times the band's noise level,
the lowest is kept: the near top edge is the lowest edge of the part's silhouette (a top face seen
at a tilt lies above it). Peaks are refined to sub-pixel by a parabola. ``contrast`` is the
gradient at each point in DN per pixel, the evidence the gates weigh.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from screwdrive.perception.evidence.view import ExpectedView


@dataclass(frozen=True)
class BandEdges:
    """Edge points (Nx2 u, v) with their gradient (DN/px) and the band's noise level (DN/px)."""

    points: np.ndarray
    contrast: np.ndarray
    noise: float
    columns_searched: int


def _gradient(image: np.ndarray, x0: int, x1: int, y0: int, y1: int, sigma: float,
              sigma_y: float | None = None) -> np.ndarray:
    """Colour gradient magnitude across rows (smoothed ``sigma`` along, ``sigma_y`` across)."""
    roi = image[y0:y1, x0:x1].astype(np.float32)
    if roi.ndim == 2:
        roi = roi[:, :, None]
    sy = sigma if sigma_y is None else sigma_y
    g2 = np.zeros((y1 - y0 - 1, x1 - x0), np.float32)
    for c in range(roi.shape[2]):
        ch = cv2.GaussianBlur(roi[:, :, c], (0, 0), sigmaX=0.01 + sigma, sigmaY=0.01 + sy)
        g2 += np.diff(ch, axis=0) ** 2
    return np.sqrt(g2)  # row i sits between image rows y0 + i and y0 + i + 1


@dataclass(frozen=True)
class BandGradient:
    """The colour gradient over the band's sure columns (``cols``): ``G`` over the band's bounding
    rows (row i between image rows y0 + i and y0 + i + 1), ``band`` which of its cells the camera
    model allows, ``ok`` the columns where it puts the band, ``noise`` the band's noise level
    (DN/px): the median gradient is flat face or wall almost everywhere, MAD-scaled."""

    cols: np.ndarray
    ok: np.ndarray
    y0: int
    G: np.ndarray
    band: np.ndarray
    noise: float


def band_gradient(image: np.ndarray, view: ExpectedView, smooth_sigma: float = 1.0, sigma_y: float | None = None,
                  side_margin_px: int = 4) -> BandGradient | None:
    """The gradient of ``image`` (BGR or grey) in ``view``'s band, smoothed ``smooth_sigma`` along
    the edge and ``sigma_y`` across it; None when the band is not in the image."""
    H, W = image.shape[:2]
    ua = max(int(np.ceil(view.sure_u[0])) + side_margin_px, 0)
    ub = min(int(np.floor(view.sure_u[1])) - side_margin_px, W - 1)
    if ub - ua < 2:
        return None
    cols = np.arange(ua, ub + 1)
    lo, hi = view.band_at(cols.astype(float))
    ok = np.isfinite(lo) & np.isfinite(hi)
    if not ok.any():
        return None
    y0 = max(int(np.floor(np.nanmin(lo))) - 3, 0)
    y1 = min(int(np.ceil(np.nanmax(hi))) + 4, H)
    if y1 - y0 < 6:
        return None
    G = _gradient(image, ua, ub + 1, y0, y1, smooth_sigma, sigma_y)
    rows = y0 + np.arange(G.shape[0])[:, None] + 0.5
    band = (rows >= lo[None, :]) & (rows <= hi[None, :]) & ok[None, :]
    vals = G[band]
    noise = float(1.4826 * np.median(vals)) if vals.size else float("nan")
    return BandGradient(cols, ok, y0, G, band, noise)


def band_edges(b: BandGradient | None, rel: float = 0.3, k_noise: float = 6.0) -> BandEdges:
    """The near top edge's points in the band's gradient ``b`` (``band_gradient``)."""
    if b is None:
        return BandEdges(np.zeros((0, 2)), np.zeros(0), float("nan"), 0)
    cols, y0, G, noise = b.cols, b.y0, b.G, b.noise
    Gb = np.where(b.band, G, 0.0)
    peak = np.zeros_like(Gb, bool)
    peak[1:-1] = (Gb[1:-1] >= Gb[:-2]) & (Gb[1:-1] > Gb[2:])
    floor = max(k_noise * noise, 1.0) if np.isfinite(noise) else 1.0
    strong = peak & (Gb >= rel * Gb.max(0, keepdims=True)) & (Gb > floor)
    has = strong.any(0)
    i = np.where(has, G.shape[0] - 1 - strong[::-1].argmax(0), 0)
    keep = has & (i > 0) & (i < G.shape[0] - 1)
    c = np.nonzero(keep)[0]
    i = i[c]
    g0, g1, g2 = G[i - 1, c], G[i, c], G[i + 1, c]
    den = g0 - 2 * g1 + g2
    off = np.where(den < 0, 0.5 * (g0 - g2) / np.where(den == 0, -1, den), 0.0)
    y = y0 + i + 0.5 + np.clip(off, -0.5, 0.5)
    return BandEdges(np.column_stack([cols[c].astype(float), y]), g1.astype(float), noise, int(b.ok.sum()))


@dataclass(frozen=True)
class BandLine:
    """A straight edge found across the band: ``v = m u + c`` (px), its score (the gradient most of
    its columns reach, DN/px) and the band's noise level (DN/px)."""

    m: float
    c: float
    score: float
    noise: float


def lowest_band_line(b: BandGradient | None, view: ExpectedView, k_line: float = 3.0, max_tilt_deg: float = 5.0,
                     step_deg: float = 0.1, quantile: float = 0.3, block_px: int = 8) -> BandLine | None:
    """The lowest straight edge that crosses most of the band's columns.

    Per-column peaks keep an edge only where it is strong against the column's strongest, so an
    object behind the part with more contrast than the part's own edge (a dark box on the wall
    just above a part nearly the wall's grey) wins every column. Summed along a line instead, a
    weak straight edge stands out of the noise by the square root of its length. Every line
    through the band at tilts within ``max_tilt_deg`` of the camera model's nominal edge is scored
    by the ``quantile`` of the gradient along it (so it must be there in most columns, not in a
    few strong ones); of the lines scoring above ``k_line`` times the band's noise that are peaks
    across the band, the lowest is the part's near top edge (anything behind the part lies above
    its silhouette). None when no line stands out."""
    if b is None or len(b.cols) <= 10 or b.ok.mean() < 0.5 or not np.isfinite(b.noise):
        return None
    cols, y0, G, noise = b.cols, b.y0, b.G, b.noise
    ua, ub = int(cols[0]), int(cols[-1])
    Gb = np.where(b.band, G, 0.0)
    (nu0, nv0), (nu1, nv1) = view.nominal_edge
    m_nom = (nv1 - nv0) / (nu1 - nu0) if nu1 != nu0 else 0.0
    a_nom = np.degrees(np.arctan(m_nom))
    slopes = np.tan(np.radians(a_nom + np.arange(-max_tilt_deg, max_tilt_deg + 1e-9, step_deg)))
    # columns averaged in blocks short enough that a line drifts less than a pixel across one
    nb = max(len(cols) // block_px, 1)
    Gk = Gb[:, : nb * block_px].reshape(Gb.shape[0], nb, block_px).mean(2)
    uc = 0.5 * (ua + ub)
    du = cols[: nb * block_px].reshape(nb, block_px).mean(1) - uc
    n_rows = G.shape[0]
    centre = np.arange(n_rows)  # the line's row index at the middle column
    j = np.arange(nb)
    q = min(int(quantile * nb), nb - 1)
    scores = np.zeros((len(slopes), n_rows))
    for k, m in enumerate(slopes):
        idx = centre[:, None] + np.round(m * du)[None, :].astype(int)
        inside = (idx >= 0) & (idx < n_rows)
        g = np.where(inside, Gk[np.clip(idx, 0, n_rows - 1), j[None, :]], 0.0)
        scores[k] = np.partition(g, q, axis=1)[:, q]
    best_k = scores.argmax(0)
    profile = scores[best_k, centre]
    peak = np.zeros(n_rows, bool)
    peak[1:-1] = (profile[1:-1] >= profile[:-2]) & (profile[1:-1] > profile[2:])
    strong = np.nonzero(peak & (profile > max(k_line * noise, 1.0)))[0]
    if not len(strong):
        return None
    i = int(strong.max())
    m = float(slopes[best_k[i]])
    vc = y0 + i + 0.5
    return BandLine(m, vc - m * uc, float(profile[i]), noise)
