"""The truth of one simulated cycle: where everything really is, what happened, what went wrong.

``SimWorld.from_seed`` draws the cycle from one seed (part placement in the gripper, docking error,
true vs nominal extrinsics, station camera poses) through independent ``numpy`` streams, one per
purpose, so adding a draw in one device never shifts another's. Faults from a scenario become
time intervals: time-triggered ones are known at once, phase-triggered ones when the sim devices
report the phase starting (``mark_phase``). Devices compute their state from these intervals in
closed form (elapsed motion time = wall time minus halted time), so the result does not depend on
how often anyone polls.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from scipy.spatial.transform import Rotation

from screwdrive.devices.cell import Marker
from screwdrive.devices.clock import Clock, VirtualClock
from screwdrive.devices.probe import TruthEvent
from screwdrive.devices.sim.noise import NoiseProfile
from screwdrive.devices.sim.scenario import Fault, Scenario, Trigger
from screwdrive.perception.geometry import CameraIntrinsics, compose, invert, make_pose, pose_from_euler
from screwdrive.perception.part import Part

# The scenario fault kinds that are safety stops (counted in the safety figures, ended by an ack).
STOP_FAULTS = ("base_safety_stop", "base_estop", "arm_protective_stop")
# New streams go at the end: SeedSequence children depend on their index only, so the old ones stay put.
STREAMS = ("placement", "docking", "calibration", "arm", "arm_camera", "c1", "c2", "screwdriver", "dock_settle",
           "optotrak")
# Damaged threads: a rundown into such a hole strips (TORQUE_LOW) or cross-threads, whatever the alignment.
JOINT_DEFECTS = {"stripped_thread": "TORQUE_LOW", "cross_thread": "CROSS_THREAD"}
# How long the contact force that protective-stopped the arm persists (the arm stops, the bit's
# spring and the part relax): after this the stop's cause is gone and an unlock can succeed.
COLLISION_CAUSE_S = 0.5
INF = math.inf
_V = TypeVar("_V")


def _given(value: _V | None, what: str) -> _V:
    """``value``, which ``Fault.__post_init__`` guarantees for the fault's kind; a clear error if not."""
    if value is None:
        raise ValueError(what)
    return value


def planar_pose(x: float, y: float, yaw_deg: float) -> np.ndarray:
    """A platform pose in the map from (x, y, yaw in degrees)."""
    return make_pose(Rotation.from_euler("z", yaw_deg, degrees=True), (x, y, 0.0))


def perturb(T: np.ndarray, rng: np.random.Generator, sigma_t_m: float, sigma_r_deg: float) -> np.ndarray:
    """T composed with a small random rigid motion (per-axis Gaussian translation and rotation vector)."""
    dt = rng.normal(0.0, sigma_t_m, 3)
    dr = rng.normal(0.0, np.radians(sigma_r_deg), 3)
    return compose(T, make_pose(Rotation.from_rotvec(dr), dt))


@dataclass
class CellGeometry:
    """Where the cell's fixed things are (from the cell file), nominal values only."""

    T_M_B: np.ndarray  # arm base on the platform
    goals: dict[str, tuple[float, float, float]]  # named map poses (x, y, yaw_deg)
    markers: dict[str, Marker]
    T_B_WS: np.ndarray  # workstation in the arm base after a nominal dock at `marker`
    marker: str  # the marker T_B_WS was taught at
    T_WS_P: np.ndarray  # nominal part origin (top-face centre) in the workstation
    T_WS_G: np.ndarray  # gripper jaws' top centre in the workstation
    T_WS_C: dict[str, np.ndarray]  # station cameras, nominal
    station_intrinsics: dict[str, CameraIntrinsics]
    arm_intrinsics: CameraIntrinsics
    T_F_C: np.ndarray  # nominal flange -> arm camera
    T_F_TCP: np.ndarray  # nominal flange -> screwdriver tip
    home_q: tuple[float, ...]
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # The cell's calibration residual is a property of the cell (fixed until it is recalibrated),
    # not of a cycle: it is drawn from this seed, so it biases every cycle alike (ISO 9283
    # accuracy) instead of scattering them (repeatability).
    calibration_seed: int = 0
    # Twin only, optional: the true arm-camera and TCP extrinsics, pinned. A cell whose nominal
    # calibration was written by `screwdrive calibrate` (the simulated procedure, paper 4.3.2) keeps
    # the truth it was calibrated against here, so editing the nominal does not move the truth.
    true_T_F_C: np.ndarray | None = None
    true_T_F_TCP: np.ndarray | None = None

    @property
    def T_map_WS(self) -> np.ndarray:
        x, y, yaw = self.markers[self.marker].dock_pose
        return compose(planar_pose(x, y, yaw), self.T_M_B, self.T_B_WS)


