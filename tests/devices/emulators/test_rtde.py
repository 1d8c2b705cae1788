"""The RTDE emulator: its wire codec, its control-script loop in front of the twin's arm (in
process, registers written directly), and the real ur_rtde 1.6.5 clients against it (the emulator
in a subprocess: ur_rtde's constructors hold the GIL while they connect)."""

from __future__ import annotations

import threading
import time

import dashboard_client
import numpy as np
import pytest
import rtde_control
import rtde_io
import rtde_receive

from screwdrive.devices.adapters.ur import matrix_to_pose, pose_to_matrix
from screwdrive.devices.cell import default_cell_path, load_cell
from screwdrive.devices.clock import WallClock
from screwdrive.devices.emulators import rtde_wire as wire
from screwdrive.devices.emulators.rtde import (
    DONE,
    MOVEJ,
    MOVEL,
    READY,
    RUNTIME_PLAYING,
    RUNTIME_STOPPED,
    SET_TCP,
    RtdeEmulator,
    safety_word,
    twin_protective_stop,
)
from screwdrive.devices.interfaces import ArmSafety
from screwdrive.devices.sim.devices.arm import ur5e_fk
from tests.support.rtde_proc import rtde_emulator
from tests.support.waiting import wait_until

# Where the twin's arm ends up: the commanded pose moved by its absolute-accuracy field (rms 0.2 mm,
# zero at home) plus repeatability noise; the emulator reports that attained pose.
REACHED_M = 1e-3
SCRIPT = "def rtde_control():\n    global reg_offset_int = # int register offset\n0\n    sync()\nend\n"


# -- the codec -----------------------------------------------------------------------------------
def test_recipe_round_trip_and_refusals():
    names = ("input_int_register_0", "input_double_register_3", "tool_digital_output_mask", "external_force_torque")
    r = wire.Recipe(2, names, tuple(wire.input_type(n) or wire.NOT_FOUND for n in names))
    assert r.complete and r.types == ("INT32", "DOUBLE", "UINT8", "VECTOR6D")
    values = {names[0]: 3, names[1]: 0.25, names[2]: 1, names[3]: (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)}
    packed = r.pack(values)
    assert packed[0] == 2 and r.unpack(packed[1:]) == values
    assert wire.output_type("actual_tool_accelerometer") == "VECTOR3D"  # ur_rtde sizes it as 3, by name
    assert wire.output_type("output_int_register_48") is None and wire.input_type("actual_q") is None
    bad = wire.Recipe(1, ("actual_q", "nope"), ("VECTOR6D", wire.NOT_FOUND))
    reply = wire.setup_reply(wire.SETUP_OUTPUTS, bad)
    assert reply[3] == 0 and reply[4:] == b"VECTOR6D,NOT_FOUND"  # recipe id 0: refused


def test_safety_word_bits_and_modes():
    assert safety_word(ArmSafety()) == (1, 1)
    bits, mode = safety_word(ArmSafety(protective_stop=True, mode="protective_stop"))
    assert mode == 3 and bits == (1 << 2 | 1 << 10)
    bits, mode = safety_word(ArmSafety(emergency_stop=True, mode="normal"))
    assert mode == 7 and bits & (1 << 7) and bits & (1 << 6)
    assert safety_word(ArmSafety(mode="safeguard_stop"))[0] == (1 << 4 | 1 << 10)


# -- the control script's loop, in process ---------------------------------------------------------
class LockCheckedArm:
    """The twin's arm, recording every call (and job poll) made without the shared lock."""

    def __init__(self, arm, lock):
        self._arm, self._lock, self.unlocked_calls = arm, lock, []

    def __getattr__(self, name):
        attr = getattr(self._arm, name)
        if not callable(attr):
            return attr

        def call(*a, **k):
            if not self._lock._is_owned():
                self.unlocked_calls.append(name)
            out = attr(*a, **k)
            return LockCheckedArm(out, self._lock) if hasattr(out, "poll") else out

        call.unlocked = self.unlocked_calls
        return call


@pytest.fixture
def twin():
    cell = load_cell(default_cell_path(), WallClock())
    yield cell
    cell.close()


