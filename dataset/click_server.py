"""The label tool's click page: one click per class on each class's representative image.

Serves the representative images downscaled by ``scale`` on 127.0.0.1 only (the OpenCV build is
headless, so a browser is the window) and collects the clicks back in full-resolution pixels
(paper Appendix, Algorithm 2 steps 5-7).
"""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2

from screwdrive.dataset.labeling import LabelingError, read_image


def parse_clicks(specs: list[str]) -> dict[str, tuple[float, float]]:
    out = {}
    for s in specs:
        cls, sep, xy = s.rpartition("=")
        parts = xy.split(",")
        if not sep or not cls or len(parts) != 2:
            raise LabelingError(f"bad --click {s!r}: expected CLASS=X,Y")
        try:
            out[cls] = (float(parts[0]), float(parts[1]))
        except ValueError:
            raise LabelingError(f"bad --click {s!r}: X and Y must be numbers") from None
    return out


PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>screwdrive label: one click per class</title>
<style>body{font-family:sans-serif;margin:1em}figure{display:inline-block;margin:.5em;vertical-align:top}
img{cursor:crosshair;border:1px solid #888}.done{color:#070}#msg{font-weight:bold}</style></head><body>
<h2>Click once on the object in each image</h2><p id="msg"></p><div id="classes"></div>
<script>
async function refresh(){const st=await (await fetch('/status')).json();
 document.getElementById('msg').textContent=st.done?'All classes clicked: labelling continues in the terminal. '
 +'You can close this page.':(st.missing.length+' class(es) to click: '+st.missing.join(', '));
 for(const c of st.classes){const e=document.getElementById('cap-'+c.name);
  if(e)e.textContent=c.name+(c.click?'  ✓ ('+c.click[0].toFixed(0)+', '+c.click[1].toFixed(0)+')':'');
  if(e&&c.click)e.className='done';}}
async function init(){const st=await (await fetch('/status')).json();const d=document.getElementById('classes');
 for(const c of st.classes){const f=document.createElement('figure');const im=document.createElement('img');
  im.src='/image/'+encodeURIComponent(c.name);im.onclick=async(ev)=>{const r=im.getBoundingClientRect();
   const x=(ev.clientX-r.left)*im.naturalWidth/r.width,y=(ev.clientY-r.top)*im.naturalHeight/r.height;
   await fetch('/click',{method:'POST',headers:{'Content-Type':'application/json'},
    body:JSON.stringify({cls:c.name,x:x,y:y})});refresh();};
  const cap=document.createElement('figcaption');cap.id='cap-'+c.name;cap.textContent=c.name;
  f.appendChild(im);f.appendChild(cap);d.appendChild(f);}refresh();}
init();
</script></body></html>"""


class ClickServer:
    """Serves the representative images (downscaled by ``scale``) and collects one click per class
    in full-resolution pixels (page pixels / scale). ``wait(timeout)`` returns when every class has
    a click. Bound to 127.0.0.1 only."""

    def __init__(self, reps: dict, clicks: dict[str, tuple[float, float]], scale: float = 0.5, port: int = 8765):
        if not 0.05 <= scale <= 1.0:
            raise LabelingError(f"--scale {scale} must lie in [0.05, 1]")
        self.scale = scale
        self.clicks = dict(clicks)
        self.sizes = {}
        self.jpegs = {}
        for cls, item in reps.items():
            img = read_image(item.path)
            h, w = img.shape[:2]
            self.sizes[cls] = (w, h)
            small = cv2.resize(img, (max(1, int(round(w * scale))), max(1, int(round(h * scale)))),
                               interpolation=cv2.INTER_AREA)
            ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 90])
            self.jpegs[cls] = buf.tobytes()
        self.done = threading.Event()
        self._check_done()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):  # quiet
                pass

            def _send(self, code: int, body: bytes, ctype: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self):
                from urllib.parse import unquote

                if self.path in ("/", "/index.html"):
                    self._send(200, PAGE.encode(), "text/html; charset=utf-8")
                elif self.path == "/status":
                    self._send(200, json.dumps(server.status()).encode(), "application/json")
                elif self.path.startswith("/image/") and unquote(self.path[7:]) in server.jpegs:
                    self._send(200, server.jpegs[unquote(self.path[7:])], "image/jpeg")
                else:
                    self._send(404, b"not found", "text/plain")

            def do_POST(self):
                if self.path != "/click":
                    self._send(404, b"not found", "text/plain")
                    return
                try:
                    n = int(self.headers.get("Content-Length", "0"))
                    data = json.loads(self.rfile.read(min(n, 10000)) or b"{}")
                    cls, x, y = str(data["cls"]), float(data["x"]), float(data["y"])
                    server.add_click(cls, x, y)
                except (KeyError, ValueError, TypeError, LabelingError) as e:
                    self._send(400, json.dumps({"error": str(e)}).encode(), "application/json")
                    return
                self._send(200, json.dumps(server.status()).encode(), "application/json")

        try:
            self.httpd = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        except OSError as e:
            raise LabelingError(f"cannot serve the click page on 127.0.0.1:{port}: {e}") from e
        self.port = self.httpd.server_address[1]
        self.url = f"http://127.0.0.1:{self.port}/"
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def add_click(self, cls: str, x_page: float, y_page: float) -> None:
        if cls not in self.sizes:
            raise LabelingError(f"unknown class {cls!r}")
        w, h = self.sizes[cls]
        x, y = x_page / self.scale, y_page / self.scale  # Algorithm 2 step 7: p <- p / s (page -> image)
        if not (0 <= x < w and 0 <= y < h):
            raise LabelingError(f"click ({x:.0f}, {y:.0f}) lies outside the {w}x{h} image")
        self.clicks[cls] = (x, y)
        self._check_done()

    def _check_done(self) -> None:
        if all(c in self.clicks for c in self.sizes):
            self.done.set()

    def status(self) -> dict:
        missing = [c for c in self.sizes if c not in self.clicks]
        return {"classes": [{"name": c, "size": self.sizes[c], "click": self.clicks.get(c)} for c in self.sizes],
                "missing": missing, "done": not missing, "scale": self.scale}

    def start(self) -> ClickServer:
        self._thread.start()
        return self

    def wait(self, timeout: float | None = None) -> bool:
        return self.done.wait(timeout)

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
