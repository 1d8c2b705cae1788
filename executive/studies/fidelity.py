"""The twin's fidelity check: the paper's own method on the twin against the paper's real cell.

A campaign run with ``--baseline paper`` measures the paper's pipeline on the twin. If it does far
worse (or far better) than the paper reports for its hardware, the twin is suspect first, so the
report puts the two side by side, figure by figure, says which are within 2x, and for every figure
outside 2x names the source that makes it so, from what the campaign measured (the station
attribution of ``campaign.image_tilt_attribution``, the error budget, the measurement chain).

It also lists the choices the project made where the paper is silent, so that "the paper's method"
is a definite algorithm.
"""

from __future__ import annotations

from typing import Any

#: Table 2 of the paper, per object: axis -> (mean, SD) in degrees.
PAPER_TILT_DEG: dict[str, dict[str, tuple[float, float]]] = {
    "assembly_object_1": {"x": (0.07, 0.06), "y": (0.13, 0.07)},
    "assembly_object_2": {"x": (0.09, 0.07), "y": (0.20, 0.12)},
}

#: Where the paper does not say, what this project's implementation of its method does.
PAPER_METHOD_CHOICES: tuple[str, ...] = (
    "Detector: the shipped YOLO-seg model (trained on the twin's looks, `dataset/train.py`), not the paper's "
    "YOLOv8 weights; its box is the ROI B as published (Table 1 gives both IoUs).",
    "Scan lines: vertical, one per pixel column of B, |I(p+1) - I(p)| on the grey image (OpenCV's BGR->grey), "
    "no smoothing, the first maximum wins; the edge point lies between rows p and p+1.",
    "Lens: edge points undistorted with the cell's calibrated model before the fit (the paper does not "
    "mention the C922s' distortion).",
    "Height slice S: the columns within 10 % of B's width around its centre.",
    "Two cameras -> one pose: c1's angle is the roll, c2's the pitch; each camera's height is corrected to "
    "the top-face centre for where its edge lies, and the two are averaged.",
    "No gates and no retries on a bad estimate: the method answers whenever it found a line.",
)

WITHIN = 2.0  # a twin figure within this factor of the paper's (either way) agrees


def part_key(rep: dict) -> str:
    return "assembly_object_2" if "assembly_object_2" in str(rep.get("tree", "")) else "assembly_object_1"


def _ratio(twin: float | None, paper: float) -> float | None:
    return None if twin is None or paper == 0 else twin / paper


def _tilt_source(base: dict, axis: str) -> str:
    """Why the paper's method's tilt about ``axis`` is off, from the campaign's own attribution."""
    cam = "c1" if axis == "x" else "c2"
    att = (base.get("image_tilt") or {}).get(cam) or {}
    err = (att.get("error_deg") or {}).get("mean")
    true_box = (att.get("true_box_error_deg") or {}).get("mean")
    at0 = att.get("true_box_at_zero_tilt_deg", att.get("at_zero_tilt_deg", float("nan")))
    slope = att.get("true_box_per_deg_of_tilt", att.get("per_deg_of_tilt"))
    words = []
    if err is not None and true_box is not None:
        if true_box < 0.5 * err:
            words.append(f"the model's box: with the true box as its ROI the method's {cam} error falls from "
                         f"{err:.2f}° to {true_box:.2f}° (IoU in Table 1)")
        else:
            words.append(f"not the model's box: with the true box the {cam} error is still {true_box:.2f}° "
                         f"(model's box: {err:.2f}°), because in some of the box's columns the strongest "
                         "step is not the top edge but the part/jaw boundary at the bottom (the twin's jaw "
                         "block, render.py, is an assumption: the paper shows its gripper only in Fig. 1)")
    if slope is not None and slope > 0.05:
        words.append(f"with the true box it grows {slope:.2f}° per degree of the part's placement tilt (at 0°: "
                     f"{at0:.2f}°): near the box's ends a column holds the "
                     "part's side, not its top, and the strongest step there is the part/jaw boundary; the twin's "
                     "placement tilt (uniform ±3°) and jaw block are assumptions (noise_profile.yaml, render.py), "
                     "the paper does not give its placement range")
    return "; ".join(words) or "not attributed by this campaign"