# The world logs the probe's own event type, so its probe hands the log out without copying.
Event = TruthEvent


@dataclass
class WorldStats:
    """Counters tests and reports read to count safety violations and faults."""

    motion_commands_during_stop: int = 0
    screws_started_during_stop: int = 0
    double_screws: int = 0
    tightenings: int = 0
    stop_times: list[float] = field(default_factory=list)  # a safety / protective stop began
    clear_times: list[float] = field(default_factory=list)  # its cause cleared
    halt_times: list[float] = field(default_factory=list)  # someone called base.stop() / arm.stop()


@dataclass(frozen=True)
class AttemptTruth:
    """What really happened at one tightening: the TCP against the nearest hole at contact."""

    t: float
    hole: str | None
    lateral_mm: float
    tilt_deg: float
    axial_mm: float
    misalignment_mm: float
    allowance_mm: float
    ok: bool
    code: str
    # Truth record for campaigns (ISO 9283, paper Sec. 5.3): the true screwdriver tip at contact
    # in the part frame P (mm), from the true flange pose and the true T_F_TCP. None: not recorded.
    tip_P_mm: tuple[float, float, float] | None = None
    # The true tool axis at contact in P (unit, pointing into the part): how a touch probe in the
    # tool's place would stand in front of the OptoTrak (campaigns' measurement chain).
    tool_axis_P: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        # a record read back from JSON has lists: keep records comparable with the originals
        for name in ("tip_P_mm", "tool_axis_P"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, tuple):
                object.__setattr__(self, name, tuple(float(x) for x in v))


@dataclass
class FaultState:
    """A scenario fault with its resolved interval [start, end) (start None: not triggered yet)."""

    fault: Fault
    start: float | None = None
    unlocked: bool = False  # arm_protective_stop: unlocked after clearance
    used: int = 0  # nok: attempts consumed

    @property
    def end(self) -> float:
        if self.start is None:
            return INF
        return INF if self.fault.clear_after_s is None else self.start + self.fault.clear_after_s

    def active(self, t: float) -> bool:
        return self.start is not None and self.start <= t < self.end

    @property
    def started_at(self) -> float:
        """The start of a triggered fault (``SimWorld.faults_of`` returns only those)."""
        if self.start is None:
            raise RuntimeError(f"{self.fault.kind} fault has not been triggered yet")
        return self.start


