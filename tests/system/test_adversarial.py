"""The adversarial benchmark itself: its classifier (fast) and a small real run (slow).

The run's figures are never asserted (they are findings); only that the report is well formed
and that deliberately broken commands are classified as what they are.
"""

from __future__ import annotations

import sys

import pytest

from screwdrive.executive.studies.adversarial import CATEGORIES, Case, Step, classify, run_adversarial
from screwdrive.executive.studies.adversarial.outcome import MAY, REFUSE, VALID_RUN, error_line
from screwdrive.executive.studies.adversarial.run import run_step

TB = "Traceback (most recent call last):\n  File \"x.py\", line 1\nKeyError: 'x'\n"


@pytest.mark.parametrize(("code", "stderr", "accept", "kind"), [
    (2, "tree.yaml:3:4: expected a number\n", REFUSE, "clean"),
    (2, "usage: screwdrive run ...\nscrewdrive run: error: argument --rate: must be > 0\n", REFUSE, "clean"),
    (1, TB, VALID_RUN, "traceback"),
    (2, TB, REFUSE, "traceback"),
    (70, "internal error: boom\n", MAY, "internal"),
    (None, "", REFUSE, "hang"),
    (0, "", REFUSE, "wrong"),
    (1, "", REFUSE, "wrong"),
    (2, "x:1:1: refused\n", VALID_RUN, "wrong"),
    (2, "", REFUSE, "wrong"),
    (-11, "", MAY, "wrong"),
    (139, "", MAY, "wrong"),
    (0, "", MAY, "clean"),
])
def test_classify(code, stderr, accept, kind):
    assert classify(code, "", stderr, accept).kind == kind


def test_classify_double_screws_and_missing_json():
    ok = classify(0, '{"status": "success", "double_screws": 0}\n', "", MAY, check_double_screws=True)
    assert (ok.kind, ok.double_screws) == ("clean", 0)
    twice = classify(1, 'progress\n{"double_screws": 2}\n', "", MAY, check_double_screws=True)
    assert (twice.kind, twice.double_screws) == ("wrong", 2)
    assert classify(0, "no json", "", MAY, check_double_screws=True).kind == "wrong"
    assert classify(2, "", "s.yaml:1:1: bad\n", MAY, check_double_screws=True).kind == "clean"  # refused: no run


def test_error_line_skips_usage_and_names_the_exception():
    assert error_line("usage: a\n   b\na: error: bad\n") == "a: error: bad"
    assert error_line(TB) == "KeyError: 'x'"


def test_run_step_kills_a_hang_and_sees_a_traceback(tmp_path):
    sleep = Step((sys.executable, "-c", "import time; time.sleep(30)"), REFUSE)
    hung = run_step(sleep, 1.0, tmp_path)
    assert hung.kind == "hang" and hung.returncode is None and hung.wall_s < 10
    tb = Step((sys.executable, "-c", "raise KeyError('x')"), REFUSE)
    out = run_step(tb, 30.0, tmp_path)
    assert out.kind == "traceback" and out.error_line == "KeyError: 'x'"


@pytest.mark.slow
def test_small_run_reports_every_category_and_the_broken_cases(tmp_path):
    tb = "import sys; sys.stderr.write('Traceback (most recent call last):\\nValueError: x\\n'); sys.exit(1)"
    broken = (Case("broken", "prints a traceback", (Step((sys.executable, "-c", tb), REFUSE),)),
              Case("broken", "accepts what it must refuse", (Step((sys.executable, "-c", "pass"), REFUSE),)))
    report = run_adversarial(cases=3, seed=0, timeout_s=60.0, jobs=2, work=tmp_path / "w", extra=broken)
    rows = {c.category: c for c in report.counts()}
    assert list(rows) == [*CATEGORIES, "broken"]
    for c in rows.values():
        assert c.clean + c.traceback + c.internal + c.hang + c.wrong == c.cases
    assert all(rows[cat].cases == 3 for cat in CATEGORIES)
    kinds = {r.case.name: r.worst.kind for r in report.results if r.case.category == "broken"}
    assert kinds == {"prints a traceback": "traceback", "accepts what it must refuse": "wrong"}
    table = report.table()
    assert table.splitlines()[0].startswith("| category | cases | clean | tracebacks")
    assert "| total | 26 |" in table
    assert report.to_json()["categories"][0]["category"] == "tree"