def _command(emu, cmd, doubles=(), ints=()):
    emu.write_inputs({**{f"input_double_register_{i}": v for i, v in enumerate(doubles)},
                      **{f"input_int_register_{i + 1}": v for i, v in enumerate(ints)}})
    emu.write_inputs({"input_int_register_0": cmd})
    assert wait_until(lambda: emu.out_int[0] == DONE or not emu.program_running(), 10)
    ok = emu.out_int[0] == DONE and emu.program_running()
    emu.write_inputs({"input_int_register_0": 0})
    assert wait_until(lambda: emu.out_int[0] == READY or not emu.program_running(), 2)
    return ok


def test_script_loop_moves_the_twin_with_the_lock_held_and_settles_first(twin):
    lock = threading.RLock()
    arm = LockCheckedArm(twin.arm, lock)
    settled = []
    emu = RtdeEmulator(arm, "127.0.0.1", 0, 0, lock,
                       on_settled=lambda T: settled.append((np.array(T), emu.out_int[0], emu.out_int[2])),
                       protective_stop=twin_protective_stop(twin.arm)).start()
    try:
        assert not emu.program_running()
        assert emu.upload("rtde_control", SCRIPT) and emu.out_int[0] == READY
        start = twin.arm.flange_pose()
        # setTcp 0.1 m along the flange z: a moveL target is then where the TCP goes
        assert _command(emu, SET_TCP, (0.0, 0.0, 0.1, 0.0, 0.0, 0.0))
        target = start @ pose_to_matrix([0.02, 0.0, 0.1, 0.0, 0.0, 0.0])
        assert _command(emu, MOVEL, (*matrix_to_pose(target), 0.2, 1.0), (0,))
        T_B_F = twin.arm.flange_pose()
        assert np.allclose(T_B_F[:3, 3], (target @ pose_to_matrix([0, 0, -0.1, 0, 0, 0]))[:3, 3], atol=REACHED_M)
        assert settled and settled[-1][1] != DONE  # on_settled ran before "done"
        assert np.allclose(settled[-1][0], T_B_F)
        # async: done at once, the status runs (bit 15) until the move ends; settled before it clears
        q = twin.arm.joints() + np.array([0.2, 0, 0, 0, 0, 0])
        assert _command(emu, MOVEJ, (*q, 0.5, 1.0), (1,))
        assert emu.out_int[2] & (1 << 15)
        assert wait_until(lambda: not emu.out_int[2] & (1 << 15), 5)
        assert np.allclose(twin.arm.joints(), q) and settled[-1][2] & (1 << 15)
        reported = emu.output_values(_recipe("actual_TCP_pose"))["actual_TCP_pose"]
        # the last sample is the twin's own flange pose, with the TCP set above
        assert np.allclose(pose_to_matrix(reported), twin.arm.flange_pose() @ pose_to_matrix([0, 0, 0.1, 0, 0, 0]),
                           atol=1e-9)
        assert np.allclose(pose_to_matrix(reported)[:3, 3], (ur5e_fk(q) @ pose_to_matrix([0, 0, 0.1, 0, 0, 0]))[:3, 3],
                           atol=REACHED_M)
        assert arm.unlocked_calls == []
    finally:
        emu.stop()


def _recipe(*names):
    return wire.Recipe(1, names, tuple(wire.output_type(n) for n in names))


def test_protective_stop_ends_the_program_until_a_new_upload(twin):
    emu = RtdeEmulator(twin.arm, "127.0.0.1", 0, 0, protective_stop=twin_protective_stop(twin.arm)).start()
    try:
        emu.upload("rtde_control", SCRIPT)
        out = lambda: emu.output_values(_recipe("runtime_state", "safety_status_bits", "safety_mode"))  # noqa: E731
        assert out()["runtime_state"] == RUNTIME_PLAYING
        assert not _command(emu, 31)  # triggerProtectiveStop: the stop ends the script
        assert out() == {"runtime_state": RUNTIME_STOPPED, "safety_status_bits": 1 << 2 | 1 << 10, "safety_mode": 3}
        assert not emu.upload("rtde_control", SCRIPT)  # no program starts while the arm is stopped
        assert twin.arm.unlock_protective_stop()
        emu.write_inputs({"input_int_register_0": 0})
        assert emu.upload("rtde_control", SCRIPT) and out()["runtime_state"] == RUNTIME_PLAYING
        assert not _command(emu, 24)  # servoL: not emulated, ends the program rather than hang a client
        assert "command 24 is not emulated" in emu.events[-1]
    finally:
        emu.stop()


