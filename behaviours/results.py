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
