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
"""

from __future__ import annotations

import base64
import hmac
import json
import socket
import struct
from typing import Any

import numpy as np

from screwdrive.spec.errors import UserError

VERSION = 1
MAX_REQUEST = 64 * 1024
MAX_REPLY = 32 * 1024 * 1024
_HEADER = struct.Struct(">I")

# Error codes after which the server closes the connection: the client must not reuse its socket.
CLOSING_ERRORS = frozenset({"unauthorized", "too_large", "malformed"})


class ProtocolError(Exception):
    """A frame that cannot be used: ``code`` is too_large, malformed, closed or timeout.

    Caused by the peer or the network, never by the user's files, so not a ``UserError``."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code, self.message = code, message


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
    timing does not leak how much of a guess was right."""
    return isinstance(given, str) and hmac.compare_digest(given.encode(), expected.encode())


# -- messages ----------------------------------------------------------------------------------
def request(rid: int, token: str, op: str, args: dict | None = None) -> dict[str, Any]:
    return {"v": VERSION, "id": rid, "token": token, "op": op, "args": args or {}}


def ok_reply(rid: Any, result: dict[str, Any]) -> dict[str, Any]:
    return {"v": VERSION, "id": rid, "ok": True, "result": result}


def error_reply(rid: Any, code: str, message: str) -> dict[str, Any]:
    return {"v": VERSION, "id": rid, "ok": False, "error": code, "message": message}


# -- framing -----------------------------------------------------------------------------------
def _recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        try:
            chunk = sock.recv(min(n - len(buf), 1 << 20))
        except TimeoutError:
            raise ProtocolError("timeout", f"no data within {sock.gettimeout()} s") from None
        if not chunk:
            raise ProtocolError("closed", "connection closed by the peer")
        buf += chunk
    return bytes(buf)


def send_frame(sock: socket.socket, obj: dict) -> None:
    body = json.dumps(obj, separators=(",", ":")).encode()
    sock.sendall(_HEADER.pack(len(body)) + body)


def recv_frame(sock: socket.socket, max_bytes: int) -> dict:
    """One frame as a JSON object; the length is checked before the body is read, so an
    oversized frame costs four bytes, not ``n``."""
    (n,) = _HEADER.unpack(_recv_exact(sock, _HEADER.size))
    if n > max_bytes:
        raise ProtocolError("too_large", f"frame of {n} bytes exceeds the limit of {max_bytes}")
    body = _recv_exact(sock, n)
    try:
        obj = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise ProtocolError("malformed", f"frame is not UTF-8 JSON: {body[:40]!r}") from None
    if not isinstance(obj, dict):
        raise ProtocolError("malformed", "frame is not a JSON object")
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
