"""The workstation link's wire protocol: framing, messages, the shared token, the limits.

Both ends (``client`` on the robot, ``server`` on the Raspberry Pi) speak it; nothing here opens
a socket of its own, so the format can be read and tested in one place.

Wire format (both directions): a 4-byte big-endian length, then that many bytes of UTF-8 JSON
(one object). Requests are at most ``MAX_REQUEST`` bytes, replies at most ``max_reply`` (images).

Request: ``{"v": 1, "id": n, "token": "<shared secret>", "op": "...", "args": {...}}``
Reply:   ``{"v": 1, "id": n, "ok": true, "result": {...}}`` or ``{"v": 1, "id": n, "ok": false,
"error": "<code>", "message": "..."}``.

Ops: ``ping``; ``status`` -> ``{lights, gripper_closed, cameras}``; ``capture {camera}`` ->
``{camera, timestamp, width, height, encoding, data}`` (base64 JPEG or PNG); ``set_lights {on}``.
A request with a wrong token, unparseable JSON, a bad length or an unknown op is refused with an
error reply, logged with the peer address, and never acted on; after a framing error the server
closes the connection (the stream can no longer be trusted). Every socket has a timeout.

A frame that does not decode is ``malformed`` whatever the reason: not UTF-8, not JSON, nested
deeper than ``MAX_DEPTH`` (checked before the parser sees it, since the parser recurses), a
string holding a lone surrogate (``"\\ud800"`` parses but is not text), a constant JSON does not
have (``NaN``), or a request whose ``token``/``op``/``args``/``id`` has the wrong type. A frame that
started must arrive whole within the receiver's deadline (``within_s``), not merely a byte at a
time within the socket timeout, or it is a ``timeout``. After ``unauthorized``, ``too_large``,
``malformed``, ``timeout`` or ``busy`` (every worker taken) the server closes the connection; a bad
argument of a well-formed request (``set_lights {on: "yes"}``) is ``malformed`` too but leaves it open.
"""

from __future__ import annotations

import base64
import hmac
import json
import re
import socket
import struct
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from screwdrive.spec.errors import UserError

VERSION = 1
MAX_REQUEST = 64 * 1024
MAX_REPLY = 32 * 1024 * 1024
MAX_DEPTH = 16  # messages nest three deep; the margin is for future ops, not for attackers
_HEADER = struct.Struct(">I")

# Error codes after which the server closes the connection: the client must not reuse its socket.
CLOSING_ERRORS = frozenset({"unauthorized", "too_large", "malformed", "timeout", "busy"})


class ProtocolError(Exception):
    """A frame that cannot be used: ``code`` is too_large, malformed, closed or timeout.

    ``started`` says whether any byte of the frame had arrived: a ``timeout`` without it is an
    idle connection, with it a peer too slow to finish its frame (or sending it a byte at a time).
    Caused by the peer or the network, never by the user's files, so not a ``UserError``."""

    def __init__(self, code: str, message: str, started: bool = False) -> None:
        super().__init__(message)
        self.code, self.message, self.started = code, message, started


class StationConfigError(UserError, ValueError):
    """A workstation setting the user must fix (no token, an unknown or ill-typed option).

    Still a ``ValueError``, so callers that caught the old ``ValueError`` keep working."""


def require_token(token: str | None, hint: str) -> str:
    """The shared secret, or a :class:`StationConfigError` saying where to set it: neither end
    may run without one, since the token is the link's only authentication."""
    if not token:
        raise StationConfigError(hint)
    return token


def token_matches(given: object, expected: str) -> bool:
    """Whether a request's token is the shared secret, compared in constant time so the reply's
    timing does not leak how much of a guess was right. Text that cannot be encoded (a lone
    surrogate) matches nothing rather than raising."""
    if not isinstance(given, str):
        return False
    try:
        return hmac.compare_digest(given.encode("utf-8"), expected.encode("utf-8"))
    except UnicodeEncodeError:
        return False


@dataclass(frozen=True)
class Request:
    """A request whose envelope has the types the protocol promises (see :func:`parse_request`)."""

    id: int | str | None
    token: str
    op: str
    args: dict[str, Any]


def parse_request(obj: dict[str, Any]) -> Request:
    """The request in a decoded frame, or ``ProtocolError("malformed")`` naming the field of the
    wrong type. A missing token is the empty string (refused as ``unauthorized``, not here)."""
    rid, token, op, args = obj.get("id"), obj.get("token", ""), obj.get("op"), obj.get("args")
    if rid is not None and (isinstance(rid, bool) or not isinstance(rid, int | str)):
        raise ProtocolError("malformed", f"id must be an integer or a string, not {type(rid).__name__}")
    if not isinstance(token, str):
        raise ProtocolError("malformed", f"token must be a string, not {type(token).__name__}")
    if not isinstance(op, str):
        raise ProtocolError("malformed", f"op must be a string, not {type(op).__name__}")
    if args is None:
        args = {}
    if not isinstance(args, dict):
        raise ProtocolError("malformed", f"args must be an object, not {type(args).__name__}")
    return Request(rid, token, op, args)


# -- messages ----------------------------------------------------------------------------------
def request(rid: int, token: str, op: str, args: dict | None = None) -> dict[str, Any]:
    return {"v": VERSION, "id": rid, "token": token, "op": op, "args": args or {}}


def ok_reply(rid: Any, result: dict[str, Any]) -> dict[str, Any]:
    return {"v": VERSION, "id": rid, "ok": True, "result": result}


