"""Hostile files do not hang or crash the loader: each is refused quickly with a located message.

A path in a tree file can name anything, and a few hundred bytes of YAML can expand into billions of
values, so each check here runs ``screwdrive validate`` in a subprocess that is killed after the
time budget and has its memory capped: a regression fails the test instead of hanging the suite or
the machine. Every refusal is exit 2 with exactly one ``path:line:col: message`` line, no traceback.
"""

from __future__ import annotations

import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support.paths import REPO

BUDGET_S = 5.0
LOC = re.compile(r"^(\S+):(\d+):(\d+): \S")
MEMORY_CAP = 4 << 30  # a regression that reads /dev/zero dies of MemoryError, not the machine


def _cap_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


def _validate(*files: Path | str) -> subprocess.CompletedProcess:
    """``screwdrive validate FILE...`` in a subprocess; fails the test past the time budget."""
    argv = [sys.executable, "-m", "screwdrive.executive.cli", "validate", *map(str, files)]
    start = time.monotonic()
    try:
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=BUDGET_S, preexec_fn=_cap_memory)
    except subprocess.TimeoutExpired:
        pytest.fail(f"validate {' '.join(map(str, files))} did not finish within {BUDGET_S} s")
    assert time.monotonic() - start < BUDGET_S
    return proc


def _refused(file: Path | str, fragment: str) -> tuple[str, int, int]:
    """Validate ``file``: exit 2, one located error line holding ``fragment``; its (path, line, col)."""
    proc = _validate(file)
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr, proc.stderr[-2000:]
    lines = proc.stderr.splitlines()
    assert len(lines) == 2 and lines[1] == f"{file}: 1 error", lines  # the error, then the count
    m = LOC.match(lines[0])
    assert m, lines[0]
    assert fragment in lines[0], lines[0]
    return m.group(1), int(m.group(2)), int(m.group(3))


def _variant_including(tmp_path: Path, target: str) -> Path:
    """A variant file whose tree includes ``target`` at line 3, column 12."""
    f = tmp_path / "variant.yaml"
    f.write_text(f"variant: v\ntree:\n  include: {target}\n")
    return f


