"""``bench perception`` times the station model the cell ships, and says so by the file's digest."""

from __future__ import annotations

import hashlib
import json

from screwdrive.executive.cli.main import main
from screwdrive.trees import trees_root


def test_the_onnx_figure_is_the_shipped_models_named_by_its_sha256(capsys):
    shipped = trees_root() / "models" / "station_seg.onnx"
    assert main(["bench", "perception", "--images", "1", "--trials", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    timed = out["onnx"]
    assert timed["sha256"] == hashlib.sha256(shipped.read_bytes()).hexdigest()
    assert timed["path"] == str(shipped) and timed["shipped"] and timed["input"] == "640x640"
    assert timed["sha256"] in out["onnx_model"] and "shipped station model" in out["onnx_model"]
    assert out["onnx_inference_ms"] > 0 and timed["detect_ms"] >= timed["inference_ms"]
