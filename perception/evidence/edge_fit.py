"""The near top edge refined by fitting a blurred step to every pixel of a strip around it.

API
---
``fit_step_edge(image, line, u_range, half_width_px=5, intrinsics=None) -> StepEdgeFit | None``

Per-column gradient peaks use three pixels of each column; under low contrast (a part nearly the
grey of the wall, a dim room) their noise is what limits the tilt. Here the intensity of every
pixel of a strip ``half_width_px`` either side of a first line ``v = m u + c`` is modelled as a
blurred step across that line,

    I_k(u, v) = a_k(u) + b_k(u) * Phi((v - m u - c) / s),

with a level ``a`` and a step ``b`` of their own in every column and colour channel: the part and
what is behind it may change colour along the edge (clutter, a stripe, a shadow), and either may be
the brighter one (``b`` of either sign), so nothing about the look is assumed but that the edge is
a straight step. The levels are solved in closed form for each (m, c, s) (variable projection), so
``scipy.optimize.least_squares`` searches three parameters, with a soft-L1 loss scaled to the
strip's noise so that a pixel of clutter inside the strip does not pull the line. The slope's
standard error comes from the fit's Jacobian and residuals.

With a lens model, the strip is first resampled to the ideal pinhole (``cv2.remap``), where the edge
is straight; ``line`` and the result are in undistorted pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.special import ndtr

from screwdrive.perception.geometry import CameraIntrinsics


@dataclass(frozen=True)
class StepEdgeFit:
    """The refined line ``v = m u + c`` (px), its blur ``s`` (px), the slope's standard error (deg),
    the residual noise (DN), the median step across the edge (DN), the columns fitted, the
    fraction of them whose own step lies on the line (``support``) and those columns' RMS offset
    from it (px)."""

    m: float
    c: float
    blur_px: float
    slope_sigma_deg: float
    noise_dn: float
    step_dn: float
    columns: int
    support: float
    offset_rms_px: float


def _strip(image: np.ndarray, line: tuple[float, float], u0: int, u1: int, w: int,
           intrinsics: CameraIntrinsics | None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Columns u (n,), rows v (n, 2w+1) and values (n, 2w+1, channels) of the strip, float32."""
    m, c = line
    u = np.arange(u0, u1 + 1, dtype=np.float64)
    centre = np.round(m * u + c)
    v = centre[:, None] + np.arange(-w, w + 1)[None, :]
    img = image.astype(np.float32)
    if img.ndim == 2:
        img = img[:, :, None]
    H, W = img.shape[:2]
    if intrinsics is not None and any(intrinsics.dist):
        # sample the raw image where each ideal-pinhole pixel of the strip was imaged
        uu = np.broadcast_to(u[:, None], v.shape)
        src = intrinsics.project(intrinsics.ray(np.column_stack([uu.ravel(), v.ravel()])))
        mx = src[:, 0].reshape(v.shape).astype(np.float32)
        my = src[:, 1].reshape(v.shape).astype(np.float32)
        if mx.min() < 0 or my.min() < 0 or mx.max() > W - 1 or my.max() > H - 1:
            return None
        vals = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if vals.ndim == 2:
            vals = vals[:, :, None]
    else:
        if v.min() < 0 or v.max() > H - 1 or u0 < 0 or u1 > W - 1:
            return None
        vals = img[v.astype(int), u.astype(int)[:, None]]
    return u, v, vals.astype(np.float64)


