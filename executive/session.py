"""Everything one run needs, assembled from a variant file: the checked tree, part, cell, clock."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import py_trees

from behaviours.context import Context
from devices.clock import Clock, VirtualClock, WallClock
from executive.loader import Variant, build_tree, load_variant
from perception import yamlspec
from perception.part import Part, load_part
from perception.yamlspec import Mark, Problem, SpecError
from trees import trees_root

DEFAULT_CELL = "cells/sim.yaml"
DEFAULT_RATE_HZ = 20.0


def resolve_tree_path(arg: str) -> Path:
    """A tree given as a path, or as the name of a shipped tree (``assembly_object_1``)."""
    p = Path(arg)
    if p.exists():
        return p
    for candidate in (trees_root() / arg, trees_root() / f"{arg}.yaml"):
        if candidate.is_file():
            return candidate
    return p  # the loader reports "file not found" at this path


@dataclass
class Session:
    variant: Variant
    ctx: Context
    tree: py_trees.trees.BehaviourTree
    clock: Clock
    rate_hz: float
    cell_path: Path
    seed: int


def cell_path_for(variant: Variant, cell_arg: str | None) -> Path:
    if cell_arg:
        return resolve_tree_path(cell_arg)
    return variant.cell or trees_root() / DEFAULT_CELL


def _clock_from_cell(path: Path) -> tuple[Clock, float]:
    data = yamlspec.load(path)
    if not isinstance(data, dict):
        raise SpecError([Problem(Mark(str(path), 1, 1), "a cell file must be a mapping")])
    kind = data.get("clock", "virtual")
    if kind not in ("virtual", "wall"):
        raise SpecError([Problem(data.value_mark("clock"), f"clock: expected virtual or wall, got {kind!r}")])
    rate = data.get("tick_hz", DEFAULT_RATE_HZ)
    if not isinstance(rate, (int, float)) or isinstance(rate, bool) or rate <= 0:
        raise SpecError([Problem(data.value_mark("tick_hz"), f"tick_hz: expected a positive number, got {rate!r}")])
    return (VirtualClock() if kind == "virtual" else WallClock()), float(rate)


def open_session(tree: str | Path, cell: str | None = None, seed: int = 0,
                 overrides: dict[str, Any] | None = None, rate_hz: float | None = None) -> Session:
    """Check the variant, load its part and cell, and build the tree; SpecError on bad input."""
    py_trees.blackboard.Blackboard.clear()  # py_trees' blackboard is process-wide: start each run clean
    variant = load_variant(resolve_tree_path(str(tree)), overrides)
    part: Part | None = load_part(variant.part) if variant.part else None
    cell_path = cell_path_for(variant, cell)
    clock, cell_rate = _clock_from_cell(cell_path)
    ctx = Context(clock=clock, part=part, variant=variant.variant, settings=dict(variant.parameters))
    return Session(variant, ctx, build_tree(variant, ctx), clock, rate_hz or cell_rate, cell_path, seed)
