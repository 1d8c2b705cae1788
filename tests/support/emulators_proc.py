"""Start `screwdrive emulate` in a subprocess for tests (stopped with SIGTERM)."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from pathlib import Path


@contextlib.contextmanager
def emulators(*args: str, cwd: Path, timeout_s: float = 20.0):
    cmd = [sys.executable, "-m", "screwdrive.executive.cli", "emulate", *args]
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError(f"emulators exited: {''.join(lines)}")
            lines.append(line)
            if line.strip() == "ready":
                break
        else:
            raise RuntimeError("emulators did not become ready")
        yield lines
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
