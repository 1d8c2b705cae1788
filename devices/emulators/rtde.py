"""A UR e-Series controller's RTDE interface (port 30004) and script port (30003), in front of any
:class:`screwdrive.devices.interfaces.Arm`, so that the real ``ur_rtde`` clients drive that arm.

What is emulated, as ur_rtde 1.6's ``RTDEControlInterface``, ``RTDEReceiveInterface`` and
``RTDEIOInterface`` use it (wire format in :mod:`screwdrive.devices.emulators.rtde_wire`):

- RTDE v2 on ``rtde_port``: protocol version, controller version (5.11.1), output recipes with any
  variable ur_rtde's ``robot_state.cpp`` knows, input recipes, start/pause, data packages at the
  requested frequency (at most ``1 / period_s``). Outputs come from the arm, sampled every
  ``period_s``: actual and target q and TCP pose, TCP speed (finite difference), safety status bits
  and safety mode, robot mode (7 running; 3 power off during an emergency stop), runtime state,
  robot status bits, digital outputs, payload, the output registers; the rest read zero.
- Inputs: int, double and bit registers, and the standard (0-7), configurable (8-15) and tool
  (16-17) digital outputs through their mask/value pairs, as RTDEIOInterface sets them.
- The script port accepts program text; a program named ``rtde_control`` (ur_rtde's control script)
  "runs": the emulator then executes its command loop through the registers exactly as
  ``scripts/rtde_control.script`` does: command in ``input_int_register_0``, handshake in
  ``output_int_register_0`` (1 ready, 2 done), async status in ``output_int_register_2`` (bit 15
  running, then the write counter and operation id), with the register offset the script was sent
  with (24 for ur_rtde's upper range). Commands: moveJ (1) and moveL (3), synchronous and
  asynchronous; zeroFtSensor (8, no sensor: a no-op); setPayload (17); forceModeSetDamping (20) and
  forceModeSetGainScaling (21, no force mode: no-ops); setTcp (29); triggerProtectiveStop (31);
  stopL (33) and stopJ (34), both sync and async; setWatchdog (35: accepted, not enforced);
  getTCPOffset (40); isSteady (47); the stop-script command (255).
- A moveL target is a TCP pose: the arm is asked for ``move_l(target @ inv(T_F_TCP))`` with the TCP
  set by setTcp (the Arm interface is flange based), and every reported pose is the flange pose
  composed with that TCP again.
- Like a controller, a protective or emergency stop (whatever reports it: the arm, or
  triggerProtectiveStop) ends the running program: ``runtime_state`` goes to stopped,
  ``isProgramRunning()`` is False, ur_rtde's commands return False, until a new script upload
  (ur_rtde's ``reuploadScript()``); an upload while the arm is still stopped does not start. A move
  the arm refuses or fails (a script runtime error on a controller) ends the program too.

Not emulated (a command of these ends the program, as an unknown command would make ur_rtde
wait for ever): servo/speed/force modes, jogging, paths (moveL/moveJ with a path, which ur_rtde
sends as a new script), moveJ_IK and moveL_FK and the other kinematics queries (the Arm interface
has no IK), contact detection, freedrive and teach mode, analog I/O, the speed slider (stored, not
applied), digital inputs (read zero), ``IN_USE`` replies for registers another client writes,
the RTDE watchdog, other programs than ur_rtde's (accepted, logged, not run), and URScript itself.

Every call into the arm is made with ``lock`` held (several emulators share one twin world from
their own threads). ``on_settled(T_B_F)`` is called, with ``lock`` held, when a move ends where it
was sent, before the emulator reports it complete (before "done" for a synchronous move, before the
async status clears for an asynchronous one).

ur_rtde's constructors hold the GIL while they connect: run this emulator in another process than
the client (``python -m screwdrive.devices.emulators.rtde`` serves it in front of the twin's arm).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import re
import signal
import socket
import socketserver
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from screwdrive.devices.adapters.ur import matrix_to_pose, pose_to_matrix
from screwdrive.devices.emulators import rtde_wire as wire
from screwdrive.devices.interfaces import Arm, ArmSafety, DeviceError, Job
from screwdrive.devices.serving import BackgroundServer

log = logging.getLogger(__name__)

CONTROLLER_VERSION = (5, 11, 1, 108318)  # the dashboard emulator's PolyscopeVersion says the same
PROGRAM = "rtde_control"  # the name ur_rtde's script client gives its control script

# runtime_state (RTDE guide)
RUNTIME_STOPPED, RUNTIME_PLAYING = 1, 2
# robot_mode (RTDE guide)
ROBOT_POWER_OFF, ROBOT_RUNNING = 3, 7
# the script's handshake in output_int_register_0
READY, DONE = 1, 2
ASYNC_RUNNING = 1 << 15

# Commands of ur_rtde's control script (RobotCommand::Type in rtde.h, process_cmd in rtde_control.script)
MOVEJ, MOVEL, ZERO_FT_SENSOR, SET_PAYLOAD = 1, 3, 8, 17
FORCE_MODE_SET_DAMPING, FORCE_MODE_SET_GAIN_SCALING = 20, 21
SET_TCP, PROTECTIVE_STOP, STOPL, STOPJ, SET_WATCHDOG, GET_TCP_OFFSET, IS_STEADY = 29, 31, 33, 34, 35, 40, 47
STOP_SCRIPT = 255
NO_OPS = frozenset({ZERO_FT_SENSOR, FORCE_MODE_SET_DAMPING, FORCE_MODE_SET_GAIN_SCALING, SET_WATCHDOG})

# safety mode names (ArmSafety.mode) -> safety_mode integers (facts.md)
SAFETY_MODE = {"normal": 1, "reduced": 2, "protective_stop": 3, "recovery": 4, "safeguard_stop": 5,
               "system_emergency_stop": 6, "robot_emergency_stop": 7, "violation": 8, "fault": 9}
# safety status bits (getSafetyStatusBits)
_BIT = {"normal": 0, "reduced": 1, "protective_stop": 2, "recovery": 3, "safeguard_stop": 4,
        "system_emergency_stop": 5, "robot_emergency_stop": 6, "violation": 8, "fault": 9}
BIT_EMERGENCY, BIT_STOPPED_DUE_TO_SAFETY = 7, 10


def safety_word(s: ArmSafety) -> tuple[int, int]:
    """(safety_status_bits, safety_mode) for the arm's safety state."""
    mode = s.mode if s.mode in SAFETY_MODE else "normal"
    if s.emergency_stop and mode not in ("system_emergency_stop", "robot_emergency_stop"):
        mode = "robot_emergency_stop"
    elif s.protective_stop and not s.emergency_stop and mode != "protective_stop":
        mode = "protective_stop"
    bits = 1 << _BIT[mode]
    if s.emergency_stop:
        bits |= 1 << BIT_EMERGENCY
    if mode not in ("normal", "reduced", "recovery"):
        bits |= 1 << BIT_STOPPED_DUE_TO_SAFETY
    return bits, SAFETY_MODE[mode]


