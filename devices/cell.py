"""A cell: the devices of one mobile manipulator and workstation, built from a cell file by name.

The cell file (``trees/cells/sim.yaml`` is the default) says which device type drives each role
(``type: sim`` for the digital twin, registered lazily by ``screwdrive.devices.sim.build`` only when a
cell file names it; real adapters register more types with :func:`register_device_type` without
touching behaviours), and carries the nominal geometry and calibration behaviours need to decide
where to look: the arm camera and screwdriver extrinsics, the workstation in the arm base after a
nominal dock, the gripper's nominal part seat, the station cameras' calibration (Alg. 1).

Nothing here imports the twin: a simulated cell's truth reaches its users only as ``Cell.probe``
(a :class:`~screwdrive.devices.probe.TruthProbe`), so production code cannot come to depend on it.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np

from screwdrive.devices.adapters import register_real_devices
from screwdrive.devices.clock import Clock
from screwdrive.devices.interfaces import Arm, Camera, MobileBase, Screwdriver, Workstation
from screwdrive.devices.probe import TruthProbe
from screwdrive.perception.geometry import CameraIntrinsics, compose, look_at, make_pose, pose_from_euler
from screwdrive.perception.part import Part, load_part
from screwdrive.spec import schema
from screwdrive.spec.schema import Invalid, Mark, Positive, PositiveInt, Problem, Range, SpecError

if TYPE_CHECKING:  # a type only: the twin is loaded when a cell file asks for it, never here
    from screwdrive.devices.sim.scenario import Scenario

ROLES = ("base", "arm", "screwdriver", "arm_camera", "workstation")


@dataclass(frozen=True)
class PoseSpec:
    """A pose in a cell file: translation in metres, extrinsic x-y-z angles in degrees."""

    xyz: tuple[float, float, float]
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def T(self) -> np.ndarray:
        return pose_from_euler(*self.xyz, *self.rpy_deg, degrees=True)

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        """So a PoseSpec can be passed where a 4x4 matrix is expected (np.asarray(spec) == spec.T)."""
        return self.T if dtype is None else self.T.astype(dtype)


@dataclass(frozen=True)
class IntrinsicsSpec:
    width: PositiveInt
    height: PositiveInt
    fx: Positive
    fy: Positive
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height, tuple(self.dist))


@dataclass(frozen=True)
class StationCameraSpec:
    """One station camera: where it is (nominal, for the twin) and its Alg. 1 calibration."""

    eye: tuple[float, float, float]  # in WS, metres
    target: tuple[float, float, float]  # a point it looks at, in WS
    intrinsics: IntrinsicsSpec
    measures: Literal["roll", "pitch"]  # which WS angle this camera's edge tilt gives
    delta_cal_deg: float = 0.0  # eq. 10 offset: theta_cal = theta + delta
    # deg of this camera's tilt error per deg of part yaw (the edge seen in perspective from below
    # the top face); fitted with delta by `calibrate angle` from placements at several yaws
    yaw_coupling: Annotated[float, Range(ge=-1.0, le=1.0)] = 0.0
    k1: float = 1.0  # mm per px (Alg. 1 line 25)
    k2: float = 0.0  # mm
    y_ref_px: float = 0.0

    def spec_check(self) -> list[Invalid]:
        # a camera at the point it looks at has no optical axis: every pose derived from it is NaN
        if float(np.linalg.norm(np.subtract(self.target, self.eye))) < 1e-3:
            return [("target", f"target {list(self.target)} must lie at least 1 mm from eye {list(self.eye)}")]
        return []

    @property
    def T_WS_C(self) -> np.ndarray:
        return look_at(self.eye, self.target)


Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class AccuracyMapSpec:
    """The arm's local accuracy at the screwing orientation (``screwdrive calibrate touchup``): the
    tip lands at p + e(p) when commanded to p, e(p) = offset + gradient (p - origin), arm base
    frame. Near the touched box only (``margin_m`` beyond it the map holds its edge value)."""

    origin_m: Vec3
    offset_mm: Vec3
    gradient: tuple[Vec3, Vec3, Vec3]  # mm per mm, row i: d e_i / d p
    lo_m: Vec3
    hi_m: Vec3
    tool_turn: Literal["view", "part"] = "view"  # the orientation it was touched at
    margin_m: Annotated[float, Range(ge=0.0, le=0.2)] = 0.02
    n: Annotated[int, Range(ge=0)] = 0  # touches it was fitted from (for the record)
    rms_mm: Annotated[float, Range(ge=0.0)] = 0.0

    def spec_check(self) -> list[Invalid]:
        """The touched box must be a box: a reversed corner would clip every target to nonsense."""
        bad = [k for k, (a, b) in enumerate(zip(self.lo_m, self.hi_m, strict=True)) if a > b]
        return [("hi_m", f"hi_m ({list(self.hi_m)}) must be >= lo_m ({list(self.lo_m)}) on every axis "
                         f"(axis {', '.join('xyz'[k] for k in bad)})")] if bad else []

    def error_m(self, p_m: np.ndarray) -> np.ndarray:
        lo, hi = np.asarray(self.lo_m) - self.margin_m, np.asarray(self.hi_m) + self.margin_m
        q = np.clip(np.asarray(p_m, float), lo, hi) - np.asarray(self.origin_m)
        return np.asarray(self.offset_mm) / 1000.0 + np.asarray(self.gradient, float) @ q


@dataclass(frozen=True)
class Calibration:
    """The nominal (calibrated) values behaviours use; the twin's truth differs by the residuals."""

    T_F_C: PoseSpec  # flange -> arm camera
    T_F_TCP: PoseSpec  # flange -> screwdriver tip (z along the screwing direction)
    arm_camera: IntrinsicsSpec
    stations: dict[str, StationCameraSpec]
    T_B_WS: PoseSpec  # workstation in the arm base after a nominal dock at `marker`
    marker: str
    part_seat: PoseSpec  # the part's bottom-face centre in WS when seated nominally
    gripper: PoseSpec  # top centre of the gripper jaws in WS
    camera_standoff_m: Positive = 0.25  # arm camera to the screwing surface when imaging
    approach_clearance_m: Positive = 0.02  # TCP above a hole before the final approach
    accuracy_map: AccuracyMapSpec | None = None  # `calibrate touchup`: corrects each screw target

    def T_WS_P_nominal(self, part: Part) -> np.ndarray:
        """Nominal part origin (top-face centre) in WS: the seat raised by the part's height."""
        return compose(self.part_seat.T, make_pose(None, (0.0, 0.0, part.body.height_mm / 1000.0)))


