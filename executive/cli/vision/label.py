"""``screwdrive label IMAGES_DIR --out DATASET``: the one-click label-propagation tool (Algorithm 2).

Class and split come from each file name (``screwdrive.dataset.labeling.PATTERN_HELP``). One click per
class, given as ``--click CLASS=X,Y`` (full-resolution pixels of the class's representative image)
or picked in a small page served on ``http://127.0.0.1:PORT/`` (the OpenCV build is headless): the
page shows each class's representative image downscaled by ``--scale``; the click is rescaled back
(Algorithm 2 steps 5-7). The click is then propagated to every image of its class (the station
cameras are static), the best mask's outer contour written as a YOLO segmentation label.

Exit codes: 0 every image labelled, 1 some images got no mask, 2 bad input (folder, names, clicks,
model files, port), 130 Ctrl-C. Errors print as ``error: ...``, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
import webbrowser
from pathlib import Path

import cv2

from screwdrive.dataset.click_server import ClickServer, parse_clicks
from screwdrive.dataset.labeling import (
    PATTERN_HELP,
    LabelingError,
    discover_images,
    make_segmenter,
    representatives,
    write_dataset,
)
from screwdrive.executive.cli.args import non_negative_float, positive_float
from screwdrive.executive.cli.exit import Exit


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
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
    p.add_argument("--scale", type=positive_float, default=0.5,
                   help="display scale of the click page (Algorithm 2's s)")
    p.add_argument("--timeout", type=non_negative_float, default=0.0, help="give up waiting for clicks after this many "
                                                              "seconds (0: wait)")
    p.add_argument("--open-browser", action="store_true", help="open the click page in the default browser")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)
    return p


# ---------------------------------------------------------------------------------------------


def run(args) -> int:
    try:
        return _run(args)
    except LabelingError as e:
        print(f"error: {e}", file=sys.stderr)
        return Exit.INVALID


def _run(args) -> int:
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    items = discover_images(args.images)
    reps = representatives(items)
    clicks = parse_clicks(args.click)
    unknown = sorted(set(clicks) - set(reps))
    if unknown:
        raise LabelingError(f"--click for unknown class(es) {', '.join(unknown)}; classes found: {', '.join(reps)}")
    for cls, (x, y) in clicks.items():
        rep_image = cv2.imread(str(reps[cls].path), cv2.IMREAD_UNCHANGED)
        if rep_image is None:
            raise LabelingError(f"cannot read the representative image {reps[cls].path} of {cls}")
        w, h = rep_image.shape[1::-1]
        if not (0 <= x < w and 0 <= y < h):
            raise LabelingError(f"--click {cls}={x:g},{y:g} lies outside its {w}x{h} representative image")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise LabelingError(f"--out {out} exists and is not a folder")
    segmenter = make_segmenter(args.segmenter, args.sam2_encoder, args.sam2_decoder)  # fail early on bad files
    counts: dict[str, dict[str, int]] = {}  # class -> split -> images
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
    return Exit.FAILED if rep.failed else Exit.OK
