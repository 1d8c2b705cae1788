"""The renderer: ground-truth consistency (0.05 px), looks (glare, blobs, screws), determinism."""

from __future__ import annotations

import numpy as np
import pytest

from screwdrive.devices.sim.render import ArmRenderOptions, StationRenderOptions, render_arm_view, render_station_view
from screwdrive.perception.geometry import CameraIntrinsics, invert, look_at, make_pose, pose_from_euler
from screwdrive.perception.part import load_part
from screwdrive.trees import trees_root
from tests.support.raycast import clear_samples, part_seen

ARM_K = CameraIntrinsics.from_sensor(2448, 2048, 3.45, 12.0)
ST_K = CameraIntrinsics(1360.0, 1360.0, 959.5, 539.5, 1920, 1080)
CLEAN = ArmRenderOptions(noise=False, vignetting=0.0)


def part(name: str):
    return load_part(trees_root() / "parts" / f"{name}.yaml")


def arm_pose(rng, tilt_deg: float = 1.0, z: float = 0.25) -> np.ndarray:
    r, p = rng.uniform(-tilt_deg, tilt_deg, 2)
    return make_pose(np.diag([1.0, -1.0, -1.0]), (*rng.uniform(-0.004, 0.004, 2), z)) @ pose_from_euler(
        0, 0, 0, r, p, rng.uniform(-20, 20), degrees=True)


def dark_centroid(img: np.ndarray, uv, radius_px: float, look) -> tuple[float, float]:
    """Area centroid of the bore: per-pixel coverage recovered from the grey level between the
    chamfer level and the bore level (both known constants of the look)."""
    u, v = uv
    r = int(radius_px * 1.25) + 4
    x0, y0 = int(round(u)) - r, int(round(v)) - r
    roi = img[y0:y0 + 2 * r + 1, x0:x0 + 2 * r + 1].astype(float)
    w = np.clip((look.chamfer - roi) / (look.chamfer - look.bore), 0, 1)
    ys, xs = np.mgrid[y0:y0 + 2 * r + 1, x0:x0 + 2 * r + 1]
    return float((w * xs).sum() / w.sum()), float((w * ys).sum() / w.sum())


@pytest.mark.parametrize("name", ["assembly_object_1", "assembly_object_2"])
def test_true_hole_centres_land_on_the_dark_circles(name):
    p, rng = part(name), np.random.default_rng(11)
    worst = 0.0
    for _ in range(3):
        T = arm_pose(rng)
        r = render_arm_view(p, T, ARM_K, np.random.default_rng(0), CLEAN)
        # the truth must be the projection of the CAD hole through the true pose
        for h in p.holes:
            pc = (T @ np.append(h.position_m, 1.0))[:3]
            np.testing.assert_allclose(r.truth.hole_centres_px[h.id], ARM_K.project(pc[None])[0], atol=1e-9)
            c = dark_centroid(r.image, r.truth.hole_centres_px[h.id], r.truth.hole_radii_px[h.id], CLEAN.look)
            worst = max(worst, float(np.hypot(c[0] - r.truth.hole_centres_px[h.id][0],
                                              c[1] - r.truth.hole_centres_px[h.id][1])))
    assert worst < 0.05, f"worst centroid error {worst:.4f} px"


def test_ellipse_centre_truth_under_strong_tilt():
    p = part("assembly_object_1")
    T = make_pose(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.25)) @ pose_from_euler(0, 0, 0, 10, 0, 0, degrees=True)
    r = render_arm_view(p, T, ARM_K, np.random.default_rng(0), CLEAN)
    for h in p.holes:
        c = dark_centroid(r.image, r.truth.hole_centres_px[h.id], r.truth.hole_radii_px[h.id], CLEAN.look)
        e = r.truth.hole_ellipse_centres_px[h.id]
        assert np.hypot(c[0] - e[0], c[1] - e[1]) < 0.05


def test_arm_view_convention_and_look():
    p = part("assembly_object_1")
    T = make_pose(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.25))
    r = render_arm_view(p, T, ARM_K, np.random.default_rng(0))
    c = r.truth.hole_centres_px
    assert c["4"][0] > c["1"][0] and c["8"][1] < c["1"][1]  # +x -> +u, +y -> -v
    img = r.image
    u, v = (int(round(x)) for x in c["1"])
    assert img.dtype == np.uint8 and img.shape == (2048, 2448)
    assert img[v, u] < 50 and img[v, u + int(r.truth.hole_radii_px["1"] * 3)] > 150  # dark bore, bright metal
    assert r.truth.part_mask[v, u] and not r.truth.part_mask[5, 5]


def test_glare_hides_a_hole_and_blob_adds_one():
    p = part("assembly_object_1")
    T = make_pose(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.25))
    r = render_arm_view(p, T, ARM_K, np.random.default_rng(0),
                        ArmRenderOptions(glare_holes=("3",), extra_blobs_mm=((0.0, 0.0),)))
    u, v = (int(round(x)) for x in r.truth.hole_centres_px["3"])
    assert r.image[v, u] > 230 and not r.truth.visible["3"] and r.truth.visible["2"]
    bu, bv = (int(round(x)) for x in r.truth.extra_blobs_px[0])
    assert r.image[bv, bu] < 50


