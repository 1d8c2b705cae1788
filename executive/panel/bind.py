"""Where the panel listens and who may use it.

Loopback (127.0.0.0/8, ::1, ``localhost``) is the default and needs no token: only a person on
the cell's own computer reaches it. Any other bind is reachable from the network, so it needs a
token (given, or generated and printed), checked on every request. Every request is also checked
against two browser attacks a loopback server is open to: a page elsewhere posting to it
(cross-site requests: a command must come with the panel's own header and a same-origin
``Origin``) and a name that resolves to 127.0.0.1 (DNS rebinding: on loopback the ``Host`` must be
a loopback name).
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from collections.abc import Mapping
from dataclasses import dataclass

from screwdrive.spec.errors import UserError

DEFAULT_HOST = "127.0.0.1"
#: the header every command carries: a cross-site form or fetch cannot send it without the
#: server's consent (CORS), and this server consents to none
COMMAND_HEADER = "X-Screwdrive-Panel"
TOKEN_HEADER = "X-Panel-Token"
LOOPBACK_NAMES = ("localhost",)


class PanelError(UserError):
    """A bad panel address or token option (exit 2)."""


@dataclass(frozen=True)
class Bind:
    host: str
    port: int

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)

    def url(self, token: str = "") -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else ("[::1]" if self.host == "::" else self.host)
        host = f"[{host}]" if ":" in host and not host.startswith("[") else host
        return f"http://{host}:{self.port}/" + (f"?token={token}" if token else "")


def is_loopback(host: str) -> bool:
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_bind(text: str, what: str = "--panel") -> Bind:
    """``PORT``, ``HOST:PORT`` or ``[V6]:PORT``; the host defaults to loopback."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = DEFAULT_HOST, text
    host = host.strip()
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host:
        host = DEFAULT_HOST
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise PanelError(f"{what} {text}: expected [HOST:]PORT with PORT a number 0-65535")
    if ":" in host and not _is_ip(host):
        raise PanelError(f"{what} {text}: an IPv6 address goes in brackets: [::1]:{port_text}")
    return Bind(host, int(port_text))


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        return False


def panel_token(bind: Bind, given: str | None) -> tuple[str, bool]:
    """The token requests must carry ('' = none needed) and whether it was generated here.
    Loopback needs none unless one is given; any other bind gets the given one or a new one."""
    if given is not None:
        if not token_ok(given):
            raise PanelError(TOKEN_RULE)
        return given, False
    if bind.loopback:
        return "", False
    return secrets.token_urlsafe(18), True


TOKEN_RULE = "a panel token has at least 8 printable characters and no spaces"


def token_ok(token: str) -> bool:
    return len(token) >= 8 and token.isprintable() and " " not in token


@dataclass(frozen=True)
class Verdict:
    ok: bool
    status: int = 200
    reason: str = ""


def check_request(*, method: str, headers: Mapping[str, str], query: Mapping[str, str], token: str,
                  bind: Bind) -> Verdict:
    """Whether a request may be served: the token (header or ``?token=``, compared in constant
    time), the ``Host`` of a loopback bind, and for a command its header and origin."""
    if token:
        given = headers.get(TOKEN_HEADER) or query.get("token") or ""
        if not hmac.compare_digest(given.encode(), token.encode()):
            return Verdict(False, 401, "this panel needs its token (?token=... in the address, or the "
                                       f"{TOKEN_HEADER} header)")
    host = headers.get("Host", "")
    if bind.loopback and not is_loopback(_host_name(host)):
        return Verdict(False, 403, f"Host {host!r} is not a loopback name (the panel listens on loopback only)")
    if method not in ("GET", "HEAD"):
        if headers.get(COMMAND_HEADER) != "1":
            return Verdict(False, 403, f"a command needs the {COMMAND_HEADER}: 1 header")
        origin = headers.get("Origin")
        if origin is not None and origin != f"http://{host}":
            return Verdict(False, 403, f"cross-origin command refused (Origin {origin})")
    return Verdict(True)


def _host_name(host_header: str) -> str:
    if host_header.startswith("["):
        return host_header[1:].split("]", 1)[0]
    return host_header.rsplit(":", 1)[0] if host_header.count(":") == 1 else host_header


def bind_arg(text: str) -> Bind:
    """argparse ``type=`` for ``--panel`` and ``screwdrive panel``: a bad address is a usage error."""
    import argparse

    try:
        return parse_bind(text)
    except PanelError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--panel ")) from None


def token_arg(text: str) -> str:
    """argparse ``type=`` for ``--panel-token``: refused before the run opens anything."""
    import argparse

    if not token_ok(text):
        raise argparse.ArgumentTypeError(TOKEN_RULE)
    return text
