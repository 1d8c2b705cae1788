"""Categories 5-8: command-line flags, hostile files, images and journals.

Every hostile file here must be refused (exit 2, one message); flags and images that are merely
odd but usable (a huge seed, a noise image) may be accepted, and then count only crashes.
"""

from __future__ import annotations

import os
import random
import sqlite3
import struct
import subprocess
import zlib
from collections.abc import Callable
from pathlib import Path

from screwdrive.executive.studies.adversarial.outcome import MAY, OK, REFUSE, VALID_RUN, Case, Step, cli
from screwdrive.executive.studies.adversarial.values import sandbox

TREE = "assembly_object_1"
RUN_FAST = ("--no-trace", "--quiet", "--max-time", "5")


def _dir(work: Path, category: str, i: int) -> Path:
    d = work / category / f"case{i:03d}"
    d.mkdir(parents=True)
    return d


# -- 5: command-line flags ----------------------------------------------------------------------
NUMBERS_BAD = ("nan", "inf", "-inf", "0", "-1", "abc", "", "1e", "0x10", "١٢")  # the last: Arabic-Indic digits
NUMBERS_ODD = ("1e-300", "1e300", "1e9", "0.001")
COUNTS_BAD = ("0", "-1", "abc", "nan", "1.5", "", "1e3", "99999999999999999999999")
SETS_BAD = ("drive_timeout_s=.nan", "drive_timeout_s=.inf", "program=-7", "program=[1]", "no_such_param=1", "=1",
            "justtext", "torque_min_nm=9", "screw_attempts=0", "method=ünï", "on_failure=", "drive_timeout_s={a: 1}")
SETS_ODD = ("program=5", "drive_timeout_s=1e9", "screw_attempts=1")
SEEDS_BAD = ("20-1", "", "a", "1-", "1,,2", "-5", "1-2-3", "nan", "٣")


def _flag_case(r: random.Random, d: Path, noise_png: Path) -> tuple[str, tuple[str, ...], frozenset[int]]:
    out = str(d / "out")
    run = ("run", TREE, "--no-trace", "--quiet", "--out", out)
    test = ("test", TREE, "--scenarios", "nominal", "--quiet", "--max-time", "5")
    choices: list[Callable[[], tuple[str, tuple[str, ...], frozenset[int]]]] = [
        lambda: ("run --rate", (*run, "--max-time", "5", "--rate", r.choice(NUMBERS_BAD)), REFUSE),
        lambda: ("run --rate (odd)", (*run, "--max-time", "5", "--rate", r.choice(NUMBERS_ODD)), MAY),
        lambda: ("run --max-time", (*run, "--max-time", r.choice(NUMBERS_BAD)), REFUSE),
        lambda: ("run --max-time (odd)", (*run, "--max-time", r.choice(NUMBERS_ODD)), MAY),
        lambda: ("run --seed", (*run, *RUN_FAST[2:], "--seed", r.choice(("abc", "1.5", "nan", ""))), REFUSE),
        lambda: ("run --seed (odd)", (*run, *RUN_FAST[2:], "--seed", r.choice(("-1", str(2**70)))), MAY),
        lambda: ("run --set", (*run, *RUN_FAST[2:], "--set", r.choice(SETS_BAD)), REFUSE),
        lambda: ("run --set (odd)", (*run, *RUN_FAST[2:], "--set", r.choice(SETS_ODD)), MAY),
        lambda: ("run --setup-timeout", (*run, *RUN_FAST[2:], "--setup-timeout", r.choice(NUMBERS_BAD)),
                 REFUSE),
        lambda: ("test --seeds", (*test, "--seeds", r.choice(SEEDS_BAD)), REFUSE),
        lambda: ("test --jobs", (*test, "--jobs", r.choice(COUNTS_BAD)), REFUSE),
        lambda: ("test --jobs (odd)", (*test, "--jobs", "1000"), MAY),
        lambda: ("test --max-time", (*test[:-2], "--max-time", r.choice(NUMBERS_BAD)), REFUSE),
        lambda: ("campaign --cycles", ("campaign", TREE, "--out", out, "--cycles", r.choice(COUNTS_BAD)),
                 REFUSE),
        lambda: ("campaign --jobs", ("campaign", TREE, "--out", out, "--cycles", "1", "--jobs",
                                     r.choice(COUNTS_BAD)), REFUSE),
        lambda: ("perceive --radius-px", ("perceive", "holes", str(noise_png), "--part", TREE, "--radius-px",
                                          r.choice(NUMBERS_BAD)), REFUSE),
        lambda: ("perceive --expect-rotation", ("perceive", "holes", str(noise_png), "--part", TREE,
                                                "--expect-rotation", r.choice(("nan", "inf", "abc"))), REFUSE),
        lambda: ("journal --export", ("journal", str(d / "missing.sqlite"), "--export", "xml"), REFUSE),
    ]
    label, args, accept = r.choice(choices)()
    return label, args, accept


