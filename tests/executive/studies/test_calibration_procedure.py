"""The joint camera + tool-tip calibration: the fit, its diagnostics, writing the cell without
losing its comments, and never leaving half a cell behind."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from screwdrive.behaviours.frames import LOOK_DOWN, turned_to_flange
from screwdrive.devices.cell import default_cell_path, read_cell_file
from screwdrive.executive.cli.main import main as cli_main
from screwdrive.executive.studies import calibrate as cc
from screwdrive.executive.studies import cell_edit
from screwdrive.perception.calibration import CONDITION_WARN, calibrate_camera_tcp_joint, touch_plan
from screwdrive.perception.geometry import compose, invert, make_pose, pose_from_euler


def _synthetic(plan, true_C, true_t, noise_m=0.0, seed=0):
    """Exact viewed-and-touched points for a plan (the twin's procedure without the twin)."""
    rng = np.random.default_rng(seed)
    pc, Tv, Tt = [], [], []
    for p in plan:
        p_B = np.r_[rng.uniform(-0.05, 0.05, 2), 0.1]
        R_C = Rotation.from_matrix(LOOK_DOWN) * Rotation.from_euler("xyz", [*p.view_tilt_deg, p.view_turn_deg],
                                                                     degrees=True)
        T_B_C = make_pose(R_C, p_B - R_C.apply([*np.asarray(p.view_offset_mm) / 1000, 0.25 + p.view_depth_mm / 1000]))
        T_B_F = compose(T_B_C, invert(true_C))
        R_Ft = Rotation.from_matrix(T_B_F[:3, :3]) * Rotation.from_euler("xyz", [*p.touch_tilt_deg, p.touch_turn_deg],
                                                                        degrees=True)
        Tt.append(make_pose(R_Ft, p_B - R_Ft.apply(true_t)))
        Tv.append(T_B_F)
        pc.append((invert(T_B_C) @ np.append(p_B, 1))[:3] + rng.normal(0, noise_m, 3))
    return np.array(pc), np.array(Tv), np.array(Tt)


NOM_C = pose_from_euler(0.0, 0.06, 0.03, 0, 0, 90, degrees=True)
NOM_T = np.array([0.0, -0.04, 0.20])
TRUE_C = compose(NOM_C, pose_from_euler(0.0002, -0.0001, 0.00015, 0.05, -0.03, 0.04, degrees=True))
TRUE_T = NOM_T + np.array([0.00012, -0.00007, 0.00005])


def test_joint_fit_recovers_camera_and_tip_from_turned_touches():
    pc, Tv, Tt = _synthetic(touch_plan(25), TRUE_C, TRUE_T)
    sol = calibrate_camera_tcp_joint(pc, Tv, Tt, NOM_C, NOM_T)
    assert sol.rms_m < 1e-9 and sol.well_conditioned
    np.testing.assert_allclose(sol.t_F_TCP, TRUE_T, atol=1e-9)
    np.testing.assert_allclose(sol.F_H_C, TRUE_C, atol=1e-9)


def test_touches_at_the_view_orientation_are_flagged_ill_conditioned():
    # eq. 12's gauge: with no turn or tilt at the touch, camera and tip translations only enter as
    # their difference; the fit must say so rather than return a confident split
    flat = [dataclasses.replace(p, touch_turn_deg=0.0, touch_tilt_deg=(0.0, 0.0)) for p in touch_plan(25)]
    pc, Tv, Tt = _synthetic(flat, TRUE_C, TRUE_T, noise_m=1e-5)
    sol = calibrate_camera_tcp_joint(pc, Tv, Tt, NOM_C, NOM_T)
    assert sol.condition > CONDITION_WARN and not sol.well_conditioned


def _joint_rows(pc, Tv, Tt):
    rows = []
    for a, v, t in zip(pc, Tv, Tt, strict=True):
        vals = np.r_[a * 1000, v[:3, 3] * 1000, Rotation.from_matrix(v[:3, :3]).as_rotvec(),
                     t[:3, 3] * 1000, Rotation.from_matrix(t[:3, :3]).as_rotvec()]
        rows.append(dict(zip(cc.JOINT_HEADER, vals, strict=True)))
    return rows


def _write_csv(path, rows):
    path.write_text(",".join(cc.JOINT_HEADER) + "\n"
                    + "".join(",".join(f"{r[h]:.6f}" for h in cc.JOINT_HEADER) + "\n" for r in rows))


def test_an_out_of_bound_point_is_named_and_the_cell_not_written(tmp_path, capsys):
    nominal = read_cell_file(default_cell_path()).calibration
    true_C = compose(nominal.T_F_C.T, pose_from_euler(0, 0, 0, 0.02, 0, 0, degrees=True))
    pc, Tv, Tt = _synthetic(touch_plan(12), true_C, nominal.T_F_TCP.T[:3, 3], noise_m=1e-5)
    pc[4] += [0.0, 0.0, 0.002]  # point 5 mis-seen by 2 mm
    rows = _joint_rows(pc, Tv, Tt)
    r = cc.fit_tcp_joint(rows)
    assert r["redo"] == [4] and any("point 5" in w and "re-touch" in w for w in r["warnings"])
    _write_csv(tmp_path / "s.csv", rows)
    out = tmp_path / "cell.yaml"
    assert cli_main(["calibrate", "tcp", str(tmp_path / "s.csv"), "--write-cell", str(out)]) == 1
    assert not out.exists() and "not written" in capsys.readouterr().out
    assert cli_main(["calibrate", "tcp", str(tmp_path / "s.csv"), "--write-cell", str(out), "--force"]) == 0
    assert out.exists()


CELL = """\
# my cell: the integrator's notes
name: mine
part: ../parts/assembly_object_1.yaml   # relative to this file
devices: {base: {type: sim}, arm: {type: sim}, screwdriver: {type: sim}, arm_camera: {type: sim},
          workstation: {type: sim}}
geometry:
  T_M_B: {xyz: [0.20, 0.0, 0.36], rpy_deg: [0, 0, 180]}
  goals:
    ws1: [11.4, 6.0, 0.0]
  markers:
    ws1: {dock_pose: [12.0, 6.0, 0.0], workstation: ws1}  # taught 2026-12-01
  home_q: [0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0]
# the calibration section, re-done every quarter
calibration:
  T_F_C: {xyz: [0.0, 0.06, 0.03], rpy_deg: [0, 0, 90]}  # camera mount
  T_F_TCP: {xyz: [0.0, -0.04, 0.20], rpy_deg: [0, 0, 0]}
  arm_camera: {width: 2448, height: 2048, fx: 3478.26, fy: 3478.26, cx: 1223.5, cy: 1023.5}
  T_B_WS: {xyz: [-0.432, -0.133, 0.108], rpy_deg: [0, 0, 0]}
  marker: ws1
  part_seat: {xyz: [0.0, 0.0, 0.06]}
  gripper: {xyz: [0.0, 0.0, 0.07]}
  stations:
    c1:
      eye: [0.50, 0.0, 0.085]
      target: [0.0, 0.0, 0.085]
      measures: roll
      intrinsics: {width: 1920, height: 1080, fx: 1360.0, fy: 1360.0, cx: 959.5, cy: 539.5}
      delta_cal_deg: 0.0  # eq. 10
"""


def _cell(tmp_path):
    d = tmp_path / "cells"
    d.mkdir()
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "assembly_object_1.yaml").write_text(
        (default_cell_path().parent.parent / "parts" / "assembly_object_1.yaml").read_text())
    p = d / "mine.yaml"
    p.write_text(CELL)
    return p


