"""Evaluation metrics of paper Sections 5.2-5.3 and eq. 25.

API
---
``mask_iou(a, b)``, ``box_iou(a, b)``                        segmentation (Section 5)
``mean_marker_positions(frames)``                             eq. 13
``plane_normal(m_a, m_centre, m_b)``                          eq. 14 (v_c->b x v_c->a)
``normal_angles(n, x_z=0.0, y_z=0.0) -> (theta_x, theta_y)``  eqs. 15-16, degrees
``angular_errors(theta_cal, theta_ref)``                      eq. 17
``local_frame(m6, m7, m8) -> T``, ``to_local(T, p)``          eqs. 21-24
``iso9283_position(attained, reference) -> PositionStats``    eqs. 18-20
``max_allowable_misalignment(D_h, D_s, chamfer=0)``          eq. 25 (part.max_misalignment_mm)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwdrive.perception import part as _part


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"mask shapes differ: {a.shape} vs {b.shape}")
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def box_iou(a, b) -> float:
    """IoU of two (x0, y0, x1, y1) boxes."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def mean_marker_positions(frames: np.ndarray) -> np.ndarray:
    """Eq. 13: frames (N, markers, 3) or (N, 3) -> mean position per marker."""
    return np.asarray(frames, float).mean(axis=0)


def plane_normal(m_a: np.ndarray, m_centre: np.ndarray, m_b: np.ndarray) -> np.ndarray:
    """Eq. 14: n = (M_b - M_c) x (M_a - M_c), e.g. n_678 = v_7->8 x v_7->6 with (a, c, b) = (6, 7, 8)."""
    return np.cross(np.asarray(m_b, float) - m_centre, np.asarray(m_a, float) - m_centre)


def normal_angles(n: np.ndarray, x_z: float = 0.0, y_z: float = 0.0) -> tuple[float, float]:
    """Eqs. 15-16: angles (deg) between n and d_x = [1, 0, x_z], d_y = [0, 1, y_z]."""
    n = np.asarray(n, float)
    dx, dy = np.array([1.0, 0.0, x_z]), np.array([0.0, 1.0, y_z])
    nn = np.linalg.norm(n)
    tx = np.degrees(np.arccos(np.clip(n @ dx / (nn * np.linalg.norm(dx)), -1, 1)))
    ty = np.degrees(np.arccos(np.clip(n @ dy / (nn * np.linalg.norm(dy)), -1, 1)))
    return float(tx), float(ty)


def angular_errors(theta_cal: tuple[float, float], theta_ref: tuple[float, float]) -> tuple[float, float]:
    """Eq. 17: (|theta_cal,x - theta_ref,x|, |theta_cal,y - theta_ref,y|)."""
    return abs(theta_cal[0] - theta_ref[0]), abs(theta_cal[1] - theta_ref[1])


def local_frame(m6: np.ndarray, m7: np.ndarray, m8: np.ndarray) -> np.ndarray:
    """Eqs. 21-23: local -> global 4x4 with x along M7->M6, origin M7."""
    m6, m7, m8 = (np.asarray(v, float) for v in (m6, m7, m8))
    x = (m6 - m7) / np.linalg.norm(m6 - m7)
    y = np.cross(m8 - m7, x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = m7
    return T


def to_local(T: np.ndarray, p_global: np.ndarray) -> np.ndarray:
    """Eq. 24: p_local = T^-1 p_global for Nx3 (or 3) points."""
    P = np.asarray(p_global, float).reshape(-1, 3)
    out = (P - T[:3, 3]) @ T[:3, :3]
    return out if np.ndim(p_global) > 1 else out[0]


@dataclass(frozen=True)
class PositionStats:
    """ISO 9283 position accuracy and repeatability (eqs. 18-20)."""

    accuracy: float  # Delta L
    repeatability: float  # r = D_mean + 3 S_D
    barycentre: np.ndarray
    d_mean: float
    s_d: float
    n: int


def iso9283_position(attained: np.ndarray, reference: np.ndarray) -> PositionStats:
    """Eqs. 18-20 over N attained positions (Nx3) for one reference position."""
    P = np.asarray(attained, float).reshape(-1, 3)
    if len(P) < 2:
        raise ValueError("ISO 9283 repeatability needs at least two attained positions")
    bar = P.mean(0)
    acc = float(np.linalg.norm(bar - np.asarray(reference, float)))
    D = np.linalg.norm(P - bar, axis=1)
    dm = float(D.mean())
    sd = float(np.sqrt(np.sum((D - dm) ** 2) / (len(P) - 1)))
    return PositionStats(acc, dm + 3 * sd, bar, dm, sd, len(P))


def max_allowable_misalignment(hole_diameter_mm: float, screw_diameter_mm: float, chamfer_mm: float = 0.0) -> float:
    """Eq. 25, Delta_max = (D_h - D_s) / 2 (see ``screwdrive.perception.part.max_misalignment_mm``)."""
    return _part.max_misalignment_mm(hole_diameter_mm, screw_diameter_mm, chamfer_mm)


def clopper_pearson(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper-Pearson) confidence interval of a success rate: 400/400 is not "100 %"
    but "at least 99.1 % at 95 %" (the interval never claims more than the trials show)."""
    from scipy.stats import beta

    if n <= 0 or not 0 <= successes <= n:
        raise ValueError("clopper_pearson needs 0 <= successes <= n and n > 0")
    a = (1.0 - confidence) / 2.0
    lo = 0.0 if successes == 0 else float(beta.ppf(a, successes, n - successes + 1))
    hi = 1.0 if successes == n else float(beta.ppf(1.0 - a, successes + 1, n - successes))
    return lo, hi
