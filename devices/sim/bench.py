"""Render-time benchmark (not a timed test): median milliseconds per arm and station image, one core."""

from __future__ import annotations

import time

import cv2
import numpy as np

from screwdrive.devices.sim.render import render_arm_view, render_station_view
from screwdrive.perception.geometry import CameraIntrinsics, invert, look_at, make_pose, pose_from_euler
from screwdrive.perception.part import load_part
from screwdrive.trees import trees_root


def bench_render(repeats: int = 10) -> dict[str, float]:
    """Median render time (ms) of an Assembly Object 1 arm image (2448x2048) and a station image
    (1920x1080), single-threaded OpenCV, defaults (noise, blur, vignetting; station JPEG on)."""
    cv2.setNumThreads(1)
    part = load_part(trees_root() / "parts" / "assembly_object_1.yaml")
    arm_k = CameraIntrinsics.from_sensor(2448, 2048, 3.45, 12.0)
    st_k = CameraIntrinsics(1360.0, 1360.0, 959.5, 539.5, 1920, 1080)
    T_arm = make_pose(np.diag([1.0, -1.0, -1.0]), (0.002, -0.001, 0.25)) @ pose_from_euler(0, 0, 0, 0.5, -0.3, 2.0,
                                                                                         degrees=True)
    T_WS_P = pose_from_euler(0, 0, 0.10, 1.0, -1.0, 1.0, degrees=True)
    T_st = invert(look_at((0.5, 0.0, 0.085), (0.0, 0.0, 0.085))) @ T_WS_P
    rng = np.random.default_rng(0)
    out: dict[str, float] = {}
    for name, fn in (("arm_ms", lambda: render_arm_view(part, T_arm, arm_k, rng)),
                     ("station_ms", lambda: render_station_view(part, T_st, st_k, rng))):
        fn()  # warm caches (noise tables, vignetting maps)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append((time.perf_counter() - t0) * 1000.0)
        out[name] = float(np.median(times))
    return out


if __name__ == "__main__":
    print(bench_render())
