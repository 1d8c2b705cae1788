"""Only the trace room imports rerun: every other module of the package runs (and imports fast) without it."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.support.paths import REPO

PACKAGE_FOLDERS = ("behaviours", "dataset", "devices", "executive", "perception", "spec", "trees")
TRACE_ROOM = REPO / "executive" / "trace"


def rerun_imports(path: Path) -> list[int]:
    """Lines of ``path`` that import rerun (``import rerun``, ``import rerun.x``, ``from rerun... import``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            modules = [node.module or ""]
        else:
            continue
        if any(m.split(".")[0] == "rerun" for m in modules):
            lines.append(node.lineno)
    return lines


def test_no_module_outside_the_trace_room_imports_rerun():
    offenders = [f"{path.relative_to(REPO)}:{line}"
                 for folder in PACKAGE_FOLDERS for path in sorted((REPO / folder).rglob("*.py"))
                 if TRACE_ROOM not in path.parents for line in rerun_imports(path)]
    assert not offenders, "rerun imported outside executive/trace: " + ", ".join(offenders)


def test_the_check_sees_the_trace_rooms_imports():
    assert rerun_imports(TRACE_ROOM / "tracer.py") and rerun_imports(TRACE_ROOM / "views.py")
