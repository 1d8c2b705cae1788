"""The workstation link: the Raspberry Pi's server and the robot-side client (``station_tcp``).

Wire format (both directions): a 4-byte big-endian length, then that many bytes of UTF-8 JSON
(one object). Requests are at most ``MAX_REQUEST`` bytes, replies at most ``max_reply`` (images).

Request: ``{"v": 1, "id": n, "token": "<shared secret>", "op": "...", "args": {...}}``
Reply:   ``{"v": 1, "id": n, "ok": true, "result": {...}}`` or ``{"v": 1, "id": n, "ok": false,
"error": "<code>", "message": "..."}``.

Ops: ``ping``; ``status`` -> ``{lights, gripper_closed, cameras}``; ``capture {camera}`` ->
``{camera, timestamp, width, height, encoding, data}`` (base64 JPEG or PNG); ``set_lights {on}``.
A request with a wrong token, unparseable JSON, a bad length or an unknown op is refused with an
error reply, logged with the peer address, and never acted on; after a framing error the server
closes the connection (the stream can no longer be trusted). Every socket has a timeout.
"""

from __future__ import annotations

import base64
import hmac
import json
import logging
import os
import socket
import socketserver
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from screwdrive.devices.adapters.worker import ThreadJob, Worker
from screwdrive.devices.interfaces import DeviceError, Frame, Job, JobState
from screwdrive.perception.geometry import CameraIntrinsics

log = logging.getLogger(__name__)

VERSION = 1
MAX_REQUEST = 64 * 1024
MAX_REPLY = 32 * 1024 * 1024
_HEADER = struct.Struct(">I")


class ProtocolError(Exception):
    """A frame that cannot be used: ``code`` is too_large, malformed, closed or timeout."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code, self.message = code, message


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        try:
            chunk = sock.recv(min(n - len(buf), 1 << 20))
        except TimeoutError:
            raise ProtocolError("timeout", f"no data within {sock.gettimeout()} s") from None
        if not chunk:
            raise ProtocolError("closed", "connection closed by the peer")
        buf += chunk
    return bytes(buf)


def send_frame(sock: socket.socket, obj: dict) -> None:
    body = json.dumps(obj, separators=(",", ":")).encode()
    sock.sendall(_HEADER.pack(len(body)) + body)


def recv_frame(sock: socket.socket, max_bytes: int) -> dict:
    (n,) = _HEADER.unpack(_recv_exact(sock, _HEADER.size))
    if n > max_bytes:
        raise ProtocolError("too_large", f"frame of {n} bytes exceeds the limit of {max_bytes}")
    body = _recv_exact(sock, n)
    try:
        obj = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise ProtocolError("malformed", f"frame is not UTF-8 JSON: {body[:40]!r}") from None
    if not isinstance(obj, dict):
        raise ProtocolError("malformed", "frame is not a JSON object")
    return obj


def encode_image(image: np.ndarray, encoding: str = "jpg", quality: int = 95) -> str:
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if encoding == "jpg" else []
    ok, buf = cv2.imencode("." + encoding, image, params)
    if not ok:
        raise ValueError(f"cannot encode image as {encoding}")
    return base64.b64encode(buf.tobytes()).decode("ascii")


def decode_image(data: str) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(base64.b64decode(data, validate=True), np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError("image data does not decode")
    return img


# -- server (the Raspberry Pi side) -------------------------------------------------------------
class StationHardware(Protocol):
    """What the Pi drives: its cameras, the LED lights, the gripper's closed sensor."""

    camera_names: list[str]

    def capture(self, camera: str) -> np.ndarray: ...
    def set_lights(self, on: bool) -> None: ...
    def lights_on(self) -> bool: ...
    def gripper_closed(self) -> bool: ...


