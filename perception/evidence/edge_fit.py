"""The near top edge refined by fitting a blurred step to every pixel of a strip around it.

API
---
``fit_step_edge(image, line, u_range, half_width_px=5, intrinsics=None) -> StepEdgeFit | None``;
``edge_extent(image, fit, u_range, limits, intrinsics=None) -> (u0, u1)``: how far a fitted edge
runs beyond the columns it was fitted on.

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

Something straight just above the edge (a stripe on the wall running along the part, the top face
when the camera sees it from above) puts a second step into the strip, and one step fitted across
both is pulled towards it. So a second step ``g(u)`` px above the line (``g`` linear along the
edge, its levels per column and channel again) is also fitted, and kept when it explains the strip
better than its extra levels could by chance (the Bayesian information criterion, with a margin).
It may move the line; it never narrows the slope's error bar below the single step's: explaining
clutter above a faint edge as a second step would otherwise make a wrong line look sure.

With a lens model, the strip is first resampled to the ideal pinhole (``cv2.remap``), where the edge
is straight; ``line`` and the result are in undistorted pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import OptimizeResult, least_squares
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
    second_step: bool = False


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


def _levels(phis: list[np.ndarray], vals: np.ndarray, w: np.ndarray,
            ridge: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Per column and channel, the weighted least-squares level and steps of ``vals`` on the
    step shapes ``phis`` (each (n, k)): the residuals (n, k, ch) and the steps (n, ch, len(phis)).
    A little ridge keeps a step that the strip cannot tell from the level (a second edge outside
    it) from blowing up."""
    wk = w[:, :, 0]  # the same pixels are left out in every channel
    X = [np.ones_like(phis[0])] + list(phis)
    wX = [wk * x for x in X]
    p = len(X)
    XtX = np.empty((vals.shape[0], p, p))
    for i in range(p):
        for j in range(i, p):
            XtX[:, i, j] = XtX[:, j, i] = (wX[i] * X[j]).sum(1)
    XtX += ridge * np.eye(p)
    Xty = np.stack([np.einsum("nk,nkc->nc", x, vals) for x in wX], -1)  # (n, ch, p)
    coef = np.linalg.solve(XtX[:, None], Xty[..., None])[..., 0]  # (n, ch, p)
    pred = np.einsum("pnk,ncp->nkc", np.stack(X), coef)
    return w * (vals - pred), coef[..., 1:]


def _two_shapes(p: np.ndarray, u: np.ndarray, v: np.ndarray) -> list[np.ndarray]:
    """The two step shapes at parameters (m, c, log s, g_left, g_right): the edge ``v = m u + c``
    and a second one ``g`` px above it, ``g`` going linearly from the strip's left end (``u`` is
    centred on the strip) to its right."""
    s = math.exp(p[2])
    d = v - (p[0] * u[:, None] + p[1])
    half = max(0.5 * float(u[-1] - u[0]), 1e-9)
    g = p[3] + (p[4] - p[3]) * (u + half) / (2 * half)
    return [ndtr(d / s), ndtr((d + g[:, None]) / s)]


