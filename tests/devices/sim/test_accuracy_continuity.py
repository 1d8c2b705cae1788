"""The arm's accuracy field is continuous over the poses the arm works in: a tool-down flange sits
at a half turn, where a rotation vector jumps from +pi to -pi."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from screwdrive.devices.cell import load_cell
from screwdrive.devices.clock import VirtualClock
from screwdrive.perception.geometry import make_pose


def test_tool_down_poses_either_side_of_the_half_turn_get_nearly_the_same_error():
    cell = load_cell(None, VirtualClock(), seed=0)
    field = cell.arm._field
    assert field is not None
    home = cell.arm._pose
    p = home[:3, 3] + np.array([0.02, -0.03, -0.05])
    worst = 0.0
    for axis in ([1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]):
        for tilt_deg in (0.3, 1.0, 3.0):
            a = make_pose(Rotation.from_rotvec(np.radians(tilt_deg) * np.array(axis) / np.linalg.norm(axis))
                          * Rotation.from_matrix(home[:3, :3]), p)
            b = make_pose(Rotation.from_rotvec(-np.radians(tilt_deg) * np.array(axis) / np.linalg.norm(axis))
                          * Rotation.from_matrix(home[:3, :3]), p)
            # 2 x tilt_deg apart: a smooth field (correlation ~1 rad) barely changes
            worst = max(worst, float(np.linalg.norm(field.offset(a)[:3] - field.offset(b)[:3])))
    assert worst < 0.03e-3, f"{worst * 1000:.3f} mm between poses a few degrees apart"
