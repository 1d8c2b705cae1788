"""Pose of the screwing plane from matched CAD holes and the camera intrinsics.

API
---
``estimate_plane_pose(object_points_m, image_points_px, intrinsics, T_C_P_guess=None) -> PlanePose | None``
``homography_from_points(plane_mm, image_px) -> 3x3 | None``

The holes are coplanar, so ``cv2.solvePnPGeneric`` with IPPE gives both planar solutions (SQPnP
for three points); the one in front of the camera with the lower reprojection error (or, on a
near tie, closer to the guess) is refined with Levenberg-Marquardt (``cv2.solvePnPRefineLM``).
The result is T_C_P (part frame -> camera frame, metres): tilt and height are measured, not
assumed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from screwdrive.perception.geometry import CameraIntrinsics, make_pose, rotation_angle


@dataclass(frozen=True)
class PlanePose:
    """T_C_P and how well it explains the matched holes."""

    T_C_P: np.ndarray
    rms_px: float
    n_points: int

    def project(self, points_m: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
        """Part-frame points (metres) -> image pixels."""
        P = np.asarray(points_m, float).reshape(-1, 3) @ self.T_C_P[:3, :3].T + self.T_C_P[:3, 3]
        return intrinsics.project(P)

    @property
    def tilt_deg(self) -> float:
        """Angle between the part's z axis and the camera's -z axis."""
        z = self.T_C_P[:3, 2]
        return float(np.degrees(np.arccos(np.clip(-z[2], -1.0, 1.0))))


def _to_pose(rvec, tvec) -> np.ndarray:
    R, _ = cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))
    return make_pose(R, np.asarray(tvec, float).ravel())


def _rms(obj, img, rvec, tvec, intr: CameraIntrinsics) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, intr.K, intr.dist_array)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def estimate_plane_pose(object_points_m: np.ndarray, image_points_px: np.ndarray,
                        intrinsics: CameraIntrinsics, T_C_P_guess: np.ndarray | None = None) -> PlanePose | None:
    """T_C_P from >= 3 coplanar part-frame points and their pixels; None if no valid solution."""
    obj = np.ascontiguousarray(np.asarray(object_points_m, float).reshape(-1, 3))
    img = np.ascontiguousarray(np.asarray(image_points_px, float).reshape(-1, 2))
    n = len(obj)
    if n < 3:
        return None
    K, dist = intrinsics.K, intrinsics.dist_array
    # IPPE is the planar solver, but it returns nothing for some near-degenerate layouts (four
    # collinear holes and one more: what is left of a rectangle pattern once three holes hold
    # screws). SQPnP, then an iterative solve from the prior, take over there.
    flags = [cv2.SOLVEPNP_IPPE, cv2.SOLVEPNP_SQPNP] if n >= 4 else [cv2.SOLVEPNP_SQPNP]
    rvecs: Sequence[np.ndarray] = ()
    tvecs: Sequence[np.ndarray] = ()
    errs: np.ndarray | None = None
    for flag in flags:
        try:
            _, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, dist, flags=flag)
        except cv2.error:
            continue
        if len(rvecs):
            break
    if not len(rvecs) and T_C_P_guess is not None and n >= 4:
        rv0, _ = cv2.Rodrigues(np.ascontiguousarray(T_C_P_guess[:3, :3]))
        tv0 = np.ascontiguousarray(T_C_P_guess[:3, 3].reshape(3, 1))
        try:
            ok, rv, tv = cv2.solvePnP(obj, img, K, dist, rv0, tv0, useExtrinsicGuess=True,
                                      flags=cv2.SOLVEPNP_ITERATIVE)
        except cv2.error:
            ok = False
        if ok:
            rvecs, tvecs, errs = (rv,), (tv,), None
    sols: list[tuple[float, np.ndarray, np.ndarray]] = []
    for rv, tv, e in zip(rvecs, tvecs, np.ravel(errs) if errs is not None else [0] * len(rvecs),
                         strict=False):
        if float(tv.ravel()[2]) <= 0:
            continue
        sols.append((float(e), rv, tv))
    if not sols:
        return None
    sols.sort(key=lambda s: s[0])
    if T_C_P_guess is not None and len(sols) > 1 and sols[1][0] < 1.5 * sols[0][0] + 0.1:
        sols.sort(key=lambda s: rotation_angle(np.linalg.inv(T_C_P_guess) @ _to_pose(s[1], s[2])))
    _, rv, tv = sols[0]
    if n >= 4:
        rv, tv = cv2.solvePnPRefineLM(obj, img, K, dist, rv.copy(), tv.copy())
    return PlanePose(_to_pose(rv, tv), _rms(obj, img, rv, tv, intrinsics), n)


def homography_from_points(plane_mm: np.ndarray, image_px: np.ndarray) -> np.ndarray | None:
    """Least-squares plane -> image homography from >= 4 matched points (``cv2.findHomography``)."""
    src = np.asarray(plane_mm, float).reshape(-1, 2)
    dst = np.asarray(image_px, float).reshape(-1, 2)
    if len(src) < 4:
        return None
    H, _ = cv2.findHomography(src, dst, 0)
    return H
