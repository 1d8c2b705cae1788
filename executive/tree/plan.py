"""The holes a checked variant screws and how: what its ``for_each_hole`` will do, read from the
tree before it runs (the journal keeps it with the cycle; the report shows it).

Each hole's settings are the ones ``screw`` and the hole's ``retry`` apply at run time: the hole's
own (for_each_hole's ``overrides``, else the part file's hole entry), else the leaves' parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

from screwdrive.behaviours.screwing import hole_plan
from screwdrive.executive.tree.loader import NodeDesc, Variant


@dataclass(frozen=True)
class PlannedHole:
    """One hole to screw, with the values that will judge it."""

    hole_id: str
    program: int | None
    torque_min_nm: float | None
    torque_max_nm: float | None
    attempts: int | None

    def row(self) -> tuple[str, int | None, float | None, float | None, int | None]:
        return (self.hole_id, self.program, self.torque_min_nm, self.torque_max_nm, self.attempts)


def _first(node: NodeDesc, type_name: str) -> NodeDesc | None:
    """The first node of a type below ``node`` in pre-order (for a retry: the outermost one)."""
    return next((d for d in node.walk() if d is not node and d.spec.name == type_name), None)


def planned_holes(variant: Variant) -> list[PlannedHole]:
    """The first for_each_hole's holes in order (empty without one)."""
    each = next((d for d in variant.root.walk() if d.spec.name == "for_each_hole"), None)
    if each is None:
        return []
    screw, retry = _first(each, "screw"), _first(each, "retry")
    program = screw.params.program if screw is not None else None
    window = (screw.params.torque_min_nm, screw.params.torque_max_nm) if screw is not None else (None, None)
    attempts = retry.params.attempts if retry is not None else None
    out = []
    for hole_id, own in hole_plan(variant.part_model, each.params.holes, each.params.overrides).items():
        low, high = own.torque_window_nm or window
        out.append(PlannedHole(hole_id, own.program if own.program is not None else program, low, high,
                               own.attempts if own.attempts is not None else attempts))
    return out
