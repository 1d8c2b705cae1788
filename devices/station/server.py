"""The Raspberry Pi side of the workstation link: the server, its hardware, and ``station.yaml``.

:class:`StationServer` answers :mod:`.protocol` requests from a :class:`StationHardware`;
:class:`PiStationHardware` is the real one (V4L2 cameras, GPIO lights and gripper sensor);
:class:`StationServiceConfig` and :func:`make_station_server` turn ``station.yaml`` into a
server for ``screwdrive station serve``.
"""

from __future__ import annotations

import logging
import os
import socket
import socketserver
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import numpy as np

from screwdrive.devices.serving import BackgroundServer, Served
from screwdrive.devices.station.protocol import (
    MAX_REQUEST,
    ProtocolError,
    StationConfigError,
    encode_image,
    error_reply,
    ok_reply,
    recv_frame,
    require_token,
    send_frame,
    token_matches,
)

log = logging.getLogger(__name__)

DEFAULT_TOKEN_ENV = "SCREWDRIVE_STATION_TOKEN"
T = TypeVar("T")


class StationHardware(Protocol):
    """What the Pi drives: its cameras, the LED lights, the gripper's closed sensor."""

    camera_names: list[str]

    def capture(self, camera: str) -> np.ndarray: ...
    def set_lights(self, on: bool) -> None: ...
    def lights_on(self) -> bool: ...
    def gripper_closed(self) -> bool: ...


class StationServer(Served):
    """Serves a :class:`StationHardware` over the framed JSON protocol (``station serve``).

    Binds when built; :meth:`start` serves on a daemon thread, one thread per connection."""

    def __init__(self, hardware: StationHardware, token: str, host: str = "127.0.0.1", port: int = 0,
                 encoding: str = "jpg", idle_timeout_s: float = 60.0, max_request: int = MAX_REQUEST) -> None:
        self.token = require_token(token, "the station server needs a non-empty shared token")
        self.hw, self.encoding = hardware, encoding
        self.refused: list[tuple[str, str]] = []  # (peer, reason), also logged: for tests and doctor
        self._lock = threading.Lock()
        srv = self

        class Handler(socketserver.BaseRequestHandler):
            def handle(self) -> None:
                srv._serve_connection(self.request, f"{self.client_address[0]}:{self.client_address[1]}",
                                      idle_timeout_s, max_request)

        self._serving = BackgroundServer(Handler, host, port, name="station-server")

    def _refuse(self, peer: str, reason: str) -> None:
        log.warning("station: refused request from %s: %s", peer, reason)
        with self._lock:
            self.refused.append((peer, reason))

    def _serve_connection(self, sock: socket.socket, peer: str, idle_timeout_s: float, max_request: int) -> None:
        sock.settimeout(idle_timeout_s)
        while True:
            try:
                req = recv_frame(sock, max_request)
            except ProtocolError as exc:
                if exc.code not in ("closed", "timeout"):
                    self._refuse(peer, f"{exc.code}: {exc.message}")
                    self._reply(sock, error_reply(None, exc.code, exc.message))
                return  # after a framing error the stream cannot be trusted
            except OSError:
                return
            if not token_matches(req.get("token"), self.token):
                self._refuse(peer, f"unauthorized op {str(req.get('op'))[:40]!r}")
                self._reply(sock, error_reply(req.get("id"), "unauthorized", "wrong or missing token"))
                return
            if not self._reply(sock, self._execute(peer, req)):
                return

    def _reply(self, sock: socket.socket, obj: dict) -> bool:
        try:
            send_frame(sock, obj)
            return True
        except OSError:
            return False

    def _execute(self, peer: str, req: dict) -> dict:
        rid, op, args = req.get("id"), req.get("op"), req.get("args") or {}
        if not isinstance(args, dict):
            self._refuse(peer, "args is not an object")
            return error_reply(rid, "malformed", "args must be an object")
        try:
            if op == "ping":
                return ok_reply(rid, {"time": time.time()})
            if op == "status":
                return ok_reply(rid, {"lights": self.hw.lights_on(), "gripper_closed": self.hw.gripper_closed(),
                                      "cameras": list(self.hw.camera_names)})
            if op == "set_lights":
                on = args.get("on")
                if not isinstance(on, bool):
                    return error_reply(rid, "malformed", "set_lights needs on: bool")
                self.hw.set_lights(on)
                return ok_reply(rid, {"lights": self.hw.lights_on()})
            if op == "capture":
                cam = args.get("camera")
                if cam not in self.hw.camera_names:
                    return error_reply(rid, "no_camera",
                                       f"no camera {cam!r} (have {', '.join(self.hw.camera_names)})")
                img = self.hw.capture(cam)
                return ok_reply(rid, {"camera": cam, "timestamp": time.time(), "width": int(img.shape[1]),
                                      "height": int(img.shape[0]), "encoding": self.encoding,
                                      "data": encode_image(img, self.encoding)})
        except Exception as exc:  # hardware trouble is an error reply, never a dead server
            log.warning("station: %s failed: %s", op, exc)
            return error_reply(rid, "hardware", f"{op}: {exc}")
        self._refuse(peer, f"unknown op {str(op)[:40]!r}")
        return error_reply(rid, "unknown_op", f"unknown op {str(op)[:40]!r}")