def test_write_cell_keeps_comments_and_relative_paths(tmp_path):
    src = _cell(tmp_path)
    T = pose_from_euler(0.0001, 0.0601, 0.0299, 0.01, -0.02, 90.03, degrees=True)
    tcp = {"F_H_C": T, "F_H_TCP": pose_from_euler(0.0001, -0.0401, 0.2002, 0, 0, 0, degrees=True)}
    cc.write_cell(str(src), src, tcp=tcp, angle={"c1": {"delta_cal_deg": 0.0312}})
    text = src.read_text()
    for comment in ("# my cell: the integrator's notes", "# relative to this file", "# taught 2026-12-01",
                    "# the calibration section, re-done every quarter", "# camera mount", "# eq. 10"):
        assert comment in text
    assert "part: ../parts/assembly_object_1.yaml" in text
    cf = read_cell_file(src)
    np.testing.assert_allclose(cf.calibration.T_F_C.T, T, atol=1e-6)
    assert cf.calibration.stations["c1"].delta_cal_deg == pytest.approx(0.0312)
    assert cf.geometry.twin_truth is not None  # a twin cell pins the truth it was calibrated against
    # written elsewhere: the relative path is rewritten, still relative, to the same file
    other = tmp_path / "elsewhere" / "deep" / "cal.yaml"
    cc.write_cell(str(src), other, angle={"c1": {"delta_cal_deg": 0.05}})
    assert "part: ../../parts/assembly_object_1.yaml  " in other.read_text()
    assert read_cell_file(other).calibration.stations["c1"].delta_cal_deg == pytest.approx(0.05)


def test_edit_adds_a_missing_key_and_refuses_block_leaves():
    text = "a:\n  b: 1  # keep\n  c: {x: 1}\n# tail\nd: 2\n"
    out = cell_edit.edit_values(text, {("a", "e"): {"k": [1, 2]}, ("a", "c", "y"): 3})
    assert "# keep" in out and "# tail" in out
    import yaml

    assert yaml.safe_load(out) == {"a": {"b": 1, "c": {"x": 1, "y": 3}, "e": {"k": [1, 2]}}, "d": 2}
    with pytest.raises(cell_edit.CellEditError, match="block"):
        cell_edit.edit_values("a:\n  - 1\n  - 2\n", {("a",): [3]})


