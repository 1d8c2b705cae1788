"""ONNX YOLO-seg decoder with a tiny onnx.helper model of the exact export signature."""

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from screwdrive.perception.detector import DetectorError, YoloSegDetector  # noqa: E402
from screwdrive.perception.metrics import box_iou, mask_iou  # noqa: E402

S = 320  # model input


def _const_model(path, out0, out1, names="{0: 'assembly_object_1', 1: 'assembly_object_2'}",
                 in_name="images", out_names=("output0", "output1")):
    inits = [numpy_helper.from_array(out0.astype(np.float32), "c0"),
             numpy_helper.from_array(out1.astype(np.float32), "c1")]
    nodes = [helper.make_node("ReduceMax", [in_name], ["mx"], keepdims=0),
             helper.make_node("Mul", ["mx", "zero"], ["z"]),
             helper.make_node("Add", ["c0", "z"], [out_names[0]]),
             helper.make_node("Add", ["c1", "z"], [out_names[1]])]
    inits.append(numpy_helper.from_array(np.array(0.0, np.float32), "zero"))
    g = helper.make_graph(nodes, "t", [helper.make_tensor_value_info(in_name, TensorProto.FLOAT, [1, 3, S, S])],
                          [helper.make_tensor_value_info(out_names[0], TensorProto.FLOAT, list(out0.shape)),
                           helper.make_tensor_value_info(out_names[1], TensorProto.FLOAT, list(out1.shape))],
                          inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    if names:
        helper.set_model_props(m, {"names": names})
    onnx.save(m, str(path))
    return path


def _outputs():
    nc, N = 2, 6
    o0 = np.zeros((1, 4 + nc + 32, N))
    # original 640x480 image -> r = 0.5, 320x240, top pad 40; object box (200,100)-(400,300)
    anchors = [  # cx, cy, w, h (input px), class scores, mask coeff 0
        (150, 140, 100, 100, (0.9, 0.0)),  # the object, class 0
        (152, 141, 100, 100, (0.8, 0.0)),  # duplicate, suppressed by NMS
        (150, 140, 100, 100, (0.0, 0.7)),  # same place, other class: per-class NMS keeps it
        (40, 60, 20, 20, (0.1, 0.1)),  # below the confidence threshold
    ]
    for i, (cx, cy, w, h, sc) in enumerate(anchors):
        o0[0, :4, i] = (cx, cy, w, h)
        o0[0, 4:6, i] = sc
        o0[0, 6, i] = 1.0
    o1 = np.full((1, 32, S // 4, S // 4), -10.0)
    # proto 0 positive over the object (input px x 100..200, y 90..190 -> proto 25..50, 22.5..47.5)
    yy, xx = np.mgrid[0:S // 4, 0:S // 4] + 0.5
    o1[0, 0][(xx >= 25) & (xx < 50) & (yy >= 22.5) & (yy < 47.5)] = 10.0
    return o0, o1


def test_decodes_known_box_and_mask_with_letterbox_undone(tmp_path):
    o0, o1 = _outputs()
    det = YoloSegDetector(_const_model(tmp_path / "m.onnx", o0, o1))
    assert det.names == ["assembly_object_1", "assembly_object_2"]
    assert det.input_size == (S, S)
    img = np.zeros((480, 640, 3), np.uint8)
    dets = det.detect(img)
    assert [d.label for d in dets] == ["assembly_object_1", "assembly_object_2"]
    d = dets[0]
    assert d.score == pytest.approx(0.9)
    assert np.allclose(d.box, (200, 100, 400, 300), atol=1e-3)
    truth = np.zeros((480, 640), bool)
    truth[100:300, 200:400] = True
    assert d.mask.shape == (480, 640)
    assert mask_iou(d.mask, truth) > 0.95
    assert box_iou(dets[1].box, d.box) > 0.99


def test_wrong_signature_is_a_clear_error(tmp_path):
    o0, o1 = _outputs()
    p = _const_model(tmp_path / "bad.onnx", o0, o1, in_name="input", out_names=("boxes", "protos"))
    with pytest.raises(DetectorError, match="expected input 'images'"):
        YoloSegDetector(p)
    with pytest.raises(DetectorError, match="does not exist"):
        YoloSegDetector(tmp_path / "missing.onnx")


def test_names_fall_back_without_metadata(tmp_path):
    o0, o1 = _outputs()
    det = YoloSegDetector(_const_model(tmp_path / "m.onnx", o0, o1, names=None))
    assert det.names == ["class0", "class1"]
