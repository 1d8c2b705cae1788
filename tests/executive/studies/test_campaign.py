"""Campaign metrics against hand values, calibration round trips, a small campaign."""

from __future__ import annotations

import json

import numpy as np
import pytest

from screwdrive.executive.cli.main import main as cli_main
from screwdrive.executive.studies import calibrate as campaign_calibrate
from screwdrive.executive.studies import campaign
from screwdrive.perception.geometry import pose_from_euler
from screwdrive.perception.part import load_part
from screwdrive.trees import trees_root

PART = load_part(trees_root() / "parts" / "assembly_object_1.yaml")
TREE = str(trees_root() / "assembly_object_1.yaml")


def test_true_tilt_follows_eqs_14_to_16():
    T = pose_from_euler(0, 0, 0.1, 1.5, 0.0, 0.0, degrees=True)
    roll, pitch = campaign.true_tilt_deg(T, PART)
    assert roll == pytest.approx(1.5, abs=1e-9) and pitch == pytest.approx(0.0, abs=1e-9)
    roll, pitch = campaign.true_tilt_deg(pose_from_euler(0, 0, 0, 0.0, -2.0, 0.0, degrees=True), PART)
    assert roll == pytest.approx(0.0, abs=1e-9) and pitch == pytest.approx(-2.0, abs=1e-9)


def test_local_frame_is_rigid_with_the_part():
    tip = np.array([-60.1, -35.0, -0.5])
    ref = np.array([-60.0, -35.0, -0.5])
    for T in (np.eye(4), pose_from_euler(0.3, -0.2, 0.1, 2.0, -1.0, 30.0, degrees=True)):
        a, r = campaign.local_positions(T, PART, tip, ref)
        assert np.linalg.norm(a - r) == pytest.approx(0.1, abs=1e-9)  # distances survive the frame change
        assert a[0] - r[0] == pytest.approx(-0.1, abs=1e-9)  # local x = part x (eq. 21)


def _fake_cycle(seed, pts):
    return {"seed": seed, "method": "default", "status": "success", "time_s": 70.0 + seed, "holes_ok": 8, "holes": 8,
            "iou": {"c1": 0.9 + 0.01 * seed}, "tilt_true": [1.0, -1.0], "tilt_est": [1.0 + 0.01 * seed, -1.02],
            "station_branch_s": 0.2, "parallel_saving_s": 0.2, "double_screws": 0,
            "attempts": [{"hole": "1", "ok": True, "code": "OK", "local_mm": list(p), "ref_mm": [0.0, 0.0, 0.0],
                          "lateral_mm": 0.1, "tilt_deg": 0.0} for p in pts]}


def test_aggregate_iso9283_by_hand():
    # attained (1,0,0), (3,0,0): barycentre (2,0,0) -> accuracy 2; D = 1, 1 -> r = 1 + 3*0 = 1
    cycles = [_fake_cycle(0, [(1.0, 0.0, 0.0)]), _fake_cycle(1, [(3.0, 0.0, 0.0)])]
    rep = campaign.aggregate(cycles, PART)
    h1 = rep["per_hole"][0]
    assert h1["accuracy_mm"] == pytest.approx(2.0) and h1["repeatability_mm"] == pytest.approx(1.0)
    assert rep["insertions"] == 2 and rep["successes"] == 2
    assert rep["tilt_error_deg"]["x"]["mean"] == pytest.approx(0.005)
    assert rep["tilt_error_deg"]["y"]["mean"] == pytest.approx(0.02)
    assert rep["iou"]["c1"]["mean"] == pytest.approx(0.905)
    assert rep["cycle_time_s"]["mean"] == pytest.approx(70.5)


def test_capability_by_hand():
    atts = [{"lateral_mm": v, "tilt_deg": 0.0} for v in (0.1, 0.3, 0.5, 0.7)]
    rows = campaign.capability(atts, ["M4"], ["fine", "coarse"], PART, 2.0, chamfer="none")
    fine, coarse = rows
    assert fine["allowance_mm"] == pytest.approx(0.15) and fine["success"] == pytest.approx(0.25)
    assert coarse["allowance_mm"] == pytest.approx(0.4) and coarse["success"] == pytest.approx(0.5)


