"""The whole screwdriving cycle on the twin, over virtual time.

Written with the integrators' harness: the ``screwdrive`` fixture of
``screwdrive.executive.testing.plugin`` and ``...testing.assertions``, so the harness runs on every test run."""

from __future__ import annotations

import sqlite3

import py_trees
import pytest

from screwdrive.behaviours import keys
from screwdrive.executive.journal import JournalError
from screwdrive.executive.testing.assertions import (
    assert_all_holes_ok,
    assert_hole_nok,
    assert_hole_ok,
    assert_no_double_screw,
    assert_no_motion_during_stop,
    assert_reached,
    assert_resumed_after_clearance,
    assert_status,
)
from screwdrive.executive.testing.harness import run_tree


@pytest.mark.parametrize("variant", ["assembly_object_1", "assembly_object_2"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_every_hole_ok_on_the_default_profile(screwdrive, variant, seed):
    r = screwdrive.run(variant, seed=seed)
    assert_status(r, "success")
    assert_all_holes_ok(r)
    for hole in r.holes:
        assert_hole_ok(r, hole, attempts=1)
    # the twin's truth agrees: every hole holds exactly one screw, each within its allowance
    assert_no_double_screw(r)
    assert r.probe.screwed_holes() == set(r.holes)


@pytest.mark.parametrize("scenario", ["base_stop_navigating", "base_stop_docking", "base_stop_capturing",
                                      "base_stop_arm_moving", "base_stop_tightening", "protective_stop_screwing",
                                      "arm_stop_tightening"])
def test_safety_stop_in_each_phase_halts_at_once_and_resumes(screwdrive, scenario):
    r = screwdrive.run("assembly_object_1", scenario=f"scenarios/{scenario}")
    assert_status(r, "success")
    (stop,) = r.safety_stops
    assert stop["ticks_to_halt"] is not None
    assert_no_motion_during_stop(r, max_ticks_to_halt=1)  # also: no motion command, no tightening started
    assert_resumed_after_clearance(r, stops=1)  # cleared_at is set and the cycle finished after it
    assert_no_double_screw(r)
    assert r.probe.screwed_holes() == set(r.holes)
    assert_reached(r, "Cell/Safety hold/Halt all motion")


def test_stop_mid_tightening_rechecks_and_retries_without_double_screw(screwdrive):
    r = screwdrive.run("assembly_object_1", scenario="scenarios/arm_stop_tightening")
    assert_status(r, "success")
    interrupted = [h for h in r.holes.values() if h["attempts"] == 2]
    assert len(interrupted) == 1, r.explain()
    attempts = r.twin.attempts
    assert [a.code for a in attempts].count("ABORTED") == 1
    assert_no_double_screw(r)


def test_operator_policy_waits_for_an_acknowledgement(screwdrive):
    # protective_stop_screwing acknowledges 8.2 s after the stop, though the cause clears after 5 s
    r = screwdrive.run("assembly_object_1", scenario="scenarios/protective_stop_screwing")
    (stop,) = r.safety_stops
    assert stop["cleared_at"] - stop["started_at"] >= 8.0
    auto = screwdrive.run("assembly_object_1", scenario="scenarios/protective_stop_screwing", set={"arm_ack": "auto"})
    (stop_auto,) = auto.safety_stops
    assert_status(auto, "success")
    assert stop_auto["cleared_at"] - stop_auto["started_at"] < 6.0


def test_nok_recovered_by_retry(screwdrive):
    r = screwdrive.run("assembly_object_1", scenario="scenarios/nok_retry")
    assert_status(r, "success")
    assert_hole_ok(r, "3", attempts=2)


def test_hole_hidden_by_glare_is_reimaged(screwdrive):
    captures = []

    def hook(session, runner):
        def count(tree):
            frame = py_trees.blackboard.Blackboard.storage.get(keys.ARM_FRAME)
            if frame is not None and (not captures or captures[-1] != frame.seq):
                captures.append(frame.seq)
        runner.post_tick.append(count)

    r = screwdrive.run("assembly_object_1", scenario="scenarios/glare_reimage", session_hook=hook)
    assert_status(r, "success")
    assert len(captures) == 2  # the first image hid hole 6 and was refused


def test_hole_that_keeps_failing_is_recorded_nok_and_the_cycle_goes_on(screwdrive):
    r = screwdrive.run("assembly_object_1", scenario="scenarios/nok_hole_fails")
    assert_status(r, "failure")
    assert "3 (nok)" in r.run.message
    assert_hole_nok(r, "3", attempts=3)
    assert_all_holes_ok(r, [k for k in r.holes if k != "3"])


def test_on_failure_stop_ends_the_cycle_at_the_failed_hole(screwdrive):
    r = screwdrive.run("assembly_object_1", scenario="scenarios/nok_hole_fails", set={"on_failure": "stop"})
    assert_status(r, "failure")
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


def test_station_pose_runs_in_parallel_with_driving(screwdrive):
    r = screwdrive.run("assembly_object_1", max_time_s=2.0)  # two seconds in: still driving
    assert_status(r, "time_limit")
    assert_reached(r, "Estimate tilt and height")
    assert_reached(r, "Navigate to the station")


def test_paper_method_runs_the_papers_algorithms():
    r = run_tree("assembly_object_1", seed=0, overrides={"method": "paper"})
    estimates = py_trees.blackboard.Blackboard.storage[keys.STATION_ESTIMATES]
    assert {e.method for e in estimates.values()} == {"paper"}
    reg = py_trees.blackboard.Blackboard.storage[keys.HOLE_REGISTRATION]
    assert reg.method == "paper" and reg.holes_mm is not None
    assert r.status in ("success", "failure")  # measured, not required: see the README's benchmarks


def test_resume_with_every_hole_already_finished_screws_nothing(tmp_path):
    """Bug found by the crash torture: killed after the last hole's verdict but before the cycle
    ended, the resumed run crashed: for_each_hole ticked its child with no hole left to do."""
    from screwdrive.devices.clock import VirtualClock
    from screwdrive.executive.journal import Journal

    path = tmp_path / "j.sqlite"
    jr = Journal(path, VirtualClock())
    jr.begin_cycle("assembly_object_1")
    for hole in map(str, range(1, 9)):
        jr.set_hole_status(hole, "ok")
    jr.close()
    r = run_tree("assembly_object_1", journal=path, resume=True)
    assert r.ok, r.explain()
    assert r.probe.stats().tightenings == 0 and all(h["attempts"] == 0 for h in r.holes.values())


def _journal_with_open_attempt(path, seq_before):
    from screwdrive.devices.clock import VirtualClock
    from screwdrive.executive.journal import Journal

    jr = Journal(path, VirtualClock())
    jr.begin_cycle("assembly_object_1")
    jr.start_attempt("1", 1, None, seq_before)  # then the process died
    jr.close()


def test_open_attempt_with_an_unmoved_persistent_counter_never_started(tmp_path):
    _journal_with_open_attempt(tmp_path / "j.sqlite", 0)  # the twin's controller counter is 0 too
    r = run_tree("assembly_object_1", journal=tmp_path / "j.sqlite", resume=True)
    assert r.ok and r.holes["1"]["attempts"] == 2 and r.probe.stats().double_screws == 0
    from screwdrive.executive.journal import Journal

    first = next(a for a in Journal(tmp_path / "j.sqlite", r.twin.clock).attempts() if a.hole_id == "1")
    assert first.code == "NOT_STARTED"


def test_open_attempt_without_a_result_is_flagged_for_the_operator(tmp_path):
    """A controller whose counter does not survive restarts (or one that moved backwards) cannot
    tell: the hole is flagged for the operator and never screwed blindly."""
    _journal_with_open_attempt(tmp_path / "j.sqlite", 5)  # a counter this controller never had

    def not_persistent(session, runner):
        session.cell.screwdriver.result_counter_persists = False

    r = run_tree("assembly_object_1", journal=tmp_path / "j.sqlite", resume=True, session_hook=not_persistent)
    assert r.status == "failure" and r.holes["1"]["result"] == "operator" and r.holes["1"]["attempts"] == 1
    assert "1" not in r.probe.screwed_holes() and all(h["result"] == "ok" for k, h in r.holes.items() if k != "1")


def test_halt_is_commanded_once_per_stop_not_every_tick():
    """halt_motion ran its stops every tick of a stop: on a real cell an HTTP pause to the MiR and a
    stopL to the UR every 50 ms for the whole stop. Now: once per stop, per device."""
    r = run_tree("assembly_object_1", scenario="scenarios/protective_stop_screwing")
    assert r.ok, r.explain()
    (stop,) = r.safety_stops
    assert stop["ticks_to_halt"] == 0
    assert len(r.twin.stats.halt_times) == 2  # base and arm, once, for a stop lasting 160 ticks