@dataclass(frozen=True)
class Marker:
    """A docking marker: the nominal docked platform pose in the map, (x, y, yaw_deg)."""

    dock_pose: tuple[float, float, float]
    workstation: str = "ws1"


@dataclass(frozen=True)
class TwinTruth:
    """Twin only: true extrinsics pinned by `screwdrive calibrate --write-cell` (devices/sim/world.py)."""

    T_F_C: PoseSpec
    T_F_TCP: PoseSpec


@dataclass(frozen=True)
class GeometrySpec:
    T_M_B: PoseSpec
    goals: dict[str, tuple[float, float, float]]  # x, y (m), yaw (deg) in the map
    markers: dict[str, Marker]
    home_q: tuple[float, float, float, float, float, float]
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    calibration_seed: int = 0  # twin only: which calibration residual this cell has (devices/sim/world.py)
    twin_truth: TwinTruth | None = None  # twin only: pinned true extrinsics (calibrated cells)


@dataclass(frozen=True)
class DeviceSpec:
    """One role's device: its type and its ``options:``. ``config`` is the options read into the
    type's declared options dataclass when the cell file is loaded (None for a type that declares
    none), so every setting is checked, located, before anything connects."""

    type: str
    options: dict[str, Any] = field(default_factory=dict)
    config: Any = field(default=None, compare=False)


@dataclass(frozen=True)
class CellFile:
    part: str  # part file, relative to the cell file (or trees/parts)
    devices: dict[str, DeviceSpec]
    geometry: GeometrySpec
    calibration: Calibration
    name: str = ""
    # The run's clock: auto = virtual when every device is simulated, else wall; wall runs the
    # twin in real time (rehearsal, watching live); virtual with a real device is refused.
    clock: Literal["auto", "virtual", "wall"] = "auto"
    tick_hz: Annotated[float, Range(gt=0, le=1000)] = 20.0  # finite: an infinite rate freezes the virtual clock
    noise_profile: str | None = None  # None: devices/sim/noise_profile.yaml


