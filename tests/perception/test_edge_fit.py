"""The step-edge fit that refines the station's top edge: accuracy where the per-column peaks are
noisy, either polarity, clipped faces, occlusion and a strip that leaves the image."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy.special import ndtr

from screwdrive.perception.evidence.edge_fit import fit_step_edge


def _edge_image(tilt_deg: float, above, below, noise: float = 0.0, seed: int = 0, blur: float = 1.0,
                shape=(200, 600), v0: float = 100.3, below_ramp: float = 0.0, clip: bool = True):
    """A straight blurred step ``v = v0 + m (u - W/2)`` (m = -tan tilt): ``above`` the colour of
    what is behind the part, ``below`` the part's; ``below_ramp`` DN added along u on the part."""
    H, W = shape
    m = -math.tan(math.radians(tilt_deg))
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    phi = ndtr((v - (v0 + m * (u - W / 2))) / blur)[:, :, None]
    a, b = np.asarray(above, float), np.asarray(below, float)
    ramp = (below_ramp * u / W)[:, :, None]
    img = a + (b + ramp - a) * phi
    img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    if clip:
        img = np.clip(img, 0, 255)
    return img.astype(np.uint8), m, v0 - m * W / 2


def _peak_line(img: np.ndarray) -> tuple[float, float]:
    """A first line from per-column gradient peaks (what the band edges give the fit)."""
    g = cv2.GaussianBlur(img.astype(np.float32).mean(2), (0, 0), 1.0)
    rows = np.abs(np.diff(g, axis=0)).argmax(0) + 0.5
    cols = np.arange(img.shape[1], dtype=float)
    m, c = np.polyfit(cols[50:-50], rows[50:-50], 1)
    return float(m), float(c)


@pytest.mark.parametrize("above, below", [((60, 62, 58), (72, 70, 75)), ((72, 70, 75), (60, 62, 58))])
def test_low_contrast_edge_of_either_polarity_is_found_to_hundredths_of_a_degree(above, below):
    img, m_true, _ = _edge_image(1.3, above, below, noise=2.5, seed=4)
    m0, c0 = _peak_line(img)
    fit = fit_step_edge(img, (m0, c0), (40, 560))
    assert fit is not None
    err = abs(math.degrees(math.atan(fit.m)) - math.degrees(math.atan(m_true)))
    first = abs(math.degrees(math.atan(m0)) - math.degrees(math.atan(m_true)))
    assert err < 0.02
    assert err < first  # better than the peaks it started from
    assert fit.support > 0.9
    assert 0.0 < fit.slope_sigma_deg < 0.05


def test_a_clipped_face_does_not_bias_the_slope():
    # the part's face clips at 255 over a brightness ramp along the edge: a step model fitted to
    # the clipped values would put the edge lower where more of the face is clipped
    img, m_true, c_true = _edge_image(0.8, (90, 95, 100), (230, 235, 240), blur=1.6, below_ramp=200.0)
    fit = fit_step_edge(img, (m_true + 0.002, c_true + 0.6), (40, 560))
    assert fit is not None
    assert abs(math.degrees(math.atan(fit.m) - math.atan(m_true))) < 0.01


def test_a_half_occluded_edge_has_half_the_support():
    img, m_true, c_true = _edge_image(0.5, (80, 80, 80), (160, 160, 160), noise=1.0)
    img[:, 300:] = img[20, 300:][None, :, :]  # something in front of the right half: no edge there
    fit = fit_step_edge(img, (m_true, c_true), (40, 560))
    assert fit is not None
    assert 0.35 < fit.support < 0.65


def test_no_edge_at_all_has_no_support():
    img = np.random.default_rng(1).normal(100, 2.0, (200, 600, 3)).clip(0, 255).astype(np.uint8)
    fit = fit_step_edge(img, (0.0, 100.0), (40, 560))
    assert fit is None or fit.support < 0.2


def test_a_strip_outside_the_image_is_no_fit():
    img, m_true, c_true = _edge_image(0.5, (80, 80, 80), (160, 160, 160))
    assert fit_step_edge(img, (m_true, 2.0), (40, 560)) is None  # the strip leaves the top
    assert fit_step_edge(img, (m_true, c_true), (590, 700)) is None  # too few columns
    assert fit_step_edge(img, (float("nan"), c_true), (40, 560)) is None


def _band_view(W: int = 600, lo: float = 60.0, hi: float = 140.0):
    from screwdrive.perception.evidence.view import ExpectedView

    cols = np.arange(0, W)
    return ExpectedView(cols, np.full(W, lo), np.full(W, hi), (30.0, W - 30.0), (20.0, lo, W - 20.0, 190.0),
                        (60.0, 120.0, W - 60.0, 180.0), ((0.0, 100.0), (W - 1.0, 100.0)), float(W), (W, 200))


def test_the_lowest_straight_edge_wins_over_a_stronger_one_behind_the_part():
    from screwdrive.perception.evidence.edges import band_edges, band_gradient, lowest_band_line

    # a dark box on the wall ends 15 px above the part, whose own edge is faint against the wall
    img, m_true, c_true = _edge_image(0.7, (100, 100, 100), (108, 108, 108), noise=1.5, seed=2, v0=110.0)
    img[:, :, :] = np.where((np.arange(200)[:, None, None] < 95) & (img < 104), img - 60, img).astype(np.uint8)
    view = _band_view()
    gradient = band_gradient(img, view, 3.0, 0.5)
    peaks = band_edges(gradient, k_noise=3.5)
    assert np.median(peaks.points[:, 1]) < 96  # the column peaks take the box's edge
    line = lowest_band_line(gradient, view, 3.0)
    assert line is not None
    assert abs(line.c + line.m * 300 - (c_true + m_true * 300)) < 1.5
    assert abs(math.degrees(math.atan(line.m) - math.atan(m_true))) < 0.3