def _two_residuals(p: np.ndarray, u: np.ndarray, v: np.ndarray, vals: np.ndarray, w: np.ndarray) -> np.ndarray:
    return _levels(_two_shapes(p, u, v), vals, w)[0].ravel()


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
                  support_k: float = 4.0, clip_dn: float = 250.0,
                  two_steps: bool = True) -> StepEdgeFit | None:
    """Refine ``line`` (undistorted px) over columns ``u_range`` of ``image`` (BGR or grey); None
    when the strip leaves the image or the fit does not converge to a step. ``two_steps``: also try
    a second step above the edge (see the module docstring)."""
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
    w = _unclipped(vals, clip_dn)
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
    one = _line_evidence(sol.x, sol.fun, np.asarray(sol.jac, float), us, v, vals, w, block_px, support_px, support_k)
    if one is None:
        return None
    ev, x, second = one, sol.x, False
    two = _second_step(sol.x, us, v, vals, w, noise, half_width_px) if two_steps else None
    if two is not None:
        # the fitted second edge is taken out of the strip, so that the column offsets and the
        # support are of the lower edge alone
        shapes = _two_shapes(two.x, us, v)
        _, steps = _levels(shapes, vals, w)
        near_only = vals - steps[:, None, :, 1] * shapes[1][:, :, None]
        ev2 = _line_evidence(two.x[:3], two.fun, np.asarray(two.jac, float), us, v, near_only, w, block_px,
                             support_px, support_k)
        if ev2 is not None:
            # a second step may take a bias out of the line, never the doubt: explaining clutter
            # above a faint edge as a second step would otherwise make a wrong line look sure
            ev, x, second = (max(ev2[0], one[0]), *ev2[1:]), two.x[:3], True
    slope_se, noise_dn, step_dn, support, rms = ev
    m, c_mid = float(x[0]), float(x[1])
    return StepEdgeFit(m, c_mid - m * uc, float(np.exp(x[2])), math.degrees(slope_se / (1 + m * m)),
                       noise_dn, step_dn, len(u), support, rms, second)


def _line_evidence(x: np.ndarray, fun: np.ndarray, jac: np.ndarray, us: np.ndarray, v: np.ndarray,
                   vals: np.ndarray, w: np.ndarray, block_px: int, support_px: float,
                   support_k: float) -> tuple[float, float, float, float, float] | None:
    """What a fitted single step (m, c, log s) says of its line: the slope's standard error (the
    larger of the Jacobian's and the block offsets'), the residual noise (DN), the median step
    (DN), the fraction of columns whose own step lies on the line and their RMS offset (px)."""
    r, b = _residuals(x, us, v, vals, w)
    sigma2 = float(np.sum(fun ** 2)) / max(fun.size - 3, 1)
    try:
        J = np.asarray(jac, float)
        cov = np.linalg.inv(J.T @ J)[:3, :3] * sigma2
    except np.linalg.LinAlgError:
        return None
    offsets = _column_offsets(x, us, v, vals, b, w)
    slope_se = max(math.sqrt(max(float(cov[0, 0]), 0.0)), _block_slope_se(us, offsets, block_px))
    bn = np.sqrt((b * b).sum(1))
    noise_dn = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    on = _supports(offsets, bn, noise_dn, vals.shape, support_px, support_k)
    rms = float(np.sqrt(np.mean(offsets[on] ** 2))) if on.any() else float("inf")
    return slope_se, noise_dn, float(np.median(bn)), float(on.mean()), rms


def _second_step(x1: np.ndarray, u: np.ndarray, v: np.ndarray, vals: np.ndarray, w: np.ndarray,
                 noise: float, half_width_px: int, gaps_px: tuple[float, ...] = (1.5, 3.0, 5.0, 7.5),
                 bic_margin: float = 1.5) -> OptimizeResult | None:
    """The two-step fit (an edge and a second one above it) when it explains the strip better than
    one step by more than its extra levels can (Bayesian information criterion); else None."""
    r1 = _residuals_only(x1, u, v, vals, w)
    best, start = float("inf"), None
    for gl in gaps_px:
        for gr in gaps_px:
            p = np.array([*x1, gl, gr])
            cost = float(np.sum(_two_residuals(p, u, v, vals, w) ** 2))
            if cost < best:
                best, start = cost, p
    n = int(np.count_nonzero(w)) * vals.shape[2]
    extra = len(u) * vals.shape[2] + 2  # a step per column and channel, and the second line
    need = bic_margin * extra * math.log(max(n, 2))
    rss1 = float(np.sum(r1 ** 2))
    if start is None or (rss1 - best) / max(best / max(n, 1), 1e-9) < 0.7 * need:
        return None  # not even the best start comes near: one step it is (most images)
    lo = [x1[0] - 0.05, x1[1] - half_width_px + 1, math.log(0.3), 0.0, 0.0]
    gap_max = 2.0 * half_width_px
    hi = [x1[0] + 0.05, x1[1] + half_width_px - 1, math.log(half_width_px / 1.5), gap_max, gap_max]
    start = np.clip(start, np.array(lo) + 1e-9, np.array(hi) - 1e-9)
    try:
        sol = least_squares(_two_residuals, start, args=(u, v, vals, w), loss="soft_l1",
                            f_scale=2.0 * noise, bounds=(lo, hi), x_scale=[1e-3, 0.1, 0.1, 0.3, 0.3],
                            max_nfev=80)
    except (ValueError, np.linalg.LinAlgError):
        return None
    if sol.status <= 0:
        return None
    rss2 = float(np.sum(_two_residuals(sol.x, u, v, vals, w) ** 2))
    return sol if (rss1 - rss2) / max(rss2 / max(n, 1), 1e-9) > need else None


