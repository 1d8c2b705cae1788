"""The journal says when (UTC wall time per cycle and attempt) and on which cell (the cell's
identity per cycle); a cycle recorded on one cell is not resumed on another without ``--force``;
a journal of schema 1 (neither) still opens, is listed and exported, and is migrated when written."""

from __future__ import annotations

import csv
import io
import json
import re
import sqlite3
from datetime import UTC, datetime
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from screwdrive.devices.cell import DeviceSpec
from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.cli.main import main
from screwdrive.executive.journal import SCHEMA_VERSION, CellIdentity, Journal, JournalError
from screwdrive.executive.run.cell_identity import devices_digest

UTC_ISO = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z$")
RUN = ["run", "assembly_object_1", "--no-trace", "--json", "--quiet"]

# What screwdrive wrote before schema 2: the cycles and attempts tables without the UTC times and
# the cell's identity (the other tables are unchanged).
SCHEMA_1 = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE cycles (id INTEGER PRIMARY KEY, variant TEXT NOT NULL, tree_file TEXT NOT NULL DEFAULT '',
    part TEXT NOT NULL DEFAULT '', cell TEXT NOT NULL DEFAULT '', seed INTEGER, started_at REAL NOT NULL,
    started_wall TEXT NOT NULL, finished_at REAL, status TEXT NOT NULL DEFAULT 'running',
    message TEXT NOT NULL DEFAULT '');
CREATE TABLE attempts (id INTEGER PRIMARY KEY, cycle_id INTEGER NOT NULL REFERENCES cycles(id),
    hole_id TEXT NOT NULL, attempt INTEGER NOT NULL, state TEXT NOT NULL, program INTEGER, torque_nm REAL,
    angle_deg REAL, code TEXT NOT NULL DEFAULT '', message TEXT NOT NULL DEFAULT '', target_pose TEXT,
    attained_pose TEXT, misalignment_mm REAL, result_seq_before INTEGER, result_seq INTEGER,
    started_at REAL NOT NULL, finished_at REAL);
CREATE TABLE holes (cycle_id INTEGER NOT NULL REFERENCES cycles(id), hole_id TEXT NOT NULL,
    status TEXT NOT NULL, attempts INTEGER NOT NULL, message TEXT NOT NULL DEFAULT '',
    PRIMARY KEY (cycle_id, hole_id));
CREATE TABLE registrations (cycle_id INTEGER PRIMARY KEY REFERENCES cycles(id), targets TEXT NOT NULL,
    base_pose TEXT NOT NULL, marker TEXT NOT NULL DEFAULT '', method TEXT NOT NULL DEFAULT '',
    recorded_at REAL NOT NULL);
CREATE TABLE counters (cycle_id INTEGER NOT NULL REFERENCES cycles(id), key TEXT NOT NULL,
    value INTEGER NOT NULL, PRIMARY KEY (cycle_id, key));
INSERT INTO meta VALUES ('schema_version', '1');
INSERT INTO cycles (variant, seed, started_at, started_wall, status)
    VALUES ('assembly_object_1', 0, 0.0, '2026-12-01T08:00:00', 'interrupted');
INSERT INTO attempts (cycle_id, hole_id, attempt, state, program, torque_nm, code, result_seq_before, result_seq,
    started_at, finished_at) VALUES (1, '1', 1, 'ok', 1, 2.2, 'OK', 0, 1, 40.0, 41.5);
