"""`show` (types, parameters, a run's statuses from its journal), `nodes` (whole sentences, `nodes
NAME`) and `new variant` (a scaffold that validates and runs on the twin)."""

from __future__ import annotations

import json

import pytest

from screwdrive.executive.cli.main import main
from screwdrive.executive.cli.trees.nodes import summary
from screwdrive.executive.tree.catalogue import default_registry


def test_show_prints_node_types_and_parameters(capsys):
    assert main(["show", "assembly_object_1"]) == 0
    out = capsys.readouterr().out
    assert 'for_each_hole "Every hole"  on_failure=continue holes=null overrides={}' in out
    assert 'screw "Tighten"  program=1 torque_min_nm=1.9 torque_max_nm=2.5' in out
    assert 'timeout "Drive in time"  seconds=300' in out


def test_show_with_a_journal_gives_each_node_its_last_status(tmp_path, capsys):
    tree = tmp_path / "v.yaml"
    tree.write_text("variant: v\ntree:\n  sequence:\n    name: Top\n    memory: true\n    children:\n"
                    "      - success: {name: Fine}\n      - failure: {name: Broken}\n      - success: {name: Never}\n")
    assert main(["run", str(tree), "--out", str(tmp_path / "run"), "--no-trace"]) == 1
    capsys.readouterr()
    assert main(["show", str(tree), "--journal", str(tmp_path / "run" / "journal.sqlite")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].startswith('sequence "Top"') and lines[1].endswith("[✘ FAILURE]")
    assert "[✔ SUCCESS" in lines[2] and "[✘ FAILURE" in lines[3]
    assert lines[4].endswith("[- not ticked]")


def test_show_with_a_journal_that_is_not_there_exits_2(tmp_path, capsys):
    assert main(["show", "demo", "--journal", str(tmp_path / "nope.sqlite")]) == 2
    assert "no such journal" in capsys.readouterr().err


def test_nodes_name_prints_the_whole_description(capsys):
    assert main(["nodes", "screw"]) == 0
    out = capsys.readouterr().out
    assert "flagged for the operator instead of screwed again" in " ".join(out.split())  # deep in the docstring
    assert "program" in out and "/holes/plan" in out
    assert main(["nodes", "scerw"]) == 2
    assert 'did you mean "screw"' in capsys.readouterr().err


def test_nodes_name_json_has_the_description(capsys):
    assert main(["nodes", "for_each_hole", "--json"]) == 0
    node = json.loads(capsys.readouterr().out)
    assert node["name"] == "for_each_hole" and "overrides" in node["description"]


@pytest.mark.parametrize("name", sorted(default_registry().names()))
def test_the_listing_never_cuts_a_description_mid_sentence(name):
    text = summary(__import__("screwdrive.executive.cli.trees.nodes", fromlist=["x"]).description(
        default_registry().get(name)))
    assert text.rstrip().endswith((".", ")", ":", "`")), text


def test_the_listing_wraps_instead_of_cutting(capsys):
    assert main(["nodes"]) == 0
    out = capsys.readouterr().out
    assert max(len(line) for line in out.splitlines()) <= 110
    assert "the part's whole pattern), else every registered hole in the part file's order." in " ".join(
        line.strip() for line in out.splitlines())


def test_new_variant_validates_and_runs_on_the_twin(tmp_path, capsys):
    out = tmp_path / "mine"
    assert main(["new", "variant", "my_ao1", "--part", "assembly_object_1", "-o", str(out)]) == 0
    tree = out / "my_ao1.yaml"
    assert main(["validate", str(tree)]) == 0
    assert main(["run", str(tree), "--out", str(tmp_path / "run"), "--no-trace"]) == 0
    assert "my_ao1: success" in capsys.readouterr().out


def test_new_variant_of_an_own_part_names_it_relative_to_the_tree(tmp_path, capsys):
    from tests.support.paths import EXAMPLES

    assert main(["new", "variant", "mine", "--part", str(EXAMPLES / "parts" / "my_part.yaml"),
                 "-o", str(tmp_path)]) == 0
    assert main(["validate", str(tmp_path / "mine.yaml")]) == 0
    assert main(["new", "variant", "mine", "--part", "assembly_object_1", "-o", str(tmp_path)]) == 2  # exists
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "words"), [
    (["new", "variant", "x", "--part", "no_such_part"], "no such part file"),
    (["new", "variant", "../x", "--part", "assembly_object_1"], "not a usable name"),
])
def test_new_variant_refuses_bad_input(tmp_path, capsys, argv, words):
    assert main([*argv, "-o", str(tmp_path)]) == 2
    assert words in capsys.readouterr().err