def test_no_straight_edge_in_the_band_is_no_line():
    from screwdrive.perception.evidence.edges import band_gradient, lowest_band_line

    img = np.random.default_rng(3).normal(100, 2.0, (200, 600, 3)).clip(0, 255).astype(np.uint8)
    assert lowest_band_line(band_gradient(img, _band_view(), 3.0, 0.5), _band_view(), 3.0) is None


def test_the_station_estimate_measures_the_part_not_the_box_behind_it():
    from screwdrive.perception.station import StationSettings, estimate_station_pose

    img, m_true, _ = _edge_image(0.7, (100, 100, 100), (108, 108, 108), noise=1.5, seed=2, v0=110.0)
    img[:, :, :] = np.where((np.arange(200)[:, None, None] < 95) & (img < 104), img - 60, img).astype(np.uint8)
    est = estimate_station_pose(img, None, StationSettings(), "default", view=_band_view())
    assert abs(est.tilt_deg - 0.7) < 0.05
    old = estimate_station_pose(img, None, StationSettings(edge_fit=False), "default", view=_band_view())
    assert abs(old.tilt_deg) < 0.1  # the column peaks alone measure the box


def test_with_a_lens_model_the_strip_is_fitted_through_the_ideal_pinhole():
    from screwdrive.perception.geometry import CameraIntrinsics

    lens = CameraIntrinsics(500.0, 500.0, 319.5, 239.5, 640, 480, (-0.3, 0.1, 0.0, 0.0, 0.0))
    m_true, c_true = -math.tan(math.radians(1.0)), 330.0  # off centre: the lens bends and turns it
    u, v = np.meshgrid(np.arange(640, dtype=float), np.arange(480, dtype=float))
    ideal = lens.undistort(np.column_stack([u.ravel(), v.ravel()]))
    phi = ndtr((ideal[:, 1] - (m_true * ideal[:, 0] + c_true)) / 1.0).reshape(480, 640)
    img = np.repeat((70 + 90 * phi)[:, :, None], 3, 2).astype(np.uint8)
    fit = fit_step_edge(img, (m_true + 0.003, c_true + 0.5), (60, 330), intrinsics=lens)
    assert fit is not None
    assert abs(math.degrees(math.atan(fit.m) - math.atan(m_true))) < 0.02
    raw = fit_step_edge(img, (m_true, c_true), (60, 330), half_width_px=8)
    assert raw is None or abs(math.degrees(math.atan(raw.m) - math.atan(m_true))) > 0.2


def _sliver_image(tilt_deg: float, gap_left: float, gap_right: float, noise: float = 1.5, seed: int = 2,
                  shape=(200, 600), v0: float = 100.3):
    """The near top edge of ``_edge_image`` with the part's top face showing as a wedge above it:
    a second, lighter step ``gap_left`` px above at the left end and ``gap_right`` at the right."""
    H, W = shape
    m = -math.tan(math.radians(tilt_deg))
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    near = v0 + m * (u - W / 2)
    far = near - (gap_left + (gap_right - gap_left) * u / (W - 1))
    wall, top, face = np.array([70.0, 72, 75]), np.array([150.0, 150, 140]), np.array([110.0, 105, 100])
    img = wall + (top - wall) * ndtr((v - far) / 1.0)[:, :, None] + (face - top) * ndtr((v - near) / 1.0)[:, :, None]
    img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), m, v0 - m * W / 2


def test_a_top_face_sliver_above_the_edge_is_modelled_not_averaged_in():
    img, m_true, c_true = _sliver_image(1.1, 6.0, 1.5)
    start = (m_true + 0.002, c_true - 0.5)
    one = fit_step_edge(img, start, (40, 560), two_steps=False)
    two = fit_step_edge(img, start, (40, 560))
    assert one is not None and two is not None
    err_one = abs(math.degrees(math.atan(one.m) - math.atan(m_true)))
    err_two = abs(math.degrees(math.atan(two.m) - math.atan(m_true)))
    assert err_one > 0.05  # one step across both edges is pulled along the wedge
    assert two.second_step and err_two < 0.02
    assert abs((two.m * 300 + two.c) - (m_true * 300 + c_true)) < 0.3  # the near edge, not the far one


def test_a_single_edge_keeps_the_single_step():
    img, m_true, c_true = _edge_image(0.7, (60, 62, 58), (150, 150, 150), noise=2.0, seed=3)
    fit = fit_step_edge(img, (m_true, c_true), (40, 560))
    assert fit is not None and not fit.second_step


@pytest.mark.parametrize("beyond", ["nothing", "another edge"])
def test_the_edge_is_followed_as_far_as_it_runs_and_no_further(beyond):
    from screwdrive.perception.evidence.edge_fit import edge_extent

    img, m_true, c_true = _edge_image(0.6, (80, 80, 80), (120, 120, 120), noise=3.0, seed=5)
    if beyond == "nothing":  # the part ends at u = 470: the wall goes on
        img[:, 470:] = img[20, 470:][None, :, :]
    else:  # something else, of the other polarity, goes on along the same line
        other, _, _ = _edge_image(0.6, (120, 120, 120), (80, 80, 80), noise=3.0, seed=6)
        img[:, 470:] = other[:, 470:]
    fit = fit_step_edge(img, (m_true, c_true), (200, 400))
    assert fit is not None
    u0, u1 = edge_extent(img, fit, (200, 400), (10, 590))
    assert u0 < 20 and 460 < u1 < 475
    wide = fit_step_edge(img, (fit.m, fit.c), (u0 + 4, u1 - 4))
    assert wide is not None and wide.slope_sigma_deg < 0.7 * fit.slope_sigma_deg
