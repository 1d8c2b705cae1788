"""Sim devices: the ``screwdrive.devices.interfaces`` protocols acting on a :class:`SimWorld` over its clock.

Every command returns a job at once. A job's state is a closed-form function of the clock and
the world's fault intervals (motion time = elapsed time minus time halted by the base scanners),
so it does not matter how often, or how late, anyone polls. Nothing here reads the wall clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp
from screwdrive.devices.interfaces import (
    ArmSafety,
    BaseState,
    DeviceError,
    DoneJob,
    Frame,
    Job,
    JobState,
    TighteningResult,
    failed_job,
)
from screwdrive.devices.sim.render import ArmRenderOptions, StationRenderOptions, render_arm_view, render_station_view
from screwdrive.devices.sim.world import INF, AttemptTruth, SimWorld, planar_pose
from screwdrive.perception.geometry import CameraIntrinsics, compose, invert, make_pose, rotation_angle

LINK_DOWN = "LINK_DOWN"


class SimJob:
    """A job whose state comes from ``evaluate(t_now) -> JobState``; cancel freezes it."""

    def __init__(self, world: SimWorld, device: str, evaluate: Callable[[float], JobState],
                 on_cancel: Callable[[float], None] | None = None):
        self.world = world
        self.device = device
        self._evaluate = evaluate
        self._on_cancel = on_cancel
        self._final: JobState | None = None

    def poll(self) -> JobState:
        if self._final is not None:
            return self._final
        st = self._evaluate(self.world.clock.now())
        if st.done:
            self._final = st
        return st

    def cancel(self) -> None:
        if self._final is not None:
            return
        st = self.poll()
        if st.done:
            return
        t = self.world.clock.now()
        if self._on_cancel is not None:
            self._on_cancel(t)
        self._final = JobState("cancelled", st.progress, f"{self.device}: cancelled", "CANCELLED")

    def finish(self, state: JobState) -> None:
        """End the job from outside (stop(), a newer command)."""
        if self._final is None:
            self._final = state


def _trapezoid_time(d: float, v: float, a: float) -> float:
    """Duration of a rest-to-rest trapezoidal (or triangular) profile over distance d."""
    if d <= 0:
        return 0.0
    if a <= 0:
        return d / v
    if d < v * v / a:
        return 2.0 * math.sqrt(d / a)
    return d / v + v / a


def _trapezoid_s(tau: float, T: float, d: float, v: float, a: float) -> float:
    """Fraction of the path covered after ``tau`` seconds of a T-second profile."""
    if T <= 0 or tau >= T:
        return 1.0
    if tau <= 0:
        return 0.0
    ta = min(v / a, T / 2) if a > 0 else 0.0
    vp = a * ta if a > 0 else d / T
    if tau < ta:
        s = 0.5 * a * tau * tau
    elif tau <= T - ta:
        s = 0.5 * a * ta * ta + vp * (tau - ta)
    else:
        r = T - tau
        s = d - 0.5 * a * r * r
    return min(max(s / d if d > 0 else 1.0, 0.0), 1.0)


# ---------------------------------------------------------------------------------------------
# Mobile base


def _halt(device, command: str) -> None:
    """Stop a moving sim device now (base or arm): the motion ends where it is, its job is cancelled
    with code STOPPED, and the halt time is recorded for the safety figures."""
    t = device.world.clock.now()
    device.world.stats.halt_times.append(t)
    device.world.log("halt", device.name, command)
    _cut_motion(device, t, "stopped", "STOPPED")


def _cut_motion(device, t: float, why: str, code: str) -> None:
    """End a sim device's running motion where it is at ``t`` and cancel its job with ``code``
    (STOPPED by a halt, SUPERSEDED by a newer command)."""
    if device._job is not None:
        device._job.poll()
    if device._motion is not None:
        device._halt_at(t)
        if device._job is not None:
            device._job.finish(JobState("cancelled", 0.0, f"{device.name}: {why}", code))


class SimMobileBase:
    """A MiR100 on the twin: navigation, docking to a marker, scanner safety stops."""

    name = "base"

    def __init__(self, world: SimWorld):
        self.world = world
        g = world.geometry
        self._pose = planar_pose(*g.start_pose)
        self._at_goal: str | None = None
        self._docked: str | None = None
        self._job: SimJob | None = None
        self._motion: dict | None = None  # the running motion (kind, t0, T, from, to, target)

    def _check(self) -> None:
        if self.world.dropped(self.name, self.world.clock.now()):
            raise DeviceError(self.name, LINK_DOWN, "MiR REST API not answering")

    def _motion_state(self, t: float) -> tuple[np.ndarray, float, str | None]:
        """(pose, progress, failure code) of the running motion at t."""
        m = self._motion
        t_drop = self.world.drop_start(self.name, m["t0"], t)
        t_eval = min(t, t_drop) if t_drop is not None else t
        moving = (t_eval - m["t0"]) - self.world.halted_time(m["t0"], t_eval)
        s = 1.0 if m["T"] <= 0 else min(max(moving / m["T"], 0.0), 1.0)
        a, b = m["from"], m["to"]
        xy = (1 - s) * a[:2] + s * b[:2]
        dyaw = (b[2] - a[2] + 180.0) % 360.0 - 180.0
        pose = planar_pose(xy[0], xy[1], a[2] + s * dyaw) if s < 1.0 else m["target"]
        return pose, s, (LINK_DOWN if t_drop is not None else None)

    def _start(self, kind: str, target: np.ndarray, T: float, goal: str | None, marker: str | None) -> Job:
        t = self.world.clock.now()
        self._settle(t)
        self.world.motion_command(self.name, kind, t)
        T *= self.world.slow_factor(self.name, t)
        yaw0 = math.degrees(Rotation.from_matrix(self._pose[:3, :3]).as_euler("xyz")[2])
        yaw1 = math.degrees(Rotation.from_matrix(target[:3, :3]).as_euler("xyz")[2])
        self._motion = {"kind": kind, "t0": t, "T": T, "target": target, "goal": goal, "marker": marker,
                        "from": np.array([self._pose[0, 3], self._pose[1, 3], yaw0]),
                        "to": np.array([target[0, 3], target[1, 3], yaw1])}
        self._at_goal = None
        self._docked = None
        self.world.mark_phase("docking" if kind == "dock" else "navigating", t)
        motion = self._motion

        def evaluate(now: float) -> JobState:
            if self._motion is not motion:
                return JobState("cancelled", 0.0, f"{self.name}: superseded", "SUPERSEDED")
            pose, s, code = self._motion_state(now)
            if code:
                self._finish_motion(pose, None, None)
                return JobState("failed", s, f"{self.name}: link down during {kind}", code)
            if s >= 1.0:
                self._finish_motion(pose, goal, marker)
                return JobState("succeeded", 1.0, f"{self.name}: {kind} done")
            msg = "paused: safety field violated" if self.world.base_halted(now) else kind
            return JobState("running", s, f"{self.name}: {msg}")

        self._job = SimJob(self.world, self.name, evaluate, on_cancel=self._halt_at)
        return self._job

    def _finish_motion(self, pose: np.ndarray, goal: str | None, marker: str | None) -> None:
        self._pose = pose
        self._at_goal, self._docked = goal, marker
        self._motion = None

    def _halt_at(self, t: float) -> None:
        if self._motion is not None:
            pose, _, _ = self._motion_state(t)
            self._finish_motion(pose, None, None)

    def _settle(self, t: float) -> None:
        """Bring the running job's effect on the pose up to date (a newer command supersedes it)."""
        _cut_motion(self, t, "superseded", "SUPERSEDED")

    def navigate(self, goal: str) -> Job:
        t = self.world.clock.now()
        if self.world.dropped(self.name, t):
            return failed_job(self.name, LINK_DOWN, "link down, navigate refused")
        if goal not in self.world.geometry.goals:
            return failed_job(self.name, "UNKNOWN_GOAL", f"no goal named {goal!r}")
        target = planar_pose(*self.world.geometry.goals[goal])
        dist = float(np.linalg.norm(target[:2, 3] - self._pose[:2, 3]))
        bm = self.world.profile.base
        T = bm.nav_overhead_s.value + dist / bm.nav_speed_m_s.value if dist > 1e-6 else 0.5
        return self._start("navigate", target, T, goal, None)

    def dock(self, marker: str) -> Job:
        t = self.world.clock.now()
        if self.world.dropped(self.name, t):
            return failed_job(self.name, LINK_DOWN, "link down, dock refused")
        markers = self.world.geometry.markers
        if marker not in markers:
            return failed_job(self.name, "UNKNOWN_MARKER", f"no marker named {marker!r}")
        self._settle(t)
        nominal = planar_pose(*markers[marker].dock_pose)
        if np.linalg.norm(nominal[:2, 3] - self._pose[:2, 3]) > 2.0:
            return failed_job(self.name, "MARKER_NOT_FOUND", f"marker {marker!r} not in view (> 2 m away)")
        first = not any(e.kind == "docked" for e in self.world.events)
        err = self.world.dock_error if first else self.world.draw_dock_error()
        target = self.world.docked_pose(marker, err)
        T = float(self.world.profile.base.docking_s.draw(self.world.rng["docking"]))
        job = self._start("dock", target, max(T, 1.0), None, marker)
        self.world.log("docked", self.name, f"dock to {marker}", error=err)
        return job

    def undock(self) -> Job:
        t = self.world.clock.now()
        if self.world.dropped(self.name, t):
            return failed_job(self.name, LINK_DOWN, "link down, undock refused")
        self._settle(t)
        if self._docked is None:
            return DoneJob(JobState("succeeded", 1.0, f"{self.name}: not docked"))
        target = compose(self._pose, planar_pose(-0.4, 0.0, 0.0))  # back off 0.4 m
        return self._start("undock", target, self.world.profile.base.undock_s.value, None, None)

    def _current_pose(self) -> np.ndarray:
        """The platform's true pose now, without the link check (world truth for the other sim devices)."""
        if self._motion is not None:
            return self._motion_state(self.world.clock.now())[0]
        return self._pose

    def pose(self) -> np.ndarray:
        self._check()
        t = self.world.clock.now()
        if self._job is not None:
            self._job.poll()
        if self._motion is not None:
            return self._motion_state(t)[0].copy()
        return self._pose.copy()

    def state(self) -> BaseState:
        self._check()
        t = self.world.clock.now()
        if self._job is not None:
            self._job.poll()
        field = any(fs.active(t) for fs in self.world.faults_of("base_safety_stop"))
        halted = self.world.base_halted(t)
        if field:
            mode, msg = "paused", "protective field violated"
        elif halted:
            mode, msg = "emergency_stop", "field clear; waiting for operator acknowledgement"
        elif self._motion is not None:
            mode, msg = ("docking" if self._motion["kind"] == "dock" else "executing"), self._motion["kind"]
        elif self._docked is not None:
            mode, msg = "docked", f"docked at {self._docked}"
        else:
            mode, msg = "ready", ""
        return BaseState(mode, self._at_goal, self._docked, field, msg)

    def stop(self) -> None:
        _halt(self, "stop()")


