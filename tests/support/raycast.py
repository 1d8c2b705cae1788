"""An independent ray caster for the station view's truth: which surface each pixel sees."""

from __future__ import annotations

import numpy as np

from screwdrive.perception.geometry import CameraIntrinsics


def slab(T_C_X: np.ndarray, lo, hi, rays: np.ndarray) -> np.ndarray:
    """Depth along each camera ray (Nx3, z = 1) of its entry into the box [lo, hi] of frame X; inf if missed."""
    R, t = T_C_X[:3, :3], T_C_X[:3, 3]
    o = -R.T @ t
    d = rays @ R  # R^T d for each ray
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (np.asarray(lo)[None, :] - o[None, :]) / d
        t2 = (np.asarray(hi)[None, :] - o[None, :]) / d
    enter = np.nanmax(np.minimum(t1, t2), axis=1)
    leave = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((enter <= leave) & (leave > 0), enter, np.inf)


def part_seen(K: CameraIntrinsics, T_C_P, T_C_G, p, uv: np.ndarray) -> np.ndarray:
    """Whether the part (not the jaws, not the background) is the first surface hit at each pixel
    (distorted pixels when ``K`` has distortion), with the renderer's default jaw block."""
    pts = np.asarray(p.top_face.outline_mm, float) / 1000.0
    lo = [pts[:, 0].min(), pts[:, 1].min(), -p.body.height_mm / 1000.0]
    hi = [pts[:, 0].max(), pts[:, 1].max(), 0.0]
    g = [hi[0] - lo[0] + 0.016, hi[1] - lo[1] + 0.016, 0.050]
    rays = K.ray(K.undistort(uv)) if any(K.dist) else K.ray(uv)
    tp = slab(T_C_P, lo, hi, rays)
    tg = slab(T_C_G, [-g[0] / 2, -g[1] / 2, -g[2]], [g[0] / 2, g[1] / 2, 0.0], rays)
    return np.isfinite(tp) & (tp < tg)


def clear_samples(K: CameraIntrinsics, T_C_P, T_C_G, p, box, n: int,
                  seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` random pixels around a station truth ``box`` (x0, y0, x1, y1), whether the ray caster
    sees the part at each, and which are clear: all four corners agree, away from any boundary,
    where the truth is not a matter of anti-aliasing."""
    x0, y0, x1, y1 = box
    rng = np.random.default_rng(seed)
    uv = np.column_stack([rng.integers(x0 - 20, x1 + 20, n), rng.integers(y0 - 20, y1 + 40, n)]).astype(float)
    seen = part_seen(K, T_C_P, T_C_G, p, uv)
    corners = [part_seen(K, T_C_P, T_C_G, p, uv + o) for o in ((-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5))]
    return uv, seen, np.all([c == seen for c in corners], axis=0)
