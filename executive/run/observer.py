"""One status-change observer per tree: what changed in a tick, computed once, for every subscriber.

Progress lines, the tracer and the test harness each want to know which nodes changed status
(or said something new) in a tick. Rather than each walking the tree after every tick, one
``StatusObserver`` rides py_trees' own visitor mechanism (``BehaviourTree.add_visitor``): as a
*full* visitor it sees every node after the tick, including nodes a preempting selector
stopped without ticking them, compares each with what it was, and hands the same ``TickChanges``
to every subscriber.

    observer = StatusObserver.attach(tree)   # the tree's one observer (added if missing)
    observer.subscribe(lambda tick: print([c.path for c in tick.changes]))

A node seen for the first time (the first tick, or after the tree changed shape) is reported
with ``old=None``, so a subscriber learns every node's starting status once.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import py_trees
from py_trees.common import Status

__all__ = ["StatusChange", "StatusObserver", "Subscriber", "TickChanges", "node_ids", "node_parts"]


@dataclass(frozen=True)
class StatusChange:
    """One node whose status or feedback message differs from the previous tick's."""

    node: py_trees.behaviour.Behaviour
    path: str  # unique id: names from the root joined by "/", "#2" on a repeated sibling name
    old: Status | None  # None: first time this node is seen
    new: Status
    feedback: str
    old_feedback: str = ""

    @property
    def status_changed(self) -> bool:
        """False when only the feedback message changed."""
        return self.old != self.new


@dataclass(frozen=True)
class TickChanges:
    """Everything that changed in one tick, in the tree's depth-first order (parents first)."""

    tick: int  # 1 for the first tick this observer saw
    root: py_trees.behaviour.Behaviour
    changes: tuple[StatusChange, ...]
    ids: Mapping[int, str]  # id(node) -> path, for every node in the tree now
    structure_changed: bool  # a node was added, removed or moved since the previous tick


Subscriber = Callable[[TickChanges], None]


def node_parts(root: py_trees.behaviour.Behaviour) -> dict[int, tuple[str, ...]]:
    """id(node) -> the node's unique path as parts, for every node under ``root`` (depth-first,
    parents first).

    Sibling names need not be unique in py_trees, but paths used as ids (rerun entity paths,
    state lanes) must be: the second "x" under one parent is "x#2".
    """
    out: dict[int, tuple[str, ...]] = {}

    def visit(node: py_trees.behaviour.Behaviour, parts: tuple[str, ...]) -> None:
        out[id(node)] = parts
        seen: dict[str, int] = {}
        for child in node.children:
            n = seen.get(child.name, 0) + 1
            seen[child.name] = n
            visit(child, parts + (child.name if n == 1 else f"{child.name}#{n}",))

    visit(root, (root.name,))
    return out


def node_ids(root: py_trees.behaviour.Behaviour) -> dict[int, str]:
    """id(node) -> unique path ("root/child/grandchild") for every node under ``root``."""
    return {k: "/".join(parts) for k, parts in node_parts(root).items()}


class StatusObserver(py_trees.visitors.VisitorBase):
    """A full py_trees visitor that reports, once per tick, every node whose status or feedback changed.

    Subscribers are called from ``finalise()``, i.e. inside ``BehaviourTree.tick`` after the tree
    has ticked and before its post-tick handlers; an exception in a subscriber propagates out of
    the tick (subscribers that must never break a run, like the tracer, catch their own).
    """

    def __init__(self) -> None:
        super().__init__(full=True)  # full: also the nodes that were stopped, not ticked
        self.subscribers: list[Subscriber] = []
        self.ticks = 0
        self._visited: list[py_trees.behaviour.Behaviour] = []
        self._structure: tuple[int, ...] = ()
        self._ids: dict[int, str] = {}
        self._order: dict[int, int] = {}
        self._preorder: list[py_trees.behaviour.Behaviour] = []
        # id(node) -> (node, status, feedback) at the end of the last tick; the node is kept so that
        # an id reused by a node added later (after the old one was freed) is not mistaken for it
        self._last: dict[int, tuple[py_trees.behaviour.Behaviour, Status, str]] = {}

    @classmethod
    def attach(cls, tree: py_trees.trees.BehaviourTree) -> StatusObserver:
        """The tree's observer: the one already among its visitors, else a new one added to it.

        One per tree, so a tree ticked by the runner and traced and tested computes its changes once.
        """
        for visitor in tree.visitors:
            if isinstance(visitor, cls):
                return visitor
        observer = cls()
        tree.add_visitor(observer)
        return observer

    def subscribe(self, subscriber: Subscriber) -> Subscriber:
        """Call ``subscriber(TickChanges)`` after every tick; subscribing twice is one subscription."""
        if subscriber not in self.subscribers:
            self.subscribers.append(subscriber)
        return subscriber

    def unsubscribe(self, subscriber: Subscriber) -> None:
        if subscriber in self.subscribers:
            self.subscribers.remove(subscriber)

    # -- py_trees' visitor protocol ----------------------------------------------------------
    def initialise(self) -> None:
        self._visited = []

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        self._visited.append(behaviour)  # full visitor: every node, in ``root.iterate()`` order (root last)

    def finalise(self) -> None:
        if not self._visited:
            return
        self.ticks += 1
        root = self._visited[-1]  # iterate() yields children before their parent
        structure = tuple(id(n) for n in self._visited)
        changed_shape = structure != self._structure
        if changed_shape:
            self._structure = structure
            self._ids = node_ids(root)
            self._order = {k: i for i, k in enumerate(self._ids)}  # parents first
            self._preorder = sorted(self._visited, key=lambda n: self._order[id(n)])
            self._last = {k: v for k, v in self._last.items() if k in self._ids}
        changes = []
        for node in self._preorder:
            status, feedback = node.status, node.feedback_message
            last = self._last.get(id(node))
            before = last[1:] if last is not None and last[0] is node else None
            if before == (status, feedback):
                continue
            self._last[id(node)] = (node, status, feedback)
            changes.append(StatusChange(node, self._ids[id(node)], before[0] if before else None, status, feedback,
                                        before[1] if before else ""))
        report = TickChanges(self.ticks, root, tuple(changes), self._ids, changed_shape)
        for subscriber in list(self.subscribers):
            subscriber(report)
