"""Station edge, line fit and tilt on synthetic boxes."""

import numpy as np
import pytest

from screwdrive.perception.station import StationSettings, estimate_station_pose, fit_line_robust
from tests.support.synth import station_box


class _Truth:
    """A detector that returns the synthetic truth."""

    def __init__(self, mask, box):
        from screwdrive.perception.detector import Detection

        self.d = Detection("box", 1.0, box, mask)

    def detect(self, image):
        return [self.d]


@pytest.mark.parametrize("tilt", [-2.5, 0.7, 3.0])
def test_default_tilt_is_accurate_despite_glints(tilt):
    img, mask, box, (m, c) = station_box(960, 540, tilt, 250.3, np.random.default_rng(1), glints=12)
    est = estimate_station_pose(img, _Truth(mask, box), method="default")
    assert est.status == "ok"
    assert est.tilt_deg == pytest.approx(tilt, abs=0.02)
    xc = 0.5 * (box[0] + box[2])
    assert est.edge_y_px == pytest.approx(m * xc + c, abs=0.2)


def test_paper_tilt_on_a_clean_box_and_height_formula():
    img, mask, box, _ = station_box(960, 540, 1.5, 250.0, np.random.default_rng(2), clutter=0)
    s = StationSettings(delta_cal_deg=0.5, k1=0.2, k2=10.0, y_ref=300.0)
    est = estimate_station_pose(img, _Truth(mask, box), s, method="paper")
    assert est.tilt_deg == pytest.approx(1.5, abs=0.1)
    assert est.theta_cal_deg == pytest.approx(est.tilt_deg + 0.5)
    assert est.height_mm == pytest.approx(0.2 * (300.0 - est.edge_y_px) + 10.0)


def test_classical_segmenter_finds_the_box():
    img, mask, box, _ = station_box(960, 540, -1.0, 250.0, np.random.default_rng(3), clutter=0)
    est = estimate_station_pose(img, None, method="default")
    assert est.status == "ok" and est.tilt_deg == pytest.approx(-1.0, abs=0.05)


def test_nothing_to_find_fails_cleanly():
    est = estimate_station_pose(np.zeros((200, 300, 3), np.uint8), None)
    assert est.status == "failed" and est.message


def test_ransac_ignores_outliers():
    rng = np.random.default_rng(0)
    x = np.arange(500.0)
    y = 0.01 * x + 3 + rng.normal(0, 0.1, x.size)
    y[::10] += rng.uniform(5, 30, y[::10].size)
    m, c, inl = fit_line_robust(np.column_stack([x, y]))
    assert m == pytest.approx(0.01, abs=2e-4) and (~inl).sum() >= 45
