"""Ultralytics-format YOLOv8/YOLO11 segmentation ONNX models, run with onnxruntime and decoded here.

API
---
``YoloSegDetector(path, conf=0.25, iou=0.7, providers=None)``; ``.detect(image_bgr) -> list[Detection]``;
``.names``, ``.input_size``, ``.last_inference_ms``.
``letterbox(image, (H, W)) -> (tensor 1x3xHxW, Letterbox)``;
``decode_yolo_seg(output0, output1, lb, names, conf, iou) -> list[Detection]`` (pure, testable).
``Detection(label, score, box, mask)``: box (x0, y0, x1, y1) in image pixels, mask HxW bool.

The model must have the export signature: input ``images`` 1x3xHxW float, outputs ``output0``
1x(4+nc+32)xN (cx, cy, w, h in input pixels; nc sigmoided class scores; 32 mask coefficients) and
``output1`` 1x32x(H/4)x(W/4) prototypes; class names in the metadata ``names``. Any other
signature raises ``DetectorError`` naming what was expected. Decoding (letterbox, confidence
filter, per-class NMS, masks from prototypes cropped to the box, letterbox undone) is written
from scratch: no Ultralytics code (AGPL) is used.
"""

from __future__ import annotations

import ast
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from screwdrive.spec.errors import UserError

EXPECTED = ("input 'images' 1x3xHxW float32; outputs 'output0' 1x(4+nc+32)xN and 'output1' "
            "1x32x(H/4)x(W/4) (an Ultralytics YOLOv8/YOLO11 segmentation export)")


class DetectorError(UserError, RuntimeError):
    """The model file cannot be used as a YOLO segmentation detector."""


@dataclass(frozen=True)
class Detection:
    """One segmented object."""

    label: str
    score: float
    box: tuple[float, float, float, float]  # x0, y0, x1, y1 image pixels
    mask: np.ndarray  # HxW bool, image size

    @property
    def int_box(self) -> tuple[int, int, int, int]:
        x0, y0, x1, y1 = self.box
        return int(np.floor(x0)), int(np.floor(y0)), int(np.ceil(x1)), int(np.ceil(y1))


@dataclass(frozen=True)
class Letterbox:
    """How an image was letterboxed: scale ``r`` then padding (left, top)."""

    r: float
    left: int
    top: int
    new_w: int
    new_h: int
    orig_w: int
    orig_h: int
    in_w: int
    in_h: int


def letterbox(image: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, Letterbox]:
    """BGR uint8 image -> 1x3xHxW RGB float32 in 0-1, resized keeping aspect, grey (114) padding."""
    in_h, in_w = size
    h, w = image.shape[:2]
    r = min(in_h / h, in_w / w)
    nw, nh = int(round(w * r)), int(round(h * r))
    dw, dh = (in_w - nw) / 2, (in_h - nh) / 2
    top, left = int(round(dh - 0.1)), int(round(dw - 0.1))
    resized = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR) if (nw, nh) != (w, h) else image
    canvas = np.full((in_h, in_w, 3), 114, np.uint8)
    canvas[top:top + nh, left:left + nw] = resized
    blob = cv2.dnn.blobFromImage(canvas, 1 / 255.0, swapRB=True)  # 1x3xHxW float32 RGB
    return blob, Letterbox(r, left, top, nw, nh, w, h, in_w, in_h)


