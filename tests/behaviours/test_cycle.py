"""The whole screwdriving cycle on the twin, over virtual time (issue 5's "done when")."""

from __future__ import annotations

import sqlite3

import py_trees
import pytest

from behaviours import keys
from executive.harness import run_tree
from executive.journal import JournalError


@pytest.mark.parametrize("variant", ["assembly_object_1", "assembly_object_2"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_every_hole_ok_on_the_default_profile(variant, seed):
    r = run_tree(variant, seed=seed)
    assert r.ok, r.explain()
    assert all(h["result"] == "ok" and h["attempts"] == 1 for h in r.holes.values()), r.explain()
    assert r.summary["double_screws"] == 0
    # the twin's truth agrees: every hole holds exactly one screw, each within its allowance
    assert r.world.screwed == set(r.holes)
    allowance = {h.id: h.max_misalignment_mm for h in r.world.part.holes}
    assert all(h["misalignment_mm"] <= allowance[h["id"]] for h in r.holes.values())


@pytest.mark.parametrize("scenario", ["base_stop_navigating", "base_stop_docking", "base_stop_capturing",
                                      "base_stop_arm_moving", "base_stop_tightening", "protective_stop_screwing",
                                      "arm_stop_tightening"])
def test_safety_stop_in_each_phase_halts_at_once_and_resumes(scenario):
    r = run_tree("assembly_object_1", scenario=f"scenarios/{scenario}")
    assert r.ok, r.explain()
    (stop,) = r.safety_stops
    assert stop["ticks_to_halt"] is not None and stop["ticks_to_halt"] <= 1
    assert stop["cleared_at"] is not None
    stats = r.world.stats
    assert stats.motion_commands_during_stop == 0 and stats.screws_started_during_stop == 0
    assert stats.double_screws == 0 and r.world.screwed == set(r.holes)


def test_stop_mid_tightening_rechecks_and_retries_without_double_screw():
    r = run_tree("assembly_object_1", scenario="scenarios/arm_stop_tightening")
    assert r.ok, r.explain()
    interrupted = [h for h in r.holes.values() if h["attempts"] == 2]
    assert len(interrupted) == 1
    attempts = r.world.attempts
    assert [a.code for a in attempts].count("ABORTED") == 1 and r.world.stats.double_screws == 0


def test_operator_policy_waits_for_an_acknowledgement():
    # protective_stop_screwing acknowledges 8.2 s after the stop, though the cause clears after 5 s
    r = run_tree("assembly_object_1", scenario="scenarios/protective_stop_screwing")
    (stop,) = r.safety_stops
    assert stop["cleared_at"] - stop["started_at"] >= 8.0
    auto = run_tree("assembly_object_1", scenario="scenarios/protective_stop_screwing", overrides={"arm_ack": "auto"})
    (stop_auto,) = auto.safety_stops
    assert auto.ok and stop_auto["cleared_at"] - stop_auto["started_at"] < 6.0


def test_nok_recovered_by_retry():
    r = run_tree("assembly_object_1", scenario="scenarios/nok_retry")
    assert r.ok, r.explain()
    assert r.holes["3"]["attempts"] == 2 and r.holes["3"]["result"] == "ok"


def test_hole_hidden_by_glare_is_reimaged():
    captures = []

    def hook(session, runner):
        def count(tree):
            frame = py_trees.blackboard.Blackboard.storage.get(keys.ARM_FRAME)
            if frame is not None and (not captures or captures[-1] != frame.seq):
                captures.append(frame.seq)
        runner.post_tick.append(count)

    r = run_tree("assembly_object_1", scenario="scenarios/glare_reimage", session_hook=hook)
    assert r.ok, r.explain()
    assert len(captures) == 2  # the first image hid hole 6 and was refused


def test_hole_that_keeps_failing_is_recorded_nok_and_the_cycle_goes_on():
    r = run_tree("assembly_object_1", scenario="scenarios/nok_hole_fails")
    assert r.status == "failure" and "3 (nok)" in r.run.message
    assert r.holes["3"] == {**r.holes["3"], "result": "nok", "attempts": 3}
    assert all(h["result"] == "ok" for k, h in r.holes.items() if k != "3")


def test_on_failure_stop_ends_the_cycle_at_the_failed_hole():
    r = run_tree("assembly_object_1", scenario="scenarios/nok_hole_fails", overrides={"on_failure": "stop"})
    assert r.status == "failure"
    assert [h["result"] for h in r.holes.values()] == ["ok", "ok", "nok", "pending", "pending", "pending",
                                                       "pending", "pending"]


def test_result_is_journaled_before_screw_reports_success(tmp_path):
    path = tmp_path / "journal.sqlite"
    violations = []

    def hook(session, runner):
        def check(tree):
            results = py_trees.blackboard.Blackboard.storage.get(keys.HOLE_RESULTS) or {}
            ok = {h for h, res in results.items() if res.result == "ok"}
            with sqlite3.connect(path) as db:  # a second reader, as after a crash
                journaled = {row[0] for row in db.execute("SELECT hole_id FROM holes WHERE status='ok'")}
            violations.extend(ok - journaled)
        runner.post_tick.append(check)

    r = run_tree("assembly_object_1", journal=path, session_hook=hook)
    assert r.ok and violations == []


def test_resume_after_a_halt_skips_finished_holes(tmp_path):
    path = tmp_path / "j.sqlite"
    first = run_tree("assembly_object_1", seed=3, journal=path, max_time_s=50.0)
    assert first.status == "time_limit"
    done_first = {h for h, v in first.holes.items() if v["result"] == "ok"}
    assert 0 < len(done_first) < 8
    second = run_tree("assembly_object_1", seed=3, journal=path, resume=True)
    assert second.ok and second.summary["resumed"] and second.summary["cycle_id"] == first.summary["cycle_id"]
    for hole in done_first:  # finished holes were not touched again
        assert second.holes[hole]["attempts"] == first.holes[hole]["attempts"]
    assert second.summary["double_screws"] == 0


def test_resume_refuses_another_variants_journal_and_a_corrupt_one(tmp_path):
    path = tmp_path / "j.sqlite"
    run_tree("assembly_object_1", journal=path, max_time_s=5.0)
    with pytest.raises(JournalError, match="not 'assembly_object_2'"):
        run_tree("assembly_object_2", journal=path, resume=True)
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"this is not a database" * 100)
    with pytest.raises(JournalError, match="not a usable journal"):
        run_tree("assembly_object_1", journal=bad, resume=True)


def test_station_pose_runs_in_parallel_with_driving():
    r = run_tree("assembly_object_1", max_time_s=2.0)  # two seconds in: still driving
    assert r.status == "time_limit"
    assert any(p.endswith("Estimate tilt and height") for p in r.reached)
    assert any(p.endswith("Navigate to the station") for p in r.reached)


def test_paper_method_runs_the_papers_algorithms():
    r = run_tree("assembly_object_1", seed=0, overrides={"method": "paper"})
    estimates = py_trees.blackboard.Blackboard.storage[keys.STATION_ESTIMATES]
    assert {e.method for e in estimates.values()} == {"paper"}
    reg = py_trees.blackboard.Blackboard.storage[keys.HOLE_REGISTRATION]
    assert reg.method == "paper" and reg.holes_mm is not None
    assert r.status in ("success", "failure")  # measured, not required: see the README's benchmarks
