"""Station perception (paper 4.2.1): the two side cameras' images -> the part's roll, pitch, height.

Runs in parallel with navigation and docking: the cameras are on the workstation, so the pose is
known by the time the robot arrives.
"""

from __future__ import annotations

import contextlib
import math
from typing import Literal

import numpy as np
import py_trees
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.framework.compute import start_compute
from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.device_job import DeviceJob, Step
from screwdrive.behaviours.framework.registry import NodeParams, attach_ports, register
from screwdrive.behaviours.results import StationPose
from screwdrive.devices.interfaces import DeviceError, Job
from screwdrive.perception.detector import DetectorError, YoloSegDetector
from screwdrive.perception.evidence.gates import StationLimits, check_cameras
from screwdrive.perception.evidence.view import PlacementTolerance
from screwdrive.perception.station import StationEstimate, estimate_for_camera


@register("capture_station", writes=(keys.STATION_FRAMES,), category="station")
class CaptureStation(py_trees.behaviour.Behaviour):
    """Captures one image from each station camera at once (lights on first). Already done when
    this cycle's station frames are on the blackboard."""

    class Params(NodeParams):
        cameras: tuple[str, ...] = ("c1", "c2")
        lights: bool = True

    def __init__(self, name: str, params: Params, ctx: Context):
        super().__init__(name=name)
        self.params, self.ctx = params, ctx
        self.bb = attach_ports(self)
        self._jobs: dict[str, Job] = {}
        self._light_job: Job | None = None
        self._frames: dict = {}
        self._error = ""

    def initialise(self) -> None:
        self._jobs, self._frames, self._error, self._light_job = {}, {}, "", None
        if self.bb.exists(keys.STATION_FRAMES):
            return
        ws = self.ctx.require_cell().workstation
        try:
            if self.params.lights and not ws.lights_on():
                self._light_job = ws.set_lights(True)
            else:
                self._start_captures()
        except DeviceError as exc:
            self._error = str(exc)

    def update(self) -> Status:
        if self._error:
            self.feedback_message = self._error
            return Status.FAILURE
        if self.bb.exists(keys.STATION_FRAMES) and not self._jobs and self._light_job is None:
            self.feedback_message = "already captured"
            return Status.SUCCESS
        try:
            if self._light_job is not None:
                state = self._light_job.poll()
                if state.status == "running":
                    self.feedback_message = "lights on"
                    return Status.RUNNING
                if state.status != "succeeded":
                    self.feedback_message = f"station lights: {state.message}"
                    return Status.FAILURE
                self._light_job = None
                self._start_captures()
            for cam, job in list(self._jobs.items()):
                state = job.poll()
                if state.status == "succeeded":
                    self._frames[cam] = state.result
                    del self._jobs[cam]
                elif state.status != "running":
                    self.feedback_message = f"station camera {cam}: {state.message}"
                    return Status.FAILURE
        except DeviceError as exc:
            self.feedback_message = str(exc)
            return Status.FAILURE
        if self._jobs:
            self.feedback_message = f"capturing {', '.join(self._jobs)}"
            return Status.RUNNING
        self.bb.set(keys.STATION_FRAMES, dict(self._frames))
        self.feedback_message = f"captured {', '.join(self._frames)}"
        return Status.SUCCESS

    def terminate(self, new_status: Status) -> None:
        jobs, self._jobs = self._jobs, {}
        light, self._light_job = self._light_job, None
        if new_status == Status.INVALID:
            for job in [*jobs.values(), *([light] if light else [])]:
                with contextlib.suppress(DeviceError):  # a camera that cannot answer has nothing moving
                    job.cancel()

    def _start_captures(self) -> None:
        cams = self.ctx.require_cell().workstation.cameras
        for cam in self.params.cameras:
            if cam not in cams:
                raise DeviceError("workstation", "no_camera", f"no station camera {cam!r} (has {', '.join(cams)})")
            self._jobs[cam] = cams[cam].capture()


def combine(estimates: dict[str, StationEstimate], cameras: dict, part, method: str) -> StationPose:
    """Per-camera tilts and heights -> the part's roll, pitch and top-face centre height.

    Each camera's calibrated tilt (eq. 10) is the angle it ``measures``. Algorithm 1 gives each
    camera's h at the middle of the edge it sees, and the arm aligns with the plane through it
    (paper 4.1), so both methods correct each height to the top-face centre for where its edge lies:
    a camera on the part's +x side sees the top edge at x = +L/2, lowered by L/2 sin(pitch); one on
    the +y side sees y = +W/2, raised by W/2 sin(roll). The paper does not say how the two cameras'
    heights combine: their mean is this project's choice.
    """
    roll = pitch = 0.0
    heights, per_camera = [], {}
    for cam, est in estimates.items():
        spec = cameras[cam]
        angle = est.theta_cal_deg
        if spec.measures == "roll":
            roll = angle
        else:
            pitch = angle
        per_camera[cam] = {"tilt_deg": est.tilt_deg, "theta_cal_deg": angle, "height_mm": est.height_mm,
                           "edge_points": int(len(est.edge_points)), "label": est.label}
    for cam, est in estimates.items():
        h = est.height_mm
        eye = np.asarray(cameras[cam].eye, float)
        if cameras[cam].measures == "roll":  # on the x axis: sees the x = +-L/2 edge
            h += math.copysign(part.body.length_mm / 2, eye[0]) * math.sin(math.radians(pitch))
        else:  # on the y axis: sees the y = +-W/2 edge
            h -= math.copysign(part.body.width_mm / 2, eye[1]) * math.sin(math.radians(roll))
        heights.append(h)
    labels = sorted({est.label for est in estimates.values()})
    return StationPose(roll, pitch, float(np.mean(heights)), ",".join(labels), per_camera)