def test_a_failed_write_leaves_the_old_cell_and_no_temporary(tmp_path, monkeypatch):
    src = _cell(tmp_path)
    before = src.read_text()

    def boom(a, b):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cell_edit.os, "replace", boom)
    with pytest.raises(OSError):
        cc.write_cell(str(src), src, angle={"c1": {"delta_cal_deg": 0.2}})
    assert src.read_text() == before
    assert sorted(os.listdir(src.parent)) == ["mine.yaml"]


def test_a_broken_stdout_pipe_still_leaves_a_whole_cell(tmp_path):
    # the reader of stdout is gone before the command writes a byte: the cell must be complete
    out = tmp_path / "cal.yaml"
    r_fd, w_fd = os.pipe()
    os.close(r_fd)
    proc = subprocess.run([sys.executable, "-m", "screwdrive.executive.cli.main", "calibrate", "tcp",
                           str(tmp_path / "s.csv"), "--simulate", "25", "--write-cell", str(out)],
                          stdout=w_fd, stderr=subprocess.PIPE, cwd=tmp_path, timeout=120)
    os.close(w_fd)
    assert proc.returncode == 0, proc.stderr.decode()
    assert b"Traceback" not in proc.stderr
    cf = read_cell_file(out)
    assert cf.geometry.twin_truth is not None and cf.calibration.T_F_C.xyz != (0.0, 0.06, 0.03)
    assert sorted(os.listdir(tmp_path)) == ["cal.yaml", "s.csv"]


def test_screwing_in_the_view_orientation_keeps_the_hole_and_the_flange_turn():
    T_F_C, T_F_TCP = NOM_C, make_pose(None, NOM_T)
    T_B_C = make_pose(Rotation.from_matrix(LOOK_DOWN) * Rotation.from_euler("xyz", [1.0, -0.5, 12.0], degrees=True),
                      (0.4, 0.1, 0.3))
    R_B_F = compose(T_B_C, invert(T_F_C))[:3, :3]
    # the hole target as the cycle builds it: the camera's axis (aligned to the part), x along the part's x
    target = make_pose(Rotation.from_matrix(T_B_C[:3, :3]) * Rotation.from_rotvec([0, 0, -0.2]), (0.42, 0.12, 0.05))
    t = turned_to_flange(target, R_B_F, T_F_TCP)
    np.testing.assert_allclose(t[:3, 3], target[:3, 3])
    np.testing.assert_allclose(t[:3, 2], target[:3, 2], atol=1e-12)  # the same tool axis
    R_flange_screw = compose(t, invert(T_F_TCP))[:3, :3]
    np.testing.assert_allclose(R_flange_screw, R_B_F, atol=1e-9)  # no turn between viewing and screwing


def test_ws_in_base_follows_the_reported_dock_in_the_plane_only():
    from screwdrive.behaviours.frames import flattened, planar, tilt_and_yaw, ws_in_base_docked

    T_M_B = pose_from_euler(0.2, 0.0, 0.36, 0, 0, 180, degrees=True)
    T_B_WS = pose_from_euler(-0.432, -0.133, 0.108, 0, 0, 0, degrees=True)
    nominal = planar(12.0, 6.0, 0.0)
    # docked 0.5 deg turned and 2 mm off, on a floor tilted 0.2 deg (which a base's 2D localisation cannot report)
    reported = compose(planar(12.002, 6.0, 0.5), pose_from_euler(0, 0, 0, 0.2, 0, 0, degrees=True))
    np.testing.assert_allclose(flattened(reported), planar(12.002, 6.0, 0.5), atol=1e-12)
    T = ws_in_base_docked(T_B_WS, T_M_B, nominal, reported)
    roll, pitch, yaw = tilt_and_yaw(T)
    assert yaw == pytest.approx(-0.5, abs=1e-9) and roll == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(ws_in_base_docked(T_B_WS, T_M_B, nominal, nominal), T_B_WS, atol=1e-12)


@pytest.mark.slow  # one whole cycle on the twin with the measurement chain (~5 s idle)
def test_a_cycle_checks_the_station_tilt_against_the_arm_and_removes_the_yaw_coupling(tmp_path):
    from screwdrive.executive.studies import campaign

    cell = tmp_path / "cell.yaml"
    src = default_cell_path()
    text = cell_edit.edit_values(src.read_text(), {**cell_edit.rebased_paths(src.read_text(), src, cell),
                                                   ("calibration", "stations", "c2", "yaw_coupling"): 0.05})
    cell.write_text(text)
    c = campaign.measure_cycle(campaign.CycleSpec(str(default_cell_path().parent.parent / "assembly_object_1.yaml"),
                                                  seed=2, cell=str(cell)))
    assert c["station_check_ok"] is True
    est, ref, arm, true = (np.array(c[k]) for k in ("tilt_est", "tilt_refined_part", "tilt_arm", "tilt_true"))
    assert ref[0] == pytest.approx(est[0])  # c1 has no coupling in this cell
    assert ref[1] != pytest.approx(est[1], abs=1e-4)  # c2's is removed at the registered yaw
    assert np.all(np.abs(arm - true) < 0.3)  # the arm's plane, within the floor's slope