# ---------------------------------------------------------------------------------------------
# Arm


_UR5E_DH = (  # (d, a, alpha) per joint, metres / radians: Universal Robots' published DH parameters
    (0.1625, 0.0, math.pi / 2),
    (0.0, -0.425, 0.0),
    (0.0, -0.3922, 0.0),
    (0.1333, 0.0, math.pi / 2),
    (0.0997, 0.0, -math.pi / 2),
    (0.0996, 0.0, 0.0),
)


def ur5e_fk(q: Sequence[float]) -> np.ndarray:
    """T_B_F of a UR5e for joint angles q (standard DH)."""
    T = np.eye(4)
    for (d, a, alpha), th in zip(_UR5E_DH, q, strict=True):
        ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(alpha), math.sin(alpha)
        T = T @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                          [0, sa, ca, d], [0, 0, 0, 1.0]])
    return T


class SimArm:
    """A UR5e on the twin: Cartesian and joint moves at the commanded speed, repeatability noise,
    safeguard halts from the base scanners and protective stops from the scenario."""

    name = "arm"

    def __init__(self, world: SimWorld):
        self.world = world
        self._q = np.asarray(world.geometry.home_q, dtype=float)
        self._pose = ur5e_fk(self._q)
        self._job: SimJob | None = None
        self._motion: dict | None = None

    def _check(self) -> None:
        if self.world.dropped(self.name, self.world.clock.now()):
            raise DeviceError(self.name, LINK_DOWN, "RTDE connection lost")

    def _state_at(self, m: dict, t: float) -> tuple[np.ndarray, np.ndarray, float, str | None, float]:
        """(pose, q, progress, failure code, time the motion stopped) of motion m at t."""
        w = self.world
        t_fail, code = t, None
        t_p = w.protective_stop_start(m["t0"], t)
        t_d = w.drop_start(self.name, m["t0"], t)
        for tf, c in ((t_p, "PROTECTIVE_STOP"), (t_d, LINK_DOWN)):
            if tf is not None and tf <= t_fail:
                t_fail, code = tf, c
        moving = ((t_fail - m["t0"]) - w.halted_time(m["t0"], t_fail)) / m["slow"]
        s = 1.0 if m["T"] <= 0 else _trapezoid_s(moving, m["T"], m["d"], m["v"], m["a"])
        if s >= 1.0:
            return m["target"], m["q1"], 1.0, code, t_fail
        pos = (1 - s) * m["p0"] + s * m["p1"]
        rot = m["slerp"](s)
        q = (1 - s) * m["q0"] + s * m["q1"]
        pose = make_pose(rot, pos) if m["kind"] == "move_l" else ur5e_fk(q)
        return pose, q, s, code, t_fail

    def _start(self, kind: str, target: np.ndarray, q1: np.ndarray, d: float, v: float, a: float) -> Job:
        t = self.world.clock.now()
        self._settle(t)
        T = _trapezoid_time(d, v, a)
        slow = self.world.slow_factor(self.name, t)  # a slow controller plays the same profile slower
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([self._pose[:3, :3], target[:3, :3]])))
        m = {"kind": kind, "t0": t, "T": T, "slow": slow, "d": max(d, 1e-12), "v": v, "a": a, "target": target,
             "p0": self._pose[:3, 3].copy(), "p1": target[:3, 3].copy(), "slerp": slerp,
             "q0": self._q.copy(), "q1": q1}
        self._motion = m
        self.world.mark_phase("arm_moving", t)

        def evaluate(now: float) -> JobState:
            if self._motion is not m:
                return JobState("cancelled", 0.0, f"{self.name}: superseded", "SUPERSEDED")
            pose, q, s, code, _ = self._state_at(m, now)
            if code is not None:
                self._end(pose, q)
                what = "protective stop" if code == "PROTECTIVE_STOP" else "link down"
                return JobState("failed", s, f"{self.name}: {what} during {kind}", code)
            if s >= 1.0:
                self._end(pose, q)
                return JobState("succeeded", 1.0, f"{self.name}: {kind} done")
            msg = "safeguard stop (base scanner)" if self.world.base_halted(now) else kind
            return JobState("running", s, f"{self.name}: {msg}")

        self._job = SimJob(self.world, self.name, evaluate, on_cancel=self._halt_at)
        return self._job

    def _end(self, pose: np.ndarray, q: np.ndarray) -> None:
        self._pose, self._q, self._motion = pose, np.asarray(q, float), None

    def _halt_at(self, t: float) -> None:
        if self._motion is not None:
            pose, q, _, _, _ = self._state_at(self._motion, t)
            self._end(pose, q)

    def _settle(self, t: float) -> None:
        """Bring the running job's effect on the pose up to date (a newer command supersedes it)."""
        _cut_motion(self, t, "superseded", "SUPERSEDED")

    def _refuse(self, command: str, speed: float, acceleration: float) -> Job | None:
        t = self.world.clock.now()
        if self.world.dropped(self.name, t):
            return failed_job(self.name, LINK_DOWN, f"link down, {command} refused")
        self.world.motion_command(self.name, command, t)
        if self.world.protective_stop_latched(t):
            return failed_job(self.name, "PROTECTIVE_STOP", f"protective stop: {command} refused until unlocked")
        if not (speed > 0 and acceleration > 0):
            return failed_job(self.name, "INVALID", f"{command}: speed and acceleration must be > 0")
        return None

    def _noisy(self, T: np.ndarray) -> np.ndarray:
        """The attained pose: commanded plus the arm's repeatability noise."""
        arm, rng = self.world.profile.arm, self.world.rng["arm"]
        dt = rng.normal(0.0, arm.repeatability_mm.scale / 1000.0, 3)
        dr = rng.normal(0.0, math.radians(arm.repeatability_deg.scale), 3)
        out = T.copy()
        out[:3, :3] = Rotation.from_rotvec(dr).as_matrix() @ T[:3, :3]
        out[:3, 3] = T[:3, 3] + dt
        return out

    def move_l(self, T_B_F: np.ndarray, speed: float, acceleration: float) -> Job:
        refused = self._refuse("move_l", speed, acceleration)
        if refused is not None:
            return refused
        T_B_F = np.asarray(T_B_F, dtype=float)
        if T_B_F.shape != (4, 4):
            return failed_job(self.name, "INVALID", "move_l needs a 4x4 pose")
        self._settle(self.world.clock.now())
        v = min(speed, self.world.profile.arm.max_tcp_speed_m_s.value)
        d_lin = float(np.linalg.norm(T_B_F[:3, 3] - self._pose[:3, 3]))
        d_rot = rotation_angle(compose(invert(self._pose), T_B_F)) * 0.1  # UR: ~0.1 m per rad at the TCP
        return self._start("move_l", self._noisy(T_B_F), self._q.copy(), max(d_lin, d_rot), v, acceleration)

    def move_j(self, q: Sequence[float], speed: float, acceleration: float) -> Job:
        refused = self._refuse("move_j", speed, acceleration)
        if refused is not None:
            return refused
        q1 = np.asarray(q, dtype=float)
        if q1.shape != (6,):
            return failed_job(self.name, "INVALID", "move_j needs 6 joint angles")
        self._settle(self.world.clock.now())
        v = min(speed, self.world.profile.arm.max_joint_speed_rad_s.value)
        d = float(np.max(np.abs(q1 - self._q)))
        return self._start("move_j", self._noisy(ur5e_fk(q1)), q1, d, v, acceleration)

    def _current(self) -> tuple[np.ndarray, np.ndarray]:
        t = self.world.clock.now()
        if self._job is not None:
            self._job.poll()
        if self._motion is not None:
            pose, q, _, _, _ = self._state_at(self._motion, t)
            return pose, q
        return self._pose, self._q

    def flange_pose(self) -> np.ndarray:
        self._check()
        return self._current()[0].copy()

    def tcp_pose(self, T_F_TCP: np.ndarray) -> np.ndarray:
        return compose(self.flange_pose(), np.asarray(T_F_TCP, dtype=float))

    def joints(self) -> np.ndarray:
        """Joint angles; after a move_l the twin keeps the last joint-space configuration (no IK)."""
        self._check()
        return np.asarray(self._current()[1], float).copy()

    def is_moving(self) -> bool:
        self._check()
        t = self.world.clock.now()
        if self._job is not None:
            self._job.poll()
        return self._motion is not None and not self.world.base_halted(t)

    def safety(self) -> ArmSafety:
        self._check()
        t = self.world.clock.now()
        if self._job is not None:
            self._job.poll()
        if self.world.protective_stop_latched(t):
            cause = "cause present" if self.world.protective_stop_cause(t) else "cleared; unlock needed"
            return ArmSafety(True, False, "protective_stop", f"protective stop ({cause})")
        if self.world.base_halted(t):
            return ArmSafety(False, False, "safeguard_stop", "halted by the base's scanner field")
        return ArmSafety(False, False, "normal", "")

    def stop(self) -> None:
        _halt(self, "stopL")

    def unlock_protective_stop(self) -> bool:
        self._check()
        t = self.world.clock.now()
        if self.world.protective_stop_cause(t):
            return False
        for fs in self.world.faults_of("arm_protective_stop"):
            if fs.start <= t:
                fs.unlocked = True
        self.world.log("unlock", self.name, "unlockProtectiveStop")
        return True


