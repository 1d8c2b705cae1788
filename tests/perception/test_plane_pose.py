"""Plane pose from the registered CAD holes (PnP with the camera intrinsics)."""

from __future__ import annotations

import cv2
import numpy as np

from screwdrive.perception.geometry import CameraIntrinsics
from screwdrive.perception.part import load_part
from screwdrive.perception.plane_pose import estimate_plane_pose
from screwdrive.trees import trees_root


def test_pose_from_four_collinear_holes_and_one_more():
    """Regression (found by the crash torture): with holes 1-3 of Assembly Object 1 holding screws,
    the visible holes are four on one line plus one; OpenCV's IPPE returns no solution there."""
    part = load_part(trees_root() / "parts/assembly_object_1.yaml")
    K = CameraIntrinsics(3478.26, 3478.26, 1223.5, 1023.5, 2448, 2048)
    obj = part.holes_m()[[3, 4, 5, 6, 7]]
    img = np.array([[2141.8, 1486.2], [2128.5, 513.8], [1572.8, 521.4], [1017.0, 529.1], [461.0, 536.7]])
    assert not cv2.solvePnPGeneric(obj, img, K.K, K.dist_array, flags=cv2.SOLVEPNP_IPPE)[1]  # the failure
    pose = estimate_plane_pose(obj, img, K)
    assert pose is not None and pose.rms_px < 0.5 and 0.2 < pose.T_C_P[2, 3] < 0.3