class StationServer:
    """Serves a :class:`StationHardware` over the framed JSON protocol (``station serve``)."""

    def __init__(self, hardware: StationHardware, token: str, host: str = "127.0.0.1", port: int = 0,
                 encoding: str = "jpg", idle_timeout_s: float = 60.0, max_request: int = MAX_REQUEST) -> None:
        if not token:
            raise ValueError("the station server needs a non-empty shared token")
        self.hw, self.token, self.encoding = hardware, token, encoding
        self.refused: list[tuple[str, str]] = []  # (peer, reason), also logged: for tests and doctor
        self._lock = threading.Lock()
        srv = self

        class Handler(socketserver.BaseRequestHandler):
            def handle(self) -> None:
                srv._serve_connection(self.request, f"{self.client_address[0]}:{self.client_address[1]}",
                                      idle_timeout_s, max_request)

        class Server(socketserver.ThreadingTCPServer):
            allow_reuse_address = True
            daemon_threads = True

        self.server = Server((host, port), Handler)
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return self.server.server_address[1]

    def start(self) -> StationServer:
        self._thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.1},
                                        name="station-server", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        self.server.serve_forever(poll_interval=0.2)

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()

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
                    self._reply(sock, {"v": VERSION, "id": None, "ok": False, "error": exc.code,
                                       "message": exc.message})
                return  # after a framing error the stream cannot be trusted
            except OSError:
                return
            rid = req.get("id")
            token = req.get("token")
            if not isinstance(token, str) or not hmac.compare_digest(token.encode(), self.token.encode()):
                self._refuse(peer, f"unauthorized op {str(req.get('op'))[:40]!r}")
                self._reply(sock, {"v": VERSION, "id": rid, "ok": False, "error": "unauthorized",
                                   "message": "wrong or missing token"})
                return
            reply = self._execute(peer, req)
            if not self._reply(sock, reply):
                return

    def _reply(self, sock: socket.socket, obj: dict) -> bool:
        try:
            send_frame(sock, obj)
            return True
        except OSError:
            return False

    def _execute(self, peer: str, req: dict) -> dict:
        rid, op, args = req.get("id"), req.get("op"), req.get("args") or {}
        base = {"v": VERSION, "id": rid}
        if not isinstance(args, dict):
            self._refuse(peer, "args is not an object")
            return {**base, "ok": False, "error": "malformed", "message": "args must be an object"}
        try:
            if op == "ping":
                return {**base, "ok": True, "result": {"time": time.time()}}
            if op == "status":
                return {**base, "ok": True, "result": {"lights": self.hw.lights_on(),
                                                       "gripper_closed": self.hw.gripper_closed(),
                                                       "cameras": list(self.hw.camera_names)}}
            if op == "set_lights":
                on = args.get("on")
                if not isinstance(on, bool):
                    return {**base, "ok": False, "error": "malformed", "message": "set_lights needs on: bool"}
                self.hw.set_lights(on)
                return {**base, "ok": True, "result": {"lights": self.hw.lights_on()}}
            if op == "capture":
                cam = args.get("camera")
                if cam not in self.hw.camera_names:
                    return {**base, "ok": False, "error": "no_camera",
                            "message": f"no camera {cam!r} (have {', '.join(self.hw.camera_names)})"}
                img = self.hw.capture(cam)
                return {**base, "ok": True, "result": {
                    "camera": cam, "timestamp": time.time(), "width": int(img.shape[1]), "height": int(img.shape[0]),
                    "encoding": self.encoding, "data": encode_image(img, self.encoding)}}
        except Exception as exc:  # hardware trouble is an error reply, never a dead server
            log.warning("station: %s failed: %s", op, exc)
            return {**base, "ok": False, "error": "hardware", "message": f"{op}: {exc}"}
        self._refuse(peer, f"unknown op {str(op)[:40]!r}")
        return {**base, "ok": False, "error": "unknown_op", "message": f"unknown op {str(op)[:40]!r}"}


