"""Train the twin's station segmentation model and export it with the YOLOv8-seg ONNX signature.

    pip install torch==2.13.0          # the CPU build is enough; no Ultralytics code or weights
    nice -n 10 python -m screwdrive.dataset.train --out trees/models/station_seg.onnx \
        --train-seeds 0:140 --looks train --minutes 12 --threads 2 --seed 0

Steps, all reproducible from ``--seed`` and the seed ranges:

1. Dataset from the twin, through the same path the cycle uses (``screwdrive.devices.cell.load_cell`` per world
   seed, both station cameras captured by ``SimStationCamera``: true camera pose composed with the
   seeded part placement, gripper jaws, clutter, lights, noise, JPEG), for both parts
   (assembly_object_1 and assembly_object_2), each world in one of the twin's looks (``--looks``; by
   default all but ``HELD_OUT_LOOKS``, kept for evaluation). A fraction of worlds is captured with the LED panels
   off. Held-out test worlds come from a disjoint seed range.
2. A small conv network (~0.3 M parameters): stride-4 ... stride-32 backbone, a stride-16 dense
   anchor-free head (one prediction per cell: cx, cy, w, h in input pixels, sigmoided class scores,
   32 mask coefficients) and a stride-4 prototype branch (32 x 160 x 160), trained on 320x320 crops
   of the 640x640 letterboxed images (crop offsets on the 16-px grid, so the crops see exactly what
   the full image's cells see). Box targets are the truth box padded by ``BOX_PAD`` input px (half a
   prototype cell): the decoder crops the prototype mask to the box at prototype resolution, and a
   tight box would snap the mask's edge to the prototype grid (12 image px); mask targets are the
   truth mask's area coverage of each prototype cell, so the 0.5 level of the bilinearly upsampled
   mask falls within ~1 image px of the true edge.
3. Export (``torch.onnx.export``, opset 17, fixed 1x3x640x640) with Ultralytics-style metadata
   (``names``, ``stride``, ``task``, ``imgsz``), then ``python -m screwdrive.dataset.evaluate`` checks it with
   the product's own decoder (``screwdrive.perception.detector.YoloSegDetector``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from screwdrive.trees import trees_root

PARTS = ("assembly_object_1", "assembly_object_2")
INPUT = 640
STRIDE = 16
PROTO = 4
NM = 32
BOX_PAD = 2.0  # input px added to each side of the truth box (half a prototype cell)
W_PRIOR, H_PRIOR = 96.0, 32.0  # box size priors (input px) for the exp() regression


# ---------------------------------------------------------------------------------------------
# Twin dataset (no torch needed)


def _run_to(clock, job, step: float = 0.05):
    while job.poll().status == "running":
        clock.advance(step)
    return job.poll()


def twin_station_frames(seed: int, part_name: str, lights: bool = True, look: str = "paper"):
    """The two station frames the cycle would capture in world ``seed`` with ``part_name``, in the
    twin's ``look`` (devices/sim/looks.yaml): yields (camera, image BGR, StationTruth)."""
    from screwdrive.devices.cell import load_cell
    from screwdrive.devices.clock import VirtualClock
    from screwdrive.devices.sim.scenario import Scenario
    from screwdrive.perception.part import load_part

    part = load_part(trees_root() / "parts" / f"{part_name}.yaml")
    clock = VirtualClock()
    cell = load_cell(None, clock, seed, scenario=Scenario(look=look), part=part)
    ws = cell.workstation
    if not lights:
        _run_to(clock, ws.set_lights(False))
    for cam_name, cam in sorted(ws.cameras.items()):
        frame = _run_to(clock, cam.capture()).result
        yield cam_name, frame.image, frame.truth


def lights_for(seed: int, off_fraction: float) -> bool:
    return bool(np.random.default_rng([seed, 0x11]).random() >= off_fraction)


# Looks kept out of training by default, so the evaluation has looks the model never saw: a dark
# part (a material change) and a colour cast (a camera setting change); and two added after the
# shipped model was trained and the gates tuned: a coloured part and a backdrop brighter than it.
HELD_OUT_LOOKS = ("dark_anodised", "warm_white_balance", "blue_anodised", "bright_backdrop")