def _residuals(p: np.ndarray, u: np.ndarray, v: np.ndarray, vals: np.ndarray,
               w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted residuals of the step model at parameters (m, c, log s), levels
    solved per column and channel by weighted least squares; also the steps b (n, channels).
    ``w`` (0 or 1 per value) leaves out clipped pixels, whose level is not the scene's."""
    m, c = p[0], p[1]
    d = v - (m * u[:, None] + c)  # (n, k)
    phi = np.broadcast_to(ndtr(d / math.exp(p[2]))[:, :, None], vals.shape)  # (n, k, ch)
    sw, sp, spp = w.sum(1), (w * phi).sum(1), (w * phi * phi).sum(1)  # (n, ch)
    si, spi = (w * vals).sum(1), (w * phi * vals).sum(1)
    den = sw * spp - sp * sp
    den = np.where(np.abs(den) < 1e-9, 1e-9, den)
    b = (sw * spi - sp * si) / den
    a = (si - b * sp) / np.maximum(sw, 1e-9)
    r = w * (vals - (a[:, None, :] + b[:, None, :] * phi))
    return r.ravel(), b


def fit_step_edge(image: np.ndarray, line: tuple[float, float], u_range: tuple[float, float],
                  half_width_px: int = 5, intrinsics: CameraIntrinsics | None = None,
                  blur0_px: float = 1.0, block_px: int = 8, support_px: float = 1.0,
                  support_k: float = 4.0, clip_dn: float = 250.0) -> StepEdgeFit | None:
    """Refine ``line`` (undistorted px) over columns ``u_range`` of ``image`` (BGR or grey); None
    when the strip leaves the image or the fit does not converge to a step."""
    u0, u1 = int(math.ceil(u_range[0])), int(math.floor(u_range[1]))
    if u1 - u0 < 10 or not all(map(math.isfinite, (*line, *u_range))):
        return None
    strip = _strip(image, line, u0, u1, half_width_px, intrinsics)
    if strip is None:
        return None
    u, v, vals = strip
    uc = 0.5 * (u0 + u1)  # fit about the middle: slope and offset uncorrelated
    us = u - uc
    m0, c0 = line
    p0 = np.array([m0, m0 * uc + c0, math.log(blur0_px)])
    w = (vals < clip_dn).all(2, keepdims=True) * np.ones((1, 1, vals.shape[2]))
    r0, _ = _residuals(p0, us, v, vals, w)
    noise = max(1.4826 * float(np.median(np.abs(r0 - np.median(r0)))), 0.5)
    lo = [m0 - 0.05, p0[1] - half_width_px + 1, math.log(0.3)]
    hi = [m0 + 0.05, p0[1] + half_width_px - 1, math.log(half_width_px / 1.5)]
    try:
        sol = least_squares(_residuals_only, p0, args=(us, v, vals, w), loss="soft_l1",
                            f_scale=2.0 * noise, bounds=(lo, hi), x_scale=[1e-3, 0.1, 0.1],
                            max_nfev=60)
    except (ValueError, np.linalg.LinAlgError):
        return None
    if sol.status <= 0:
        return None
    r, b = _residuals(sol.x, us, v, vals, w)
    dof = max(r.size - len(p0), 1)
    sigma2 = float(np.sum(sol.fun ** 2)) / dof
    try:
        J = np.asarray(sol.jac, float)
        cov = np.linalg.inv(J.T @ J) * sigma2
    except np.linalg.LinAlgError:
        return None
    m, c_mid = float(sol.x[0]), float(sol.x[1])
    offsets = _column_offsets(sol.x, us, v, vals, b, w)
    slope_se = max(math.sqrt(max(float(cov[0, 0]), 0.0)), _block_slope_se(us, offsets, block_px))
    bn = np.sqrt((b * b).sum(1))
    noise_dn = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    # a column supports the line when its own step is there: clearly above the noise of a step
    # estimated from the strip's rows, and within a pixel of the line
    b_sigma = noise_dn * math.sqrt(2.0 * vals.shape[2] / v.shape[1])
    on = (np.abs(offsets) < support_px) & (bn > support_k * b_sigma)
    rms = float(np.sqrt(np.mean(offsets[on] ** 2))) if on.any() else float("inf")
    return StepEdgeFit(m, c_mid - m * uc, float(np.exp(sol.x[2])), math.degrees(slope_se / (1 + m * m)),
                       noise_dn, float(np.median(bn)), len(u), float(on.mean()), rms)


def _column_offsets(p: np.ndarray, u: np.ndarray, v: np.ndarray, vals: np.ndarray, b: np.ndarray,
                    w: np.ndarray, steps: int = 3) -> np.ndarray:
    """Each column's own edge position relative to the fitted line (px): Gauss-Newton on one
    offset per column with the levels and steps of the global fit."""
    m, c = p[0], p[1]
    s = math.exp(p[2])
    d0 = v - (m * u[:, None] + c)
    e = np.zeros(len(u))
    a = None
    for _ in range(steps):
        z = (d0 - e[:, None])[:, :, None] / s
        phi = ndtr(z)
        if a is None:
            a = (w * (vals - b[:, None, :] * phi)).sum(1) / np.maximum(w.sum(1), 1e-9)
        r = w * (vals - (a[:, None, :] + b[:, None, :] * phi))
        dm = -w * b[:, None, :] * np.exp(-0.5 * z * z) / (math.sqrt(2 * math.pi) * s)  # d model / d e
        num, den = (r * dm).sum((1, 2)), (dm * dm).sum((1, 2))
        e = e + np.clip(num / np.maximum(den, 1e-12), -1.0, 1.0)
    return e


def _block_slope_se(u: np.ndarray, offsets: np.ndarray, block_px: int) -> float:
    """The slope's standard error from the scatter of block-averaged column offsets: neighbouring
    columns share smoothing, compression blocks and texture, so a block is one sample."""
    nb = len(u) // block_px
    if nb < 4:
        return float("inf")
    ub = u[: nb * block_px].reshape(nb, block_px).mean(1)
    eb = np.median(offsets[: nb * block_px].reshape(nb, block_px), 1)
    A = np.column_stack([ub, np.ones(nb)])
    coef, *_ = np.linalg.lstsq(A, eb, rcond=None)
    res = eb - A @ coef
    # robust scale: a block of clutter must not decide the error bar alone
    sd = 1.4826 * float(np.median(np.abs(res - np.median(res))))
    sd = max(sd, float(np.sqrt(np.mean(res ** 2))) * 0.5)
    return sd / math.sqrt(max(float(np.sum((ub - ub.mean()) ** 2)), 1e-9)) * math.sqrt(nb / max(nb - 2, 1))


def _residuals_only(p: np.ndarray, u: np.ndarray, v: np.ndarray, vals: np.ndarray,
                    w: np.ndarray) -> np.ndarray:
    return _residuals(p, u, v, vals, w)[0]