def fidelity_rows(rep: dict) -> list[dict[str, Any]]:
    """Figure by figure: the paper's hardware value, the paper's method on the twin (as measured,
    which is what the paper's figures are), their ratio, within 2x or not, and the named source."""
    from screwdrive.executive.studies.report import PAPER

    base = rep.get("baseline")
    if not base:
        return []
    rows: list[dict[str, Any]] = []
    paper_tilt = PAPER_TILT_DEG[part_key(rep)]
    meas = base.get("tilt_error_meas_deg") or base.get("tilt_error_deg") or {}
    for ax in ("x", "y"):
        twin = (meas.get(ax) or {}).get("mean")
        rows.append({"figure": f"Table 2 Δθ{ax} (as measured), °", "paper": paper_tilt[ax][0], "twin": twin,
                     "source": lambda ax=ax: _tilt_source(base, ax)})
    if part_key(rep) == "assembly_object_1":  # the paper measured positions on Object 1 only
        for key, what, table in (("accuracy_meas_mm", "ΔL", PAPER["accuracy_mm"]),
                                 ("repeatability_meas_mm", "r", PAPER["repeatability_mm"])):
            pairs = [(h.get(key), table[h["id"]]) for h in base.get("per_hole", []) if h["id"] in table]
            twin = [t for t, _ in pairs if t is not None]
            paper = [p for _, p in pairs]
            worst = max((max(t / p, p / t) for t, p in pairs if t), default=None)
            rows.append({"figure": f"Table 3 {what} (as measured), mm, mean of {len(paper)} holes",
                         "paper": sum(paper) / len(paper) if paper else 0.0,
                         "twin": sum(twin) / len(twin) if len(twin) == len(pairs) and twin else None,
                         "worst_hole_factor": worst, "source": lambda: _position_source(base)})
    ins, ok = base.get("insertions", 0), base.get("successes", 0)
    planned = base.get("holes_planned", 0)
    rows.append({"figure": "Sec. 6.4 holes screwed OK (fraction)", "paper": 1.0,
                 "twin": (base.get("holes_ok", 0) / planned) if planned else None,
                 "source": lambda: _insertion_source(base, ins, ok)})
    for r in rows:
        r["ratio"] = _ratio(r["twin"], r["paper"])
        r["within"] = r["ratio"] is not None and 1.0 / WITHIN <= r["ratio"] <= WITHIN
        if r.get("worst_hole_factor") is not None:  # every hole, not only their mean
            r["within"] = r["within"] and r["worst_hole_factor"] <= WITHIN
        r["source"] = "" if r["within"] else r["source"]()
    return rows


def _position_source(base: dict) -> str:
    if base.get("cycles_completed", 0) < base.get("cycles", 0):
        return (f"only {base.get('cycles_completed', 0)} of {base.get('cycles', 0)} cycles completed: the tilt "
                "error above sends the arm to a wrongly tilted view")
    return "the measurement chain (simulated OptoTrak, paper Sec. 5.1: ±0.15 mm, z_opt worse when tilted)"


def _insertion_source(base: dict, insertions: int, successes: int) -> str:
    codes = base.get("codes") or {}
    bad = {c: n for c, n in codes.items() if c != "OK"}
    words = []
    if insertions == 0 or base.get("cycles_completed", 0) < base.get("cycles", 0):
        failed = base.get("cycles", 0) - base.get("cycles_completed", 0)
        words.append(f"{failed} cycle(s) stopped before screwing every hole: the arm aligns to the wrongly "
                     "tilted plane above, so the tip meets the part off its axis and height")
    if bad:
        words.append(f"{successes} of {insertions} tightenings OK; the others: "
                     + ", ".join(f"{c} x{n}" for c, n in sorted(bad.items())))
    return "; ".join(words) or "—"


def markdown(rep: dict) -> list[str]:
    """The report's fidelity section (empty without a paper baseline)."""
    rows = fidelity_rows(rep)
    if not rows:
        return []
    L = ["## The twin's fidelity check: the paper's method on the twin vs the paper's hardware", "",
         "| figure | paper (hardware) | paper's method on the twin | twin / paper | within 2x | source, when not |",
         "|---|---|---|---|---|---|"]
    for r in rows:
        twin = "—" if r["twin"] is None else f"{r['twin']:.3f}"
        ratio = "—" if r["ratio"] is None else f"{r['ratio']:.2f}"
        L.append(f"| {r['figure']} | {r['paper']:.2f} | {twin} | {ratio} | {'yes' if r['within'] else 'no'} "
                 f"| {r['source']} |")
    n_in = sum(r["within"] for r in rows)
    L += ["", f"{n_in} of {len(rows)} figures within 2x.", "",
          "Where the paper is silent, this project's implementation of its method chose:", ""]
    L += [f"- {c}" for c in PAPER_METHOD_CHOICES]
    return L + [""]
