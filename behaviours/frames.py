"""Geometry of the cycle (paper Fig. 5): where to put the arm camera, where each hole is.

Frames: B arm base, F flange, C arm camera, TCP screwdriver tip, WS workstation, P part.
The tool's z axis points out of the tool; a hole is driven with TCP z along the part's -z.
Pure functions on 4x4 poses (metres), so they are tested without devices.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from screwdrive.perception.geometry import compose, invert, make_pose
from screwdrive.perception.metrics import normal_angles

#: Rotation of a frame looking down at the part (camera or tool): x along part x, z along part -z.
LOOK_DOWN = np.diag([1.0, -1.0, -1.0])


def part_in_ws(roll_deg: float, pitch_deg: float, height_mm: float, xy_mm=(0.0, 0.0),
               yaw_deg: float = 0.0) -> np.ndarray:
    """T_WS_P from the station estimate: the part's origin at (x, y, height), tilted by roll/pitch."""
    R = Rotation.from_euler("xyz", [roll_deg, pitch_deg, yaw_deg], degrees=True)
    return make_pose(R, np.array([xy_mm[0], xy_mm[1], height_mm]) / 1000.0)


def camera_view_pose(T_WS_P: np.ndarray, standoff_m: float, surface_z_m: float = 0.0) -> np.ndarray:
    """T_WS_C: camera axis normal to the part's plane, ``standoff_m`` above the screwing surface."""
    T_P_C = make_pose(LOOK_DOWN, (0.0, 0.0, surface_z_m + standoff_m))
    return compose(T_WS_P, T_P_C)


def flange_for(T_B_X: np.ndarray, T_F_X: np.ndarray) -> np.ndarray:
    """The flange pose that puts a rigidly mounted frame X (camera, TCP) at T_B_X."""
    return compose(T_B_X, invert(T_F_X))


def hole_target_from_plane(T_B_C: np.ndarray, T_C_P: np.ndarray, hole_m: np.ndarray) -> np.ndarray:
    """T_B_TCP for a hole at part-frame point ``hole_m``, from the plane pose (default method)."""
    return compose(T_B_C, T_C_P, make_pose(LOOK_DOWN, hole_m))


def hole_target_from_image_mm(T_B_C: np.ndarray, hole_mm_xy: np.ndarray, depth_m: float) -> np.ndarray:
    """T_B_TCP for the paper's method: eq. 9 gives the hole in mm from the image centre (x right,
    y down, i.e. the camera's own x and y); the camera is assumed normal to the plane at
    ``depth_m``, so the tool axis is the camera axis (the bit is round: its turn does not matter)."""
    x, y = np.asarray(hole_mm_xy, float) / 1000.0
    return compose(T_B_C, make_pose(None, (x, y, depth_m)))


def offset_along_tool(T_B_TCP: np.ndarray, distance_m: float) -> np.ndarray:
    """The same tool pose moved ``distance_m`` back along its own axis (-z): the pre-approach pose."""
    return compose(T_B_TCP, make_pose(None, (0.0, 0.0, -distance_m)))


def pose_distance(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(translation m, rotation rad) between two poses."""
    d = invert(T_a) @ T_b
    return float(np.linalg.norm(d[:3, 3])), float(np.linalg.norm(Rotation.from_matrix(d[:3, :3]).as_rotvec()))


def turned_to_flange(T_B_TCP: np.ndarray, R_B_F: np.ndarray, T_F_TCP: np.ndarray) -> np.ndarray:
    """``T_B_TCP`` turned about its own z (the tool axis, so the hole's axis and point are kept) to
    where the flange's orientation comes closest to ``R_B_F``.

    The bit is round: its turn about its axis does not matter to the screw. Turned so the flange
    keeps the orientation it had when the camera saw the hole, the tip reaches the hole through the
    camera-to-tool product a calibration measures; a quarter turn between viewing and screwing
    would instead carry the camera's and the tip's translation residuals to the tip separately."""
    R_t = T_B_TCP[:3, :3]
    M = R_t.T @ (np.asarray(R_B_F, float) @ np.asarray(T_F_TCP, float)[:3, :3])  # wanted, in the target frame
    theta = float(np.arctan2(M[1, 0] - M[0, 1], M[0, 0] + M[1, 1]))
    return compose(T_B_TCP, make_pose(Rotation.from_rotvec([0.0, 0.0, theta]), (0.0, 0.0, 0.0)))


def pre_corrected(T_B_TCP: np.ndarray, error_m: np.ndarray) -> np.ndarray:
    """The target to command so that a tip the arm displaces by ``error_m`` there (its local
    accuracy map, ``calibrate touchup``) lands on ``T_B_TCP``: moved back by that error."""
    out = np.asarray(T_B_TCP, float).copy()
    out[:3, 3] -= np.asarray(error_m, float)
    return out


def normal_tilt_deg(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, float]:
    """A part's (roll, pitch) in ``part_in_ws``'s convention, at ``yaw_deg``, as the angles its top
    plane's normal makes with the WS axes (the paper's eqs. 15-16, the reference's convention:
    roll = angle to y - 90, pitch = 90 - angle to x). The two differ by about yaw x the other
    tilt (0.1 deg at 2 deg of yaw and 3 deg of tilt): a yawed part's edge slopes are its own
    roll and pitch, its normal leans along WS axes that are turned against them."""
    n = Rotation.from_euler("xyz", [roll_deg, pitch_deg, yaw_deg], degrees=True).apply([0.0, 0.0, 1.0])
    tx, ty = normal_angles(n)
    return ty - 90.0, 90.0 - tx


def planar(x: float, y: float, yaw_deg: float) -> np.ndarray:
    """A platform pose on the floor: x, y (m) and yaw (deg)."""
    return make_pose(Rotation.from_euler("z", yaw_deg, degrees=True), (x, y, 0.0))


def flattened(T: np.ndarray) -> np.ndarray:
    """The planar part (x, y, yaw) of a platform pose: what a mobile base's localisation knows."""
    yaw = float(np.degrees(np.arctan2(T[1, 0], T[0, 0])))
    return planar(float(T[0, 3]), float(T[1, 3]), yaw)


def ws_in_base_docked(T_B_WS: np.ndarray, T_M_B: np.ndarray, T_map_M_nominal: np.ndarray,
                      T_map_M_reported: np.ndarray) -> np.ndarray:
    """T_B_WS after a dock that ended ``T_map_M_reported`` instead of the taught ``T_map_M_nominal``
    (the workstation stays put in the map; the arm base moved with the platform, in the plane)."""
    T_map_WS = compose(T_map_M_nominal, T_M_B, T_B_WS)
    return compose(invert(T_M_B), invert(flattened(T_map_M_reported)), T_map_WS)


def tilt_and_yaw(T_WS_P: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in degrees of a part pose in WS, in ``part_in_ws``'s convention."""
    r, p, y = Rotation.from_matrix(T_WS_P[:3, :3]).as_euler("xyz", degrees=True)
    return float(r), float(p), float(y)
