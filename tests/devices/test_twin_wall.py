"""The twin stays behind its wall: production code reaches the simulation's truth only through
``Cell.probe`` (a ``devices.probe.TruthProbe``), never through the simulation's own types.

Only the twin itself, the emulators that render with it, the integrator's harness, the studies and
the dataset builder may import ``screwdrive.devices.sim`` when they load; everything else imports it,
if at all, inside the function that needs the twin (or for type checking only), and never names
its world class.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

from screwdrive.devices.cell import Cell, default_cell_path, load_cell
from screwdrive.devices.clock import VirtualClock
from screwdrive.devices.probe import TruthProbe, TruthStats

ROOT = Path(__file__).resolve().parents[2]
PACKAGE_FOLDERS = ("behaviours", "dataset", "devices", "executive", "perception", "spec", "trees")
# Where the twin may be imported at load time: the twin, and the code whose job is the twin.
ALLOWED = ("devices/sim", "devices/emulators", "executive/testing", "executive/studies", "dataset")
SIM = "screwdrive.devices.sim"
WORLD_CLASS = re.compile(r"\bSim" + r"World\b")  # split, so this file does not mention it either


def _production_modules() -> list[Path]:
    out = []
    for folder in PACKAGE_FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if not any(rel == a or rel.startswith(a + "/") for a in ALLOWED):
                out.append(path)
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _load_time_statements(body: list[ast.stmt]):
    """Statements run when the module is imported: the module body, its ``if``/``try``/``with``
    blocks and class bodies, but not function bodies nor ``if TYPE_CHECKING:`` blocks."""
    for node in body:
        yield node
        if isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                yield from _load_time_statements(node.body)
            yield from _load_time_statements(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)):
                yield from _load_time_statements(block)
        elif isinstance(node, (ast.With, ast.ClassDef)):
            yield from _load_time_statements(node.body)


def _imports_sim(node: ast.stmt) -> bool:
    if isinstance(node, ast.Import):
        return any(a.name == SIM or a.name.startswith(SIM + ".") for a in node.names)
    if isinstance(node, ast.ImportFrom) and node.module:
        if node.module == SIM or node.module.startswith(SIM + "."):
            return True
        return node.module == "screwdrive.devices" and any(a.name == "sim" for a in node.names)
    return False


def test_no_production_module_imports_the_twin_when_it_loads():
    offenders = []
    for path in _production_modules():
        tree = ast.parse(path.read_text(), str(path))
        for node in _load_time_statements(tree.body):
            if _imports_sim(node):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, "import the twin inside the function that needs it: " + ", ".join(offenders)


def test_no_production_module_names_the_twins_world():
    offenders = [f"{path.relative_to(ROOT)}:{n}" for path in _production_modules()
                 for n, line in enumerate(path.read_text().splitlines(), 1) if WORLD_CLASS.search(line)]
    assert not offenders, "read the truth through Cell.probe (devices.probe.TruthProbe): " + ", ".join(offenders)


def test_the_wall_itself_is_checked():
    """The checks above would pass vacuously if they found no modules or missed a plain import."""
    assert len(_production_modules()) > 50
    assert _imports_sim(ast.parse(f"from {SIM}.world import X").body[0])
    assert _imports_sim(ast.parse("from screwdrive.devices import sim").body[0])
    guarded = ast.parse(f"from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import {SIM}.scenario\n")
    assert not any(_imports_sim(n) for n in _load_time_statements(guarded.body))


def test_a_sim_cell_has_a_probe_and_no_world():
    clock = VirtualClock()
    cell = load_cell(default_cell_path(), clock, seed=3)
    try:
        assert isinstance(cell, Cell) and cell.probe is not None
        assert not hasattr(cell, "world")
        protocol = [n for n, v in vars(TruthProbe).items() if callable(v) and not n.startswith("_")]
        assert len(protocol) >= 3 and all(callable(getattr(cell.probe, n, None)) for n in protocol)
        assert cell.probe.stats() == TruthStats()
        assert cell.probe.misalignment_mm("1") is None  # nothing touched yet
        assert cell.probe.screwed_holes() == cell.probe.prescrewed_holes() == frozenset()
        assert cell.probe.allowance_mm("1") is not None and cell.probe.allowance_mm("no such hole") is None
        assert cell.probe.poses()["P"].shape == (4, 4)
    finally:
        cell.close()


def test_loading_production_code_and_a_real_cell_file_does_not_load_the_twin():
    """At run time too: the cell builder, the session and the report leave the twin unloaded until a
    cell file names ``type: sim``."""
    code = (
        "import sys\n"
        "import screwdrive.devices.cell as c, screwdrive.executive.run.session, screwdrive.executive.run.report\n"
        "c.read_cell_file(c.default_cell_path().parent / 'lab.yaml')\n"
        f"loaded = sorted(m for m in sys.modules if m == {SIM!r} or m.startswith({SIM + '.'!r}))\n"
        "assert not loaded, loaded\n"
        "c.read_cell_file(c.default_cell_path())\n"
        f"assert {SIM + '.build'!r} in sys.modules\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