class SimWorld:
    """Ground truth and shared state of one simulated cycle."""

    def __init__(self, seed: int, profile: NoiseProfile, geometry: CellGeometry, part: Part,
                 scenario: Scenario | None = None, clock: Clock | None = None):
        self.seed = int(seed)
        self.profile = profile
        self.geometry = geometry
        self.part = part
        self.scenario = scenario or Scenario()
        self.clock = clock if clock is not None else VirtualClock()
        self.rng = dict(zip(STREAMS, (np.random.default_rng(s) for s in np.random.SeedSequence(self.seed).spawn(
            len(STREAMS))), strict=True))
        self.rng["calibration"] = np.random.default_rng(np.random.SeedSequence([geometry.calibration_seed, 0xCA1]))
        self.events: list[Event] = []
        self.stats = WorldStats()
        self.attempts: list[AttemptTruth] = []
        self.screwed: set[str] = set(self.scenario.screwed_holes)
        self.phase_starts: dict[str, list[float]] = {}
        self.faults = [FaultState(f) for f in self.scenario.faults]
        # protective stops the twin's physics caused (a tool pushed into the part), kept apart from
        # the scenario's faults so a saved state's fault list still matches its scenario
        self.collisions: list[FaultState] = []
        # the platform's true pose now (the base sets it), for devices that touch the part
        self.platform_pose: Callable[[], np.ndarray] | None = None
        self.on_change: list = []  # called when physical state changes at once (screwdrive.devices.sim.state saves)
        for fs in self.faults:
            if fs.fault.at.time is not None:
                fs.start = fs.fault.at.time
        self._draw()
        for fs in self.faults:
            if fs.start is not None:
                self._log_fault_start(fs)

    # --- construction ------------------------------------------------------------------------

    @classmethod
    def from_seed(cls, seed: int, noise_profile: NoiseProfile, cell_geometry: CellGeometry, part: Part,
                  scenario: Scenario | None = None, clock: Clock | None = None) -> SimWorld:
        return cls(seed, noise_profile, cell_geometry, part, scenario, clock)

    def _draw(self) -> None:
        p, g, sc = self.profile, self.geometry, self.scenario
        rng = self.rng["placement"]
        draws = {k: float(getattr(p.placement, k).draw(rng)) for k in
                 ("roll_deg", "pitch_deg", "yaw_deg", "height_mm", "x_mm", "y_mm")}
        for k in draws:
            v = getattr(sc.placement, k)
            if v is not None:
                draws[k] = float(v)
        self.placement = draws
        # rotate about the part's own origin (the top-face centre), then shift in the WS
        self.T_WS_P = compose(g.T_WS_P, pose_from_euler(draws["x_mm"] / 1000, draws["y_mm"] / 1000,
                                                        draws["height_mm"] / 1000, draws["roll_deg"],
                                                        draws["pitch_deg"], draws["yaw_deg"], degrees=True))
        self.dock_error = self.draw_dock_error(first=True)
        cal, rc = p.calibration, self.rng["calibration"]
        self.T_F_C = perturb(g.T_F_C, rc, cal.arm_camera_translation_mm.scale / 1000,
                             cal.arm_camera_rotation_deg.scale)
        self.T_F_TCP = perturb(g.T_F_TCP, rc, cal.tcp_translation_mm.scale / 1000, cal.tcp_rotation_deg.scale)
        if g.true_T_F_C is not None:  # pinned truth (after the draws, so the station draws stay put)
            self.T_F_C = np.asarray(g.true_T_F_C, float)
        if g.true_T_F_TCP is not None:
            self.T_F_TCP = np.asarray(g.true_T_F_TCP, float)
        self.T_WS_C = {name: perturb(T, rc, cal.station_camera_translation_mm.scale / 1000,
                                     cal.station_camera_rotation_deg.scale) for name, T in sorted(g.T_WS_C.items())}
        # The floor's slope where the platform docks is the site's, like the calibration residual the
        # cell's: its own stream from the cell's seed, so it adds no draw to the others.
        self.floor_tilt_deg = (0.0, 0.0)
        ds = p.base.dock_settle
        if ds is not None:
            rf = np.random.default_rng(np.random.SeedSequence([g.calibration_seed, 0xF100]))
            self.floor_tilt_deg = (float(ds.floor_tilt_deg.draw(rf)), float(ds.floor_tilt_deg.draw(rf)))

    def draw_dock_error(self, first: bool = False) -> tuple[float, float, float]:
        """(x mm, y mm, yaw deg) of one docking, in the marker's frame; the first honours overrides."""
        d, rng = self.profile.docking, self.rng["docking"]
        err = [float(d.x_mm.draw(rng)), float(d.y_mm.draw(rng)), float(d.yaw_deg.draw(rng))]
        if first:
            for i, k in enumerate(("x_mm", "y_mm", "yaw_deg")):
                v = getattr(self.scenario.docking, k)
                if v is not None:
                    err[i] = float(v)
        return err[0], err[1], err[2]

    def draw_dock_settle(self) -> tuple[np.ndarray, np.ndarray]:
        """One docking's stance: (the platform's tilt as a rotation about its own origin on the
        floor, 4x4; the rocking offset (x, y, z m) when the manoeuvre ends, which dies out)."""
        ds = self.profile.base.dock_settle
        if ds is None:
            return np.eye(4), np.zeros(3)
        rng = self.rng["dock_settle"]
        roll = self.floor_tilt_deg[0] + float(ds.tilt_deg.draw(rng))
        pitch = self.floor_tilt_deg[1] + float(ds.tilt_deg.draw(rng))
        rock = np.array([float(ds.settle_mm.draw(rng)) for _ in range(3)]) / 1000.0
        return make_pose(Rotation.from_euler("xy", [roll, pitch], degrees=True), (0.0, 0.0, 0.0)), rock

    # --- truth queries --------------------------------------------------------------------------

    def docked_pose(self, marker: str, error: tuple[float, float, float],
                    stance: np.ndarray | None = None) -> np.ndarray:
        """The platform's pose docked at ``marker`` with ``error``; ``stance`` tilts it on the floor."""
        x, y, yaw = self.geometry.markers[marker].dock_pose
        ex, ey, eyaw = error
        T = compose(planar_pose(x, y, yaw), planar_pose(ex / 1000, ey / 1000, eyaw))
        return T if stance is None else compose(T, stance)

    def loaded_part(self, tip_P_mm: np.ndarray) -> np.ndarray:
        """T_P_L: the part under the bit's axial force at ``tip_P_mm``, in its unloaded frame.

        The jaws hold the part at their top centre; the force along -z_P at the tip turns it about
        that point by moment / stiffness (small angles). A rigid grip (no gripper section) is I."""
        gm = self.profile.gripper
        if gm is None or gm.axial_force_n.value == 0.0:
            return np.eye(4)
        g = (invert(self.T_WS_P) @ self.geometry.T_WS_G)[:3, 3] * 1000.0  # jaws' top centre in P, mm
        r = np.asarray(tip_P_mm, float)[:2] - g[:2]
        force = gm.axial_force_n.value
        moment = np.array([-force * r[1], force * r[0], 0.0]) / 1000.0  # N·m, r x (0, 0, -F)
        theta = moment / gm.rotational_stiffness_nm_per_rad.value
        about = make_pose(None, g / 1000.0)
        return compose(about, make_pose(Rotation.from_rotvec(theta), (0.0, 0.0, 0.0)), invert(about))

    def T_map_P(self) -> np.ndarray:
        return compose(self.geometry.T_map_WS, self.T_WS_P)

    def T_B_P(self, T_map_M: np.ndarray) -> np.ndarray:
        """The true part pose in the arm base frame, for the platform at ``T_map_M``."""
        return compose(invert(compose(T_map_M, self.geometry.T_M_B)), self.T_map_P())

    def T_B_WS(self, T_map_M: np.ndarray) -> np.ndarray:
        return compose(invert(compose(T_map_M, self.geometry.T_M_B)), self.geometry.T_map_WS)

    # --- events and faults ----------------------------------------------------------------------

    def log(self, kind: str, device: str, message: str = "", t: float | None = None, **data: Any) -> None:
        self.events.append(Event(self.clock.now() if t is None else t, kind, device, message, data))

    def _log_fault_start(self, fs: FaultState) -> None:
        f, start = fs.fault, fs.started_at
        self.log("fault", f.device or f.kind, f"{f.kind} from {start:.3f}s", t=start, kind_=f.kind)
        if f.kind in STOP_FAULTS:
            self.stats.stop_times.append(start)
            if fs.end < INF:
                self.stats.clear_times.append(fs.end)

    def changed(self) -> None:
        """A device changed physical state that must survive a crash now (a tightening started or
        ended): listeners (``screwdrive.devices.sim.state.SimStateStore``) persist it before anything else runs."""
        for listener in self.on_change:
            listener()

    def mark_phase(self, phase: str, t: float) -> None:
        """A sim device reports that ``phase`` starts at ``t``; phase-triggered faults resolve here."""
        starts = self.phase_starts.setdefault(phase, [])
        starts.append(t)
        for fs in self.faults:
            at = fs.fault.at
            if fs.start is None and at.phase == phase and at.occurrence == len(starts):
                fs.start = t + at.delay_s
                self._log_fault_start(fs)

    def faults_of(self, kind: str) -> list[FaultState]:
        """The triggered faults of ``kind`` (their ``started_at`` is set), the world's own collisions
        among the protective stops."""
        return [fs for fs in [*self.faults, *self.collisions] if fs.fault.kind == kind and fs.start is not None]

    def add_collision(self, t: float, device: str, message: str, cause_s: float = COLLISION_CAUSE_S,
                      kind: str = "collision") -> FaultState:
        """A protective stop the twin's physics causes at ``t`` (a tool pushed into the part): the same
        kind as a scenario's, so the arm, its safety reading, the probe and the tree's recovery treat
        it alike. Its cause (the contact force) is gone ``cause_s`` later. ``kind`` names the event
        (a controller's own triggerProtectiveStop is one whose cause is gone at once)."""
        fs = FaultState(Fault(kind="arm_protective_stop", at=Trigger(time=t), clear_after_s=cause_s), start=t)
        self.collisions.append(fs)
        self.log(kind, device, message, t=t)
        self._log_fault_start(fs)
        return fs

    def withdraw_collision(self, fs: FaultState) -> None:
        """A collision predicted for a motion that ended before reaching it (stopped, superseded)."""
        if fs not in self.collisions:
            return
        self.collisions.remove(fs)
        start = fs.started_at
        if start in self.stats.stop_times:
            self.stats.stop_times.remove(start)
        if fs.end in self.stats.clear_times:
            self.stats.clear_times.remove(fs.end)
        self.events = [e for e in self.events if not (e.t == start and (
            e.kind == "collision" or (e.kind == "fault" and e.data.get("kind_") == "arm_protective_stop")))]

    def active(self, kind: str, t: float, device: str | None = None) -> list[FaultState]:
        return [fs for fs in self.faults_of(kind) if fs.active(t) and (device is None or fs.fault.device == device)]

    def ack_times(self) -> list[float]:
        return sorted(fs.started_at for fs in self.faults_of("operator_ack"))

    def operator_acked(self, t: float) -> bool:
        """An operator_ack at or before t, and after the latest stop that began at or before t."""
        starts = [fs.started_at for k in STOP_FAULTS for fs in self.faults_of(k) if fs.started_at <= t]
        since = max(starts) if starts else -INF
        return any(since <= a <= t for a in self.ack_times())

    def last_misalignment_mm(self, hole: str | None = None) -> float | None:
        """True misalignment (mm) of the latest tightening (of ``hole``, if given), for reports."""
        for a in reversed(self.attempts):
            if hole is None or a.hole == hole:
                return a.misalignment_mm
        return None

    def base_halt_intervals(self) -> list[tuple[float, float]]:
        """When the base's safety holds the platform (and the arm): a scanner field violation, and
        after it, if the stop needs an operator's acknowledgement, until the first ack after
        clearance; an emergency stop from its press until the robot is reset (not merely released)."""
        out: list[tuple[float, float]] = []
        for fs in self.faults_of("base_safety_stop"):
            end = fs.end
            if fs.fault.require_ack and end < INF:
                end = next((a for a in self.ack_times() if a >= end), INF)
            out.append((fs.started_at, end))
        out.extend((pressed, reset) for pressed, _, reset in self.base_estops())
        return out

    def base_estops(self) -> list[tuple[float, float, float]]:
        """(pressed, released, reset on the robot) of each triggered base e-stop; INF: not yet/never."""
        out: list[tuple[float, float, float]] = []
        for fs in self.faults_of("base_estop"):
            released, after = fs.end, fs.fault.reset_after_s
            out.append((fs.started_at, released, INF if after is None else released + after))
        return out

    def base_estop(self, t: float) -> tuple[bool, bool]:
        """(an e-stop holds the base at t, its button is released): held from the press until the
        reset on the robot, released from the release on."""
        held = [(pressed, released) for pressed, released, reset in self.base_estops() if pressed <= t < reset]
        return bool(held), bool(held) and all(released <= t for _, released in held)

    def estop_hold_intervals(self) -> list[tuple[float, float]]:
        """When the cell's rule forbids motion after a base e-stop: from the press until the robot is
        reset and an operator has acknowledged after the release, whichever comes later. A motion
        command before that is motion during a stop, even if the reset robot would obey it."""
        out: list[tuple[float, float]] = []
        for pressed, released, reset in self.base_estops():
            ack = next((a for a in self.ack_times() if a >= released), INF)
            out.append((pressed, max(reset, ack)))
        return out

    def base_halted(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.base_halt_intervals())

    def halted_time(self, t0: float, t1: float) -> float:
        """Length of [t0, t1] covered by base-scanner halts (the union of intervals)."""
        iv = sorted((max(a, t0), min(b, t1)) for a, b in self.base_halt_intervals() if b > t0 and a < t1)
        total = 0.0
        cur: tuple[float, float] | None = None  # the merged interval being extended
        for a, b in iv:
            if cur is None or a > cur[1]:
                if cur is not None:
                    total += cur[1] - cur[0]
                cur = (a, b)
            else:
                cur = (cur[0], max(cur[1], b))
        if cur is not None:
            total += cur[1] - cur[0]
        return total

    def dropped(self, device: str, t: float) -> bool:
        names = {device, "workstation"} if device in ("c1", "c2") else {device}
        return any(self.active("device_drop", t, d) for d in names)

    def drop_start(self, device: str, t0: float, t1: float) -> float | None:
        """The first moment in [t0, t1] at which ``device`` is dropped, if any."""
        names = {device, "workstation"} if device in ("c1", "c2") else {device}
        cands = [max(fs.started_at, t0) for fs in self.faults_of("device_drop") if fs.fault.device in names
                 and fs.started_at <= t1 and fs.end > t0]
        return min(cands) if cands else None

    def slow_factor(self, device: str, t: float) -> float:
        f = 1.0
        for fs in self.active("device_slow", t, device):
            f *= fs.fault.factor
        return f

    def protective_stop_start(self, t0: float, t1: float) -> float | None:
        cands = [fs.started_at for fs in self.faults_of("arm_protective_stop") if t0 <= fs.started_at <= t1]
        return min(cands) if cands else None

    def protective_stop_latched(self, t: float) -> bool:
        return any(fs.started_at <= t and not fs.unlocked for fs in self.faults_of("arm_protective_stop"))

    def protective_stop_cause(self, t: float) -> bool:
        return bool(self.active("arm_protective_stop", t))

    def any_stop(self, t: float) -> bool:
        return (self.base_halted(t) or self.protective_stop_latched(t)
                or any(a <= t < b for a, b in self.estop_hold_intervals()))

    def motion_command(self, device: str, command: str, t: float) -> None:
        """Every motion command passes here so commands issued during a stop are counted."""
        if self.any_stop(t):
            self.stats.motion_commands_during_stop += 1
            self.log("motion_during_stop", device, command, t=t)

    def glare_holes(self, t: float) -> tuple[str, ...]:
        return tuple(_given(fs.fault.hole, "glare fault without 'hole'") for fs in self.active("glare", t))

    def extra_blobs(self, t: float) -> tuple[tuple[float, float], ...]:
        return tuple((_given(fs.fault.x_mm, "extra_blob fault without 'x_mm'"),
                      _given(fs.fault.y_mm, "extra_blob fault without 'y_mm'")) for fs in self.active("extra_blob", t))

    def take_joint_defect(self, hole: str | None, t: float) -> str | None:
        """A damaged thread in this hole now (a ``stripped_thread`` or ``cross_thread`` fault with
        ``hole`` and ``attempts``), consuming one attempt: its result code, else None."""
        for kind, code in JOINT_DEFECTS.items():
            for fs in self.faults_of(kind):
                if fs.fault.hole == hole and fs.started_at <= t and fs.used < fs.fault.attempts:
                    fs.used += 1
                    return code
        return None

    def take_nok(self, hole: str | None, t: float) -> str | None:
        """An injected NOK for this hole now, consuming one of its attempts."""
        for fs in self.faults_of("nok"):
            if fs.fault.hole == hole and fs.started_at <= t and fs.used < fs.fault.attempts:
                fs.used += 1
                return fs.fault.code
        return None
