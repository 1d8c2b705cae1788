"""The simulated UR5e: trapezoidal Cartesian and joint moves, its pose-dependent accuracy and its
repeatability noise, safeguard halts from the base scanners, and protective stops from the
scenario or from its own tool pushed into the part (the force a real UR stops on)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from screwdrive.devices.interfaces import ArmSafety, DeviceError, Job, JobState, failed_job
from screwdrive.devices.sim.devices.accuracy import PoseErrorField
from screwdrive.devices.sim.devices.contact import classify, surface_depth_mm
from screwdrive.devices.sim.devices.job import LINK_DOWN, SimJob, cut_motion, halt
from screwdrive.devices.sim.world import SimWorld
from screwdrive.perception.geometry import compose, invert, make_pose, rotation_angle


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



_UR5E_DH = (  # (d, a, alpha) per joint, metres / radians: Universal Robots' published DH parameters
    (0.1625, 0.0, math.pi / 2),
    (0.0, -0.425, 0.0),
    (0.0, -0.3922, 0.0),
    (0.1333, 0.0, math.pi / 2),
    (0.0997, 0.0, -math.pi / 2),
    (0.0996, 0.0, 0.0),
)


def ur5e_fk(q: Sequence[float] | np.ndarray) -> np.ndarray:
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
        acc = world.profile.arm.accuracy
        # the robot's own kinematic error: the cell's (its seed), absorbed by the calibrations at the
        # part's nominal place (see devices/sim/devices/accuracy.py)
        g = world.geometry
        refs = ((self._pose[:3, 3], np.zeros(3)),  # viewing: home holds the camera over the part
                (compose(g.T_B_WS, g.T_WS_P)[:3, 3], g.T_F_TCP[:3, 3]))  # touching: the tip on the part
        self._field = None if acc is None else PoseErrorField.draw(
            acc, np.random.default_rng(np.random.SeedSequence([g.calibration_seed, 0xACC])), refs,
            R_ref=self._pose[:3, :3])  # home: the tool-down orientation the arm works about

    @property
    def accuracy_field(self) -> PoseErrorField | None:
        """The robot's kinematic error (twin only: the calibration procedures touch with it)."""
        return self._field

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
             "q0": self._q.copy(), "q1": q1, "collision": None}
        self._motion = m
        self.world.mark_phase("arm_moving", t)
        s_hit = self._first_collision(m)
        if s_hit is not None:
            t_hit = self._time_at(m, s_hit)
            m["collision"] = self.world.add_collision(
                t_hit, self.name, f"{kind}: the tool presses into the part beyond the bit's travel")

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
        m = self._motion
        if m is not None and m.get("collision") is not None and m["collision"].started_at > self.world.clock.now():
            self.world.withdraw_collision(m["collision"])  # stopped or superseded before it got there
        self._pose, self._q, self._motion = pose, np.asarray(q, float), None

    def _pose_at(self, m: dict, s: float) -> np.ndarray:
        """The flange pose at path fraction s of motion m (as _state_at interpolates it)."""
        if s >= 1.0:
            return m["target"]
        if m["kind"] == "move_l":
            return make_pose(m["slerp"](s), (1 - s) * m["p0"] + s * m["p1"])
        return ur5e_fk((1 - s) * m["q0"] + s * m["q1"])

    def _tip_depth(self, m: dict, s: float, T_P_B: np.ndarray) -> float | None:
        tip = compose(T_P_B, self._pose_at(m, s), self.world.T_F_TCP)[:3, 3] * 1000.0
        return surface_depth_mm(self.world.part, tip)

    def _first_collision(self, m: dict) -> float | None:
        """The path fraction at which the tool would press into the part beyond the bit's travel, or
        None. Sampled along the path, then bisected to where the depth crosses the travel."""
        w = self.world
        travel = w.profile.screwdriver.bit_travel_mm
        if travel is None or w.platform_pose is None:
            return None
        T_P_B = invert(w.T_B_P(w.platform_pose()))
        hit = lambda s: classify(self._tip_depth(m, s, T_P_B), travel.value) == "collision"  # noqa: E731
        samples = np.linspace(0.0, 1.0, 41)
        prev = 0.0
        if hit(0.0):
            return None  # already pressed in (a stop left it there): moving out is allowed
        for s in samples[1:]:
            if hit(float(s)):
                lo, hi = prev, float(s)
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (lo, mid) if hit(mid) else (mid, hi)
                return hi
            prev = float(s)
        return None

    def _time_at(self, m: dict, s: float) -> float:
        """When motion m reaches path fraction s (its profile, slowed, and halted by known stops)."""
        lo, hi = 0.0, m["T"]
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _trapezoid_s(mid, m["T"], m["d"], m["v"], m["a"]) < s else (lo, mid)
        moving = hi * m["slow"]
        t = m["t0"] + moving
        for _ in range(20):  # halted time pushes it later; a fixed point (halts are known intervals)
            t_new = m["t0"] + moving + self.world.halted_time(m["t0"], t)
            if abs(t_new - t) < 1e-9:
                break
            t = t_new
        return t

    def _halt_at(self, t: float) -> None:
        if self._motion is not None:
            pose, q, _, _, _ = self._state_at(self._motion, t)
            self._end(pose, q)

    def _settle(self, t: float) -> None:
        """Bring the running job's effect on the pose up to date (a newer command supersedes it)."""
        cut_motion(self, t, "superseded", "SUPERSEDED")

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
        """The attained pose: commanded, moved by the arm's pose-dependent accuracy offset (the same
        every time it goes there), plus its repeatability noise (different every time)."""
        arm, rng = self.world.profile.arm, self.world.rng["arm"]
        dt = rng.normal(0.0, arm.repeatability_mm.scale / 1000.0, 3)
        dr = rng.normal(0.0, math.radians(arm.repeatability_deg.scale), 3)
        if self._field is not None:
            T = self._field.apply(T)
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
        """The flange pose as the controller reports it: the attained pose seen through its own
        kinematic model, which does not know the arm's pose-dependent error (the camera and the
        screwdriver see where the flange really is)."""
        self._check()
        pose = self._current()[0]
        return self._field.remove(pose) if self._field is not None else pose.copy()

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
        halt(self, "stopL")

    def unlock_protective_stop(self) -> bool:
        self._check()
        t = self.world.clock.now()
        if self.world.protective_stop_cause(t):
            return False
        for fs in self.world.faults_of("arm_protective_stop"):
            if fs.started_at <= t:
                fs.unlocked = True
        self.world.log("unlock", self.name, "unlockProtectiveStop")
        return True
