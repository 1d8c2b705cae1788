"""The journal's safety at its edges: one writer at a time (the twin's state file too), no writing
into a damaged file or into another program's database, and reading (listing, export) that writes
nothing, so it works on a read-only journal and on a damaged one as far as SQLite can read it."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import sqlite3
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from screwdrive.devices.cell import load_cell
from screwdrive.devices.clock import VirtualClock
from screwdrive.devices.sim.state import SimStateStore
from screwdrive.devices.writer_lock import FileInUseError, lock_path_of
from screwdrive.executive.cli.main import main
from screwdrive.executive.journal import APPLICATION_ID, SCHEMA, SCHEMA_VERSION, Journal, JournalError
from screwdrive.spec.errors import UserError

RUN = ["run", "assembly_object_1", "--no-trace", "--json", "--quiet"]


def _unfinished_journal(path: Path, attempts: int = 2, pose: np.ndarray | None = None) -> None:
    """A cycle of assembly_object_1 with ``attempts`` holes screwed OK, as a crashed run leaves it."""
    jr = Journal(path, VirtualClock())
    jr.begin_cycle("assembly_object_1", seed=0)
    for i in range(1, attempts + 1):
        a = jr.start_attempt(str(i), 1, np.eye(4) if pose is None else pose, i - 1)
        jr.finish_attempt(a, "ok", torque_nm=2.2, result_seq=i, hole_status="ok")
    jr.close()


def _tables(path: Path) -> set[str]:
    db = sqlite3.connect(path)
    try:
        return {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    finally:
        db.close()


# -- one writer ---------------------------------------------------------------------------------
def test_a_second_writer_in_this_process_is_refused_and_the_lock_goes_with_close(tmp_path):
    path = tmp_path / "j.sqlite"
    first = Journal(path, VirtualClock())
    with pytest.raises(FileInUseError) as info:
        Journal(path, VirtualClock())
    assert isinstance(info.value, UserError)
    assert str(info.value).startswith(f"journal {path} is in use by pid {os.getpid()} on host {socket.gethostname()}"
                                      " since ")
    first.close()
    assert not lock_path_of(path).exists(), "a released lock leaves no file behind"
    Journal(path, VirtualClock()).close()


HOLD = """
import sys, time
from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.journal import Journal
jr = Journal(sys.argv[1], VirtualClock())
jr.begin_cycle("assembly_object_1")
print("holding", flush=True)
sys.stdin.read()
"""


def test_another_process_holding_the_journal_is_named_and_its_death_frees_it(tmp_path):
    path = tmp_path / "j.sqlite"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "holding"
        with pytest.raises(FileInUseError) as info:
            Journal(path, VirtualClock())
        assert info.value.holder is not None and info.value.holder.pid == holder.pid
        assert f"journal {path} is in use by pid {holder.pid} on host {socket.gethostname()} since " in str(info.value)
        # a reader needs no lock and sees the holder's committed cycle
        reader = Journal(path, VirtualClock(), readonly=True)
        assert [c.variant for c in reader.cycles()] == ["assembly_object_1"]
        reader.close()
    finally:
        holder.send_signal(signal.SIGKILL)  # as a crashed run dies: no close, no cleanup
        holder.wait(timeout=30)
    resumed = Journal(path, VirtualClock())  # the kernel dropped the dead holder's lock
    assert resumed.resume_cycle("assembly_object_1") == 1
    resumed.close()


def test_the_twins_state_file_has_one_writer_too(tmp_path):
    state = tmp_path / "s.json"
    first = SimStateStore.attach(state, load_cell(None, VirtualClock(), seed=0))
    with pytest.raises(FileInUseError) as info:
        SimStateStore.attach(state, load_cell(None, VirtualClock(), seed=0))
    assert str(info.value).startswith(f"sim state {state} is in use by pid {os.getpid()} on host ")
    first.close()
    again = SimStateStore.attach(state, load_cell(None, VirtualClock(), seed=0))
    assert again.loaded
    again.close()


# -- a damaged journal ---------------------------------------------------------------------------
def _page_size(path: Path) -> int:
    db = sqlite3.connect(path)
    try:
        return int(db.execute("PRAGMA page_size").fetchone()[0])
    finally:
        db.close()


def _rootpage(path: Path, name: str) -> int:
    db = sqlite3.connect(path)
    try:
        return int(db.execute("SELECT rootpage FROM sqlite_master WHERE name=?", (name,)).fetchone()[0])
    finally:
        db.close()


def _misreport_fragmentation(path: Path, page: int) -> None:
    """One damaged page that SQLite's reads and writes pass over but ``quick_check`` reports: the
    b-tree page header's count of fragmented bytes (header byte 7) is wrong."""
    with path.open("r+b") as f:
        f.seek((page - 1) * _page_size(path) + 7)
        f.write(b"\x05")


