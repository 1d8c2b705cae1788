"""Synthetic trees and blackboard values shaped like the cycle's (duck-typed, as the tracer reads them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Status
from screwdrive.behaviours import keys


def Clock():  # noqa: N802 - the run's clock, as the runner advances it
    from screwdrive.devices.clock import VirtualClock

    return VirtualClock()


@dataclass(frozen=True)
class Frame:
    camera: str
    image: np.ndarray
    timestamp: float
    seq: int
    intrinsics: Any = None
    truth: Any = None


@dataclass(frozen=True)
class Det:
    u: float
    v: float
    r: float


@dataclass(frozen=True)
class Detections:
    holes: list


@dataclass
class Registration:
    status: str
    hole_ids: list
    holes_px: np.ndarray
    matches: dict
    rms_px: float
    plane_pose: Any = None


@dataclass(frozen=True)
class StationEstimate:
    box: tuple
    mask: np.ndarray
    edge_points: np.ndarray
    line: np.ndarray  # vx, vy, x0, y0
    label: str
    score: float
    tilt_deg: float


@dataclass(frozen=True)
class StationPose:
    roll_deg: float
    pitch_deg: float
    height_mm: float
    label: str


@dataclass(frozen=True)
class HoleResult:
    id: str
    result: str
    attempts: int
    torque: float
    angle: float
    misalignment_mm: float
    trace: np.ndarray = field(default=None, compare=False)


def image(seq: int, w: int = 320, h: int = 240) -> np.ndarray:
    rng = np.random.default_rng(seq)
    img = rng.integers(0, 40, (h, w), dtype=np.uint8)
    img[60:180, 80:240] = 180
    return img


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


class Base:
    def __init__(self, clock):
        self.clock = clock

    def pose(self):
        return pose(min(self.clock.now(), 1.0), 0.0, 0.0)


class Arm:
    def flange_pose(self):
        return pose(0.3, 0.0, 0.4)


class Calibration:
    T_M_B = pose(0.2, 0.0, 0.35)
    T_F_C = pose(0.0, 0.05, 0.03)
    T_F_TCP = pose(0.0, 0.0, 0.15)


class World:
    T_map_part = pose(1.9, 0.1, 0.8)

    @property
    def T_map_broken(self):
        raise RuntimeError("not ready")


class Cell:
    def __init__(self, clock):
        self.base, self.arm, self.calibration, self.world = Base(clock), Arm(), Calibration(), World()


class Explodes:
    """A blackboard value whose every attribute access fails (the tracer must shrug it off)."""

    def __getattribute__(self, name):
        if name in ("__class__", "__dict__"):
            raise RuntimeError("boom")
        raise RuntimeError("boom")


HOLES = ["h1", "h2", "h3"]
CAPTURE_TICKS = {"c1": (3, 9), "c2": (3,), "arm": (12,)}


class Script(py_trees.behaviour.Behaviour):
    """Writes cycle-shaped values on scripted ticks, then succeeds at tick ``end``."""

    def __init__(self, name: str, clock, end: int = 30, fail: bool = False):
        super().__init__(name)
        self.clock, self.end, self.fail, self.n = clock, end, fail, 0

    def update(self) -> Status:
        self.n += 1
        n, bb = self.n, py_trees.blackboard.Blackboard
        self.feedback_message = f"step {n}"
        bb.set(keys.PHASE, "perceive" if n < 15 else "screw")
        for cam in ("c1", "c2"):
            if n in CAPTURE_TICKS[cam]:
                frames = dict(bb.storage.get(keys.STATION_FRAMES, {}))
                frames[cam] = Frame(cam, image(n), self.clock.now(), n)
                bb.set(keys.STATION_FRAMES, frames)
        if n == 4:
            mask = np.zeros((240, 320), bool)
            mask[60:180, 80:240] = True
            est = StationEstimate((80, 60, 240, 180), mask, np.array([[x, 60.0 + 0.01 * x] for x in range(80, 240, 8)]),
                                  np.array([1.0, 0.01, 80.0, 60.8]), "assembly_object_1", 0.93, 0.57)
            bb.set(keys.STATION_ESTIMATES, {"c1": est, "c2": est})
            bb.set(keys.STATION_POSE, StationPose(0.57, -0.31, 812.5, "assembly_object_1"))
        if n in CAPTURE_TICKS["arm"]:
            bb.set(keys.ARM_VIEW_POSE, pose(0.3, 0.0, 0.4))
            bb.set(keys.ARM_FRAME, Frame("arm", image(100 + n), self.clock.now(), 100 + n))
        if n == 13:
            dets = Detections([Det(100.0, 100.0, 9.0), Det(200.0, 100.0, 9.0), Det(150.0, 180.0, 9.0)])
            bb.set(keys.HOLE_DETECTIONS, dets)
            bb.set(keys.HOLE_REGISTRATION, Registration("ok", HOLES, np.array([[100.5, 99.6], [200.2, 100.4],
                                                                              [149.0, 181.0]]),
                                                        {"h1": 0, "h2": 1, "h3": 2}, 0.7))
            bb.set(keys.HOLE_TARGETS, {h: pose(0.5 + 0.02 * i, 0.0, 0.1) for i, h in enumerate(HOLES)})
            bb.set("/debug/explodes", Explodes())
            bb.set("/debug/big", np.zeros((100, 100)))
        for i, h in enumerate(HOLES):
            if n == 16 + 4 * i:
                bb.set(keys.CURRENT_HOLE, h)
                results = dict(bb.storage.get(keys.HOLE_RESULTS, {}))
                a = np.linspace(0, 720, 50)
                results[h] = HoleResult(h, "OK" if i != 1 else "NOK", 1 if i != 1 else 2, 2.0 + 0.1 * i,
                                        700.0 + i, 0.1 * (i + 1), np.column_stack([a, a / 360.0]))
                bb.set(keys.HOLE_RESULTS, results)
        if n >= self.end:
            return Status.FAILURE if self.fail else Status.SUCCESS
        return Status.RUNNING


def synthetic_tree(clock, fail: bool = False) -> py_trees.trees.BehaviourTree:
    root = py_trees.composites.Sequence("cell", memory=True, children=[
        py_trees.composites.Parallel("arrive and perceive", policy=py_trees.common.ParallelPolicy.SuccessOnAll(),
                                     children=[py_trees.behaviours.Success("navigate"),
                                               Script("script", clock, fail=fail)]),
        py_trees.decorators.Retry("retry", py_trees.behaviours.Success("screw"), 2),
        py_trees.behaviours.Success("finish"),
    ])
    return py_trees.trees.BehaviourTree(root)
