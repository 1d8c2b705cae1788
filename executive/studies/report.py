"""Writing a campaign: ``report.json``, ``report.md`` and PNG plots (matplotlib, optional)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, TypedDict

from screwdrive.executive.studies import fidelity


class _PaperFigures(TypedDict):
    iou: dict[str, tuple[float, float]]  # camera -> (mean, SD)
    tilt_error_deg: dict[str, tuple[float, float]]  # axis -> (mean, SD)
    accuracy_mm: dict[str, float]  # hole id -> ΔL
    repeatability_mm: dict[str, float]  # hole id -> r


PAPER: _PaperFigures = {  # the paper's real-hardware figures (Tables 1-3, Sec. 6.4), Assembly Object 1
    "iou": {"c1": (0.973, 0.004), "c2": (0.944, 0.008)},
    "tilt_error_deg": {"x": (0.07, 0.06), "y": (0.13, 0.07)},
    "accuracy_mm": {"1": 0.47, "2": 0.39, "3": 0.36, "4": 0.50, "5": 0.21, "6": 0.34, "7": 0.24, "8": 0.41},
    "repeatability_mm": {"1": 1.55, "2": 1.37, "3": 1.41, "4": 1.44, "5": 1.56, "6": 1.66, "7": 1.68, "8": 1.55},
}
TARGETS = {"accuracy_mm": 0.15, "repeatability_mm": 0.4, "tilt_error_deg": 0.05}


def _f(v: Any, nd: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{nd}f}"


def _ratio(a, b) -> str:
    if a is None or b is None or b == 0:
        return "—"
    return f"{a / b:.2f}"


def targets_check(rep: dict) -> list[str]:
    """Plain sentences: which of the issue's targets the default pipeline met or missed."""
    out = []
    for h in rep["per_hole"]:
        if h.get("accuracy_mm") is not None and h["accuracy_mm"] > TARGETS["accuracy_mm"]:
            out.append(f"hole {h['id']}: accuracy {h['accuracy_mm']:.3f} mm > {TARGETS['accuracy_mm']} mm")
        if h.get("repeatability_mm") is not None and h["repeatability_mm"] > TARGETS["repeatability_mm"]:
            out.append(f"hole {h['id']}: repeatability {h['repeatability_mm']:.3f} mm > "
                       f"{TARGETS['repeatability_mm']} mm")
    for ax in ("x", "y"):
        m = rep["tilt_error_deg"][ax]["mean"]
        if m is not None and m > TARGETS["tilt_error_deg"]:
            out.append(f"tilt error about {ax}: {m:.3f} deg > {TARGETS['tilt_error_deg']} deg")
    if rep["successes"] != rep["insertions"] or rep["holes_ok"] != rep["holes_planned"]:
        out.append(f"insertions: {rep['successes']}/{rep['insertions']} tightenings OK, "
                   f"{rep['holes_ok']}/{rep['holes_planned']} holes OK")
    return out


def _executor_note(rep: dict) -> str:
    """`` on ray:head:6379, 1 cycle retried after a lost worker`` (nothing for the local pool)."""
    if rep.get("executor", "local") == "local":
        return ""
    n, lost = rep.get("retried", 0), rep.get("lost", 0)
    return (f" on {rep['executor']}, {n} cycle(s) retried after a lost worker"
            + (f", {lost} lost (reported as errors)" if lost else ""))


