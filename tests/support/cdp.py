"""A small Chrome DevTools Protocol driver for the browser tests: Debian's headless Chromium,
started on a free debugging port, driven over its websocket (``websocket-client``).

    with Browser.launch(tmp_path) as browser:
        browser.navigate("http://127.0.0.1:8000/")
        browser.type_into("#who", "ann")
        browser.click("#pause")                    # real mouse events at the element's centre
        browser.screenshot(tmp_path / "page.png")

Every wait is bounded; a browser that is missing makes :func:`chromium` return None, so a test can
skip with a reason (CI installs it: ``.ci/run``).
"""

from __future__ import annotations

import base64
import contextlib
import itertools
import json
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any

import websocket

CANDIDATES = ("chromium", "chromium-browser", "google-chrome")


def chromium() -> str | None:
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


class CDPError(RuntimeError):
    pass


class Browser:
    def __init__(self, proc: subprocess.Popen, ws: websocket.WebSocket) -> None:
        self.proc, self.ws = proc, ws
        self._ids = itertools.count(1)

    @classmethod
    def launch(cls, profile: Path, *, width: int = 1400, height: int = 1100, timeout_s: float = 30.0) -> Browser:
        exe = chromium()
        if exe is None:
            raise CDPError("no chromium on PATH (apt-get install chromium)")
        profile.mkdir(parents=True, exist_ok=True)
        # --no-sandbox: CI runs as root, where Chromium's sandbox refuses to start
        args = [exe, "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--no-first-run", "--no-default-browser-check", "--disable-extensions",
                "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
                f"--user-data-dir={profile}", f"--window-size={width},{height}", "about:blank"]
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            port = _debug_port(profile / "DevToolsActivePort", proc, timeout_s)
            target = _page_target(port, timeout_s)
            ws = websocket.create_connection(target, timeout=timeout_s, suppress_origin=True)
        except BaseException:
            proc.kill()
            proc.wait(10)
            raise
        browser = cls(proc, ws)
        browser.call("Page.enable")
        browser.call("Runtime.enable")
        browser.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
                     mobile=False)
        return browser

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        with contextlib.suppress(Exception):  # it may be gone already
            self.call("Browser.close")
        try:
            self.ws.close()
        finally:
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)

    # -- protocol ---------------------------------------------------------------------------
    def call(self, method: str, **params: Any) -> dict[str, Any]:
        msg_id = next(self._ids)
        self.ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv())
            if message.get("id") != msg_id:
                continue  # an event
            if "error" in message:
                raise CDPError(f"{method}: {message['error']}")
            return message.get("result", {})

    def evaluate(self, expression: str) -> Any:
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise CDPError(f"{expression}: {result['exceptionDetails'].get('text')}")
        return result.get("result", {}).get("value")

    # -- what a person does -----------------------------------------------------------------
    def navigate(self, url: str, timeout_s: float = 20.0) -> None:
        self.call("Page.navigate", url=url)
        self.wait_for("document.readyState === 'complete'", timeout_s)

    def wait_for(self, expression: str, timeout_s: float = 20.0) -> Any:
        """Poll ``expression`` until it is truthy; its value."""
        deadline = time.monotonic() + timeout_s
        value = None
        while time.monotonic() < deadline:
            try:
                value = self.evaluate(expression)
            except CDPError:
                value = None
            if value:
                return value
            time.sleep(0.1)
        raise AssertionError(f"still not true after {timeout_s} s: {expression} (last: {value!r})")

    def _centre(self, selector: str) -> tuple[float, float]:
        box = self.evaluate(
            f"(() => {{ const e = document.querySelector({json.dumps(selector)}); if (!e) return null;"
            " e.scrollIntoView({block: 'center'}); const r = e.getBoundingClientRect();"
            " return [r.left + r.width / 2, r.top + r.height / 2, e.disabled || false]; })()")
        if box is None:
            raise CDPError(f"no element {selector}")
        if box[2]:
            raise CDPError(f"{selector} is disabled")
        return float(box[0]), float(box[1])

    def click(self, selector: str) -> None:
        """A real left click (mouse pressed and released) at the element's centre."""
        x, y = self._centre(selector)
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            extra = {"button": "left", "clickCount": 1} if kind != "mouseMoved" else {}
            self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, **extra)

    def type_into(self, selector: str, text: str) -> None:
        self.click(selector)
        self.call("Input.insertText", text=text)
        self.evaluate(f"document.querySelector({json.dumps(selector)}).dispatchEvent(new Event('change'))")

    def text(self, selector: str) -> str:
        return str(self.evaluate(f"document.querySelector({json.dumps(selector)})?.textContent ?? ''"))

    def screenshot(self, path: Path) -> Path:
        data = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=True)["data"]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data))
        return path


def _debug_port(active: Path, proc: subprocess.Popen, timeout_s: float) -> int:
    """Chromium writes the port it chose (``--remote-debugging-port=0``) to DevToolsActivePort."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise CDPError(f"chromium exited with {proc.returncode} before it listened")
        if active.is_file():
            lines = active.read_text().split()
            if lines and lines[0].isdigit():
                return int(lines[0])
        time.sleep(0.05)
    raise CDPError(f"chromium wrote no {active.name} within {timeout_s} s")


def _page_target(port: int, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                targets = json.load(r)
            pages = [t for t in targets if t.get("type") == "page" and t.get("webSocketDebuggerUrl")]
            if pages:
                return str(pages[0]["webSocketDebuggerUrl"])
        except OSError:
            pass
        time.sleep(0.1)
    raise CDPError(f"no page target on the debugging port {port}")