def corrected_heights(estimates: dict[str, StationEstimate], cameras: dict, part,
                      pose: StationPose) -> dict[str, float]:
    """Each camera's height corrected to the top-face centre with the other camera's tilt (as in
    ``combine``): the values that must agree when both cameras see the same seated part."""
    out = {}
    for cam, est in estimates.items():
        h = est.height_mm
        eye = np.asarray(cameras[cam].eye, float)
        if cameras[cam].measures == "roll":
            h += math.copysign(part.body.length_mm / 2, eye[0]) * math.sin(math.radians(pose.pitch_deg))
        else:
            h -= math.copysign(part.body.width_mm / 2, eye[1]) * math.sin(math.radians(pose.roll_deg))
        out[cam] = float(h)
    return out


def top_face_window(T_WS_P: np.ndarray, part, tolerance: PlacementTolerance | None = None,
                    camera_mm: float = 1.5, margin_mm: float = 1.0) -> tuple[float, float]:
    """Top-face centre heights (mm) a seated part can have: the seating depth, the cameras' height
    calibration residual and a margin around the nominal (on the tuning split the combined height
    stayed within 2.0 mm of nominal; a part of another height, 10 mm taller, falls outside)."""
    tol = tolerance or PlacementTolerance()
    z = float(np.asarray(T_WS_P, float)[2, 3]) * 1000.0
    d = tol.z_mm + camera_mm + margin_mm
    return z - d, z + d


@register("estimate_station_pose", writes=(keys.STATION_FRAMES, keys.STATION_ESTIMATES, keys.STATION_POSE),
          category="station")
class EstimateStationPose(DeviceJob["EstimateStationPose.Params"]):
    """Algorithm 1 on each station image: segment the part (the part file's ONNX detector, or the
    camera model's expected region), fit its top edge, apply the camera's calibration (delta_cal, k1,
    k2, y_ref). Fails when a camera's estimate is not ``ok`` (``failed``, or ``suspect``: a gate of
    ``screwdrive.perception.evidence.gates`` did not pass, e.g. the detection is not where the part can
    be, the label is not the variant's part, the edge covers too little of the part), or when the
    cameras disagree on the height.
    ``method``: paper or default; ``auto`` takes the tree's ``method`` parameter, else the part
    file's. Already done when this cycle's pose is on the blackboard. On failure it drops the
    frames, so a retry captures new ones."""

    class Params(NodeParams):
        method: Literal["auto", "paper", "default"] = "auto"

    def __init__(self, name: str, params: Params, ctx: Context):
        super().__init__(name, params, ctx)
        self._detector: YoloSegDetector | None = None

    def setup(self, **kwargs) -> None:
        path = self.ctx.part.detector_path() if self.ctx.part is not None else None
        if path is not None:
            try:
                self._detector = YoloSegDetector(path, threads=1)
            except DetectorError as exc:
                raise RuntimeError(f"{self.name}: {exc}") from exc

    def steps(self) -> list[Step]:
        if self.bb.exists(keys.STATION_POSE):
            return []
        frames = self.bb.get(keys.STATION_FRAMES)
        return [lambda: start_compute(self.ctx, "station pose", self._estimate, frames)]

    def _estimate(self, frames: dict) -> tuple[dict, StationPose | None, str]:
        method = resolve_method(self.params.method, self.ctx)
        cal = self.ctx.require_cell().calibration
        part = self.ctx.require_part()
        estimates = {}
        T_WS_P = cal.T_WS_P_nominal(part)
        for cam, frame in frames.items():
            est = estimate_for_camera(frame.image, cal, cam, part, self._detector, method)
            estimates[cam] = est
            # a suspect estimate has a number, but one the gates do not vouch for: never used
            if est.status != "ok":
                return estimates, None, f"camera {cam}: {est.status}: {est.message}"
            if est.label != part.label:
                return estimates, None, f"camera {cam} sees a {est.label!r}, but the variant's part is {part.label!r}"
        pose = combine(estimates, cal.stations, part, method)
        if method != "paper":  # the paper's pipeline has no cross-check; it is measured as published
            agree = check_cameras(corrected_heights(estimates, cal.stations, part, pose),
                                  {c: e.label for c, e in estimates.items()}, StationLimits(),
                                  top_face_window(T_WS_P, part), pose.height_mm)
            if agree.status != "ok":
                return estimates, None, f"station estimates suspect: {agree.message}"
        return estimates, pose, ""

    def finished(self, state) -> Status:
        estimates, pose, problem = state.result
        self.bb.set(keys.STATION_ESTIMATES, estimates)
        if pose is None:
            self.feedback_message = problem
            self.bb.unset(keys.STATION_FRAMES)  # a retry takes new images instead of the same ones
            return Status.FAILURE
        self.bb.set(keys.STATION_POSE, pose)
        self.feedback_message = (f"{pose.label}: roll {pose.roll_deg:+.3f}°, pitch {pose.pitch_deg:+.3f}°, "
                                 f"height {pose.height_mm:.2f} mm")
        return Status.SUCCESS


def resolve_method(param: str, ctx: Context) -> str:
    """A leaf's perception method: its own parameter, else the tree's `method`, else the part file's."""
    if param != "auto":
        return param
    tree_method = ctx.settings.get("method")
    if isinstance(tree_method, str) and tree_method in ("paper", "default"):
        return tree_method
    return ctx.part.perception.method if ctx.part is not None else "default"