# ---------------------------------------------------------------------------------------------
# Screwdriver


class SimScrewdriver:
    """A Kolver controller on the twin. A tightening succeeds when the true TCP sits on a free hole
    within its allowance (paper eq. 25, chamfer counted), tilt included."""

    name = "screwdriver"
    # Its counter is part of the twin's physical state (kept across crashes with --sim-state), as a
    # real controller keeps its own across a restart of the robot PC.
    result_counter_persists = True

    def __init__(self, world: SimWorld, arm: SimArm, base: SimMobileBase):
        self.world = world
        self.arm = arm
        self.base = base
        self._program = 1
        self._seq = 0
        self._last: TighteningResult | None = None
        self._job: SimJob | None = None
        self._running = False
        self._pending: dict | None = None  # the running tightening, for sim.state (crash persistence)

    def _dropped(self) -> bool:
        return self.world.dropped(self.name, self.world.clock.now())

    def select_program(self, program: int) -> Job:
        if self._dropped():
            return failed_job(self.name, LINK_DOWN, "serial link down, select_program refused")
        t0 = self.world.clock.now()
        T = self.world.profile.screwdriver.program_select_s.value * self.world.slow_factor(self.name, t0)

        def evaluate(now: float) -> JobState:
            if self.world.drop_start(self.name, t0, now) is not None:
                return JobState("failed", 0.0, f"{self.name}: link down", LINK_DOWN)
            if now - t0 >= T:
                self._program = int(program)
                return JobState("succeeded", 1.0, f"{self.name}: program {program}", result=int(program))
            return JobState("running", (now - t0) / T if T > 0 else 0.0, f"{self.name}: selecting")

        return SimJob(self.world, self.name, evaluate)

    def truth_at_contact(self, t: float) -> AttemptTruth:
        """Where the true TCP tip is against the nearest hole (world truth: true pose, true tool)."""
        w, part = self.world, self.world.part
        sd = w.profile.screwdriver
        T_B_TCP = compose(self.arm._current()[0], w.T_F_TCP)
        T_B_P = w.T_B_P(self.base._current_pose())
        tip = invert(T_B_P) @ np.append(T_B_TCP[:3, 3], 1.0)  # tip in the part frame
        tool_z = T_B_P[:3, :3].T @ T_B_TCP[:3, 2]  # tool axis in the part frame (points into the part)
        tilt = math.degrees(math.acos(min(1.0, max(-1.0, -float(tool_z[2])))))
        best = None
        for h in part.holes:
            dx, dy = tip[0] * 1000 - h.x_mm, tip[1] * 1000 - h.y_mm
            lat = math.hypot(dx, dy)
            if best is None or lat < best[1]:
                best = (h, lat, tip[2] * 1000 - h.z_mm)
        h, lat, axial = best
        tipmm = (float(tip[0] * 1000), float(tip[1] * 1000), float(tip[2] * 1000))  # campaign truth record
        tilt_term = math.tan(math.radians(tilt)) * sd.engagement_mm.value
        mis = lat + tilt_term
        allow = h.max_misalignment_mm
        reach = max(h.chamfer_mm, h.diameter_mm) / 2 + h.screw_diameter_mm / 2
        if lat > reach:
            return AttemptTruth(t, None, lat, tilt, axial, mis, allow, False, "NO_ENGAGE", tipmm)
        if abs(axial) > sd.contact_window_mm.value:
            return AttemptTruth(t, h.id, lat, tilt, axial, mis, allow, False, "NO_ENGAGE", tipmm)
        if mis > allow:
            code = "ANGLE_MAX" if tilt_term > lat else "CROSS_THREAD"
            return AttemptTruth(t, h.id, lat, tilt, axial, mis, allow, False, code, tipmm)
        return AttemptTruth(t, h.id, lat, tilt, axial, mis, allow, True, "OK", tipmm)

    def _trace(self, code: str, T: float, rng: np.random.Generator) -> tuple[tuple[float, float, float], ...]:
        sd = self.world.profile.screwdriver
        target = sd.target_torque_nm.value
        final = float(sd.final_angle_deg.draw(rng))
        n = max(int(T * 100), 10)  # 100 Hz samples
        ts = np.linspace(0.0, T, n)
        x = ts / T
        if code == "OK":
            angle = final * x
            ramp = np.clip((x - 0.85) / 0.15, 0.0, None) ** 1.5  # final tightening after the head seats
            torque = np.where(x < 0.85, 0.15 + 0.1 * x, 0.25 + (target - 0.25) * ramp)
        elif code in ("CROSS_THREAD", "TORQUE_HIGH"):
            angle = 0.15 * final * np.minimum(x * 3, 1.0)
            torque = np.minimum(0.2 + 4 * target * x, 1.3 * target)
        elif code == "ANGLE_MIN":  # the screw head already seated
            angle = 8.0 * x
            torque = np.minimum(0.2 + 10 * target * x, 1.05 * target)
        elif code in ("NO_ENGAGE", "ANGLE_MAX"):
            angle = 1.4 * final * x
            torque = np.full(n, 0.12)
        else:  # TORQUE_LOW: the thread strips before the target
            angle = 1.2 * final * x
            torque = np.where(x < 0.85, 0.15 + 0.1 * x, 0.25 + 0.4 * target * (x - 0.85) / 0.15)
        torque = torque + rng.normal(0.0, sd.torque_noise_nm.value, n)
        return tuple((float(a), float(b), float(c)) for a, b, c in zip(ts, torque, angle, strict=True))

    def start(self) -> Job:
        w = self.world
        t0 = w.clock.now()
        if self._dropped():
            return failed_job(self.name, LINK_DOWN, "serial link down, start refused")
        if self._running:
            return failed_job(self.name, "BUSY", "a tightening is running")
        if w.any_stop(t0):
            w.stats.screws_started_during_stop += 1
            w.log("screw_during_stop", self.name, "start during a safety stop")
        w.mark_phase("tightening", t0)
        rng = w.rng["screwdriver"]
        truth = self.truth_at_contact(t0)
        code = truth.code
        double = truth.hole is not None and truth.hole in w.screwed and code != "NO_ENGAGE"
        if double:
            code = "ANGLE_MIN"
        else:
            injected = w.take_nok(truth.hole, t0) if code == "OK" else None
            code = injected or code
        T = float(w.profile.screwdriver.tighten_time_s.draw(rng)) * w.slow_factor(self.name, t0)
        trace = self._trace(code, T, rng)
        program = self._program
        self._running = True
        final = {"done": False}
        self._pending = {"t0": t0, "truth": truth, "code": code, "program": program, "T": T, "trace": trace,
                         "double": double, "final": final}
        w.changed()  # the controller is turning: persisted before this returns

        def evaluate(now: float) -> JobState:
            t_drop = w.drop_start(self.name, t0, now)
            if t_drop is not None:
                self._running = False
                self._pending = None
                return JobState("failed", 0.0, f"{self.name}: link down during tightening", LINK_DOWN)
            if now - t0 < T:
                return JobState("running", (now - t0) / T, f"{self.name}: tightening")
            if not final["done"]:
                final["done"] = True
                self._complete(t0, truth, code, program, T, trace, double)
            r = self._last
            return JobState("succeeded" if r.ok else "failed", 1.0, f"{self.name}: {r.code}",
                            None if r.ok else r.code, r)

        def on_cancel(now: float) -> None:
            # An aborted rundown is a NOK result on a real controller (the motor stopped before the
            # torque was reached): record it, so a re-check after a halt or crash knows the outcome.
            # The screw is not seated, so driving it again later is no double screw.
            self._running = False
            w.log("abort", self.name, "tightening aborted")
            if not final["done"] and now - t0 < T:
                final["done"] = True
                cut = tuple(sample for sample in trace if sample[0] <= now - t0) or trace[:1]
                self._complete(t0, truth, "ABORTED", program, now - t0, cut, False)

        self._job = SimJob(w, self.name, evaluate, on_cancel)
        return self._job

    def _complete(self, t0: float, truth: AttemptTruth, code: str, program: int, T: float,
                  trace: tuple, double: bool) -> None:
        w = self.world
        self._running = False
        self._pending = None
        self._seq += 1
        ok = code == "OK"
        torque, angle = trace[-1][1], trace[-1][2]
        self._last = TighteningResult(self._seq, ok, program, round(torque, 3), round(angle, 1), code, round(T, 3),
                                      trace, raw=f"{self._seq};{program};{'OK' if ok else 'NOK'};{torque:.2f};"
                                                 f"{angle:.0f};{code}")
        attempt = AttemptTruth(t0, truth.hole, truth.lateral_mm, truth.tilt_deg, truth.axial_mm,
                               truth.misalignment_mm, truth.allowance_mm, ok, code, truth.tip_P_mm)
        w.attempts.append(attempt)
        w.stats.tightenings += 1
        if double:
            w.stats.double_screws += 1
            w.log("double_screw", self.name, f"screw into hole {truth.hole}, which already holds one",
                  hole=truth.hole)
        if ok and truth.hole is not None:
            w.screwed.add(truth.hole)
        w.log("tightening", self.name, code, hole=truth.hole, misalignment_mm=truth.misalignment_mm)
        w.changed()  # the result is stored (and the screw seated): persisted at once

    def last_result(self) -> TighteningResult | None:
        if self._dropped():
            raise DeviceError(self.name, LINK_DOWN, "serial link down")
        if self._job is not None:
            self._job.poll()
        return self._last

    def abort(self) -> None:
        if self._job is not None:
            self._job.cancel()