# -- client (the robot side) --------------------------------------------------------------------
@dataclass(frozen=True)
class StationConfig:
    host: str = "192.168.12.30"
    port: int = 5700
    token: str = ""
    token_env: str | None = None  # read the token from this environment variable (keeps it out of files)
    timeout_s: float = 3.0  # connect and every request
    capture_timeout_s: float = 10.0
    status_poll_s: float = 0.5
    max_reply: int = MAX_REPLY
    cameras: dict[str, dict] = field(default_factory=dict)  # name -> {intrinsics: {...}} (cell file)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StationConfig:
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known - {"type"}
        if unknown:
            raise ValueError(f"station_tcp: unknown setting(s) {', '.join(sorted(unknown))}")
        kw = {k: v for k, v in d.items() if k in known}
        if kw.get("token_env") and not kw.get("token"):
            kw["token"] = os.environ.get(kw["token_env"], "")
        return cls(**kw)


class StationClient:
    """The workstation as a :class:`screwdrive.devices.interfaces.Workstation` over the framed protocol.

    One connection, opened lazily on a worker and reopened after any error; one request at a time
    on it. A status poller keeps ``lights_on()``/``gripper_closed()`` answerable without I/O."""

    def __init__(self, name: str, cfg: StationConfig, intrinsics: dict[str, CameraIntrinsics], clock: Any = None):
        if not cfg.token:
            raise ValueError(f"{name}: station_tcp needs the shared token (cell file `token:` or `token_env:`)")
        self.name, self.cfg, self.clock = name, cfg, clock
        self._worker = Worker(name, threads=3)
        self._io_lock = threading.Lock()  # one request at a time on the socket
        self._lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._next_id = 1
        self._status: dict | None = None
        self._link_error: DeviceError | None = None
        self.cameras: dict[str, StationCamera] = {n: StationCamera(n, k, self) for n, k in intrinsics.items()}
        self._stop = threading.Event()
        self._poller = threading.Thread(target=self._poll_loop, name=f"screwdrive-{name}-status", daemon=True)
        self._poller.start()

    def _now(self) -> float:
        return self.clock.now() if self.clock is not None else time.monotonic()

    def request(self, op: str, args: dict | None = None, timeout_s: float | None = None) -> dict:
        """One request/reply (worker threads only); DeviceError naming the fault otherwise."""
        where = f"{self.cfg.host}:{self.cfg.port}"
        with self._io_lock:
            try:
                if self._sock is None:
                    self._sock = socket.create_connection((self.cfg.host, self.cfg.port), timeout=self.cfg.timeout_s)
                self._sock.settimeout(timeout_s or self.cfg.timeout_s)
                rid = self._next_id
                self._next_id += 1
                send_frame(self._sock, {"v": VERSION, "id": rid, "token": self.cfg.token, "op": op, "args": args or {}})
                reply = recv_frame(self._sock, self.cfg.max_reply)
            except ConnectionRefusedError:
                self._drop()
                raise DeviceError(self.name, "unreachable", f"connection refused at {where}: is `screwdrive station "
                                                            "serve` running on the Pi?") from None
            except TimeoutError:
                self._drop()
                raise DeviceError(self.name, "timeout", f"no reply from {where} within "
                                                        f"{timeout_s or self.cfg.timeout_s:g} s ({op})") from None
            except ProtocolError as exc:
                self._drop()
                fault = "timeout" if exc.code == "timeout" else "protocol"
                raise DeviceError(self.name, fault, f"{op}: {exc.message}") from None
            except OSError as exc:
                self._drop()
                raise DeviceError(self.name, "unreachable", f"network error talking to {where}: {exc}") from None
            if reply.get("id") not in (rid, None):
                self._drop()
                raise DeviceError(self.name, "protocol", f"{op}: reply to request {reply.get('id')}, expected {rid}")
            if not reply.get("ok") and reply.get("error") in ("unauthorized", "too_large", "malformed"):
                self._drop()  # the server closes after these: never reuse the socket
        if not reply.get("ok"):
            err = str(reply.get("error"))
            fault = "auth" if err == "unauthorized" else err
            raise DeviceError(self.name, fault, f"{op} refused by the station: {reply.get('message', err)}")
        return reply.get("result") or {}

    def _drop(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def _poll_loop(self) -> None:
        while not self._stop.is_set():
            try:
                st = self.request("status")
                with self._lock:
                    self._status, self._link_error = st, None
            except DeviceError as exc:
                with self._lock:
                    self._link_error = exc
            self._stop.wait(self.cfg.status_poll_s)

    def refresh(self) -> dict:
        st = self.request("status")
        with self._lock:
            self._status, self._link_error = st, None
        return st

    def _snapshot(self) -> dict:
        with self._lock:
            st, err = self._status, self._link_error
        if err is not None:
            raise err
        if st is None:
            raise DeviceError(self.name, "connecting", f"no status yet from {self.cfg.host}:{self.cfg.port}")
        return st

    # -- Workstation ---------------------------------------------------------------------------
    def set_lights(self, on: bool) -> Job:
        job = ThreadJob(self.name, f"lights {'on' if on else 'off'}", self._worker)

        def work(j: ThreadJob) -> None:
            res = self.request("set_lights", {"on": bool(on)})
            with self._lock:
                if self._status is not None:
                    self._status = {**self._status, "lights": bool(res.get("lights", on))}
            j.succeed(f"lights {'on' if res.get('lights', on) else 'off'}")

        return self._worker.run_job(job, work)

    def lights_on(self) -> bool:
        return bool(self._snapshot().get("lights"))

    def gripper_closed(self) -> bool:
        return bool(self._snapshot().get("gripper_closed"))

    def capture_frame(self, camera: str, job: ThreadJob, seq: int) -> Frame:
        res = self.request("capture", {"camera": camera}, timeout_s=self.cfg.capture_timeout_s)
        try:
            image = decode_image(res["data"])
        except (KeyError, ValueError, TypeError) as exc:
            raise DeviceError(self.name, "protocol", f"capture {camera}: image unreadable: {exc}") from None
        cam = self.cameras[camera]
        return Frame(camera, image, self._now(), cam.intrinsics, seq)

    def close(self) -> None:
        self._stop.set()
        self._worker.close()
        with self._io_lock:
            self._drop()


class StationCamera:
    """One station camera seen through the workstation link."""

    def __init__(self, name: str, intrinsics: CameraIntrinsics, client: StationClient) -> None:
        self.name, self.intrinsics, self._client = name, intrinsics, client
        self._seq = 0

    def capture(self) -> Job:
        self._seq += 1
        seq = self._seq
        job = ThreadJob(self._client.name, f"capture {self.name}", self._client._worker)

        def work(j: ThreadJob) -> None:
            frame = self._client.capture_frame(self.name, j, seq)
            j.succeed(f"captured {self.name} ({frame.image.shape[1]}x{frame.image.shape[0]})", frame)

        return self._client._worker.run_job(job, work)


def make_station_tcp(name: str, config: dict, clock: Any = None,
                     intrinsics: dict[str, CameraIntrinsics] | None = None) -> StationClient:
    """Cell-file factory for ``type: station_tcp``. Camera intrinsics come from the cell file's
    ``calibration.stations`` (pass them as ``intrinsics``) or from the options' ``cameras``."""
    cfg = StationConfig.from_dict(config)
    if intrinsics is None:
        intrinsics = {n: CameraIntrinsics(**c["intrinsics"]) for n, c in cfg.cameras.items()}
    return StationClient(name, cfg, intrinsics, clock)


__all__ = ["JobState", "ProtocolError", "StationClient", "StationConfig", "StationHardware", "StationServer",
           "decode_image", "encode_image", "make_station_tcp", "recv_frame", "send_frame"]


class PiStationHardware:
    """The real Raspberry Pi side: C922s through OpenCV (V4L2, MJPG, fixed exposure) and the LED
    lights and gripper sensor on GPIO pins through ``gpiozero`` (installed on Raspberry Pi OS).
    Blocking calls are fine here: the server runs each connection on its own thread."""

    def __init__(self, cameras: dict[str, dict], lights_pin: int | None = None, gripper_pin: int | None = None):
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
