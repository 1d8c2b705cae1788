"""A restart never grants a fresh retry budget: the per-hole `retry` counts its failures in the
journal, so a cycle stopped between two tries of a failing hole and resumed spends only what is
left of the tree's `attempts` on it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.journal import Journal

# Hole 3 always NOK (trees/scenarios/nok_hole_fails.yaml); the tree allows it 3 attempts. On seed 0
# its second rundown ends at 51.85 s and the third starts at 53.65 s: 52.5 s stops the run between
# them, with two attempts spent and no verdict yet.
RUN = [sys.executable, "-m", "screwdrive.executive.cli", "run", "assembly_object_1",
       "--scenario", "scenarios/nok_hole_fails", "--no-trace", "--json", "--quiet"]
STOP_BETWEEN_TRIES_S = "52.5"
ATTEMPTS = 3  # trees/subtrees/screw_hole.yaml's default


def _run(journal: Path, out: Path, *extra: str) -> dict:
    proc = subprocess.run([*RUN, "--journal", str(journal), "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=300)
    assert proc.stdout, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def _hole_3(journal_path: Path) -> tuple[list[str], str | None]:
    """Hole 3's journaled attempt states and verdict in the journal's only cycle."""
    journal = Journal(journal_path, VirtualClock())
    try:
        (cycle,) = journal.cycles()
        states = [a.state for a in journal.attempts(cycle.id, "3")]
        return states, journal.hole_statuses(cycle.id).get("3")
    finally:
        journal.close()


def test_a_resumed_run_continues_the_retry_count_of_a_failing_hole(tmp_path):
    journal = tmp_path / "j.sqlite"

    first = _run(journal, tmp_path / "first", "--max-time", STOP_BETWEEN_TRIES_S)
    assert first["status"] == "time_limit"
    states, verdict = _hole_3(journal)
    assert (states, verdict) == (["nok", "nok"], None)  # stopped between tries: the budget is part spent

    resumed = _run(journal, tmp_path / "resumed", "--resume")

    assert resumed["status"] == "failure" and resumed["resumed"]
    states, verdict = _hole_3(journal)
    assert states == ["nok"] * ATTEMPTS  # 2 before the stop + 1 after, not 2 + a fresh 3
    assert verdict == "nok"
    holes = {h["id"]: h for h in resumed["holes"]}
    assert (holes["3"]["result"], holes["3"]["attempts"]) == ("nok", ATTEMPTS)
    assert all(h["result"] == "ok" and h["attempts"] == 1 for hid, h in holes.items() if hid != "3")
