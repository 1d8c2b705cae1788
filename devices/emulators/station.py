"""Emulated workstation hardware for :class:`screwdrive.devices.station.server.StationServer`.

The cameras serve images rendered by the twin's renderer (``screwdrive.devices.sim.render``) of the cell
file's part, seated nominally in the gripper, seen from each station camera's nominal pose, so the
perception chain downstream gets pictures it can measure. Without a cell file they serve a plain
synthetic test card. Lights and the gripper sensor are flags.

Fault switches (attributes): ``delay_s`` (every capture takes this long: a slow USB bus),
``fail_capture`` (captures raise: a camera unplugged from the Pi), ``gripper_closed``.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from screwdrive.perception.geometry import CameraIntrinsics, compose, invert


class EmulatedStationHardware:
    def __init__(self, cell_file: str | Path | None = None, seed: int = 0,
                 cameras: dict[str, CameraIntrinsics] | None = None) -> None:
        self._lock = threading.Lock()
        self._lights = False
        self.gripper = True
        self.delay_s = 0.0
        self.fail_capture = False
        self._rng = np.random.default_rng(seed)
        self._scene = None
        if cell_file is not None:
            self._scene = _scene_from_cell(Path(cell_file))
            self.intrinsics = {n: s[0] for n, s in self._scene["cameras"].items()}
        else:
            self.intrinsics = cameras or {n: CameraIntrinsics(1360.0, 1360.0, 959.5, 539.5, 1920, 1080)
                                          for n in ("c1", "c2")}
        self.camera_names = sorted(self.intrinsics)

    def capture(self, camera: str) -> np.ndarray:
        if self.delay_s:
            time.sleep(self.delay_s)
        if self.fail_capture:
            raise OSError(f"camera {camera}: VIDIOC_DQBUF: No such device (emulated unplug)")
        if self._scene is None:
            k = self.intrinsics[camera]
            img = np.zeros((k.height, k.width, 3), np.uint8)
            img[:] = np.linspace(40, 200, k.width, dtype=np.uint8)[None, :, None]
            return img
        from screwdrive.devices.sim.render import StationRenderOptions, render_station_view

        K, T_C_P, T_C_G = self._scene["cameras"][camera]
        with self._lock:
            level = 1.0 if self._lights else 0.45
            rng = np.random.default_rng(self._rng.integers(1 << 31))
        opts = StationRenderOptions(T_C_G=T_C_G, light_level=level)
        return render_station_view(self._scene["part"], T_C_P, K, rng, opts).image

    def set_lights(self, on: bool) -> None:
        with self._lock:
            self._lights = bool(on)

    def lights_on(self) -> bool:
        with self._lock:
            return self._lights

    def gripper_closed(self) -> bool:
        return bool(self.gripper)


def _scene_from_cell(path: Path) -> dict:
    from screwdrive.devices.cell import _resolve, read_cell_file
    from screwdrive.perception.part import load_part
    from screwdrive.trees import trees_root

    cf = read_cell_file(path)
    part = load_part(_resolve(path, cf.part, trees_root() / "parts"))
    cal = cf.calibration
    T_WS_P = cal.T_WS_P_nominal(part)
    cams = {}
    for name, spec in cal.stations.items():
        T_C_WS = invert(spec.T_WS_C)
        cams[name] = (spec.intrinsics.intrinsics, compose(T_C_WS, T_WS_P), compose(T_C_WS, cal.gripper.T))
    return {"part": part, "cameras": cams}