INSERT INTO holes VALUES (1, '1', 'ok', 1, '');
PRAGMA application_id = 1396920900;
PRAGMA user_version = 1;
"""


def _schema_1_journal(path: Path) -> Path:
    db = sqlite3.connect(path)
    db.executescript(SCHEMA_1)
    db.close()
    return path


def _columns(path: Path, table: str) -> set[str]:
    db = sqlite3.connect(path)
    try:
        return {str(r[1]) for r in db.execute(f"PRAGMA table_info({table})")}
    finally:
        db.close()


# -- when --------------------------------------------------------------------------------------
def test_cycles_and_attempts_carry_utc_wall_times_beside_the_clock_times(tmp_path):
    before = datetime.now(UTC)
    jr = Journal(tmp_path / "j.sqlite", VirtualClock())
    jr.begin_cycle("assembly_object_1")
    a = jr.start_attempt("1", 1, np.eye(4), 0)
    jr.finish_attempt(a, "ok", torque_nm=2.2, result_seq=1, hole_status="ok")
    jr.finish_cycle("success")
    (cycle,), (attempt,) = jr.cycles(), jr.attempts()
    jr.close()
    after = datetime.now(UTC)
    stamps = [cycle.started_utc, cycle.finished_utc, attempt.started_utc, attempt.finished_utc]
    assert all(isinstance(s, str) and UTC_ISO.match(s) for s in stamps), stamps
    parsed = [datetime.fromisoformat(s.replace("Z", "+00:00")) for s in stamps]  # type: ignore[union-attr]
    assert all(before.replace(microsecond=0) <= t <= after for t in parsed), (before, stamps, after)
    assert attempt.started_at == 0.0  # the run's clock stays beside it


# -- old journals --------------------------------------------------------------------------------
def test_a_schema_1_journal_is_listed_and_exported_with_the_new_fields_empty(tmp_path, capsys):
    j = _schema_1_journal(tmp_path / "old.sqlite")
    before = j.read_bytes()
    assert main(["journal", str(j)]) == 0
    listed = capsys.readouterr().out
    assert listed.startswith("#1    2026-12-01T08:00:00  assembly_object_1") and "1 attempts" in listed
    assert "cell " not in listed  # no identity was recorded, and none is made up
    assert main(["journal", str(j), "--export", "json"]) == 0
    (cycle,) = json.loads(capsys.readouterr().out)
    assert (cycle["started_utc"], cycle["cell_name"], cycle["attempts"][0]["started_utc"]) == ("", "", "")
    assert main(["journal", str(j), "--export", "csv"]) == 0
    (row,) = csv.DictReader(io.StringIO(capsys.readouterr().out))
    assert (row["hole_id"], row["torque_nm"], row["started_utc"], row["cell_name"]) == ("1", "2.2", "", "")
    assert j.read_bytes() == before  # a reader migrates nothing


def test_a_schema_1_journal_is_migrated_when_written_and_its_cycle_resumes(tmp_path):
    j = _schema_1_journal(tmp_path / "old.sqlite")
    jr = Journal(j, VirtualClock())
    # nothing recorded which cell this was: the resume is not refused on a guess
    assert jr.resume_cycle("assembly_object_1", CellIdentity("sim.yaml", "0" * 16, "seed 0, no scenario")) == 1
    assert jr.hole_status("1") == "ok" and jr.attempt_count("1") == 1
    jr.start_attempt("2", 1, np.eye(4), 1)
    jr.close()
    assert {"started_utc", "finished_utc", "cell_name", "cell_devices", "cell_twin"} <= _columns(j, "cycles")
    assert {"started_utc", "finished_utc"} <= _columns(j, "attempts")
    db = sqlite3.connect(j)
    try:
        assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION == 2
        old, new = db.execute("SELECT started_utc FROM attempts ORDER BY id").fetchall()
    finally:
        db.close()
    assert old[0] == "" and UTC_ISO.match(new[0])


# -- which cell ----------------------------------------------------------------------------------
def _spec(type_: str, **options):
    from dataclasses import make_dataclass

    config = make_dataclass("Config", list(options))(**options)
    return DeviceSpec(type_, dict(options), config)


def test_the_device_digest_follows_the_resolved_configuration_but_not_its_secrets():
    def digest(**base):
        return devices_digest(SimpleNamespace(devices={"base": _spec("mir_rest", **base), "arm": DeviceSpec("sim")}))

    lab = digest(host="192.168.12.20", port=80, password="hunter2", token="t")
    assert digest(host="192.168.12.20", port=80, password="other", token="u") == lab  # secrets are not identity
    assert digest(host="192.168.12.21", port=80, password="hunter2", token="t") != lab  # another robot
    assert digest(host="192.168.12.20", port=8080, password="hunter2", token="t") != lab
    other_type = devices_digest(SimpleNamespace(devices={"base": _spec("sim", host="192.168.12.20", port=80),
                                                         "arm": DeviceSpec("sim")}))
    assert other_type != digest(host="192.168.12.20", port=80)
    assert re.fullmatch(r"[0-9a-f]{16}", lab)


def test_resuming_another_cells_cycle_is_refused_with_both_cells_named_unless_forced(tmp_path):
    here = CellIdentity("lab.yaml", "a" * 16)
    jr = Journal(tmp_path / "j.sqlite", VirtualClock())
    jr.begin_cycle("assembly_object_1", identity=here)
    jr.close()
    jr = Journal(tmp_path / "j.sqlite", VirtualClock())
    try:
        with pytest.raises(JournalError) as info:
            jr.resume_cycle("assembly_object_1", CellIdentity("lab.yaml", "b" * 16))
        words = str(info.value)
        assert f"recorded on cell lab.yaml (devices {'a' * 16})" in words
        assert f"this run is on cell lab.yaml (devices {'b' * 16})" in words
        assert "the device configuration differs" in words and "--force" in words
        assert jr.cycle_id is None  # nothing taken up
        assert jr.resume_cycle("assembly_object_1", here) == 1  # the same cell
        assert jr.resume_cycle("assembly_object_1", CellIdentity("lab.yaml", "b" * 16), force=True) == 1
    finally:
        jr.close()


def test_run_resume_on_another_twin_world_exits_2_naming_both_and_force_takes_it_up(tmp_path, capsys):
    j = tmp_path / "j.sqlite"
    assert main([*RUN, "--journal", str(j), "--out", str(tmp_path / "o"), "--max-time", "5"]) == 1
    capsys.readouterr()
    refused = main([*RUN, "--journal", str(j), "--out", str(tmp_path / "o"), "--resume", "--seed", "4",
                    "--max-time", "1"])
    err = capsys.readouterr().err
    assert refused == 2, err
    assert "cycle #1 was recorded on cell sim.yaml (devices " in err and "twin seed 0, no scenario)" in err
    assert "this run is on cell sim.yaml" in err and "twin seed 4, no scenario)" in err
    assert "the twin's world differs" in err and "Traceback" not in err
    forced = main([*RUN, "--journal", str(j), "--out", str(tmp_path / "o"), "--resume", "--seed", "4", "--force",
                   "--max-time", "1"])
    out = json.loads(capsys.readouterr().out)
    assert forced == 1 and out["resumed"] and out["cycle_id"] == 1  # taken up (and stopped by --max-time)
    jr = Journal(j, VirtualClock(), readonly=True)
    try:
        (cycle,) = jr.cycles()
    finally:
        jr.close()
    assert cycle.identity.twin == "seed 0, no scenario"  # the cycle still says where it was recorded
    assert main(["journal", str(j)]) == 0
    assert "cell sim.yaml (devices " in capsys.readouterr().out