@dataclass(frozen=True)
class ArmSample:
    """One reading of the arm, as the data packages report it (TCP = flange @ T_F_TCP)."""

    t: float
    T_B_F: np.ndarray
    q: tuple[float, ...]
    tcp_pose: tuple[float, ...]
    tcp_speed: tuple[float, ...]
    safety_bits: int
    safety_mode: int
    stopped: bool  # protective or emergency stop: a running program ends
    estop: bool
    moving: bool
    link_up: bool = True


@dataclass
class _Program:
    """One run of the control script: its register offset and the script's own globals."""

    name: str
    offset: int
    stopped: threading.Event = field(default_factory=threading.Event)
    async_wr_count: int = 0
    async_op_id: int = 0


class RtdeEmulator:
    """Binds both ports when built; :meth:`start` serves and samples the arm; :meth:`stop` ends all."""

    def __init__(self, arm: Arm, host: str = "127.0.0.1", rtde_port: int = 30004, script_port: int = 30003,
                 lock: threading.RLock | None = None, on_settled: Callable[[np.ndarray], None] | None = None, *,
                 protective_stop: Callable[[], None] | None = None, period_s: float = 0.004,
                 version: Sequence[int] = CONTROLLER_VERSION) -> None:
        """``protective_stop``: how triggerProtectiveStop stops the arm; None: the arm's own
        ``trigger_protective_stop()`` if it has one, otherwise the command ends the program."""
        self.arm, self.on_settled, self.period_s, self.version = arm, on_settled, period_s, tuple(version)
        self.lock: threading.RLock = lock if lock is not None else threading.RLock()
        self._trigger = protective_stop or getattr(arm, "trigger_protective_stop", None)
        self._state = threading.Lock()  # the registers and the sample; never held while calling the arm
        n = wire.REGISTERS
        self.in_int, self.in_double, self.out_int, self.out_double = [0] * n, [0.0] * n, [0] * n, [0.0] * n
        self.in_bits = 0  # input bit registers 64-127, bit i-64
        self.digital_out = 0  # standard 0-7, configurable 8-15, tool 16-17
        self.inputs: dict[str, Any] = {}  # the other inputs as last written (speed slider, analog outputs)
        self._tcp_pose = [0.0] * 6
        self._T_F_TCP = np.eye(4)
        self.payload: tuple[float, tuple[float, float, float]] = (0.0, (0.0, 0.0, 0.0))
        self._program: _Program | None = None
        self.program_name = ""
        self._motion = 0  # increments with every move or stop: an older move's follower gives up
        self.events: deque[str] = deque(maxlen=200)  # program starts and ends, for tests and logs
        self._t0 = time.monotonic()
        self._closing = threading.Event()
        self._sample = self._read_arm(None)
        self._sampler: threading.Thread | None = None
        emu = self

        self._peers: set[socket.socket] = set()  # open connections, shut down by stop()

        class RtdeHandler(socketserver.BaseRequestHandler):
            def handle(self) -> None:
                with emu._peer(self.request):
                    _Session(emu, self.request).run()

        class ScriptHandler(socketserver.BaseRequestHandler):
            def handle(self) -> None:
                with emu._peer(self.request):
                    emu._serve_script(self.request)

        self._rtde = BackgroundServer(RtdeHandler, host, rtde_port, name="rtde-emulator")
        self._script = BackgroundServer(ScriptHandler, host, script_port, name="rtde-script-emulator")

    # -- lifecycle -----------------------------------------------------------------------------
    @property
    def host(self) -> str:
        return self._rtde.host

    @property
    def rtde_port(self) -> int:
        return self._rtde.port

    @property
    def script_port(self) -> int:
        return self._script.port

    def start(self) -> RtdeEmulator:
        if self._sampler is None:
            self._sampler = threading.Thread(target=self._sample_loop, name="rtde-emulator-sampler", daemon=True)
            self._sampler.start()
        self._rtde.start()
        self._script.start()
        return self

    def stop(self) -> None:
        self._closing.set()
        self._end_program("emulator stopped", halt=False)
        with self._state:
            peers = list(self._peers)
        for sock in peers:  # a controller switched off: its clients see their connections end
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
        self._rtde.stop()
        self._script.stop()
        if self._sampler is not None:
            self._sampler.join(2.0)

    @contextlib.contextmanager
    def _peer(self, sock: socket.socket) -> Iterator[None]:
        with self._state:
            self._peers.add(sock)
        try:
            yield
        finally:
            with self._state:
                self._peers.discard(sock)

    def __enter__(self) -> RtdeEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- the arm, sampled --------------------------------------------------------------------------
    def _read_arm(self, last: ArmSample | None) -> ArmSample:
        now = time.monotonic()
        try:
            with self.lock:
                T = np.asarray(self.arm.flange_pose(), dtype=float)
                q = tuple(float(v) for v in self.arm.joints())
                s = self.arm.safety()
                moving = bool(self.arm.is_moving())
        except DeviceError:
            base = last or ArmSample(now, np.eye(4), (0.0,) * 6, (0.0,) * 6, (0.0,) * 6, 1, 1, False, False, False)
            return ArmSample(now, base.T_B_F, base.q, base.tcp_pose, (0.0,) * 6, base.safety_bits, base.safety_mode,
                             base.stopped, base.estop, False, link_up=False)
        with self._state:
            T_tcp = T @ self._T_F_TCP
        pose = tuple(matrix_to_pose(T_tcp))
        speed: tuple[float, ...] = (0.0,) * 6
        if last is not None and last.link_up and now > last.t:
            dt = now - last.t
            T_last = pose_to_matrix(last.tcp_pose)
            w = Rotation.from_matrix(T_tcp[:3, :3] @ T_last[:3, :3].T).as_rotvec() / dt
            speed = tuple(float(v) for v in (*((T_tcp[:3, 3] - T_last[:3, 3]) / dt), *w))
        bits, mode = safety_word(s)
        return ArmSample(now, T, q, pose, speed, bits, mode, s.protective_stop or s.emergency_stop,
                         s.emergency_stop, moving)

    def _refresh(self) -> ArmSample:
        """Sample the arm now; a protective or emergency stop ends the running program."""
        with self._state:
            last = self._sample
        sample = self._read_arm(last)
        with self._state:
            self._sample = sample
        if sample.stopped:
            self._end_program("emergency stop" if sample.estop else "protective stop", halt=False)
        return sample

    def _sample_loop(self) -> None:
        while not self._closing.wait(self.period_s):
            try:
                self._refresh()
            except Exception:  # a bug in an arm must not silently freeze every reported value
                log.exception("rtde emulator: sampling the arm failed")

    # -- what data packages carry --------------------------------------------------------------
    def output_values(self, recipe: wire.Recipe) -> dict[str, Any]:
        """name -> value for every variable of an output recipe, from the last sample."""
        with self._state:
            s, program = self._sample, self._program
            running = program is not None
            fixed: dict[str, Any] = {
                "timestamp": s.t - self._t0, "actual_q": s.q, "target_q": s.q, "actual_TCP_pose": s.tcp_pose,
                "target_TCP_pose": s.tcp_pose, "actual_TCP_speed": s.tcp_speed, "target_TCP_speed": s.tcp_speed,
                "robot_mode": ROBOT_POWER_OFF if s.estop else ROBOT_RUNNING,
                "joint_mode": (236 if s.estop else 253,) * 6,  # 253 running, 236 power off
                "safety_mode": s.safety_mode, "safety_status": s.safety_mode, "safety_status_bits": s.safety_bits,
                "runtime_state": RUNTIME_PLAYING if running else RUNTIME_STOPPED,
                # bit 0 power on, bit 1 program running
                "robot_status_bits": (0 if s.estop else 1) | (2 if running else 0),
                "actual_digital_output_bits": self.digital_out, "speed_scaling": 1.0,
                "target_speed_fraction": 1.0, "payload": self.payload[0], "payload_cog": self.payload[1],
                "actual_main_voltage": 48.0, "actual_robot_voltage": 0.0 if s.estop else 48.0,
                "output_bit_registers0_to_31": 0, "output_bit_registers32_to_63": 0,
            }
            out: dict[str, Any] = {}
            for name, t in zip(recipe.names, recipe.types, strict=True):
                if name in fixed:
                    out[name] = fixed[name]
                elif name.startswith("output_int_register_"):
                    out[name] = self.out_int[int(name.rsplit("_", 1)[1])]
                elif name.startswith("output_double_register_"):
                    out[name] = self.out_double[int(name.rsplit("_", 1)[1])]
                else:
                    out[name] = _zero(t)
            return out

    def write_inputs(self, values: dict[str, Any]) -> None:
        """Apply one input data package: registers, and digital outputs through their masks."""
        with self._state:
            for name, v in values.items():
                if name.startswith("input_int_register_"):
                    self.in_int[int(name.rsplit("_", 1)[1])] = int(v)
                elif name.startswith("input_double_register_"):
                    self.in_double[int(name.rsplit("_", 1)[1])] = float(v)
                elif name.startswith("input_bit_register_"):
                    i = int(name.rsplit("_", 1)[1]) - 64
                    self.in_bits = self.in_bits | (1 << i) if v else self.in_bits & ~(1 << i)
                elif not name.endswith("digital_output") and not name.endswith("digital_output_mask"):
                    self.inputs[name] = v
            for bank, shift, width in (("standard", 0, 0xFF), ("configurable", 8, 0xFF), ("tool", 16, 0b11)):
                mask = int(values.get(f"{bank}_digital_output_mask", 0)) & width
                if mask:
                    value = int(values.get(f"{bank}_digital_output", 0)) & mask
                    self.digital_out = (self.digital_out & ~(mask << shift)) | (value << shift)

    # -- the script port ---------------------------------------------------------------------------
    def _serve_script(self, sock: socket.socket) -> None:
        buf = ""
        while not self._closing.is_set():
            try:
                data = sock.recv(65536)
            except OSError:
                return
            if not data:
                return
            buf += data.decode("utf-8", errors="replace")
            while True:
                name, text, buf = _split_program(buf)
                if name is None:
                    break
                self.upload(name, text)
            if len(buf) > 1 << 20:  # a peer sending text that never closes a program
                buf = buf[-(1 << 16):]

    def upload(self, name: str, text: str) -> bool:
        """A program arrived on the script port: run it if it is ur_rtde's and the arm may move."""
        if name != PROGRAM:
            self._event(f"program {name!r} received: not run (only ur_rtde's {PROGRAM} is emulated)")
            return False
        sample = self._refresh()
        if sample.stopped:
            self._event(f"program {name!r} not started: the arm is in a safety stop")
            return False
        self._end_program(f"replaced by a new {name!r}", halt=True)
        m = re.search(r"reg_offset_int\s*=\s*(?:#[^\n]*\n\s*)?(\d+)", text)
        program = _Program(name, int(m.group(1)) if m else 0)
        with self._state:
            self._program, self.program_name = program, name
            self._write_async(program, -1)  # reset_async_progress()
            self.out_int[program.offset] = READY  # signal_ready()
        self._event(f"program {name!r} started")
        threading.Thread(target=self._run_program, args=(program,), name="rtde-emulator-script", daemon=True).start()
        return True

    def program_running(self) -> bool:
        with self._state:
            return self._program is not None

    def stop_program(self, reason: str = "stopped from the dashboard") -> None:
        self._end_program(reason, halt=True)

    def _end_program(self, reason: str, *, halt: bool, only: _Program | None = None) -> None:
        with self._state:
            program = self._program
            if program is None or (only is not None and program is not only):
                return
            self._program = None
            self._motion += 1
        program.stopped.set()
        self._event(f"program {program.name!r} ended: {reason}")
        if halt:  # killing the script kills its move thread: the arm stops where it is
            with self.lock:
                if self.arm.is_moving():
                    self.arm.stop()

    def _event(self, text: str) -> None:
        log.info("rtde emulator: %s", text)
        self.events.append(text)

    # -- the control script's command loop -----------------------------------------------------
    def _run_program(self, program: _Program) -> None:
        off, executing = program.offset, False
        while not program.stopped.is_set():
            with self._state:
                cmd = self.in_int[off]
            if cmd == 0:
                executing = False
                with self._state:
                    if not program.stopped.is_set():
                        self.out_int[off] = READY
            elif not executing:
                executing = True
                if not self._process(program, cmd):
                    break
            program.stopped.wait(0.002)  # the script's sync(): one controller cycle

    def _process(self, program: _Program, cmd: int) -> bool:
        """One command; False when the program ended (stop script, an error, a safety stop)."""
        if cmd == STOP_SCRIPT:
            self._end_program("stop-script command", halt=True, only=program)
            return False
        handler = self._handlers.get(cmd)
        if handler is None and cmd not in NO_OPS:
            self._end_program(f"command {cmd} is not emulated", halt=True, only=program)
            return False
        try:
            if handler is not None and not handler(self, program):
                return False
        except DeviceError as exc:  # the arm went away mid-command: a runtime error on a controller
            self._end_program(f"command {cmd}: {exc}", halt=False, only=program)
            return False
        except Exception as exc:  # an emulator bug: end the program, or ur_rtde waits 300 s for "done"
            log.exception("rtde emulator: command %d crashed", cmd)
            self._end_program(f"command {cmd} crashed: {exc}", halt=True, only=program)
            return False
        with self._state:
            if program.stopped.is_set():
                return False
            self.out_int[program.offset] = DONE
        return True

    def _f(self, program: _Program, i: int, n: int = 1) -> list[float]:
        with self._state:
            return self.in_double[program.offset + i: program.offset + i + n]

    def _i(self, program: _Program, i: int) -> int:
        with self._state:
            return self.in_int[program.offset + i]

    def _cmd_move(self, program: _Program, kind: str) -> bool:
        target, (v, a), asynchronous = self._f(program, 0, 6), self._f(program, 6, 2), self._i(program, 1) == 1
        with self._state:
            self._motion += 1
            token = self._motion
            T_TCP_F = np.linalg.inv(self._T_F_TCP)
            if asynchronous:
                self._write_async(program, 0)  # stop_async_move() then signal_async_operation_started()
        with self.lock:
            if kind == "movel":
                job = self.arm.move_l(pose_to_matrix(target) @ T_TCP_F, v, a)
            else:
                job = self.arm.move_j(target, v, a)
        if asynchronous:
            threading.Thread(target=self._follow, args=(program, token, job, kind, True),
                             name="rtde-emulator-move", daemon=True).start()
            return True
        return self._follow(program, token, job, kind, False)

    def _follow(self, program: _Program, token: int, job: Job, kind: str, asynchronous: bool) -> bool:
        """Poll the arm's job to its end; report it as the script would. False: the program ended."""
        while True:
            with self.lock:
                st = job.poll()
            if st.done or program.stopped.is_set() or self._motion != token:
                break
            time.sleep(self.period_s)
        if program.stopped.is_set():
            return False
        if st.status == "failed":
            self._refresh()  # a protective stop ends the program as such, not as a script error
            self._end_program(f"{kind} failed: {st.message}", halt=False, only=program)
            return False
        if self._motion != token:
            return True  # a newer move or a stop took over and reports for itself
        if st.status == "succeeded" and self.on_settled is not None:
            with self.lock:
                T_B_F = np.asarray(self.arm.flange_pose(), dtype=float)
                self.on_settled(T_B_F)
        self._refresh()  # the packages after "done" carry the final pose
        if asynchronous:
            with self._state:
                if self._motion == token and not program.stopped.is_set():
                    self._write_async(program, -1)
        return not program.stopped.is_set()

    def _cmd_stop(self, program: _Program) -> bool:
        with self._state:
            self._motion += 1
            asynchronous = self.in_int[program.offset + 1] == 1
        with self.lock:
            if self.arm.is_moving():
                self.arm.stop()
        with self._state:
            if asynchronous:
                self._write_async(program, 0)
            self._write_async(program, -1)
        self._refresh()
        return True

    def _cmd_set_tcp(self, program: _Program) -> bool:
        pose = self._f(program, 0, 6)
        with self._state:
            self._tcp_pose, self._T_F_TCP = list(pose), pose_to_matrix(pose)
        self._refresh()
        return True

    def _cmd_set_payload(self, program: _Program) -> bool:
        mass, *cog = self._f(program, 0, 4)
        with self._state:
            # the script keeps the active centre of gravity when all three are zero
            keep = not any(cog)
            self.payload = (float(mass), self.payload[1] if keep else (cog[0], cog[1], cog[2]))
        return True

    def _cmd_get_tcp_offset(self, program: _Program) -> bool:
        with self._state:
            self.out_double[program.offset: program.offset + 6] = list(self._tcp_pose)
        return True

    def _cmd_is_steady(self, program: _Program) -> bool:
        s = self._refresh()
        steady = not s.moving and float(np.linalg.norm(s.tcp_speed[:3])) < 1e-3
        with self._state:
            self.out_int[program.offset + 1] = int(steady)
        return True

    def _cmd_protective_stop(self, program: _Program) -> bool:
        if self._trigger is None:
            self._end_program("protective_stop(): this arm cannot be stopped from here", halt=True, only=program)
            return False
        with self.lock:
            self._trigger()
        self._refresh()  # ends the program, as protective_stop() does on a controller
        return not program.stopped.is_set()

    _handlers: dict[int, Callable[[RtdeEmulator, _Program], bool]] = {
        MOVEJ: lambda e, p: e._cmd_move(p, "movej"),
        MOVEL: lambda e, p: e._cmd_move(p, "movel"),
        STOPL: lambda e, p: e._cmd_stop(p),
        STOPJ: lambda e, p: e._cmd_stop(p),
        SET_TCP: lambda e, p: e._cmd_set_tcp(p),
        SET_PAYLOAD: lambda e, p: e._cmd_set_payload(p),
        GET_TCP_OFFSET: lambda e, p: e._cmd_get_tcp_offset(p),
        IS_STEADY: lambda e, p: e._cmd_is_steady(p),
        PROTECTIVE_STOP: lambda e, p: e._cmd_protective_stop(p),
    }

    def _write_async(self, program: _Program, value: int) -> None:
        """write_async_progress_register of the script (call with ``_state`` held)."""
        program.async_wr_count = (program.async_wr_count + 1) % 128
        if value == 0:
            program.async_op_id = (program.async_op_id + 1) % 128
        reg = program.async_wr_count * 65536 + program.async_op_id * 16777216
        if value >= 0:
            reg += min(value, 32767) + ASYNC_RUNNING
        self.out_int[program.offset + 2] = reg


