"""One writer per file: an exclusive ``flock`` on a sidecar ``PATH.lock``, held for a whole run.

Two runs writing one journal (or one twin's ``--sim-state`` file) would both take up the same
unfinished cycle and screw its holes twice, each believing it is alone. A writer therefore holds an
exclusive, non-blocking ``flock`` on ``PATH.lock`` from open to close, and writes into it who it is
(pid, host, start time, command). A second writer is refused at once, naming the holder, instead of
waiting or merging.

Why this shape:

- The kernel drops a ``flock`` when the last descriptor of its holder closes, however the process
  ends (SIGKILL included), so a crashed run never blocks its own resume, and nothing has to guess
  whether a recorded pid is still alive.
- A sidecar, not the file itself: SQLite takes POSIX ``fcntl`` locks on its database, and those
  are dropped when *any* descriptor of that file in the process closes; keeping ours on another
  file keeps the two mechanisms from ever touching each other.
- ``flock`` belongs to one open file description, so a second open inside the same process is
  refused as well: one writer per file, even within one process.
- The sidecar is removed at release while still locked. A contender that locked an inode which was
  unlinked meanwhile sees that the path no longer names its file and tries again, so two writers
  can never both believe they hold the lock.

This module lives in ``devices`` because the twin's state file (``devices/sim/state.py``) needs it
and may not import the executive; the executive's journal uses it too.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from screwdrive.spec.errors import UserError

#: how long a refused writer waits for a holder that has just taken the lock to write its name
_HOLDER_WAIT_S = 0.5


@dataclass(frozen=True)
class Holder:
    """Who holds a lock: what the refused process tells its user."""

    pid: int
    host: str
    since: float  # time.time() when the lock was taken
    command: str = ""

    def describe(self) -> str:
        """``pid 1234 on host h since 20:11:03`` (with the date when it was not today)."""
        then = time.localtime(self.since)
        same_day = time.strftime("%Y-%m-%d", then) == time.strftime("%Y-%m-%d")
        when = time.strftime("%H:%M:%S" if same_day else "%Y-%m-%d %H:%M:%S", then)
        return f"pid {self.pid} on host {self.host} since {when}"


class LockError(UserError):
    """The single-writer lock of a file cannot be taken (the folder cannot hold its lock file)."""


class FileInUseError(LockError):
    """Another process writes this file now; a second writer would merge two runs into one."""

    def __init__(self, what: str, path: str, holder: Holder | None):
        self.what, self.path, self.holder = what, path, holder
        who = holder.describe() if holder is not None else "another process (it has not said which yet)"
        super().__init__(f"{what} {path} is in use by {who}; a second run on it would take up the same "
                         f"cycle and screw its holes twice. Wait for that run to end or stop it, "
                         f"or give this run another file")


def lock_path_of(path: str | Path) -> Path:
    """The sidecar that carries ``path``'s lock."""
    return Path(f"{path}.lock")


def read_holder(lock_path: str | Path) -> Holder | None:
    """The holder recorded in a lock file (None: empty, unreadable, or not ours)."""
    try:
        data = json.loads(Path(lock_path).read_text())
        return Holder(int(data["pid"]), str(data["host"]), float(data["since"]), str(data.get("command", "")))
    except (OSError, ValueError, KeyError, TypeError):
        return None


class WriterLock:
    """The held single-writer lock of one file; :meth:`release` (or the process's death) frees it."""

    def __init__(self, path: Path, lock_path: Path, fd: int, holder: Holder):
        self.path, self.lock_path, self.holder = path, lock_path, holder
        self._fd: int | None = fd

    @classmethod
    def acquire(cls, path: str | Path, what: str) -> WriterLock:
        """Take ``path``'s lock or raise :class:`FileInUseError` naming the holder. ``what`` names
        the file's kind for the message (``journal``, ``sim state``)."""
        lock_path = lock_path_of(path)
        while True:
            try:
                fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise LockError(f"{what} {path}: cannot create its lock file {lock_path} ({exc.strerror}); "
                                f"a writer needs a folder it can write to") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise FileInUseError(what, str(path), _wait_for_holder(lock_path)) from None
            except BaseException:
                os.close(fd)
                raise
            # the previous holder may have unlinked this inode between our open and our lock
            try:
                same = os.stat(lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        holder = Holder(os.getpid(), socket.gethostname(), time.time(), " ".join(sys.argv))
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps({"pid": holder.pid, "host": holder.host, "since": holder.since,
                                      "command": holder.command}).encode(), 0)
        except OSError:
            pass  # the lock holds without its note; a refused writer then says "another process"
        return cls(Path(path), lock_path, fd, holder)

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Remove the sidecar (still locked, see the module notes) and drop the lock. Idempotent."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        with contextlib.suppress(OSError):
            if os.stat(self.lock_path).st_ino == os.fstat(fd).st_ino:
                os.unlink(self.lock_path)
        os.close(fd)

    def __enter__(self) -> WriterLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __del__(self) -> None:  # a holder dropped without release (an error path) must not lock others out
        with contextlib.suppress(Exception):
            self.release()


def _wait_for_holder(lock_path: Path) -> Holder | None:
    """The holder's note; a holder that has only just taken the lock gets a moment to write it."""
    deadline = time.monotonic() + _HOLDER_WAIT_S
    while True:
        holder = read_holder(lock_path)
        if holder is not None or time.monotonic() >= deadline:
            return holder
        time.sleep(0.02)
