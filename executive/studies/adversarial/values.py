"""Hypothesis-like value choices for a field, YAML mutation, and the sandbox of shipped files.

A field's rule says what it holds (a finite number in bounds, an integer, a flag, one of some
names, a free name); :func:`pick` draws a hostile value for it (NaN, infinities, zero, negative,
huge, wrong types, unicode, empty) and says whether the product must refuse it. Only values a
rule rules out are "must refuse"; the rest may be accepted, so those cases count only crashes.
"""

from __future__ import annotations

import math
import random
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from screwdrive.devices.sim.scenario import DEVICES, NOK_CODES

RuleKind = Literal["float", "int", "bool", "choice", "name"]
Path_ = tuple[str | int, ...]


@dataclass(frozen=True)
class Rule:
    """What a field holds: numbers within [lo, hi] (lo excluded when ``open_lo``), or names."""

    kind: RuleKind
    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    choices: tuple[str, ...] = ()

    def allows(self, value: float) -> bool:
        if self.lo is not None and (value < self.lo or (self.open_lo and value == self.lo)):
            return False
        return self.hi is None or value <= self.hi


@dataclass(frozen=True)
class Pick:
    value: Any
    label: str
    refuse: bool


POS = Rule("float", lo=0.0, open_lo=True)
NONNEG = Rule("float", lo=0.0)
REAL = Rule("float")
COUNT = Rule("int", lo=1)
NAME = Rule("name")
FAULT_KINDS = ("base_safety_stop", "base_estop", "arm_protective_stop", "device_drop", "device_slow", "nok",
               "glare", "extra_blob", "operator_ack")

#: rules by key name, for every file kind (a list's items take their key's rule)
RULES: dict[str, Rule] = {
    **dict.fromkeys(("tick_hz", "fx", "fy", "length_mm", "width_mm", "height_mm", "depth_mm", "factor", "speed",
                     "camera_standoff_m", "approach_clearance_m", "approach_mm", "drive_timeout_s", "seconds",
                     "timeout_s", "poll_s", "result_timeout_s"), POS),
    "diameter_mm": Rule("float", lo=4.0, open_lo=True),  # must leave clearance for an M4
    **dict.fromkeys(("time", "delay_s", "clear_after_s", "reset_after_s", "chamfer_mm"), NONNEG),
    "torque_min_nm": Rule("float", lo=0.0, hi=2.5),  # at most the tree's torque_max_nm
    "torque_max_nm": Rule("float", lo=1.9, open_lo=True),  # above the tree's torque_min_nm
    **dict.fromkeys(("x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg", "cx", "cy", "k1", "k2",
                     "y_ref_px", "delta_cal_deg", "xyz", "rpy_deg", "eye", "target", "home_q", "start_pose",
                     "dock_pose", "outline_mm", "ws1", "home"), REAL),
    **dict.fromkeys(("width", "height", "occurrence", "attempts", "screw_attempts", "perceive_attempts",
                     "max_attempts", "baudrate"), COUNT),
    "program": Rule("int", lo=0, hi=99),
    "port": Rule("int", lo=1, hi=65535),
    **dict.fromkeys(("safety_stops", "calibration_seed", "max_ticks_to_halt"), Rule("int", lo=0)),
    **dict.fromkeys(("memory", "require_ack", "require_all_visible", "resumed", "synchronise"), Rule("bool")),
    "kind": Rule("choice", choices=FAULT_KINDS),
    "phase": Rule("choice", choices=("navigating", "docking", "arm_moving", "tightening", "capturing")),
    "device": Rule("choice", choices=DEVICES),
    "code": Rule("choice", choices=NOK_CODES),
    "method": Rule("choice", choices=("default", "paper")),
    "on_failure": Rule("choice", choices=("continue", "stop")),
    "arm_ack": Rule("choice", choices=("operator", "auto")),
    "clock": Rule("choice", choices=("auto", "virtual", "wall")),
    "screw": Rule("choice", choices=("M3", "M4", "M5", "M6")),
    "fit": Rule("choice", choices=("fine", "medium", "coarse")),
    "measures": Rule("choice", choices=("roll", "pitch")),
    "policy": Rule("choice", choices=("success_on_all", "success_on_one")),
    "status": Rule("choice", choices=("success", "failure", "time_limit")),
    **dict.fromkeys(("variant", "name", "id", "hole", "goal", "marker", "label", "description", "workstation",
                     "message"), NAME),
}