def _zero(rtde_type: str) -> Any:
    fmt = wire.TYPE_FORMATS[rtde_type]
    n = int(fmt[0]) if fmt[0].isdigit() else 0
    zero: Any = 0.0 if fmt[-1] == "d" else (False if fmt == "?" else 0)
    return (zero,) * n if n else zero


_PROGRAM_START = re.compile(r"^(?:def|sec)\s+(\w+)\s*\(\s*\)\s*:", re.MULTILINE)
_PROGRAM_END = re.compile(r"^end[ \t]*\r?$", re.MULTILINE)


def _split_program(buf: str) -> tuple[str | None, str, str]:
    """(name, text, rest) of the first complete top-level program in ``buf``, or (None, "", buf)."""
    start = _PROGRAM_START.search(buf)
    if start is None:
        return None, "", buf
    end = _PROGRAM_END.search(buf, start.end())
    if end is None:
        return None, "", buf[start.start():]
    return start.group(1), buf[start.start(): end.end()], buf[end.end():]


class _Session:
    """One RTDE connection: its recipes and, once started, the data packages sent to it."""

    def __init__(self, emu: RtdeEmulator, sock: socket.socket) -> None:
        self.emu, self.sock = emu, sock
        self._write = threading.Lock()
        self.inputs: dict[int, wire.Recipe] = {}
        self.output: wire.Recipe | None = None
        self.frequency = 500.0
        self._sending: threading.Event | None = None

    def send(self, data: bytes) -> None:
        with self._write:
            self.sock.sendall(data)

    def run(self) -> None:
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            while not self.emu._closing.is_set():
                self._dispatch(wire.read_message(self.sock))
        except (ConnectionError, OSError):
            pass
        finally:
            self._pause()

    def _dispatch(self, msg: wire.Message) -> None:
        k = msg.kind
        if k == wire.REQUEST_PROTOCOL_VERSION:
            self.send(wire.protocol_version_reply(wire.parse_protocol_version(msg.payload) == wire.PROTOCOL_VERSION))
        elif k == wire.GET_URCONTROL_VERSION:
            self.send(wire.controller_version_reply(self.emu.version))
        elif k == wire.SETUP_OUTPUTS:
            self.frequency, names = wire.parse_output_setup(msg.payload)
            recipe = wire.Recipe(1, tuple(names), tuple(wire.output_type(n) or wire.NOT_FOUND for n in names))
            self.output = recipe if recipe.complete else None
            self.send(wire.setup_reply(k, recipe))
        elif k == wire.SETUP_INPUTS:
            names = wire.parse_input_setup(msg.payload)
            recipe = wire.Recipe(len(self.inputs) + 1, tuple(names),
                                 tuple(wire.input_type(n) or wire.NOT_FOUND for n in names))
            if recipe.complete:
                self.inputs[recipe.id] = recipe
            self.send(wire.setup_reply(k, recipe))
        elif k == wire.START:
            self.send(wire.success_reply(k, True))  # first: the client reads exactly one reply
            self._start()
        elif k == wire.PAUSE:
            self._pause()
            self.send(wire.success_reply(k, True))
        elif k == wire.DATA_PACKAGE and msg.payload:
            inputs = self.inputs.get(msg.payload[0])
            if inputs is not None:
                self.emu.write_inputs(inputs.unpack(msg.payload[1:]))
        # text messages and anything else: ignored, as a controller ignores what it cannot use

    def _start(self) -> None:
        if self.output is None or self._sending is not None:
            return
        self._sending = threading.Event()
        threading.Thread(target=self._send_loop, args=(self.output, self._sending), name="rtde-emulator-out",
                         daemon=True).start()

    def _pause(self) -> None:
        if self._sending is not None:
            self._sending.set()
            self._sending = None

    def _send_loop(self, recipe: wire.Recipe, stop: threading.Event) -> None:
        period = max(1.0 / self.frequency if self.frequency > 0 else 0.002, self.emu.period_s)
        next_t = time.monotonic()
        while not stop.is_set() and not self.emu._closing.is_set():
            if not self.emu._sample.link_up:  # the controller is gone: so is its connection
                with contextlib.suppress(OSError):
                    self.sock.shutdown(socket.SHUT_RDWR)
                return
            try:
                self.send(wire.data_package(recipe, self.emu.output_values(recipe)))
            except OSError:
                return
            next_t = max(next_t + period, time.monotonic())
            stop.wait(next_t - time.monotonic())