def markdown(rep: dict) -> str:
    base = rep.get("baseline")
    L = [f"# Campaign: {rep['tree']} — {rep['cycles']} cycles, seeds {rep['seeds'][0]}..{rep['seeds'][-1]}", ""]
    L.append(f"Method `{rep['method']}`" + (f", baseline `{base['method']}` on the same seeds" if base else "")
             + f". Wall time {rep['wall_s']:.1f} s with {rep['jobs']} job(s)" + _executor_note(rep)
             + ". Noise profile: "
             f"`{rep.get('noise_profile', 'devices/sim/noise_profile.yaml')}`"
             + (f", overrides {json.dumps(rep['noise_override'])}" if rep.get("noise_override") else "") + ".")
    L.append("")
    hdr = "| | this | " + ("baseline | ratio | " if base else "") + "paper (hardware) |"
    sep = "|---|---|" + ("---|---|" if base else "") + "---|"

    def row(name, a, b, p, nd=3):
        cells = [name, a if isinstance(a, str) else _f(a, nd)]
        if base:
            cells += [b if isinstance(b, str) else _f(b, nd), _ratio(a, b) if not isinstance(a, str) else "—"]
        cells.append(p)
        return "| " + " | ".join(cells) + " |"

    L += ["## Table 1: station segmentation IoU (mean ± SD)", "", hdr, sep]
    for cam, v in rep["iou"].items():
        bv = base["iou"].get(cam, {}) if base else {}
        pm = PAPER["iou"].get(cam)
        L.append(row(cam, f"{_f(v['mean'])} ± {_f(v['sd'])}",
                     f"{_f(bv.get('mean'))} ± {_f(bv.get('sd'))}" if base else None,
                     f"{pm[0]} ± {pm[1]}" if pm else "—"))
    L += ["", "## Table 2: orientation error |estimated − reference| (deg, mean ± SD)", "", hdr, sep]

    def pm_sd(v: dict | None) -> str:
        return "—" if not v or v.get("mean") is None else f"{_f(v['mean'])} ± {_f(v['sd'])}"

    for key, what in (("tilt_error_deg", "true"), ("tilt_error_meas_deg", "as measured"),
                      ("tilt_error_refined_deg", "refined by the arm's yaw, true")):
        if not rep.get(key):
            continue
        for ax in ("x", "y"):
            v = rep[key][ax]
            bv = (base.get(key) or {}).get(ax) if base else None
            pm = fidelity.PAPER_TILT_DEG[fidelity.part_key(rep)][ax]
            cells = [f"Δθ{ax} ({what})", pm_sd(v)]
            if base:
                cells += [pm_sd(bv), _ratio(v.get("mean"), (bv or {}).get("mean"))]
            cells.append(f"{pm[0]} ± {pm[1]}")
            L.append("| " + " | ".join(cells) + " |")
    L += ["", "True: against the twin's true plane. As measured: against the plane the simulated OptoTrak "
          "measures (noisy markers, eqs. 13-16), as the paper's Table 2 is; this is what compares with the paper. "
          "Refined: the station's tilt with each camera's yaw coupling (`calibrate angle`) removed at the yaw the "
          "arm registered, after the holes are registered (`/station/check`), and expressed at that yaw as the "
          "part's normal makes it with the WS axes (eqs. 15-16, the reference's convention)."]
    if rep.get("station_check_failed") is not None:
        L += ["", f"Station self-check (station tilt against the registered plane): {rep['station_check_failed']} "
              f"of {rep['cycles']} cycles disagreed beyond the bound."]
    L += ["", "## Table 3: ISO 9283 position accuracy ΔL and repeatability r per hole (mm, local frame)", ""]
    cols = "| hole | n | ΔL | r | ΔL xy | r xy | ΔL meas | r meas |" \
        + (" ΔL base | r base | ΔL base meas | r base meas |" if base else "") + " ΔL paper | r paper |"
    L += [cols, "|" + "---|" * (cols.count("|") - 1)]
    bh = {h["id"]: h for h in base["per_hole"]} if base else {}
    for h in rep["per_hole"]:
        cells = [h["id"], str(h["n"]), _f(h.get("accuracy_mm")), _f(h.get("repeatability_mm")),
                 _f(h.get("accuracy_xy_mm")), _f(h.get("repeatability_xy_mm")),
                 _f(h.get("accuracy_meas_mm")), _f(h.get("repeatability_meas_mm"))]
        if base:
            b = bh.get(h["id"], {})
            cells += [_f(b.get("accuracy_mm")), _f(b.get("repeatability_mm")),
                      _f(b.get("accuracy_meas_mm")), _f(b.get("repeatability_meas_mm"))]
        cells += [_f(PAPER["accuracy_mm"].get(h["id"]), 2), _f(PAPER["repeatability_mm"].get(h["id"]), 2)]
        L.append("| " + " | ".join(cells) + " |")
    L += ["", "True: the true screwdriver tip at contact (twin truth), in the paper's local frame "
          "(eqs. 21-24) from three true part points; reference: the commanded contact point (CAD hole, "
          "pressed 0.5 mm along its axis). `xy`: in the screwing surface only (what Fig. 8 shows). "
          "Meas: as the paper measured it: the touch probe's fitted tip and the local frame from the "
          "simulated OptoTrak's noisy markers M6-M8 (`executive/studies/measurement.py`); the paper's "
          "figures compare with these.", ""]
    L += ["## Section 6.4: insertion success", "", hdr, sep]
    L.append(row("tightenings OK / tightenings", f"{rep['successes']}/{rep['insertions']}",
                 f"{base['successes']}/{base['insertions']}" if base else None, "400/400"))
    L.append(row("holes OK / holes", f"{rep['holes_ok']}/{rep['holes_planned']}",
                 f"{base['holes_ok']}/{base['holes_planned']}" if base else None, "400/400"))
    L.append(row("cycles completed", f"{rep['cycles_completed']}/{rep['cycles']}",
                 f"{base['cycles_completed']}/{base['cycles']}" if base else None, "50/50"))
    L += ["", "## Cycle time", "", hdr, sep]
    L.append(row("cycle time (virtual s, mean)", rep["cycle_time_s"]["mean"],
                 base["cycle_time_s"]["mean"] if base else None, "—", 1))
    L.append(row("station branch (s, mean)", rep["station_branch_s"]["mean"],
                 base["station_branch_s"]["mean"] if base else None, "—"))
    L.append(row("saved by running it beside navigation (s, mean)", rep["parallel_saving_s"]["mean"],
                 base["parallel_saving_s"]["mean"] if base else None, "—"))
    L += ["", "Station branch = lights + capture (virtual) + station perception compute (measured here).", ""]
    L += fidelity.markdown(rep)
    miss = targets_check(rep)
    L += ["## Targets", ""]
    L += [f"- MISSED: {m}" for m in miss] or ["- all met"]
    if rep.get("attribution"):
        L += ["", "## Error budget (one source on at a time)", "",
              "| source | share of per-hole error² | mean ΔL | mean r | Δθx | Δθy | tightenings OK |",
              "|---|---|---|---|---|---|---|"]
        for s in rep["attribution"]["sources"]:
            tilt = s.get("tilt_error_deg") or {}
            L.append(f"| {s['source']} | {_f(s['share'], 2)} | {_f(s['accuracy_mm'])} | {_f(s['repeatability_mm'])} "
                     f"| {_f(tilt.get('x'))} | {_f(tilt.get('y'))} | {s['successes']}/{s['insertions']} |")
        L += ["", rep["attribution"]["note"]]
    if rep.get("dominant_source"):
        L += ["", f"Dominant error source (per-hole error): **{rep['dominant_source']}**."]
        sources = [s for s in rep["attribution"]["sources"] if s["source"] != "all off" and s.get("tilt_error_deg")]
        if sources:
            worst = max(sources, key=lambda s: s["tilt_error_deg"]["x"] ** 2 + s["tilt_error_deg"]["y"] ** 2)
            L += [f"Dominant source of the station tilt error: **{worst['source']}** (alone: Δθx "
                  f"{_f(worst['tilt_error_deg']['x'])}°, Δθy {_f(worst['tilt_error_deg']['y'])}°)."]
    if rep.get("errors"):
        L += ["", "## Cycles that raised", ""] + [f"- seed {e['seed']}: {e['error']}" for e in rep["errors"]]
    return "\n".join(L) + "\n"