# ---------------------------------------------------------------------------------------------
# Cameras and workstation


class _SimCamera:
    """Shared capture logic: an exposure of ``frame_time_s``, rendered when the job completes."""

    def __init__(self, world: SimWorld, name: str, device: str, intrinsics: CameraIntrinsics, frame_time: float):
        self.world = world
        self.name = name
        self._device = device
        self.intrinsics = intrinsics
        self._frame_time = frame_time
        self._seq = 0

    def _render(self, t: float) -> tuple[np.ndarray, object]:
        raise NotImplementedError

    def capture(self) -> Job:
        w = self.world
        t0 = w.clock.now()
        if w.dropped(self._device, t0):
            return failed_job(self.name, LINK_DOWN, f"camera {self.name} not answering")
        w.mark_phase("capturing", t0)
        T = self._frame_time * w.slow_factor(self._device, t0)
        snapshot = self._snapshot(t0)  # the scene as it is during the exposure
        self._seq += 1
        seq = self._seq
        frame: dict = {}

        def evaluate(now: float) -> JobState:
            if w.drop_start(self._device, t0, now) is not None:
                return JobState("failed", 0.0, f"{self.name}: link down during capture", LINK_DOWN)
            if now - t0 < T:
                return JobState("running", (now - t0) / T, f"{self.name}: exposing")
            if "f" not in frame:
                image, truth = self._render_snapshot(snapshot)
                frame["f"] = Frame(self.name, image, t0, self.intrinsics, seq, truth)
            return JobState("succeeded", 1.0, f"{self.name}: frame {seq}", result=frame["f"])

        return SimJob(w, self.name, evaluate)

    def _snapshot(self, t: float) -> dict:
        raise NotImplementedError

    def _render_snapshot(self, snap: dict) -> tuple[np.ndarray, object]:
        raise NotImplementedError