# -- the twin behind it: ``python -m screwdrive.devices.emulators.rtde`` ---------------------------
def twin_protective_stop(arm: Any) -> Callable[[], None] | None:
    """triggerProtectiveStop on the twin's SimArm: a latched protective stop whose cause is already
    gone (it unlocks once the controller's 5 s have passed). None for an arm that is not the twin's."""
    world = getattr(arm, "world", None)
    if world is None or not hasattr(world, "add_collision"):
        return None

    def trigger() -> None:
        # counted, persisted and withdrawn like any protective stop of the twin's arm
        world.add_collision(world.clock.now(), "arm", "protective stop (triggerProtectiveStop)", cause_s=0.0,
                            kind="protective_stop")

    return trigger


def main(argv: Sequence[str] | None = None) -> int:
    """Serve RTDE, the script port and the dashboard in front of the twin's arm (wall clock)."""
    p = argparse.ArgumentParser(prog="python -m screwdrive.devices.emulators.rtde", description=main.__doc__)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--rtde-port", type=int, default=30004)
    p.add_argument("--script-port", type=int, default=30003)
    p.add_argument("--dashboard-port", type=int, default=29999)
    p.add_argument("--unlock-wait-s", type=float, default=5.0)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    from screwdrive.devices.cell import default_cell_path, load_cell
    from screwdrive.devices.clock import WallClock
    from screwdrive.devices.emulators.dashboard import DashboardEmulator

    cell = load_cell(default_cell_path(), WallClock())
    lock = threading.RLock()
    rtde = RtdeEmulator(cell.arm, args.host, args.rtde_port, args.script_port, lock,
                        protective_stop=twin_protective_stop(cell.arm))
    dashboard = DashboardEmulator(args.host, args.dashboard_port, unlock_wait_s=args.unlock_wait_s, arm=cell.arm,
                                  lock=lock, program=rtde)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    rtde.start()
    dashboard.start()
    print("ready", flush=True)
    done.wait()
    dashboard.stop()
    rtde.stop()
    cell.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
