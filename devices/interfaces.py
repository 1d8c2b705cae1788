"""What a behaviour may ask of a device: ``typing.Protocol``s and their result dataclasses.

Every command returns a :class:`Job` at once and the caller polls it: no tick may block (docs/architecture.md,
"Rules that make this safe"). Query methods (pose, state, ...) are cheap reads of the last known
device state. A device whose link is down answers commands with a job that reports ``failed`` and
answers queries by raising :class:`DeviceError`, which behaviours map to FAILURE.

Real adapters (UR RTDE, MiR REST, Kolver serial, pypylon, the workstation's Raspberry Pi) and the
twin in ``screwdrive.devices.sim`` implement these same protocols, so behaviours never know which they drive.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from screwdrive.perception.geometry import CameraIntrinsics

JobStatus = Literal["running", "succeeded", "failed", "cancelled"]
TERMINAL: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})


class DeviceError(RuntimeError):
    """A device cannot answer: its link dropped, it is faulted. Behaviours map it to FAILURE."""

    def __init__(self, device: str, fault: str, message: str = ""):
        self.device = device
        self.fault = fault
        self.message = message or f"{device}: {fault}"
        super().__init__(f"{device}: {fault}" + (f" ({message})" if message else ""))


@dataclass(frozen=True)
class JobState:
    """One poll of an asynchronous command. ``code`` is a machine-readable reason on failure."""

    status: JobStatus
    progress: float = 0.0
    message: str = ""
    code: str | None = None
    result: Any = None

    @property
    def done(self) -> bool:
        return self.status in TERMINAL


@runtime_checkable
class Job(Protocol):
    """Handle of one asynchronous command."""

    def poll(self) -> JobState:
        """The job's state now; never blocks."""
        ...

    def cancel(self) -> None:
        """Stop what the job started; idempotent and safe after completion."""
        ...


StopKind = Literal["scanner", "estop"]
"""What kind of safety stop holds the base; each kind has its own recovery rule
(``screwdrive.behaviours.safety.RECOVERY``, docs/reliability.md "Stop kinds and their recovery"),
as the arm's :class:`ArmSafety` tells its protective stop from its emergency stop:

- ``scanner``: a protective (scanner, safeguard) field is violated; the base resumes by itself
  when the field clears.
- ``estop``: the emergency stop is pressed, or was released and the robot has not been reset yet.
  It never clears by itself, and no adapter resets it: a person does, at the robot.
"""


@dataclass(frozen=True)
class BaseState:
    """The mobile base's state. ``mode``: ready, executing, docking, docked, paused,
    emergency_stop, error.

    ``stop`` is the kind of safety stop that holds the base now (None: none); ``safety_stop`` is
    True whenever ``stop`` is set, whatever its kind. An e-stop stays ``stop="estop"`` after its
    button is released (``estop_released``) until the robot has been reset, because a released
    e-stop is not a cleared one (MiR: "after release the robot needs a reset ... before it moves").
    """

    mode: str
    at_goal: str | None = None
    docked_marker: str | None = None
    safety_stop: bool = False
    message: str = ""
    stop: StopKind | None = None
    estop_released: bool = False  # stop == "estop": the button is out, the reset on the robot is not done


@runtime_checkable
class MobileBase(Protocol):
    def navigate(self, goal: str) -> Job: ...
    def dock(self, marker: str) -> Job: ...
    def undock(self) -> Job: ...

    def pose(self) -> np.ndarray:
        """T_map_M, the platform in the map frame (4x4, metres)."""
        ...

    def state(self) -> BaseState: ...

    def stop(self) -> None:
        """Halt motion now (pause the mission)."""
        ...


@dataclass(frozen=True)
class ArmSafety:
    """The arm controller's safety state; ``mode`` is one of UR's safety-mode names."""

    protective_stop: bool = False
    emergency_stop: bool = False
    mode: str = "normal"
    message: str = ""


@runtime_checkable
class Arm(Protocol):
    def move_l(self, T_B_F: np.ndarray, speed: float, acceleration: float) -> Job:
        """Linear move of the FLANGE to a pose in the arm base frame B (m/s, m/s^2)."""
        ...

    def move_j(self, q: Sequence[float], speed: float, acceleration: float) -> Job:
        """Joint move to ``q`` (rad, rad/s, rad/s^2)."""
        ...

    def flange_pose(self) -> np.ndarray:
        """Actual T_B_F."""
        ...

    def tcp_pose(self, T_F_TCP: np.ndarray) -> np.ndarray:
        """Actual flange pose composed with a tool: T_B_TCP."""
        ...

    def joints(self) -> np.ndarray: ...
    def is_moving(self) -> bool: ...
    def safety(self) -> ArmSafety: ...

    def stop(self) -> None:
        """stopL now."""
        ...

    def unlock_protective_stop(self) -> bool:
        """Dashboard unlock; False while the cause persists."""
        ...


@dataclass(frozen=True)
class TighteningResult:
    """One tightening as the controller reports it. ``trace`` is ((t, torque_nm, angle_deg), ...)."""

    seq: int
    ok: bool
    program: int
    torque_nm: float
    angle_deg: float
    code: str
    time_s: float
    trace: tuple[tuple[float, float, float], ...] = ()
    raw: str = ""


@runtime_checkable
class Screwdriver(Protocol):
    """A tightening controller. Optional attribute ``result_counter_persists`` (default False):
    True when ``last_result().seq`` is the controller's own counter, which survives a restart of
    this process; only then may an interrupted attempt whose counter did not move be taken as
    "never started" instead of flagged for the operator."""

    def select_program(self, program: int) -> Job: ...

    def start(self) -> Job:
        """One tightening; the final JobState.result is a TighteningResult."""
        ...

    def last_result(self) -> TighteningResult | None:
        """The controller's last result (to re-check after a crash)."""
        ...

    def abort(self) -> None: ...


@dataclass(frozen=True)
class Frame:
    """One image. ``truth`` is the renderer's ground truth on the twin and None on real cameras;
    it is never given to perception, only to metrics and tracing."""

    camera: str
    image: np.ndarray
    timestamp: float
    intrinsics: CameraIntrinsics
    seq: int
    truth: Any = field(default=None, compare=False)


@runtime_checkable
class Camera(Protocol):
    name: str
    intrinsics: CameraIntrinsics

    def capture(self) -> Job:
        """One exposure; the final JobState.result is a Frame."""
        ...


@runtime_checkable
class Workstation(Protocol):
    cameras: dict[str, Camera]  # 'c1', 'c2'

    def set_lights(self, on: bool) -> Job: ...
    def lights_on(self) -> bool: ...
    def gripper_closed(self) -> bool: ...


class DoneJob:
    """A job that is already finished (a no-op command, a refused command)."""

    def __init__(self, state: JobState):
        self._state = state

    def poll(self) -> JobState:
        return self._state

    def cancel(self) -> None:
        return None


def failed_job(device: str, code: str, message: str) -> DoneJob:
    """A job refused at once, with the device named in the message."""
    return DoneJob(JobState("failed", 0.0, f"{device}: {message}", code))


__all__ = [
    "Arm",
    "ArmSafety",
    "BaseState",
    "Camera",
    "DeviceError",
    "DoneJob",
    "Frame",
    "Job",
    "JobState",
    "JobStatus",
    "MobileBase",
    "Screwdriver",
    "StopKind",
    "TERMINAL",
    "TighteningResult",
    "Workstation",
    "failed_job",
]
