"""The cycle's geometry (screwdrive.behaviours.frames): view pose, tool targets, offsets."""

from __future__ import annotations

import numpy as np

from screwdrive.behaviours.frames import (
    camera_view_pose,
    flange_for,
    hole_target_from_image_mm,
    hole_target_from_plane,
    offset_along_tool,
    part_in_ws,
    pose_distance,
)
from screwdrive.perception.geometry import compose, invert, make_pose, pose_from_euler


def test_view_pose_looks_along_the_tilted_normal_at_the_standoff():
    T_WS_P = part_in_ws(2.0, -1.0, 100.0, (5.0, -3.0))
    T_WS_C = camera_view_pose(T_WS_P, 0.25)
    normal = T_WS_P[:3, 2]
    assert np.allclose(T_WS_C[:3, 2], -normal)  # optical axis into the part, along its normal
    assert np.allclose(T_WS_C[:3, 3] - T_WS_P[:3, 3], 0.25 * normal)
    assert np.allclose(T_WS_C[:3, 0], T_WS_P[:3, 0])  # image u along part x


def test_flange_for_puts_the_mounted_frame_where_asked():
    T_F_X = pose_from_euler(0.01, 0.06, 0.03, 0, 0, 90, degrees=True)
    T_B_X = pose_from_euler(-0.4, 0.1, 0.3, 180, 0, 10, degrees=True)
    assert np.allclose(compose(flange_for(T_B_X, T_F_X), T_F_X), T_B_X)


def test_plane_target_is_the_hole_with_the_tool_into_the_part():
    T_B_C = pose_from_euler(-0.4, 0.0, 0.5, 180, 0, 0, degrees=True)
    T_C_P = compose(make_pose(np.diag([1.0, -1.0, -1.0]), (0.01, 0.02, 0.25)), pose_from_euler(0, 0, 0, 1, 0, 0,
                                                                                              degrees=True))
    hole = np.array([0.02, -0.035, 0.0])
    T = hole_target_from_plane(T_B_C, T_C_P, hole)
    T_B_P = compose(T_B_C, T_C_P)
    assert np.allclose(T[:3, 3], (T_B_P @ np.append(hole, 1))[:3])
    assert np.allclose(T[:3, 2], -T_B_P[:3, 2])


def test_paper_target_uses_the_camera_axis():
    T_B_C = pose_from_euler(-0.4, 0.0, 0.5, 180, 0, 0, degrees=True)
    T = hole_target_from_image_mm(T_B_C, np.array([10.0, -5.0]), 0.25)
    assert np.allclose(invert(T_B_C) @ T[:, 3], [0.01, -0.005, 0.25, 1.0])
    assert np.allclose(T[:3, 2], T_B_C[:3, 2])


def test_offset_along_tool_and_pose_distance():
    T = pose_from_euler(0.1, 0.2, 0.3, 180, 0, 0, degrees=True)
    pre = offset_along_tool(T, 0.03)
    assert np.allclose(pre[:3, 3], T[:3, 3] - 0.03 * T[:3, 2])
    dt, dr = pose_distance(T, pre)
    assert abs(dt - 0.03) < 1e-12 and dr < 1e-12
