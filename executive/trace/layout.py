"""The tree's shape for the tracer: unique node ids (their paths) and a tidy tree layout.

Rerun's graph view only lays nodes out by force, so the tracer gives every node a position:
leaves take consecutive columns in depth-first order, a parent sits centred over its children,
rows are depths. Pure Python (no rerun), so it can be tested and drawn on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import py_trees

from screwdrive.executive.run.observer import node_parts

X_STEP, Y_STEP = 150.0, 110.0


@dataclass(frozen=True)
class NodeInfo:
    node: py_trees.behaviour.Behaviour
    id: str            # unique path: "root/child/grandchild" (a "#2" suffix on duplicate siblings)
    parts: tuple[str, ...]  # the path as entity-path parts
    parent: str | None
    kind: str          # "composite" | "decorator" | "leaf"
    depth: int
    x: float
    y: float


def _kind(node: py_trees.behaviour.Behaviour) -> str:
    if isinstance(node, py_trees.composites.Composite):
        return "composite"
    if isinstance(node, py_trees.decorators.Decorator):
        return "decorator"
    return "leaf"


def layout(root: py_trees.behaviour.Behaviour) -> list[NodeInfo]:
    """Every node of the tree (depth-first, parents first) with its id and position.

    Ids are the status observer's (``node_parts``), so a status change's ``path`` names a node here.
    """
    paths = node_parts(root)
    out: list[NodeInfo | None] = []
    next_col = [0.0]

    def visit(node: py_trees.behaviour.Behaviour, depth: int) -> NodeInfo:
        parts = paths[id(node)]
        index = len(out)
        out.append(None)  # placeholder: parents first in the list, position known after children
        kids = [visit(child, depth + 1) for child in node.children]
        if kids:
            x = (kids[0].x + kids[-1].x) / 2.0
        else:
            x = next_col[0] * X_STEP
            next_col[0] += 1
        info = NodeInfo(node, "/".join(parts), parts, "/".join(parts[:-1]) or None, _kind(node), depth, x,
                        depth * Y_STEP)
        out[index] = info
        return info

    visit(root, 0)
    return [n for n in out if n is not None]


def draw_layout(nodes: list[NodeInfo], colours: dict[str, tuple[int, int, int]] | None = None):
    """An OpenCV picture of the layout (BGR uint8), to eyeball that it looks like a tree."""
    import cv2
    import numpy as np

    xs = [n.x for n in nodes]
    ys = [n.y for n in nodes]
    pad = 90
    w = int(max(xs) - min(xs) + 2 * pad)
    h = int(max(ys) - min(ys) + 2 * pad)
    img = np.full((h, w, 3), 255, np.uint8)
    pos = {n.id: (int(n.x - min(xs) + pad), int(n.y - min(ys) + pad)) for n in nodes}
    for n in nodes:
        if n.parent:
            cv2.line(img, pos[n.parent], pos[n.id], (150, 150, 150), 1, cv2.LINE_AA)
    for n in nodes:
        c = (colours or {}).get(n.id, (200, 120, 40))
        cv2.circle(img, pos[n.id], 12, c, -1, cv2.LINE_AA)
        cv2.putText(img, n.parts[-1][:22], (pos[n.id][0] - 60, pos[n.id][1] + 28), cv2.FONT_HERSHEY_SIMPLEX,
                    0.38, (0, 0, 0), 1, cv2.LINE_AA)
    return img
