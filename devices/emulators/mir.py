"""A loopback MiR100 REST API v2.0.0 emulator: the subset ``screwdrive.devices.adapters.mir`` uses, same JSON shapes.

Endpoints (under ``/api/v2.0.0``, Basic auth ``user:sha256hex(password)``, 401 otherwise):
``GET/PUT /status``, ``GET /missions``, ``GET/POST/DELETE /mission_queue``,
``GET/DELETE /mission_queue/{id}``. Errors answer ``{"error_code", "error_human"}`` like the robot.

The robot moves over real monotonic time (it is a separate server, not part of the run's clock),
multiplied by ``speedup`` so tests finish quickly. Missions: one per goal (named like the goal),
``Dock`` (parameter ``marker``) and ``Undock``.

Fault switches (constructor, :meth:`MirEmulator.set_faults`, or unauthenticated
``POST /_emulator/faults`` with a JSON object — an emulator-only endpoint, not MiR's):
``emergency_stop`` (the button: state 10 while true; after release paused with an error until the
robot is reset, see below), ``abort_next``
(the next N missions abort part-way), ``http_500`` (the next N API requests answer 500),
``delay_s`` (every API reply waits this long), ``error_state`` (state 12 with an error until
``PUT /status {"clear_error": true}``).

An emergency stop is not a scanner stop: once released, the robot stays paused with the error and
refuses ``PUT /status {"state_id": 3}`` and ``clear_error`` until it is reset on the robot. That reset
is a person's act, so the API has no call for it; the emulator offers :meth:`MirEmulator.reset` and
the emulator-only ``POST /_emulator/reset`` (refused while the button is still pressed), after
which the robot is Ready.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import re
import threading
import time
import uuid
from base64 import b64encode
from collections import deque
from dataclasses import asdict, dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from screwdrive.devices.emulators.faults import set_fault_switches
from screwdrive.devices.serving import BackgroundServer, Served

log = logging.getLogger(__name__)

API = "/api/v2.0.0"
STATE_TEXT = {1: "Starting", 2: "ShuttingDown", 3: "Ready", 4: "Pause", 5: "Executing", 6: "Aborted",
              7: "Completed", 8: "Docked", 9: "Docking", 10: "EmergencyStop", 11: "ManualControl", 12: "Error"}

DEFAULT_GOALS: dict[str, tuple[float, float, float]] = {
    "home": (0.0, 0.0, 0.0),
    "station_1": (4.0, 2.0, 90.0),
    "station_2": (-3.0, 5.0, 180.0),
}
# marker -> pose the base ends at after docking to it
DEFAULT_MARKERS: dict[str, tuple[float, float, float]] = {
    "station_1": (4.0, 2.45, 90.0),
    "station_2": (-3.45, 5.0, 180.0),
    "ws1": (4.0, 2.45, 90.0),
}


@dataclass
class MirFaults:
    emergency_stop: bool = False
    abort_next: int = 0
    http_500: int = 0
    delay_s: float = 0.0
    error_state: bool = False


class _Robot:
    """The emulated robot's state; every method runs under the server's lock."""

    def __init__(self, goals: dict, markers: dict, speed_m_s: float, dock_s: float, speedup: float) -> None:
        self.goals, self.markers = dict(goals), dict(markers)
        self.speed, self.dock_s, self.speedup = speed_m_s, dock_s, speedup
        self.missions = {name: str(uuid.uuid5(uuid.NAMESPACE_URL, f"mir-emu/{name}"))
                         for name in [*self.goals, "Dock", "Undock"]}
        self.by_guid = {g: n for n, g in self.missions.items()}
        self.x = self.y = self.th = 0.0
        self.state_id = 3
        self.errors: list[dict] = []
        self.estop_reset_needed = False  # released e-stop, not reset on the robot yet
        self.queue: list[dict] = []
        self.next_id = 1
        self.current: dict | None = None  # the executing entry, with its motion plan
        self.sim_t = 0.0
        self._last = time.monotonic()
        self.faults = MirFaults()

    # -- time ----------------------------------------------------------------------------------
    def advance(self) -> None:
        now = time.monotonic()
        dt, self._last = (now - self._last) * self.speedup, now
        if self.faults.emergency_stop:
            if self.state_id != 10:
                self.state_id = 10
                self.estop_reset_needed = True
                self.errors = [{"code": 10, "description": "Emergency stop button pressed", "module": "Safety"}]
            return
        if self.state_id == 10:  # released: the robot waits paused with the error until reset on the robot
            self.state_id = 4
            self.errors = [{"code": 10, "description": "Emergency stop released: reset required", "module": "Safety"}]
        if self.faults.error_state and self.state_id != 12:
            self.state_id = 12
            self.errors = [{"code": 7012, "description": "Motor controller fault", "module": "Motors"}]
        if self.state_id in (4, 12):
            return
        self.sim_t += dt
        if self.current is None:
            self._start_next()
        cur = self.current
        if cur is None:
            return
        plan = cur["_plan"]
        f = min(1.0, (self.sim_t - plan["t0"]) / max(plan["duration"], 1e-6))
        (x0, y0, t0), (x1, y1, t1) = plan["start"], plan["goal"]
        self.x, self.y = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        self.th = t0 + f * ((t1 - t0 + 180.0) % 360.0 - 180.0)
        if plan.get("abort_at") is not None and f >= plan["abort_at"]:
            self._end(cur, "Aborted", "Failed to reach goal: path is blocked", 3)
            self.errors = [{"code": 1015, "description": "Planner: no path to the goal", "module": "Planner"}]
        elif f >= 1.0:
            self._end(cur, "Done", "", 8 if plan["kind"] == "dock" else 3)

    def _start_next(self) -> None:
        pending = [e for e in self.queue if e["state"] == "Pending"]
        if not pending:
            return
        e = pending[0]
        name = self.by_guid[e["mission_id"]]
        start = (self.x, self.y, self.th)
        kind, goal, message = "move", start, ""
        if name == "Dock":
            marker = next((p.get("value") for p in e.get("parameters", []) if p.get("id") == "marker"), None)
            kind = "dock"
            if marker not in self.markers:
                self._end(e, "Aborted", f"Docking failed: marker {marker!r} not found", 3)
                return
            goal = self.markers[marker]
        elif name == "Undock":
            th = math.radians(self.th)
            goal = (self.x - 0.5 * math.cos(th), self.y - 0.5 * math.sin(th), self.th)
        else:
            goal = self.goals[name]
        dist = math.hypot(goal[0] - start[0], goal[1] - start[1])
        duration = (self.dock_s if kind == "dock" else 0.5) + dist / self.speed
        abort_at = None
        if self.faults.abort_next > 0:
            self.faults.abort_next -= 1
            abort_at = 0.3
        e["state"], e["message"], e["started"] = "Executing", message, time.strftime("%Y-%m-%dT%H:%M:%S")
        e["_plan"] = {"t0": self.sim_t, "duration": duration, "start": start, "goal": goal, "kind": kind,
                      "abort_at": abort_at}
        self.current = e
        self.state_id = 9 if kind == "dock" else 5

    def _end(self, e: dict, state: str, message: str, state_id: int) -> None:
        e["state"], e["message"], e["finished"] = state, message, time.strftime("%Y-%m-%dT%H:%M:%S")
        if self.current is e:
            self.current = None
        self.state_id = state_id

    def reset(self) -> bool:
        """The operator resets the robot after an e-stop (on the robot): Ready again, or Pause if a
        mission is still queued as executing. False while the button is still pressed."""
        if self.faults.emergency_stop or self.state_id == 10:
            return False
        if self.estop_reset_needed:
            self.estop_reset_needed = False
            self.errors = []
            self.state_id = 4 if self.current is not None else 3
        return True

    # -- API views -----------------------------------------------------------------------------
    def status(self) -> dict:
        cur = self.current
        return {
            "robot_name": "MiR100 emulator", "state_id": self.state_id, "state_text": STATE_TEXT[self.state_id],
            "mode_id": 7, "mode_text": "Mission",
            "mission_text": f"Executing {self.by_guid[cur['mission_id']]}" if cur else "Waiting for new missions...",
            "mission_queue_id": cur["id"] if cur else None, "battery_percentage": 87.5,
            "position": {"x": round(self.x, 4), "y": round(self.y, 4), "orientation": round(self.th, 3)},
            "velocity": {"linear": self.speed if cur else 0.0, "angular": 0.0},
            "errors": list(self.errors), "map_id": "emulator-map",
        }

    @staticmethod
    def entry(e: dict) -> dict:
        return {k: v for k, v in e.items() if not k.startswith("_")}


class MirEmulator(Served):
    """Start with :meth:`start` (serves on a daemon thread), stop with :meth:`stop`."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, user: str = "distributor",
                 password: str = "distributor", speedup: float = 1.0, speed_m_s: float = 1.0, dock_s: float = 4.0,
                 goals: dict | None = None, markers: dict | None = None, faults: dict | None = None) -> None:
        self.user, self.password = user, password
        self._auth = "Basic " + b64encode(f"{user}:{hashlib.sha256(password.encode()).hexdigest()}".encode()).decode()
        self.robot = _Robot(goals or DEFAULT_GOALS, markers or DEFAULT_MARKERS, speed_m_s, dock_s, speedup)
        self.lock = threading.Lock()
        self.requests = 0
        # (method, API path, JSON body) of the latest authenticated requests, for tests to check
        # what a client sent (e.g. that it never set an e-stopped robot ready); bounded for long runs.
        self.calls: deque[tuple[str, str, Any]] = deque(maxlen=2000)
        if faults:
            self.set_faults(**faults)
        self._serving = BackgroundServer(_make_handler(self), host, port, name="mir-emulator",
                                         server_class=ThreadingHTTPServer)

    def reset(self) -> bool:
        """The operator's reset on the robot after an e-stop (see the module docstring)."""
        with self.lock:
            self.robot.advance()
            return self.robot.reset()

    def set_faults(self, **kw: Any) -> MirFaults:
        with self.lock:
            set_fault_switches(self.robot.faults, kw, "MiR")
            if "error_state" in kw and not kw["error_state"] and self.robot.state_id == 12:
                pass  # stays in error until the client clears it, like the robot
            return MirFaults(**asdict(self.robot.faults))

    # -- request handling (called from handler threads) ----------------------------------------
    def handle(self, method: str, path: str, headers: Any, body: bytes) -> tuple[int, Any]:
        if path.startswith("/_emulator/reset") and method == "POST":
            done = self.reset()
            with self.lock:
                status = self.robot.status()
            if not done:
                return 409, {"error_code": "409", "error_human": "Cannot reset: the emergency stop is still pressed"}
            return 200, status
        if path.startswith("/_emulator/faults"):
            if method == "POST":
                try:
                    return 200, asdict(self.set_faults(**json.loads(body or b"{}")))
                except (ValueError, TypeError) as exc:
                    return 400, {"error_code": "400", "error_human": str(exc)}
            return 200, asdict(self.robot.faults)
        with self.lock:
            self.requests += 1
            delay = self.robot.faults.delay_s
        if delay > 0:
            time.sleep(delay)
        if headers.get("Authorization") != self._auth:
            return 401, {"error_code": "401", "error_human": "Unauthorized: wrong user or password"}
        if not path.startswith(API + "/"):
            return 404, {"error_code": "404", "error_human": f"No such resource {path}"}
        path = path[len(API):].split("?")[0].rstrip("/")
        with self.lock:
            if self.robot.faults.http_500 > 0:
                self.robot.faults.http_500 -= 1
                return 500, {"error_code": "500", "error_human": "Internal server error (emulated)"}
            self.robot.advance()
            try:
                data = json.loads(body) if body else None
            except ValueError:
                return 400, {"error_code": "400", "error_human": "Body is not valid JSON"}
            self.calls.append((method, path, data))
            return self._route(method, path, data)

    def _route(self, method: str, path: str, data: Any) -> tuple[int, Any]:
        r = self.robot
        if path == "/status" and method == "GET":
            return 200, r.status()
        if path == "/status" and method == "PUT":
            if not isinstance(data, dict):
                return 400, {"error_code": "400", "error_human": "Expected a JSON object"}
            if data.get("clear_error"):
                if r.state_id == 10:
                    return 400, {"error_code": "400", "error_human": "Cannot clear errors in emergency stop"}
                if r.estop_reset_needed:
                    return 400, {"error_code": "400",
                                 "error_human": "Emergency stop released but not reset: reset it on the robot"}
                r.faults.error_state = False
                r.errors = []
                if r.state_id == 12:
                    r.state_id = 4
            if "state_id" in data:
                sid = data["state_id"]
                if sid not in (3, 4):
                    return 400, {"error_code": "400", "error_human": f"Argument error: state_id {sid} not settable"}
                if r.state_id in (10, 12):
                    return 400, {"error_code": "400",
                                 "error_human": f"Robot is in {STATE_TEXT[r.state_id]}, cannot change state"}
                if sid == 3 and r.estop_reset_needed:
                    return 400, {"error_code": "400",
                                 "error_human": "Emergency stop released but not reset: reset it on the robot"}
                if sid == 4:
                    r.state_id = 4
                elif r.state_id == 4:
                    r.state_id = 9 if r.current and r.current["_plan"]["kind"] == "dock" else (5 if r.current else 3)
                    r.errors = []
            return 200, r.status()
        if path == "/missions" and method == "GET":
            return 200, [{"guid": g, "name": n, "url": f"{API}/missions/{g}"} for n, g in r.missions.items()]
        if path == "/mission_queue":
            if method == "GET":
                return 200, [{"id": e["id"], "state": e["state"], "url": f"{API}/mission_queue/{e['id']}"}
                             for e in r.queue]
            if method == "POST":
                if not isinstance(data, dict) or data.get("mission_id") not in r.by_guid:
                    return 400, {"error_code": "400", "error_human": "Argument error: unknown mission_id"}
                e = {"id": r.next_id, "mission_id": data["mission_id"], "state": "Pending",
                     "parameters": list(data.get("parameters") or []), "message": "", "priority": 0,
                     "started": None, "finished": None, "url": f"{API}/mission_queue/{r.next_id}"}
                r.next_id += 1
                r.queue.append(e)
                r.advance()
                return 201, r.entry(e)
            if method == "DELETE":
                for e in r.queue:
                    if e["state"] in ("Pending", "Executing"):
                        r._end(e, "Aborted", "Aborted by user (queue cleared)", r.state_id if r.state_id == 4 else 3)
                return 204, None
        m = re.fullmatch(r"/mission_queue/(\d+)", path)
        if m:
            entry = next((q for q in r.queue if q["id"] == int(m.group(1))), None)
            if entry is None:
                return 404, {"error_code": "404", "error_human": f"Mission queue entry {m.group(1)} not found"}
            if method == "GET":
                return 200, r.entry(entry)
            if method == "DELETE":
                if entry["state"] in ("Pending", "Executing"):
                    r._end(entry, "Aborted", "Aborted by user", r.state_id if r.state_id in (4, 10) else 3)
                return 204, None
        return 404, {"error_code": "404", "error_human": f"No such resource {method} {path}"}


def _make_handler(emu: MirEmulator) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def _do(self) -> None:
            n = int(self.headers.get("Content-Length") or 0)
            body = self.rfile.read(min(n, 1 << 20)) if n else b""
            status, payload = emu.handle(self.command, self.path, self.headers, body)
            raw = b"" if payload is None else json.dumps(payload).encode()
            try:
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(raw)))
                self.end_headers()
                self.wfile.write(raw)
            except OSError:  # the client gave up (timeout): nothing to tell it
                pass

        do_GET = do_PUT = do_POST = do_DELETE = _do

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
            log.debug("mir-emulator: " + format, *args)

    return Handler