def error_reply(rid: Any, code: str, message: str) -> dict[str, Any]:
    return {"v": VERSION, "id": rid, "ok": False, "error": code, "message": message}


# -- framing -----------------------------------------------------------------------------------
class _FrameClock:
    """The time one frame may take: nothing, until its first byte arrives (the socket's own
    timeout bounds that wait); then ``within_s`` for the whole of it, however it trickles in.
    Each ``recv`` gets only the time left, so a byte every few seconds cannot stretch it."""

    def __init__(self, sock: socket.socket, within_s: float | None) -> None:
        self.sock, self.within_s, self.idle_s = sock, within_s, sock.gettimeout()
        self.deadline: float | None = None
        self.got = 0

    def arm(self) -> None:
        if self.deadline is None:
            return
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise self.expired()
        self.sock.settimeout(left)

    def received(self, n: int) -> None:
        if self.deadline is None and self.within_s is not None:
            self.deadline = time.monotonic() + self.within_s
        self.got += n

    def expired(self) -> ProtocolError:
        if self.got == 0:
            return ProtocolError("timeout", f"no data within {self.idle_s} s")
        return ProtocolError("timeout", f"frame not complete within {self.within_s:g} s "
                                        f"({self.got} bytes received)", started=True)


def _recv_exact(clock: _FrameClock, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        clock.arm()
        try:
            chunk = clock.sock.recv(min(n - len(buf), 1 << 20))
        except TimeoutError:
            raise clock.expired() from None
        if not chunk:
            raise ProtocolError("closed", "connection closed by the peer", started=clock.got > 0)
        buf += chunk
        clock.received(len(chunk))
    return bytes(buf)


def send_frame(sock: socket.socket, obj: dict) -> None:
    body = json.dumps(obj, separators=(",", ":")).encode()
    sock.sendall(_HEADER.pack(len(body)) + body)


def recv_frame(sock: socket.socket, max_bytes: int, within_s: float | None = None) -> dict:
    """One frame as a JSON object; the length is checked before the body is read, so an
    oversized frame costs four bytes, not ``n``. With ``within_s``, a frame whose first byte has
    arrived must be complete that many seconds later (the socket's timeout is restored after)."""
    clock = _FrameClock(sock, within_s)
    try:
        (n,) = _HEADER.unpack(_recv_exact(clock, _HEADER.size))
        if n > max_bytes:
            raise ProtocolError("too_large", f"frame of {n} bytes exceeds the limit of {max_bytes}", started=True)
        body = _recv_exact(clock, n)
    finally:
        if within_s is not None:
            sock.settimeout(clock.idle_s)
    return decode_frame(body)


# A JSON string, escapes and all; the unrolled form never backtracks, even over a 30 MB image.
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)


def nesting_depth(body: bytes) -> int:
    """How deep the arrays and objects of a JSON text nest, brackets inside strings not counted.

    Cheap for every real message: a text with no more brackets than ``MAX_DEPTH`` cannot nest
    deeper, so only a bracket-heavy frame is scanned."""
    if body.count(b"[") + body.count(b"{") <= MAX_DEPTH:
        return body.count(b"[") + body.count(b"{")
    skeleton = np.frombuffer(_STRING.sub(b'""', body), np.uint8)
    step = np.isin(skeleton, (ord("["), ord("{"))).astype(np.int64) - np.isin(skeleton, (ord("]"), ord("}")))
    return int(np.cumsum(step).max(initial=0))


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def _has_surrogate(obj: Any) -> bool:
    """Whether a decoded value holds a string that is not text (a lone UTF-16 surrogate, which
    JSON's ``\\ud800`` escape can produce although the frame itself is valid UTF-8)."""
    if isinstance(obj, str):
        if obj.isascii():
            return False
        try:
            obj.encode("utf-8")
        except UnicodeEncodeError:
            return True
        return False
    if isinstance(obj, dict):
        return any(_has_surrogate(k) or _has_surrogate(v) for k, v in obj.items())
    if isinstance(obj, list):
        return any(_has_surrogate(v) for v in obj)
    return False


def decode_frame(body: bytes) -> dict:
    """A frame's body as a JSON object, or ``ProtocolError("malformed")`` saying why not.

    The depth is checked before ``json.loads``, whose recursion a few thousand ``[`` would
    exhaust; the recursion of the surrogate check is bounded by the same limit."""
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProtocolError("malformed", f"frame is not UTF-8 ({exc.reason} at byte {exc.start})") from None
    depth = nesting_depth(body)
    if depth > MAX_DEPTH:
        raise ProtocolError("malformed", f"frame nests {depth} levels deep, more than the limit of {MAX_DEPTH}")
    try:
        obj = json.loads(text, parse_constant=_reject_constant)
    except (ValueError, RecursionError):
        raise ProtocolError("malformed", f"frame is not UTF-8 JSON: {body[:40]!r}") from None
    if not isinstance(obj, dict):
        raise ProtocolError("malformed", "frame is not a JSON object")
    if _has_surrogate(obj):
        raise ProtocolError("malformed", "frame holds a string that is not text (a lone surrogate escape)")
    return obj


# -- images in capture replies -----------------------------------------------------------------
def encode_image(image: np.ndarray, encoding: str = "jpg", quality: int = 95) -> str:
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if encoding == "jpg" else []
    ok, buf = cv2.imencode("." + encoding, image, params)
    if not ok:
        raise ValueError(f"cannot encode image as {encoding}")
    return base64.b64encode(buf.tobytes()).decode("ascii")


def decode_image(data: str) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(base64.b64decode(data, validate=True), np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError("image data does not decode")
    return img
