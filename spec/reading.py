"""The bounded reader: the text of one user file, or a refusal that says why.

Every file a user writes reaches ``spec.schema.load`` through here. A path in a tree file can name
anything, so the reader must not hang or exhaust memory on what it finds there: a FIFO blocks an
``open`` forever, ``/dev/zero`` never ends, a symlink loop never resolves, and a huge file takes
minutes to parse. So it reads regular files only, checked with ``os.stat`` *before* opening
(opening a device can already do something), opens with ``O_NONBLOCK`` so a FIFO swapped in
between the check and the open cannot block, checks the opened file again, and reads at most
``MAX_FILE_BYTES + 1`` bytes whatever the file claims its size is (``/proc`` files claim 0).
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from screwdrive.spec.errors import UserError

MAX_FILE_BYTES = 1 << 20
"""The largest user file read (1 MiB): the shipped files are a few KiB, and parsing 1 MiB of YAML
already takes seconds."""

_CHUNK = 64 * 1024


class UnreadableFile(UserError):
    """A file that was not read: ``reason`` says why in words a user can act on."""

    def __init__(self, path: str, reason: str):
        self.path, self.reason = path, reason
        super().__init__(f"{path}: {reason}")


def describe_limit(limit: int = MAX_FILE_BYTES) -> str:
    """``1 MiB`` for the default limit; the size in bytes otherwise."""
    return f"{limit >> 20} MiB" if limit and limit % (1 << 20) == 0 else f"{limit} bytes"


def _kind(mode: int) -> str | None:
    """What a non-regular file is, for the refusal; None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "is a directory, expected a YAML file"
    kinds = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
             (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))
    what = next((name for test, name in kinds if test(mode)), "a special file")
    return f"is {what}, not a regular file; expected a YAML file"


def _too_large(size: str, limit: int) -> str:
    return f"file too large ({size}); the limit is {describe_limit(limit)}"


def _resolve(path: Path) -> Path:
    """The real path, every symlink followed; a loop or a missing file is a refusal."""
    try:
        return path.resolve(strict=True)
    except FileNotFoundError:
        raise UnreadableFile(str(path), "file not found") from None
    except RuntimeError:  # Python < 3.13 turns ELOOP into RuntimeError("Symlink loop from ...")
        raise UnreadableFile(str(path), "symlink loop (too many levels of symbolic links)") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UnreadableFile(str(path), "symlink loop (too many levels of symbolic links)") from None
        if exc.errno == errno.ENOTDIR:
            raise UnreadableFile(str(path), "file not found (a part of the path is not a directory)") from None
        raise UnreadableFile(str(path), f"cannot read: {exc.strerror}") from None


def read_bytes(path: str | Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of regular file ``path``, at most ``limit``; raise UnreadableFile otherwise."""
    shown = str(path)
    real = _resolve(Path(path))
    try:
        st = os.stat(real)
    except OSError as exc:
        raise UnreadableFile(shown, f"cannot read: {exc.strerror}") from None
    kind = _kind(st.st_mode)
    if kind:
        raise UnreadableFile(shown, kind)
    if st.st_size > limit:
        raise UnreadableFile(shown, _too_large(f"{st.st_size} bytes", limit))
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(real, flags)
    except OSError as exc:
        raise UnreadableFile(shown, f"cannot read: {exc.strerror}") from None
    try:
        # the path may have been swapped for a FIFO or a device since the stat above
        kind = _kind(os.fstat(fd).st_mode)
        if kind:
            raise UnreadableFile(shown, kind)
        chunks: list[bytes] = []
        got = 0
        while got <= limit:
            chunk = os.read(fd, min(_CHUNK, limit + 1 - got))
            if not chunk:
                break
            chunks.append(chunk)
            got += len(chunk)
    except OSError as exc:
        raise UnreadableFile(shown, f"cannot read: {exc.strerror}") from None
    finally:
        os.close(fd)
    if got > limit:  # grew since the stat, or a file that does not know its size
        raise UnreadableFile(shown, _too_large(f"more than {limit} bytes", limit))
    return b"".join(chunks)


def read_text(path: str | Path, limit: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of regular file ``path`` with newlines made ``\\n`` (as ``Path.read_text``
    does, so line numbers in messages match an editor's); raise UnreadableFile otherwise."""
    data = read_bytes(path, limit)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UnreadableFile(str(path), f"not a UTF-8 text file ({exc.reason})") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


__all__ = ["MAX_FILE_BYTES", "UnreadableFile", "describe_limit", "read_bytes", "read_text"]