class SimArmCamera(_SimCamera):
    """The Basler arm camera: renders the part through the TRUE flange pose and camera extrinsic."""

    def __init__(self, world: SimWorld, arm: SimArm, base: SimMobileBase, name: str = "arm_camera"):
        m = world.profile.arm_camera
        super().__init__(world, name, "arm_camera", world.geometry.arm_intrinsics, m.frame_time_s.value)
        self.arm, self.base = arm, base

    def _snapshot(self, t: float) -> dict:
        w = self.world
        T_B_C = compose(self.arm._current()[0], w.T_F_C)
        T_C_P = compose(invert(T_B_C), w.T_B_P(self.base._current_pose()))
        return {"T_C_P": T_C_P, "glare": w.glare_holes(t), "blobs": w.extra_blobs(t),
                "screwed": tuple(sorted(w.screwed))}

    def _render_snapshot(self, snap: dict) -> tuple[np.ndarray, object]:
        m = self.world.profile.arm_camera
        opts = ArmRenderOptions(blur_sigma_px=m.blur_sigma_px.value,
                                read_noise_dn=m.read_noise_e.value / m.electrons_per_dn,
                                electrons_per_dn=m.electrons_per_dn, vignetting=m.vignetting.value,
                                glare_holes=snap["glare"], extra_blobs_mm=snap["blobs"],
                                screwed_holes=snap["screwed"])
        if snap["T_C_P"][2, 3] <= 0.01:
            raise DeviceError(self.name, "NO_VIEW", "the part is not in front of the camera")
        r = render_arm_view(self.world.part, snap["T_C_P"], self.intrinsics, self.world.rng["arm_camera"], opts)
        return r.image, r.truth