# -- the real ur_rtde against the emulator in a subprocess -----------------------------------------
@pytest.fixture(scope="module")
def controller():
    with rtde_emulator() as emu:
        receive = rtde_receive.RTDEReceiveInterface(emu.host)
        control = rtde_control.RTDEControlInterface(emu.host)
        io = rtde_io.RTDEIOInterface(emu.host)
        try:
            yield emu.host, control, receive, io
        finally:
            for c in (control, receive, io):
                c.disconnect()


def _pose_error(a, b):
    return float(np.linalg.norm(np.subtract(a[:3], b[:3])))


def _wait_async(control, timeout_s=10.0):
    assert wait_until(lambda: control.getAsyncOperationProgress() < 0, timeout_s)


def _reaches(receive, target, tol=REACHED_M):
    """The receive link reports ``target`` within ``tol`` soon: its packages run on their own
    connection, so the one read right after the control link's "done" may be a cycle old (as on a
    controller)."""
    return wait_until(lambda: _pose_error(receive.getActualTCPPose(), target) < tol, 0.5)


def test_all_three_interfaces_connect(controller):
    host, control, receive, io = controller
    assert control.isConnected() and receive.isConnected() and control.isProgramRunning()
    assert receive.getRobotMode() == 7 and receive.getSafetyMode() == 1 and receive.getSafetyStatusBits() == 1
    assert not receive.isProtectiveStopped() and not receive.isEmergencyStopped()
    assert len(receive.getActualQ()) == 6 and len(receive.getActualTCPPose()) == 6


def test_move_l_sync_and_async_reach_the_target(controller):
    _, control, receive, _ = controller
    start = receive.getActualTCPPose()
    target = list(start)
    target[2] += 0.03
    assert control.moveL(target, 0.2, 1.0)
    assert _reaches(receive, target)
    assert control.moveL(start, 0.1, 1.0, True)
    assert control.getAsyncOperationProgress() >= 0  # running
    _wait_async(control)
    assert _reaches(receive, start) and control.isSteady()


def test_move_j_sync_and_async_reach_the_target(controller):
    _, control, receive, _ = controller
    q0 = np.array(receive.getActualQ())
    q1 = q0 + [0.15, -0.05, 0.05, 0, 0, 0]
    assert control.moveJ(list(q1), 0.8, 2.0)
    assert wait_until(lambda: np.allclose(receive.getActualQ(), q1, atol=1e-9), 0.5)
    # the twin's UR5e kinematics: the reported TCP pose is the forward kinematics of q (TCP at the flange)
    assert _reaches(receive, matrix_to_pose(ur5e_fk(q1)))
    assert control.moveJ(list(q0), 0.8, 2.0, True)
    _wait_async(control)
    assert wait_until(lambda: np.allclose(receive.getActualQ(), q0, atol=1e-9), 0.5)


def test_stop_l_ends_an_async_move_short_of_its_target(controller):
    _, control, receive, _ = controller
    start = receive.getActualTCPPose()
    far = list(start)
    far[0] += 0.2
    assert control.moveL(far, 0.05, 0.5, True)
    time.sleep(0.3)
    control.stopL(2.0)
    _wait_async(control, 2.0)
    time.sleep(0.05)
    stopped = receive.getActualTCPPose()
    assert 0.002 < _pose_error(stopped, start) < 0.05 and control.isSteady()
    assert control.moveL(start, 0.25, 1.2)


