"""``type: sim`` for every role of a cell file: the twin's devices, sharing one world.

``screwdrive.devices.cell`` imports this module only when a cell file names the ``sim`` type, so a
real cell never loads the twin. The first sim device a cell builds draws the cycle's
:class:`SimWorld` (from the scenario's seed, else the run's) and leaves a :class:`SimProbe` on the
build context; the cell hands that probe on as ``Cell.probe`` and the other sim devices share its world.
"""

from __future__ import annotations

from pathlib import Path

from screwdrive.devices.cell import BuildContext, CellFile, DeviceSpec, register_device_type
from screwdrive.devices.sim.devices.arm import SimArm
from screwdrive.devices.sim.devices.base import SimMobileBase
from screwdrive.devices.sim.devices.cameras import SimArmCamera
from screwdrive.devices.sim.devices.screwdriver import SimScrewdriver
from screwdrive.devices.sim.devices.workstation import SimWorkstation
from screwdrive.devices.sim.noise import load_noise_profile
from screwdrive.devices.sim.probe import SimProbe
from screwdrive.devices.sim.world import CellGeometry, SimWorld
from screwdrive.perception.part import Part


def cell_geometry(cf: CellFile, part: Part) -> CellGeometry:
    """The nominal geometry of a cell file, as the world needs it (poses as 4x4 matrices)."""
    cal, g = cf.calibration, cf.geometry
    x, y, yaw = g.start_pose
    return CellGeometry(
        T_M_B=g.T_M_B.T, goals=dict(g.goals), markers=dict(g.markers), T_B_WS=cal.T_B_WS.T, marker=cal.marker,
        T_WS_P=cal.T_WS_P_nominal(part), T_WS_G=cal.gripper.T,
        T_WS_C={n: s.T_WS_C for n, s in cal.stations.items()},
        station_intrinsics={n: s.intrinsics.intrinsics for n, s in cal.stations.items()},
        arm_intrinsics=cal.arm_camera.intrinsics, T_F_C=cal.T_F_C.T, T_F_TCP=cal.T_F_TCP.T,
        home_q=tuple(g.home_q), start_pose=(x, y, yaw), calibration_seed=g.calibration_seed,
        true_T_F_C=g.twin_truth.T_F_C.T if g.twin_truth else None,
        true_T_F_TCP=g.twin_truth.T_F_TCP.T if g.twin_truth else None)


def _noise_profile_path(ctx: BuildContext) -> Path | None:
    """The cell file's ``noise_profile``, relative to the cell file (None: the shipped profile)."""
    rel = ctx.cell.noise_profile
    if not rel:
        return None
    p = Path(rel)
    if p.is_absolute() or ctx.source is None:
        return p
    return ctx.source.parent / p


def world_for(ctx: BuildContext) -> SimWorld:
    """The cell's one world: drawn at the first sim device, shared by the rest through the probe."""
    if isinstance(ctx.probe, SimProbe):
        return ctx.probe.world
    if ctx.probe is not None:
        raise RuntimeError("sim devices cannot share a cell with another kind of truth probe")
    if ctx.part is None:
        raise RuntimeError("sim devices need the cell's part (load the cell with load_cell)")
    scenario = ctx.scenario
    profile = load_noise_profile(_noise_profile_path(ctx), scenario.noise if scenario is not None else None)
    seed = scenario.seed if scenario is not None and scenario.seed is not None else ctx.seed
    world = SimWorld.from_seed(seed, profile, cell_geometry(ctx.cell, ctx.part), ctx.part, scenario, ctx.clock)
    ctx.probe = SimProbe(world)
    return world


def _base(spec: DeviceSpec, ctx: BuildContext) -> SimMobileBase:
    return SimMobileBase(world_for(ctx))


def _arm(spec: DeviceSpec, ctx: BuildContext) -> SimArm:
    return SimArm(world_for(ctx))


def _screwdriver(spec: DeviceSpec, ctx: BuildContext) -> SimScrewdriver:
    return SimScrewdriver(world_for(ctx), ctx.built["arm"], ctx.built["base"])


def _arm_camera(spec: DeviceSpec, ctx: BuildContext) -> SimArmCamera:
    return SimArmCamera(world_for(ctx), ctx.built["arm"], ctx.built["base"])


def _workstation(spec: DeviceSpec, ctx: BuildContext) -> SimWorkstation:
    return SimWorkstation(world_for(ctx))


def register_sim_devices() -> None:
    """Make ``type: sim`` available for every role (idempotent)."""
    for role, factory in (("base", _base), ("arm", _arm), ("screwdriver", _screwdriver),
                          ("arm_camera", _arm_camera), ("workstation", _workstation)):
        register_device_type(role, "sim", factory)


register_sim_devices()
