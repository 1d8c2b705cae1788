"""The node types this product knows: py_trees control flow plus every declared behaviour."""

from __future__ import annotations

import importlib

from screwdrive.behaviours.framework.registry import Registry
from screwdrive.executive.tree import builtins

#: Behaviour modules whose @register-annotated classes become node types, in listing order.
BEHAVIOUR_MODULES = (
    "screwdrive.behaviours.timing",
    "screwdrive.behaviours.safety",
    "screwdrive.behaviours.base_motion",
    "screwdrive.behaviours.station",
    "screwdrive.behaviours.arm_vision",
    "screwdrive.behaviours.screwing",
    "screwdrive.behaviours.cycle",
)
#: Modules exposing a ``SPECS`` list of declarations that wrap classes we don't own (py_trees').
SPEC_MODULES = ("screwdrive.behaviours.basic",)


def default_registry() -> Registry:
    """A fresh registry (no module-level state is mutated) with every shipped node type."""
    registry = Registry(builtins.SPECS)
    for name in SPEC_MODULES:
        for spec in importlib.import_module(name).SPECS:
            registry.add(spec)
    for name in BEHAVIOUR_MODULES:
        registry.add_module(importlib.import_module(name))
    return registry
