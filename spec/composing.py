"""A YAML composer with limits, so a small hostile file cannot hang or crash the loader.

PyYAML's anchors make an "alias bomb" cheap: nine lines of ``&a [*b, *b, ...]`` compose into a few
nodes but expand into billions when ``spec.schema`` turns them into located values, and an alias
inside its own anchor (``&a [*a]``) is a structure with no end. Deep nesting recurses in PyYAML's
composer and in every walker after it until Python's recursion limit. So this composer counts while
composing, before anything is expanded: every node as it would be *expanded* (an alias counts the
whole subtree it stands for), every alias use, and the depth, expanded too. Going past a limit
raises :class:`Refused` at the alias or node that did it.
"""

from __future__ import annotations

from typing import Any

import yaml

MAX_DEPTH = 64
"""Nesting levels of mappings and lists in one file; the shipped trees use 17 (a tree level is
two or three), and every walker of the result recurses once per level."""

MAX_ALIASES = 1000
"""Alias uses (``*name``) in one file."""

MAX_NODES = 100_000
"""Values in one file with every alias expanded; the shipped files have a few hundred."""


class Refused(yaml.YAMLError):
    """A file past one of the limits; ``mark`` is where (the alias or the too-deep node)."""

    def __init__(self, mark: Any, message: str):
        super().__init__(message)
        self.mark, self.message = mark, message


class BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` whose composer refuses files past MAX_DEPTH, MAX_ALIASES or MAX_NODES.

    Only composition is used (``get_single_node``); ``spec.schema`` constructs the values itself.
    """

    def __init__(self, stream: str, max_depth: int = MAX_DEPTH, max_aliases: int = MAX_ALIASES,
                 max_nodes: int = MAX_NODES):
        super().__init__(stream)
        self.max_depth, self.max_aliases, self.max_nodes = max_depth, max_aliases, max_nodes
        self._depth = 0  # of the mapping or list being composed; the root is at 1
        self._deepest = 0  # the deepest level reached, aliases expanded
        self._aliases = 0
        self._nodes = 0  # composed so far, aliases expanded
        # id(node) -> (expanded size, height) of each anchored node once composed; an anchor
        # missing here while its alias is seen is still open: the alias is inside it
        self._measured: dict[int, tuple[int, int]] = {}

    def _count(self, n: int, mark: Any) -> None:
        self._nodes += n
        if self._nodes > self.max_nodes:
            raise Refused(mark, f"too many values: more than {self.max_nodes} with aliases expanded"
                                " (an alias bomb?)")

    def _reach(self, level: int, mark: Any) -> None:
        if level > self.max_depth:
            raise Refused(mark, f"nested too deep: more than {self.max_depth} levels of mappings and lists")
        self._deepest = max(self._deepest, level)

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            target = self.anchors.get(event.anchor)
            if target is not None:  # an undefined alias: PyYAML's own error below
                self._aliases += 1
                if self._aliases > self.max_aliases:
                    raise Refused(event.start_mark, f"too many aliases: more than {self.max_aliases}")
                measured = self._measured.get(id(target))
                if measured is None:
                    raise Refused(event.start_mark, f"alias *{event.anchor} is inside its own anchor"
                                                    " (a structure without end)")
                size, height = measured
                self._reach(self._depth + height, event.start_mark)
                self._count(size, event.start_mark)
            return super().compose_node(parent, index)
        event = self.peek_event()
        self._count(1, event.start_mark)
        if isinstance(event, yaml.ScalarEvent):  # a leaf: no level of its own
            node = super().compose_node(parent, index)
            if event.anchor is not None:
                self._measured[id(node)] = (1, 0)
            return node
        self._depth += 1
        # refuse before recursing deeper: PyYAML's composer recurses once per level
        self._reach(self._depth, event.start_mark)
        nodes_before, deepest_before = self._nodes, self._deepest
        self._deepest = self._depth
        node = super().compose_node(parent, index)
        if event.anchor is not None:
            self._measured[id(node)] = (self._nodes - nodes_before + 1, self._deepest - self._depth + 1)
        self._deepest = max(self._deepest, deepest_before)
        self._depth -= 1
        return node


__all__ = ["MAX_ALIASES", "MAX_DEPTH", "MAX_NODES", "BoundedLoader", "Refused"]
