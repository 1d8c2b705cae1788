"""The touch-up's local accuracy map (fit, refusal, the cell file, the screw targets) and the
refined station tilt in the reference's convention."""

from __future__ import annotations

import numpy as np
import pytest

from screwdrive.behaviours.frames import normal_tilt_deg, part_in_ws, pre_corrected
from screwdrive.devices.cell import AccuracyMapSpec, default_cell_path, read_cell_file
from screwdrive.executive.cli.main import main as cli_main
from screwdrive.executive.studies import calibrate as cc
from screwdrive.executive.studies import cell_edit
from screwdrive.executive.studies.campaign import true_tilt_deg
from screwdrive.perception.calibration import fit_local_accuracy
from screwdrive.perception.part import load_part

PARTS = default_cell_path().parent.parent / "parts"
G = np.array([[0.0008, 0.0015, 0.0], [-0.0005, 0.0001, 0.0], [-0.0009, 0.0011, 0.0]])  # m per m
B = np.array([-2e-5, 1e-5, 3e-5])
P0 = np.array([-0.432, -0.133, 0.208])


def _grid(n_x=6, n_y=4, z=0.0):
    x, y = np.meshgrid(np.linspace(-0.06, 0.06, n_x), np.linspace(-0.035, 0.035, n_y))
    return P0 + np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]


def test_the_fit_recovers_an_affine_error_over_a_plane_of_touches():
    rng = np.random.default_rng(1)
    P = _grid()
    E = B + (P - P0) @ G.T + rng.normal(0, 2e-5, P.shape)
    m = fit_local_accuracy(P, E)
    assert m.directions == 2 and m.condition < 2
    for p in P:  # the fitted error where it screws, within the noise the leverage allows
        assert np.linalg.norm(m.error_m(p) - (B + G @ (p - P0))) < 4 * m.sigma_m + 1e-9
    assert m.rms_m == pytest.approx(np.sqrt(3) * 2e-5, rel=0.35)
    assert np.allclose(m.gradient @ [0, 0, 1], 0)  # nothing fitted along the plane's normal


