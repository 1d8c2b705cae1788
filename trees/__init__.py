"""Shipped tree, part, cell and scenario files (data, not code).

``trees_root()`` is where an installed ``screwdrive`` finds its defaults.
"""

from __future__ import annotations

if __name__ != "screwdrive.trees":
    # A checkout's folder imported by its bare name would be a second copy of the package beside
    # the installed one (two registries, two clocks): only the installed name is allowed.
    raise ImportError(f"import screwdrive.trees, not {__name__} (install the project: pip install .)")


from pathlib import Path


def trees_root() -> Path:
    """The folder holding the shipped variant trees, ``subtrees/``, ``parts/``, ``cells/``, ``scenarios/``."""
    return Path(__file__).resolve().parent