WRONG_TYPES: tuple[tuple[str, Any], ...] = (
    ("a string", "abc"), ("a list", [1, 2]), ("a mapping", {"a": 1}), ("null", None), ("empty", ""),
    ("unicode", "ünïcødé ☃ 螺丝"),
)
NON_FINITE: tuple[tuple[str, float], ...] = (("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf))


def _numbers(r: random.Random, rule: Rule) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = [("0", 0), ("negative", -round(r.uniform(0.001, 1000.0), 3)), ("-1", -1),
                                  ("huge", r.choice((1e9, 1e300, 10**40))), ("tiny", 1e-300)]
    if rule.lo is not None:
        out.append(("just below the lower bound", rule.lo - (1 if rule.kind == "int" else 1e-9)))
    if rule.hi is not None:
        out.append(("just above the upper bound", rule.hi + (1 if rule.kind == "int" else 1e-9)))
    return out


def pick(r: random.Random, rule: Rule) -> Pick:
    """A hostile value for a field with ``rule``, and whether it must be refused."""
    if rule.kind in ("float", "int"):
        cands = [(lbl, v, True) for lbl, v in (*NON_FINITE, *WRONG_TYPES)]
        cands.append(("a boolean", True, True))
        for lbl, v in _numbers(r, rule):
            bad = not rule.allows(v) or (rule.kind == "int" and isinstance(v, float) and v != int(v))
            if rule.kind == "int" and isinstance(v, float) and abs(v) > 1e18:
                bad = True  # not an integer a count or an id can hold
            cands.append((lbl, v, bad))
        if rule.kind == "int":
            cands.append(("a fraction", 2.5, True))
        choice = r.choice(cands)
        return Pick(choice[1], f"{choice[0]} ({choice[1]!r})", choice[2])
    if rule.kind == "bool":
        cands_b: list[tuple[str, Any, bool]] = [("the other flag", r.choice((True, False)), False),
                                                ("'maybe'", "maybe", True), ("2", 2, True), ("nan", math.nan, True),
                                                ("a list", [True], True)]
        lbl, v, bad = r.choice(cands_b)
        return Pick(v, lbl, bad)
    if rule.kind == "choice":
        cands_c: list[tuple[str, Any, bool]] = [(f"{c!r}", c, False) for c in rule.choices[:2]]
        cands_c += [("an unknown name", "bogus_choice", True), ("unicode", "défaut", True), ("empty", "", True),
                    ("null", None, True), ("a number", 7, True), ("a list", ["default"], True),
                    ("case swapped", (rule.choices[0].swapcase() if rule.choices else "X"), True)]
        lbl, v, bad = r.choice(cands_c)
        return Pick(v, lbl, bad)
    cands_n: list[tuple[str, Any, bool]] = [
        ("empty", "", False), ("unicode", "ünï☃ 螺丝\u202e", False), ("a long name", "n" * 10_000, False),
        ("a path", "../../escape", False), ("a number", 5, False), ("null", None, False),
        ("a list", ["a"], True), ("a mapping", {"a": 1}, True)]
    lbl, v, bad = r.choice(cands_n)
    return Pick(v, lbl, bad)


# -- YAML mutation ------------------------------------------------------------------------------
def leaves(data: Any, path: Path_ = (), key: str = "") -> Iterator[tuple[Path_, str]]:
    """Every scalar leaf with a rule: its path and the key whose rule it takes."""
    if isinstance(data, dict):
        for k, v in data.items():
            yield from leaves(v, (*path, k), str(k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield from leaves(v, (*path, i), key)
    elif key in RULES:
        yield path, key


def set_path(data: Any, path: Path_, value: Any) -> None:
    node = data
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def path_text(path: Path_) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else str(p)) for i, p in enumerate(path))


def dump(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=1000)


def load_shipped(rel: str) -> Any:
    from screwdrive.trees import trees_root

    return yaml.safe_load((trees_root() / rel).read_text(encoding="utf-8"))


def sandbox(dest: Path) -> Path:
    """A copy of the shipped YAML files under ``dest`` (the model linked, not copied), so a case can
    replace any one file and every relative reference still resolves."""
    from screwdrive.trees import trees_root

    root = trees_root()
    for src in root.rglob("*.yaml"):
        target = dest / src.relative_to(root)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, target)
    (dest / "models").symlink_to(root / "models", target_is_directory=True)
    return dest