def test_screwed_hole_shows_a_head_not_a_bore():
    p = part("assembly_object_1")
    T = make_pose(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.25))
    r = render_arm_view(p, T, ARM_K, np.random.default_rng(0), ArmRenderOptions(screwed_holes=("1",), noise=False))
    u, v = r.truth.hole_centres_px["1"]
    ring = r.image[int(v), int(u + 0.8 * 1.9 * r.truth.hole_radii_px["1"])]
    assert ring > 150 and r.truth.screwed["1"]  # bright head where the chamfer/bore would be


def test_renders_are_deterministic():
    p = part("assembly_object_2")
    T = make_pose(np.diag([1.0, -1.0, -1.0]), (0.001, 0.0, 0.26))
    a = render_arm_view(p, T, ARM_K, np.random.default_rng(5)).image
    b = render_arm_view(p, T, ARM_K, np.random.default_rng(5)).image
    c = render_arm_view(p, T, ARM_K, np.random.default_rng(6)).image
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("roll", [-2.5, 0.0, 1.5])
def test_station_truth_edge_and_mask(roll):
    p = part("assembly_object_1")
    T_WS_P = pose_from_euler(0, 0, 0.10, roll, 0.0, 0.0, degrees=True)
    T_C_P = invert(look_at((0.5, 0.0, 0.085), (0.0, 0.0, 0.085))) @ T_WS_P
    r = render_station_view(p, T_C_P, ST_K, np.random.default_rng(0), StationRenderOptions(jpeg_quality=None))
    t = r.truth
    assert r.image.shape == (1080, 1920, 3)
    assert abs(t.tilt_deg - roll) < 0.1  # c1 sees the roll as the top edge's tilt (same sign)
    x0, y0, x1, y1 = t.box
    assert x1 - x0 > 250 and t.mask.sum() > 0.5 * (x1 - x0) * (y1 - y0)
    # the image's vertical gradient peaks at the true edge in the box's middle column
    col = r.image[:, (x0 + x1) // 2].astype(float).mean(axis=1)
    g = np.abs(np.diff(col[y0 - 10:y0 + 30]))
    assert abs(y0 - 10 + np.argmax(g) + 0.5 - t.edge_y_px) < 1.5


# --- occlusion: the truth against ray casting, computed independently of the renderer -----------


@pytest.mark.parametrize("roll", [-2.0, 0.0, 2.5])
def test_station_mask_and_edge_match_ray_casting_with_the_jaws_in_front(roll):
    """The jaw block holds the part's lowest 10 mm and sits below the camera: its top face is seen,
    but only where it is in front of the part. The truth mask must be what a ray caster sees."""
    p = part("assembly_object_1")
    T_C_WS = invert(look_at((0.5, 0.0, 0.085), (0.0, 0.0, 0.085)))
    T_C_P = T_C_WS @ pose_from_euler(0, 0, 0.10, roll, 0.0, 0.0, degrees=True)
    T_C_G = T_C_WS @ make_pose(None, (0.0, 0.0, 0.07))  # jaws' top 10 mm above the part's bottom
    r = render_station_view(p, T_C_P, ST_K, np.random.default_rng(0),
                            StationRenderOptions(jpeg_quality=None, noise=False, T_C_G=T_C_G))
    x0, y0, x1, y1 = r.truth.box
    uv, seen, clear = clear_samples(ST_K, T_C_P, T_C_G, p, r.truth.box, 4000)
    assert clear.sum() > 3000 and seen[clear].sum() > 1000
    got = r.truth.mask[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    wrong = int((got[clear] != seen[clear]).sum())
    assert wrong == 0, f"{wrong} of {clear.sum()} pixels disagree with ray casting"
    # the part is seen down to where its front face enters the jaws (z = 0.07 in WS)
    cols = np.arange(x0 + 20, x1 - 20, 7).astype(float)
    bottom = [max(v for v in range(y0, y1 + 30) if part_seen(ST_K, T_C_P, T_C_G, p, np.array([[u, v]]))[0])
              for u in cols]
    mask_bottom = [int(np.nonzero(r.truth.mask[:, int(u)])[0].max()) for u in cols]
    assert np.abs(np.array(bottom) - np.array(mask_bottom)).max() <= 1
    # the top edge truth is the projection of the near top edge
    near = np.array([[0.075, -0.05, 0.0], [0.075, 0.05, 0.0]])
    e = ST_K.project(near @ T_C_P[:3, :3].T + T_C_P[:3, 3])
    e = e[np.argsort(e[:, 0])]
    np.testing.assert_allclose(np.array(r.truth.edge_px), e, atol=1e-9)


def test_arm_recess_floor_is_seen_only_through_the_opening():
    """Tilted 20 deg over Assembly Object 2, the recess's near wall hides a strip of its floor: the floor
    must not show over the wall, nor over the top face around the opening."""
    p = part("assembly_object_2")
    T = make_pose(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.25)) @ pose_from_euler(0, 0, 0, 20, 0, 0, degrees=True)
    look = CLEAN.look
    r = render_arm_view(p, T, ARM_K, np.random.default_rng(0),
                        ArmRenderOptions(noise=False, vignetting=0.0, texture=False, blur_sigma_px=0.0))
    rim = np.array(p.recess.outline_mm, float) / 1000.0
    lo, hi = [rim[:, 0].min(), rim[:, 1].min(), -p.recess.depth_mm / 1000.0], [rim[:, 0].max(), rim[:, 1].max(), 0.0]
    rng = np.random.default_rng(4)
    box = ARM_K.project(np.array([[1.2 * x, 1.2 * y, 0.0] for x, y in rim]) @ T[:3, :3].T + T[:3, 3])
    uv = np.column_stack([rng.uniform(box[:, 0].min(), box[:, 0].max(), 3000),
                          rng.uniform(box[:, 1].min(), box[:, 1].max(), 3000)]).round()
    rays = ARM_K.ray(uv)
    # a ray into the recess ends on the floor when it leaves the recess box through its bottom face
    R, t = T[:3, :3], T[:3, 3]
    o, d = -R.T @ t, rays @ R
    def at(z):  # where each ray crosses the plane z of the part frame
        return o[None, :] + ((z - o[2]) / d[:, 2])[:, None] * d

    def within(q, m):
        return (np.abs(q[:, 0]) < hi[0] - m) & (np.abs(q[:, 1]) < hi[1] - m)

    top, floor = at(0.0), at(lo[2])
    through = within(top, 0.001)  # enters the recess through its opening
    on_floor = through & within(floor, 0.001)
    on_wall = through & ~within(floor, -0.001)  # would meet the floor plane beyond the walls: hits a wall
    far_from_holes = np.all([np.hypot(floor[:, 0] - h.x_mm / 1000, floor[:, 1] - h.y_mm / 1000) > 0.004
                             for h in p.holes], axis=0)
    grey = r.image[uv[:, 1].astype(int), uv[:, 0].astype(int)].astype(float)
    floor_px = on_floor & far_from_holes
    assert on_wall.sum() > 50 and floor_px.sum() > 500
    assert np.abs(grey[floor_px] - look.recess_floor).max() < 2
    assert np.abs(grey[on_wall] - look.recess_wall).max() < 2, "the floor is painted over the wall that hides it"
    on_top = ~within(top, -0.001) & (np.abs(top[:, 0]) < 0.059) & (np.abs(top[:, 1]) < 0.059)
    assert on_top.sum() > 300 and np.abs(grey[on_top] - look.metal).max() < 2, "the floor shows over the top face"


# --- lens distortion -------------------------------------------------------------------------------


def test_distorted_arm_view_holes_land_on_their_truth():
    """With Brown-Conrady distortion the truth is projected through the same model as the image."""
    p = part("assembly_object_1")
    K = CameraIntrinsics(ARM_K.fx, ARM_K.fy, ARM_K.cx, ARM_K.cy, ARM_K.width, ARM_K.height,
                         (-0.12, 0.05, 0.0008, -0.0005, 0.0))
    T = make_pose(np.diag([1.0, -1.0, -1.0]), (0.004, -0.003, 0.25))
    r = render_arm_view(p, T, K, np.random.default_rng(0), CLEAN)
    ideal = render_arm_view(p, T, ARM_K, np.random.default_rng(0), CLEAN)
    worst, moved = 0.0, 0.0
    for h in p.holes:
        c = dark_centroid(r.image, r.truth.hole_centres_px[h.id], r.truth.hole_radii_px[h.id], CLEAN.look)
        worst = max(worst, float(np.hypot(*(np.array(c) - r.truth.hole_centres_px[h.id]))))
        moved = max(moved, float(np.hypot(*(np.array(r.truth.hole_centres_px[h.id]) -
                                             ideal.truth.hole_centres_px[h.id]))))
    assert moved > 5.0  # the distortion is not negligible here...
    assert worst < 0.1, f"worst centroid error {worst:.3f} px"  # ...and the truth follows it


def test_intrinsics_project_is_opencv_projectpoints():
    import cv2

    K = CameraIntrinsics(1360.0, 1355.0, 959.5, 539.5, 1920, 1080, (0.08, -0.2, 0.001, -0.002, 0.1))
    P = np.random.default_rng(0).uniform(-0.3, 0.3, (40, 3)) + [0, 0, 1.0]
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K.K, K.dist_array)
    np.testing.assert_allclose(K.project(P), ref.reshape(-1, 2), atol=1e-9)
    np.testing.assert_allclose(K.undistort(K.project(P)), CameraIntrinsics(1360.0, 1355.0, 959.5, 539.5, 1920,
                                                                           1080).project(P), atol=1e-6)
