"""How large an image file is, read from its header before anything decodes it.

A compressed image says nothing about its decoded size: a few kilobytes of PNG can declare
30000x30000 pixels of zeros, and a decoder allocates all 2.7 GB of them before it reads the
first row. :func:`image_size` reads only the header (PNG ``IHDR``, JPEG ``SOFn``, BMP, TIFF's
first IFD, WebP, PNM) with plain file reads, so :func:`check_image_file` can refuse an image
over ``MAX_IMAGE_PIXELS`` without ever allocating it. A format whose header it cannot read is
refused too: an unknown size is not a small one.

``OPENCV_IO_MAX_IMAGE_PIXELS`` is set here as well (if unset), as a second fence for any other
reader in the process; OpenCV reads it once, when ``cv2`` is first imported, so it only takes
effect if this module is imported before ``cv2`` is.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from screwdrive.spec.errors import UserError

# 50 Mpx: ten times the arm camera's 5 Mpx, and at most 150 MB as 8-bit BGR.
MAX_IMAGE_PIXELS = 50_000_000
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))

_MAX_JPEG_SEGMENTS = 4096  # a JPEG's header is a handful of segments; this only bounds a hostile one
FORMATS = "PNG, JPEG, BMP, TIFF, WebP, PNM"


class ImageTooLarge(UserError, ValueError):
    """An image file whose header declares more pixels than the limit (or a size it cannot tell)."""


@dataclass(frozen=True)
class ImageSize:
    """The dimensions an image file declares, and the format they were read from."""

    width: int
    height: int
    format: str

    @property
    def pixels(self) -> int:
        return self.width * self.height


def image_size(path: str | Path) -> ImageSize | None:
    """The width and height ``path``'s header declares, or None if it is not a format read here
    (or its header is cut short). Reads at most a few kilobytes per header segment."""
    with open(path, "rb") as f:
        head = f.read(32)
        try:
            if head.startswith(b"\x89PNG\r\n\x1a\n"):
                return _png(head)
            if head.startswith(b"\xff\xd8"):
                return _jpeg(f)
            if head.startswith(b"BM"):
                return _bmp(head)
            if head[:4] in (b"II*\x00", b"MM\x00*"):
                return _tiff(f, "<" if head[:2] == b"II" else ">")
            if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
                return _webp(head)
            if len(head) >= 2 and head[:1] == b"P" and head[1:2] in b"123456":
                return _pnm(f)
        except (struct.error, ValueError, IndexError):
            return None  # a header cut short or garbled: its size is unknown
    return None


def check_image_file(path: str | Path, max_pixels: int = MAX_IMAGE_PIXELS) -> ImageSize:
    """The file's declared size if it is within ``max_pixels``; :class:`ImageTooLarge` if it is
    over, or if the size cannot be read from the header (then it is not decoded either)."""
    size = image_size(path)
    if size is None:
        raise ImageTooLarge(f"cannot read image {str(path)!r}: not an image, or not a format whose size can be "
                            f"read before decoding it ({FORMATS})")
    if size.pixels > max_pixels:
        raise ImageTooLarge(f"image {str(path)!r} is {size.width}x{size.height} px, more than the limit of "
                            f"{max_pixels:,} px")
    return size


def _png(head: bytes) -> ImageSize | None:
    # signature, then the IHDR chunk first of all: length, "IHDR", width, height (big-endian)
    if head[12:16] != b"IHDR":
        return None
    w, h = struct.unpack(">II", head[16:24])
    return ImageSize(w, h, "PNG")


_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})


def _jpeg(f: BinaryIO) -> ImageSize | None:
    """Walk the marker segments after SOI up to the first start-of-frame (or start-of-scan)."""
    f.seek(2)
    for _ in range(_MAX_JPEG_SEGMENTS):
        b = f.read(1)
        if b != b"\xff":
            return None
        marker = f.read(1)
        while marker == b"\xff":  # fill bytes
            marker = f.read(1)
        if not marker:
            return None
        m = marker[0]
        if m in (0x01, 0xD8) or 0xD0 <= m <= 0xD7:  # markers without a length
            continue
        if m in (0xD9, 0xDA):  # end of image, start of scan: no frame header before them
            return None
        (length,) = struct.unpack(">H", f.read(2))
        if length < 2:
            return None
        if m in _SOF:
            _precision, h, w = struct.unpack(">BHH", f.read(5))
            return ImageSize(w, h, "JPEG") if h > 0 else None  # height 0: set later by DNL, unknown here
        f.seek(length - 2, os.SEEK_CUR)
    return None


def _bmp(head: bytes) -> ImageSize | None:
    (dib,) = struct.unpack("<I", head[14:18])
    if dib == 12:  # BITMAPCOREHEADER: 16-bit sizes
        w, h = struct.unpack("<HH", head[18:22])
    else:
        w, h = struct.unpack("<ii", head[18:26])
    return ImageSize(abs(w), abs(h), "BMP")  # negative height: stored top-down


def _tiff(f: BinaryIO, e: str) -> ImageSize | None:
    f.seek(4)
    (ifd,) = struct.unpack(e + "I", f.read(4))
    f.seek(ifd)
    (n,) = struct.unpack(e + "H", f.read(2))
    dims: dict[int, int] = {}
    for _ in range(min(n, 512)):
        tag, typ, _count, raw = struct.unpack(e + "HHI4s", f.read(12))
        if tag in (256, 257):
            if typ == 3:
                dims[tag] = struct.unpack(e + "H", raw[:2])[0]
            elif typ == 4:
                dims[tag] = struct.unpack(e + "I", raw)[0]
    if 256 in dims and 257 in dims:
        return ImageSize(dims[256], dims[257], "TIFF")
    return None


def _webp(head: bytes) -> ImageSize | None:
    kind = head[12:16]
    if kind == b"VP8X":  # canvas size minus one, 24-bit little-endian
        w = int.from_bytes(head[24:27], "little") + 1
        h = int.from_bytes(head[27:30], "little") + 1
        return ImageSize(w, h, "WebP")
    if kind == b"VP8L" and head[20] == 0x2F:  # lossless: 14-bit sizes minus one after the signature
        bits = int.from_bytes(head[21:25], "little")
        return ImageSize((bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1, "WebP")
    if kind == b"VP8 " and head[23:26] == b"\x9d\x01\x2a":  # lossy: key frame start code, 14-bit sizes
        w, h = struct.unpack("<HH", head[26:30])
        return ImageSize(w & 0x3FFF, h & 0x3FFF, "WebP")
    return None


def _pnm(f: BinaryIO) -> ImageSize | None:
    """``P1``..``P6``: the magic, then width and height as decimal text (``#`` comments between)."""
    f.seek(2)
    fields: list[int] = []
    token = b""
    for _ in range(4096):
        c = f.read(1)
        if c == b"#":
            f.readline(4096)
            c = b" "
        if c and c.isdigit():
            token += c
            continue
        if token:
            fields.append(int(token))
            token = b""
            if len(fields) == 2:
                return ImageSize(fields[0], fields[1], "PNM")
        if not c or not c.isspace():
            return None
    return None