def flag_cases(r: random.Random, work: Path, n: int) -> list[Case]:
    """Bad values for run/test/campaign/perceive/journal flags (argparse's usage error is clean)."""
    cases = []
    for i in range(n):
        d = _dir(work, "flags", i)
        png = d / "noise.png"
        _write_png(png, r.randbytes(64 * 64), 64, 64)
        label, args, accept = _flag_case(r, d, png)
        cases.append(Case("flags", f"{label} {args[-1]!r}", (Step(cli(*args), accept),)))
    return cases


# -- 6: hostile files ---------------------------------------------------------------------------
def _alias_bomb(p: Path, r: random.Random) -> None:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]
    p.write_text("\n".join(lines) + "\nvariant: *a9\n", encoding="utf-8")


def _deep(p: Path, r: random.Random) -> None:
    depth = r.choice((1000, 50_000))
    p.write_text("variant: x\ntree: " + "[" * depth + "]" * depth + "\n", encoding="utf-8")


def _big(p: Path, r: random.Random) -> None:
    line = b"# " + b"x" * 1021 + b"\n"
    with p.open("wb") as f:
        f.write(b"variant: big\n")
        for _ in range(48 * 1024):  # 48 MiB of comments
            f.write(line)


def _loop(p: Path, r: random.Random) -> None:
    p.symlink_to(p.with_name("loop2.yaml"))
    p.with_name("loop2.yaml").symlink_to(p)


HOSTILE: dict[str, Callable[[Path, random.Random], object]] = {
    "alias bomb": _alias_bomb,
    "deep nesting": _deep,
    "FIFO": lambda p, r: os.mkfifo(p),
    "/dev/zero": lambda p, r: p.symlink_to("/dev/zero"),
    "symlink loop": _loop,
    "big file (48 MiB)": _big,
    "binary garbage": lambda p, r: p.write_bytes(r.randbytes(4096)),
    "invalid UTF-8": lambda p, r: p.write_bytes(b"variant: caf\xe9\nname: \xff\xfe\xc3\x28\n"),
    "a directory": lambda p, r: p.mkdir(),
}
ROLES = ("tree", "part", "cell", "scenario", "include")


def hostile_cases(r: random.Random, work: Path, n: int) -> list[Case]:
    """Alias bombs, deep nesting, FIFOs, /dev/zero, symlink loops, big files, garbage, bad UTF-8
    and directories, as a tree, part, cell, scenario or include; all must be refused."""
    kinds = list(HOSTILE)
    start = r.randrange(len(kinds))
    cases = []
    for i in range(n):
        d = _dir(work, "hostile", i)
        kind = kinds[(start + i) % len(kinds)]
        role = r.choice(ROLES)
        bad = d / "hostile.yaml"
        HOSTILE[kind](bad, r)
        steps: tuple[Step, ...]
        if role == "tree":
            steps = (Step(cli("validate", str(bad)), REFUSE),)
        elif role in ("cell", "scenario"):
            steps = (Step(cli("run", TREE, *RUN_FAST, "--out", str(d / "out"), f"--{role}", str(bad)), REFUSE),)
        else:
            box = sandbox(d / "trees")
            tree = box / f"{TREE}.yaml"
            text = tree.read_text(encoding="utf-8")
            if role == "part":
                text = text.replace("part: parts/assembly_object_1.yaml", f"part: {bad}")
            else:
                text = text.replace("include: subtrees/safety_hold.yaml", f"include: {bad}")
            tree.write_text(text, encoding="utf-8")
            # validate checks that a part file exists, not what it holds: a run must refuse it
            steps = (Step(cli("validate", str(tree)), REFUSE if role == "include" else frozenset({0, 2})),
                     Step(cli("run", str(tree), *RUN_FAST, "--out", str(d / "out")), REFUSE))
        cases.append(Case("hostile", f"{kind} as {role}", steps))
    return cases


# -- 7: images ----------------------------------------------------------------------------------
def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def _png_bytes(raw_rows: bytes, w: int, h: int, depth: int = 8, colour: int = 0, idat: bytes | None = None) -> bytes:
    ihdr = struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0)
    body = zlib.compress(raw_rows) if idat is None else idat
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", body) + _chunk(b"IEND", b"")


def _write_png(p: Path, pixels: bytes, w: int, h: int, depth: int = 8) -> None:
    row = w * depth // 8
    rows = b"".join(b"\x00" + pixels[y * row:(y + 1) * row] for y in range(h))
    p.write_bytes(_png_bytes(rows, w, h, depth))


IMAGES: dict[str, tuple[Callable[[Path, random.Random], object], frozenset[int]]] = {
    "empty file": (lambda p, r: p.write_bytes(b""), REFUSE),
    "truncated PNG": (lambda p, r: p.write_bytes(_png_bytes(r.randbytes(640 * 480 + 480), 640, 480)[:3000]),
                      REFUSE),
    "text": (lambda p, r: p.write_text("this is not an image\n", encoding="utf-8"), REFUSE),
    "noise 640x480": (lambda p, r: _write_png(p, r.randbytes(640 * 480), 640, 480), MAY),
    "huge-dimension PNG header (100000x100000)": (
        lambda p, r: p.write_bytes(_png_bytes(b"", 100_000, 100_000, idat=zlib.compress(b"\x00" * 4096))), REFUSE),
    "16-bit PNG": (lambda p, r: _write_png(p, r.randbytes(320 * 240 * 2), 320, 240, depth=16), MAY),
    "1x1 PNG": (lambda p, r: _write_png(p, b"\x80", 1, 1), MAY),
    "missing file": (lambda p, r: None, REFUSE),
    "a directory": (lambda p, r: p.mkdir(), REFUSE),
}


