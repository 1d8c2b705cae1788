"""When a station estimate may be used: the evidence an ``ok`` needs, and the limits it is held to.

API
---
``StationLimits(...)``                                   thresholds (see the fields)
``height_window(T_WS_P, part, tolerance, margin_mm)``    the heights a seated part can have, mm
``check_estimate(measures, limits) -> GateReport``       one camera's gates
``check_cameras(heights_mm, labels, limits, ...)``       the cameras against each other

A wrong tilt reported as ``ok`` sends the arm to a wrongly tilted view, so an estimate is ``ok``
only when every gate passes: the detection lies where the camera model puts the part, the edge
points cover most of the part's width, the line fits them (residual, inlier ratio), the edge
stands out of the noise, the tilt and the height are ones a seated part can have, the label is the
variant's. Otherwise it is ``suspect`` (a number exists but must not be used) with every failed
gate named; ``failed`` (no number at all) is decided before the gates.

The thresholds were set on the tuning split (world seeds 5000-5029, the training looks; docs/
perception.md, "Gates") and are tested on other seeds and on looks no threshold saw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from screwdrive.perception.evidence.view import PlacementTolerance
from screwdrive.perception.part import Part


@dataclass(frozen=True)
class StationLimits:
    """Gate thresholds of one station estimate (defaults: tuned on the tuning split, see above)."""

    min_points: int = 30  # fewer edge points than this is no measurement: failed
    min_coverage: float = 0.6  # inlier columns / columns searched across the part's sure width
    max_rms_px: float = 0.6  # inlier residual about the fitted line
    min_inlier_ratio: float = 0.7
    max_tilt_sigma_deg: float = 0.025  # the slope's standard error from the residuals
    min_snr: float = 4.0  # median inlier gradient / the band's noise gradient
    min_contrast_dn: float = 3.0  # median inlier gradient, DN per px (8-bit)
    min_band_level_dn: float = 24.0  # the band's brightest tenth (8-bit): below it the image is underexposed
    max_tilt_deg: float = 4.0  # |theta_cal|: placement tolerance (3 deg) + 1 deg
    height_mm: tuple[float, float] | None = None  # None: not checked (no camera model)
    min_box_overlap: float = 0.7  # detection box inside the camera model's part box, by area
    min_core_cover: float = 0.7  # the part's always-visible core covered by the detection box
    max_height_disagreement_mm: float = 4.0  # between the cameras, after the tilt correction


@dataclass(frozen=True)
class GateReport:
    """The outcome of the gates: ``ok`` or ``suspect`` with each failed gate's reason."""

    status: str
    reasons: tuple[str, ...] = ()
    measures: dict[str, float] = field(default_factory=dict)

    @property
    def message(self) -> str:
        return "; ".join(self.reasons)


def height_window(T_WS_P: np.ndarray, part: Part, tolerance: PlacementTolerance | None = None,
                  lever_mm: float | None = None, camera_mm: float = 1.5, margin_mm: float = 1.0) -> tuple[float, float]:
    """Alg. 1 heights (WS z of the near top edge's middle, mm) a seated part can give: the nominal
    top face, moved by the seating depth, by the tilt the camera does not measure times its lever
    (half the part's depth as the camera sees it, ``ExpectedView.depth_half_mm``; None: the larger
    half-extent), the camera's height calibration residual and a margin."""
    tol = tolerance or PlacementTolerance()
    z = float(np.asarray(T_WS_P, float)[2, 3]) * 1000.0
    if lever_mm is None:
        pts = np.asarray(part.top_face.outline_mm, float)
        lever_mm = 0.5 * float(max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1])))
    d = tol.z_mm + lever_mm * math.sin(math.radians(max(tol.roll_deg, tol.pitch_deg))) + camera_mm + margin_mm
    return z - d, z + d


def _box_area(b) -> float:
    return max(0.0, b[2] - b[0]) * max(0.0, b[3] - b[1])


def _intersection(a, b) -> float:
    return _box_area((max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])))


def box_measures(box, part_box, core_box) -> dict[str, float]:
    """How a detection box sits against the camera model's boxes: the fraction of it inside the
    part box, and the fraction of the always-visible core it covers."""
    inside = _intersection(box, part_box) / max(_box_area(box), 1e-9)
    core = _intersection(box, core_box) / max(_box_area(core_box), 1e-9)
    return {"box_inside": float(inside), "core_cover": float(core)}