def test_resume_on_a_damaged_journal_is_refused_before_anything_is_written(tmp_path, capsys):
    j = tmp_path / "j.sqlite"
    _unfinished_journal(j)
    _misreport_fragmentation(j, _rootpage(j, "sqlite_autoindex_holes_1"))
    before = j.read_bytes()
    assert main([*RUN, "--journal", str(j), "--resume", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{j}: not a usable journal: it is damaged (SQLite quick_check: Fragmentation of " in err
    assert "refusing to write to it" in err and f"screwdrive journal {j} --export json" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert j.read_bytes() == before, "a refused journal is left exactly as it was"


def test_a_damaged_journal_exports_every_row_sqlite_can_read_and_names_the_rest(tmp_path, capsys):
    j = tmp_path / "j.sqlite"
    pose = np.full((4, 4), 0.123456789)  # long rows: the attempts fill many pages
    _unfinished_journal(j, attempts=400, pose=pose)
    db = sqlite3.connect(j)
    try:
        leaves = [r[0] for r in db.execute("SELECT pageno FROM dbstat WHERE name='attempts' AND pagetype='leaf' "
                                           "ORDER BY pageno")]
    except sqlite3.OperationalError:
        pytest.skip("this SQLite has no dbstat table to find a leaf page with")
    finally:
        db.close()
    assert len(leaves) > 4
    with j.open("r+b") as f:  # one leaf page in the middle of the attempts overwritten
        f.seek((leaves[len(leaves) // 2] - 1) * _page_size(j))
        f.write(b"\xa5" * _page_size(j))
    assert main(["journal", str(j), "--export", "json"]) == 2
    out, err = capsys.readouterr()
    exported = json.loads(out)
    ids = {a["id"] for a in exported[0]["attempts"]}
    assert exported[0]["variant"] == "assembly_object_1" and exported[0]["status"] == "running"
    assert {1, 400} <= ids and 300 < len(ids) < 400, "the rows before and after the damaged page are exported"
    lost = sorted(set(range(1, 401)) - ids)
    assert f"{j}: the journal is damaged (SQLite quick_check: " in err
    assert f"table attempts: rows with rowid {lost[0]}-{lost[-1]} could not be read" in err
    assert lost == list(range(lost[0], lost[-1] + 1)), "what is missing is one page's rows"
    assert exported[0]["attempts"][0]["target_pose"] == pose.round(9).tolist()
    # listing says the same and shows the cycle as far as it can be read
    assert main(["journal", str(j)]) == 2
    out, err = capsys.readouterr()
    assert out.startswith("#1 ") and f"{len(ids)} attempts" in out and "rows with rowid" in err


def test_a_journal_damaged_only_in_an_index_exports_everything_and_says_so(tmp_path, capsys):
    j = tmp_path / "j.sqlite"
    _unfinished_journal(j, attempts=3)
    _misreport_fragmentation(j, _rootpage(j, "sqlite_autoindex_holes_1"))
    assert main(["journal", str(j), "--export", "csv"]) == 2
    out, err = capsys.readouterr()
    assert [row.split(",")[3] for row in out.splitlines()[1:]] == ["1", "2", "3"]  # hole ids, every attempt
    assert "every row was read" in err


# -- only a journal ------------------------------------------------------------------------------
def test_another_programs_database_gets_no_journal_tables(tmp_path, capsys):
    other = tmp_path / "inventory.sqlite"
    db = sqlite3.connect(other)
    db.execute("CREATE TABLE parts (name TEXT)")
    db.commit()
    db.close()
    assert main([*RUN, "--journal", str(other), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{other}: an SQLite database with other tables (parts), not a screwdrive journal" in err
    assert main(["journal", str(other)]) == 2  # nor does listing call it an empty journal
    assert "not a screwdrive journal" in capsys.readouterr().err
    assert _tables(other) == {"parts"}


def test_a_file_marked_by_another_application_is_refused(tmp_path):
    other = tmp_path / "x.sqlite"
    db = sqlite3.connect(other)
    db.execute("PRAGMA application_id=1234")
    db.close()
    with pytest.raises(JournalError, match=r"another application \(application_id 0x000004d2\)"):
        Journal(other, VirtualClock())


def test_a_journal_written_before_the_mark_is_recognised_and_marked(tmp_path):
    j = tmp_path / "j.sqlite"
    db = sqlite3.connect(j)  # what the previous screwdrive wrote: the tables, no application_id
    db.executescript(SCHEMA)
    db.execute("INSERT INTO meta VALUES ('schema_version', '1')")
    db.execute("INSERT INTO cycles (variant, started_at, started_wall) VALUES ('assembly_object_1', 0, 'x')")
    db.commit()
    db.close()
    jr = Journal(j, VirtualClock())
    assert jr.resume_cycle("assembly_object_1") == 1
    jr.close()
    db = sqlite3.connect(j)
    assert db.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    db.close()


def test_a_new_journal_is_marked(tmp_path):
    j = tmp_path / "j.sqlite"
    Journal(j, VirtualClock()).close()
    db = sqlite3.connect(j)
    assert (db.execute("PRAGMA application_id").fetchone()[0], db.execute("PRAGMA user_version").fetchone()[0]) \
        == (APPLICATION_ID, SCHEMA_VERSION)
    db.close()


# -- read-only journals --------------------------------------------------------------------------
def _unprivileged() -> list[str]:
    """A prefix that runs a command subject to file permissions: root ignores them, so drop the two
    capabilities that let it (the file's owner bits then apply, as for any user)."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: file permissions cannot be made to apply")
    return [setpriv, "--bounding-set=-dac_override,-dac_read_search"]


@pytest.mark.parametrize("read_only", ["file", "folder"])
def test_a_read_only_journal_can_be_listed_and_exported(tmp_path, read_only):
    folder = tmp_path / "archive"
    folder.mkdir()
    j = folder / "j.sqlite"
    _unfinished_journal(j, attempts=2)
    before = j.read_bytes()
    j.chmod(0o444)
    if read_only == "folder":
        folder.chmod(0o555)
    prefix = _unprivileged()
    try:
        probe = subprocess.run([*prefix, sys.executable, "-c", f"open({str(j)!r}, 'a')"], capture_output=True)
        assert probe.returncode != 0, "the premise: the journal really is read-only to the command"
        cli = [*prefix, sys.executable, "-m", "screwdrive.executive.cli", "journal", str(j)]
        listed = subprocess.run(cli, capture_output=True, text=True, timeout=120)
        assert listed.returncode == 0, listed.stderr
        assert listed.stdout.startswith("#1 ") and "assembly_object_1" in listed.stdout
        assert "holes ok 2/2, 2 attempts" in listed.stdout
        exported = subprocess.run([*cli, "--export", "csv"], capture_output=True, text=True, timeout=120)
        assert exported.returncode == 0, exported.stderr
        assert [row.split(",")[3] for row in exported.stdout.splitlines()[1:]] == ["1", "2"]
    finally:
        folder.chmod(0o755)
        j.chmod(0o644)
    assert j.read_bytes() == before


def test_a_reader_writes_nothing_into_a_journal(tmp_path):
    j = tmp_path / "j.sqlite"
    _unfinished_journal(j)
    before = j.read_bytes()
    reader = Journal(j, VirtualClock(), readonly=True)
    assert reader.damage() == [] and len(reader.attempts()) == 2
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        reader.begin_cycle("assembly_object_1")
    reader.close()
    assert j.read_bytes() == before and not lock_path_of(j).exists()
    assert stat.S_IMODE(j.stat().st_mode) == 0o644


def test_a_journal_missing_one_of_its_tables_is_refused_not_listed_as_empty(tmp_path):
    import sqlite3
    import subprocess
    import sys

    from screwdrive.devices.clock import WallClock
    from screwdrive.executive.journal import Journal

    path = tmp_path / "j.sqlite"
    Journal(str(path), WallClock()).close()
    with sqlite3.connect(path) as db:
        db.execute("DROP TABLE attempts")
    r = subprocess.run([sys.executable, "-m", "screwdrive.executive.cli", "journal", str(path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "attempts" in r.stderr and "damaged" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("out", ["/proc/nope/out", "/dev/null/x"])
def test_an_output_folder_that_cannot_be_made_is_bad_input_not_an_internal_error(out):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "screwdrive.executive.cli", "run", "demo", "--quiet", "--out", out],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "cannot create its folder" in r.stderr and "Traceback" not in r.stderr
