"""Every look of the catalogue keeps its truth: hole centres, the station's top edge and mask are
checked against an independent projection (OpenCV's ``projectPoints`` through the look's lens) and
an independent ray caster (occlusion by the jaw block included), and the image shows them there."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from screwdrive.devices.sim.looks import get_look, look_names
from screwdrive.devices.sim.render import (
    ArmLook,
    ArmRenderOptions,
    StationRenderOptions,
    lens_intrinsics,
    render_arm_view,
    render_station_view,
)
from screwdrive.perception.geometry import CameraIntrinsics, invert, look_at, make_pose, pose_from_euler
from screwdrive.perception.part import load_part
from screwdrive.trees import trees_root
from tests.support.raycast import clear_samples

ARM_K = CameraIntrinsics.from_sensor(2448, 2048, 3.45, 12.0)
ST_K = CameraIntrinsics(1360.0, 1360.0, 959.5, 539.5, 1920, 1080)
LOOKS = look_names()


def _part(name: str = "assembly_object_1"):
    return load_part(trees_root() / "parts" / f"{name}.yaml")


def _project_cv(K: CameraIntrinsics, T_C_X: np.ndarray, pts_m: np.ndarray) -> np.ndarray:
    """Points of frame X -> distorted pixels, by OpenCV (independent of the renderer's projection)."""
    rvec, _ = cv2.Rodrigues(np.ascontiguousarray(T_C_X[:3, :3]))
    cam = np.array([[K.fx, 0.0, K.cx], [0.0, K.fy, K.cy], [0.0, 0.0, 1.0]])
    uv, _ = cv2.projectPoints(np.asarray(pts_m, float).reshape(-1, 1, 3), rvec, T_C_X[:3, 3].astype(float), cam,
                              np.asarray(K.dist, float))
    return uv.reshape(-1, 2)


def _bore_centroid(img: np.ndarray, uv, radius_px: float, bore_dn: float, chamfer_dn: float) -> tuple[float, float]:
    """Area centroid of the dark bore from per-pixel coverage between the chamfer and bore levels."""
    u, v = uv
    r = int(radius_px * 1.25) + 4
    x0, y0 = int(round(u)) - r, int(round(v)) - r
    roi = img[y0:y0 + 2 * r + 1, x0:x0 + 2 * r + 1].astype(float)
    w = np.clip((chamfer_dn - roi) / (chamfer_dn - bore_dn), 0, 1)
    ys, xs = np.mgrid[y0:y0 + 2 * r + 1, x0:x0 + 2 * r + 1]
    return float((w * xs).sum() / w.sum()), float((w * ys).sum() / w.sum())


@pytest.mark.parametrize("name", LOOKS)
def test_arm_view_of_every_look_has_its_holes_where_opencv_projects_them(name):
    look = get_look(name)
    arm = ArmLook.from_look(look)
    K = lens_intrinsics(ARM_K, look.arm_dist)
    p = _part()
    T = make_pose(np.diag([1.0, -1.0, -1.0]), (0.003, -0.002, 0.25)) @ pose_from_euler(
        0, 0, 0, 1.2, -0.8, 7.0, degrees=True)
    opts = ArmRenderOptions(noise=False, vignetting=0.0, texture=False, look=arm)
    r = render_arm_view(p, T, K, np.random.default_rng(0), opts)
    cv_uv = _project_cv(K, T, np.array([h.position_m for h in p.holes]))
    # the levels the image shows (exposure applied; clipped at white), not the look's raw numbers
    bore, chamfer = min(arm.bore * arm.exposure, 255.0), min(arm.chamfer * arm.exposure, 255.0)
    worst = 0.0
    for h, uv in zip(p.holes, cv_uv, strict=True):
        np.testing.assert_allclose(r.truth.hole_centres_px[h.id], uv, atol=1e-6)
        assert r.truth.visible[h.id]
        c = _bore_centroid(r.image, r.truth.hole_centres_px[h.id], r.truth.hole_radii_px[h.id], bore, chamfer)
        worst = max(worst, float(np.hypot(*(np.array(c) - np.array(r.truth.hole_ellipse_centres_px[h.id])))))
    assert worst < 0.15, f"{name}: worst bore centroid {worst:.3f} px from the truth"


@pytest.mark.parametrize("name", LOOKS)
def test_station_view_of_every_look_has_its_edge_and_mask_where_they_are(name):
    look = get_look(name)
    K = lens_intrinsics(ST_K, look.station_dist)
    p = _part()
    T_C_WS = invert(look_at((0.5, 0.02, 0.085), (0.0, 0.0, 0.085)))
    T_C_P = T_C_WS @ pose_from_euler(0, 0, 0.10, 1.7, -0.6, 1.0, degrees=True)
    T_C_G = T_C_WS @ make_pose(None, (0.0, 0.0, 0.07))  # the jaws hold the part's lowest 10 mm
    opts = StationRenderOptions(jpeg_quality=None, noise=False, T_C_G=T_C_G, look=look)
    r = render_station_view(p, T_C_P, K, np.random.default_rng(0), opts)
    t = r.truth
    # the near top edge (the +x face's top, which faces this camera) as OpenCV projects it
    near = np.array([[0.075, -0.05, 0.0], [0.075, 0.05, 0.0]])
    e = _project_cv(K, T_C_P, near)
    np.testing.assert_allclose(np.array(t.edge_px), e[np.argsort(e[:, 0])], atol=1e-6)
    # the mask is what a ray caster sees, the jaw block in front of the part's bottom included
    x0, y0, x1, y1 = t.box
    uv, seen, clear = clear_samples(K, T_C_P, T_C_G, p, t.box, 3000)
    assert clear.sum() > 2000 and seen[clear].sum() > 800
    got = t.mask[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    wrong = int((got[clear] != seen[clear]).sum())
    assert wrong == 0, f"{name}: {wrong} of {int(clear.sum())} pixels disagree with ray casting"
    # and the image shows the edge there: the colour gradient across it peaks at the true row
    uc = (x0 + x1) // 2
    col = r.image[:, uc].astype(float)
    g = np.linalg.norm(np.diff(col[y0 - 10:y0 + 30], axis=0), axis=1)
    edge_row = float(np.interp(uc, [e[:, 0].min(), e[:, 0].max()], e[np.argsort(e[:, 0]), 1]))
    assert abs(y0 - 10 + int(np.argmax(g)) + 0.5 - edge_row) < 1.5, f"{name}: edge not at its truth"