class SimStationCamera(_SimCamera):
    """A C922 on the workstation, at its true (slightly off-nominal) pose."""

    def __init__(self, world: SimWorld, name: str, workstation: SimWorkstation):
        m = world.profile.station_camera
        super().__init__(world, name, name, world.geometry.station_intrinsics[name], m.frame_time_s.value)
        self.workstation = workstation

    def _snapshot(self, t: float) -> dict:
        w = self.world
        T_C_WS = invert(w.T_WS_C[self.name])
        return {"T_C_P": compose(T_C_WS, w.T_WS_P), "T_C_G": compose(T_C_WS, w.geometry.T_WS_G),
                "lights": self.workstation._lights_at(t)}

    def _render_snapshot(self, snap: dict) -> tuple[np.ndarray, object]:
        m = self.world.profile.station_camera
        opts = StationRenderOptions(blur_sigma_px=m.blur_sigma_px.value, noise_sigma_dn=m.noise_sigma_dn.value,
                                    vignetting=m.vignetting.value, light_gradient=m.light_gradient.value,
                                    jpeg_quality=int(m.jpeg_quality.value), T_C_G=snap["T_C_G"],
                                    light_level=1.0 if snap["lights"] else 0.45)
        r = render_station_view(self.world.part, snap["T_C_P"], self.intrinsics, self.world.rng[self.name], opts)
        return r.image, r.truth


