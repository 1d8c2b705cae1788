"""The panel's HTTP server: aiohttp on its own thread and event loop, beside the runner's thread.

aiohttp (aio-libs) serves the page, its state as JSON and as server-sent events, the images and
the commands; the page itself is plain HTML and JavaScript from ``static/`` (no build step). Every
request passes :func:`~screwdrive.executive.panel.bind.check_request` first (the token, the
``Host`` of a loopback bind, and for commands their header and origin).

    GET  /                  the page            GET /api/state       the state as JSON
    GET  /api/events        state on change     GET /api/image/NAME  arm, station-c1, ... (JPEG)
    POST /api/ACTION        {"who": NAME, "hole": ID}: pause, resume, abort, acknowledge, retry, skip
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import json
import threading
from importlib import resources
from typing import Any

from aiohttp import web

from screwdrive.executive.panel.bind import Bind, PanelError, check_request
from screwdrive.executive.panel.control import ACTIONS, Answer, CommandError, PanelControl, command
from screwdrive.executive.panel.images import ImageCache
from screwdrive.executive.panel.state import PanelState

STATIC = ("index.html", "panel.js", "panel.css")
CONTENT_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css"}
ANSWER_WAIT_S = 10.0  # a command not applied by then is still queued (the run is connecting)
EVENTS_POLL_S = 0.2
HEARTBEAT_S = 10.0


def _static(name: str) -> bytes:
    return resources.files("screwdrive.executive.panel").joinpath("static", name).read_bytes()


class PanelServer:
    """One run's panel; :meth:`start` returns once it listens (or raises :class:`PanelError`)."""

    def __init__(self, bind: Bind, token: str, state: PanelState, control: PanelControl) -> None:
        self.bind, self.token, self.state, self.control = bind, token, state, control
        self.port = bind.port
        self.images = ImageCache()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._thread: threading.Thread | None = None
        self._closing = threading.Event()

    @property
    def url(self) -> str:
        return Bind(self.bind.host, self.port).url(self.token)

    # -- lifecycle (the runner's thread) ----------------------------------------------------------
    def start(self) -> None:
        ready: concurrent.futures.Future[None] = concurrent.futures.Future()
        self._thread = threading.Thread(target=self._serve, args=(ready,), name="screwdrive-panel", daemon=True)
        self._thread.start()
        ready.result(timeout=30)

    def stop(self, grace_s: float = 0.6) -> None:
        """Let the pages read the final state, then close every connection and the thread."""
        loop = self._loop
        if loop is None or self._thread is None:
            return
        self._closing.wait(grace_s)  # the event streams see "ended" within EVENTS_POLL_S
        self._closing.set()
        if self._runner is not None:
            with_timeout = asyncio.run_coroutine_threadsafe(self._runner.cleanup(), loop)
            with contextlib.suppress(Exception):  # shutting down: nothing left to serve
                with_timeout.result(timeout=5)
        loop.call_soon_threadsafe(loop.stop)
        self._thread.join(timeout=5)

    def _serve(self, ready: concurrent.futures.Future[None]) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._listen())
        except OSError as exc:
            ready.set_exception(PanelError(f"--panel {self.bind.host}:{self.bind.port}: cannot listen "
                                           f"({exc.strerror or exc})"))
            loop.close()
            return
        except BaseException as exc:  # noqa: BLE001 - handed to the thread that waits
            ready.set_exception(exc)
            loop.close()
            return
        ready.set_result(None)
        try:
            loop.run_forever()
        finally:
            loop.close()

    async def _listen(self) -> None:
        app = web.Application(middlewares=[self._guard])
        app.router.add_get("/", self._page)
        app.router.add_get("/static/{name}", self._asset)
        app.router.add_get("/api/state", self._state)
        app.router.add_get("/api/events", self._events)
        app.router.add_get("/api/image/{name}", self._image)
        app.router.add_post("/api/{action}", self._command)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.bind.host, self.bind.port)
        await site.start()
        addresses = self._runner.addresses
        if addresses:
            self.port = int(addresses[0][1])

    # -- handlers (the server's thread) ------------------------------------------------------------
    @web.middleware
    async def _guard(self, request: web.Request, handler: Any) -> web.StreamResponse:
        verdict = check_request(method=request.method, headers=request.headers, query=request.query,
                                token=self.token, bind=self.bind)
        if not verdict.ok:
            return web.json_response({"ok": False, "message": verdict.reason}, status=verdict.status)
        response = await handler(request)
        response.headers["Cache-Control"] = "no-store"
        response.headers["X-Frame-Options"] = "DENY"
        return response

    async def _page(self, request: web.Request) -> web.StreamResponse:
        return web.Response(body=_static("index.html"), content_type="text/html", charset="utf-8")

    async def _asset(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        if name not in STATIC:
            raise web.HTTPNotFound()
        suffix = name[name.rfind("."):]
        return web.Response(body=_static(name), content_type=CONTENT_TYPES[suffix], charset="utf-8")

    def _full_state(self) -> dict[str, Any]:
        out = self.state.snapshot()
        out["images"] = self.images.names(self.state.image_sources())
        return out

    async def _state(self, request: web.Request) -> web.StreamResponse:
        return web.json_response(self._full_state())

    async def _events(self, request: web.Request) -> web.StreamResponse:
        response = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-store"})
        await response.prepare(request)
        seen: tuple[Any, ...] = ()
        quiet = 0.0
        while not self._closing.is_set():
            # a pause changes no tick, so what the control says is part of the version
            version = (self.state.version, tuple(sorted(self.control.status().items())))
            if version != seen:
                seen, quiet = version, 0.0
                body = self._full_state()
                await response.write(f"data: {json.dumps(body)}\n\n".encode())
                if body.get("run") == "ended":
                    break
            elif quiet >= HEARTBEAT_S:
                quiet = 0.0
                await response.write(b": still here\n\n")
            await asyncio.sleep(EVENTS_POLL_S)
            quiet += EVENTS_POLL_S
        return response

    async def _image(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        data = await asyncio.get_running_loop().run_in_executor(None, self.images.get, name,
                                                                self.state.image_sources())
        if data is None:
            raise web.HTTPNotFound(text=f"no image {name!r} yet")
        return web.Response(body=data, content_type="image/jpeg")

    async def _command(self, request: web.Request) -> web.StreamResponse:
        action = request.match_info["action"]
        if action not in ACTIONS:
            return web.json_response({"ok": False, "message": f"unknown action {action!r}"}, status=404)
        try:
            body = await request.json() if request.can_read_body else {}
        except ValueError:
            return web.json_response({"ok": False, "message": "the body is not JSON"}, status=400)
        if not isinstance(body, dict):
            return web.json_response({"ok": False, "message": "the body must be a JSON object"}, status=400)
        try:
            cmd = command(action, body.get("who"), origin=request.remote or "", hole_id=body.get("hole"))
        except CommandError as exc:
            return web.json_response({"ok": False, "message": str(exc)}, status=400)
        future = self.control.submit(cmd)
        try:
            answer: Answer = await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(future)), ANSWER_WAIT_S)
        except TimeoutError:
            return web.json_response({"ok": True, "queued": True,
                                      "message": f"{action} queued: the run applies it before its next tick"},
                                     status=202)
        return web.json_response({"ok": answer.ok, "message": answer.message, "tick": answer.tick},
                                 status=200 if answer.ok else 409)
