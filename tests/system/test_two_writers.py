"""Two runs on one unfinished journal: the second is refused naming the first, and no hole is
tightened twice. Real processes (``python -m screwdrive.executive.studies.torture child``, which
is ``screwdrive run`` with a wall-time pace, so the first run is still working when the others
start)."""

from __future__ import annotations

import collections
import json
import socket
import sqlite3
import subprocess
import sys
import time

from screwdrive.devices.writer_lock import lock_path_of, read_holder
from screwdrive.executive.studies.torture import check

RUN = ["run", "assembly_object_1", "--no-trace", "--json", "--quiet", "--resume"]


def _child(journal, state, out, *pace, crash=None):
    cmd = [sys.executable, "-m", "screwdrive.executive.studies.torture", "child", *pace]
    cmd += ["--crash-after", crash] if crash else []
    return cmd + ["--", *RUN, "--journal", str(journal), "--sim-state", str(state), "--out", str(out)]


def test_a_second_run_on_the_same_journal_is_refused_and_nothing_is_screwed_twice(tmp_path):
    j, s, out = tmp_path / "j.sqlite", tmp_path / "s.json", tmp_path / "o"
    # a run killed after hole 4's result: the journal's cycle 1 is unfinished, holes 5-8 to do
    crashed = subprocess.run(_child(j, s, out, crash="finish_attempt:4"), capture_output=True, timeout=300)
    assert crashed.returncode == -9
    first = subprocess.Popen(_child(j, s, out, "--tick-sleep", "0.01"), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while (holder := read_holder(lock_path_of(j))) is None or holder.pid != first.pid:
            assert first.poll() is None and time.monotonic() < deadline, "the first run never took the journal"
            time.sleep(0.02)
        second = subprocess.run(_child(j, s, out), capture_output=True, text=True, timeout=300)
        # the same twin under another journal: its state file has one writer too
        third = subprocess.run(_child(tmp_path / "other.sqlite", s, out), capture_output=True, text=True,
                               timeout=300)
        assert first.poll() is None, "the first run was still working while the others tried"
        done_out, done_err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
            first.communicate()
    host = socket.gethostname()
    assert second.returncode == 2, second.stdout[-1000:] + second.stderr[-1000:]
    assert second.stdout == ""
    assert second.stderr.startswith(f"screwdrive: journal {j} is in use by pid {first.pid} on host {host} since ")
    assert len(second.stderr.strip().splitlines()) == 1
    assert third.returncode == 2, third.stdout[-1000:] + third.stderr[-1000:]
    assert third.stderr.startswith(f"screwdrive: sim state {s} is in use by pid {first.pid} on host {host} since ")

    assert first.returncode == 0, done_err[-2000:]
    report = json.loads(done_out.strip().splitlines()[-1])
    assert report["double_screws"] == 0 and [h["result"] for h in report["holes"]] == ["ok"] * 8
    db = sqlite3.connect(j)
    try:
        ok = collections.Counter(h for (h,) in db.execute("SELECT hole_id FROM attempts WHERE state='ok'"))
        cycles = db.execute("SELECT COUNT(*) FROM cycles").fetchone()[0]
    finally:
        db.close()
    assert ok == {str(h): 1 for h in range(1, 9)} and cycles == 1, "every hole tightened once, in the one cycle"
    bad, facts = check(j, s)
    assert not bad, bad
    assert all(f["ok_tightenings"] == 1 for f in facts.values())
