"""``screwdrive panel [HOST:]PORT``: attach to a running cell's panel from a terminal.

The same state and the same commands as the page, over the same HTTP API and checked by the same
rules (the token, the command header), so an action given here is journaled like one given on the
page: with who (``--who``, default the login name) and from where. Without an action it prints
the state once, or follows it (``--follow``) until the run ends.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import aiohttp

from screwdrive.executive.panel.bind import COMMAND_HEADER, TOKEN_HEADER, Bind, PanelError

TIMEOUT_S = 15.0


@dataclass(frozen=True)
class Reply:
    status: int
    body: dict[str, Any]


def _base(bind: Bind) -> str:
    return bind.url().rstrip("/")


def _headers(token: str) -> dict[str, str]:
    return {TOKEN_HEADER: token} if token else {}


def _unreachable(bind: Bind, exc: Exception) -> PanelError:
    return PanelError(f"no panel at {bind.host}:{bind.port} ({exc}); is a run started there with --panel?")


def _refusal(bind: Bind, status: int, body: dict[str, Any]) -> PanelError | None:
    if status in (401, 403):
        return PanelError(f"the panel at {bind.host}:{bind.port} refused: {body.get('message', status)}")
    return None


async def _json(response: aiohttp.ClientResponse) -> dict[str, Any]:
    try:
        body = await response.json(content_type=None)
    except (ValueError, aiohttp.ContentTypeError):
        return {"message": (await response.text())[:200]}
    return body if isinstance(body, dict) else {"message": str(body)}


async def _get_state(bind: Bind, token: str) -> dict[str, Any]:
    try:
        async with aiohttp.ClientSession(timeout=aiohttp.ClientTimeout(total=TIMEOUT_S)) as http, \
                http.get(_base(bind) + "/api/state", headers=_headers(token)) as r:
            body = await _json(r)
            refused = _refusal(bind, r.status, body)
            if refused is not None:
                raise refused
            return body
    except (aiohttp.ClientError, TimeoutError) as exc:
        raise _unreachable(bind, exc) from None


async def _post(bind: Bind, token: str, action: str, who: str, hole: str) -> Reply:
    headers = {**_headers(token), COMMAND_HEADER: "1"}
    try:
        async with aiohttp.ClientSession(timeout=aiohttp.ClientTimeout(total=TIMEOUT_S)) as http, \
                http.post(f"{_base(bind)}/api/{action}", json={"who": who, "hole": hole}, headers=headers) as r:
            body = await _json(r)
            refused = _refusal(bind, r.status, body)
            if refused is not None:
                raise refused
            return Reply(r.status, body)
    except (aiohttp.ClientError, TimeoutError) as exc:
        raise _unreachable(bind, exc) from None


async def _follow(bind: Bind, token: str, show: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    last: dict[str, Any] = {}
    try:
        async with aiohttp.ClientSession(timeout=aiohttp.ClientTimeout(total=None, sock_connect=TIMEOUT_S)) as http, \
                http.get(_base(bind) + "/api/events", headers=_headers(token)) as r:
            if r.status != 200:
                body = await _json(r)
                raise _refusal(bind, r.status, body) or PanelError(f"panel: {body.get('message', r.status)}")
            async for raw in r.content:
                line = raw.decode("utf-8", "replace").strip()
                if line.startswith("data: "):
                    last = json.loads(line[6:])
                    show(last)
    except (aiohttp.ClientError, TimeoutError) as exc:
        if not last:
            raise _unreachable(bind, exc) from None
    return last


def get_state(bind: Bind, token: str) -> dict[str, Any]:
    return asyncio.run(_get_state(bind, token))


def post(bind: Bind, token: str, action: str, who: str, hole: str = "") -> Reply:
    return asyncio.run(_post(bind, token, action, who, hole))


def follow(bind: Bind, token: str, show: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    return asyncio.run(_follow(bind, token, show))


def describe(state: dict[str, Any]) -> str:
    """The state in a few lines for a terminal."""
    run = state.get("run", "?")
    if run == "ended":
        ended = state.get("ended") or {}
        run = f"ended: {ended.get('outcome', '?')} — {ended.get('message', '')}"
    lines = [f"{state.get('variant', '?')}: {run}, tick {state.get('tick', 0)}, {state.get('time_s', 0.0):.1f} s, "
             f"phase: {state.get('phase') or '-'}"]
    safety = state.get("safety") or {}
    if safety.get("stopped"):
        lines.append(f"SAFETY STOP {safety.get('source', '')}: {safety.get('holding', '')}")
    for words in state.get("waiting_for") or []:
        lines.append(f"  working on: {words}")
    holes = state.get("holes") or []
    if holes:
        lines.append("  holes: " + ", ".join(f"{h['id']} {h['result']}" for h in holes))
    return "\n".join(lines)