def _alias_bomb(levels: int) -> str:
    """Nine of the previous anchor per level: 9**levels values from a few hundred bytes."""
    lines = ["variant: v", "a0: &a0 [x,x,x,x,x,x,x,x,x]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join([*lines, "tree: {success: {}}", ""])


# -- alias bombs ----------------------------------------------------------------------------------
@pytest.mark.parametrize("levels", [6, 9])
def test_alias_bomb_is_refused_at_the_alias(tmp_path, levels):
    f = tmp_path / "bomb.yaml"
    f.write_text(_alias_bomb(levels))
    assert len(f.read_bytes()) < 500
    path, line, col = _refused(f, "refused: too many values")
    # a0..a4 expand to 1+9+...+9**5 = 66430 values; the first alias of a5 goes past 100000
    assert (path, line) == (str(f), 7) and col > 1


def test_alias_inside_its_own_anchor_is_refused(tmp_path):
    # `&a [1, *a]` is a list that contains itself: expanding it never ends (RecursionError)
    f = tmp_path / "self.yaml"
    f.write_text("variant: v\nx: &a [1, *a]\ntree: {success: {}}\n")
    assert _refused(f, "alias *a is inside its own anchor")[1:] == (2, 11)


def test_too_many_alias_uses_are_refused():
    from screwdrive.spec.composing import MAX_ALIASES
    from screwdrive.spec.schema import SpecError, loads

    ok = "a: &a 1\nb: [" + ", ".join(["*a"] * MAX_ALIASES) + "]\n"
    assert len(loads(ok)["b"]) == MAX_ALIASES
    with pytest.raises(SpecError) as info:
        loads(ok.replace("]", ", *a]"), "many.yaml")
    (problem,) = info.value.problems
    assert problem.mark.line == 2 and problem.message == f"refused: too many aliases: more than {MAX_ALIASES}"


def test_ordinary_anchors_still_load():
    from screwdrive.spec.schema import loads

    data = loads("base: &b {torque: 1.5, angle: [1, 2]}\nfirst: *b\nsecond: *b\n")
    assert data["first"] == data["second"] == {"torque": 1.5, "angle": [1, 2]}


# -- nesting --------------------------------------------------------------------------------------
@pytest.mark.parametrize("style", ["flow", "block"])
def test_1000_deep_nesting_is_refused_before_recursion_runs_out(tmp_path, style):
    f = tmp_path / "deep.yaml"
    if style == "flow":
        f.write_text("variant: v\ntree: " + "[" * 1000 + "]" * 1000 + "\n")
    else:
        f.write_text("variant: v\ntree:\n" + "".join(" " * i + "a:\n" for i in range(1, 1001)))
    path, line, col = _refused(f, "refused: nested too deep: more than 64 levels")
    assert path == str(f) and (line, col) == ((2, 70) if style == "flow" else (66, 65))


def test_depth_limit_is_exact():
    from screwdrive.spec.composing import MAX_DEPTH
    from screwdrive.spec.schema import SpecError, loads

    assert loads("[" * MAX_DEPTH + "]" * MAX_DEPTH) is not None
    with pytest.raises(SpecError, match=r"^<string>:1:65: refused: nested too deep"):
        loads("[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1))
    # an alias counts at the depth it expands to
    with pytest.raises(SpecError, match=r"^<string>:2:\d+: refused: nested too deep"):
        loads("a: &a " + "[" * 40 + "]" * 40 + "\nb: " + "[" * 30 + "*a" + "]" * 30 + "\n")


def test_a_chain_of_includes_is_refused_before_recursion_runs_out(tmp_path):
    # each file within the depth limit, but 40 of them within one another: RecursionError before
    body = "{inverter: {child: " * 30 + "%s" + "}}" * 30
    for i in range(40):
        inner = f"{{include: c{i + 1}.yaml}}" if i < 39 else "{success: {}}"
        (tmp_path / f"c{i}.yaml").write_text(("variant: v\n" if i == 0 else "") + f"tree: {body % inner}\n")
    path, line, _ = _refused(tmp_path / "c0.yaml", "includes nested too deep: more than 6 levels of include")
    assert (path, line) == (str(tmp_path / "c6.yaml"), 1)


# -- files that are not regular files -------------------------------------------------------------
def test_include_of_a_fifo_is_refused_at_the_include(tmp_path):
    os.mkfifo(tmp_path / "pipe.yaml")  # nobody writes: open() without O_NONBLOCK blocks forever
    f = _variant_including(tmp_path, "pipe.yaml")
    assert _refused(f, "is a FIFO (named pipe), not a regular file") == (str(f), 3, 12)


def test_a_fifo_as_the_tree_file_is_refused(tmp_path):
    os.mkfifo(tmp_path / "pipe.yaml")
    assert _refused(tmp_path / "pipe.yaml", "is a FIFO")[1:] == (1, 1)


def test_include_of_dev_zero_is_refused_at_the_include(tmp_path):
    f = _variant_including(tmp_path, "/dev/zero")  # endless: read_text() reads until memory runs out
    assert _refused(f, "cannot include /dev/zero: is a character device, not a regular file") == (str(f), 3, 12)


def test_include_of_a_directory_is_refused_at_the_include(tmp_path):
    (tmp_path / "subtrees").mkdir()
    f = _variant_including(tmp_path, "subtrees")
    assert _refused(f, "is a directory, expected a YAML file") == (str(f), 3, 12)


def test_symlink_loop_is_refused(tmp_path):
    (tmp_path / "a.yaml").symlink_to(tmp_path / "b.yaml")
    (tmp_path / "b.yaml").symlink_to(tmp_path / "a.yaml")
    assert _refused(tmp_path / "a.yaml", "symlink loop")[1:] == (1, 1)
    f = _variant_including(tmp_path, "a.yaml")  # Path.resolve() raised RuntimeError: a crash
    assert _refused(f, "symlink loop") == (str(f), 3, 12)


# -- size -----------------------------------------------------------------------------------------
def test_10_mb_file_is_refused_by_its_size(tmp_path):
    from screwdrive.spec.reading import MAX_FILE_BYTES

    f = tmp_path / "big.yaml"
    f.write_text("variant: v\ntree:\n  sequence:\n    memory: true\n    children:\n"
                 + "      - success: {}\n" * (10_000_000 // 20))
    assert f.stat().st_size > 10 * MAX_FILE_BYTES - 1_000_000
    assert _refused(f, "file too large") == (str(f), 1, 1)
    _, _, _ = _refused(f, "the limit is 1 MiB")


def test_include_of_a_too_large_file_is_refused_at_the_include(tmp_path):
    (tmp_path / "big.yaml").write_text("tree: {success: {}}\n" + "#\n" * (1 << 20))
    f = _variant_including(tmp_path, "big.yaml")
    assert _refused(f, "cannot include") == (str(f), 3, 12)


def test_a_file_that_lies_about_its_size_is_read_only_to_the_limit():
    from screwdrive.spec.reading import UnreadableFile, read_bytes

    proc_file = Path("/proc/self/maps")  # a regular file of st_size 0 with content
    if not proc_file.is_file() or proc_file.stat().st_size != 0:
        pytest.skip("needs Linux /proc")
    with pytest.raises(UnreadableFile, match=r"file too large \(more than 16 bytes\); the limit is 16 bytes"):
        read_bytes(proc_file, limit=16)


def test_a_fifo_swapped_in_after_the_check_does_not_block(tmp_path, monkeypatch):
    from screwdrive.spec import reading

    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    regular = os.stat(REPO / "trees" / "assembly_object_1.yaml")
    real_stat = os.stat
    # the stat before opening sees a regular file; the open then finds the FIFO
    monkeypatch.setattr(reading.os, "stat", lambda p, *a, **k: regular if Path(p) == fifo else real_stat(p, *a, **k))

    def hang(*_):
        raise TimeoutError("the reader blocked on a FIFO")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(int(BUDGET_S))
    try:
        with pytest.raises(reading.UnreadableFile, match="is a FIFO"):
            reading.read_text(fifo)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def test_the_reader_keeps_what_read_text_did():
    from screwdrive.spec.schema import FileError, load

    with pytest.raises(FileError) as info:
        load("/nowhere/tree.yaml")
    assert str(info.value) == "/nowhere/tree.yaml:1:1: file not found"


def test_crlf_and_not_utf8(tmp_path):
    from screwdrive.spec.schema import SpecError, load

    (tmp_path / "crlf.yaml").write_bytes(b"a: 1\r\nb: [\r\n")
    with pytest.raises(SpecError, match=r"crlf.yaml:3:1: YAML syntax error"):
        load(tmp_path / "crlf.yaml")
    (tmp_path / "latin1.yaml").write_bytes(b"a: caf\xe9\n")
    with pytest.raises(SpecError, match=r"latin1.yaml:1:1: not a UTF-8 text file"):
        load(tmp_path / "latin1.yaml")


# -- the shipped files still load -----------------------------------------------------------------
def test_the_shipped_trees_validate():
    trees = sorted((REPO / "trees").glob("*.yaml"))
    assert trees
    proc = _validate(*trees)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count(": ok") == len(trees)
