"""Station estimates that know when they are wrong: twin images that must not give ``ok``.

Rendered through the default cell's calibrated station camera c1 with the part seated nominally
(small placement offsets), then made wrong: another part, no part, half the edge hidden, and
exposures far outside what the camera's auto-exposure does. Each must be ``failed`` or ``suspect``
with a reason, never ``ok``; the unspoilt image must be ``ok`` and accurate, so the gates are not
simply refusing everything."""

from functools import lru_cache

import numpy as np
import pytest

from screwdrive.devices.cell import default_cell_path, read_cell_file
from screwdrive.devices.sim.looks import get_look
from screwdrive.devices.sim.render import StationRenderOptions, render_station_view
from screwdrive.perception.evidence.gates import StationLimits, check_cameras
from screwdrive.perception.geometry import compose, invert, pose_from_euler
from screwdrive.perception.part import load_part
from screwdrive.perception.station import estimate_for_camera
from screwdrive.trees import trees_root

CAM = "c1"


@lru_cache(maxsize=1)
def _cal():
    return read_cell_file(default_cell_path()).calibration


def _part(name: str):
    return load_part(trees_root() / "parts" / f"{name}.yaml")


def _render(part_name: str, *, seed: int = 3, exposure: float = 1.0, look: str = "paper", away: bool = False,
            placement=(0.001, -0.002, 0.5, 1.2, -0.8, 0.7)):
    cal = _cal()
    part = _part(part_name)
    T_C_WS = invert(cal.stations[CAM].T_WS_C)
    x, y, z, r, p, w = placement
    T_WS_P = compose(cal.T_WS_P_nominal(part), pose_from_euler(x, y, z / 1000, r, p, w, degrees=True))
    if away:  # an empty gripper: the part is 3 m to the side, out of view
        T_WS_P = compose(pose_from_euler(0.0, 3.0, 0.0, 0, 0, 0), T_WS_P)
    opts = StationRenderOptions(T_C_G=compose(T_C_WS, cal.gripper.T), look=get_look(look), exposure_gain=exposure)
    return render_station_view(part, compose(T_C_WS, T_WS_P), cal.stations[CAM].intrinsics.intrinsics,
                               np.random.default_rng(seed), opts)


def _estimate(image, part_name: str = "assembly_object_1", detector=None, method: str = "default"):
    return estimate_for_camera(image, _cal(), CAM, _part(part_name), detector, method, delta_cal_deg=0.0)


def _not_ok(est):
    assert est.status in ("failed", "suspect"), (est.status, est.tilt_deg, est.measures)
    assert est.message and est.reasons


def test_the_unspoilt_image_is_ok_and_accurate():
    r = _render("assembly_object_1")
    est = _estimate(r.image)
    assert est.status == "ok", est.message
    assert abs(est.tilt_deg - r.truth.tilt_deg) < 0.05


def test_wrong_part_is_not_ok():
    est = _estimate(_render("assembly_object_2").image, "assembly_object_1")
    _not_ok(est)


def test_empty_gripper_is_not_ok():
    _not_ok(_estimate(_render("assembly_object_1", away=True).image))


def test_half_occluded_edge_is_not_ok():
    r = _render("assembly_object_1")
    img = r.image.copy()
    x0, y0, x1, _ = r.truth.box
    img[y0 - 60:y0 + 40, x0 - 20:(x0 + x1) // 2] = (96, 92, 90)  # a board in front of the left half
    est = _estimate(img)
    _not_ok(est)
    assert any("cover" in m for m in est.reasons)


@pytest.mark.parametrize("gain", [6.0, 0.06])
def test_badly_exposed_images_are_not_ok(gain):
    _not_ok(_estimate(_render("assembly_object_1", exposure=gain).image))


@pytest.mark.parametrize("gain", [0.06, 0.1])
def test_an_underexposed_image_is_called_underexposed(gain):
    # a tenth of the light still leaves a straight edge to fit, but not one to trust
    est = _estimate(_render("assembly_object_1", exposure=gain).image)
    _not_ok(est)
    assert any(m.startswith("underexposed") for m in est.reasons)


class _Fixed:
    """A detector that always answers the same detection (a model that is sure and wrong)."""

    def __init__(self, label, box, shape):
        from screwdrive.perception.detector import Detection

        mask = np.zeros(shape, bool)
        mask[box[1]:box[3], box[0]:box[2]] = True
        self.d = Detection(label, 0.9, tuple(float(v) for v in box), mask)

    def detect(self, image):
        return [self.d]


def test_a_model_boxing_empty_background_is_not_ok():
    r = _render("assembly_object_1")
    est = _estimate(r.image, detector=_Fixed("assembly_object_1", (100, 100, 420, 200), r.image.shape[:2]))
    _not_ok(est)
    assert any("outside where the camera model" in m for m in est.reasons)


def test_a_label_that_is_not_the_variant_is_not_ok():
    r = _render("assembly_object_1")
    x0, y0, x1, y1 = r.truth.box
    est = _estimate(r.image, detector=_Fixed("assembly_object_2", (x0, y0, x1 + 1, y1 + 1), r.image.shape[:2]))
    _not_ok(est)
    assert any("not the variant's part" in m for m in est.reasons)


def test_cameras_that_disagree_are_suspect():
    lim = StationLimits()
    assert check_cameras({"c1": 100.0, "c2": 100.5}, {"c1": "a", "c2": "a"}, lim).status == "ok"
    rep = check_cameras({"c1": 100.0, "c2": 109.0}, {"c1": "a", "c2": "b"}, lim, (97.0, 103.0), 104.5)
    assert rep.status == "suspect" and len(rep.reasons) == 3
