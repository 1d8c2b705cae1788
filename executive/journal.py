"""The journal: every cycle and every hole attempt, in SQLite (stdlib ``sqlite3``, WAL).

It is the recorded state that makes a restart resume without screwing a hole twice, and what an
integrator hands to quality control. Rules:

- an attempt row is written (state ``started``) and committed *before* the screwdriver starts,
  so a crash mid-tightening leaves a trace that the next run re-checks;
- the result is committed before the ``screw`` behaviour reports SUCCESS or FAILURE;
- a hole's verdict (``ok``, ``nok``, ``operator``) is a row of its own, so "is this hole done?"
  is one indexed read.

Every write is its own transaction (``with self._db``), so a SIGKILL between any two statements
leaves a consistent file. A :class:`Journal` is the durable
:class:`~screwdrive.behaviours.framework.record.CycleRecord` the cycle's leaves record through.
"""

from __future__ import annotations

import csv
import io
import json
import sqlite3
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from screwdrive.spec.errors import UserError

if TYPE_CHECKING:
    from screwdrive.behaviours.framework.record import CycleRecord

SCHEMA_VERSION = 1
SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS cycles (
    id INTEGER PRIMARY KEY,
    variant TEXT NOT NULL,
    tree_file TEXT NOT NULL DEFAULT '',
    part TEXT NOT NULL DEFAULT '',
    cell TEXT NOT NULL DEFAULT '',
    seed INTEGER,
    started_at REAL NOT NULL,          -- on the run's clock
    started_wall TEXT NOT NULL,        -- ISO time of day, for people
    finished_at REAL,
    status TEXT NOT NULL DEFAULT 'running',   -- running, success, failure, interrupted, time_limit
    message TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS attempts (
    id INTEGER PRIMARY KEY,
    cycle_id INTEGER NOT NULL REFERENCES cycles(id),
    hole_id TEXT NOT NULL,
    attempt INTEGER NOT NULL,
    state TEXT NOT NULL,               -- started, ok, nok, unknown
    program INTEGER,
    torque_nm REAL,
    angle_deg REAL,
    code TEXT NOT NULL DEFAULT '',
    message TEXT NOT NULL DEFAULT '',
    target_pose TEXT,                  -- JSON 4x4, T_B_TCP, metres
    attained_pose TEXT,                -- JSON 4x4, T_B_TCP at contact
    misalignment_mm REAL,              -- only where the twin knows the truth
    result_seq_before INTEGER,         -- the controller's result counter before start (crash re-check)
    result_seq INTEGER,
    started_at REAL NOT NULL,
    finished_at REAL
);
CREATE INDEX IF NOT EXISTS attempts_hole ON attempts(cycle_id, hole_id);
CREATE TABLE IF NOT EXISTS holes (
    cycle_id INTEGER NOT NULL REFERENCES cycles(id),
    hole_id TEXT NOT NULL,
    status TEXT NOT NULL,              -- ok, nok, operator
    attempts INTEGER NOT NULL,
    message TEXT NOT NULL DEFAULT '',
    PRIMARY KEY (cycle_id, hole_id)
);
CREATE TABLE IF NOT EXISTS registrations (
    cycle_id INTEGER PRIMARY KEY REFERENCES cycles(id),
    targets TEXT NOT NULL,             -- JSON {hole id: 4x4 T_B_TCP}
    base_pose TEXT NOT NULL,           -- JSON 4x4 T_map_M when the part was imaged
    marker TEXT NOT NULL DEFAULT '',   -- the docking marker the base was on
    method TEXT NOT NULL DEFAULT '',
    recorded_at REAL NOT NULL
);
"""


class JournalError(UserError):
    """The journal file cannot be used (corrupt, another variant's, a newer schema): the user's
    input, like a bad tree file, so the CLI reports it as one."""


@dataclass(frozen=True)
class Attempt:
    id: int
    cycle_id: int
    hole_id: str
    attempt: int
    state: str
    program: int | None
    torque_nm: float | None
    angle_deg: float | None
    code: str
    message: str
    target_pose: list | None
    attained_pose: list | None
    misalignment_mm: float | None
    result_seq_before: int | None
    result_seq: int | None
    started_at: float
    finished_at: float | None


@dataclass(frozen=True)
class Cycle:
    id: int
    variant: str
    tree_file: str
    part: str
    cell: str
    seed: int | None
    started_at: float
    started_wall: str
    finished_at: float | None
    status: str
    message: str


def _pose_json(T: Any) -> str | None:
    return None if T is None else json.dumps(np.asarray(T, dtype=float).round(9).tolist())


def _inserted_id(cur: sqlite3.Cursor) -> int:
    """The id of the row the INSERT on ``cur`` just made (``lastrowid`` is None only before any INSERT)."""
    if cur.lastrowid is None:
        raise TypeError("the cursor made no row: lastrowid is None")  # what int(None) raised before
    return cur.lastrowid


class Journal:
    """One journal file; ``cycle_id`` is the cycle this run works on (set by begin/resume)."""

    def __init__(self, path: str | Path, clock: Any):
        self.path = str(path)
        self.clock = clock
        self.cycle_id: int | None = None
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(self.path)
            self._db.row_factory = sqlite3.Row
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")  # a committed attempt survives power loss
            self._db.execute("PRAGMA foreign_keys=ON")
            with self._db:
                self._db.executescript(SCHEMA)
                version = self._db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
                if version is None:
                    self._db.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
                elif int(version[0]) > SCHEMA_VERSION:
                    raise JournalError(f"{self.path}: journal schema {version[0]} is newer than this "
                                       f"screwdrive ({SCHEMA_VERSION}); upgrade screwdrive")
        except sqlite3.DatabaseError as exc:
            raise JournalError(f"{self.path}: not a usable journal ({exc})") from None

    # -- cycles -----------------------------------------------------------------------------
    def integrity_ok(self) -> bool:
        return self._db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"

    def begin_cycle(self, variant: str, tree_file: str = "", part: str = "", cell: str = "",
                    seed: int | None = None) -> int:
        with self._db:
            cur = self._db.execute(
                "INSERT INTO cycles (variant, tree_file, part, cell, seed, started_at, started_wall)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (variant, tree_file, part, cell, seed, self.clock.now(), time.strftime("%Y-%m-%dT%H:%M:%S")))
        self.cycle_id = _inserted_id(cur)
        return self.cycle_id

    def last_cycle(self) -> Cycle | None:
        row = self._db.execute("SELECT * FROM cycles ORDER BY id DESC LIMIT 1").fetchone()
        return Cycle(**dict(row)) if row is not None else None

    def resume_cycle(self, variant: str) -> int | None:
        """Take up the last cycle of ``variant`` that did not finish successfully (None: there is
        none, or it succeeded); JournalError if the journal's last cycle belongs to another variant."""
        row = self._db.execute("SELECT * FROM cycles ORDER BY id DESC LIMIT 1").fetchone()
        if row is None:
            return None
        if row["variant"] != variant:
            raise JournalError(f"{self.path}: the last cycle (#{row['id']}) is of variant {row['variant']!r}, "
                               f"not {variant!r}; refusing to resume another variant's cycle")
        if row["status"] == "success":
            return None
        self.cycle_id = int(row["id"])
        with self._db:
            self._db.execute("UPDATE cycles SET status='running', finished_at=NULL WHERE id=?", (self.cycle_id,))
        return self.cycle_id

    def finish_cycle(self, status: str, message: str = "") -> None:
        if self.cycle_id is None:
            return
        with self._db:
            self._db.execute("UPDATE cycles SET status=?, message=?, finished_at=? WHERE id=?",
                             (status, message, self.clock.now(), self.cycle_id))

    def cycles(self) -> list[Cycle]:
        return [Cycle(**dict(r)) for r in self._db.execute("SELECT * FROM cycles ORDER BY id")]

    # -- holes ------------------------------------------------------------------------------
    def _cycle(self) -> int:
        if self.cycle_id is None:
            raise JournalError("no cycle begun in this journal")
        return self.cycle_id

    def hole_status(self, hole_id: str) -> str | None:
        """'ok', 'nok', 'operator', or None while the hole is still to do."""
        row = self._db.execute("SELECT status FROM holes WHERE cycle_id=? AND hole_id=?",
                               (self._cycle(), hole_id)).fetchone()
        return row[0] if row else None

    def set_hole_status(self, hole_id: str, status: str, message: str = "") -> None:
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO holes VALUES (?, ?, ?, ?, ?)",
                             (self._cycle(), hole_id, status, self.attempt_count(hole_id), message))

    # -- registration ---------------------------------------------------------------------
    def save_registration(self, targets: dict[str, np.ndarray], base_pose: np.ndarray, marker: str,
                          method: str) -> None:
        """The cycle's hole targets, with where the base stood: a restarted cycle whose base has not
        moved reuses them instead of re-imaging a part whose holes now hold screws."""
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO registrations VALUES (?, ?, ?, ?, ?, ?)",
                             (self._cycle(), json.dumps({h: np.asarray(T, float).round(9).tolist()
                                                         for h, T in targets.items()}),
                              _pose_json(base_pose), marker or "", method, self.clock.now()))

    def registration(self) -> tuple[dict[str, np.ndarray], np.ndarray, str] | None:
        """(targets, base pose, marker) recorded for this cycle, or None."""
        row = self._db.execute("SELECT targets, base_pose, marker FROM registrations WHERE cycle_id=?",
                               (self._cycle(),)).fetchone()
        if row is None:
            return None
        targets = {h: np.asarray(T, float) for h, T in json.loads(row[0]).items()}
        return targets, np.asarray(json.loads(row[1]), float), row[2]

    def hole_statuses(self, cycle_id: int | None = None) -> dict[str, str]:
        cid = self._cycle() if cycle_id is None else cycle_id
        return {r[0]: r[1] for r in self._db.execute("SELECT hole_id, status FROM holes WHERE cycle_id=?", (cid,))}

    # -- attempts ---------------------------------------------------------------------------
    def attempt_count(self, hole_id: str) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM attempts WHERE cycle_id=? AND hole_id=?",
                                    (self._cycle(), hole_id)).fetchone()[0])

    def open_attempt(self, hole_id: str) -> Attempt | None:
        """The hole's attempt that started but has no recorded outcome (a crash or a halt mid-tightening)."""
        row = self._db.execute("SELECT * FROM attempts WHERE cycle_id=? AND hole_id=? AND state='started' "
                               "ORDER BY id DESC LIMIT 1", (self._cycle(), hole_id)).fetchone()
        return self._attempt(row) if row else None

    def start_attempt(self, hole_id: str, program: int, target_pose: np.ndarray, result_seq_before: int | None) -> int:
        with self._db:
            cur = self._db.execute(
                "INSERT INTO attempts (cycle_id, hole_id, attempt, state, program, target_pose, "
                "result_seq_before, started_at) VALUES (?, ?, ?, 'started', ?, ?, ?, ?)",
                (self._cycle(), hole_id, self.attempt_count(hole_id) + 1, program, _pose_json(target_pose),
                 result_seq_before, self.clock.now()))
        return _inserted_id(cur)

    def finish_attempt(self, attempt_id: int, state: str, *, torque_nm: float | None = None,
                       angle_deg: float | None = None, code: str = "", message: str = "",
                       attained_pose: np.ndarray | None = None, misalignment_mm: float | None = None,
                       result_seq: int | None = None, hole_status: str | None = None,
                       hole_message: str = "") -> None:
        """Record an attempt's outcome; with ``hole_status``, the hole's verdict in the *same*
        transaction: a crash between two commits would leave a seated screw without its verdict
        (screwed again on resume) or an unknown outcome without its operator flag."""
        with self._db:
            self._db.execute(
                "UPDATE attempts SET state=?, torque_nm=?, angle_deg=?, code=?, message=?, attained_pose=?, "
                "misalignment_mm=?, result_seq=?, finished_at=? WHERE id=?",
                (state, torque_nm, angle_deg, code, message, _pose_json(attained_pose), misalignment_mm,
                 result_seq, self.clock.now(), attempt_id))
            if hole_status is not None:
                hole = self._db.execute("SELECT hole_id FROM attempts WHERE id=?", (attempt_id,)).fetchone()[0]
                self._db.execute("INSERT OR REPLACE INTO holes VALUES (?, ?, ?, ?, ?)",
                                 (self._cycle(), hole, hole_status, self.attempt_count(hole), hole_message))

    def attempts(self, cycle_id: int | None = None, hole_id: str | None = None) -> list[Attempt]:
        q = "SELECT * FROM attempts"
        args: list[int | str] = []
        conds: list[str] = []
        if cycle_id is not None:
            conds.append("cycle_id=?")
            args.append(cycle_id)
        if hole_id is not None:
            conds.append("hole_id=?")
            args.append(hole_id)
        if conds:
            q += " WHERE " + " AND ".join(conds)
        return [self._attempt(r) for r in self._db.execute(q + " ORDER BY id", args)]

    @staticmethod
    def _attempt(row: sqlite3.Row) -> Attempt:
        d = dict(row)
        for k in ("target_pose", "attained_pose"):
            d[k] = json.loads(d[k]) if d[k] else None
        return Attempt(**d)

    # -- export -----------------------------------------------------------------------------
    def export(self, fmt: str) -> str:
        """All cycles and attempts as JSON (nested) or CSV (one row per attempt)."""
        cycles = self.cycles()
        if fmt == "json":
            return json.dumps([{**asdict(c), "holes": self.hole_statuses(c.id),
                                "attempts": [asdict(a) for a in self.attempts(c.id)]} for c in cycles], indent=2)
        buf = io.StringIO()
        fields = [f for f in Attempt.__dataclass_fields__ if f not in ("target_pose", "attained_pose")]
        w = csv.writer(buf)
        w.writerow(["variant", *fields])
        variants = {c.id: c.variant for c in cycles}
        for a in self.attempts():
            w.writerow([variants.get(a.cycle_id, ""), *[getattr(a, f) for f in fields]])
        return buf.getvalue()

    def close(self) -> None:
        self._db.close()


if TYPE_CHECKING:
    def _is_a_cycle_record(journal: Journal) -> CycleRecord:
        return journal  # a type checker refuses this if Journal stops satisfying the protocol
