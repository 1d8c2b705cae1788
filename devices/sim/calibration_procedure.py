"""The twin simulating the paper's calibration procedures (Sec. 4.3), producing raw observations.

- ``angle_observations`` (eq. 10): N placements of the part, each tilted by a known roll/pitch
  (no yaw: a calibration jig), imaged by each station camera at its TRUE pose; the reference
  angle is what a 0.1 deg-resolution digital inclinometer on the top face reads (the true tilt
  rounded to 0.1 deg, paper 4.3.1). The station images come back as pixels: measuring the
  camera's angle in them (Algorithm 1) is perception's job (``screwdrive.executive.studies.calibrate``),
  since ``devices/sim`` never calls perception algorithms.
- ``tcp_observations`` (eqs. 11-12): N target points on a plate in the workstation. For each, the
  arm is at a view pose above it; the TRUE camera sees the point (``p_c``, with a measurement
  noise, below); then the operator jogs the tip onto the point without changing the orientation,
  and the controller's flange displacement gives the point in the (nominal) TCP frame at the
  view pose, ``p_tcp = R_F_TCP^T d`` (``d`` = flange displacement, with the UR's repeatability
  noise at the view pose and at the touch pose).

Noise of ``p_c`` (assumption, derived from the twin's arm camera; not from the paper): lateral
0.05 px centroid noise at 250 mm through f = 3478 px -> 0.004 mm; depth from a planar PnP on a
~20 mm target, ~Z / size times the lateral error -> 0.04 mm. The touch itself (tip on a punch
mark) is taken as exact beyond the arm's repeatability.

- ``joint_observations`` (the joint camera + tool-tip fit): the same plate points, each viewed at a
  pose of a plan (camera turned about its axis, tilted, the point off the image centre) and then
  touched with the tip at another orientation of the plan (turned about the tool axis, tilted).
  Each row is the point in the camera frame and the two flange poses as the controller reports
  them (UR pose: mm and a rotation vector in rad, the TCP set to zero). The touch error (the tip
  centred on a punch mark by an operator jogging the arm) is an assumption: ``TOUCH_SIGMA_MM``
  per lateral axis. The arm's pose-dependent accuracy field is not applied: the twin takes it as
  absorbed where the calibration is taken (devices/sim/devices/accuracy.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from screwdrive.devices.sim.render import StationRenderOptions, render_station_view
from screwdrive.devices.sim.world import SimWorld
from screwdrive.perception.geometry import compose, invert, make_pose, pose_from_euler

INCLINOMETER_RESOLUTION_DEG = 0.1  # paper Sec. 4.3.1
CAMERA_POINT_SIGMA_MM = (0.004, 0.004, 0.04)  # lateral, lateral, depth (see the module docstring)
TOUCH_SIGMA_MM = 0.02  # assumption: a pointed tip centred on a punch mark by jogging, per lateral axis


@dataclass(frozen=True)
class AngleObservation:
    camera: str
    alpha_ws_deg: float  # the inclinometer's reading
    image: np.ndarray
    true_deg: float
    yaw_deg: float = 0.0  # the jig's yaw stop, read to the inclinometer's resolution


def angle_observations(world: SimWorld, measures: dict[str, str], n: int = 10, max_tilt_deg: float = 3.0,
                       seed: int = 0, max_yaw_deg: float = 0.0) -> list[AngleObservation]:
    """N tilted placements x each station camera (see the module docstring). With ``max_yaw_deg``
    the jig also turns the part about its vertical axis (uniform within +-max_yaw_deg), so the
    perspective coupling of yaw into each camera's edge tilt can be fitted with the offset."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xA76]))
    g, m = world.geometry, world.profile.station_camera
    opts = StationRenderOptions(blur_sigma_px=m.blur_sigma_px.value, noise_sigma_dn=m.noise_sigma_dn.value,
                                vignetting=m.vignetting.value, light_gradient=m.light_gradient.value,
                                jpeg_quality=int(m.jpeg_quality.value), T_C_G=None)
    out = []
    for _ in range(n):
        roll, pitch = rng.uniform(-max_tilt_deg, max_tilt_deg, 2)
        yaw = float(rng.uniform(-max_yaw_deg, max_yaw_deg)) if max_yaw_deg > 0 else 0.0
        yaw = round(yaw / INCLINOMETER_RESOLUTION_DEG) * INCLINOMETER_RESOLUTION_DEG
        T_WS_P = compose(g.T_WS_P, pose_from_euler(0.0, 0.0, 0.0, roll, pitch, yaw, degrees=True))
        for cam, T_WS_C in sorted(world.T_WS_C.items()):
            true = float(roll if measures[cam] == "roll" else pitch)
            reading = round(true / INCLINOMETER_RESOLUTION_DEG) * INCLINOMETER_RESOLUTION_DEG
            o = StationRenderOptions(**{**opts.__dict__, "T_C_G": compose(invert(T_WS_C), g.T_WS_G)})
            r = render_station_view(world.part, compose(invert(T_WS_C), T_WS_P), g.station_intrinsics[cam], rng, o)
            out.append(AngleObservation(cam, float(reading), r.image, true, float(yaw)))
    return out