@dataclass
class Cell:
    """The devices of one cell and what behaviours need to know about them."""

    name: str
    base: MobileBase
    arm: Arm
    screwdriver: Screwdriver
    arm_camera: Camera
    workstation: Workstation
    calibration: Calibration
    goals: dict[str, tuple[float, float, float]]
    markers: dict[str, Marker]
    clock: Clock
    part: Part
    probe: TruthProbe | None = None  # the twin's truth; None on a real cell
    tick_hz: float = 20.0
    geometry: GeometrySpec | None = None
    source: str = ""
    device_types: dict[str, str] = field(default_factory=dict)  # role -> the cell file's `type:`
    # (what it is, has it acknowledged since t): channels a run adds beside the workstation's button
    operator_channels: list[tuple[str, Callable[[float], bool]]] = field(default_factory=list)

    def close(self) -> None:
        """Stop every device's background threads and links (real adapters); idempotent."""
        for device in (self.base, self.arm, self.screwdriver, self.arm_camera, self.workstation):
            close = getattr(device, "close", None)
            if callable(close):
                close()

    def halt(self) -> list[str]:
        """Stop everything that moves: base and arm stop, the screwdriver aborts its rundown. For a
        failure nobody planned for, so it is best effort: a device that cannot be reached does not
        keep the others going. Returns what could not be stopped, as ``role: error`` lines."""
        problems = []
        for role, stop in (("base", self.base.stop), ("arm", self.arm.stop), ("screwdriver", self.screwdriver.abort)):
            try:
                stop()
            except Exception as exc:  # noqa: BLE001 - every device gets its stop, whatever the one before did
                problems.append(f"{role}: {type(exc).__name__}: {exc}")
        return problems

    def ack_channels(self) -> list[str]:
        """Where an operator can acknowledge on this cell, in words for the holding message."""
        names = [name for name, _ in self.operator_channels]
        if getattr(self.workstation, "offers_ack", callable(getattr(self.workstation, "operator_acknowledged", None))):
            names.append("the workstation's acknowledge button")
        if self.probe is not None:
            names.append("the scenario's operator")
        return names

    def operator_acknowledged(self, since: float) -> bool:
        """Has an operator acknowledged at or after clock time ``since``, on any channel: the
        workstation's acknowledge button (the twin's reads its scenario's ``operator_ack``
        events), the channels the run added (``operator_channels``: a console prompt, a panel),
        or, beside a station without a button, a simulated world's scenario operator. With no
        channel nobody can, and the answer is no."""
        if any(acknowledged(since) for _, acknowledged in self.operator_channels):
            return True
        station_ack = getattr(self.workstation, "operator_acknowledged", None)
        if callable(station_ack) and station_ack(since):
            return True
        return self.probe.operator_acknowledged(since) if self.probe is not None else False


@dataclass
class BuildContext:
    """What a device factory may use: the cell file, the clock, the truth probe a simulated device
    leaves for the cell (None until one does), the devices built so far, and, for the twin, where
    the cell file is, the part, the scenario and the seed its world is drawn from."""

    cell: CellFile
    clock: Clock
    probe: TruthProbe | None = None
    built: dict[str, Any] = field(default_factory=dict)
    source: Path | None = None
    part: Part | None = None
    scenario: Scenario | None = None
    seed: int = 0


DeviceFactory = Callable[[DeviceSpec, BuildContext], Any]
_REGISTRY: dict[tuple[str, str], DeviceFactory] = {}
# The dataclass a device type reads its `options:` into ("module:Class", imported only when a cell
# file uses the type), so their numbers are checked at load, located, not when the device connects.
_OPTIONS: dict[tuple[str, str], type | str] = {}
# Device types whose module registers them when first imported: the twin's stay unloaded (numpy
# renders, scipy, the world) until a cell file names them.
_LAZY_TYPES: dict[str, str] = {"sim": "screwdrive.devices.sim.build"}


def register_device_type(kind: str, type_name: str, factory: DeviceFactory,
                         options: type | str | None = None) -> None:
    """Make ``type: <type_name>`` available for role ``kind`` (base, arm, screwdriver, ...);
    ``options`` is the dataclass (or ``"module:Class"``) its ``options:`` are checked against."""
    if kind not in ROLES:
        raise ValueError(f"unknown device role {kind!r}; expected one of {', '.join(ROLES)}")
    _REGISTRY[(kind, type_name)] = factory
    if options is not None:
        _OPTIONS[(kind, type_name)] = options


def options_schema(kind: str, type_name: str) -> type | None:
    """The options dataclass of a device type, if it declared one."""
    schema_ = _OPTIONS.get((kind, type_name))
    if isinstance(schema_, str):
        module, _, name = schema_.partition(":")
        schema_ = getattr(importlib.import_module(module), name)
    return schema_ if isinstance(schema_, type) else None


def _load_type(type_name: str) -> None:
    """Import the module that registers ``type_name``, if it is a lazily registered one."""
    module = _LAZY_TYPES.get(type_name)
    if module is not None:
        importlib.import_module(module)


