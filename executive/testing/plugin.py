"""pytest plugin: test variant trees against the twin (registered through the package's entry
points, so ``pip install screwdrive`` is enough; nothing to add to a conftest).

Fixtures:

- ``screwdrive``: an ``screwdrive.executive.testing.harness.Screwdrive`` whose files live under the test's
  ``tmp_path``; relative tree and scenario paths are looked up beside the test file first, then
  among the shipped files::

      def test_my_variant(screwdrive):
          result = screwdrive.run("my_variant.yaml", seed=3, scenario="scenarios/nok_retry.yaml",
                                  set={"screw_attempts": 3})
          assert_all_holes_ok(result)

  ``screwdrive.run(tree, seed=, scenario=, set=, cell=, record=, journal=, resume=, max_time_s=,
  session_hook=) -> CycleResult``.

Options: ``--screwdrive-record`` records every run of the session (a rerun ``.rrd`` beside each
run's journal; ``result.recording`` is its path), ``--screwdrive-cell CELL`` runs every test on
another cell file. Importing this module has no side effects (the harness loads on first use).
"""

from __future__ import annotations

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("screwdrive", "screwdrive variant-tree tests")
    group.addoption("--screwdrive-record", action="store_true", default=False,
                    help="write a rerun recording of every screwdrive run (result.recording)")
    group.addoption("--screwdrive-cell", metavar="CELL", default=None,
                    help="cell file for every screwdrive run (default: each tree's own, i.e. the twin)")


@pytest.fixture
def screwdrive(request: pytest.FixtureRequest, tmp_path):
    """A runner for variant trees on the twin: ``screwdrive.run(tree, seed=..., scenario=..., set={...})``."""
    from screwdrive.executive.testing.harness import Screwdrive

    base = request.path.parent if getattr(request, "path", None) is not None else None
    return Screwdrive(tmp_path / "screwdrive", base_dir=base,
                      record=request.config.getoption("--screwdrive-record"),
                      cell=request.config.getoption("--screwdrive-cell"))