def test_the_fit_refuses_touches_along_a_line_or_too_few():
    line = P0 + np.c_[np.linspace(-0.06, 0.06, 8), np.zeros(8), np.zeros(8)]
    with pytest.raises(ValueError, match="1 direction"):
        fit_local_accuracy(line, np.zeros((8, 3)))
    with pytest.raises(ValueError, match="at least 5 touches"):
        fit_local_accuracy(_grid()[:4], np.zeros((4, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        fit_local_accuracy(_grid(), np.full((24, 3), np.nan))


def test_the_cell_map_holds_its_edge_value_beyond_the_touched_box():
    spec = AccuracyMapSpec(origin_m=(0.0, 0.0, 0.0), offset_mm=(0.01, 0.0, 0.0),
                           gradient=((0.002, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                           lo_m=(-0.05, -0.05, 0.0), hi_m=(0.05, 0.05, 0.0), margin_m=0.01)
    assert spec.error_m([0.03, 0, 0])[0] == pytest.approx(1e-5 + 0.002 * 0.03)
    assert spec.error_m([0.5, 0, 0])[0] == pytest.approx(1e-5 + 0.002 * 0.06)
    T = pre_corrected(np.eye(4), spec.error_m([0.03, 0, 0]))
    assert T[0, 3] == pytest.approx(-(1e-5 + 0.002 * 0.03)) and np.allclose(T[:3, :3], np.eye(3))


def _cell(tmp_path):
    src = default_cell_path()
    dst = tmp_path / "cell.yaml"
    dst.write_text(cell_edit.edit_values(src.read_text(), cell_edit.rebased_paths(src.read_text(), src, dst)))
    return dst


def test_touchup_on_the_twin_writes_the_map_into_the_cell_keeping_its_comments(tmp_path, capsys):
    cell = _cell(tmp_path)
    rc = cli_main(["calibrate", "touchup", str(tmp_path / "t.csv"), "--simulate", "16", "--cell", str(cell),
                   "--write-cell", str(cell)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "local accuracy map from 16 touches over 2 directions" in out
    text = cell.read_text()
    assert "# Arm camera 60 mm off the flange axis" in text and "accuracy_map: {" in text
    m = read_cell_file(cell).calibration.accuracy_map
    assert m is not None and m.n == 16 and m.tool_turn == "view"
    r = cc.fit_touchup(cc.read_csv(tmp_path / "t.csv", cc.JOINT_HEADER), str(cell))
    np.testing.assert_allclose(m.offset_mm, r["map"].offset_m * 1000, atol=1e-5)  # read back as fitted
    # the same touches along one row of holes only: refused, exit 2, the cell untouched
    rows = (tmp_path / "t.csv").read_text().splitlines()
    (tmp_path / "row.csv").write_text("\n".join([rows[0], *rows[1:5] * 2]) + "\n")  # holes 1-4: one line
    rc = cli_main(["calibrate", "touchup", str(tmp_path / "row.csv"), "--cell", str(cell),
                   "--write-cell", str(cell)])
    assert rc == 2 and "touch-up refused" in capsys.readouterr().err
    assert cell.read_text() == text


@pytest.mark.parametrize("yaw", [0.0, 2.0, -1.5])
def test_the_refined_tilt_is_expressed_as_the_reference_measures_a_plane(yaw):
    part = load_part(PARTS / "assembly_object_1.yaml")
    for roll, pitch in ((2.0, -1.0), (-3.0, 2.5)):
        T = part_in_ws(roll, pitch, 100.0, (0.0, 0.0), yaw)
        np.testing.assert_allclose(normal_tilt_deg(roll, pitch, yaw), true_tilt_deg(T, part), atol=1e-9)
    if yaw:  # the part's own roll and pitch are not what three points on it give in WS
        assert abs(normal_tilt_deg(-3.0, 2.5, yaw)[1] - 2.5) > 0.05


@pytest.mark.slow  # two whole cycles on the twin (~6 s idle)
def test_a_cycle_commands_each_screw_target_against_the_map(tmp_path):
    from screwdrive.executive.studies import campaign

    plain = _cell(tmp_path)
    mapped = tmp_path / "mapped.yaml"
    # a map that says the arm lands 0.3 mm off along base +x everywhere: the tip must land 0.3 mm
    # the other way from where it lands without it
    acc = {"origin_m": [-0.432, -0.133, 0.2], "offset_mm": [0.3, 0.0, 0.0], "gradient": [[0, 0, 0]] * 3,
           "lo_m": [-0.6, -0.3, 0.1], "hi_m": [-0.3, 0.0, 0.3]}
    mapped.write_text(cell_edit.edit_values(plain.read_text(), {("calibration", "accuracy_map"): acc}))
    tree = str(default_cell_path().parent.parent / "assembly_object_1.yaml")
    tips = []
    for cell in (plain, mapped):
        c = campaign.measure_cycle(campaign.CycleSpec(tree, seed=3, cell=str(cell)))
        tips.append({a["hole"]: np.array(a["local_mm"]) for a in c["attempts"] if a["ok"]})
    assert tips[0].keys() == tips[1].keys() and len(tips[0]) == 8
    shift = np.array([tips[1][h] - tips[0][h] for h in tips[0]])
    assert np.allclose(np.linalg.norm(shift, axis=1), 0.3, atol=0.08)  # the arm's repeatability between runs


@pytest.mark.parametrize("edit, expected", [
    (("offset_mm: [0.0", "offset_mm: [.nan"), "expected a finite number"),
    (("hi_m: [0.1", "hi_m: [-0.2"), "hi_m ([-0.2, 0.1, 0.3]) must be >= lo_m"),
])
def test_a_bad_accuracy_map_in_the_cell_file_is_a_clear_error(tmp_path, edit, expected):
    from screwdrive.spec.schema import SpecError

    cell = _cell(tmp_path)
    text = cell.read_text().replace(
        "calibration:\n", "calibration:\n  accuracy_map: {origin_m: [0.0, 0.0, 0.2], offset_mm: [0.0, 0.0, 0.0], "
        "gradient: [[0, 0, 0], [0, 0, 0], [0, 0, 0]], lo_m: [-0.1, -0.1, 0.1], hi_m: [0.1, 0.1, 0.3]}\n", 1)
    assert "accuracy_map" in text
    cell.write_text(text.replace(*edit))
    with pytest.raises(SpecError) as e:
        read_cell_file(cell)
    assert expected in str(e.value) and "cell.yaml:" in str(e.value)
