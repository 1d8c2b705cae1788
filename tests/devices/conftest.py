"""Fixtures of the device tests."""

from __future__ import annotations

import pytest


@pytest.fixture
def closing():
    """Collects adapters/emulators and stops them after the test."""
    things = []
    yield things.append
    for t in reversed(things):
        (getattr(t, "close", None) or t.stop)()
