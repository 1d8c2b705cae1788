"""Shipped tree, part, cell and scenario files (data, not code).

``trees_root()`` is where an installed ``screwdrive`` finds its defaults.
"""

from __future__ import annotations

from pathlib import Path


def trees_root() -> Path:
    """The folder holding the shipped variant trees, ``subtrees/``, ``parts/``, ``cells/``, ``scenarios/``."""
    return Path(__file__).resolve().parent
