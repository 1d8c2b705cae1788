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


# --- the joint camera + tool-tip fit (points viewed, then touched at another orientation) ---------

#: Above this condition number of the (scaled) Jacobian the touch poses do not separate the camera
#: from the tool tip: add orientations (turns about the tool axis, tilts) rather than points.
CONDITION_WARN = 100.0


@dataclass(frozen=True)
class TouchPlanPose:
    """One point of the procedure: how the camera views it and how the tool touches it."""

    view_turn_deg: float  # camera turned about its own axis from the cell's view orientation
    view_tilt_deg: tuple[float, float]  # camera axis tilted about its x, y
    view_offset_mm: tuple[float, float]  # the point's place in the image, from the optical axis
    view_depth_mm: float  # closer (-) or farther (+) than the stand-off
    touch_turn_deg: float  # tool turned about its own axis from the view orientation of the flange
    touch_tilt_deg: tuple[float, float]  # tool axis tilted about its x, y


def touch_plan(n: int = 25, turn_deg: float = 30.0, tilt_deg: float = 15.0,
               view_tilt_deg: float = 15.0) -> list[TouchPlanPose]:
    """A deterministic, orientation-diverse plan: touch turns spread over +-``turn_deg`` about the
    tool axis and tilts over +-``tilt_deg`` (what makes the tip's offset from the flange visible;
    touching at the viewing orientation confounds it with the camera's translation); views turned,
    tilted by up to ``view_tilt_deg``, nearer and farther, with the points spread over the image
    (what separates the camera's rotation from its translation)."""
    if n < 4:
        raise ValueError("the joint fit needs at least four points (nine unknowns, three equations each)")
    out = []
    for i in range(n):
        a = 2.0 * np.pi * i / n
        g = (i * 0.618034) % 1.0  # golden-ratio sequence: no two touches alike
        out.append(TouchPlanPose(
            view_turn_deg=float(turn_deg * np.sin(3 * a)),
            view_tilt_deg=(float(view_tilt_deg * np.cos(2 * a)), float(view_tilt_deg * np.sin(2 * a))),
            view_offset_mm=(float(20.0 * np.cos(a)), float(20.0 * np.sin(a))),
            view_depth_mm=float(30.0 * np.cos(5 * a + 0.2)),
            touch_turn_deg=float(turn_deg * (2.0 * g - 1.0)),
            touch_tilt_deg=(float(tilt_deg * np.cos(a + 0.5)), float(tilt_deg * np.sin(2 * a + 0.3)))))
    return out


@dataclass(frozen=True)
class JointCalibration:
    """F_H_C and the tool tip's translation in the flange fitted together, with diagnostics."""

    F_H_C: np.ndarray
    t_F_TCP: np.ndarray  # metres, in the flange frame
    residuals_m: np.ndarray  # (N, 3): camera-seen point minus touched tip, in the arm base frame
    rms_m: float  # over the points the final fit kept
    singular_values: np.ndarray  # of the Jacobian, rotations scaled by ``lever_m`` (all in metres)
    condition: float
    sigma_t_TCP_m: np.ndarray  # 1-sigma of t_F_TCP from the residuals' scatter
    sigma_t_C_m: np.ndarray  # 1-sigma of F_H_C's translation
    success: bool

    @property
    def well_conditioned(self) -> bool:
        return bool(np.isfinite(self.condition) and self.condition <= CONDITION_WARN)


