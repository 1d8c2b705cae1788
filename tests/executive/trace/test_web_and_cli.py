"""``screwdrive run --web``: fetch the viewer page over HTTP, pull the stream with the rerun CLI."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import urllib.request

import pytest

from screwdrive.executive.trace.tracer import _free_port
from tests.support.paths import REPO
from tests.support.rrd import cli_env, read_rrd, rerun_cli, rows_with

ROOT = REPO


def _wait_http(url: str, timeout: float) -> bytes:
    deadline, last = time.monotonic() + timeout, None
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:  # noqa: S310 - loopback
                return r.read()
        except OSError as exc:
            last = exc
            time.sleep(0.2)
    raise AssertionError(f"{url} did not answer in {timeout} s: {last}")


def test_run_writes_a_recording_with_its_options(tmp_path):
    rrd = tmp_path / "demo.rrd"
    proc = subprocess.run([sys.executable, "-m", "screwdrive.executive.cli", "run", "demo", "--quiet", "--json",
                           "--rrd", str(rrd)],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path, env=cli_env(tmp_path))
    assert proc.returncode == 0, proc.stderr
    ticks = json.loads(proc.stdout)["ticks"]
    rec = read_rrd(rrd)
    assert len([r for r in rows_with(rec, "tree/graph", "GraphNodes:colors")
                if r.get("GraphNodes:positions") is None]) == ticks
    proc = subprocess.run([sys.executable, "-m", "screwdrive.executive.cli", "run", "demo", "--quiet", "--no-trace"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path, env=cli_env(tmp_path))
    assert proc.returncode == 0 and not list(tmp_path.glob("runs/**/*.rrd"))
    proc = subprocess.run([sys.executable, "-m", "screwdrive.executive.cli", "run", "demo", "--quiet"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path, env=cli_env(tmp_path))
    assert proc.returncode == 0 and len(list(tmp_path.glob("runs/*/trace.rrd"))) == 1  # the run's output folder


def test_web_viewer_page_and_grpc_stream(tmp_path):
    exe = rerun_cli()
    if exe is None:
        pytest.skip("the rerun CLI binary is not installed (needed to pull the stream back)")
    sim = (ROOT / "trees" / "cells" / "sim.yaml").read_text()  # the twin in real time, so the run lasts
    wall = re.sub(r"(?m)^clock:.*$", "clock: wall", sim).replace("../parts/", f"{ROOT / 'trees' / 'parts'}/")
    (tmp_path / "wall.yaml").write_text(wall)
    web, grpc = _free_port(), _free_port()
    env = cli_env(tmp_path)
    run = subprocess.Popen([sys.executable, "-m", "screwdrive.executive.cli", "run", "demo",
                            "--cell", str(tmp_path / "wall.yaml"),
                            "--quiet", "--json", "--web", str(web), "--grpc-port", str(grpc),
                            "--rrd", str(tmp_path / "local.rrd"), "--set", "travel_s=4"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env)
    pulled = tmp_path / "pulled.rrd"
    try:
        page = _wait_http(f"http://127.0.0.1:{web}/", 20)
        assert b"<html" in page.lower() and b"re_viewer" in page
        pull = subprocess.run([exe, f"rerun+http://127.0.0.1:{grpc}/proxy", "--save", str(pulled)],
                              capture_output=True, text=True, timeout=60, env=env)
        out, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    assert run.returncode == 0, err
    assert "web viewer: http://127.0.0.1:" in err
    assert pull.returncode == 0, pull.stderr
    rec = read_rrd(pulled)
    assert rows_with(rec, "tree/graph", "GraphNodes:positions"), "the structure reaches a late viewer"
    colours = [r for r in rows_with(rec, "tree/graph", "GraphNodes:colors") if r.get("GraphNodes:positions") is None]
    ticks = json.loads(out)["ticks"]
    assert len(colours) > ticks // 2
    assert rows_with(rec, "tree/status/Demo cycle/Report", "StateChange:state")