def tcp_observations(world: SimWorld, n: int = 12, seed: int = 0, standoff_m: float = 0.25) -> np.ndarray:
    """N rows (p_c x, y, z, p_tcp x, y, z) in mm (see the module docstring)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x7C9]))
    g = world.geometry
    T_B_WS = g.T_B_WS
    sig_rep = world.profile.arm.repeatability_mm.scale / 1000.0
    R_nom = g.T_F_TCP[:3, :3]
    rows = []
    for _ in range(n):
        p_WS = np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.04, 0.04), 0.10])  # plate on the part seat
        p_B = T_B_WS[:3, :3] @ p_WS + T_B_WS[:3, 3]
        # view pose: camera looking down at the point from the standoff, a few mm / deg off
        R_C = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0])) * Rotation.from_rotvec(np.radians(rng.normal(0, 2, 3)))
        T_B_C = make_pose(R_C, p_B + np.r_[rng.normal(0, 0.005, 2), standoff_m])
        T_B_F = compose(T_B_C, invert(world.T_F_C))
        T_B_F = compose(T_B_F, make_pose(None, rng.normal(0, sig_rep, 3)))  # the arm is where it is
        T_B_C_true = compose(T_B_F, world.T_F_C)
        p_c = (invert(T_B_C_true) @ np.append(p_B, 1.0))[:3]
        p_c = p_c + rng.normal(0, 1, 3) * np.array(CAMERA_POINT_SIGMA_MM) / 1000
        # touch: flange translated (same orientation) so the TRUE tip is on the point
        p_F = (invert(T_B_F) @ np.append(p_B, 1.0))[:3]
        d = p_F - world.T_F_TCP[:3, 3]  # flange displacement in the flange frame
        d = d + rng.normal(0, sig_rep, 3) + rng.normal(0, sig_rep, 3)  # view and touch repeatability
        p_tcp = R_nom.T @ d
        rows.append(np.r_[p_c, p_tcp] * 1000.0)
    return np.array(rows)


def joint_observations(world: SimWorld, plan: list, seed: int = 0, standoff_m: float = 0.25,
                       touch_sigma_mm: float = TOUCH_SIGMA_MM) -> np.ndarray:
    """One row per plan pose: p_c (mm), the view flange pose, the touch flange pose (each x, y, z mm,
    rx, ry, rz rad as a UR reports it). ``plan`` items have the fields of
    ``perception.calibration.TouchPlanPose`` (see the module docstring)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x701]))
    g = world.geometry
    T_B_WS = g.T_B_WS
    sig_rep = world.profile.arm.repeatability_mm.scale / 1000.0
    rows = []
    for pose in plan:
        p_WS = np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.04, 0.04), 0.10])  # plate on the part seat
        p_B = T_B_WS[:3, :3] @ p_WS + T_B_WS[:3, 3]
        tx, ty = pose.view_tilt_deg
        R_C = (Rotation.from_matrix(T_B_WS[:3, :3] @ np.diag([1.0, -1.0, -1.0]))
               * Rotation.from_euler("xyz", [tx, ty, pose.view_turn_deg], degrees=True))
        ox, oy = np.asarray(pose.view_offset_mm, float) / 1000.0
        T_B_C_cmd = make_pose(R_C, p_B - R_C.apply([ox, oy, standoff_m + pose.view_depth_mm / 1000.0]))
        T_B_F = compose(T_B_C_cmd, invert(g.T_F_C))  # commanded from the nominal camera mount
        T_B_F = compose(T_B_F, make_pose(None, rng.normal(0, sig_rep, 3)))  # the arm is where it is
        p_c = (invert(compose(T_B_F, world.T_F_C)) @ np.append(p_B, 1.0))[:3]
        p_c = p_c + rng.normal(0, 1, 3) * np.array(CAMERA_POINT_SIGMA_MM) / 1000
        # touch: the flange turned and tilted from its view orientation, placed so the TRUE tip
        # sits on the point (within the operator's centring on the mark)
        ux, uy = pose.touch_tilt_deg
        R_Ft = Rotation.from_matrix(T_B_F[:3, :3]) * Rotation.from_euler("xyz", [ux, uy, pose.touch_turn_deg],
                                                                        degrees=True)
        miss = T_B_WS[:3, :3] @ np.r_[rng.normal(0, touch_sigma_mm / 1000, 2), 0.0]
        T_B_Ft = make_pose(R_Ft, p_B + miss - R_Ft.apply(world.T_F_TCP[:3, 3]))
        reported = [compose(T, make_pose(None, rng.normal(0, sig_rep, 3))) for T in (T_B_F, T_B_Ft)]
        rows.append(np.r_[p_c * 1000.0, *[np.r_[T[:3, 3] * 1000.0, Rotation.from_matrix(T[:3, :3]).as_rotvec()]
                                          for T in reported]])
    return np.array(rows)


