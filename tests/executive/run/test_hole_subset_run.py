"""On the twin: a tree that screws holes 1, 3 and 5 of Assembly Object 1 screws those and no
other, in that order, and each hole's own program, torque window and attempts reach the
screwdriver, the torque check, the retry and the journal."""

from __future__ import annotations

from pathlib import Path

from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.cli.main import main
from screwdrive.executive.journal import Journal
from screwdrive.executive.testing.harness import Screwdrive

EXAMPLE = Path(__file__).parents[3] / "examples" / "holes_1_3_5.yaml"


def _journal(path: Path) -> Journal:
    jr = Journal(path, VirtualClock(), readonly=True)
    jr.cycle_id = jr.last_cycle().id
    return jr


def test_the_shipped_example_screws_holes_1_3_5_in_order(tmp_path, capsys):
    assert main(["run", str(EXAMPLE), "--out", str(tmp_path / "run"), "--no-trace"]) == 0
    out = capsys.readouterr().out
    assert [line.split()[0] for line in out.splitlines()[1:4]] == ["1", "3", "5"]  # the report: those holes
    jr = _journal(tmp_path / "run" / "journal.sqlite")
    try:
        assert [a.hole_id for a in jr.attempts(jr.cycle_id)] == ["1", "3", "5"]
        assert jr.hole_statuses(jr.cycle_id) == {"1": "ok", "3": "ok", "5": "ok"}
        plan = jr.hole_plan()
        assert [(p["hole_id"], p["torque_min_nm"], p["torque_max_nm"]) for p in plan] == \
            [("1", 1.9, 2.5), ("3", 2.0, 2.4), ("5", 1.9, 2.5)]
    finally:
        jr.close()


def test_per_hole_program_window_and_attempts_reach_the_screwdriver_and_the_check(tmp_path):
    tree = tmp_path / "overrides.yaml"
    tree.write_text(EXAMPLE.read_text().replace(
        "3: {torque_window_nm: [2.0, 2.4], attempts: 2}",
        "1: {program: 2, attempts: 2}\n                  3: {torque_window_nm: [0.8, 1.1]}"))
    r = Screwdrive(tmp_path / "runs").run(tree, seed=0)
    assert r.status == "failure"
    assert r.probe.screwed_holes() <= {"1", "3", "5"}  # nothing outside the subset is touched
    jr = _journal(Path(r.journal_path))
    try:
        attempts = jr.attempts(jr.cycle_id)
        # program 2 (the M3 program) on an M4 hole: the controller stops short, twice (the hole's attempts)
        assert [(a.hole_id, a.program) for a in attempts if a.hole_id == "1"] == [("1", 2), ("1", 2)]
        hole3 = [a for a in attempts if a.hole_id == "3"]
        assert len(hole3) == 1 and hole3[0].code == "TORQUE_WINDOW" and hole3[0].program == 1  # seated: NOK for good
        assert [a.code for a in attempts if a.hole_id == "5"] == ["OK"]
    finally:
        jr.close()
    assert r.holes["3"]["torque_window_nm"] == [0.8, 1.1] and r.holes["1"]["program"] == 2
