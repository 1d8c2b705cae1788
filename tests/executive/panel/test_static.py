"""The page ships with the package: every asset the server serves is a file in static/ and is
matched by pyproject's package-data (else a wheel install would serve 500s)."""

from __future__ import annotations

import fnmatch
import tomllib
from pathlib import Path

from screwdrive.executive.panel.server import STATIC, _static

ROOT = Path(__file__).resolve().parents[3]


def test_every_served_asset_is_shipped():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    globs = data["screwdrive.executive.panel"]
    on_disk = sorted(p.name for p in (ROOT / "executive/panel/static").iterdir())
    assert sorted(STATIC) == on_disk
    for name in STATIC:
        assert _static(name)
        assert any(fnmatch.fnmatch(f"static/{name}", g) for g in globs), name


def test_the_page_loads_only_its_own_assets():
    page = _static("index.html").decode()
    assert "static/panel.js" in page and "static/panel.css" in page
    assert "http://" not in page and "https://" not in page  # nothing from the network: no build, no CDN
