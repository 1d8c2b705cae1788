"""Safety stops and device faults on the twin, measured by the twin's counters.
Default run: 20 random safety seeds and the permanent-drop column of the device fault matrix;
``--run-slow``: 300 seeds and the whole matrix (drop, transient drop, slow; every device and phase)."""

from __future__ import annotations

import pytest

from screwdrive.executive.studies.bench_reliability import fault_cases, run_fault_case, run_safety_seed, safety_scenario


def _check_safety(seed: int) -> None:
    run = run_safety_seed(seed)
    assert not run.violations, (seed, run)


@pytest.mark.parametrize("seed", range(1000, 1020))
def test_random_safety_stops(seed):
    _check_safety(seed)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(300))
def test_random_safety_stops_long(seed):
    _check_safety(seed)


def test_safety_scenarios_cover_every_phase_and_both_stops():
    kinds, phases = set(), set()
    for s in range(1000, 1020):
        sc, _ = safety_scenario(s)
        for f in sc.faults:
            if f.kind != "operator_ack":
                kinds.add(f.kind)
                phases.add(f.at.phase or "time")
    assert kinds == {"base_safety_stop", "arm_protective_stop"}
    assert {"docking", "arm_moving", "tightening"} <= phases


_QUICK = [c for c in fault_cases(full=False) if c.device in ("screwdriver", "arm_camera", "workstation")]


@pytest.mark.parametrize("case", _QUICK, ids=lambda c: f"{c.device}-{c.kind}-{c.phase}")
def test_device_fault_matrix_quick(case):
    run_fault_case(case)
    assert case.fired
    assert not case.problems, (case.status, case.message, case.problems)
    assert case.status in ("failure", "held", "success")


@pytest.mark.slow
@pytest.mark.parametrize("case", fault_cases(full=True),
                         ids=lambda c: f"{c.device}-{c.kind}-{c.phase}-{c.clear_after_s}")
def test_device_fault_matrix_full(case):
    run_fault_case(case)
    assert not case.problems, (case.status, case.message, case.problems)