class PiStationHardware:
    """The real Raspberry Pi side: C922s through OpenCV (V4L2, MJPG, fixed exposure) and the LED
    lights and gripper sensor on GPIO pins through ``gpiozero`` (installed on Raspberry Pi OS).
    Blocking calls are fine here: the server runs each connection on its own thread."""

    def __init__(self, cameras: dict[str, dict], lights_pin: int | str | None = None,
                 gripper_pin: int | str | None = None) -> None:
        from screwdrive.devices.adapters.cameras import OpenCVCamera, OpenCVConfig, intrinsics_from

        self._cams = {}
        for name, c in cameras.items():
            c = dict(c)
            k = c.pop("intrinsics", None) or {"fx": 1.0, "fy": 1.0, "cx": 0.0, "cy": 0.0,
                                               "width": c.get("width", 1920), "height": c.get("height", 1080)}
            self._cams[name] = OpenCVCamera(name, OpenCVConfig(**c), intrinsics_from(k))
        self.camera_names = sorted(self._cams)
        self._lights_state = False
        self._led = self._button = None
        if lights_pin is not None or gripper_pin is not None:
            try:
                import gpiozero
            except ImportError:
                raise RuntimeError("gpiozero is needed for GPIO lights/gripper "
                                   "(apt install python3-gpiozero)") from None
            self._led = gpiozero.DigitalOutputDevice(lights_pin) if lights_pin is not None else None
            self._button = gpiozero.DigitalInputDevice(gripper_pin) if gripper_pin is not None else None

    def capture(self, camera: str) -> np.ndarray:
        job = self._cams[camera].capture()
        deadline = time.monotonic() + self._cams[camera].cfg.timeout_s
        while not job.poll().done and time.monotonic() < deadline:
            time.sleep(0.005)
        st = job.poll()
        if st.status != "succeeded":
            job.cancel()
            raise OSError(st.message or f"{camera}: capture timed out")
        return st.result.image

    def set_lights(self, on: bool) -> None:
        if self._led is not None:
            self._led.value = bool(on)
        self._lights_state = bool(on)

    def lights_on(self) -> bool:
        return self._lights_state

    def gripper_closed(self) -> bool:
        return bool(self._button.value) if self._button is not None else True


# -- the Pi service: station.yaml ---------------------------------------------------------------
@dataclass(frozen=True)
class StationServiceConfig:
    """``station.yaml`` (documented in ``screwdrive station serve --help``). Keys it does not
    know are ignored, as they always were, so a file written for a newer Pi still serves."""

    host: str = "0.0.0.0"
    port: int = 5700
    token: str = ""
    encoding: str = "jpg"
    cameras: dict[str, dict] = field(default_factory=dict)
    lights_pin: int | str | None = None  # as gpiozero takes it: BCM number or a name like "GPIO17"
    gripper_pin: int | str | None = None
    emulated: bool = False
    cell: str | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StationServiceConfig:
        """The settings, with the token read from ``token:`` or the environment variable named by
        ``token_env:`` (default ``SCREWDRIVE_STATION_TOKEN``); :class:`StationConfigError` if
        there is none or a value has the wrong type."""
        if not isinstance(d, dict):
            raise StationConfigError(f"station config: expected a mapping of settings, got {type(d).__name__}")
        token = d.get("token") or os.environ.get(d.get("token_env") or DEFAULT_TOKEN_ENV, "")
        require_token(token, "no shared token (set `token:` or `token_env:` in the config)")
        return cls(host=_setting(d, "host", str, cls.host), port=_setting(d, "port", int, cls.port), token=str(token),
                   encoding=_setting(d, "encoding", str, cls.encoding),
                   cameras=_setting(d, "cameras", dict, {}),
                   lights_pin=d.get("lights_pin"), gripper_pin=d.get("gripper_pin"),
                   emulated=bool(d.get("emulated")), cell=d.get("cell"))


def _setting(d: dict[str, Any], key: str, cast: Callable[[Any], T], default: T) -> T:
    """``d[key]`` as ``cast`` makes it, or a :class:`StationConfigError` naming the key."""
    if key not in d or d[key] is None:
        return default
    try:
        return cast(d[key])
    except (TypeError, ValueError):
        raise StationConfigError(f"station config: `{key}: {d[key]!r}` cannot be read as {cast.__name__}") from None


def make_station_server(cfg: StationServiceConfig) -> StationServer:
    """The server ``station serve`` runs: the Pi's hardware, or rendered images of the cell's part
    when ``emulated`` (a rehearsal without cameras)."""
    hw: StationHardware
    if cfg.emulated:
        from screwdrive.devices.emulators.station import EmulatedStationHardware

        hw = EmulatedStationHardware(cfg.cell)
    else:
        hw = PiStationHardware(cfg.cameras, cfg.lights_pin, cfg.gripper_pin)
    return StationServer(hw, cfg.token, host=cfg.host, port=cfg.port, encoding=cfg.encoding)
