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

Who may write, and what is written to:

- **One writer.** A writing journal holds a single-writer lock (``PATH.lock``,
  ``devices/writer_lock.py``) from open to :meth:`Journal.close`; a second run on the same
  journal is refused naming the holder, since it would take up the same cycle and screw its holes
  twice. The kernel frees the lock when the holder dies, so a crashed run never blocks its resume.
- **Only a sound journal.** SQLite's ``quick_check`` runs before the first write: a damaged file is
  refused rather than extended (a cycle written into a malformed file may be lost with it). It can
  still be read: :meth:`Journal.recovered` copies out every row SQLite can read.
- **Only a journal.** A journal is marked (``PRAGMA application_id``, ``user_version``); an
  unmarked file is used only when it is empty or has the journal's own tables, so another
  program's database never gets journal tables added to it.
- **Readers write nothing.** ``Journal(path, clock, readonly=True)`` opens through SQLite's
  read-only URI, takes no lock and works on a read-only file or folder (listing, export).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import sqlite3
import time
from dataclasses import asdict, dataclass, fields
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from screwdrive.devices.writer_lock import WriterLock
from screwdrive.spec.errors import UserError

if TYPE_CHECKING:
    from screwdrive.behaviours.framework.record import CycleRecord

#: 2: wall timestamps in UTC per cycle and attempt, the cell's identity per cycle (older journals are
#: migrated when written, read with the defaults when only read: :data:`ADDED_COLUMNS`)
SCHEMA_VERSION = 2
#: ``PRAGMA application_id`` of a journal ("SCRD"): what tells a journal from another SQLite file
APPLICATION_ID = 0x53435244
#: the tables that identify a journal written before the mark existed (with meta's schema_version)
JOURNAL_TABLES = frozenset({"meta", "cycles", "attempts", "holes"})
#: row-by-row reading of a damaged table stops here (journal rowids count up from 1)
_MAX_PROBED_ROWS = 1_000_000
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
    message TEXT NOT NULL DEFAULT '',
    started_utc TEXT NOT NULL DEFAULT '',     -- ISO 8601 UTC wall time ('' in a journal older than schema 2)
    finished_utc TEXT,
    cell_name TEXT NOT NULL DEFAULT '',       -- the cell's identity (CellIdentity; '' = not recorded)
    cell_devices TEXT NOT NULL DEFAULT '',
    cell_twin TEXT NOT NULL DEFAULT ''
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
    finished_at REAL,
    started_utc TEXT NOT NULL DEFAULT '',     -- ISO 8601 UTC wall time ('' in a journal older than schema 2)
    finished_utc TEXT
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
CREATE TABLE IF NOT EXISTS counters (  -- what a tree counts (a retry's failures), so a restart continues it
    cycle_id INTEGER NOT NULL REFERENCES cycles(id),
    key TEXT NOT NULL,                 -- the counting node's path in the tree [and the hole it works on]
    value INTEGER NOT NULL,
    PRIMARY KEY (cycle_id, key)
);
CREATE TABLE IF NOT EXISTS hole_plan (  -- the holes a cycle screws, in order, and how (for_each_hole)
    cycle_id INTEGER NOT NULL REFERENCES cycles(id),
    position INTEGER NOT NULL,         -- 1 = screwed first
    hole_id TEXT NOT NULL,
    program INTEGER,                   -- the controller program the hole is screwed with
    torque_min_nm REAL,                -- the accepted final-torque window (NULL: open end)
    torque_max_nm REAL,
    attempts INTEGER,                  -- tightenings allowed before the hole is NOK
    PRIMARY KEY (cycle_id, hole_id)
);
CREATE TABLE IF NOT EXISTS node_status (  -- each node's last status when the run ended (`show --journal`)
    cycle_id INTEGER NOT NULL REFERENCES cycles(id),
    path TEXT NOT NULL,                -- the node's name and its parents', from the root, '/'-joined
    status TEXT NOT NULL,              -- SUCCESS, FAILURE, RUNNING, INVALID (never ticked or preempted)
    message TEXT NOT NULL DEFAULT '',  -- its last feedback message
    PRIMARY KEY (cycle_id, path)
);
CREATE TABLE IF NOT EXISTS operator_actions (  -- what an operator did to the run (the panel), who and when
    id INTEGER PRIMARY KEY,
    cycle_id INTEGER NOT NULL REFERENCES cycles(id),
    action TEXT NOT NULL,              -- pause, resume, abort, acknowledge, retry, skip
    hole_id TEXT NOT NULL DEFAULT '',  -- retry, skip: the hole decided on
    who TEXT NOT NULL,                 -- the name the operator gave
    origin TEXT NOT NULL DEFAULT '',   -- where from (the panel client's address)
    at_utc TEXT NOT NULL,              -- ISO 8601 UTC wall time
    at REAL NOT NULL,                  -- on the run's clock
    tick INTEGER,                      -- the tree's tick count when it took effect
    outcome TEXT NOT NULL DEFAULT ''   -- what it did, or why it was refused
);
"""
#: table -> columns (with their declarations) added since schema 1: an older journal gets them with
#: ALTER TABLE when it is opened to write, and its reader sees their defaults
ADDED_COLUMNS: dict[str, tuple[tuple[str, str], ...]] = {
    "cycles": (("started_utc", "TEXT NOT NULL DEFAULT ''"), ("finished_utc", "TEXT"),
               ("cell_name", "TEXT NOT NULL DEFAULT ''"), ("cell_devices", "TEXT NOT NULL DEFAULT ''"),
               ("cell_twin", "TEXT NOT NULL DEFAULT ''")),
    "attempts": (("started_utc", "TEXT NOT NULL DEFAULT ''"), ("finished_utc", "TEXT")),
}


def utc_now() -> str:
    """The wall time now, ISO 8601 in UTC to the millisecond (``2026-12-17T17:20:01.250Z``): the
    clock-relative times say how long, this says when, on any machine's clock."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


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
    started_utc: str = ""  # '' in a journal older than schema 2
    finished_utc: str | None = None


@dataclass(frozen=True)
class CellIdentity:
    """Which cell recorded a cycle, so a journal is never taken up on another one by mistake.

    ``name``: the cell file's name (``sim.yaml``); ``devices``: a digest of its resolved device
    configuration (each role's type and checked options, defaults filled in, secrets left out), so
    an edited address or a swapped adapter is another cell even under the same file name; ``twin``:
    on a cell whose devices are all simulated, the world they simulate (``seed 3, scenario
    nominal``), '' on a real cell. All three empty: not recorded (a journal older than schema 2)."""

    name: str = ""
    devices: str = ""
    twin: str = ""

    @property
    def known(self) -> bool:
        return bool(self.name or self.devices)

    def differences(self, other: CellIdentity) -> list[str]:
        """What tells ``other`` from this one, in words (empty: the same cell)."""
        out: list[str] = []
        if self.name != other.name:
            out.append("the cell file")
        if self.devices != other.devices:
            out.append("the device configuration")
        if self.twin != other.twin:
            out.append("the twin's world")
        return out

    def __str__(self) -> str:
        if not self.known:
            return "an unrecorded cell"
        return f"{self.name} (devices {self.devices}" + (f"; twin {self.twin})" if self.twin else ")")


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
    started_utc: str = ""  # '' in a journal older than schema 2
    finished_utc: str | None = None
    cell_name: str = ""
    cell_devices: str = ""
    cell_twin: str = ""

    @property
    def identity(self) -> CellIdentity:
        return CellIdentity(self.cell_name, self.cell_devices, self.cell_twin)


def _pose_json(T: Any) -> str | None:
    return None if T is None else json.dumps(np.asarray(T, dtype=float).round(9).tolist())


def _inserted_id(cur: sqlite3.Cursor) -> int:
    """The id of the row the INSERT on ``cur`` just made (``lastrowid`` is None only before any INSERT)."""
    if cur.lastrowid is None:
        raise TypeError("the cursor made no row: lastrowid is None")  # what int(None) raised before
    return cur.lastrowid


class Journal:
    """One journal file; ``cycle_id`` is the cycle this run works on (set by begin/resume)."""

    def __init__(self, path: str | Path, clock: Any, *, readonly: bool = False):
        """Open the journal at ``path`` (created when missing) to write it, holding its single-writer
        lock until :meth:`close`; ``readonly``: open an existing journal only to read it (no lock,
        nothing written, so a read-only file or folder will do, and a run may be writing meanwhile).

        Refused with :class:`JournalError`: a file that is not a journal (another program's SQLite
        file), a newer schema, and for writing a damaged file (read it with ``readonly`` and
        :meth:`recovered`); with :class:`~screwdrive.devices.writer_lock.FileInUseError` (a
        ``UserError`` too): a journal another process is writing."""
        self.path = str(path)
        self.clock = clock
        self.cycle_id: int | None = None
        self.readonly = readonly
        self.read_notes: list[str] = []  # what a read-only open could not see (a WAL it cannot reach)
        self._lock: WriterLock | None = None
        db: sqlite3.Connection | None = None
        if not readonly and self.path != ":memory:":
            try:
                Path(self.path).parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise JournalError(f"journal {self.path}: cannot create its folder ({exc.strerror or exc}); "
                                   "name a folder this user can write to with --out or --journal") from None
            self._lock = WriterLock.acquire(self.path, "journal")  # before SQLite touches the file
        try:
            db = self._connect_readonly() if readonly else sqlite3.connect(self.path)
            db.row_factory = sqlite3.Row
            self._db = db
            if readonly:
                if _identify(db, self.path) == "empty":
                    raise JournalError(f"{self.path}: an empty SQLite file, not a screwdrive journal")
                self._complete_readonly_schema()
            else:
                self._prepare_for_writing()
        except BaseException as exc:
            if db is not None:
                with contextlib.suppress(sqlite3.Error):
                    db.close()
            self._release_lock()
            if isinstance(exc, sqlite3.DatabaseError):
                raise JournalError(f"{self.path}: not a usable journal ({exc})") from None
            raise

    def _prepare_for_writing(self) -> None:
        """Check the file before the first write (sound, a journal, not newer), then set it up."""
        db = self._db
        # both checks only read, so a refused file is left exactly as it was
        damage = self.damage()
        if damage:
            more = f" (and {len(damage) - 1} more)" if len(damage) > 1 else ""
            raise JournalError(f"{self.path}: not a usable journal: it is damaged (SQLite quick_check: "
                               f"{damage[0]}{more}); refusing to write to it. Export what can still be read "
                               f"with `screwdrive journal {self.path} --export json` and run with a new --journal")
        _identify(db, self.path)
        newer = int(db.execute("PRAGMA user_version").fetchone()[0])
        if newer > SCHEMA_VERSION:
            raise JournalError(f"{self.path}: journal schema {newer} is newer than this screwdrive "
                               f"({SCHEMA_VERSION}); upgrade screwdrive")
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")  # a committed attempt survives power loss
        db.execute("PRAGMA foreign_keys=ON")
        with db:
            db.executescript(SCHEMA)
            version = db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
            if version is not None and int(version[0]) > SCHEMA_VERSION:
                raise JournalError(f"{self.path}: journal schema {version[0]} is newer than this "
                                   f"screwdrive ({SCHEMA_VERSION}); upgrade screwdrive")
            _add_missing_columns(db)  # an older journal: its rows keep the new columns' defaults
            db.execute("INSERT OR REPLACE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            # the mark: from now on this file is known to be a journal without guessing from its tables
            db.execute(f"PRAGMA application_id={APPLICATION_ID}")
            db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    def _connect_readonly(self) -> sqlite3.Connection:
        """SQLite's read-only URI. In a read-only folder SQLite cannot make a WAL journal's index
        file (``-shm``); the database file alone is then read as immutable, and a WAL left with
        writes in it is named in :attr:`read_notes` (those writes cannot be seen)."""
        uri = Path(self.path).absolute().as_uri()  # percent-encodes '?', '#', '%' in the name
        if not Path(self.path).is_file():
            raise JournalError(f"{self.path}: no such journal")
        db = sqlite3.connect(f"{uri}?mode=ro", uri=True)
        try:
            db.execute("SELECT count(*) FROM sqlite_master").fetchone()
            return db
        except sqlite3.OperationalError:  # "attempt to write a readonly database", "unable to open"
            db.close()
        wal = Path(f"{self.path}-wal")
        if wal.is_file() and wal.stat().st_size > 0:
            self.read_notes.append(f"{wal}: the journal's latest writes, which cannot be read in a read-only "
                                   "folder (copy the journal with its -wal file somewhere writable to see them)")
        return sqlite3.connect(f"{uri}?mode=ro&immutable=1", uri=True)

    def _complete_readonly_schema(self) -> None:
        """A journal of an older screwdrive may lack a table the reading code queries: read it
        through a copy in memory that has the current tables too (the file stays untouched)."""
        have = _tables(self._db)
        if _schema_tables() <= have and not _missing_columns(self._db):
            return
        copy = sqlite3.connect(":memory:")
        self._db.backup(copy)
        self._db.close()
        copy.row_factory = sqlite3.Row
        copy.executescript(SCHEMA)
        _add_missing_columns(copy)
        self._db = copy

    # -- integrity --------------------------------------------------------------------------
    def damage(self) -> list[str]:
        """SQLite's ``quick_check`` findings, at most 20, one line each (empty: the file is sound).
        A page too damaged to be checked is a finding too; a file that is no database at all raises
        ``sqlite3.DatabaseError``."""
        try:
            found = [str(r[0]) for r in self._db.execute("PRAGMA quick_check(20)")]
        except sqlite3.DatabaseError as exc:
            if getattr(exc, "sqlite_errorcode", 0) & 0xFF != sqlite3.SQLITE_CORRUPT:
                raise
            return [str(exc)]
        if found == ["ok"]:
            return []
        # a finding may come as several lines under a "*** in database main ***" heading
        return [line.strip() for text in found for line in text.splitlines()
                if line.strip() and not line.startswith("*** in database")]

    def integrity_ok(self) -> bool:
        return self._db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"

    # -- cycles -----------------------------------------------------------------------------
    def begin_cycle(self, variant: str, tree_file: str = "", part: str = "", cell: str = "",
                    seed: int | None = None, identity: CellIdentity | None = None) -> int:
        """A new cycle; ``identity``: the cell it runs on (what a resume is checked against)."""
        who = identity or CellIdentity()
        with self._db:
            cur = self._db.execute(
                "INSERT INTO cycles (variant, tree_file, part, cell, seed, started_at, started_wall, started_utc,"
                " cell_name, cell_devices, cell_twin) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (variant, tree_file, part, cell, seed, self.clock.now(), time.strftime("%Y-%m-%dT%H:%M:%S"),
                 utc_now(), who.name, who.devices, who.twin))
        self.cycle_id = _inserted_id(cur)
        return self.cycle_id

    def last_cycle(self) -> Cycle | None:
        row = self._db.execute("SELECT * FROM cycles ORDER BY id DESC LIMIT 1").fetchone()
        return Cycle(**dict(row)) if row is not None else None

    def resume_cycle(self, variant: str, identity: CellIdentity | None = None, *, force: bool = False) -> int | None:
        """Take up the last cycle of ``variant`` that did not finish successfully (None: there is
        none, or it succeeded); JournalError if the journal's last cycle belongs to another variant,
        or, given the running cell's ``identity``, was recorded on another cell (its holes, targets
        and the controller's result counter are that cell's), unless ``force``. A cycle recorded
        without an identity (schema 1) is taken up: nothing says it was another cell."""
        row = self._db.execute("SELECT * FROM cycles ORDER BY id DESC LIMIT 1").fetchone()
        if row is None:
            return None
        if row["variant"] != variant:
            raise JournalError(f"{self.path}: the last cycle (#{row['id']}) is of variant {row['variant']!r}, "
                               f"not {variant!r}; refusing to resume another variant's cycle")
        if row["status"] == "success":
            return None
        recorded = Cycle(**dict(row)).identity
        differs = recorded.differences(identity) if identity is not None and recorded.known else []
        if differs and not force:
            raise JournalError(f"{self.path}: cycle #{row['id']} was recorded on cell {recorded}, but this run is on "
                               f"cell {identity} ({_listed(differs)} {'differs' if len(differs) == 1 else 'differ'}); "
                               "refusing to resume another "
                               "cell's cycle (its holes, targets and screwdriver results are that cell's): run on "
                               "the cell that recorded it, start a new journal, or pass --force to resume it here")
        self.cycle_id = int(row["id"])
        with self._db:
            self._db.execute("UPDATE cycles SET status='running', finished_at=NULL, finished_utc=NULL WHERE id=?",
                             (self.cycle_id,))
        return self.cycle_id

    def finish_cycle(self, status: str, message: str = "") -> None:
        if self.cycle_id is None:
            return
        with self._db:
            self._db.execute("UPDATE cycles SET status=?, message=?, finished_at=?, finished_utc=? WHERE id=?",
                             (status, message, self.clock.now(), utc_now(), self.cycle_id))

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
                "result_seq_before, started_at, started_utc) VALUES (?, ?, ?, 'started', ?, ?, ?, ?, ?)",
                (self._cycle(), hole_id, self.attempt_count(hole_id) + 1, program, _pose_json(target_pose),
                 result_seq_before, self.clock.now(), utc_now()))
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
                "misalignment_mm=?, result_seq=?, finished_at=?, finished_utc=? WHERE id=?",
                (state, torque_nm, angle_deg, code, message, _pose_json(attained_pose), misalignment_mm,
                 result_seq, self.clock.now(), utc_now(), attempt_id))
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

    # -- counters -----------------------------------------------------------------------------
    def counter(self, key: str) -> int:
        """The cycle's counter ``key`` (0 when never counted)."""
        row = self._db.execute("SELECT value FROM counters WHERE cycle_id=? AND key=?",
                               (self._cycle(), key)).fetchone()
        return int(row[0]) if row else 0

    def increment_counter(self, key: str) -> int:
        """Add one to the cycle's counter ``key`` in one transaction (a crash keeps either the old
        or the new count); its new value."""
        cycle = self._cycle()
        with self._db:
            self._db.execute("INSERT INTO counters VALUES (?, ?, 1) "
                             "ON CONFLICT (cycle_id, key) DO UPDATE SET value = value + 1", (cycle, key))
            value = self._db.execute("SELECT value FROM counters WHERE cycle_id=? AND key=?",
                                     (cycle, key)).fetchone()[0]
        return int(value)

    def reset_counter(self, key: str) -> None:
        with self._db:
            self._db.execute("DELETE FROM counters WHERE cycle_id=? AND key=?", (self._cycle(), key))

    def counters(self, cycle_id: int | None = None) -> dict[str, int]:
        """Every counter of a cycle (this one by default) that is not 0."""
        cid = self._cycle() if cycle_id is None else cycle_id
        return {r[0]: int(r[1]) for r in self._db.execute("SELECT key, value FROM counters WHERE cycle_id=?",
                                                           (cid,))}

    # -- operator actions -------------------------------------------------------------------
    def record_operator_action(self, action: str, who: str, *, origin: str = "", hole_id: str = "",
                               tick: int | None = None, outcome: str = "", retry_hole: bool = False,
                               hole_status: str | None = None, hole_message: str = "") -> int:
        """Journal an operator's action with who and when; the decision on a hole flagged ``operator``
        goes in the same transaction, so it cannot be recorded without its effect: ``retry_hole``
        removes the hole's verdict and its retry counts (the hole is to do again, with a fresh
        budget), ``hole_status`` replaces the verdict."""
        cid = self._cycle()
        with self._db:
            if retry_hole:
                self._db.execute("DELETE FROM holes WHERE cycle_id=? AND hole_id=?", (cid, hole_id))
                suffix = f"[hole {hole_id}]"  # the retry node's per-hole counter keys end so
                self._db.execute("DELETE FROM counters WHERE cycle_id=? AND substr(key, -length(?)) = ?",
                                 (cid, suffix, suffix))
            if hole_status is not None:
                self._db.execute("INSERT OR REPLACE INTO holes (cycle_id, hole_id, status, attempts, message)"
                                 " VALUES (?, ?, ?, ?, ?)",
                                 (cid, hole_id, hole_status, self.attempt_count(hole_id), hole_message))
            cur = self._db.execute(
                "INSERT INTO operator_actions (cycle_id, action, hole_id, who, origin, at_utc, at, tick, outcome)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (cid, action, hole_id, who, origin, utc_now(), self.clock.now(), tick, outcome))
        return _inserted_id(cur)

    def operator_actions(self, cycle_id: int | None = None) -> list[dict[str, Any]]:
        """A cycle's operator actions (this one by default), oldest first."""
        cid = self._cycle() if cycle_id is None else cycle_id
        return [dict(r) for r in self._db.execute("SELECT * FROM operator_actions WHERE cycle_id=? ORDER BY id",
                                                  (cid,))]

    # -- the hole plan and the nodes' last statuses ---------------------------------------------
    def save_hole_plan(self, rows: list[tuple[str, int | None, float | None, float | None, int | None]]) -> None:
        """The cycle's holes in order, each (hole id, program, torque min, torque max, attempts)."""
        cycle = self._cycle()
        with self._db:
            self._db.execute("DELETE FROM hole_plan WHERE cycle_id=?", (cycle,))
            self._db.executemany("INSERT INTO hole_plan VALUES (?, ?, ?, ?, ?, ?, ?)",
                                 [(cycle, i + 1, *row) for i, row in enumerate(rows)])

    def hole_plan(self, cycle_id: int | None = None) -> list[dict[str, Any]]:
        """The cycle's planned holes in order (empty for a journal written before plans were kept)."""
        cid = self._cycle() if cycle_id is None else cycle_id
        return [dict(r) for r in self._db.execute("SELECT hole_id, program, torque_min_nm, torque_max_nm, attempts "
                                                   "FROM hole_plan WHERE cycle_id=? ORDER BY position", (cid,))]

    def save_node_statuses(self, rows: list[tuple[str, str, str]]) -> None:
        """Each node's (path, status, message) as the run left it, replacing an earlier run's of this cycle."""
        cycle = self._cycle()
        with self._db:
            self._db.execute("DELETE FROM node_status WHERE cycle_id=?", (cycle,))
            self._db.executemany("INSERT OR REPLACE INTO node_status VALUES (?, ?, ?, ?)",
                                 [(cycle, *row) for row in rows])

    def node_statuses(self, cycle_id: int | None = None) -> dict[str, tuple[str, str]]:
        """node path -> (status, message) of a cycle (this one by default)."""
        cid = self._cycle() if cycle_id is None else cycle_id
        return {r[0]: (str(r[1]), str(r[2])) for r in self._db.execute(
            "SELECT path, status, message FROM node_status WHERE cycle_id=?", (cid,))}

    # -- export -----------------------------------------------------------------------------
    def export(self, fmt: str) -> str:
        """All cycles and attempts as JSON (nested) or CSV (one row per attempt, its cycle's
        variant first and its cell's identity last, so older readers' columns stay where they were)."""
        cycles = self.cycles()
        if fmt == "json":
            return json.dumps([{**asdict(c), "holes": self.hole_statuses(c.id),
                                "attempts": [asdict(a) for a in self.attempts(c.id)]} for c in cycles], indent=2)
        buf = io.StringIO()
        names = [f.name for f in fields(Attempt) if f.name not in ("target_pose", "attained_pose")]
        w = csv.writer(buf)
        w.writerow(["variant", *names, "cell_name", "cell_devices", "cell_twin"])
        by_id = {c.id: c for c in cycles}
        for a in self.attempts():
            c = by_id.get(a.cycle_id)
            cell = (c.cell_name, c.cell_devices, c.cell_twin) if c is not None else ("", "", "")
            w.writerow([c.variant if c is not None else "", *[getattr(a, f) for f in names], *cell])
        return buf.getvalue()

    def close(self) -> None:
        """Close the file and release its single-writer lock (idempotent)."""
        with contextlib.suppress(sqlite3.Error):
            self._db.close()
        self._release_lock()

    def _release_lock(self) -> None:
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.release()

    # -- a damaged journal ----------------------------------------------------------------
    def recovered(self) -> tuple[Journal, list[str]]:
        """A copy in memory of every row SQLite can still read here, and what could not be read
        (one line per table): a damaged journal is exported as far as it goes, and the user is told
        what is missing rather than getting nothing. Read-only on this file."""
        copy = Journal(":memory:", self.clock)
        copy._db.execute("PRAGMA foreign_keys=OFF")  # a lost cycle row must not drop its readable attempts
        lost = list(self.read_notes)
        try:
            present = _tables(self._db)
        except sqlite3.DatabaseError as exc:
            raise JournalError(f"{self.path}: nothing can be read from the journal ({exc})") from None
        for table in sorted(_tables(copy._db)):
            if table not in present:
                if table in JOURNAL_TABLES:
                    lost.append(f"table {table}: missing")
                continue
            try:
                have = [str(r[1]) for r in self._db.execute(f'PRAGMA table_info("{table}")')]
            except sqlite3.DatabaseError as exc:
                lost.append(f"table {table}: unreadable ({exc})")
                continue
            wanted = {str(r[1]) for r in copy._db.execute(f'PRAGMA table_info("{table}")')}
            columns = [c for c in have if c in wanted]
            rows, problem = _readable_rows(self._db, table, columns)
            names, marks = ", ".join(f'"{c}"' for c in columns), ", ".join("?" * len(columns))
            with copy._db:
                copy._db.executemany(f'INSERT OR REPLACE INTO "{table}" ({names}) VALUES ({marks})', rows)
            if problem:
                lost.append(f"table {table}: {problem}")
        return copy, lost


def _tables(db: sqlite3.Connection) -> set[str]:
    return {str(r[0]) for r in db.execute("SELECT name FROM sqlite_master WHERE type='table' "
                                          "AND name NOT LIKE 'sqlite_%'")}


def _listed(words: list[str]) -> str:
    """['a', 'b', 'c'] -> 'a, b and c'"""
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


def _missing_columns(db: sqlite3.Connection) -> list[tuple[str, str, str]]:
    """(table, column, declaration) of :data:`ADDED_COLUMNS` that ``db``'s tables lack."""
    out: list[tuple[str, str, str]] = []
    for table, columns in ADDED_COLUMNS.items():
        have = {str(r[1]) for r in db.execute(f'PRAGMA table_info("{table}")')}
        if not have:  # no such table: SCHEMA makes it whole
            continue
        out.extend((table, name, decl) for name, decl in columns if name not in have)
    return out


def _add_missing_columns(db: sqlite3.Connection) -> None:
    for table, name, decl in _missing_columns(db):
        db.execute(f'ALTER TABLE "{table}" ADD COLUMN "{name}" {decl}')


def _schema_tables() -> set[str]:
    """The tables this screwdrive's :data:`SCHEMA` makes."""
    db = sqlite3.connect(":memory:")
    try:
        db.executescript(SCHEMA)
        return _tables(db)
    finally:
        db.close()


def _identify(db: sqlite3.Connection, path: str) -> str:
    """``journal`` or ``empty`` (no tables yet: a new journal); JournalError for any other SQLite
    file, so that journal tables are never added to another program's database."""
    app = int(db.execute("PRAGMA application_id").fetchone()[0])
    if app == APPLICATION_ID:
        missing = JOURNAL_TABLES - _tables(db)
        if missing:  # marked as ours, yet a table is gone: damaged, not a journal to write or trust
            raise JournalError(f"{path}: a damaged journal: its table(s) {', '.join(sorted(missing))} are missing; "
                               "export what is left with `screwdrive journal PATH --export json` and start a new "
                               "--journal")
        return "journal"
    if app != 0:
        raise JournalError(f"{path}: an SQLite file of another application (application_id {app:#010x}), "
                           "not a screwdrive journal; refusing to use it (name a new file with --journal)")
    tables = _tables(db)
    if not tables:
        return "empty"
    # written before journals were marked: recognised by the journal's own tables
    if tables >= JOURNAL_TABLES and db.execute("SELECT 1 FROM meta WHERE key='schema_version'").fetchone():
        return "journal"
    shown = ", ".join(sorted(tables)[:6]) + (", ..." if len(tables) > 6 else "")
    raise JournalError(f"{path}: an SQLite database with other tables ({shown}), not a screwdrive journal; "
                       "refusing to add journal tables to it (name a new file with --journal)")


def _readable_rows(db: sqlite3.Connection, table: str, columns: list[str]) -> tuple[list[tuple], str | None]:
    """Every row of ``table`` SQLite can read, in rowid order, and what could not be read (None:
    nothing was lost). Past a damaged page the rows are looked up one rowid at a time, which reaches
    rows on sound pages beyond it."""
    names = ", ".join(f'"{c}"' for c in columns)
    rows: dict[int, tuple] = {}
    try:
        for r in db.execute(f'SELECT rowid, {names} FROM "{table}" ORDER BY rowid'):
            rows[int(r[0])] = tuple(r)[1:]
        return list(rows.values()), None
    except sqlite3.DatabaseError as exc:
        error = exc
    try:
        top = db.execute(f'SELECT max(rowid) FROM "{table}"').fetchone()[0]
    except sqlite3.DatabaseError:
        top = None
    if top is None:
        what = f"the rows after rowid {max(rows)} could not be read" if rows else "no row could be read"
        return [rows[k] for k in sorted(rows)], f"{what} ({error})"
    missing: list[int] = []
    for rowid in range(1, min(int(top), _MAX_PROBED_ROWS) + 1):
        if rowid in rows:
            continue
        try:
            r = db.execute(f'SELECT {names} FROM "{table}" WHERE rowid=?', (rowid,)).fetchone()
        except sqlite3.DatabaseError:
            missing.append(rowid)
            continue
        if r is not None:
            rows[rowid] = tuple(r)
    kept = [rows[k] for k in sorted(rows)]
    if not missing:
        return kept, f"{len(kept)} rows read one by one past a damaged page; some may be missing ({error})"
    return kept, f"rows with rowid {_ranges(missing)} could not be read ({error})"


def _ranges(ids: list[int]) -> str:
    """[1, 2, 3, 7] -> '1-3, 7'"""
    out: list[str] = []
    start = prev = ids[0]
    for i in [*ids[1:], None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        out.append(str(start) if start == prev else f"{start}-{prev}")
        if i is not None:
            start = prev = i
    return ", ".join(out)


if TYPE_CHECKING:
    def _is_a_cycle_record(journal: Journal) -> CycleRecord:
        return journal  # a type checker refuses this if Journal stops satisfying the protocol
