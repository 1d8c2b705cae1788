"""Fixtures for the device tests."""

from __future__ import annotations

import pytest

from tests.support.sim import make_cell


@pytest.fixture
def cell_clock():
    return make_cell()