def parse_looks(text: str) -> tuple[str, ...]:
    """``--looks``: ``all`` (the catalogue), ``train`` (all but ``HELD_OUT_LOOKS``), or a comma list."""
    from screwdrive.devices.sim.looks import look_names

    names = tuple(look_names())
    if text == "all":
        return names
    if text == "train":
        return tuple(n for n in names if n not in HELD_OUT_LOOKS)
    looks = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in looks if n not in names]
    if unknown or not looks:
        raise ValueError(f"unknown look(s) {unknown or text!r}; the catalogue has {', '.join(names)}")
    return looks


def look_for(seed: int, looks: tuple[str, ...]) -> str:
    """The look world ``seed`` is rendered in: the looks in turn, so every look gets as many worlds."""
    return looks[seed % len(looks)]


def letterbox_truth(mask: np.ndarray, box, lb) -> tuple[np.ndarray, np.ndarray]:
    """Truth mask -> coverage of each prototype cell (160x160 float32); truth box -> input px."""
    H, W = mask.shape
    s = 1.0 / lb.r  # image px per input px
    # the full-resolution canvas the letterbox corresponds to (exact when 1/r is an integer)
    canvas = np.zeros((int(round(lb.in_h * s)), int(round(lb.in_w * s))), np.float32)
    top, left = int(round(lb.top * s)), int(round(lb.left * s))
    canvas[top:top + H, left:left + W] = mask.astype(np.float32)
    cover = cv2.resize(canvas, (lb.in_w // PROTO, lb.in_h // PROTO), interpolation=cv2.INTER_AREA)
    ys, xs = np.nonzero(mask)
    x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
    b = np.array([x0 * lb.r + lb.left, y0 * lb.r + lb.top, x1 * lb.r + lb.left, y1 * lb.r + lb.top], np.float32)
    return cover.astype(np.float32), b


def letterbox_mask(mask: np.ndarray, lb) -> np.ndarray:
    """Truth mask -> the letterboxed input's pixels (uint8 0-255 coverage), for recolouring the part."""
    m = cv2.resize(mask.astype(np.uint8) * 255, (lb.new_w, lb.new_h), interpolation=cv2.INTER_AREA)
    out = np.zeros((lb.in_h, lb.in_w), np.uint8)
    out[lb.top:lb.top + lb.new_h, lb.left:lb.left + lb.new_w] = m
    return out


def build_dataset(seeds, off_fraction: float, looks: tuple[str, ...] = ("paper",), log=print):
    from screwdrive.perception.detector import letterbox

    imgs, covers, boxes, classes, masks, meta = [], [], [], [], [], []
    t = time.perf_counter()
    for seed in seeds:
        lights = lights_for(seed, off_fraction)
        look = look_for(seed, looks)
        for ci, pn in enumerate(PARTS):
            for cam, image, truth in twin_station_frames(seed, pn, lights, look):
                blob, lb = letterbox(image, (INPUT, INPUT))
                canvas = (blob[0].transpose(1, 2, 0) * 255.0 + 0.5).astype(np.uint8)  # RGB
                cover, b = letterbox_truth(truth.mask, truth.box, lb)
                imgs.append(canvas)
                covers.append(cover.astype(np.float16))
                boxes.append(b)
                classes.append(ci)
                masks.append(letterbox_mask(truth.mask, lb))
                meta.append((seed, pn, cam, lights, look))
        if len(meta) % 40 == 0:
            log(f"  rendered {len(meta)} images ({time.perf_counter() - t:.0f} s)")
    return np.stack(imgs), np.stack(covers), np.stack(boxes), np.array(classes), np.stack(masks), meta


def parse_range(text: str) -> range:
    a, b = text.split(":")
    return range(int(a), int(b))


# ---------------------------------------------------------------------------------------------
# Model and training (torch imported lazily: the rest of the repo never needs it)


def make_model(nc: int):
    import torch
    from torch import nn

    def cbr(ci, co, s=1):
        return nn.Sequential(nn.Conv2d(ci, co, 3, s, 1, bias=False), nn.BatchNorm2d(co), nn.SiLU())

    class StationSeg(nn.Module):
        def __init__(self):
            super().__init__()
            self.nc = nc
            self.s2 = cbr(3, 16, 2)
            self.s4 = cbr(16, 24, 2)
            self.s8 = nn.Sequential(cbr(24, 40, 2), cbr(40, 40))
            self.s16 = nn.Sequential(cbr(40, 64, 2), cbr(64, 64))
            self.s32 = nn.Sequential(cbr(64, 96, 2), cbr(96, 96), cbr(96, 96))
            self.lat32 = nn.Conv2d(96, 64, 1)
            self.fuse16 = nn.Sequential(cbr(64, 64), cbr(64, 64))
            self.head = nn.Sequential(cbr(64, 64), nn.Conv2d(64, 4 + nc + NM, 1))
            self.p8 = cbr(64 + 40, 32)
            self.p4 = nn.Sequential(cbr(32 + 24, 24), nn.Conv2d(24, NM, 1))

        def forward(self, x):
            """Raw maps: head (B, 4+nc+32, h/16, w/16) and prototypes (B, 32, h/4, w/4)."""
            f4 = self.s4(self.s2(x))
            f8 = self.s8(f4)
            f16 = self.s16(f8)
            f32 = self.s32(f16)
            up = nn.functional.interpolate(self.lat32(f32), size=f16.shape[-2:], mode="nearest")
            g16 = self.fuse16(f16 + up)
            head = self.head(g16)
            u8 = nn.functional.interpolate(g16, size=f8.shape[-2:], mode="bilinear", align_corners=False)
            g8 = self.p8(torch.cat([u8, f8], 1))
            u4 = nn.functional.interpolate(g8, size=f4.shape[-2:], mode="bilinear", align_corners=False)
            protos = self.p4(torch.cat([u4, f4], 1))
            return head, protos

    return StationSeg()


def decode_head(head, nc: int):
    """Raw head map -> boxes (B, 4, N) cx, cy, w, h input px; class logits (B, nc, N); coeffs."""
    import torch

    B, _, gh, gw = head.shape
    gy, gx = torch.meshgrid(torch.arange(gh, dtype=head.dtype), torch.arange(gw, dtype=head.dtype), indexing="ij")
    cx = (gx + 0.5 + head[:, 0]) * STRIDE
    cy = (gy + 0.5 + head[:, 1]) * STRIDE
    w = torch.exp(head[:, 2].clamp(-4, 4)) * W_PRIOR
    h = torch.exp(head[:, 3].clamp(-4, 4)) * H_PRIOR
    boxes = torch.stack([cx, cy, w, h], 1).reshape(B, 4, -1)
    cls = head[:, 4:4 + nc].reshape(B, nc, -1)
    coef = head[:, 4 + nc:].reshape(B, NM, -1)
    return boxes, cls, coef


def make_export_module(model, nc: int):
    import torch
    from torch import nn

    class Export(nn.Module):
        def __init__(self):
            super().__init__()
            self.m = model

        def forward(self, images):
            head, protos = self.m(images)
            boxes, cls, coef = decode_head(head, nc)
            return torch.cat([boxes, torch.sigmoid(cls), coef], 1), protos

    return Export()


def sample_batch(rng, imgs, covers, boxes, classes, bs: int, crop: int, random_fraction: float,
                 masks=None, recolour: float = 0.0):
    """Crops (offsets on the 16-px grid) that hold the whole part, or anywhere (then the part is
    either fully inside or fully outside). With ``masks``, a fraction ``recolour`` of the crops get
    the part's pixels scaled by a random grey gain (0.2-1.3): the model must find the part by its
    shape and place, not by one material's brightness (a finish it never saw, darker or lighter
    than the jaws)."""
    n = len(imgs)
    X = np.empty((bs, crop, crop, 3), np.uint8)
    C = np.empty((bs, crop // PROTO, crop // PROTO), np.float32)
    Bx = np.zeros((bs, 4), np.float32)
    present = np.zeros(bs, bool)
    K = np.zeros(bs, np.int64)
    for k in range(bs):
        i = int(rng.integers(n))
        b = boxes[i]
        for _ in range(50):
            if rng.random() < random_fraction:
                ox = int(rng.integers(0, (INPUT - crop) // STRIDE + 1)) * STRIDE
                oy = int(rng.integers(0, (INPUT - crop) // STRIDE + 1)) * STRIDE
            else:
                lo_x, hi_x = max(b[2] + BOX_PAD + 8 - crop, 0), min(b[0] - BOX_PAD - 8, INPUT - crop)
                lo_y, hi_y = max(b[3] + BOX_PAD + 8 - crop, 0), min(b[1] - BOX_PAD - 8, INPUT - crop)
                ox = int(rng.uniform(lo_x, max(hi_x, lo_x)) // STRIDE) * STRIDE
                oy = int(rng.uniform(lo_y, max(hi_y, lo_y)) // STRIDE) * STRIDE
            inside = b[0] >= ox and b[1] >= oy and b[2] <= ox + crop and b[3] <= oy + crop
            outside = b[2] <= ox or b[0] >= ox + crop or b[3] <= oy or b[1] >= oy + crop
            if inside or outside:
                break
        X[k] = imgs[i, oy:oy + crop, ox:ox + crop]
        if masks is not None and rng.random() < recolour:
            a = masks[i, oy:oy + crop, ox:ox + crop].astype(np.float32)[:, :, None] / 255.0
            g = rng.uniform(0.2, 1.3)
            X[k] = np.clip(X[k] * (1.0 + a * (g - 1.0)), 0, 255).astype(np.uint8)
        C[k] = covers[i, oy // PROTO:(oy + crop) // PROTO, ox // PROTO:(ox + crop) // PROTO]
        present[k] = inside
        Bx[k] = b - np.array([ox, oy, ox, oy], np.float32)
        K[k] = classes[i]
    # photometric jitter per image: exposure gain, offset and a colour cast per channel (white
    # balance), then a gamma: the webcam's auto-exposure and white balance are not fixed
    gain = rng.uniform(0.6, 1.5, (bs, 1, 1, 1)) * rng.uniform(0.8, 1.25, (bs, 1, 1, 3))
    off = rng.uniform(-12, 12, (bs, 1, 1, 1))
    X = np.clip(X * gain + off, 0, 255).astype(np.float32) / 255.0
    X = X ** rng.uniform(0.7, 1.4, (bs, 1, 1, 1)).astype(np.float32)
    return X.transpose(0, 3, 1, 2), C, Bx, present, K


def train(args) -> None:
    import torch

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    cache = Path(args.cache) if args.cache else None
    looks = parse_looks(args.looks)
    if cache is not None and cache.is_file():
        d = np.load(cache)
        imgs, covers, boxes, classes, masks = d["imgs"], d["covers"], d["boxes"], d["classes"], d["masks"]
        print(f"dataset from {cache}: {len(imgs)} images")
    else:
        print(f"rendering the twin dataset: seeds {args.train_seeds}, both parts, both cameras, "
              f"looks {', '.join(looks)}")
        imgs, covers, boxes, classes, masks, _ = build_dataset(parse_range(args.train_seeds), args.lights_off,
                                                               looks)
        if cache is not None:
            np.savez(cache, imgs=imgs, covers=covers, boxes=boxes, classes=classes, masks=masks)
    covers = covers.astype(np.float32)
    nc = len(PARTS)
    model = make_model(nc)
    print(f"model: {sum(p.numel() for p in model.parameters()) / 1e6:.3f} M parameters")
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    t0 = time.perf_counter()
    budget = args.minutes * 60.0
    it = 0
    log = []
    while True:
        el = time.perf_counter() - t0
        if el > budget or (args.iters and it >= args.iters):
            break
        # the schedule anneals by whichever budget runs out first (iterations or time)
        frac = max(el / budget, it / args.iters if args.iters else 0.0)
        lr = args.lr * (0.02 + 0.98 * 0.5 * (1 + np.cos(np.pi * min(frac, 1.0))))
        for g in opt.param_groups:
            g["lr"] = lr * min(1.0, (it + 1) / 50)
        X, C, Bx, present, K = sample_batch(rng, imgs, covers, boxes, classes, args.batch, args.crop, 0.25,
                                              masks, args.recolour)
        X, C = torch.from_numpy(X), torch.from_numpy(C)
        head, protos = model(X)
        pb, pc, coef = decode_head(head, nc)
        bs, _, gh, gw = head.shape
        gy, gx = np.meshgrid(np.arange(gh), np.arange(gw), indexing="ij")
        ccx, ccy = ((gx + 0.5) * STRIDE).ravel(), ((gy + 0.5) * STRIDE).ravel()
        cls_t = torch.zeros_like(pc)
        l_box = torch.zeros(())
        l_mask = torch.zeros(())
        npos = 0
        for k in range(bs):
            if not present[k]:
                continue
            x0, y0, x1, y1 = Bx[k]
            pos = (ccx > x0) & (ccx < x1) & (ccy > y0) & (ccy < y1)
            if not pos.any():
                pos[np.argmin((ccx - (x0 + x1) / 2) ** 2 + (ccy - (y0 + y1) / 2) ** 2)] = True
            idx = torch.from_numpy(np.nonzero(pos)[0])
            cls_t[k, K[k], idx] = 1.0
            tgt = torch.tensor([(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0 + 2 * BOX_PAD, y1 - y0 + 2 * BOX_PAD])
            l_box = l_box + (pb[k][:, idx] - tgt[:, None]).abs().sum(0).sum() / 4.0
            # every positive's coefficients must give the whole mask
            logits = torch.einsum("cn,chw->nhw", coef[k][:, idx], protos[k])
            tgt_m = C[k][None].expand_as(logits)
            wmap = 1.0 + 4.0 * ((tgt_m > 0.01) & (tgt_m < 0.99)).float()  # weight the edge cells
            bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, tgt_m, weight=wmap, reduction="none")
            l_mask = l_mask + bce.mean((1, 2)).sum()
            npos += len(idx)
        npos = max(npos, 1)
        # classification: BCE over every cell, positives up-weighted (a handful of positives per image)
        wcls = 1.0 + 9.0 * cls_t.amax(1, keepdim=True)
        l_cls = torch.nn.functional.binary_cross_entropy_with_logits(pc, cls_t, weight=wcls, reduction="sum") / bs
        loss = l_cls / 10.0 + l_box / npos * 0.5 + l_mask / npos * 5.0
        opt.zero_grad()
        loss.backward()
        opt.step()
        if it % 50 == 0:
            rec = dict(it=it, t=round(el, 1), lr=float(lr), loss=float(loss.detach()), cls=float(l_cls.detach() / 10.0),
                       box_px=float(l_box.detach() / npos), mask=float(l_mask.detach() / npos))
            log.append(rec)
            print(json.dumps(rec), flush=True)
        it += 1
    print(f"trained {it} iterations in {time.perf_counter() - t0:.0f} s")
    export(model, nc, Path(args.out))
    if args.log:
        Path(args.log).write_text(json.dumps(log, indent=1))


def export(model, nc: int, out: Path) -> None:
    import onnx
    import torch

    model.eval()
    m = make_export_module(model, nc).eval()
    out.parent.mkdir(parents=True, exist_ok=True)
    x = torch.zeros(1, 3, INPUT, INPUT)
    torch.onnx.export(m, (x,), str(out), input_names=["images"], output_names=["output0", "output1"],
                      opset_version=17, dynamo=False, do_constant_folding=True)
    mp = onnx.load(str(out))
    names = {i: n for i, n in enumerate(PARTS)}
    meta = {"names": repr(names), "stride": str(STRIDE), "task": "segment", "imgsz": f"[{INPUT}, {INPUT}]",
            "description": "screwdrive twin station segmentation (python -m screwdrive.dataset.train), "
                           "YOLOv8-seg signature",
            "box_pad_px": str(BOX_PAD)}
    del mp.metadata_props[:]
    for k, v in meta.items():
        e = mp.metadata_props.add()
        e.key, e.value = k, v
    onnx.checker.check_model(mp)
    onnx.save(mp, str(out))
    print(f"exported {out} ({out.stat().st_size / 1e6:.2f} MB)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(trees_root() / "models" / "station_seg.onnx"))
    ap.add_argument("--train-seeds", default="0:100", help="world seeds a:b (both parts, both cameras each)")
    ap.add_argument("--lights-off", type=float, default=0.15, help="fraction of worlds with the LED panels off")
    ap.add_argument("--looks", default="train",
                    help="twin looks, one per world in turn: all, train (all but "
                         f"{', '.join(HELD_OUT_LOOKS)}), or a comma list")
    ap.add_argument("--recolour", type=float, default=0.4, help="fraction of crops with the part recoloured")
    ap.add_argument("--minutes", type=float, default=12.0, help="training time budget")
    ap.add_argument("--iters", type=int, default=0, help="stop after this many iterations (0: time budget only)")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--crop", type=int, default=192)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", default="", help="npz cache of the rendered dataset")
    ap.add_argument("--log", default="", help="write the loss log (JSON) here")
    args = ap.parse_args(argv)
    try:
        import torch  # noqa: F401
    except ImportError:
        print("training needs torch: pip install -e '.[train]' (a CPU build is enough)", file=sys.stderr)
        return 2
    train(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
