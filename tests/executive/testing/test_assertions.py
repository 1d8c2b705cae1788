"""The assertions and expectation checks on hand-made results (no run: fast)."""

from __future__ import annotations

import pytest

from screwdrive.devices.sim.scenario import Expectation, loads_scenario
from screwdrive.executive.run.runner import RunResult
from screwdrive.executive.testing import assertions as sd
from screwdrive.executive.testing.harness import CycleResult, parse_seeds
from screwdrive.spec.schema import SpecError


def hole(i, result="ok", attempts=1, code="OK"):
    return {"id": str(i), "result": result, "attempts": attempts, "torque_nm": 2.1, "angle_deg": 700.0,
            "code": code, "misalignment_mm": 0.1}


def fake(status="success", holes=None, stops=(), moves=0, reached=(), time_s=70.0, message="tree succeeded"):
    holes = holes if holes is not None else [hole(i) for i in range(1, 5)]
    summary = {"variant": "v", "seed": 0, "holes": holes, "safety_stops": list(stops), "double_screws": 0,
               "motion_commands_during_stop": moves, "screws_started_during_stop": 0}
    return CycleResult(status, summary, RunResult(status, int(time_s * 20), time_s, 1.0, message), None, ":memory:",
                       set(reached))


STOP = {"source": "base_scanner", "started_at": 10.0, "halted_at": 10.0, "ticks_to_halt": 0, "cleared_at": 14.0}


def test_passing_results_pass_silently():
    r = fake(stops=[STOP], reached={"Cell/Safety hold/Halt all motion"})
    sd.assert_all_holes_ok(r)
    sd.assert_hole_ok(r, "1", attempts=1)
    sd.assert_no_motion_during_stop(r)
    sd.assert_resumed_after_clearance(r, stops=1)
    sd.assert_no_double_screw(r)
    sd.assert_cycle_time_under(r, 71)
    sd.assert_reached(r, "Halt all motion")
    sd.assert_reached(r, "Safety hold/Halt all motion")
    sd.assert_not_reached(r, "Park and report")
    assert sd.check(r) is None and sd.failures(r, {"safety_stops": 1}) == []


@pytest.mark.parametrize("call, words", [
    (lambda r: sd.assert_all_holes_ok(r), "1 of 4 hole(s) not OK: hole 3: nok after 3 attempt(s), TORQUE_LOW"),
    (lambda r: sd.assert_hole_ok(r, "3"), "hole 3: expected ok, got nok after 3 attempt(s), TORQUE_LOW"),
    (lambda r: sd.assert_hole_nok(r, "3", attempts=2), "hole 3: expected nok after 2 attempt(s), got nok after 3"),
    (lambda r: sd.assert_hole_nok(r, "9"), "no hole 9 in the part (holes: 1, 2, 3, 4)"),
    (lambda r: sd.assert_no_motion_during_stop(r), "2 motion command(s) and 0 tightening(s) started during a safety"),
    (lambda r: sd.assert_no_motion_during_stop(r), "stop at 10.0 s halted after 3 ticks (at 10.15 s; allowed 1)"),
    (lambda r: sd.assert_resumed_after_clearance(r), "the cycle did not finish after the last clearance at 14.0 s"),
    (lambda r: sd.assert_cycle_time_under(r, 60), "cycle took 70.0 s of virtual time (1400 ticks), bound 60 s"),
    (lambda r: sd.assert_reached(r, "Park and report"), "node 'Park and report' never ticked"),
    (lambda r: sd.assert_not_reached(r, "Tighten"), "node 'Tighten' ticked, but must never: Cell/Cycle/Tighten"),
    (lambda r: sd.assert_status(r), "expected status success, got failure after 70.0 s: holes not OK: 3 (nok)"),
])
def test_failures_say_what_happened(call, words):
    slow = {**STOP, "ticks_to_halt": 3, "halted_at": 10.15}
    r = fake("failure", holes=[hole(1), hole(2), hole(3, "nok", 3, "TORQUE_LOW"), hole(4)], stops=[slow], moves=2,
             reached={"Cell/Cycle/Tighten"}, message="holes not OK: 3 (nok)")
    with pytest.raises(AssertionError) as err:
        call(r)
    assert words in str(err.value)
    assert "run: v seed 0: failure after 70.0 s" in str(err.value)  # followed by the run's own explanation


def test_expectations_from_a_scenario_file():
    sc = loads_scenario('name: x\nexpect: {status: failure, nok: {3: 3}, attempts: {"1": 2}, message: "3 (nok)"}\n')
    assert sc.expect == Expectation(status="failure", nok={"3": 3}, attempts={"1": 2}, message="3 (nok)")
    holes = [hole(1, attempts=2), hole(2), hole(3, "nok", 3, "TORQUE_LOW"), hole(4)]
    assert sd.check(fake("failure", holes=holes, message="holes not OK: 3 (nok)"), sc) is None
    # a tree without the retry: hole 3 NOK after one attempt; the first reason names the hole
    broken = [hole(1, attempts=2), hole(2), hole(3, "nok", 1, "TORQUE_LOW"), hole(4)]
    assert sd.check(fake("failure", holes=broken, message="holes not OK: 3 (nok)"), sc) == (
        "hole 3: expected nok after 3 attempt(s), got nok after 1 attempt(s), TORQUE_LOW")
    # no expectation: success, every hole OK
    assert sd.check(fake("failure", holes=broken)).startswith("1 of 4 hole(s) not OK: hole 3")
    with pytest.raises(AssertionError, match="not as expected:\n  - hole 3"):
        sd.assert_expected(fake("failure", holes=broken), sc)


def test_bad_expectations_are_reported_with_their_place():
    with pytest.raises(SpecError) as err:
        loads_scenario("name: x\nexpect:\n  status: succes\n  nok: {3: many}\n  reachd: [a]\n", "s.yaml")
    text = str(err.value)
    assert "s.yaml:3:11: scenario.expect.status: expected one of success, failure, time_limit" in text
    assert 'did you mean "success"' in text
    assert "s.yaml:4:12: scenario.expect.nok.3: expected an integer" in text
    assert "s.yaml:5:3: scenario.expect: unknown parameter 'reachd'" in text
    with pytest.raises(SpecError, match=r"s.yaml:2:9: .*both in holes_ok and nok"):
        loads_scenario('name: x\nexpect: {holes_ok: ["3"], nok: {"3": 2}}\n', "s.yaml")


def test_seed_lists():
    assert parse_seeds("1-5") == [1, 2, 3, 4, 5]
    assert parse_seeds("1,4, 9-10,4") == [1, 4, 9, 10]
    assert parse_seeds(7) == [7]
    for bad in ("5-1", "a", "", "1-x"):
        with pytest.raises(ValueError, match="bad seed"):
            parse_seeds(bad)
