"""The simulated Kolver controller: a tightening's outcome from where the true tip meets the part,
its torque/angle trace, injected NOKs, and the double-screw and screw-during-stop counters."""

from __future__ import annotations

import math

import numpy as np

from screwdrive.devices.interfaces import DeviceError, Job, JobState, TighteningResult, failed_job
from screwdrive.devices.sim.devices.arm import SimArm
from screwdrive.devices.sim.devices.base import SimMobileBase
from screwdrive.devices.sim.devices.job import LINK_DOWN, SimJob
from screwdrive.devices.sim.world import AttemptTruth, SimWorld
from screwdrive.perception.geometry import compose, invert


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
        if best is None:
            raise ValueError(f"part {part.name!r} has no holes to screw into")
        h, lat, axial = best
        tipmm = (float(tip[0] * 1000), float(tip[1] * 1000), float(tip[2] * 1000))  # campaign truth record
        tilt_term = math.tan(math.radians(tilt)) * sd.engagement_mm.value
        mis = lat + tilt_term
        allow = h.max_misalignment_mm
        if h.diameter_mm is None:  # Hole.__post_init__ fills in the ISO 273 clearance
            raise ValueError(f"hole {h.id}: no bore diameter")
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
            if r is None:  # _complete has run (here or in on_cancel): it always sets a result
                raise RuntimeError(f"{self.name}: tightening finished without a result")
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