def _sidecar(png: Path, data: dict) -> None:
    """The numbers a figure draws, beside it (``x.png`` -> ``x_data.json``): what a reader or a test
    checks, since a picture cannot be."""
    png.with_name(png.stem + "_data.json").write_text(json.dumps(data, indent=1, default=float))


def fig8_data(r: dict, measured: bool) -> list[dict]:
    """Per hole: the attained tips in the screwing plane relative to the commanded point (so the
    bias shows, not only the scatter about the barycentre), the barycentre (= bias), ΔL and r."""
    dev_key, bias_key, acc_key, rep_key = (
        ("deviations_xy_meas_mm", "bias_meas_mm", "accuracy_meas_mm", "repeatability_meas_mm") if measured
        else ("deviations_xy_mm", "bias_mm", "accuracy_mm", "repeatability_mm"))
    out = []
    for h in r["per_hole"]:
        bias = (h.get(bias_key) or [0.0, 0.0, 0.0])[:2]
        pts = [[d[0] + bias[0], d[1] + bias[1]] for d in h.get(dev_key) or []]
        out.append({"hole": h["id"], "points_mm": pts, "barycentre_mm": list(bias), "accuracy_mm": h.get(acc_key),
                    "repeatability_mm": h.get(rep_key)})
    return out


def tilt_data(cycles: dict[str, list[dict]]) -> dict[str, dict[str, list[float]]]:
    """Per method: the station's roll and pitch errors (est - true), and the refined ones if any."""
    out = {}
    for name, cs in cycles.items():
        ok = [c for c in cs if c.get("tilt_est") and c.get("tilt_true")]
        d = {"roll": [c["tilt_est"][0] - c["tilt_true"][0] for c in ok],
             "pitch": [c["tilt_est"][1] - c["tilt_true"][1] for c in ok]}
        ref = [c for c in ok if c.get("tilt_refined")]
        if ref:
            d["roll_refined"] = [c["tilt_refined"][0] - c["tilt_true"][0] for c in ref]
            d["pitch_refined"] = [c["tilt_refined"][1] - c["tilt_true"][1] for c in ref]
        out[name] = d
    return out


