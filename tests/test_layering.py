"""The package's layering, read from the source with ``ast`` (nothing of screwdrive is imported).

Who may import whom (``screwdrive.<folder>``):

- ``spec``: nothing else of screwdrive; ``trees`` (the shipped files plus a path helper): nothing of
  screwdrive
- ``perception``: spec (pure functions: no shipped files either, a caller passes paths or data)
- ``devices``: perception, spec, trees (devices/sim and devices/emulators included: same rule)
- ``behaviours``: devices, perception, spec, trees; never executive
- ``dataset``: perception, spec, devices, trees
- ``executive``: anything

and which third-party modules are confined to one place:

- ``rerun``: only modules under executive/trace/
- hardware and network clients (``rtde_*``, ``dashboard_client``, ``serial``, ``pypylon``,
  ``pymodbus``, ``urllib.request``, ``http.client``, ``requests``): only device adapters
  (devices/adapters/, devices/station/, devices/emulators/)

Every import counts: module top, inside functions, under ``if TYPE_CHECKING:`` (a type-only
dependency is still a dependency), relative imports, and ``importlib.import_module("...")`` /
``__import__("...")`` with a constant name.
"""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP = "screwdrive"

#: layer -> the other layers it may import (a layer may always import itself)
MAY_IMPORT: dict[str, frozenset[str]] = {
    "spec": frozenset(),
    "trees": frozenset(),
    "perception": frozenset({"spec"}),
    "devices": frozenset({"perception", "spec", "trees"}),
    "behaviours": frozenset({"devices", "perception", "spec", "trees"}),
    "dataset": frozenset({"perception", "spec", "devices", "trees"}),
    "executive": frozenset({"spec", "trees", "perception", "devices", "behaviours", "dataset"}),
}

RERUN_ONLY_UNDER = ("executive/trace/",)
RERUN = ("rerun",)

ADAPTERS = ("devices/adapters/", "devices/station/", "devices/emulators/")
HARDWARE = ("rtde_control", "rtde_receive", "rtde_io", "dashboard_client", "serial", "pypylon", "pymodbus",
            "urllib.request", "http.client", "requests")

#: (file relative to the checkout, forbidden import) -> why it is tolerated for now. Only files of
#: areas being rewritten belong here (their tests xfail); an entry must go once the file is clean
#: (test_known_violations_are_still_violations then fails).
KNOWN_VIOLATIONS: dict[tuple[str, str], str] = {}


