"""Dataclasses the cycle's behaviours put on the blackboard (see ``screwdrive.behaviours.keys``)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class StationPose:
    """The part's pose as the station cameras see it, in the workstation frame WS.

    roll_deg (alpha, about WS x) and pitch_deg (beta, about WS y) are calibrated (eq. 10);
    height_mm is the top face's height above the WS origin (Algorithm 1, step 5).
    """

    roll_deg: float
    pitch_deg: float
    height_mm: float
    label: str
    per_camera: dict[str, dict] = field(default_factory=dict)


@dataclass(frozen=True)
class StationCheck:
    """The station's tilt against what the arm camera saw, once the holes are registered.

    ``refined_deg`` is the station's (roll, pitch) with each camera's yaw coupling removed at the
    yaw the arm registered (``yaw_deg``, in WS); ``arm_deg`` the registered plane's roll and pitch
    in WS through the taught base-to-workstation pose, corrected for the docking offset the base
    reports (planar: a floor's slope under the platform is in it). ``ok``: they agree within
    ``bound_deg`` on both axes. ``refined_ws_deg``: ``refined_deg`` at the registered yaw as the
    part's normal makes it with the WS axes (eqs. 15-16, the convention a plane measured from three
    points has; ``frames.normal_tilt_deg``)."""

    station_deg: tuple[float, float]
    refined_deg: tuple[float, float]
    arm_deg: tuple[float, float]
    yaw_deg: float
    disagreement_deg: tuple[float, float]
    bound_deg: float
    ok: bool
    refined_ws_deg: tuple[float, float] | None = None


@dataclass(frozen=True)
class HoleResult:
    """One hole's outcome in this cycle (a new one replaces it on each change: ``dataclasses.replace``)."""

    id: str
    result: str = "pending"  # pending, ok, nok, operator (outcome unknown: a person must look)
    attempts: int = 0
    torque_nm: float | None = None
    angle_deg: float | None = None
    code: str = ""
    misalignment_mm: float | None = None  # only where the twin knows the truth
    trace: tuple = ()
    message: str = ""


@dataclass(frozen=True)
class SafetyEvent:
    """A safety stop as the executive saw it: when it began, when motion was halted, when cleared."""

    source: str
    started_at: float
    started_tick: int
    halted_at: float | None = None
    halted_tick: int | None = None
    cleared_at: float | None = None
    message: str = ""
