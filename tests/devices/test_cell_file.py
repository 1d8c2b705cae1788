"""Cell files: station cameras that cannot be used are refused at load, located."""

from __future__ import annotations

import re

import pytest

from screwdrive.devices.cell import read_cell_file
from screwdrive.spec.schema import SpecError
from screwdrive.trees import trees_root

SIM = (trees_root() / "cells" / "sim.yaml").read_text()


def _cell(tmp_path, text: str):
    path = tmp_path / "cells" / "c.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / "parts").mkdir(exist_ok=True)
    for part in (trees_root() / "parts").glob("*.yaml"):
        (tmp_path / "parts" / part.name).write_text(part.read_text())
    path.write_text(text)
    return path


def test_a_station_camera_at_the_point_it_looks_at_is_refused(tmp_path):
    text = SIM.replace("eye: [0.50, 0.0, 0.085]", "eye: [0.0, 0.0, 0.085]", 1)
    assert text != SIM
    with pytest.raises(SpecError) as err:
        read_cell_file(_cell(tmp_path, text))
    assert re.search(r"c\.yaml:\d+:\d+: .*target .* must lie at least 1 mm from eye", str(err.value))


@pytest.mark.parametrize("value", ["''", "yaw", "[]"])
def test_a_station_camera_must_say_which_angle_it_measures(tmp_path, value):
    text = SIM.replace("measures: roll", f"measures: {value}", 1)
    with pytest.raises(SpecError) as err:
        read_cell_file(_cell(tmp_path, text))
    assert re.search(r"c\.yaml:\d+:\d+: .*measures", str(err.value)), str(err.value)