def parse_names(meta: dict[str, str], nc: int) -> list[str]:
    """Class names from Ultralytics metadata (``names`` is a dict literal), else class0..."""
    raw = meta.get("names")
    if raw:
        try:
            names = ast.literal_eval(raw)
            if isinstance(names, dict):
                return [str(names.get(i, f"class{i}")) for i in range(nc)]
            if isinstance(names, list | tuple):
                return [str(n) for n in names] + [f"class{i}" for i in range(len(names), nc)]
        except (ValueError, SyntaxError):
            pass
    return [f"class{i}" for i in range(nc)]


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def decode_yolo_seg(output0: np.ndarray, output1: np.ndarray, lb: Letterbox, names: list[str],
                    conf: float = 0.25, iou: float = 0.7, max_det: int = 100) -> list[Detection]:
    """Decode raw YOLO-seg outputs into detections in original-image pixels."""
    pred = np.asarray(output0)[0].T  # N x (4 + nc + 32)
    protos = np.asarray(output1)[0]  # 32 x ph x pw
    nm = protos.shape[0]
    nc = pred.shape[1] - 4 - nm
    scores_all = pred[:, 4:4 + nc]
    cls = scores_all.argmax(1)
    score = scores_all[np.arange(len(pred)), cls]
    keep = score > conf
    if not keep.any():
        return []
    pred, cls, score = pred[keep], cls[keep], score[keep]
    cx, cy, bw, bh = pred[:, 0], pred[:, 1], pred[:, 2], pred[:, 3]
    xyxy = np.column_stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2])
    kept = cv2.dnn.NMSBoxesBatched([list(map(float, [b[0], b[1], b[2] - b[0], b[3] - b[1]])) for b in xyxy],
                                   score.astype(float).tolist(), cls.astype(int).tolist(), conf, iou)
    idx = np.asarray(kept, dtype=int).ravel()[:max_det]
    if len(idx) == 0:
        return []
    ph, pw = protos.shape[1:]
    sx, sy = pw / lb.in_w, ph / lb.in_h
    # the part of the prototype grid that covers the unpadded image
    px0, py0 = lb.left * sx, lb.top * sy
    px1, py1 = (lb.left + lb.new_w) * sx, (lb.top + lb.new_h) * sy
    out = []
    coeffs = pred[idx, 4 + nc:]
    m = _sigmoid(coeffs @ protos.reshape(nm, -1)).reshape(-1, ph, pw)
    for k, i in enumerate(idx):
        b = xyxy[i]
        # box back to the original image
        ob = np.array([(b[0] - lb.left) / lb.r, (b[1] - lb.top) / lb.r,
                       (b[2] - lb.left) / lb.r, (b[3] - lb.top) / lb.r])
        ob[[0, 2]] = np.clip(ob[[0, 2]], 0, lb.orig_w)
        ob[[1, 3]] = np.clip(ob[[1, 3]], 0, lb.orig_h)
        # crop the prototype mask to the box (proto coordinates), then cut the padding and resize
        mk = m[k].copy()
        gx, gy = np.arange(pw) + 0.5, np.arange(ph) + 0.5
        inside = ((gx[None, :] >= b[0] * sx) & (gx[None, :] < b[2] * sx)
                  & (gy[:, None] >= b[1] * sy) & (gy[:, None] < b[3] * sy))
        mk[~inside] = 0.0
        M = cv2.getAffineTransform(  # original pixel centres -> proto coordinates
            np.array([[0, 0], [lb.orig_w, 0], [0, lb.orig_h]], dtype=np.float32),
            np.array([[px0, py0], [px1, py0], [px0, py1]], dtype=np.float32))
        # sample the proto mask at the original pixel centres
        A = M[:, :2]
        t = M[:, 2] + A @ np.array([0.5, 0.5]) - 0.5
        full = cv2.warpAffine(mk.astype(np.float32), np.column_stack([A, t]), (lb.orig_w, lb.orig_h),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=0)
        x0, y0, x1, y1 = (float(v) for v in ob)
        out.append(Detection(names[int(cls[i])] if int(cls[i]) < len(names) else f"class{int(cls[i])}",
                             float(score[i]), (x0, y0, x1, y1), full > 0.5))
    return out


class YoloSegDetector:
    """A YOLOv8/11-seg ONNX export run by onnxruntime (CPU by default)."""

    def __init__(self, path: str | Path, conf: float = 0.25, iou: float = 0.7,
                 providers: list[str] | None = None, threads: int | None = None):
        import onnxruntime as ort

        p = Path(path)
        if not p.is_file():
            raise DetectorError(f"detector model {p} does not exist")
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(p), opts, providers=providers or ["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise DetectorError(f"{p} is not a loadable ONNX model: {e}") from e
        self.conf, self.iou = conf, iou
        ins, outs = self.session.get_inputs(), self.session.get_outputs()
        names_in = [i.name for i in ins]
        names_out = [o.name for o in outs]
        problems = []
        if names_in != ["images"]:
            problems.append(f"inputs {names_in}")
        if names_out[:2] != ["output0", "output1"] or len(names_out) != 2:
            problems.append(f"outputs {names_out}")
        shape = ins[0].shape if ins else []
        if len(shape) != 4 or shape[1] not in (3, "3"):
            problems.append(f"input shape {shape}")
        if not problems:
            o0, o1 = outs[0].shape, outs[1].shape
            if len(o0) != 3 or len(o1) != 4 or (isinstance(o1[1], int) and o1[1] != 32):
                problems.append(f"output shapes {o0}, {o1}")
        if problems:
            raise DetectorError(f"{p}: unexpected model signature ({'; '.join(problems)}); expected {EXPECTED}")
        h, w = shape[2], shape[3]
        self.input_size = (h if isinstance(h, int) else 640, w if isinstance(w, int) else 640)
        nc_dim = outs[0].shape[1]
        self.nc = nc_dim - 36 if isinstance(nc_dim, int) else None
        if self.nc is not None and self.nc < 1:
            raise DetectorError(f"{p}: output0 has {nc_dim} rows, fewer than 4 + 1 class + 32; expected {EXPECTED}")
        meta = self.session.get_modelmeta().custom_metadata_map
        self.names = parse_names(meta, self.nc or 0)
        self.last_inference_ms = float("nan")

    def detect(self, image: np.ndarray) -> list[Detection]:
        """Detections in a BGR (or grey) uint8 image, best first."""
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        blob, lb = letterbox(image, self.input_size)
        t = time.perf_counter()
        o0, o1 = self.session.run(["output0", "output1"], {"images": blob})
        self.last_inference_ms = (time.perf_counter() - t) * 1000.0
        if o0.shape[1] != len(self.names) + 36:
            self.names = parse_names({}, o0.shape[1] - 36) if not self.names else self.names
        dets = decode_yolo_seg(o0, o1, lb, self.names, self.conf, self.iou)
        return sorted(dets, key=lambda d: -d.score)
