"""Categories 1-4: mutated copies of the shipped tree, part, cell and scenario files.

Each case copies the shipped files into its own sandbox, changes one value (or one structure) of
one file, and runs the sandbox's tree. A value's rule (``values.RULES``, with per-file bounds
here) says whether the change must be refused; otherwise the case counts only crashes.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

from screwdrive.executive.studies.adversarial.outcome import MAY, REFUSE, Case, Step, cli
from screwdrive.executive.studies.adversarial.values import (
    RULES,
    Rule,
    dump,
    leaves,
    load_shipped,
    path_text,
    pick,
    sandbox,
    set_path,
)

TREE = "assembly_object_1.yaml"
PART = "parts/assembly_object_1.yaml"
CELL = "cells/sim.yaml"
#: the part's top face is 150 x 100 mm: a hole outside it must be refused
PART_RULES = {"x_mm": Rule("float", lo=-75.0, hi=75.0), "y_mm": Rule("float", lo=-50.0, hi=50.0)}
#: a structural change: (label, must refuse, what it does to the loaded YAML)
Structural = tuple[str, bool, Callable[[random.Random, Any], None]]


def _mutate(r: random.Random, data: Any, rules: dict[str, Rule], structural: list[Structural],
            only: tuple[str, ...] = ()) -> tuple[str, bool]:
    """Change one value of ``data`` (or, one time in four, its structure); the label and whether
    the product must refuse the result."""
    if structural and r.random() < 0.25:
        label, refuse, change = r.choice(structural)
        change(r, data)
        return label, refuse
    found = [(p, k) for p, k in leaves(data) if not only or k in only]
    path, key = r.choice(found)
    chosen = pick(r, rules.get(key, RULES[key]))
    set_path(data, path, chosen.value)
    return f"{path_text(path)} = {chosen.label}", chosen.refuse


def _case_dir(work: Path, category: str, i: int) -> Path:
    d = work / category / f"case{i:03d}"
    d.mkdir(parents=True)
    return d


def _run_args(box: Path, out: Path, *extra: str) -> tuple[str, ...]:
    return ("run", str(box / TREE), "--no-trace", "--quiet", "--out", str(out), *extra)


def _delete_key(mapping_path: tuple[str, ...]) -> Callable[[random.Random, Any], None]:
    def change(r: random.Random, data: Any) -> None:
        node = data
        for p in mapping_path:
            node = node[p]
        if isinstance(node, dict) and node:
            del node[r.choice(list(node))]
    return change


# -- 1: tree files ------------------------------------------------------------------------------
def _reverse_torque(r: random.Random, data: Any) -> None:
    data["parameters"]["torque_min_nm"], data["parameters"]["torque_max_nm"] = 2.5, 1.9


def _part_nowhere(r: random.Random, data: Any) -> None:
    data["part"] = "parts/no_such_part.yaml"


def _children_scalar(r: random.Random, data: Any) -> None:
    data["tree"]["selector"]["children"] = r.choice(([], "children", 3, None))


TREE_STRUCTURAL: list[Structural] = [
    ("torque window reversed (min 2.5 > max 1.9)", True, _reverse_torque),
    ("part: points at a missing file", True, _part_nowhere),
    ("root children: empty / scalar / null", True, _children_scalar),
    ("a parameter deleted", False, _delete_key(("parameters",))),
]


def tree_cases(r: random.Random, work: Path, n: int) -> list[Case]:
    """Mutated trees/assembly_object_1.yaml (its parameters and nodes) or its screw_hole subtree's
    speed and approach; ``validate`` then a 5 s ``run``."""
    cases = []
    for i in range(n):
        d = _case_dir(work, "tree", i)
        box = sandbox(d / "trees")
        if r.random() < 0.2:
            rel, data = "subtrees/screw_hole.yaml", load_shipped("subtrees/screw_hole.yaml")
            label, refuse = _mutate(r, data, {}, [], only=("speed", "approach_mm"))
        else:
            rel, data = TREE, load_shipped(TREE)
            label, refuse = _mutate(r, data, {}, TREE_STRUCTURAL)
        (box / rel).write_text(dump(data), encoding="utf-8")
        steps = (Step(cli("validate", str(box / TREE)), REFUSE if refuse else frozenset({0, 2})),
                 Step(cli(*_run_args(box, d / "out", "--max-time", "5")), REFUSE if refuse else MAY))
        cases.append(Case("tree", f"{rel}: {label}", steps))
    return cases


# -- 2: part files ------------------------------------------------------------------------------
def _duplicate_hole(r: random.Random, data: Any) -> None:
    data["holes"][1]["id"] = data["holes"][0]["id"]


def _add_diameter(r: random.Random, data: Any) -> None:
    hole = r.choice(data["holes"])
    hole["diameter_mm"] = pick(r, RULES["diameter_mm"]).value


def _no_holes(r: random.Random, data: Any) -> None:
    data["holes"] = r.choice(([], None, "holes"))


def _outline_degenerate(r: random.Random, data: Any) -> None:
    data["top_face"]["outline_mm"] = r.choice(([], [[0, 0]], [[0, 0], [0, 0], [0, 0]]))


PART_STRUCTURAL: list[Structural] = [
    ("two holes share an id", True, _duplicate_hole),
    ("a hole's diameter_mm set to a hostile value (may)", False, _add_diameter),
    ("holes: empty / null / scalar", False, _no_holes),
    ("top face outline degenerate (empty, a point, zero area)", True, _outline_degenerate),
]


def part_cases(r: random.Random, work: Path, n: int) -> list[Case]:
    """Mutated trees/parts/assembly_object_1.yaml (dimensions, holes, diameters); a 5 s ``run``."""
    cases = []
    for i in range(n):
        d = _case_dir(work, "part", i)
        box = sandbox(d / "trees")
        data = load_shipped(PART)
        label, refuse = _mutate(r, data, PART_RULES, PART_STRUCTURAL)
        (box / PART).write_text(dump(data), encoding="utf-8")
        steps = (Step(cli(*_run_args(box, d / "out", "--max-time", "5")), REFUSE if refuse else MAY),)
        cases.append(Case("part", f"{PART}: {label}", steps))
    return cases


# -- 3: cell files ------------------------------------------------------------------------------
def _real_base(key: str) -> Callable[[random.Random, Any], None]:
    """The base switched to the MiR REST adapter on loopback, with one hostile option."""
    def change(r: random.Random, data: Any) -> None:
        options = {"host": "127.0.0.1", "port": 9, "timeout_s": 1.0, "poll_s": 0.2}
        options[key] = pick(r, RULES[key]).value
        data["devices"]["base"] = {"type": "mir_rest", "options": options}
        data["clock"] = "wall"
    return change


def _unknown_type(r: random.Random, data: Any) -> None:
    data["devices"][r.choice(list(data["devices"]))] = {"type": r.choice(("bogus", "", None, 3))}


CELL_STRUCTURAL: list[Structural] = [
    ("base on mir_rest, hostile port (may)", False, _real_base("port")),
    ("base on mir_rest, hostile timeout_s (may)", False, _real_base("timeout_s")),
    ("base on mir_rest, hostile poll_s (may)", False, _real_base("poll_s")),
    ("a device of an unknown type", True, _unknown_type),
    ("a device deleted", False, _delete_key(("devices",))),
]


def cell_cases(r: random.Random, work: Path, n: int) -> list[Case]:
    """Mutated trees/cells/sim.yaml (tick_hz, ports, intrinsics, calibration, geometry); a 5 s run."""
    cases = []
    for i in range(n):
        d = _case_dir(work, "cell", i)
        box = sandbox(d / "trees")
        data = load_shipped(CELL)
        label, refuse = _mutate(r, data, {}, CELL_STRUCTURAL)
        (box / CELL).write_text(dump(data), encoding="utf-8")
        args = _run_args(box, d / "out", "--cell", str(box / CELL), "--max-time", "5", "--setup-timeout", "5")
        cases.append(Case("cell", f"{CELL}: {label}", (Step(cli(*args), REFUSE if refuse else MAY),)))
    return cases


# -- 4: scenario files --------------------------------------------------------------------------
def _both_triggers(r: random.Random, data: Any) -> None:
    faults = data.setdefault("faults", []) or [{"kind": "nok", "hole": "1"}]
    faults[0]["at"] = {"time": 1.0, "phase": "docking"}
    data["faults"] = faults


def _no_trigger(r: random.Random, data: Any) -> None:
    faults = data.setdefault("faults", []) or [{"kind": "nok", "hole": "1"}]
    faults[0]["at"] = {"delay_s": 1.0}
    data["faults"] = faults


def _extra_fault(r: random.Random, data: Any) -> None:
    kind = r.choice(RULES["kind"].choices)
    at = r.choice(({"time": round(r.uniform(0, 80), 2)},
                   {"phase": r.choice(RULES["phase"].choices), "occurrence": r.randint(1, 4)}))
    fault: dict[str, Any] = {"kind": kind, "at": at, "clear_after_s": round(r.uniform(0, 10), 2)}
    fault.update({"device": r.choice(RULES["device"].choices)} if kind in ("device_drop", "device_slow") else {})
    fault.update({"hole": str(r.randint(1, 8))} if kind in ("nok", "glare") else {})
    fault.update({"x_mm": 0.0, "y_mm": 0.0} if kind == "extra_blob" else {})
    data["faults"] = [*(data.get("faults") or []), fault]


SCENARIO_STRUCTURAL: list[Structural] = [
    ("a trigger with both time and phase", True, _both_triggers),
    ("a trigger with neither time nor phase", True, _no_trigger),
    ("an extra random (valid) fault", False, _extra_fault),
]


def scenario_cases(r: random.Random, work: Path, n: int) -> list[Case]:
    """Mutated trees/scenarios/*.yaml (times, windows, kinds); a 120 s run whose JSON must show no
    double screw."""
    from screwdrive.trees import trees_root

    names = sorted(p.name for p in (trees_root() / "scenarios").glob("*.yaml"))
    cases = []
    for i in range(n):
        d = _case_dir(work, "scenario", i)
        box = sandbox(d / "trees")
        rel = f"scenarios/{r.choice(names)}"
        data = load_shipped(rel)
        label, refuse = _mutate(r, data, {}, SCENARIO_STRUCTURAL)
        (box / rel).write_text(dump(data), encoding="utf-8")
        args = _run_args(box, d / "out", "--scenario", str(box / rel), "--max-time", "120", "--json")
        step = Step(cli(*args), REFUSE if refuse else MAY, check_double_screws=True)
        cases.append(Case("scenario", f"{rel}: {label}", (step,)))
    return cases
