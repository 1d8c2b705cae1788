"""Emulator fault switches set by name: typos are user errors, values take the switch's type."""

from __future__ import annotations

import pytest

from screwdrive.devices.emulators.faults import UnknownFaultError, set_fault_switches
from screwdrive.devices.emulators.kolver import KolverFaults
from screwdrive.devices.emulators.mir import MirEmulator, MirFaults
from screwdrive.spec.errors import UserError


def test_values_are_cast_and_a_typo_sets_nothing():
    f = MirFaults()
    set_fault_switches(f, {"abort_next": "2", "emergency_stop": 1}, "MiR")
    assert f.abort_next == 2 and f.emergency_stop is True
    with pytest.raises(UnknownFaultError, match="'http500'.*known: emergency_stop") as info:
        set_fault_switches(f, {"delay_s": 3.0, "http500": 1}, "MiR")
    assert f.delay_s == 0.0  # checked before anything was set
    assert isinstance(info.value, UserError) and isinstance(info.value, ValueError)


def test_kolver_faults_use_the_same_check():
    with pytest.raises(UnknownFaultError, match="Kolver"):
        set_fault_switches(KolverFaults(), {"nok": 1}, "Kolver")


def test_mir_fault_endpoint_answers_a_typo_with_400():
    emu = MirEmulator()
    try:
        status, body = emu.handle("POST", "/_emulator/faults", {}, b'{"estop": true}')
        assert status == 400 and "estop" in body["error_human"]
    finally:
        emu.stop()