def _package_dirs() -> dict[str, Path]:
    """layer name -> folder, from pyproject's package-dir mapping (``screwdrive.X = "X"``)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    mapping = cfg["tool"]["setuptools"]["package-dir"]
    out = {}
    for pkg, folder in mapping.items():
        top, _, layer = pkg.partition(".")
        assert top == TOP and layer and "." not in layer, f"unexpected package-dir entry {pkg!r}"
        out[layer] = ROOT / folder
    return out


PACKAGE_DIRS = _package_dirs()


@dataclass(frozen=True)
class Import:
    file: str  # relative to the checkout, with /
    line: int
    module: str  # absolute (relative imports resolved)
    names: tuple[str, ...] = ()  # ``from module import names``; () for ``import module``

    def forms(self) -> Iterator[str]:
        """What may have been imported: the module, and module.name for each name (which may be a
        submodule: ``from screwdrive import devices``, ``from http import client``)."""
        yield self.module
        for n in self.names:
            yield f"{self.module}.{n}"

    def __str__(self) -> str:
        stmt = f"from {self.module} import {', '.join(self.names)}" if self.names else f"import {self.module}"
        return f"{self.file}:{self.line}: {stmt}"


def _module_name(rel: Path) -> tuple[str, bool]:
    """(dotted module name, is a package __init__) of a file relative to the checkout."""
    parts = list(rel.with_suffix("").parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts = parts[:-1]
    return ".".join([TOP, *parts]), is_pkg


def _resolve_relative(module: str | None, level: int, here: str, is_pkg: bool) -> str:
    base = here.split(".")
    if not is_pkg:
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _imports(path: Path, root: Path = ROOT) -> Iterator[Import]:
    rel = path.relative_to(root)
    rel_s = rel.as_posix()
    here, is_pkg = _module_name(rel)
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):  # every level: module top, functions, classes, if TYPE_CHECKING
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Import(rel_s, node.lineno, alias.name)
        elif isinstance(node, ast.ImportFrom):
            mod = _resolve_relative(node.module, node.level, here, is_pkg) if node.level else (node.module or "")
            yield Import(rel_s, node.lineno, mod, tuple(a.name for a in node.names if a.name != "*"))
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in ("import_module", "__import__"):
                yield Import(rel_s, node.lineno, node.args[0].value)


def _source_files() -> list[Path]:
    files: list[Path] = []
    for folder in PACKAGE_DIRS.values():
        files += [p for p in folder.rglob("*.py") if "__pycache__" not in p.parts]
    return sorted(files)


ALL_IMPORTS = [imp for path in _source_files() for imp in _imports(path)]


def _matches(imp: Import, names: tuple[str, ...]) -> str | None:
    for form in imp.forms():
        for n in names:
            if form == n or form.startswith(n + "."):
                return n
    return None


def _target_layers(imp: Import) -> set[str]:
    return {form.split(".")[1] for form in imp.forms() if form.startswith(TOP + ".")}


def _layer_violations() -> list[str]:
    out = []
    for imp in ALL_IMPORTS:
        src = imp.file.split("/", 1)[0]
        bad = sorted(t for t in _target_layers(imp) if t != src and t not in MAY_IMPORT[src])
        if bad:
            rule = (f"{src} may import only {', '.join(sorted(MAY_IMPORT[src]))} of screwdrive" if MAY_IMPORT[src]
                    else f"{src} imports nothing else of screwdrive")
            out.append(f"{imp}  -- forbidden: {' '.join('screwdrive.' + t for t in bad)} ({rule})")
    return sorted(set(out))


def _confined_violations() -> list[str]:
    out = []
    for imp in ALL_IMPORTS:
        if (hit := _matches(imp, RERUN)) and not imp.file.startswith(RERUN_ONLY_UNDER):
            out.append(f"{imp}  -- forbidden: {hit} (only modules under executive/trace/ import it)")
        if (hit := _matches(imp, HARDWARE)) and not imp.file.startswith(ADAPTERS):
            out.append(f"{imp}  -- forbidden: {hit} (only device adapters import it: devices/adapters/, "
                       "devices/station/, devices/emulators/)")
    return sorted(set(out))


def _known(v: str) -> tuple[str, str] | None:
    return next((k for k in KNOWN_VIOLATIONS if v.startswith(k[0] + ":") and f"forbidden: {k[1]} " in v), None)


def _report(violations: list[str], what: str) -> None:
    rest = [v for v in violations if _known(v) is None]
    assert not rest, f"{what}:\n" + "\n".join(rest)
    hit = sorted({k for v in violations if (k := _known(v)) is not None})
    if hit:
        pytest.xfail("known violations in files being rewritten: "
                     + "; ".join(f"{f} imports {m} ({KNOWN_VIOLATIONS[f, m]})" for f, m in hit))


def test_the_layers_are_the_package_folders():
    assert set(PACKAGE_DIRS) == set(MAY_IMPORT), "a package folder without a layering rule (or a rule without one)"
    assert ALL_IMPORTS, "no imports found: wrong folders?"


@pytest.mark.parametrize("layer", sorted(MAY_IMPORT))
def test_layer_imports(layer):
    _report([v for v in _layer_violations() if v.startswith(layer + "/")],
            f"forbidden screwdrive imports in {layer}/")


def test_only_executive_trace_imports_rerun():
    _report([v for v in _confined_violations() if "executive/trace/ import it" in v],
            "rerun imported outside executive/trace/")


def test_only_device_adapters_import_hardware_and_network_clients():
    _report([v for v in _confined_violations() if "only device adapters" in v],
            "hardware/network client imported outside the device adapters")


def test_known_violations_are_still_violations():
    """An entry of KNOWN_VIOLATIONS that no longer violates anything must go."""
    found = {k for v in _layer_violations() + _confined_violations() if (k := _known(v)) is not None}
    stale = sorted(set(KNOWN_VIOLATIONS) - found)
    assert not stale, ("now clean, remove from KNOWN_VIOLATIONS in tests/test_layering.py: "
                       + ", ".join(f"{f} ({m})" for f, m in stale))


# -- the checker itself, on made-up sources -----------------------------------------------------


def test_relative_imports_resolve():
    assert _resolve_relative(None, 1, "screwdrive.perception.x", False) == "screwdrive.perception"
    assert _resolve_relative("spec", 2, "screwdrive.perception.x", False) == "screwdrive.spec"
    assert _resolve_relative("world", 1, "screwdrive.devices.sim", True) == "screwdrive.devices.sim.world"
    assert _resolve_relative(None, 2, "screwdrive.devices.sim", True) == "screwdrive.devices"


def test_every_kind_of_import_is_seen(tmp_path):
    src = ("from typing import TYPE_CHECKING\n"
           "if TYPE_CHECKING:\n"
           "    from screwdrive.devices import cell\n"
           "def f():\n"
           "    import rerun\n"
           "    import importlib\n"
           "    importlib.import_module('serial')\n"
           "class C:\n"
           "    from http import client\n"
           "from .. import behaviours\n")
    f = tmp_path / "perception" / "bad.py"
    f.parent.mkdir()
    f.write_text(src, encoding="utf-8")
    imps = list(_imports(f, root=tmp_path))
    by_line = {i.line: i for i in imps}
    assert _target_layers(by_line[3]) == {"devices"}
    assert _matches(by_line[5], RERUN) == "rerun"
    assert _matches(by_line[7], HARDWARE) == "serial"
    assert _matches(by_line[9], HARDWARE) == "http.client"
    assert _target_layers(by_line[10]) == {"behaviours"}
    assert str(by_line[3]) == "perception/bad.py:3: from screwdrive.devices import cell"