def check_estimate(m: dict[str, float], limits: StationLimits, label: str = "",
                   expected_label: str | None = None) -> GateReport:
    """One camera's gates over its measures (absent measures are not checked):
    ``coverage``, ``rms_px``, ``inlier_ratio``, ``snr``, ``contrast_dn``, ``theta_cal_deg``,
    ``height_mm``, ``box_inside``, ``core_cover``, ``line_in_band``, ``band_p90_dn``."""
    reasons = []

    def has(k):
        return k in m and m[k] is not None and not (isinstance(m[k], float) and math.isnan(m[k]))

    if has("box_inside") and m["box_inside"] < limits.min_box_overlap:
        reasons.append(f"the detection lies outside where the camera model puts the part "
                       f"({m['box_inside']:.0%} of its box inside)")
    if has("core_cover") and m["core_cover"] < limits.min_core_cover:
        reasons.append(f"the detection covers {m['core_cover']:.0%} of the part's always-visible region")
    if has("coverage") and m["coverage"] < limits.min_coverage:
        reasons.append(f"edge points cover {m['coverage']:.0%} of the part's width "
                       f"(< {limits.min_coverage:.0%}): occluded or not the part")
    if has("inlier_ratio") and m["inlier_ratio"] < limits.min_inlier_ratio:
        reasons.append(f"only {m['inlier_ratio']:.0%} of the edge points fit one line "
                       f"(< {limits.min_inlier_ratio:.0%})")
    if has("rms_px") and m["rms_px"] > limits.max_rms_px:
        reasons.append(f"line residual {m['rms_px']:.2f} px > {limits.max_rms_px} px")
    if has("tilt_sigma_deg") and m["tilt_sigma_deg"] > limits.max_tilt_sigma_deg:
        reasons.append(f"the edge is too noisy for the tilt: standard error {m['tilt_sigma_deg']:.3f} deg "
                       f"> {limits.max_tilt_sigma_deg} deg")
    if has("snr") and m["snr"] < limits.min_snr:
        reasons.append(f"edge contrast {m['snr']:.1f}x the noise (< {limits.min_snr}x)")
    if has("contrast_dn") and m["contrast_dn"] < limits.min_contrast_dn:
        reasons.append(f"edge contrast {m['contrast_dn']:.1f} DN/px (< {limits.min_contrast_dn}): "
                       "under-, over-exposed or no edge")
    if has("band_p90_dn") and m["band_p90_dn"] < limits.min_band_level_dn:
        reasons.append(f"underexposed: the edge's band is {m['band_p90_dn']:.0f} DN at its brightest tenth "
                       f"(< {limits.min_band_level_dn:g} DN)")
    if has("line_in_band") and m["line_in_band"] < 1.0:
        reasons.append("the fitted line leaves the band the camera model allows")
    if has("theta_cal_deg") and abs(m["theta_cal_deg"]) > limits.max_tilt_deg:
        reasons.append(f"tilt {m['theta_cal_deg']:+.2f} deg beyond +-{limits.max_tilt_deg} deg")
    if has("height_mm") and limits.height_mm is not None:
        lo, hi = limits.height_mm
        if not lo <= m["height_mm"] <= hi:
            reasons.append(f"height {m['height_mm']:.1f} mm outside {lo:.1f}..{hi:.1f} mm")
    if expected_label is not None and label != expected_label:
        reasons.append(f"label {label!r} is not the variant's part {expected_label!r}")
    return GateReport("suspect" if reasons else "ok", tuple(reasons), dict(m))


def check_cameras(heights_mm: dict[str, float], labels: dict[str, str], limits: StationLimits,
                  height_window_mm: tuple[float, float] | None = None,
                  combined_height_mm: float | None = None) -> GateReport:
    """The cameras against each other: the same label, top-face heights (each corrected for where
    its edge lies) that agree, and a combined height a seated part can have."""
    reasons = []
    if len(set(labels.values())) > 1:
        reasons.append("the cameras see different parts: " + ", ".join(f"{c} {lab!r}" for c, lab in labels.items()))
    if len(heights_mm) > 1:
        spread = max(heights_mm.values()) - min(heights_mm.values())
        if spread > limits.max_height_disagreement_mm:
            reasons.append("the cameras disagree on the height by "
                           f"{spread:.1f} mm (> {limits.max_height_disagreement_mm} mm)")
    if combined_height_mm is not None and height_window_mm is not None:
        lo, hi = height_window_mm
        if not lo <= combined_height_mm <= hi:
            reasons.append(f"top-face height {combined_height_mm:.1f} mm outside {lo:.1f}..{hi:.1f} mm")
    return GateReport("suspect" if reasons else "ok", tuple(reasons),
                      {f"height_{c}": h for c, h in heights_mm.items()})