def plots(rep: dict, cycles: dict[str, list[dict]], out: Path) -> list[str]:
    """Fig. 8 per method (with its bias), the tilt errors per method on their own axes. Each PNG
    gets a JSON sidecar with the numbers it draws. Returns the files written."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    written = []
    variants = [(label + m, r, m) for label, r in (("", rep), ("_baseline", rep.get("baseline")))
                for m in ("", "_measured")]
    for label, r, measured in variants:
        if not r:
            continue
        data = fig8_data(r, bool(measured))
        if measured and not any(h["points_mm"] for h in data):
            continue
        cols = math.ceil(len(data) / 2)
        fig, axes = plt.subplots(2, cols, figsize=(3.2 * cols, 6.6), squeeze=False)
        for ax, h in zip(axes.ravel(), data, strict=False):
            pts, (bx, by), rr = h["points_mm"], h["barycentre_mm"], h["repeatability_mm"]
            if pts:
                xs, ys = zip(*pts, strict=True)
                ax.scatter(xs, ys, s=8, alpha=0.7, label="attained tips")
            ax.plot([0], [0], "k+", ms=10, label="commanded")
            ax.plot([bx], [by], "rx", ms=8, label="barycentre")
            if bx or by:
                ax.annotate("", (bx, by), (0, 0), arrowprops={"arrowstyle": "->", "color": "r"})
            reach = max([abs(v) for p in pts for v in p] + [abs(bx) + (rr or 0), abs(by) + (rr or 0), 1e-3])
            if rr:
                ax.add_patch(plt.Circle((bx, by), rr, fill=False, ls="--", color="k"))
            lim = reach * 1.15
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
            ax.set_aspect("equal")
            ax.set_title(f"hole {h['hole']}: ΔL = {_f(h['accuracy_mm'])}, r = {_f(rr)} mm", fontsize=9)
            ax.set_xlabel("Δx / mm", fontsize=8)
            ax.set_ylabel("Δy / mm", fontsize=8)
            ax.tick_params(labelsize=7)
        axes.ravel()[0].legend(fontsize=6, loc="upper left")
        fig.suptitle(f"Fig. 8 on the twin ({r['method']}, {'as measured' if measured else 'true'}): attained tips "
                     "about the commanded point (+); x: barycentre (the bias, ΔL in-plane), dashed: r about it",
                     fontsize=9)
        fig.tight_layout()
        p = out / f"fig8_repeatability{label}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        _sidecar(p, {"method": r["method"], "measured": bool(measured), "holes": data})
        written.append(p.name)
    td = tilt_data(cycles)
    if td:
        fig, axes = plt.subplots(len(td), 2, figsize=(9, 3.0 * len(td)), squeeze=False)
        for row, (name, d) in zip(axes, td.items(), strict=True):
            for ax, what in zip(row, ("roll", "pitch"), strict=True):
                ax.hist(d[what], bins=20, alpha=0.6, label="station")
                if d.get(f"{what}_refined"):
                    ax.hist(d[f"{what}_refined"], bins=20, alpha=0.6, label="refined by the arm's yaw")
                ax.axvline(0.0, color="k", lw=0.8)
                ax.set_title(f"{name}: {what} error (est − true) / deg", fontsize=9)  # each method its own axes
                ax.tick_params(labelsize=7)
                ax.legend(fontsize=7)
        fig.tight_layout()
        p = out / "tilt_errors.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        _sidecar(p, {"methods": td})
        written.append(p.name)
    return written


def capability_plot(rows: list[dict], screws: list[str], fits: list[str], path: Path) -> bool:
    """Predicted insertion success per screw and fit, with each bar's 95 % interval (Clopper-Pearson:
    a finite number of contacts cannot show 100 %) and its margin (allowance minus the 99th
    percentile misalignment). A JSON sidecar holds the numbers. False without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(8, 4.0))
    w = 0.8 / len(fits)
    bars = []
    for j, f in enumerate(fits):
        rs = [next(r for r in rows if r["screw"] == s and r["fit"] == f) for s in screws]
        v = np.array([100 * (r["success"] or 0.0) for r in rs])
        lo = np.array([100 * (r["success_ci95"][0] or 0.0) for r in rs])
        hi = np.array([100 * (r["success_ci95"][1] or 0.0) for r in rs])
        x = np.arange(len(screws)) + j * w
        ax.bar(x, v, w, label=f, yerr=[v - lo, hi - v], capsize=3, error_kw={"lw": 0.8})
        for xi, r in zip(x, rs, strict=True):
            if r.get("margin_p99_mm") is not None:
                ax.text(xi, 2, f"{r['margin_p99_mm']:+.2f}", rotation=90, ha="center", va="bottom", fontsize=6)
        bars += [{"screw": r["screw"], "fit": f, "success": r["success"], "ci95": r["success_ci95"],
                  "margin_p99_mm": r.get("margin_p99_mm"), "n": r["n"]} for r in rs]
    ax.set_xticks(np.arange(len(screws)) + w * (len(fits) - 1) / 2, screws)
    ax.set_ylabel("predicted insertion success / %")
    ax.set_ylim(0, 105)
    ax.legend(title="ISO 273 fit", fontsize=8)
    ax.set_title("Which screws can this cell drive? (twin, eq. 25 with chamfer; bars: 95 % interval; "
                 "text: margin mm at p99)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    _sidecar(path, {"bars": bars})
    return True


def write(rep: dict, cycles: dict[str, list[dict]], out: Path) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    files = plots(rep, cycles, out)
    rep["plots"] = files
    slim = {k: v for k, v in rep.items()}
    (out / "report.json").write_text(json.dumps(slim, indent=1, default=float))
    (out / "report.md").write_text(markdown(rep))
    (out / "cycles.json").write_text(json.dumps(cycles, default=float))
    return ["report.json", "report.md", "cycles.json", *files]
