"""Crash and resume: the twin's state survives a SIGKILL (--sim-state), a resumed cycle
never screws a hole twice, nothing is lost from the journal. Default: a short seeded torture and
the journal crash points that found bugs; --run-slow: the long torture (>= 30 random kills)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from screwdrive.executive.cli.main import main
from screwdrive.executive.studies.torture import check, torture

RUN = ["run", "assembly_object_1", "--no-trace", "--json", "--quiet"]


def _child(tmp, *extra, crash=None, kill_at=None):
    cmd = [sys.executable, "-m", "screwdrive.executive.studies.torture", "child"]
    cmd += ["--crash-after", crash] if crash else []
    cmd += ["--kill-at-sim-time", str(kill_at)] if kill_at is not None else []
    cmd += ["--", *RUN, "--journal", str(tmp / "j.sqlite"), "--sim-state", str(tmp / "s.json"), "--resume",
            "--out", str(tmp / "o"), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def test_kill_after_the_result_commit_does_not_screw_the_hole_again(tmp_path):
    """Bug found by the torture: the attempt's result and the hole's verdict were two commits; a
    SIGKILL between them left hole 1 without a verdict and the resumed run screwed it again."""
    assert _child(tmp_path, crash="finish_attempt:1").returncode == -9
    r = _child(tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["double_screws"] == 0 and [h["result"] for h in out["holes"]] == ["ok"] * 8
    bad, facts = check(tmp_path / "j.sqlite", tmp_path / "s.json")
    assert not bad and facts["1"]["attempts"] == 1


def test_killed_between_the_attempt_commit_and_the_start_is_screwed_once(tmp_path):
    """Killed after "attempt started" was committed but before the screwdriver got its start: the
    controller's persistent result counter has not moved, so the rundown never started; the
    resumed run records NOT_STARTED and screws the hole exactly once (no operator needed)."""
    assert _child(tmp_path, crash="start_attempt:1").returncode == -9
    r = _child(tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["double_screws"] == 0 and out["holes"][0]["result"] == "ok" and out["holes"][0]["attempts"] == 2
    bad, facts = check(tmp_path / "j.sqlite", tmp_path / "s.json")
    assert not bad and facts["1"]["ok_tightenings"] == 1


def test_sim_state_restores_the_world_and_a_finished_cycle_stays_finished(tmp_path):
    r = _child(tmp_path)
    assert r.returncode == 0
    state = json.loads((tmp_path / "s.json").read_text())
    assert sorted(state["world"]["screwed"]) == [str(i) for i in range(1, 9)]
    assert state["screwdriver"]["seq"] == 8 and state["base"]["docked"] == "ws1"


def test_kill_mid_tightening_then_resume_rechecks_instead_of_refusing(tmp_path):
    """Bug found by the torture: killed while hole 3 was being tightened, the twin's controller
    finished the rundown (a screw head is no hole), and the resumed run's registration refused
    because hole 3 "was not seen", so the cycle could never finish. A hole with an interrupted
    attempt is now exempt from the visibility check and settled by the re-check in `screw`."""
    assert _child(tmp_path, "--seed", "0", kill_at=48.0).returncode == -9  # mid-tightening of hole 3
    r = _child(tmp_path, "--seed", "0")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["double_screws"] == 0 and [h["result"] for h in out["holes"]] == ["ok"] * 8
    assert out["holes"][2]["attempts"] == 1  # the interrupted rundown itself was recorded, not redone
    bad, facts = check(tmp_path / "j.sqlite", tmp_path / "s.json")
    assert not bad


def test_short_seeded_torture(tmp_path):
    # paced (~7 s a cycle) so that the kills land inside the cycle whatever the machine's speed: an
    # unpaced cycle takes under a second, and then the first resumed run may simply finish
    rep = torture(kills=6, rng=11, journal_points=2, workdir=tmp_path / "t", cycle_wall_s=8.0, tick_sleep=0.005)
    assert rep.ok, rep.violations
    # the two journal-point kills are deterministic; how many random wall-delay kills land before
    # the cycle finishes still depends on the machine's speed
    assert len(rep.kills) >= 3


@pytest.mark.slow
def test_long_torture(tmp_path):
    rep = torture(kills=30, rng=7, journal_points=3, workdir=tmp_path / "t", tick_sleep=0.015)  # ~21 s cycle
    assert rep.ok, rep.violations
    assert len(rep.kills) >= 30


def test_resume_refuses_another_variant_and_a_corrupt_journal(tmp_path, capsys):
    j = tmp_path / "j.sqlite"
    assert main(["run", "demo", "--journal", str(j), "--no-trace", "--quiet", "--out", str(tmp_path / "o")]) in (0, 1)
    capsys.readouterr()
    assert main([*RUN, "--journal", str(j), "--resume", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "refusing to resume another variant" in err and "Traceback" not in err
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"SQLite format 3\x00" + b"\xff" * 5000)
    assert main([*RUN, "--journal", str(bad), "--resume", "--out", str(tmp_path / "o")]) == 2
    assert "not a usable journal" in capsys.readouterr().err


@pytest.mark.parametrize("content", ["{not json", '{"format": "other"}', '{"format": "screwdrive-sim-state"}'])
def test_bad_sim_state_is_refused_with_exit_2(tmp_path, capsys, content):
    s = tmp_path / "s.json"
    s.write_text(content)
    assert main([*RUN, "--sim-state", str(s), "--out", str(tmp_path / "o"), "--journal", ":memory:"]) == 2
    err = capsys.readouterr().err
    assert str(s) in err and "Traceback" not in err