def test_calibrate_angle_recovers_offset(tmp_path):
    rng = np.random.default_rng(1)
    ws = rng.uniform(-3, 3, 20)
    rows = [{"camera": "c1", "alpha_ws_deg": a, "alpha_cam_deg": a - 0.25} for a in ws]
    res = campaign_calibrate.fit_angle(rows)
    assert res["c1"]["delta_cal_deg"] == pytest.approx(0.25, abs=1e-12)
    csv = tmp_path / "a.csv"
    csv.write_text("camera,alpha_ws_deg,alpha_cam_deg\n" + "".join(f"c1,{a},{a - 0.25}\n" for a in ws))
    cell = tmp_path / "cell.yaml"
    assert cli_main(["calibrate", "angle", str(csv), "--write-cell", str(cell)]) == 0
    from screwdrive.devices.cell import read_cell_file

    assert read_cell_file(cell).calibration.stations["c1"].delta_cal_deg == pytest.approx(0.25)


def test_calibrate_tcp_recovers_known_transform(tmp_path):
    from screwdrive.devices.cell import default_cell_path, read_cell_file

    cf = read_cell_file(default_cell_path())
    F_C, F_TCP = cf.calibration.T_F_C.T, cf.calibration.T_F_TCP.T
    err = pose_from_euler(0.0004, -0.0003, 0.0002, 0.1, -0.05, 0.08, degrees=True)
    true_C = F_C @ err  # the camera is off its CAD pose
    rng = np.random.default_rng(3)
    pc = np.c_[rng.uniform(-0.05, 0.05, (15, 2)), rng.uniform(0.22, 0.28, 15)]
    P = np.linalg.inv(F_TCP) @ true_C
    pt = pc @ P[:3, :3].T + P[:3, 3]
    rows = [dict(zip(campaign_calibrate.TCP_HEADER, np.r_[a, b] * 1000, strict=True))
            for a, b in zip(pc, pt, strict=True)]
    r = campaign_calibrate.fit_tcp(rows)
    assert r["rms_mm"] < 1e-6
    assert np.allclose(r["F_H_C"], true_C, atol=1e-8) and np.allclose(r["F_H_TCP"], F_TCP)


def test_bad_input_exits_2(tmp_path):
    assert cli_main(["campaign", str(tmp_path / "nope.yaml"), "--out", str(tmp_path)]) == 2
    assert cli_main(["capability", TREE, "--screws", "M7", "--out", str(tmp_path)]) == 2
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    assert cli_main(["calibrate", "tcp", str(tmp_path / "x.csv")]) == 2


def test_small_campaign_two_jobs_writes_the_report(tmp_path):
    out = tmp_path / "c"
    assert cli_main(["campaign", TREE, "--cycles", "4", "--jobs", "2", "--out", str(out), "--quiet"]) == 0
    rep = json.loads((out / "report.json").read_text())
    for k in ("cycles", "insertions", "successes", "per_hole", "tilt_error_deg", "iou", "cycle_time_s"):
        assert k in rep
    assert rep["cycles"] == 4 and rep["insertions"] >= 32 and rep["successes"] == 32
    assert {h["id"] for h in rep["per_hole"]} == {h.id for h in PART.holes}
    assert all(h["accuracy_mm"] is not None and h["repeatability_mm"] is not None for h in rep["per_hole"])
    assert set(rep["tilt_error_deg"]) == {"x", "y"} and set(rep["iou"]) == {"c1", "c2"}
    assert (out / "report.md").exists() and (out / "fig8_repeatability.png").exists()
    assert cli_main(["capability", TREE, "--from-campaign", str(out), "--out", str(tmp_path / "k")]) == 0
    cap = json.loads((tmp_path / "k" / "capability.json").read_text())
    assert len(cap["rows"]) == 15


def test_without_out_the_campaign_goes_under_runs(tmp_path, monkeypatch, capsys):
    """The issue's own command has no --out: the report lands beside the runs, and says where."""
    monkeypatch.chdir(tmp_path)
    assert cli_main(["campaign", TREE, "--cycles", "2", "--quiet"]) == 0
    made = list((tmp_path / "runs").glob("campaign-assembly_object_1-*"))
    assert len(made) == 1 and (made[0] / "report.md").is_file()
    assert str(made[0].relative_to(tmp_path)) in capsys.readouterr().out