def test_set_tcp_changes_the_reported_poses(controller):
    _, control, receive, _ = controller
    flange = receive.getActualTCPPose()
    try:
        assert control.setTcp([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
        expected = matrix_to_pose(pose_to_matrix(flange) @ pose_to_matrix([0, 0, 0.1, 0, 0, 0]))
        assert _reaches(receive, expected, 1e-6)
        tcp = receive.getActualTCPPose()
        assert np.allclose(control.getTCPOffset(), [0, 0, 0.1, 0, 0, 0])
        # a moveL target is a TCP pose now
        target = list(tcp)
        target[1] += 0.02
        assert control.moveL(target, 0.2, 1.0)
        assert _reaches(receive, target)
    finally:
        assert control.setTcp([0.0] * 6)
    assert control.moveL(flange, 0.2, 1.0)


def test_payload_and_digital_outputs(controller):
    _, control, receive, io = controller
    assert control.setPayload(1.5, [0.0, 0.0, 0.05])
    assert wait_until(lambda: receive.getPayload() == pytest.approx(1.5), 0.5)
    assert receive.getPayloadCog() == pytest.approx([0, 0, 0.05])
    assert io.setToolDigitalOut(0, True) and io.setStandardDigitalOut(2, True)
    assert io.setConfigurableDigitalOut(1, True)
    assert wait_until(lambda: receive.getDigitalOutState(16) and receive.getDigitalOutState(2)
                      and receive.getDigitalOutState(9), 1)
    assert io.setToolDigitalOut(0, False)
    assert wait_until(lambda: not receive.getDigitalOutState(16), 1) and receive.getDigitalOutState(2)


def test_dashboard_beside_it(controller):
    host, _, _, _ = controller
    d = dashboard_client.DashboardClient(host)
    d.connect()
    try:
        assert d.getSerialNumber().isdigit() and d.getRobotModel() == "UR5" and d.isInRemoteControl()
        assert d.running()  # ur_rtde's control script
        assert d.programState().startswith("PLAYING")
        assert "Safetystatus: NORMAL" in d.safetystatus()
        with pytest.raises(RuntimeError, match="Failed to execute: play"):
            d.play()  # nothing loaded
        assert d.getLoadedProgram() == "No program loaded"
    finally:
        d.disconnect()


@pytest.mark.slow  # the controller's 5 s before an unlock
def test_protective_stop_refuses_moves_until_unlocked_and_the_script_is_sent_again():
    with rtde_emulator() as emu:
        receive = rtde_receive.RTDEReceiveInterface(emu.host)
        control = rtde_control.RTDEControlInterface(emu.host)
        dash = dashboard_client.DashboardClient(emu.host)
        dash.connect()
        try:
            start = receive.getActualTCPPose()
            target = list(start)
            target[2] += 0.02
            control.triggerProtectiveStop()  # ur_rtde's own: the twin's arm stops
            stopped_at = time.monotonic()
            assert wait_until(receive.isProtectiveStopped, 1)
            assert receive.getSafetyMode() == 3 and receive.getSafetyStatusBits() & (1 << 2)
            assert "PROTECTIVE_STOP" in dash.safetystatus()
            assert not control.isProgramRunning() and not control.moveL(target, 0.1, 0.5)
            with pytest.raises(RuntimeError, match="until 5s after occurrence"):
                dash.unlockProtectiveStop()
            assert control.reuploadScript()  # sent, but no program starts in a protective stop
            time.sleep(0.3)
            assert not control.isProgramRunning()
            time.sleep(max(0.0, 5.2 - (time.monotonic() - stopped_at)))
            dash.closeSafetyPopup()
            dash.unlockProtectiveStop()
            assert wait_until(lambda: not receive.isProtectiveStopped(), 1) and receive.getSafetyMode() == 1
            assert not control.moveL(target, 0.1, 0.5)  # unlocked, but the script is still not running
            assert control.reuploadScript()
            assert wait_until(control.isProgramRunning, 5)
            assert control.moveL(target, 0.1, 0.5)
            assert _reaches(receive, target)
        finally:
            dash.disconnect()
            control.disconnect()
            receive.disconnect()


def test_triggered_protective_stop_is_counted_and_persisted_like_any_twin_stop(twin):
    """triggerProtectiveStop goes through the world's own stop record: the twin's statistics and
    its state file see it, and it unlocks at once (its cause is gone when it is raised)."""
    from screwdrive.devices.sim.state import snapshot

    world = twin.arm.world
    twin_protective_stop(twin.arm)()
    t = world.clock.now()
    assert world.stats.stop_times and abs(world.stats.stop_times[-1] - t) < 1.0
    assert twin.arm.safety().protective_stop and world.any_stop(t)
    saved = snapshot(twin)["world"]["collisions"]
    assert saved and saved[-1]["clear_after_s"] == 0.0