class SimWorkstation:
    """The Raspberry Pi workstation: two cameras, LED panels, the pneumatic gripper's sensor."""

    name = "workstation"

    def __init__(self, world: SimWorld):
        self.world = world
        self._lights: list[tuple[float, bool]] = [(-INF, True)]  # (time it takes effect, on)
        self.cameras: dict[str, SimStationCamera] = {
            n: SimStationCamera(world, n, self) for n in sorted(world.geometry.T_WS_C)}

    def _lights_at(self, t: float) -> bool:
        return [on for tt, on in self._lights if tt <= t][-1]

    def set_lights(self, on: bool) -> Job:
        t0 = self.world.clock.now()
        if self.world.dropped(self.name, t0):
            return failed_job(self.name, LINK_DOWN, "workstation not answering")
        T = self.world.profile.workstation.lights_s.value * self.world.slow_factor(self.name, t0)
        self._lights.append((t0 + T, bool(on)))

        def evaluate(now: float) -> JobState:
            if now - t0 >= T:
                return JobState("succeeded", 1.0, f"{self.name}: lights {'on' if on else 'off'}")
            return JobState("running", (now - t0) / T, f"{self.name}: switching lights")

        return SimJob(self.world, self.name, evaluate)

    def lights_on(self) -> bool:
        t = self.world.clock.now()
        if self.world.dropped(self.name, t):
            raise DeviceError(self.name, LINK_DOWN, "workstation not answering")
        return self._lights_at(t)

    def gripper_closed(self) -> bool:
        if self.world.dropped(self.name, self.world.clock.now()):
            raise DeviceError(self.name, LINK_DOWN, "workstation not answering")
        return True
