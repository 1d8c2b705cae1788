"""The part model: a product variant's CAD a priori data, read from ``trees/parts/*.yaml``.

Part frame: origin at the centre of the top face (the highest face, whose edge the station
cameras see), x along the length, y along the width, z up out of the face. Lengths in the file
and in these dataclasses are millimetres (as CAD gives them); ``holes_m()`` gives metres for
pose maths. The clearance table is ISO 273 (fine / medium / coarse), and
``Hole.max_misalignment_mm`` is the paper's eq. 25 with the chamfer counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np

from screwdrive.spec import schema
from screwdrive.spec.schema import Invalid, Mark, NonNegative, Positive, PositiveInt, Problem, Range, SpecError

Fit = Literal["fine", "medium", "coarse"]

#: ISO 273 clearance hole diameters in mm: screw -> (fine, medium, coarse).
ISO_273_CLEARANCE_MM: dict[str, tuple[float, float, float]] = {
    "M1.6": (1.7, 1.8, 2.0),
    "M2": (2.2, 2.4, 2.6),
    "M2.5": (2.7, 2.9, 3.1),
    "M3": (3.2, 3.4, 3.6),
    "M4": (4.3, 4.5, 4.8),
    "M5": (5.3, 5.5, 5.8),
    "M6": (6.4, 6.6, 7.0),
    "M8": (8.4, 9.0, 10.0),
    "M10": (10.5, 11.0, 12.0),
    "M12": (13.0, 13.5, 14.5),
    "M14": (15.0, 15.5, 16.5),
    "M16": (17.0, 17.5, 18.5),
    "M18": (19.0, 20.0, 21.0),
    "M20": (21.0, 22.0, 24.0),
}
FITS: tuple[str, ...] = ("fine", "medium", "coarse")
#: Registration fits the part's plane pose (PnP, ``plane_pose.estimate_plane_pose``) to the matched
#: holes, which takes three points that are not on one line: a pattern with fewer can be detected
#: but never located, so such a part is refused when it is read.
MIN_REGISTRATION_HOLES = 3
#: Holes closer than this to one line (mm) leave the plane's rotation about that line undetermined.
COLLINEAR_MM = 1.0
#: Screw controller programs: an EDU 2AE-class controller numbers them 0-99, a K-DUCER 1-200.
Program = Annotated[int, Range(ge=0, le=200)]


def _window_problems(window: tuple[float, float] | None, what: str = "torque_window_nm") -> list[Invalid]:
    """A torque window [low, high] whose low end is not below its high end would make every
    tightening NOK, for good (never retried)."""
    if window is None or window[0] < window[1]:
        return []
    return [(what, f"{what} [{window[0]:g}, {window[1]:g}]: the low end must be below the high end")]


@dataclass(frozen=True)
class HoleSettings:
    """How one hole is screwed, where it differs from the screwing leaves' parameters: the
    controller program, the accepted final-torque window [low, high] in N·m, and the tightenings
    allowed before the hole is NOK. None: the leaf's (the tree's) value."""

    program: Program | None = None
    torque_window_nm: tuple[Positive, Positive] | None = None
    attempts: PositiveInt | None = None

    def spec_check(self) -> list[Invalid]:
        return _window_problems(self.torque_window_nm)

    def over(self, base: HoleSettings) -> HoleSettings:
        """These settings where given, ``base``'s elsewhere (a tree's override over the part file's)."""
        return HoleSettings(self.program if self.program is not None else base.program,
                            self.torque_window_nm if self.torque_window_nm is not None else base.torque_window_nm,
                            self.attempts if self.attempts is not None else base.attempts)


def nominal_diameter_mm(screw: str) -> float:
    """Nominal diameter of a metric screw size: 'M4' -> 4.0."""
    if screw not in ISO_273_CLEARANCE_MM:
        raise ValueError(f"unknown screw size {screw!r}; expected one of {', '.join(ISO_273_CLEARANCE_MM)}")
    return float(screw[1:])


def clearance_diameter_mm(screw: str, fit: str) -> float:
    """ISO 273 clearance hole diameter for a screw size and fit class."""
    if fit not in FITS:
        raise ValueError(f"unknown fit class {fit!r}; expected one of {', '.join(FITS)}")
    nominal_diameter_mm(screw)
    return ISO_273_CLEARANCE_MM[screw][FITS.index(fit)]