def image_cases(r: random.Random, work: Path, n: int) -> list[Case]:
    """Broken and odd images through ``perceive holes`` and ``perceive station``."""
    kinds = list(IMAGES)
    start = r.randrange(len(kinds))
    cases = []
    for i in range(n):
        d = _dir(work, "image", i)
        kind = kinds[(start + i) % len(kinds)]
        make, accept = IMAGES[kind]
        img = d / "image.png"
        make(img, r)
        steps = tuple(Step(cli("perceive", step, str(img), "--part", TREE, "--json"), accept)
                      for step in ("holes", "station"))
        cases.append(Case("image", kind, steps))
    return cases


# -- 8: journals --------------------------------------------------------------------------------
def _base_journal(work: Path, timeout_s: float) -> Path:
    """A real journal of a 5 s run, the material every damaged copy starts from."""
    path = work / "journal" / "base.sqlite"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(cli("run", TREE, *RUN_FAST, "--journal", str(path), "--out", str(path.parent / "base_out")),
                       capture_output=True, timeout=timeout_s, check=False)
    return path


def _copy(base: Path, p: Path) -> None:
    p.write_bytes(base.read_bytes())


def _corrupt(base: Path, p: Path, r: random.Random) -> None:
    data = bytearray(base.read_bytes())
    page = 4096 if len(data) >= 8192 else 512
    at = r.randrange(page, max(page + 1, len(data) - 256))
    data[at:at + 256] = r.randbytes(256)
    p.write_bytes(bytes(data))


def _random_sqlite(p: Path, r: random.Random) -> None:
    db = sqlite3.connect(p)
    db.execute("CREATE TABLE notes (id INTEGER PRIMARY KEY, body TEXT)")
    db.executemany("INSERT INTO notes (body) VALUES (?)", [(r.randbytes(20).hex(),) for _ in range(50)])
    db.commit()
    db.close()


def _read_only(base: Path, p: Path) -> None:
    _copy(base, p)
    p.chmod(0o444)


def _schema_edit(sql: str) -> Callable[[Path, Path, random.Random], None]:
    def make(base: Path, p: Path, r: random.Random) -> None:
        _copy(base, p)
        db = sqlite3.connect(p)
        db.execute(sql)
        db.commit()
        db.close()
    return make


#: kind -> (make, accepted by `journal PATH`, accepted by `run --resume --journal PATH`)
JOURNALS: dict[str, tuple[Callable[[Path, Path, random.Random], object], frozenset[int], frozenset[int]]] = {
    "an intact copy (control)": (lambda b, p, r: _copy(b, p), OK, VALID_RUN),
    "a random SQLite file": (lambda b, p, r: _random_sqlite(p, r), REFUSE, REFUSE),
    "truncated to half": (lambda b, p, r: p.write_bytes(b.read_bytes()[:len(b.read_bytes()) // 2]), REFUSE, REFUSE),
    "a corrupted page": (_corrupt, frozenset({0, 2}), MAY),
    # as root the permission bits do not bind, so a resumed run may write and finish
    "read-only (chmod 444)": (lambda b, p, r: _read_only(b, p), OK, frozenset({1, 2})),
    "missing file": (lambda b, p, r: None, REFUSE, MAY),
    "text, not SQLite": (lambda b, p, r: p.write_text("journal\n" * 100, encoding="utf-8"), REFUSE, REFUSE),
    "a directory": (lambda b, p, r: p.mkdir(), REFUSE, REFUSE),
    "attempts table dropped": (_schema_edit("DROP TABLE attempts"), REFUSE, REFUSE),
    "unknown schema version (user_version 999)": (_schema_edit("PRAGMA user_version = 999"), frozenset({0, 2}),
                                                  frozenset({1, 2})),
}


def journal_cases(r: random.Random, work: Path, n: int, timeout_s: float = 60.0) -> list[Case]:
    """Damaged journals through ``journal PATH`` and ``run --resume --journal PATH``."""
    base = _base_journal(work, timeout_s)
    kinds = list(JOURNALS)
    start = r.randrange(len(kinds))
    cases = []
    for i in range(n):
        d = _dir(work, "journal", i)
        kind = kinds[(start + i) % len(kinds)]
        make, listing, resume = JOURNALS[kind]
        j = d / "journal.sqlite"
        if base.exists():
            make(base, j, r)
        steps = (Step(cli("journal", str(j)), listing),
                 Step(cli("run", TREE, *RUN_FAST, "--resume", "--journal", str(j), "--out", str(d / "out")), resume))
        cases.append(Case("journal", kind, steps))
    return cases
