"""Perception is bounded in time and memory: noise fails fast, a decompression bomb is never decoded.

The wall-time assertions are hang guards with generous slack, not benchmarks: the old hole
search took over ten seconds on uniform noise (minutes on slower machines).
"""

from __future__ import annotations

import os
import resource
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from screwdrive.perception.holes import HoleSettings, detect_holes
from screwdrive.perception.image_limits import ImageTooLarge, check_image_file, image_size
from screwdrive.perception.part import load_part
from screwdrive.trees import trees_root
from tests.support.synth import hole_plate, pattern_to_image

PART = load_part(trees_root() / "parts/assembly_object_1.yaml")


def _noise(shape=(1200, 1920)) -> np.ndarray:
    return np.random.default_rng(3).integers(0, 256, shape, dtype=np.uint8)


@pytest.mark.parametrize("method", ["default", "paper"])
def test_uniform_noise_fails_fast_with_a_reason(method):
    start = time.monotonic()
    d = detect_holes(_noise(), PART, method)
    assert time.monotonic() - start < 3.0
    assert d.status != "ok" and len(d) == 0
    assert "image too noisy" in d.message


def test_too_many_circles_are_not_refined():
    """A grid of 15x15 discs: the edges are few, the circles many more than any part has holes."""
    uu, vv = np.meshgrid(np.arange(15) * 70.0 + 100, np.arange(15) * 60.0 + 80)
    img = hole_plate(1224, 1024, np.column_stack([uu.ravel(), vv.ravel()]), 12.0, np.random.default_rng(0))
    d = detect_holes(img, PART, "default", expected_radius_px=12.0)
    assert d.status == "failed" and len(d) == 0
    assert "too many candidate circles" in d.message and "> 40): image too noisy" in d.message


def test_a_spent_time_budget_returns_failed_not_late_holes():
    c = pattern_to_image(PART.holes_mm()[:, :2], 6.0, 10.0, (612, 512))
    img = hole_plate(1224, 1024, c, 15.3, np.random.default_rng(1))
    assert detect_holes(img, PART, "default").status == "ok"
    d = detect_holes(img, PART, "default", settings=HoleSettings(time_budget_s=1e-9))
    assert d.status == "failed" and "time budget" in d.message


def test_perceive_holes_on_noise_exits_1_quickly(tmp_path, capsys):
    from tests.perception.test_cli import _run

    p = tmp_path / "noise.png"
    cv2.imwrite(str(p), np.dstack([_noise()] * 3))
    start = time.monotonic()
    rc, out, _ = _run(["perceive", "holes", str(p), "--part", str(trees_root() / "parts/assembly_object_1.yaml"),
                       "--json"], capsys)
    assert time.monotonic() - start < 3.0
    assert rc == 1 and '"status": "failed"' in out and "image too noisy" in out


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _bomb_png(path: Path, width: int = 30_000, height: int = 30_000) -> None:
    """A valid PNG header declaring ``width`` x ``height`` 8-bit RGB (2.7 GB decoded) with a tiny
    IDAT: a few rows of zeros, compressed. Nothing needs the rest: a decoder allocates first."""
    rows = zlib.compress(b"\x00" * (1 + 3 * width) * 16, 9)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", rows) + _chunk(b"IEND", b""))


def _limit_memory() -> None:
    limit = 1536 << 20  # 1.5 GB of address space: the interpreter and cv2 fit, the decoded bomb does not
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def test_a_decompression_bomb_is_refused_from_its_header(tmp_path):
    bomb = tmp_path / "bomb.png"
    _bomb_png(bomb)
    assert bomb.stat().st_size < 10_000
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    code = "import sys; from screwdrive.executive.cli.main import main; sys.exit(main(sys.argv[1:]))"
    r = subprocess.run([sys.executable, "-c", code, "perceive", "holes", str(bomb), "--part", "assembly_object_1"],
                       capture_output=True, text=True, preexec_fn=_limit_memory, env=env, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "is 30000x30000 px, more than the limit of" in r.stderr
    assert "Traceback" not in r.stderr


def test_image_size_reads_the_header_of_each_format(tmp_path):
    img = np.random.default_rng(0).integers(0, 255, (123, 457, 3), dtype=np.uint8)
    for ext in ("png", "jpg", "bmp", "tiff", "webp", "ppm"):
        p = tmp_path / f"t.{ext}"
        assert cv2.imwrite(str(p), img)
        size = image_size(p)
        assert size is not None and (size.width, size.height) == (457, 123), ext
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image at all")
    assert image_size(junk) is None
    with pytest.raises(ImageTooLarge, match="not an image"):
        check_image_file(junk)


def test_a_huge_jpeg_header_is_refused(tmp_path):
    sof = struct.pack(">HBHHB", 11, 8, 40_000, 40_000, 1) + b"\x01\x11\x00"
    p = tmp_path / "huge.jpg"
    p.write_bytes(b"\xff\xd8" + b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00" + b"\x00" * 9 + b"\xff\xc0" + sof)
    with pytest.raises(ImageTooLarge, match="is 40000x40000 px, more than the limit of 50,000,000 px"):
        check_image_file(p)
