"""A loopback emulator of the UR Dashboard Server's text protocol (port 29999 on a controller).

One command per line, one reply line, a greeting on connect — what ``ur_rtde.DashboardClient``
expects. Implemented: ``robotmode``, ``safetystatus``, ``safetymode``, ``PolyscopeVersion``,
``is in remote control``, ``power on``/``power off``, ``brake release``, ``close safety popup``,
``close popup``, ``unlock protective stop``, ``restart safety``, ``play``/``pause``/``stop``,
``programState``, ``quit``; anything else answers ``could not understand: '<cmd>'`` like the robot.

Fault switches (:meth:`DashboardEmulator.protective_stop`, ``emergency_stop`` attribute): a
protective stop can only be unlocked ``unlock_wait_s`` after it happened (the controller's rule),
and not while ``cause_persists`` is true; an emergency stop cannot be cleared from here at all.
"""

from __future__ import annotations

import logging
import socketserver
import threading
import time

from screwdrive.devices.serving import BackgroundServer, Served

log = logging.getLogger(__name__)

GREETING = "Connected: Universal Robots Dashboard Server"


class DashboardEmulator(Served):
    """Binds when built; :meth:`start` serves on a daemon thread, one thread per connection."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, unlock_wait_s: float = 5.0) -> None:
        self.unlock_wait_s = unlock_wait_s
        self.lock = threading.Lock()
        self.robot_mode = "RUNNING"
        self.safety = "NORMAL"
        self.popup = False
        self.cause_persists = False
        self.emergency_stop = False
        self._stopped_at = 0.0
        self.remote = True
        self.commands: list[str] = []
        emu = self

        class Handler(socketserver.StreamRequestHandler):
            timeout = 30.0

            def handle(self) -> None:
                self.wfile.write((GREETING + "\n").encode())
                for raw in self.rfile:
                    cmd = raw.decode(errors="replace").strip()
                    if not cmd:
                        continue
                    reply = emu.reply(cmd)
                    self.wfile.write((reply + "\n").encode())
                    if cmd == "quit":
                        return

        self._serving = BackgroundServer(Handler, host, port, name="dashboard-emulator")

    # -- faults --------------------------------------------------------------------------------
    def protective_stop(self, cause_persists: bool = False) -> None:
        with self.lock:
            self.safety, self.popup, self.cause_persists = "PROTECTIVE_STOP", True, cause_persists
            self._stopped_at = time.monotonic()

    # -- protocol ------------------------------------------------------------------------------
    def reply(self, cmd: str) -> str:
        with self.lock:
            self.commands.append(cmd)
            low = cmd.lower()
            if self.emergency_stop:
                self.safety = "ROBOT_EMERGENCY_STOP"
            if low == "robotmode":
                return f"Robotmode: {self.robot_mode}"
            if low == "safetystatus":
                return f"Safetystatus: {self.safety}"
            if low == "safetymode":
                return f"Safetymode: {self.safety}"
            if low == "polyscopeversion":
                return "URSoftware 5.11.1.108318 (Mar 22 2021)"
            if low == "is in remote control":
                return "true" if self.remote else "false"
            if low == "power on":
                self.robot_mode = "IDLE"
                return "Powering on"
            if low == "power off":
                self.robot_mode = "POWER_OFF"
                return "Powering off"
            if low == "brake release":
                self.robot_mode = "RUNNING"
                return "Brake releasing"
            if low == "close safety popup":
                self.popup = False
                return "closing safety popup"
            if low == "close popup":
                return "closing popup"
            if low == "unlock protective stop":
                if self.safety != "PROTECTIVE_STOP":
                    return "Cannot unlock protective stop, the robot is not in protective stop"
                if time.monotonic() - self._stopped_at < self.unlock_wait_s:
                    return ("Cannot unlock protective stop until 5s after occurrence. Always inspect cause of "
                            "protective stop before unlocking")
                if self.cause_persists:
                    return "Protective stop releasing"  # accepted, but the controller stops again at once
                self.safety = "NORMAL"
                return "Protective stop releasing"
            if low == "restart safety":
                if self.emergency_stop:
                    return "Cannot restart safety: emergency stop is pressed"
                self.safety, self.robot_mode = "NORMAL", "POWER_OFF"
                return "Restarting safety"
            if low in ("play", "pause", "stop"):
                return {"play": "Starting program", "pause": "Pausing program", "stop": "Stopped"}[low]
            if low == "programstate":
                return "STOPPED <unnamed>"
            if low == "quit":
                return "Disconnected"
            return f"could not understand: '{cmd}'"