def calibrate_camera_tcp_joint(p_cam: np.ndarray, T_B_F_view: np.ndarray, T_B_F_touch: np.ndarray,
                               F_H_C0: np.ndarray, t_F_TCP0: np.ndarray,
                               lever_m: float = 0.25, outlier_m: float | None = None) -> JointCalibration:
    """argmin sum || B_H_F,view F_H_C p_c - B_H_F,touch t_TCP ||^2 over F_H_C and t_TCP.

    Each point is seen by the camera at a view pose and touched by the tool tip at a touch pose
    (the flange poses as the controller reports them). When every touch keeps the view
    orientation the tip offset and the camera translation enter only as their difference (eq. 12's
    gauge); touches at other orientations separate them. The Jacobian's singular values (rotation
    columns times ``lever_m``, so every column is metres) say whether they did.

    With ``outlier_m``, a robust fit (soft-L1 loss at a quarter of it) finds the points whose
    residual exceeds it, and the final fit leaves them out: one mis-touched point then shows as
    one large residual instead of being smeared over its neighbours. Residuals are of every point
    against the final fit."""
    pc = np.asarray(p_cam, float).reshape(-1, 3)
    Tv = np.asarray(T_B_F_view, float).reshape(-1, 4, 4)
    Tt = np.asarray(T_B_F_touch, float).reshape(-1, 4, 4)
    if not (len(pc) == len(Tv) == len(Tt)) or len(pc) < 4:
        raise ValueError("the joint fit needs at least four points, each with a view and a touch pose")
    x0 = np.concatenate([_params(F_H_C0), np.asarray(t_F_TCP0, float)])

    def fun(x):
        F_H_C = _pose(x[:6])
        seen = np.einsum("nij,nj->ni", Tv[:, :3, :3], pc @ F_H_C[:3, :3].T + F_H_C[:3, 3]) + Tv[:, :3, 3]
        touched = np.einsum("nij,j->ni", Tt[:, :3, :3], x[6:9]) + Tt[:, :3, 3]
        return (seen - touched).ravel()

    keep = np.ones(len(pc), bool)
    if outlier_m is not None:
        rob = least_squares(fun, x0, method="trf", loss="soft_l1", f_scale=outlier_m / 4, xtol=1e-15, ftol=1e-15,
                            gtol=1e-15)
        keep = np.linalg.norm(fun(rob.x).reshape(-1, 3), axis=1) <= outlier_m
        if keep.sum() >= 4:
            x0 = rob.x
        else:
            keep[:] = True

    def fun_kept(x):
        return fun(x).reshape(-1, 3)[keep].ravel()

    sol = least_squares(fun_kept, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    res = fun(sol.x).reshape(-1, 3)
    jac = np.asarray(sol.jac, float)
    J = jac.copy()
    J[:, :3] /= lever_m
    sv = np.linalg.svd(J, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 1e-12 * sv[0] else float("inf")
    dof = max(3 * int(keep.sum()) - 9, 1)
    s2 = float(np.sum(res[keep] ** 2)) / dof
    try:
        cov = s2 * np.linalg.inv(jac.T @ jac)
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        sd = np.full(9, np.inf)
    return JointCalibration(_pose(sol.x[:6]), sol.x[6:9].copy(), res,
                            float(np.sqrt(np.mean(np.sum(res[keep] ** 2, axis=1)))),
                            sv, cond, sd[6:9], sd[3:6], bool(sol.success))


# --- the local accuracy map (touches at the screwing orientation over the part's extent) ---------

#: Touch points closer together than this along a direction leave the map's gradient along it
#: unfitted (the correction is then constant that way): 10 mm of spread against ~0.05 mm touch
#: scatter would put a gradient of ~0.005 mm/mm on noise.
MIN_SPREAD_M = 0.01
#: Points beyond the fitted parameters the fit needs to check its residuals.
SPARE_POINTS = 2


@dataclass(frozen=True)
class LocalAccuracyMap:
    """The tip's displacement e(p) = offset + gradient (p - origin) the arm makes when commanded to
    put it at p (arm base frame, metres), fitted from touches; and how well the touches fixed it."""

    origin_m: np.ndarray  # (3,) the touches' centroid
    offset_m: np.ndarray  # (3,) e at the origin
    gradient: np.ndarray  # (3, 3) d e / d p (m per m); zero along a direction the touches did not span
    lo_m: np.ndarray  # (3,) the touched box (base axes): the map is trusted near it only
    hi_m: np.ndarray
    directions: int  # how many directions the touches spanned (2: a plane, 3: a volume)
    residuals_m: np.ndarray  # (N, 3) measured minus fitted e per touch
    rms_m: float
    sigma_m: float  # 1-sigma of the fitted e at the worst-determined touch (noise x leverage)
    condition: float  # of the scaled design matrix

    def error_m(self, p_m: np.ndarray) -> np.ndarray:
        return self.offset_m + self.gradient @ (np.asarray(p_m, float) - self.origin_m)


def fit_local_accuracy(points_m: np.ndarray, errors_m: np.ndarray,
                       min_spread_m: float = MIN_SPREAD_M) -> LocalAccuracyMap:
    """Least squares of e = offset + G (p - origin) over the touched points (``numpy.linalg.lstsq``).

    ``errors_m`` is, per touch, where the camera saw the point minus where the controller's pose
    puts the tip (the same point, touched): the arm's error there, after the calibrations. The
    gradient is fitted only along the directions the points span by ``min_spread_m`` (1-sigma);
    fewer than two such directions, or too few points to check the residuals, is refused
    (ValueError): the map would extrapolate a guess over the part."""
    P = np.asarray(points_m, float).reshape(-1, 3)
    E = np.asarray(errors_m, float).reshape(-1, 3)
    if len(P) != len(E):
        raise ValueError("the accuracy map needs one error per touched point")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(E))):
        raise ValueError("the accuracy map's touches hold a non-finite number")
    if len(P) < 3 + SPARE_POINTS:
        raise ValueError(f"the accuracy map needs at least {3 + SPARE_POINTS} touches (a plane's offset and "
                         f"gradient, and {SPARE_POINTS} to check them); got {len(P)}")
    origin = P.mean(axis=0)
    Q = P - origin
    _, s, Vt = np.linalg.svd(Q, full_matrices=False)
    spread = s / np.sqrt(len(P))
    k = int(np.sum(spread >= min_spread_m))
    if k < 2:
        raise ValueError(f"the touches span {k} direction(s) by {min_spread_m * 1000:g} mm (1-sigma spreads "
                         + ", ".join(f"{v * 1000:.1f}" for v in spread) + " mm): spread them over the part's "
                         "extent in two directions, not along a line")
    if len(P) < 1 + k + SPARE_POINTS:
        raise ValueError(f"the accuracy map over {k} directions needs at least {1 + k + SPARE_POINTS} touches; "
                         f"got {len(P)}")
    W = Vt[:k].T / spread[:k]  # (3, k): position to unit-spread coordinates
    X = np.c_[np.ones(len(P)), Q @ W]
    C, *_ = np.linalg.lstsq(X, E, rcond=None)
    sv = np.linalg.svd(X, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    res = E - X @ C
    dof = len(P) - (1 + k)
    sigma = float(np.sqrt(np.sum(res ** 2) / (3 * dof)))
    lev = np.einsum("ij,jk,ik->i", X, np.linalg.pinv(X.T @ X), X)
    return LocalAccuracyMap(origin, C[0].copy(), C[1:].T @ W.T, P.min(axis=0), P.max(axis=0), k, res,
                            float(np.sqrt(np.mean(np.sum(res ** 2, axis=1)))),
                            sigma * float(np.sqrt(lev.max())), cond)
