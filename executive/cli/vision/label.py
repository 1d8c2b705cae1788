"""``screwdrive label IMAGES_DIR --out DATASET``: the one-click label-propagation tool (Algorithm 2).

Class and split come from each file name (``screwdrive.dataset.labeling.PATTERN_HELP``). One click per
class, given as ``--click CLASS=X,Y`` (full-resolution pixels of the class's representative image)
or picked in a small page served on ``http://127.0.0.1:PORT/`` (the OpenCV build is headless): the
page shows each class's representative image downscaled by ``--scale``; the click is rescaled back
(Algorithm 2 steps 5-7). The click is then propagated to every image of its class (the station
cameras are static), the best mask's outer contour written as a YOLO segmentation label.

Exit codes: 0 every image labelled, 1 some images got no mask, 2 bad input (folder, names, clicks,
model files, port). Errors print as ``error: ...``, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import webbrowser
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import cv2
from screwdrive.dataset.labeling import (
    PATTERN_HELP,
    LabelingError,
    discover_images,
    make_segmenter,
    read_image,
    representatives,
    write_dataset,
)

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "label", help="one-click label propagation: images -> YOLO segmentation dataset",
        description="Label a folder of images for a YOLO segmentation trainer with one click per class "
                    f"(paper Appendix, Algorithm 2). File names: {PATTERN_HELP}.")
    p.add_argument("images", metavar="IMAGES_DIR", help="folder of images named <class>_<split>_<anything>.<ext>")
    p.add_argument("--out", required=True, metavar="DATASET", help="dataset folder to write (images/, labels/, "
                                                                   "data.yaml)")
    p.add_argument("--click", action="append", default=[], metavar="CLASS=X,Y",
                   help="the click for a class, in full-resolution pixels of its representative image "
                        "(repeat per class); classes without one are asked for in the web page")
    p.add_argument("--segmenter", choices=("grabcut", "sam2-onnx"), default="grabcut",
                   help="point-prompted segmenter (default grabcut: OpenCV, no weights)")
    p.add_argument("--sam2-encoder", default=None, metavar="ONNX", help="SAM2 image encoder ONNX (sam2-onnx)")
    p.add_argument("--sam2-decoder", default=None, metavar="ONNX", help="SAM2 mask decoder ONNX (sam2-onnx)")
    p.add_argument("--port", type=int, default=8765, help="port of the click page on 127.0.0.1 (0: any free)")
    p.add_argument("--scale", type=float, default=0.5, help="display scale of the click page (Algorithm 2's s)")
    p.add_argument("--timeout", type=float, default=0.0, help="give up waiting for clicks after this many "
                                                              "seconds (0: wait)")
    p.add_argument("--open-browser", action="store_true", help="open the click page in the default browser")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)
    return p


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


# ---------------------------------------------------------------------------------------------
# The click page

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


# ---------------------------------------------------------------------------------------------


def run(args) -> int:
    try:
        return _run(args)
    except LabelingError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return EXIT_BAD_INPUT


def _run(args) -> int:
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    items = discover_images(args.images)
    reps = representatives(items)
    clicks = parse_clicks(args.click)
    unknown = sorted(set(clicks) - set(reps))
    if unknown:
        raise LabelingError(f"--click for unknown class(es) {', '.join(unknown)}; classes found: {', '.join(reps)}")
    for cls, (x, y) in clicks.items():
        w, h = cv2.imread(str(reps[cls].path), cv2.IMREAD_UNCHANGED).shape[1::-1]
        if not (0 <= x < w and 0 <= y < h):
            raise LabelingError(f"--click {cls}={x:g},{y:g} lies outside its {w}x{h} representative image")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise LabelingError(f"--out {out} exists and is not a folder")
    segmenter = make_segmenter(args.segmenter, args.sam2_encoder, args.sam2_decoder)  # fail early on bad files
    counts = {}
    for it in items:
        counts.setdefault(it.cls, {}).setdefault(it.split, 0)
        counts[it.cls][it.split] += 1
    for cls, c in sorted(counts.items()):
        split_counts = ", ".join(f"{n} {s}" for s, n in sorted(c.items()))
        say(f"{cls}: {split_counts} (representative {reps[cls].path.name})")
    if any(c not in clicks for c in reps):
        srv = ClickServer(reps, clicks, args.scale, args.port).start()
        say(f"click once on each object at {srv.url} (waiting for {', '.join(srv.status()['missing'])})")
        if args.open_browser:
            webbrowser.open(srv.url)
        try:
            ok = srv.wait(args.timeout if args.timeout > 0 else None)
        finally:
            clicks = dict(srv.clicks)
            srv.close()
        if not ok:
            raise LabelingError(f"no click for {', '.join(c for c in reps if c not in clicks)} within "
                                f"{args.timeout:g} s")
    for cls in reps:
        say(f"click {cls}: ({clicks[cls][0]:.0f}, {clicks[cls][1]:.0f})")

    def progress(k, n, it, best):
        if not args.quiet and (k == n or k % 10 == 0):
            print(f"  {k}/{n} {it.path.name}: {best.variant}, score {best.score:.3f}", flush=True)

    rep = write_dataset(items, clicks, segmenter, out, progress)
    mapping = ", ".join(f"{i}={n}" for i, n in enumerate(rep.names))
    say(f"wrote {len(rep.written)} labels to {out} (data.yaml: {mapping})")
    for it, why in rep.failed:
        print(f"warning: {it.path.name}: {why}", file=sys.stderr)
    return EXIT_FAILED if rep.failed else EXIT_OK


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="screwdrive")
    sub = ap.add_subparsers(dest="command")
    add_parser(sub)
    args = ap.parse_args(["label", *(argv if argv is not None else sys.argv[1:])])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
