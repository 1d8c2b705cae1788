"""Do two compiled trees mean the same? Node by node: type, name, parameters, children in order.

A node's parameters are what its constructor kept: the declared ``params`` of a registry leaf,
and the plain settings py_trees' own composites and decorators store (``memory``, the parallel's
policy, a retry's attempts, a timeout's duration, ...). Run-time state (status, ids, blackboard
clients, the context) is not part of the meaning, and two fresh builds agree on it anyway.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import py_trees

#: Attributes that are wiring or run-time state, not the node's meaning.
_WIRING = frozenset(("parent", "children", "decorated", "ctx", "logger", "blackboards", "bb", "status",
                     "feedback_message", "id", "iterator", "current_child", "qualified_name", "blackbox_level"))
_PLAIN = (str, int, float, bool, type(None))


def _view(value: Any, depth: int = 0) -> Any:
    """A comparable picture of a setting, or ``...`` for what carries no meaning (callables, handles)."""
    if isinstance(value, _PLAIN):
        return value
    if isinstance(value, enum.Enum):
        return f"{type(value).__name__}.{value.name}"
    if depth > 4:
        return ...
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value).__name__, tuple((f.name, _view(getattr(value, f.name), depth + 1))
                                            for f in dataclasses.fields(value)))
    if isinstance(value, (list, tuple)):
        return tuple(_view(v, depth + 1) for v in value)
    if isinstance(value, (set, frozenset)):
        return tuple(sorted(repr(_view(v, depth + 1)) for v in value))
    if isinstance(value, dict):
        return tuple(sorted((repr(k), _view(v, depth + 1)) for k, v in value.items()))
    if type(value).__module__.startswith("py_trees.common"):  # policies, comparison expressions
        return (type(value).__name__, _settings(value, depth + 1))
    return ...


def _settings(obj: Any, depth: int = 0) -> tuple:
    out = []
    for key, value in sorted(vars(obj).items()):
        if key in _WIRING or key.startswith("_"):
            continue
        view = _view(value, depth)
        if view is not ...:
            out.append((key, view))
    return tuple(out)


def signature(node: py_trees.behaviour.Behaviour) -> tuple:
    """The node itself, without its children: (type, name, settings)."""
    cls = type(node)
    return (f"{cls.__module__}.{cls.__qualname__}", node.name, _settings(node))


def differences(a: py_trees.behaviour.Behaviour, b: py_trees.behaviour.Behaviour, path: str = "") -> list[str]:
    """Where trees ``a`` and ``b`` differ, one line per difference (``[]``: the same tree)."""
    here = f"{path}/{a.name}"
    out = []
    sa, sb = signature(a), signature(b)
    for what, x, y in (("type", sa[0], sb[0]), ("name", sa[1], sb[1]), ("parameters", sa[2], sb[2])):
        if x != y:
            out.append(f"{here}: {what} {x!r} != {y!r}")
    if len(a.children) != len(b.children):
        names = ([c.name for c in a.children], [c.name for c in b.children])
        return [*out, f"{here}: children {names[0]} != {names[1]}"]
    for ca, cb in zip(a.children, b.children, strict=True):
        out.extend(differences(ca, cb, here))
    return out