def touchup_observations(world: SimWorld, points_WS: np.ndarray, seed: int = 0,
                         touch_sigma_mm: float = TOUCH_SIGMA_MM) -> np.ndarray:
    """The touch-up on a seated reference part: for each point (WS, m; e.g. its hole centres, each
    touched several times), the arm camera views it from the cycle's view pose (home) and the tip
    touches it keeping that orientation (the screwing orientation ``view``). Rows as
    ``joint_observations``. Unlike the calibration's touches these are taken where the cycle
    screws, so the arm's pose-dependent accuracy (devices/sim/devices/accuracy.py) is applied: the
    operator jogs until the TRUE tip is on the point, and the controller reports the pose its
    kinematic model believes. The camera and touch errors are the calibration's."""
    from screwdrive.devices.sim.devices.arm import SimArm, ur5e_fk

    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x70C]))
    g = world.geometry
    sig_rep = world.profile.arm.repeatability_mm.scale / 1000.0
    field = SimArm(world).accuracy_field
    attain = (lambda T: T) if field is None else field.apply
    report = (lambda T: T) if field is None else field.remove
    T_home = ur5e_fk(g.home_q)
    t_tcp = world.T_F_TCP[:3, 3]
    rows = []
    for p_WS in np.asarray(points_WS, float).reshape(-1, 3):
        p_B = g.T_B_WS[:3, :3] @ p_WS + g.T_B_WS[:3, 3]
        T_view = compose(attain(T_home), make_pose(None, rng.normal(0, sig_rep, 3)))
        p_c = (invert(compose(T_view, world.T_F_C)) @ np.append(p_B, 1.0))[:3]
        p_c = p_c + rng.normal(0, 1, 3) * np.array(CAMERA_POINT_SIGMA_MM) / 1000
        goal = p_B + g.T_B_WS[:3, :3] @ np.r_[rng.normal(0, touch_sigma_mm / 1000, 2), 0.0]
        T_cmd = make_pose(T_home[:3, :3], goal - T_home[:3, :3] @ t_tcp)
        for _ in range(4):  # jogged (translations only) until the true tip is on the point
            T_cmd[:3, 3] += goal - compose(attain(T_cmd), make_pose(None, t_tcp))[:3, 3]
        T_touch = compose(attain(T_cmd), make_pose(None, rng.normal(0, sig_rep, 3)))
        reported = [compose(report(T), make_pose(None, rng.normal(0, sig_rep, 3))) for T in (T_view, T_touch)]
        rows.append(np.r_[p_c * 1000.0, *[np.r_[T[:3, 3] * 1000.0, Rotation.from_matrix(T[:3, :3]).as_rotvec()]
                                          for T in reported]])
    return np.array(rows)
