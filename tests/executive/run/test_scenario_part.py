"""A scenario's `part:` is what is physically on the station: the twin builds its world with it,
while the tree still perceives and screws the part it expects; a part file that is not there is
a located error at the scenario's `part:`."""

from __future__ import annotations

import pytest

from screwdrive.executive.run.session import open_session
from screwdrive.spec.schema import SpecError

TREE = "assembly_object_1"


def _scenario(tmp_path, part: str):
    path = tmp_path / "scenario.yaml"
    path.write_text(f"name: other_part\ndescription: the station holds another part\npart: {part}\n")
    return path


def test_a_missing_scenario_part_is_a_located_error(tmp_path):
    scenario = _scenario(tmp_path, "no_such_part.yaml")
    with pytest.raises(SpecError) as err:
        open_session(TREE, scenario=scenario, out_dir=tmp_path / "run")
    text = str(err.value)
    assert text.startswith(f"{scenario}:3:7:"), text
    assert "no_such_part.yaml" in text


def test_the_station_holds_the_scenario_part_and_the_tree_keeps_its_own(tmp_path):
    session = open_session(TREE, scenario=_scenario(tmp_path, "assembly_object_2.yaml"), out_dir=tmp_path / "run")
    try:
        assert session.cell.part.name == "assembly_object_2"  # what the twin's workstation holds
        assert session.part.name == "assembly_object_1"       # what the tree's perception expects
        assert session.probe is not None and session.probe.world.part.name == "assembly_object_2"
    finally:
        session.close("interrupted")


def test_another_part_on_the_station_is_caught_by_perception(tmp_path, capsys):
    from screwdrive.executive.cli.main import main

    rc = main(["run", TREE, "--scenario", str(_scenario(tmp_path, "assembly_object_2.yaml")),
               "--out", str(tmp_path / "run"), "--no-trace"])
    assert rc == 1
    assert "label 'assembly_object_2' is not the variant's part 'assembly_object_1'" in capsys.readouterr().out


def test_a_missing_scenario_part_exits_2_with_its_location(tmp_path, capsys):
    from screwdrive.executive.cli.main import main

    scenario = _scenario(tmp_path, "gone.yaml")
    assert main(["run", TREE, "--scenario", str(scenario), "--out", str(tmp_path / "run")]) == 2
    assert capsys.readouterr().err.startswith(f"{scenario}:3:7: scenario part file not found: gone.yaml")