def max_misalignment_mm(hole_diameter_mm: float, screw_diameter_mm: float, chamfer_mm: float = 0.0) -> float:
    """Paper eq. 25, Delta_max = (D_h - D_s) / 2, where D_h is the chamfer's outer diameter if larger."""
    return (max(hole_diameter_mm, chamfer_mm) - screw_diameter_mm) / 2.0


@dataclass(frozen=True)
class Hole:
    """One screw hole of the CAD pattern, in the part frame (mm)."""

    id: str
    x_mm: float
    y_mm: float
    screw: str
    fit: Fit = "medium"
    z_mm: float = 0.0
    diameter_mm: Positive | None = None  # None: the ISO 273 clearance for (screw, fit)
    chamfer_mm: NonNegative = 0.0  # outer diameter of the entry chamfer; 0 for none
    depth_mm: Positive = 10.0
    # how this hole is screwed, where it differs from the tree's screwing parameters
    program: Program | None = None
    torque_window_nm: tuple[Positive, Positive] | None = None
    attempts: PositiveInt | None = None

    def spec_check(self) -> list[Invalid]:
        return _window_problems(self.torque_window_nm)

    @property
    def settings(self) -> HoleSettings:
        return HoleSettings(self.program, self.torque_window_nm, self.attempts)

    def __post_init__(self) -> None:
        nominal_diameter_mm(self.screw)
        diameter_mm = self.diameter_mm
        if diameter_mm is None:
            diameter_mm = clearance_diameter_mm(self.screw, self.fit)
            object.__setattr__(self, "diameter_mm", diameter_mm)
        if diameter_mm <= nominal_diameter_mm(self.screw):
            raise ValueError(f"hole {self.id}: diameter {diameter_mm} mm leaves no clearance for {self.screw}")
        if self.chamfer_mm and self.chamfer_mm < diameter_mm:
            raise ValueError(f"hole {self.id}: chamfer {self.chamfer_mm} mm is smaller than the hole")

    @property
    def screw_diameter_mm(self) -> float:
        return nominal_diameter_mm(self.screw)

    @property
    def max_misalignment_mm(self) -> float:
        assert self.diameter_mm is not None  # __post_init__ fills in the ISO 273 clearance
        return max_misalignment_mm(self.diameter_mm, self.screw_diameter_mm, self.chamfer_mm)

    @property
    def position_m(self) -> np.ndarray:
        return np.array([self.x_mm, self.y_mm, self.z_mm]) / 1000.0


@dataclass(frozen=True)
class Body:
    length_mm: Positive
    width_mm: Positive
    height_mm: Positive


@dataclass(frozen=True)
class Recess:
    """A pocket in the top face whose floor is the screwing surface (assembly object 2)."""

    outline_mm: list[tuple[float, float]]
    depth_mm: Positive


@dataclass(frozen=True)
class TopFace:
    outline_mm: list[tuple[float, float]]


@dataclass(frozen=True)
class PerceptionSettings:
    """Which perception method the variant uses, and its station detector (ONNX, optional)."""

    method: Literal["default", "paper"] = "default"
    detector: str | None = None  # path to a YOLOv8/11-seg ONNX export, relative to the part file


@dataclass(frozen=True)
class Part:
    """A product variant's CAD a priori data."""

    name: str
    label: str
    top_face: TopFace
    body: Body
    holes: list[Hole]
    recess: Recess | None = None
    description: str = ""
    perception: PerceptionSettings = field(default_factory=PerceptionSettings)
    source: str = ""  # the file it was read from

    def hole(self, hole_id: str) -> Hole:
        for h in self.holes:
            if h.id == hole_id:
                return h
        raise KeyError(f"part {self.name} has no hole {hole_id!r}")

    @property
    def hole_ids(self) -> list[str]:
        return [h.id for h in self.holes]

    def holes_mm(self) -> np.ndarray:
        """Nx3 hole centres in the part frame, mm."""
        return np.array([[h.x_mm, h.y_mm, h.z_mm] for h in self.holes], dtype=float).reshape(-1, 3)

    def holes_m(self) -> np.ndarray:
        return self.holes_mm() / 1000.0

    @property
    def screw_surface_z_mm(self) -> float:
        """Height of the screwing surface in the part frame (negative inside a recess)."""
        return -self.recess.depth_mm if self.recess else 0.0

    def detector_path(self) -> Path | None:
        if not self.perception.detector:
            return None
        p = Path(self.perception.detector)
        return p if p.is_absolute() else Path(self.source).resolve().parent / p


