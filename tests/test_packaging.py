"""What gets installed: pyproject's explicit ``packages`` list against the folders, folder sizes, and
(slow) the wheel itself: one top-level package ``screwdrive`` with its data files and no tests."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP = "screwdrive"
MAX_MODULES = 12  # per package folder, __init__.py not counted

CFG = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
SETUPTOOLS = CFG["tool"]["setuptools"]
PACKAGE_DIR: dict[str, str] = SETUPTOOLS["package-dir"]  # "screwdrive.X" -> "X"

# what the wheel must ship besides code (relative to the checkout = to screwdrive/ in the wheel)
DATA_GLOBS = ("trees/*.yaml", "trees/**/*.yaml", "trees/models/*.onnx", "devices/sim/noise_profile.yaml")


def _skip(d: Path) -> bool:
    return d.name == "__pycache__" or d.name.startswith(".")


def _folders() -> dict[str, Path]:
    """dotted package name -> folder, for every folder under the package folders."""
    out = {}
    for pkg, folder in PACKAGE_DIR.items():
        base = ROOT / folder
        out[pkg] = base
        for d in sorted(p for p in base.rglob("*") if p.is_dir()):
            rel = d.relative_to(base)
            if any(_skip(Path(part)) for part in rel.parts):
                continue
            out[".".join([pkg, *rel.parts])] = d
    return out


def test_package_dir_maps_each_folder_under_screwdrive():
    for pkg, folder in PACKAGE_DIR.items():
        assert pkg.startswith(TOP + ".") and pkg.count(".") == 1, f"package-dir {pkg!r}: not screwdrive.<folder>"
        assert (ROOT / folder).is_dir(), f"package-dir {pkg!r} -> {folder!r}: no such folder"
        assert (ROOT / folder / "__init__.py").is_file(), f"{folder}/ has no __init__.py"
    assert not (ROOT / "__init__.py").exists(), "screwdrive is a PEP 420 namespace root: no top-level __init__.py"


def test_packages_list_is_the_folders_with_init():
    listed = SETUPTOOLS["packages"]
    assert len(listed) == len(set(listed)), "duplicate entries in [tool.setuptools] packages"
    on_disk = {pkg for pkg, d in _folders().items() if (d / "__init__.py").is_file()}
    missing, extra = sorted(on_disk - set(listed)), sorted(set(listed) - on_disk)
    assert not missing, f"add to [tool.setuptools] packages in pyproject.toml (else not installed): {missing}"
    assert not extra, f"[tool.setuptools] packages lists folders without __init__.py: {extra}"


def test_every_folder_with_code_is_a_package():
    """A folder of .py files without __init__.py would be an implicit namespace that is never installed."""
    bad = sorted(f"{d.relative_to(ROOT)}/" for d in _folders().values()
                 if any(d.glob("*.py")) and not (d / "__init__.py").is_file())
    assert not bad, f"folders with modules but no __init__.py: {bad}"


def test_package_folders_stay_small():
    big = {}
    for d in _folders().values():
        if (d / "__init__.py").is_file():
            mods = sorted(p.name for p in d.glob("*.py") if p.name != "__init__.py")
            if len(mods) > MAX_MODULES:
                big[f"{d.relative_to(ROOT)}/"] = len(mods)
    assert not big, (f"package folders with more than {MAX_MODULES} modules (split them into sub-packages): "
                     + ", ".join(f"{k} {n}" for k, n in sorted(big.items())))


def _copy_source(dst: Path) -> Path:
    """The checkout without VCS, build output, caches and virtualenvs (the build must not write into it)."""
    junk = shutil.ignore_patterns(".git", ".venv", "venv", "build", "dist", "*.egg-info", "__pycache__",
                                  ".mypy_cache", ".pytest_cache", ".ruff_cache", ".hypothesis", "runs", "samples")
    shutil.copytree(ROOT, dst, ignore=junk, symlinks=True)
    return dst


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    tmp = tmp_path_factory.mktemp("wheel")
    src = _copy_source(tmp / "src")
    out = tmp / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}"
    wheels = sorted(out.glob("screwdrive-*.whl"))
    assert len(wheels) == 1, f"expected one screwdrive wheel, got {[w.name for w in out.iterdir()]}"
    with zipfile.ZipFile(wheels[0]) as zf:
        yield zf


@pytest.mark.slow
def test_wheel_has_one_top_level_package(wheel):
    names = wheel.namelist()
    tops = {n.split("/", 1)[0] for n in names if not n.split("/", 1)[0].endswith((".dist-info", ".data"))}
    assert tops == {TOP}, f"top-level entries besides {TOP}/: {sorted(tops - {TOP})}"
    assert f"{TOP}/__init__.py" not in names, "screwdrive must stay a namespace package (no __init__.py)"
    assert not [n for n in names if n.startswith("tests/") or "/tests/" in n], "tests/ got into the wheel"
    tl = [n for n in names if n.endswith(".dist-info/top_level.txt")]
    if tl:
        assert wheel.read(tl[0]).decode().split() == [TOP]


@pytest.mark.slow
def test_wheel_ships_all_code_and_data(wheel):
    names = set(wheel.namelist())
    expected_code = {f"{TOP}/{p.relative_to(ROOT).as_posix()}"
                     for d in _folders().values() if (d / "__init__.py").is_file() for p in d.glob("*.py")}
    missing = sorted(expected_code - names)
    assert not missing, f"modules missing from the wheel: {missing}"
    for pattern in DATA_GLOBS:
        files = sorted(ROOT.glob(pattern))
        assert files, f"no {pattern} in the checkout"
        absent = [f"{TOP}/{f.relative_to(ROOT).as_posix()}" for f in files]
        absent = [n for n in absent if n not in names]
        assert not absent, f"data files ({pattern}) missing from the wheel: {absent}"
