"""End to end: a cycle on trees/cells/emulated.yaml with the emulators started by the test.

Base and screwdriver run on the real adapters (MiR REST, Kolver serial over a pty); arm and arm
camera on the twin; the workstation over the station protocol. Needs the cycle's behaviours
(trees/assembly_object_1.yaml), which the lead finishes.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.emulators_proc import emulators
from tests.support.paths import REPO

ROOT = REPO
TREE = ROOT / "trees/assembly_object_1.yaml"
# `screwdrive run`, with the real device types registered (a no-op once cell.py registers them)
RUN = ("import sys; "
       "from screwdrive.executive.cli.main import main; sys.exit(main(sys.argv[1:]))")


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


@pytest.mark.skipif(not Path("trees/assembly_object_1.yaml").exists() and not TREE.exists(),
                    reason="the cycle's tree (trees/assembly_object_1.yaml) is not there yet")
def test_cycle_on_emulated_cell(tmp_path):
    if not (_port_free(8080) and _port_free(5700)):
        pytest.skip("ports 8080/5700 are in use (another `screwdrive emulate` running?)")
    with emulators("all", "--cell", "trees/cells/emulated.yaml", "--speedup", "10", cwd=ROOT):
        proc = subprocess.run([sys.executable, "-c", RUN, "run", "trees/assembly_object_1.yaml",
                               "--cell", "trees/cells/emulated.yaml", "--json", "--quiet", "--max-time", "120",
                               "--out", str(tmp_path / "run")],
                              cwd=ROOT, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["status"] == "success" and summary["clock"] == "wall"
    assert all(h["result"] == "ok" for h in summary["holes"])
