"""The campaign's and capability's figures show what they claim: read back from their data sidecars."""

from __future__ import annotations

import json

import pytest

from screwdrive.executive.studies import campaign, report
from screwdrive.perception.metrics import clopper_pearson
from screwdrive.perception.part import load_part
from screwdrive.trees import trees_root

PART = load_part(trees_root() / "parts" / "assembly_object_1.yaml")
pytest.importorskip("matplotlib")


def _cycle(seed, method, tip, est):
    return {"seed": seed, "method": method, "status": "success", "time_s": 70.0, "holes_ok": 1, "holes": 1,
            "iou": {}, "tilt_true": [1.0, -1.0], "tilt_est": est, "tilt_refined": [1.0, -1.0 + 0.001 * seed],
            "station_branch_s": 0.2, "parallel_saving_s": 0.2, "double_screws": 0,
            "attempts": [{"hole": "1", "ok": True, "code": "OK", "local_mm": list(tip), "ref_mm": [0.0, 0.0, 0.0],
                          "lateral_mm": 0.1, "tilt_deg": 0.0}]}


def test_fig8_shows_the_bias_and_tilt_histograms_keep_each_method_on_its_own_axes(tmp_path):
    # every tip 0.3 mm off in x: a scatter about the barycentre alone would hide it entirely
    default = [_cycle(0, "default", (0.3, 0.01, 0.0), [1.01, -1.02]), _cycle(1, "default", (0.3, -0.01, 0.0),
                                                                           [0.99, -0.98])]
    paper = [_cycle(0, "paper", (2.0, 0.0, 0.0), [3.0, 1.0]), _cycle(1, "paper", (2.2, 0.0, 0.0), [-2.0, -4.0])]
    rep = campaign.aggregate(default, PART)
    rep["method"] = "default"
    rep["baseline"] = {**campaign.aggregate(paper, PART), "method": "paper"}
    files = report.plots(rep, {"default": default, "paper": paper}, tmp_path)
    assert "fig8_repeatability.png" in files and "tilt_errors.png" in files
    fig8 = json.loads((tmp_path / "fig8_repeatability_data.json").read_text())
    h1 = next(h for h in fig8["holes"] if h["hole"] == "1")
    assert h1["barycentre_mm"] == pytest.approx([0.3, 0.0], abs=1e-12)
    assert sorted(p[1] for p in h1["points_mm"]) == pytest.approx([-0.01, 0.01])
    assert all(p[0] == pytest.approx(0.3) for p in h1["points_mm"])  # drawn about the commanded point
    assert h1["accuracy_mm"] == pytest.approx(0.3)
    base = json.loads((tmp_path / "fig8_repeatability_baseline_data.json").read_text())
    assert next(h for h in base["holes"] if h["hole"] == "1")["barycentre_mm"][0] == pytest.approx(2.1)
    tilt = json.loads((tmp_path / "tilt_errors_data.json").read_text())["methods"]
    assert tilt["default"]["pitch"] == pytest.approx([-0.02, 0.02])
    assert tilt["paper"]["pitch"] == pytest.approx([2.0, -3.0])
    assert tilt["default"]["pitch_refined"] == pytest.approx([0.0, 0.001])
    import matplotlib.image

    assert matplotlib.image.imread(tmp_path / "tilt_errors.png").shape[0] > 400  # one row of axes per method


def test_capability_bars_carry_an_interval_and_a_margin(tmp_path):
    atts = [{"lateral_mm": 0.1, "tilt_deg": 0.0}] * 399 + [{"lateral_mm": 2.0, "tilt_deg": 0.0}]
    rows = campaign.capability(atts, ["M3", "M4"], ["medium"], PART, 2.0)
    m3 = rows[0]
    assert m3["successes"] == 399 and m3["success_ci95"] == pytest.approx(list(clopper_pearson(399, 400)))
    assert m3["margin_p99_mm"] == pytest.approx(m3["allowance_mm"] - m3["misalignment_p99_mm"])
    assert report.capability_plot(rows, ["M3", "M4"], ["medium"], tmp_path / "capability.png")
    bars = json.loads((tmp_path / "capability_data.json").read_text())["bars"]
    assert [b["screw"] for b in bars] == ["M3", "M4"]
    assert bars[0]["ci95"][0] < bars[0]["success"] < bars[0]["ci95"][1]


def test_clopper_pearson_never_claims_a_certainty():
    lo, hi = clopper_pearson(400, 400)
    assert hi == 1.0 and lo == pytest.approx(0.99082, abs=1e-4)  # 400/400 shows >= 99.1 % at 95 %
    assert clopper_pearson(0, 10)[0] == 0.0
    with pytest.raises(ValueError):
        clopper_pearson(5, 4)
