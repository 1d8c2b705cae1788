"""The pytest plugin: the `screwdrive` fixture, and the worked example under examples/ run as a user would."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from screwdrive.executive.testing.harness import Screwdrive
from tests.support.paths import EXAMPLES


def test_the_fixture_finds_files_beside_the_test_and_keeps_journal_and_recording(screwdrive, tmp_path):
    assert isinstance(screwdrive, Screwdrive)
    r = screwdrive.run("data/no_screw_retry.yaml", seed=2, max_time_s=1.0, record=True)
    assert r.status == "time_limit" and r.summary["variant"] == "no_screw_retry" and r.ticks >= 20
    assert Path(r.journal_path).is_file() and Path(r.journal_path).is_relative_to(tmp_path)
    assert r.recording is not None and r.recording.is_file() and r.recording.stat().st_size > 0
    assert screwdrive.results == [r]


def test_the_worked_example_passes_under_plain_pytest(tmp_path):
    """What a user gets from `pip install screwdrive` + `pytest`: the plugin loads from the entry point."""
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    env.pop("PYTEST_DISABLE_PLUGIN_AUTOLOAD", None)
    proc = subprocess.run([sys.executable, "-m", "pytest", str(EXAMPLES), "-p", "no:cacheprovider",
                           "--rootdir", str(EXAMPLES), "--basetemp", str(tmp_path / "t")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "4 passed" in proc.stdout
