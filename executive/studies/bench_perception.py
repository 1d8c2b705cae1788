"""``screwdrive bench perception``: the paper's perception against the project's default, same images.

Everything is measured in one run on seeded twin data (``screwdrive.devices.sim.render``):

- hole-centre error (px RMS) on rendered arm images (2448x2048) against the twin's truth;
- registration success on twin geometry: CAD holes projected through a random part pose, centres
  perturbed by the measured detection noise, holes dropped and extra blobs added, for
  (+-10 deg, clean), (+-10, 1 missing, 2 extra), (+-45, 1, 2), (+-180, 2, 3); the expected
  rotation (true + up to +-5 deg) is given as the prior; plus end-to-end success on the images;
- station tilt error on clean station renders (1920x1080), classical segmenter as the detector;
- ms per arm image and per station image on one core (``cv2.setNumThreads(1)``), and ONNX
  inference of the shipped station model (``trees/models/station_seg.onnx``, or ``--model``) on
  one thread, named in the output by its path and sha256, so a figure says which weights it timed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from screwdrive.executive.cli.args import seed as seed_arg

EXIT_OK = 0


def add_parser(bench_subparsers) -> argparse.ArgumentParser:
    """Register ``perception`` under ``screwdrive bench``."""
    p = bench_subparsers.add_parser(
        "perception", help="paper vs default perception on seeded twin images",
        description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=100, help="registration trials per case (default 100)")
    p.add_argument("--images", type=int, default=8, help="arm and station images rendered (default 8)")
    p.add_argument("--seed", type=seed_arg, default=1, help="seed of everything random (default 1)")
    p.add_argument("--part", default=None, help="part file (default: trees/parts/assembly_object_1.yaml)")
    p.add_argument("--model", default=None,
                   help="YOLO-seg ONNX model to time (default: the shipped trees/models/station_seg.onnx)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--looks", default=None, metavar="LOOKS",
                   help="robustness across the twin's looks instead: 'all' or a comma list; station "
                        "tilt (paper, default with the model, default without) and arm-image holes per look")
    p.add_argument("--worlds", default="6000:6012", metavar="A:B",
                   help="--looks: world seeds of the station images (both parts, both cameras each); "
                        "disjoint from training (0:140) and gate tuning (5000:5030)")
    p.set_defaults(func=run_bench)
    return p


# --------------------------------------------------------------------------------------- setup

def _arm_camera():
    from screwdrive.perception.geometry import CameraIntrinsics

    return CameraIntrinsics.from_sensor(2448, 2048, 3.45, 12.0)


def _station_camera():
    from screwdrive.perception.geometry import CameraIntrinsics

    return CameraIntrinsics(1360.0, 1360.0, 959.5, 539.5, 1920, 1080)


def _arm_pose(rng, rot_deg: float, tilt_deg: float = 2.0, z_m: float = 0.25):
    from scipy.spatial.transform import Rotation

    from screwdrive.perception.geometry import make_pose

    R = np.diag([1.0, -1.0, -1.0]) @ Rotation.from_euler(
        "xyz", [rng.uniform(-tilt_deg, tilt_deg), rng.uniform(-tilt_deg, tilt_deg), rot_deg], degrees=True).as_matrix()
    return make_pose(R, (rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005), z_m + rng.uniform(-0.003, 0.003)))


def _nominal_pose(rot_deg: float, z_m: float = 0.25):
    from scipy.spatial.transform import Rotation

    from screwdrive.perception.geometry import make_pose

    return make_pose(np.diag([1.0, -1.0, -1.0]) @ Rotation.from_euler("z", rot_deg, degrees=True).as_matrix(),
                     (0.0, 0.0, z_m))


# ------------------------------------------------------------------------------------ measures

def _hole_images(part, n, rng, methods):
    """Render n arm images; hole-centre errors, end-to-end registration and timing per method."""
    from screwdrive.devices.sim.render import ArmRenderOptions, render_arm_view
    from screwdrive.perception.holes import detect_holes
    from screwdrive.perception.registration import register_holes

    K = _arm_camera()
    res = {m: {"err": [], "found": 0, "truth": 0, "reg_ok": 0, "reg_err": [], "ms": [], "ms_detect": []}
           for m in methods}
    for i in range(n):
        rot = rng.uniform(-10, 10)
        T = _arm_pose(rng, rot)
        extra = ((rng.uniform(-40, 40), rng.uniform(-20, 20)),) if i % 2 else ()
        r = render_arm_view(part, T, K, rng, ArmRenderOptions(extra_blobs_mm=extra))
        truth = {h: np.array(c) for h, c in r.truth.hole_centres_px.items() if r.truth.visible[h]}
        prior_rot = rot + rng.uniform(-5, 5)
        for m in methods:
            t0 = time.perf_counter()
            d = detect_holes(r.image, part, m, K)
            t1 = time.perf_counter()
            reg = register_holes(d, part, m, prior_rot, K, _nominal_pose(prior_rot))
            t2 = time.perf_counter()
            res[m]["ms"].append((t2 - t0) * 1000)
            res[m]["ms_detect"].append((t1 - t0) * 1000)
            c = d.centres()
            for tc in truth.values():
                res[m]["truth"] += 1
                if len(c):
                    dd = np.hypot(*(c - tc).T)
                    if dd.min() < 5:
                        res[m]["found"] += 1
                        res[m]["err"].append(float(dd.min()))
            errs = [np.linalg.norm(reg.hole_px(h) - tc) for h, tc in truth.items()] if reg.status == "ok" else []
            ok = bool(errs) and max(errs) < r.truth.hole_radii_px[part.holes[0].id]  # inside the right hole
            if ok:
                res[m]["reg_err"].extend(errs)
            res[m]["reg_ok"] += int(ok)
    return res


def _registration_trials(part, trials, rng, rot_max, missing, extra, methods, noise_px=0.05):
    """Success rate on twin geometry (projected CAD holes, dropped holes, extra blobs)."""
    from screwdrive.perception.geometry import transform_points
    from screwdrive.perception.holes import HoleDetection, HoleDetections
    from screwdrive.perception.registration import register_holes

    K = _arm_camera()
    ok = dict.fromkeys(methods, 0)
    holes = part.holes_m()
    r_px = 35.0
    for _ in range(trials):
        rot = rng.uniform(-rot_max, rot_max)
        T = _arm_pose(rng, rot)
        truth = K.project(transform_points(T, holes))
        keep = rng.permutation(len(truth))[missing:]
        det = truth[keep] + rng.normal(0, noise_px, (len(keep), 2))
        # extra blobs on the part's face, not on top of a hole
        ex = []
        while len(ex) < extra:
            p = np.array([rng.uniform(-70, 70), rng.uniform(-45, 45), part.screw_surface_z_mm])
            if np.min(np.linalg.norm(part.holes_mm()[:, :2] - p[:2], axis=1)) > 8:
                ex.append(K.project(transform_points(T, p[None] / 1000.0))[0])
        pts = np.vstack([det] + ([np.array(ex)] if ex else []))
        pts = pts[rng.permutation(len(pts))]
        dets = HoleDetections([HoleDetection(u, v, r_px) for u, v in pts], (K.width, K.height), "twin", r_px)
        prior = rot + rng.uniform(-5, 5)
        for m in methods:
            reg = register_holes(dets, part, m, prior, K, _nominal_pose(prior))
            good = reg.status == "ok" and np.linalg.norm(reg.holes_px - truth, axis=1).max() < r_px  # right holes
            ok[m] += int(good)
    return {m: ok[m] / trials for m in methods}


def _station_images(part, n, rng, methods):
    from scipy.spatial.transform import Rotation

    from screwdrive.devices.sim.render import StationRenderOptions, render_station_view
    from screwdrive.perception.geometry import make_pose
    from screwdrive.perception.station import estimate_station_pose

    K = _station_camera()
    res = {m: {"err": [], "failed": 0, "ms": []} for m in methods}
    base = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    for _ in range(n):
        roll = rng.uniform(-3, 3)
        T = make_pose(base @ Rotation.from_euler("y", roll, degrees=True).as_matrix(),
                      (rng.uniform(-0.01, 0.01), rng.uniform(0.01, 0.04), 0.45))
        r = render_station_view(part, T, K, rng, StationRenderOptions(noise=False, jpeg_quality=None))
        for m in methods:
            t0 = time.perf_counter()
            est = estimate_station_pose(r.image, None, method=m, label=part.label)
            res[m]["ms"].append((time.perf_counter() - t0) * 1000)
            if est.status != "ok":
                res[m]["failed"] += 1
                continue
            res[m]["err"].append(est.tilt_deg - r.truth.tilt_deg)
    return res


def shipped_model() -> Path:
    """The station model the cell runs (trees/models/)."""
    from screwdrive.trees import trees_root

    return trees_root() / "models" / "station_seg.onnx"


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def station_render(part, rng) -> np.ndarray:
    """One station image of the twin (the model's input in a cycle), as ``_station_images`` renders them."""
    from scipy.spatial.transform import Rotation

    from screwdrive.devices.sim.render import StationRenderOptions, render_station_view
    from screwdrive.perception.geometry import make_pose

    base = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    T = make_pose(base @ Rotation.from_euler("y", rng.uniform(-3, 3), degrees=True).as_matrix(), (0.0, 0.02, 0.45))
    return render_station_view(part, T, _station_camera(), rng, StationRenderOptions()).image


def time_model(model: str | Path | None, image: np.ndarray, runs: int = 5) -> dict:
    """Median ms of one inference (and of a whole detection: letterbox, inference, decoding) of the
    model at ``model`` (the shipped one by default) on one thread, on ``image``; with the file's
    path, sha256 and input size, so the figure names the weights it timed."""
    from screwdrive.perception.detector import YoloSegDetector

    path = Path(model) if model is not None else shipped_model()
    det = YoloSegDetector(path, threads=1)
    img = image
    det.detect(img)  # the first run allocates
    inference, whole = [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        det.detect(img)
        whole.append((time.perf_counter() - t0) * 1000.0)
        inference.append(det.last_inference_ms)
    h, w = det.input_size
    return {"inference_ms": float(np.median(inference)), "detect_ms": float(np.median(whole)),
            "path": str(path), "sha256": sha256_of(path), "input": f"{w}x{h}",
            "shipped": model is None, "classes": det.nc}


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def run_bench(args) -> int:
    """Run every measurement and print the table (or JSON)."""
    import cv2

    from screwdrive.perception.part import load_part

    if getattr(args, "looks", None):
        return run_looks_bench(args)

    try:
        cv2.setNumThreads(1)
        from screwdrive.trees import trees_root

        part_path = args.part or str(trees_root() / "parts" / "assembly_object_1.yaml")
        part = load_part(part_path)
        rng = np.random.default_rng(args.seed)
        methods = ("paper", "default")
        t_start = time.perf_counter()
        holes = _hole_images(part, args.images, rng, methods)
        cases = [("+-10 deg, clean", 10, 0, 0), ("+-10 deg, 1 missing, 2 extra", 10, 1, 2),
                 ("+-45 deg, 1 missing, 2 extra", 45, 1, 2), ("+-180 deg, 2 missing, 3 extra", 180, 2, 3)]
        reg = {name: _registration_trials(part, args.trials, np.random.default_rng(args.seed + k), rot, mi, ex,
                                          methods) for k, (name, rot, mi, ex) in enumerate(cases)}
        station = _station_images(part, args.images, rng, methods)
        try:
            timed = time_model(args.model, station_render(part, rng))
            onnx_ms = timed["inference_ms"]
            onnx_note = (f"{'shipped station model' if timed['shipped'] else 'model'} {timed['path']} "
                         f"(sha256 {timed['sha256']}, {timed['input']} input; "
                         f"{timed['detect_ms']:.1f} ms with letterbox + decoding)")
        except Exception as e:  # onnx missing or model unusable: report, don't fail the bench
            timed, onnx_ms, onnx_note = {}, float("nan"), f"not measured: {e}"
    except Exception as e:
        print(f"error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    rows = []

    def row(name, p, d, unit, target=""):
        ratio = p / d if d and np.isfinite(p) and np.isfinite(d) and d != 0 else float("nan")
        rows.append({"metric": name, "paper": p, "default": d, "paper/default": ratio, "unit": unit,
                     "target_default": target})

    row("hole centre error (rendered arm images)", _rms(holes["paper"]["err"]), _rms(holes["default"]["err"]),
        "px RMS", "<= 0.05")
    row("holes found (rendered)", holes["paper"]["found"] / max(holes["paper"]["truth"], 1),
        holes["default"]["found"] / max(holes["default"]["truth"], 1), "fraction")
    row("registration ok, rendered images (+-10 deg, half with 1 extra)",
        holes["paper"]["reg_ok"] / args.images, holes["default"]["reg_ok"] / args.images, "fraction")
    row("registered hole position error (rendered, when ok)", _rms(holes["paper"]["reg_err"]),
        _rms(holes["default"]["reg_err"]), "px RMS")
    for name, r in reg.items():
        row(f"registration ok, {name}", r["paper"], r["default"], "fraction",
            ">= 0.99" if "45" in name else "")
    row("station tilt error (clean renders)", _rms(station["paper"]["err"]), _rms(station["default"]["err"]),
        "deg RMS", "<= 0.02")
    row("station failures", station["paper"]["failed"], station["default"]["failed"], "images")
    row("arm image: detect + register (1 core)", float(np.median(holes["paper"]["ms"])),
        float(np.median(holes["default"]["ms"])), "ms median", "<= 60")
    row("  of which hole detection", float(np.median(holes["paper"]["ms_detect"])),
        float(np.median(holes["default"]["ms_detect"])), "ms median")
    row("station image, classical segmenter + edges (1 core)", float(np.median(station["paper"]["ms"])),
        float(np.median(station["default"]["ms"])), "ms median", "<= 30")
    out = {"seed": args.seed, "trials": args.trials, "images": args.images, "part": part.name, "rows": rows,
           "onnx_inference_ms": onnx_ms, "onnx_model": onnx_note, "onnx": timed,
           "registration_trials": "twin geometry: CAD holes projected through random poses (tilt +-2 deg), "
                                  "0.05 px centre noise, extra blobs on the face; prior = true rotation +-5 deg",
           "elapsed_s": time.perf_counter() - t_start}
    if args.json:
        print(json.dumps(out, indent=1))
        return EXIT_OK
    print(f"perception bench: part {part.name}, seed {args.seed}, {args.images} images, "
          f"{args.trials} registration trials per case")
    w = max(len(r["metric"]) for r in rows)
    print(f"{'metric':<{w}}  {'paper':>9}  {'default':>9}  {'ratio':>7}  {'unit':<10} target(default)")
    for r in rows:
        print(f"{r['metric']:<{w}}  {r['paper']:>9.4g}  {r['default']:>9.4g}  {r['paper/default']:>7.3g}  "
              f"{r['unit']:<10} {r['target_default']}")
    print(f"ONNX inference (1 thread): {onnx_ms:.1f} ms, {onnx_note}")
    print(f"registration trials: {out['registration_trials']}")
    print(f"elapsed {out['elapsed_s']:.1f} s")
    return EXIT_OK


# ------------------------------------------------------------------------------- across looks

STATION_METHODS = ("paper", "default", "default_classical")  # paper and default use the model
TILT_OK_DEG = 0.05  # an estimate within this of the truth is a success
WRONG_DEG = 0.5  # an "ok" farther than this from the truth is a confident wrong answer


def station_look_rows(looks, worlds: range, detector, parts=("assembly_object_1", "assembly_object_2"),
                      progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Station images of each look (world seeds ``worlds``, both parts, both cameras, captured as the
    cycle captures them) through the paper's method (the model's box), the default method with the
    model and without one; one row per image and method, with the error against the twin's truth.
    ``progress(done, total)`` is called after each world's images."""
    from screwdrive.dataset.train import twin_station_frames
    from screwdrive.devices.cell import default_cell_path, read_cell_file
    from screwdrive.perception.part import load_part
    from screwdrive.perception.station import estimate_for_camera
    from screwdrive.trees import trees_root

    cal = read_cell_file(default_cell_path()).calibration
    rows = []
    done, total = 0, len(parts) * len(looks) * len(worlds)
    for pn in parts:
        part = load_part(trees_root() / "parts" / f"{pn}.yaml")
        for look in looks:
            for seed in worlds:
                for cam, image, truth in twin_station_frames(seed, pn, True, look):
                    for m in STATION_METHODS:
                        t0 = time.perf_counter()
                        est = estimate_for_camera(image, cal, cam, part, None if m == "default_classical" else detector,
                                                  "paper" if m == "paper" else "default")
                        err = float(est.tilt_deg - truth.tilt_deg) if np.isfinite(est.tilt_deg) else float("nan")
                        rows.append({"look": look, "part": pn, "seed": seed, "camera": cam, "method": m,
                                     "status": est.status, "error_deg": err, "message": est.message,
                                     "ms": (time.perf_counter() - t0) * 1000.0})
                done += 1
                if progress is not None:
                    progress(done, total)
    return rows


def summarise_station(rows: list[dict]) -> dict:
    """Per (look, method): success ratio (ok and within TILT_OK_DEG), ok ratio, confident wrong
    answers (ok and off by more than WRONG_DEG), mean and 95th-percentile |error| of the ok ones."""
    out: dict = {}
    for r in rows:
        out.setdefault(r["look"], {}).setdefault(r["method"], []).append(r)
    summary: dict = {}
    for look, per in out.items():
        summary[look] = {}
        for m, rs in per.items():
            ok = [r for r in rs if r["status"] == "ok"]
            e = np.abs([r["error_deg"] for r in ok]) if ok else np.zeros(0)
            summary[look][m] = {
                "images": len(rs), "ok": len(ok) / len(rs),
                "within_0.05": float(np.sum(e <= TILT_OK_DEG)) / len(rs),
                "confident_wrong": int(np.sum(e > WRONG_DEG)),
                "mean_abs_error_deg": float(e.mean()) if len(e) else float("nan"),
                "p95_abs_error_deg": float(np.percentile(e, 95)) if len(e) else float("nan"),
                "suspect": sum(r["status"] == "suspect" for r in rs),
                "failed": sum(r["status"] == "failed" for r in rs),
            }
    return summary


def arm_look_rows(looks, n: int, seed: int, part_name: str = "assembly_object_1") -> list[dict]:
    """Arm images of each look (n per look, +-10 deg, half with an extra blob), the default method with
    the rotation prior (true +-5 deg): the largest CAD-hole error against the truth per image."""
    from screwdrive.devices.sim.looks import get_look
    from screwdrive.devices.sim.render import ArmLook, ArmRenderOptions, lens_intrinsics, render_arm_view
    from screwdrive.perception.holes import detect_holes
    from screwdrive.perception.part import load_part
    from screwdrive.perception.registration import register_holes
    from screwdrive.trees import trees_root

    part = load_part(trees_root() / "parts" / f"{part_name}.yaml")
    K = _arm_camera()
    rows = []
    for look_name in looks:
        look = get_look(look_name)
        rng = np.random.default_rng([seed, sum(map(ord, look_name))])
        lens = lens_intrinsics(K, look.arm_dist)
        for i in range(n):
            rot = rng.uniform(-10, 10)
            T = _arm_pose(rng, rot)
            extra = ((rng.uniform(-40, 40), rng.uniform(-20, 20)),) if i % 2 else ()
            opts = ArmRenderOptions(extra_blobs_mm=extra, look=ArmLook.from_look(look))
            r = render_arm_view(part, T, lens, rng, opts)
            truth = {h: np.array(c) for h, c in r.truth.hole_centres_px.items() if r.truth.visible[h]}
            prior = rot + rng.uniform(-5, 5)
            d = detect_holes(r.image, part, "default", K)
            reg = register_holes(d, part, "default", prior, K, _nominal_pose(prior)) if len(d) else None
            if reg is not None and reg.status == "ok":
                worst = max(float(np.linalg.norm(reg.hole_px(h) - tc)) for h, tc in truth.items())
            else:
                worst = float("nan")
            rows.append({"look": look_name, "status": reg.status if reg is not None else "failed",
                         "max_hole_error_px": worst})
    return rows


def run_looks_bench(args) -> int:
    """``bench perception --looks``: station tilt and arm holes per look, in one run."""
    import cv2

    from screwdrive.dataset.train import HELD_OUT_LOOKS, parse_looks, parse_range
    from screwdrive.executive.studies.campaign import progress
    from screwdrive.perception.detector import YoloSegDetector
    from screwdrive.trees import trees_root

    try:
        cv2.setNumThreads(1)
        looks = parse_looks(args.looks)
        worlds = parse_range(args.worlds)
        model = args.model or str(trees_root() / "models" / "station_seg.onnx")
        detector = YoloSegDetector(model, threads=1)
        t0 = time.perf_counter()
        rows = station_look_rows(looks, worlds, detector,
                                 progress=lambda k, n: progress(k, n, t0, "station", sys.stderr))
        arm = arm_look_rows(looks, args.images, args.seed)
    except Exception as e:
        print(f"error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    summary = summarise_station(rows)
    arm_summary = {}
    for look in looks:
        rs = [r for r in arm if r["look"] == look]
        errs = np.array([r["max_hole_error_px"] for r in rs])
        arm_summary[look] = {"images": len(rs), "all_holes_within_1px": float(np.sum(errs < 1.0)) / len(rs),
                             "worst_px": float(np.nanmax(errs)) if np.isfinite(errs).any() else float("nan")}
    unseen = [lk for lk in looks if lk in HELD_OUT_LOOKS]
    pooled = {}
    for name, sel in (("all looks", looks), ("looks unseen in training", unseen)):
        sub = [r for r in rows if r["look"] in sel]
        if sub:
            pooled[name] = summarise_station([{**r, "look": name} for r in sub])[name]
    out = {"looks": list(looks), "held_out_looks": list(HELD_OUT_LOOKS), "worlds": args.worlds, "model": model,
           "station": summary, "station_pooled": pooled, "arm": arm_summary,
           "elapsed_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(out, indent=1))
        return EXIT_OK
    print(f"station tilt per look: worlds {args.worlds}, both parts and cameras; * = look held out of the model's "
          f"training; success = ok and within {TILT_OK_DEG} deg; wrong = ok but off by > {WRONG_DEG} deg")
    heading = f"{'success':>10}{'ok':>6}{'wrong':>6}{'mean|e|':>8}{'p95|e|':>8}"
    print(f"{'look':<26}" + "".join(f"  {m:>38}" for m in STATION_METHODS))
    print(f"{'':<26}" + "".join(f"  {heading}" for _ in STATION_METHODS))
    for look, per in [*summary.items(), *pooled.items()]:
        name = look + (" *" if look in HELD_OUT_LOOKS else "")
        cells = []
        for m in STATION_METHODS:
            v = per[m]
            cells.append(f"{v['within_0.05']:>10.3f}{v['ok']:>6.2f}{v['confident_wrong']:>6d}"
                         f"{v['mean_abs_error_deg']:>8.3f}{v['p95_abs_error_deg']:>8.3f}")
        print(f"{name:<26}" + "".join(f"  {c}" for c in cells))
    print(f"arm images (default, {args.images} per look): every CAD hole within 1 px")
    for look, v in arm_summary.items():
        print(f"  {look + (' *' if look in HELD_OUT_LOOKS else ''):<24} {v['all_holes_within_1px']:.3f}  "
              f"worst {v['worst_px']:.2f} px")
    print(f"elapsed {out['elapsed_s']:.1f} s")
    return EXIT_OK
