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


@dataclass(frozen=True)
class AngleObservation:
    camera: str
    alpha_ws_deg: float  # the inclinometer's reading
    image: np.ndarray
    true_deg: float


def angle_observations(world: SimWorld, measures: dict[str, str], n: int = 10, max_tilt_deg: float = 3.0,
                       seed: int = 0) -> list[AngleObservation]:
    """N tilted placements x each station camera (see the module docstring)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xA76]))
    g, m = world.geometry, world.profile.station_camera
    opts = StationRenderOptions(blur_sigma_px=m.blur_sigma_px.value, noise_sigma_dn=m.noise_sigma_dn.value,
                                vignetting=m.vignetting.value, light_gradient=m.light_gradient.value,
                                jpeg_quality=int(m.jpeg_quality.value), T_C_G=None)
    out = []
    for _ in range(n):
        roll, pitch = rng.uniform(-max_tilt_deg, max_tilt_deg, 2)
        T_WS_P = compose(g.T_WS_P, pose_from_euler(0.0, 0.0, 0.0, roll, pitch, 0.0, degrees=True))
        for cam, T_WS_C in sorted(world.T_WS_C.items()):
            true = float(roll if measures[cam] == "roll" else pitch)
            reading = round(true / INCLINOMETER_RESOLUTION_DEG) * INCLINOMETER_RESOLUTION_DEG
            o = StationRenderOptions(**{**opts.__dict__, "T_C_G": compose(invert(T_WS_C), g.T_WS_G)})
            r = render_station_view(world.part, compose(invert(T_WS_C), T_WS_P), g.station_intrinsics[cam], rng, o)
            out.append(AngleObservation(cam, float(reading), r.image, true))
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
