"""The progress a person follows on stderr, on the twin: each sub-state of a running step, and each
safety stop and its clearance as lines of their own, in the order they happened."""

from __future__ import annotations

import re

from screwdrive.executive.cli.main import main

RUN = ["run", "assembly_object_1", "--no-trace", "--json"]
LINE = re.compile(r"^\[\s*(\d+\.\d\d) s\] (.*)$")


def _progress(capsys, tmp_path, scenario: str, max_time: str) -> list[tuple[float, str]]:
    code = main([*RUN, "--scenario", scenario, "--max-time", max_time, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code in (0, 1), err
    lines = [LINE.match(line) for line in err.splitlines()]
    return [(float(m[1]), m[2]) for m in lines if m]


def _index(lines: list[tuple[float, str]], start: str) -> int:
    return next(i for i, (_, text) in enumerate(lines) if text.startswith(start))


def test_an_arm_protective_stop_mid_tightening_shows_as_stop_waits_and_clearance(capsys, tmp_path):
    lines = _progress(capsys, tmp_path, "scenarios/arm_stop_tightening", "55")
    stop = _index(lines, "SAFETY STOP: arm protective stop at ")
    cleared = _index(lines, "SAFETY CLEARED: arm protective stop, cleared after ")
    waiting = _index(lines, "RUNNING  Wait for clearance [hole 3 (3 of 8)]")
    assert stop < waiting < cleared, lines[stop - 1:cleared + 2]
    # the hold's own sub-states between them: the 5 s the controller refuses, the ack, the unlock
    held = [text for _, text in lines[waiting + 1:cleared]]
    assert any("waiting for the operator's acknowledgement" in t for t in held), held
    assert any("protective stop unlocked" in t for t in held), held
    t_stop, t_clear = lines[stop][0], lines[cleared][0]
    said = float(re.search(r"cleared after (\d+\.\d\d) s", lines[cleared][1])[1])  # type: ignore[index]
    assert abs(said - (t_clear - t_stop)) < 0.051 and said >= 5.0  # no unlock before 5 s
    # the interrupted tightening had reached its second sub-state; the retried one shows both
    tighten = [text for _, text in lines[:stop] if "Tighten [hole 3 (3 of 8)]" in text]
    assert [t.split(" — ")[1] for t in tighten] == ["screwdriver: selecting", "screwdriver: tightening"], tighten
    assert tighten[1].startswith("         Tighten")  # a later sub-state: the status column left blank
    assert not any("%)" in text for _, text in lines)  # no share done frozen at its first tick


def test_a_base_scanner_stop_while_navigating_shows_as_stop_and_clearance(capsys, tmp_path):
    lines = _progress(capsys, tmp_path, "scenarios/base_stop_navigating", "8")
    stop = _index(lines, "SAFETY STOP: base scanner at 0.50 s")
    cleared = _index(lines, "SAFETY CLEARED: base scanner, cleared after 4.00 s")
    assert stop < _index(lines, "RUNNING  Wait for clearance") < cleared
    assert lines[cleared + 1][1].startswith("RUNNING  Navigate to the station"), lines[cleared:]  # and it goes on