def edge_extent(image: np.ndarray, fit: StepEdgeFit, u_range: tuple[float, float], limits: tuple[float, float],
                intrinsics: CameraIntrinsics | None = None, half_width_px: int = 5, support_px: float = 1.0,
                support_k: float = 4.0, gap_px: int = 3, min_cos: float = 0.8,
                clip_dn: float = 250.0) -> tuple[float, float]:
    """How far the fitted edge runs beyond ``u_range`` within ``limits`` (columns): walking out
    from each end, the columns whose own step lies on the line, is clear of the noise and has the
    colour of the fitted edge's step, until ``gap_px`` columns in a row do not."""
    lo_u, hi_u = int(math.ceil(limits[0])), int(math.floor(limits[1]))
    strip = _strip(image, (fit.m, fit.c), lo_u, hi_u, half_width_px, intrinsics)
    if strip is None:
        return u_range
    u, v, vals = strip
    w = _unclipped(vals, clip_dn)
    p = np.array([fit.m, fit.c, math.log(max(fit.blur_px, 0.3))])
    _, b = _residuals(p, u, v, vals, w)
    offsets = _column_offsets(p, u, v, vals, b, w)
    inside = (u >= u_range[0]) & (u <= u_range[1])
    ref = np.median(b[inside], axis=0)
    bn = np.sqrt((b * b).sum(1))
    cos = (b @ ref) / np.maximum(bn * float(np.linalg.norm(ref)), 1e-9)
    on = _supports(offsets, bn, fit.noise_dn, vals.shape, support_px, support_k) & (cos > min_cos)

    def walk(start: int, step: int) -> int:
        k, last, miss = start, start, 0
        while 0 <= k + step < len(u) and miss < gap_px:
            k += step
            if on[k]:
                last, miss = k, 0
            else:
                miss += 1
        return last

    idx = np.nonzero(inside)[0]
    if len(idx) == 0:
        return u_range
    return float(u[walk(int(idx[0]), -1)]), float(u[walk(int(idx[-1]), 1)])


def _unclipped(vals: np.ndarray, clip_dn: float) -> np.ndarray:
    """Weights (n, k, 1): 1 where no channel of the pixel is clipped. A clipped pixel's level is
    not the scene's, so it is left out in every channel."""
    return np.asarray((vals < clip_dn).all(2, keepdims=True), dtype=np.float64)


def _supports(offsets: np.ndarray, step_norm: np.ndarray, noise_dn: float, shape: tuple[int, ...],
              support_px: float, support_k: float) -> np.ndarray:
    """Which columns support the line: their own step clearly above the noise of a step estimated
    from the strip's rows (``shape`` (n, k, ch)), and within ``support_px`` of the line."""
    b_sigma = noise_dn * math.sqrt(2.0 * shape[2] / shape[1])
    return (np.abs(offsets) < support_px) & (step_norm > support_k * b_sigma)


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
