"""Calibration (eqs. 10-12) and metrics (IoU, eqs. 13-25) against hand-computed values."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from screwdrive.perception import metrics
from screwdrive.perception.calibration import angular_offset, calibrate_camera_tcp
from screwdrive.perception.geometry import invert, make_pose, transform_points
from screwdrive.perception.part import max_misalignment_mm


def test_angular_offset_eq10():
    assert angular_offset([10.0, 12.0, 14.0], [9.0, 10.5, 13.5]) == pytest.approx((1 + 1.5 + 0.5) / 3)
    with pytest.raises(ValueError):
        angular_offset([], [])


def test_camera_tcp_lm_recovers_the_transform():
    rng = np.random.default_rng(0)
    F_H_C = make_pose(Rotation.from_euler("xyz", [2, -1, 90], degrees=True), (0.05, 0.01, 0.08))
    F_H_TCP = make_pose(Rotation.from_euler("xyz", [0, 0, 0.0], degrees=True), (0.0, 0.0, 0.20))
    TCP_H_C = invert(F_H_TCP) @ F_H_C
    p_c = rng.uniform(-0.05, 0.05, (12, 3)) + [0, 0, 0.2]
    p_tcp = transform_points(TCP_H_C, p_c) + rng.normal(0, 2e-6, (12, 3))
    F_H_C0 = F_H_C @ make_pose(Rotation.from_euler("xyz", [1, 1, -1], degrees=True), (0.002, -0.003, 0.001))
    cal = calibrate_camera_tcp(p_c, p_tcp, F_H_C0, F_H_TCP)
    assert cal.success and cal.rms_m < 1e-5
    est = invert(cal.F_H_TCP) @ cal.F_H_C
    assert np.allclose(est, TCP_H_C, atol=1e-4)
    assert np.allclose(cal.C_H_TCP, invert(cal.F_H_C) @ cal.F_H_TCP)  # eq. 11


def test_iou():
    a = np.zeros((10, 10), bool)
    b = np.zeros((10, 10), bool)
    a[0:4, 0:4] = True
    b[2:6, 2:6] = True
    assert metrics.mask_iou(a, b) == pytest.approx(4 / 28)
    assert metrics.box_iou((0, 0, 4, 4), (2, 2, 6, 6)) == pytest.approx(4 / 28)


def test_orientation_eqs_13_to_17():
    frames = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 0.2], [1, 0, 0.2], [0, 1, 0.2]]])
    mean = metrics.mean_marker_positions(frames)
    assert np.allclose(mean[:, 2], 0.1)
    n = metrics.plane_normal(np.array([1.0, 0, 0]), np.zeros(3), np.array([0.0, 1, 0]))  # (b-c) x (a-c)
    assert np.allclose(n, [0, 0, -1])
    n = np.array([np.sin(np.radians(10)), 0.0, np.cos(np.radians(10))])
    tx, ty = metrics.normal_angles(n)
    assert tx == pytest.approx(80.0) and ty == pytest.approx(90.0)
    assert metrics.angular_errors((80.5, 89.0), (tx, ty)) == pytest.approx((0.5, 1.0))


def test_local_frame_eqs_21_to_24():
    m7 = np.array([1.0, 2.0, 3.0])
    T = metrics.local_frame(m7 + [0, 2, 0], m7, m7 + [0, 0, 5])
    assert np.allclose(T[:3, 0], [0, 1, 0]) and np.allclose(T[:3, 3], m7)
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))
    assert np.allclose(metrics.to_local(T, m7 + [0, 2, 0]), [2, 0, 0])


def test_iso9283_eqs_18_to_20():
    pts = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]]) + [10, 0, 0]
    st = metrics.iso9283_position(pts, [9.0, 0, 0])
    assert st.accuracy == pytest.approx(1.0)
    assert st.d_mean == pytest.approx(1.0) and st.s_d == pytest.approx(0.0)
    assert st.repeatability == pytest.approx(1.0)
    pts2 = np.array([[0, 0, 0], [2.0, 0, 0], [0, 0, 0], [2.0, 0, 0], [1, 0, 0]])
    st2 = metrics.iso9283_position(pts2, [1, 0, 0])
    D = np.array([1, 1, 1, 1, 0.0])
    assert st2.repeatability == pytest.approx(D.mean() + 3 * D.std(ddof=1))


def test_eq25_delegates_to_part():
    assert metrics.max_allowable_misalignment(4.8, 4.0, 5.1) == pytest.approx(0.55)
    assert metrics.max_allowable_misalignment(4.5, 4.0) == max_misalignment_mm(4.5, 4.0)
