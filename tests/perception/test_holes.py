"""Hole detection: sub-pixel centres on synthetic plates."""

import numpy as np
import pytest

from screwdrive.perception.holes import HoleDetectionError, detect_holes
from screwdrive.perception.part import load_part
from screwdrive.trees import trees_root
from tests.support.synth import hole_plate, pattern_to_image

PART = load_part(trees_root() / "parts/assembly_object_1.yaml")


def _plate(seed, rot=12.0, w=1224, h=1024, scale=6.0, r=15.3):
    rng = np.random.default_rng(seed)
    c = pattern_to_image(PART.holes_mm()[:, :2], scale, rot, (w / 2 + rng.uniform(-20, 20), h / 2 + 3.3))
    return hole_plate(w, h, c, r, rng), c


def _errors(dets, truth):
    c = dets.centres()
    return np.array([np.hypot(*(c - t).T).min() for t in truth])


def test_default_centres_are_sub_pixel():
    errs = []
    for seed in range(3):
        img, truth = _plate(seed)
        d = detect_holes(img, PART, "default")
        assert len(d) == len(truth)
        errs.append(_errors(d, truth))
    assert np.sqrt(np.mean(np.concatenate(errs) ** 2)) < 0.06


def test_paper_chain_finds_the_holes_to_a_pixel():
    img, truth = _plate(5)
    d = detect_holes(img, PART, "paper")
    e = _errors(d, truth)
    assert len(d) == len(truth) and e.max() < 2.0


def test_radius_estimated_and_bgr_accepted():
    img, truth = _plate(7)
    d = detect_holes(np.dstack([img] * 3), PART, "default")
    assert d.radius_px == pytest.approx(15.3, rel=0.15)
    assert len(d) == 8


def test_blank_image_finds_nothing():
    d = detect_holes(np.full((200, 300), 180, np.uint8), PART, "default")
    assert len(d) == 0 and d.message


@pytest.mark.parametrize("bad", [np.zeros((0, 0), np.uint8), np.zeros((5, 5, 7), np.uint8),
                                 np.zeros((8, 8), np.uint8)])
def test_bad_images_raise(bad):
    with pytest.raises(HoleDetectionError):
        detect_holes(bad, PART, "default")