def device_types(kind: str) -> list[str]:
    """Every type name role ``kind`` accepts (lazily registered ones included)."""
    for type_name in _LAZY_TYPES:
        _load_type(type_name)
    return sorted(t for k, t in _REGISTRY if k == kind)


register_real_devices()  # their vendor libraries are imported only when a cell uses them


def default_cell_path() -> Path:
    from screwdrive.trees import trees_root

    return trees_root() / "cells" / "sim.yaml"


def _resolve(base: Path, rel: str, fallback_dir: Path | None = None) -> Path:
    p = Path(rel)
    if p.is_absolute():
        return p
    cand = base.parent / p
    if cand.exists() or fallback_dir is None:
        return cand
    return fallback_dir / p


def read_cell_file(path: str | Path) -> CellFile:
    data = schema.load(path)
    if not isinstance(data, schema.LDict):  # schema.load reads every mapping as an LDict
        raise SpecError([Problem(Mark(str(path), 1, 1), "a cell file must be a mapping")])
    cf = schema.parse(CellFile, data, "cell", data.mark)
    problems = []
    for role in ROLES:
        if role not in cf.devices:
            problems.append(Problem(data.value_mark("devices"), f"cell.devices: missing role {role!r}"))
    for role, spec in cf.devices.items():
        _load_type(spec.type)
        if role not in ROLES:
            problems.append(Problem(data["devices"].key_mark(role), f"cell.devices: unknown role {role!r}"
                                    + schema.did_you_mean(role, ROLES)))
        elif (role, spec.type) not in _REGISTRY:
            problems.append(Problem(data["devices"][role].value_mark("type"),
                                    f"cell.devices.{role}: unknown type {spec.type!r}; known: "
                                    f"{', '.join(device_types(role))}" + schema.did_you_mean(spec.type,
                                                                                           device_types(role))))
        elif (options_cls := options_schema(role, spec.type)) is not None:
            raw = data["devices"][role].get("options")
            where = f"cell.devices.{role}.options"
            mark = data["devices"][role].value_mark("options") if raw is not None else data["devices"].value_mark(role)
            conv = schema.Converter()
            config = conv.convert(raw if raw is not None else {}, options_cls, mark, where)
            problems.extend(conv.problems)
            if not conv.problems:
                cf.devices[role] = dataclasses.replace(spec, config=config)
    if cf.calibration.marker not in cf.geometry.markers:
        problems.append(Problem(data["calibration"].value_mark("marker"),
                                f"cell.calibration.marker: no marker {cf.calibration.marker!r} in geometry.markers"))
    if problems:
        raise SpecError(problems)
    return cf


def load_cell(path: str | Path | None, clock: Clock, seed: int = 0, scenario: Scenario | None = None,
              part: Part | None = None) -> Cell:
    """Build a cell from its file. Sim devices share one simulated world drawn from ``seed`` (or
    the scenario's own seed) with the scenario's overrides and faults; its truth is ``Cell.probe``."""
    path = Path(path) if path is not None else default_cell_path()
    return build_cell(read_cell_file(path), path, clock, seed, scenario, part)


def build_cell(cf: CellFile, path: Path, clock: Clock, seed: int = 0, scenario: Scenario | None = None,
               part: Part | None = None) -> Cell:
    """Build the devices of a cell file already read (``path`` is where it lives, for its relative
    paths): the scenario's part, else ``part``, else the cell file's."""
    from screwdrive.trees import trees_root

    if part is None:
        if scenario is not None and scenario.part:
            src = Path(scenario.source) if scenario.source else path
            part = load_part(_resolve(src, scenario.part, trees_root() / "parts"))
        else:
            part = load_part(_resolve(path, cf.part, trees_root() / "parts"))
    ctx = BuildContext(cf, clock, source=path, part=part, scenario=scenario, seed=seed)
    for role in ROLES:
        spec = cf.devices[role]
        _load_type(spec.type)  # a cell file read elsewhere may name a type not registered yet (the twin's)
        ctx.built[role] = _REGISTRY[(role, spec.type)](spec, ctx)
    return Cell(name=cf.name or path.stem, base=ctx.built["base"], arm=ctx.built["arm"],
                screwdriver=ctx.built["screwdriver"],
                arm_camera=ctx.built["arm_camera"], workstation=ctx.built["workstation"],
                calibration=cf.calibration, goals=dict(cf.geometry.goals), markers=dict(cf.geometry.markers),
                clock=clock, part=part, probe=ctx.probe, tick_hz=cf.tick_hz, geometry=cf.geometry,
                source=str(path.resolve()), device_types={role: spec.type for role, spec in cf.devices.items()})
