"""The operator panel in a real browser: headless Chromium (Debian's package) loads the page during
a twin run held by an arm protective stop that only the panel can acknowledge, a person's clicks
pause, resume and acknowledge, and the run, its tree and its journal show that each was obeyed."""

from __future__ import annotations

import json
import os
import re
import shutil
import sqlite3
import subprocess
import sys
import threading
import time
import urllib.request
from datetime import datetime
from pathlib import Path

import pytest

from tests.support.cdp import Browser, chromium

pytestmark = pytest.mark.slow

# No operator_ack in the scenario and no console (stdin is not a terminal): the panel is the only
# channel that can acknowledge, so the run ends only if the panel's button reaches the safety hold.
SCENARIO = """\
name: panel_protective_stop
description: UR5e protective stop during the second tightening; nobody but the panel acknowledges
faults:
  - {kind: arm_protective_stop, at: {phase: tightening, occurrence: 2, delay_s: 0.4}, clear_after_s: 2.0}
"""
WHO = "Ann Operator"


class Run:
    """``screwdrive run ... --panel 0`` in its own process; its stderr read on a thread."""

    def __init__(self, tmp: Path) -> None:
        scenario = tmp / "panel_stop.yaml"
        scenario.write_text(SCENARIO)
        self.out = tmp / "run"
        cmd = [sys.executable, "-m", "screwdrive.executive.cli.main", "run", "assembly_object_1",
               "--scenario", str(scenario), "--panel", "127.0.0.1:0", "--panel-speed", "8", "--out", str(self.out),
               "--no-trace", "--json", "--max-time", "900"]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)

    def url(self, timeout_s: float = 60.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in self.lines:
                m = re.match(r"panel: (http://\S+)", line)
                if m:
                    return m.group(1)
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError("the run printed no panel address:\n" + "".join(self.lines))

    def state(self, url: str) -> dict:
        with urllib.request.urlopen(url + "api/state", timeout=10) as r:
            return json.load(r)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(30)


@pytest.fixture
def run(tmp_path):
    r = Run(tmp_path)
    yield r
    r.stop()


@pytest.mark.skipif(chromium() is None, reason="no chromium on PATH (apt-get install chromium)")
def test_pause_resume_and_acknowledge_from_the_page(run, tmp_path):
    url = run.url()
    with Browser.launch(tmp_path / "profile") as page:
        page.navigate(url)
        page.type_into("#who", WHO)
        # the protective stop holds the cell and the page asks for the acknowledgement
        page.wait_for("document.querySelector('#acknowledge').classList.contains('attention')", 120)
        assert "arm_protective_stop" in page.text("#safety-state")
        assert "the operator panel" in page.text("#ack-channels")
        page.wait_for("document.querySelectorAll('#image-row img').length >= 3", 30)
        page.wait_for("[...document.querySelectorAll('#image-row img')].every(i => i.complete && i.naturalWidth > 0)")
        shot = page.screenshot(tmp_path / "panel.png")
        if os.environ.get("SCREWDRIVE_PANEL_SCREENSHOT"):  # docs/images/panel.png is made this way
            shutil.copy(shot, os.environ["SCREWDRIVE_PANEL_SCREENSHOT"])

        page.click("#pause")
        page.wait_for("document.querySelector('#run').textContent === 'paused'")
        paused_tick = run.state(url)["tick"]
        time.sleep(1.5)  # at 8x virtual time and 20 Hz an unpaused run ticks ~240 times in this
        assert run.state(url)["tick"] == paused_tick, "the tree was ticked while paused"
        assert page.text("#tick") == str(paused_tick)

        page.click("#resume")
        page.wait_for(f"Number(document.querySelector('#tick').textContent) > {paused_tick}")
        assert run.state(url)["safety"]["stopped"], "still held: nobody has acknowledged"

        page.click("#acknowledge")
        page.wait_for("document.querySelector('#run').textContent.startsWith('ended')", 180)
        assert page.text("#run") == "ended: success"

    out, _ = run.proc.communicate(timeout=60)
    assert run.proc.returncode == 0, "".join(run.lines)[-3000:]
    report = json.loads(out.strip().splitlines()[-1])
    assert report["status"] == "success"
    [stop] = report["safety_stops"]
    assert stop["source"] == "arm_protective_stop" and stop["cleared_at"] is not None

    db = sqlite3.connect(run.out / "journal.sqlite")
    db.row_factory = sqlite3.Row
    actions = [dict(r) for r in db.execute("SELECT * FROM operator_actions ORDER BY id")]
    assert [a["action"] for a in actions] == ["pause", "resume", "acknowledge"], actions
    assert {a["who"] for a in actions} == {WHO} and {a["origin"] for a in actions} == {"127.0.0.1"}
    times = [datetime.fromisoformat(a["at_utc"].replace("Z", "+00:00")) for a in actions]
    assert times == sorted(times) and (times[1] - times[0]).total_seconds() >= 1.5
    pause, resume, ack = actions
    assert pause["tick"] == resume["tick"] == paused_tick, "ticks between pause and resume"
    assert pause["at"] == resume["at"], "virtual time went on while paused"
    # the stop cleared only after the panel's acknowledgement, and through the tree's unlock
    assert stop["started_at"] < ack["at"] <= stop["cleared_at"]


def test_screwdrive_panel_aborts_a_held_run_like_ctrl_c(run):
    from screwdrive.executive.cli.main import main

    url = run.url()
    address = url.removeprefix("http://").rstrip("/")
    deadline = time.monotonic() + 120
    while not run.state(url)["safety"]["stopped"]:
        assert time.monotonic() < deadline and run.proc.poll() is None, "".join(run.lines)[-3000:]
        time.sleep(0.1)
    assert main(["panel", address, "--abort", "--who", "ci"]) == 0
    out, _ = run.proc.communicate(timeout=60)
    assert run.proc.returncode == 130
    assert json.loads(out.strip().splitlines()[-1])["status"] == "interrupted"
    assert any("halted by the operator panel (ci)" in line for line in run.lines)
    db = sqlite3.connect(run.out / "journal.sqlite")
    assert [r[0] for r in db.execute("SELECT action || ' by ' || who FROM operator_actions")] == ["abort by ci"]
    assert db.execute("SELECT status FROM cycles").fetchone()[0] == "interrupted"