@dataclass(frozen=True)
class _PartFile:
    name: str
    label: str
    top_face: TopFace
    body: Body
    holes: list[Hole]
    recess: Recess | None = None
    description: str = ""
    perception: PerceptionSettings = field(default_factory=PerceptionSettings)


def inside_outline(x: float, y: float, outline: list[tuple[float, float]]) -> bool:
    """Whether (x, y) lies inside the polygon ``outline`` or on its edge (even-odd rule)."""
    inside = False
    n = len(outline)
    for i in range(n):
        (x1, y1), (x2, y2) = outline[i], outline[(i + 1) % n]
        cross = (x2 - x1) * (y - y1) - (y2 - y1) * (x - x1)
        if cross == 0 and min(x1, x2) <= x <= max(x1, x2) and min(y1, y2) <= y <= max(y1, y2):
            return True  # on this edge
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def too_few_to_register(holes: list[Hole]) -> str | None:
    """Why a hole pattern cannot be registered (None when it can): registration needs the part's
    plane pose, from at least three holes not all on one line."""
    n = len(holes)
    if n < MIN_REGISTRATION_HOLES:
        return (f"{n} hole{'s' if n != 1 else ''} cannot be registered: the arm camera locates the part from its "
                f"hole pattern, which takes at least {MIN_REGISTRATION_HOLES} holes not on one line (the plane "
                "pose); list every hole of the part and screw a subset with for_each_hole's `holes:`")
    xy = np.array([[h.x_mm, h.y_mm] for h in holes], dtype=float)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    i, j = np.unravel_index(int(np.argmax(d)), d.shape)
    if d[i, j] <= 0:
        return "every hole is at the same place"
    u = (xy[j] - xy[i]) / d[i, j]
    off_line = np.abs((xy[:, 0] - xy[i, 0]) * u[1] - (xy[:, 1] - xy[i, 1]) * u[0])
    if off_line.max() < COLLINEAR_MM:
        return (f"the {n} holes lie on one line: the arm camera cannot tell the part's tilt about it "
                f"(registration needs {MIN_REGISTRATION_HOLES} holes not on one line); list every hole of the part")
    return None


def load_part(path: str | Path) -> Part:
    """Read a part file; every problem is reported as ``path:line:col`` in one SpecError."""
    data = schema.load(path)
    p = str(path)
    if not isinstance(data, schema.LDict):  # every YAML mapping loads as an LDict
        raise SpecError([Problem(Mark(p, 1, 1), "a part file must be a mapping (name, label, top_face, body, holes)")])
    pf = schema.parse(_PartFile, data, "part", data.mark)
    problems: list[Problem] = []
    if not pf.holes:
        problems.append(Problem(data.value_mark("holes"), "part: a part needs at least one hole"))
    elif (few := too_few_to_register(pf.holes)) is not None:
        problems.append(Problem(data.value_mark("holes"), f"part: {few}"))
    seen: set[str] = set()
    for i, h in enumerate(pf.holes):
        if h.id in seen:
            problems.append(Problem(data["holes"].item_mark(i), f"part: duplicate hole id {h.id!r}"))
        seen.add(h.id)
    if len(pf.top_face.outline_mm) < 3:
        problems.append(Problem(data.value_mark("top_face"), "part: top_face.outline_mm needs at least 3 points"))
    else:  # a hole off the top face would send the arm beside the part
        for i, h in enumerate(pf.holes):
            if not inside_outline(h.x_mm, h.y_mm, pf.top_face.outline_mm):
                problems.append(Problem(data["holes"].item_mark(i), f"part.holes[{i}]: hole {h.id!r} at "
                                        f"({h.x_mm:g}, {h.y_mm:g}) mm is outside the top face outline"))
    if problems:
        raise SpecError(problems)
    return Part(**{k: getattr(pf, k) for k in _PartFile.__dataclass_fields__}, source=str(Path(path).resolve()))
