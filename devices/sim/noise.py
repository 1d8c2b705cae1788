"""The twin's noise profile: one YAML file (``noise_profile.yaml``) with the source of every number.

Loaded with ``screwdrive.spec.schema`` so a bad file (or a scenario's override) is reported as
``path:line:col``. A scenario may override any entry with a partial mapping; the override is merged
into the profile's YAML before checking, so its errors point into the scenario file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from screwdrive.spec import schema
from screwdrive.spec.schema import LDict, Mark, NonNegative, Positive, Problem, SpecError

DEFAULT_PROFILE = Path(__file__).resolve().parent / "noise_profile.yaml"


@dataclass(frozen=True)
class Spread:
    """A random quantity: ``normal`` (scale = sigma) or ``uniform`` (scale = half-width), plus mean."""

    scale: NonNegative
    source: str
    dist: Literal["normal", "uniform"] = "normal"
    mean: float = 0.0

    def __post_init__(self) -> None:
        if self.scale < 0:
            raise ValueError(f"scale must be >= 0, got {self.scale}")

    def draw(self, rng: np.random.Generator, size: int | None = None) -> Any:
        if self.dist == "uniform":
            return self.mean + rng.uniform(-self.scale, self.scale, size=size)
        return self.mean + rng.normal(0.0, self.scale, size=size)


@dataclass(frozen=True)
class Value:
    """A number with its source; finite, and of either sign unless a model says otherwise."""

    value: float
    source: str


@dataclass(frozen=True)
class PositiveValue(Value):
    """A number that must be > 0: a speed, a size, a duration the twin divides by or waits for."""

    value: Positive
    source: str


@dataclass(frozen=True)
class NonNegativeValue(Value):
    """A number that must be >= 0: a noise level, an overhead, a fraction."""

    value: NonNegative
    source: str


@dataclass(frozen=True)
class PlacementNoise:
    roll_deg: Spread
    pitch_deg: Spread
    yaw_deg: Spread
    height_mm: Spread
    x_mm: Spread
    y_mm: Spread


@dataclass(frozen=True)
class DockingNoise:
    x_mm: Spread
    y_mm: Spread
    yaw_deg: Spread


@dataclass(frozen=True)
class ArmNoise:
    repeatability_mm: Spread
    repeatability_deg: Spread
    max_tcp_speed_m_s: PositiveValue
    max_joint_speed_rad_s: PositiveValue


@dataclass(frozen=True)
class CalibrationNoise:
    arm_camera_translation_mm: Spread
    arm_camera_rotation_deg: Spread
    tcp_translation_mm: Spread
    tcp_rotation_deg: Spread
    station_camera_translation_mm: Spread
    station_camera_rotation_deg: Spread


@dataclass(frozen=True)
class ArmCameraModel:
    width: PositiveValue
    height: PositiveValue
    pixel_um: PositiveValue
    focal_mm: PositiveValue
    read_noise_e: NonNegativeValue
    full_well_e: PositiveValue
    blur_sigma_px: NonNegativeValue
    vignetting: NonNegativeValue
    frame_time_s: PositiveValue

    @property
    def electrons_per_dn(self) -> float:
        return self.full_well_e.value / 255.0


@dataclass(frozen=True)
class StationCameraModel:
    width: PositiveValue
    height: PositiveValue
    focal_px: PositiveValue
    noise_sigma_dn: NonNegativeValue
    blur_sigma_px: NonNegativeValue
    vignetting: NonNegativeValue
    light_gradient: NonNegativeValue
    jpeg_quality: PositiveValue
    frame_time_s: PositiveValue


@dataclass(frozen=True)
class BaseModel:
    nav_speed_m_s: PositiveValue
    nav_overhead_s: NonNegativeValue
    docking_s: Spread
    undock_s: NonNegativeValue


@dataclass(frozen=True)
class ScrewdriverModel:
    tighten_time_s: Spread
    target_torque_nm: PositiveValue
    final_angle_deg: Spread
    torque_noise_nm: NonNegativeValue
    engagement_mm: PositiveValue
    contact_window_mm: PositiveValue
    program_select_s: NonNegativeValue


@dataclass(frozen=True)
class WorkstationModel:
    lights_s: NonNegativeValue


@dataclass(frozen=True)
class NoiseProfile:
    placement: PlacementNoise
    docking: DockingNoise
    arm: ArmNoise
    calibration: CalibrationNoise
    arm_camera: ArmCameraModel
    station_camera: StationCameraModel
    base: BaseModel
    screwdriver: ScrewdriverModel
    workstation: WorkstationModel
    source: str = ""


def merge(base: Any, override: Any) -> Any:
    """Deep-merge ``override`` into ``base`` (mappings recursively, everything else replaced),
    keeping each value's mark from the file it came from."""
    if not (isinstance(base, dict) and isinstance(override, dict)):
        return override
    out = LDict(base)
    out.mark = getattr(base, "mark", Mark("<merged>", 1, 1))
    out.key_marks = dict(getattr(base, "key_marks", {}))
    out.value_marks = dict(getattr(base, "value_marks", {}))
    for k, v in override.items():
        out[k] = merge(base[k], v) if k in base else v
        if isinstance(override, LDict):
            out.key_marks[k] = override.key_mark(k)
            out.value_marks[k] = override.value_mark(k)
    return out


def load_noise_profile(path: str | Path | None = None, overrides: dict | None = None) -> NoiseProfile:
    """Read a noise profile (the shipped one by default), with optional scenario overrides."""
    p = Path(path) if path is not None else DEFAULT_PROFILE
    data = schema.load(p)
    if not isinstance(data, dict):
        raise SpecError([Problem(Mark(str(p), 1, 1), "a noise profile must be a mapping")])
    if overrides:
        data = merge(data, overrides)
    prof = schema.parse(NoiseProfile, data, "noise", data.mark)
    return NoiseProfile(**{k: getattr(prof, k) for k in NoiseProfile.__dataclass_fields__ if k != "source"},
                        source=str(p))
