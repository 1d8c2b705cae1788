"""The panel's HTTP server and its terminal client against a real aiohttp server on loopback; the
test's own thread plays the runner (it applies the queued commands, as the runner's hold does)."""

from __future__ import annotations

import concurrent.futures
import json
import urllib.error
import urllib.request

import numpy as np
import py_trees
import pytest

from screwdrive.behaviours import keys
from screwdrive.devices.clock import VirtualClock
from screwdrive.devices.interfaces import Frame
from screwdrive.executive.cli.main import main
from screwdrive.executive.journal import Journal
from screwdrive.executive.panel import client
from screwdrive.executive.panel.bind import Bind
from screwdrive.executive.panel.control import PanelControl
from screwdrive.executive.panel.server import PanelServer
from screwdrive.executive.panel.state import PanelState
from screwdrive.executive.run.runner import StopRequest
from screwdrive.perception.geometry import CameraIntrinsics
from screwdrive.perception.holes import HoleDetection, HoleDetections


class Cell:
    def __init__(self, token=""):
        py_trees.blackboard.Blackboard.clear()
        self.pool = concurrent.futures.ThreadPoolExecutor(2)
        self.journal = Journal(":memory:", VirtualClock())
        self.journal.begin_cycle("v")
        self.tree = py_trees.trees.BehaviourTree(py_trees.behaviours.Running("Leaf"))
        self.control = PanelControl(clock=self.journal.clock, tree=self.tree, journal=self.journal,
                                    stop=StopRequest(), hole_ids=["1", "2"], speed=0)
        self.state = PanelState(variant="v", hole_ids=["1", "2"], journal=self.journal, clock=self.journal.clock,
                                ack_channels=lambda: ["the operator panel"], control_status=self.control.status)
        self.server = PanelServer(Bind("127.0.0.1", 0), token, self.state, self.control)
        self.server.start()
        self.base = f"http://127.0.0.1:{self.server.port}"

    def call(self, fn, *args):
        """``fn(*args)`` on another thread while this one applies the panel's queue (as the runner)."""
        future = self.pool.submit(fn, *args)
        while not future.done():
            self.control.apply()
            concurrent.futures.wait([future], timeout=0.01)
        return future.result()

    def request(self, path, *, body=None, headers=None):
        def go():
            req = urllib.request.Request(self.base + path, data=None if body is None else json.dumps(body).encode(),
                                         headers=headers or {}, method="GET" if body is None else "POST")
            try:
                with urllib.request.urlopen(req, timeout=10) as r:
                    return r.status, r.headers.get("Content-Type", ""), r.read()
            except urllib.error.HTTPError as exc:
                return exc.code, exc.headers.get("Content-Type", ""), exc.read()
        return self.call(go)

    def close(self):
        self.control.close()
        self.server.stop(grace_s=0)
        self.pool.shutdown()
        self.journal.close()


@pytest.fixture
def cell():
    c = Cell()
    yield c
    c.close()


COMMAND = {"X-Screwdrive-Panel": "1", "Content-Type": "application/json"}


def test_the_page_and_its_assets_need_no_build_step(cell):
    status, kind, body = cell.request("/")
    assert status == 200 and kind.startswith("text/html")
    page = body.decode()
    for button in ("pause", "resume", "acknowledge", "abort"):
        assert f'id="{button}"' in page
    assert cell.request("/static/panel.js")[0] == 200 and cell.request("/static/panel.css")[0] == 200
    assert cell.request("/static/../server.py")[0] == 404


def test_state_shows_the_holes_the_safety_and_the_control(cell):
    status, _, body = cell.request("/api/state")
    state = json.loads(body)
    assert status == 200 and state["variant"] == "v" and state["run"] == "connecting"
    assert [h["id"] for h in state["holes"]] == ["1", "2"]
    assert state["control"]["paused"] is False and state["safety"]["stopped"] is False


def test_a_command_is_applied_by_the_runner_and_answered(cell):
    status, _, body = cell.request("/api/pause", body={"who": "ann"}, headers=COMMAND)
    assert status == 200 and json.loads(body)["ok"] and cell.control.paused
    status, _, body = cell.request("/api/pause", body={"who": "ann"}, headers=COMMAND)
    assert status == 409 and "already paused" in json.loads(body)["message"]
    assert [a["who"] for a in cell.journal.operator_actions()] == ["ann", "ann"]
    assert cell.journal.operator_actions()[0]["origin"] == "127.0.0.1"


