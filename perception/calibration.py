"""Calibration procedures of paper Section 4.3.

API
---
``angular_offset(alpha_ws_deg, alpha_cam_deg) -> float``  (eq. 10)
``calibrate_camera_tcp(p_cam, p_tcp, F_H_C0, F_H_TCP0, prior_weight=1e-6) -> CameraTcpCalibration``
(eqs. 11-12, Levenberg-Marquardt via ``scipy.optimize.least_squares(method="lm")``; each SE(3)
as a rotation vector (``scipy.spatial.transform.Rotation``) and a translation).

Eq. 12 depends on the two static transforms only through TCP_H_C = F_H_TCP^-1 F_H_C: the data
fix that product, not each factor. A weak prior (``prior_weight``, residual in metres and
radians) pulls both towards their CAD estimates so the problem is well posed; the product, and
hence C_H_TCP (eq. 11), is what the points determine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from screwdrive.perception.geometry import invert, make_pose, transform_points


def angular_offset(alpha_ws_deg, alpha_cam_deg) -> float:
    """Eq. 10: delta_j = mean(alpha_WS,i - alpha_C,j,i)."""
    a, b = np.asarray(alpha_ws_deg, float), np.asarray(alpha_cam_deg, float)
    if a.shape != b.shape or a.size == 0:
        raise ValueError("angular_offset needs two equally long, non-empty angle lists")
    return float(np.mean(a - b))


@dataclass(frozen=True)
class CameraTcpCalibration:
    F_H_C: np.ndarray
    F_H_TCP: np.ndarray
    C_H_TCP: np.ndarray  # eq. 11
    rms_m: float  # residual of eq. 12 per point
    success: bool


def _pose(x: np.ndarray) -> np.ndarray:
    return make_pose(Rotation.from_rotvec(x[:3]), x[3:6])


def _params(T: np.ndarray) -> np.ndarray:
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]])


def calibrate_camera_tcp(p_cam: np.ndarray, p_tcp: np.ndarray, F_H_C0: np.ndarray, F_H_TCP0: np.ndarray,
                         prior_weight: float = 1e-6) -> CameraTcpCalibration:
    """Eq. 12: argmin sum || F_H_TCP^-1 F_H_C p_c - p_TCP ||^2 over both static transforms."""
    pc, pt = np.asarray(p_cam, float).reshape(-1, 3), np.asarray(p_tcp, float).reshape(-1, 3)
    if len(pc) != len(pt) or len(pc) < 3:
        raise ValueError("calibration needs at least three point pairs")
    x0 = np.concatenate([_params(F_H_C0), _params(F_H_TCP0)])

    def fun(x):
        T = invert(_pose(x[6:])) @ _pose(x[:6])
        r = (transform_points(T, pc) - pt).ravel()
        return np.concatenate([r, prior_weight * (x - x0)])

    sol = least_squares(fun, x0, method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    F_H_C, F_H_TCP = _pose(sol.x[:6]), _pose(sol.x[6:])
    res = fun(sol.x)[: 3 * len(pc)].reshape(-1, 3)
    return CameraTcpCalibration(F_H_C, F_H_TCP, invert(F_H_C) @ F_H_TCP,
                                float(np.sqrt(np.mean(np.sum(res ** 2, axis=1)))), bool(sol.success))
