"""The fidelity section of a campaign report: the paper's method on the twin against the paper's
hardware, figure by figure, with the source named wherever a figure is outside 2x."""

from __future__ import annotations

from screwdrive.executive.studies.campaign import image_tilt_attribution
from screwdrive.executive.studies.fidelity import PAPER_METHOD_CHOICES, fidelity_rows, markdown
from screwdrive.executive.studies.report import PAPER


def _cycles(model_err: float, box_err: float, per_deg: float) -> list[dict]:
    out = []
    for i, tilt in enumerate((0.2, 1.0, 2.0, 2.8)):
        row = {"true_deg": tilt if i % 2 else -tilt, "error_deg": -(model_err + per_deg * tilt),
               "true_box_error_deg": box_err}
        out.append({"station_image_tilt": {"c1": row, "c2": dict(row)}})
    return out


def _baseline(tilt_x: float, tilt_y: float, acc_factor: float, holes_ok: int, completed: int = 50) -> dict:
    cycles = _cycles(2.0, 0.1, 0.0) if tilt_x > 1 else _cycles(0.05, 0.04, 0.0)
    return {"method": "paper", "cycles": 50, "cycles_completed": completed, "insertions": holes_ok,
            "successes": holes_ok, "holes_planned": 400, "holes_ok": holes_ok, "codes": {"OK": holes_ok},
            "tilt_error_meas_deg": {"x": {"mean": tilt_x}, "y": {"mean": tilt_y}},
            "image_tilt": image_tilt_attribution(cycles),
            "per_hole": [{"id": h, "accuracy_meas_mm": acc_factor * PAPER["accuracy_mm"][h],
                          "repeatability_meas_mm": acc_factor * PAPER["repeatability_mm"][h]}
                         for h in PAPER["accuracy_mm"]]}


def _rep(base: dict) -> dict:
    return {"tree": "trees/assembly_object_1.yaml", "baseline": base}


def test_figures_within_2x_need_no_source():
    rows = fidelity_rows(_rep(_baseline(0.09, 0.2, 1.5, 400)))
    assert [r["within"] for r in rows] == [True] * 5
    assert all(r["source"] == "" for r in rows)


def test_a_figure_outside_2x_names_its_source():
    rows = {r["figure"]: r for r in fidelity_rows(_rep(_baseline(2.1, 0.2, 1.5, 400)))}
    x = rows["Table 2 Δθx (as measured), °"]
    assert not x["within"] and x["ratio"] > 2
    assert "the model's box" in x["source"] and "c1" in x["source"]
    assert rows["Table 2 Δθy (as measured), °"]["within"]


def test_one_hole_outside_2x_fails_the_table_3_row_even_if_the_mean_is_inside():
    base = _baseline(0.09, 0.2, 1.0, 400)
    base["per_hole"][0]["accuracy_meas_mm"] = 3.0 * PAPER["accuracy_mm"]["1"]
    base["per_hole"][1]["accuracy_meas_mm"] = 0.6 * PAPER["accuracy_mm"]["2"]
    row = next(r for r in fidelity_rows(_rep(base)) if r["figure"].startswith("Table 3 ΔL"))
    assert not row["within"] and row["source"]


def test_incomplete_cycles_are_the_named_source_of_missing_positions_and_insertions():
    rows = fidelity_rows(_rep(_baseline(5.0, 5.0, 1.0, 12, completed=1)))
    ins = rows[-1]
    assert ins["figure"].startswith("Sec. 6.4") and not ins["within"]
    assert "stopped before screwing every hole" in ins["source"]


def test_the_tilt_attribution_measures_the_growth_with_tilt():
    att = image_tilt_attribution(_cycles(0.1, 0.05, 0.5))
    assert abs(att["c1"]["per_deg_of_tilt"] - 0.5) < 1e-9 and abs(att["c1"]["at_zero_tilt_deg"] - 0.1) < 1e-9
    assert abs(att["c1"]["true_box_error_deg"]["mean"] - 0.05) < 1e-12


def test_the_section_lists_the_projects_choices_and_is_absent_without_a_baseline():
    text = "\n".join(markdown(_rep(_baseline(0.09, 0.2, 1.5, 400))))
    assert all(c in text for c in PAPER_METHOD_CHOICES) and "5 of 5 figures within 2x" in text
    assert markdown({"tree": "t.yaml"}) == []