@pytest.mark.parametrize(("path", "body", "headers", "status"), [
    ("/api/pause", {"who": "ann"}, {"Content-Type": "application/json"}, 403),   # no panel header
    ("/api/pause", {"who": ""}, COMMAND, 400),
    ("/api/retry", {"who": "ann"}, COMMAND, 400),                                  # no hole
    ("/api/dance", {"who": "ann"}, COMMAND, 404),
    ("/api/pause", {"who": "ann"}, {**COMMAND, "Origin": "http://evil.example"}, 403)])
def test_bad_commands_are_refused_and_nothing_is_done(cell, path, body, headers, status):
    assert cell.request(path, body=body, headers=headers)[0] == status
    assert not cell.control.paused and cell.journal.operator_actions() == []


def test_events_stream_the_state(cell):
    def first_event():
        with urllib.request.urlopen(cell.base + "/api/events", timeout=10) as r:
            assert r.headers["Content-Type"].startswith("text/event-stream")
            for raw in r:
                line = raw.decode().strip()
                if line.startswith("data: "):
                    return json.loads(line[6:])
        return None
    assert cell.call(first_event)["variant"] == "v"


def test_the_arm_image_comes_with_its_detected_holes(cell):
    image = np.full((240, 320), 90, np.uint8)
    frame = Frame("arm_camera", image, 0.0, CameraIntrinsics(300.0, 300.0, 160.0, 120.0, 320, 240), 7)
    py_trees.blackboard.Blackboard.set(keys.ARM_FRAME, frame)
    py_trees.blackboard.Blackboard.set(keys.HOLE_DETECTIONS,
                                       HoleDetections([HoleDetection(100.0, 100.0, 10.0)], (320, 240), "default", 10.0))
    cell.state.refresh(1)
    state = json.loads(cell.request("/api/state")[2])
    assert state["images"] == {"arm": 7}
    status, kind, data = cell.request("/api/image/arm")
    assert status == 200 and kind == "image/jpeg" and data[:2] == b"\xff\xd8"
    assert cell.request("/api/image/station-c1")[0] == 404


def test_a_token_is_needed_on_every_request_when_set():
    cell = Cell(token="tok-12345")
    try:
        assert cell.request("/")[0] == 401
        assert cell.request("/api/state")[0] == 401
        assert cell.request("/?token=tok-12345")[0] == 200
        assert cell.request("/api/state", headers={"X-Panel-Token": "tok-12345"})[0] == 200
        wrong = {**COMMAND, "X-Panel-Token": "nope-1234"}
        assert cell.request("/api/pause", body={"who": "ann"}, headers=wrong)[0] == 401
        assert not cell.control.paused
    finally:
        cell.close()


def test_screwdrive_panel_attaches_and_acts(cell, capsys):
    address = f"127.0.0.1:{cell.server.port}"
    assert cell.call(main, ["panel", address]) == 0
    assert "v: connecting, tick 0" in capsys.readouterr().out
    assert cell.call(main, ["panel", address, "--pause", "--who", "bob"]) == 0
    assert cell.control.paused and "paused" in capsys.readouterr().out
    assert cell.call(main, ["panel", address, "--retry", "2", "--who", "bob"]) == 1  # not flagged: refused
    assert "refused: retry 2: hole 2 is still to do" in capsys.readouterr().out
    assert [a["who"] for a in cell.journal.operator_actions()] == ["bob", "bob"]


def test_screwdrive_panel_says_when_nothing_listens(capsys):
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["panel", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert f"no panel at 127.0.0.1:{port}" in err and "--panel" in err and len(err.strip().splitlines()) == 1


def test_describe_names_a_safety_stop_and_the_holes():
    text = client.describe({"variant": "v", "run": "running", "tick": 5, "time_s": 1.0, "phase": "hole 2 (2 of 8)",
                            "safety": {"stopped": True, "source": "arm_protective_stop", "holding": "waiting"},
                            "waiting_for": ["Wait for clearance: waiting"],
                            "holes": [{"id": "1", "result": "ok"}, {"id": "2", "result": "operator"}]})
    assert "SAFETY STOP arm_protective_stop" in text and "1 ok, 2 operator" in text


def test_the_state_never_breaks_the_run(cell):
    from screwdrive.executive.run.observer import TickChanges

    class Broken:  # a tick whose changes cannot be read
        @property
        def structure_changed(self):
            raise RuntimeError("boom")

    cell.state(Broken())  # type: ignore[arg-type]
    cell.state(TickChanges(1, cell.tree.root, (), {}, False))
    assert "boom" in json.loads(cell.request("/api/state")[2])["problem"]
