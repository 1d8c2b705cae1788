"""Trees that say which holes: for_each_hole's `holes:` (a subset, in order) and `overrides:`
(program, torque window, attempts per hole), the part file's per-hole settings, and the parts too
small to register; every bad value as path:line:col."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from screwdrive.executive.tree.loader import load_variant
from screwdrive.executive.tree.plan import planned_holes
from screwdrive.spec.schema import SpecError
from screwdrive.trees import trees_root

AO1 = trees_root() / "parts" / "assembly_object_1.yaml"


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip("\n"))
    return p


def tree(tmp_path: Path, each: str, part: str = "parts/assembly_object_1.yaml") -> Path:
    """A variant whose for_each_hole takes the parameter lines ``each`` (from line 8, column 11)."""
    head = ["variant: v", f"part: {part}", "tree:", "  sequence:", "    memory: true", "    children:",
            "      - for_each_hole:"]
    body = [" " * 10 + line for line in textwrap.dedent(each).strip("\n").splitlines()]
    tail = [" " * 10 + "child:", " " * 12 + "include: subtrees/screw_hole.yaml",
            " " * 12 + "with: {program: 1, torque_min_nm: 1.9, torque_max_nm: 2.5}"]
    p = tmp_path / "v.yaml"
    p.write_text("\n".join(head + body + tail) + "\n")
    return p


def errors(path: Path) -> list[str]:
    with pytest.raises(SpecError) as info:
        load_variant(path)
    return [str(p) for p in info.value.problems]


def test_a_subset_in_its_order_with_a_hole_of_its_own():
    v = load_variant(Path(__file__).parents[3] / "examples" / "holes_1_3_5.yaml")
    plan = planned_holes(v)
    assert [h.hole_id for h in plan] == ["1", "3", "5"]
    by_id = {h.hole_id: h for h in plan}
    assert (by_id["3"].torque_min_nm, by_id["3"].torque_max_nm, by_id["3"].attempts) == (2.0, 2.4, 2)
    assert (by_id["1"].program, by_id["1"].torque_min_nm, by_id["1"].torque_max_nm, by_id["1"].attempts) == \
        (1, 1.9, 2.5, 3)  # the tree's, from the screw leaf and the hole's retry


def test_without_holes_every_hole_in_the_part_order(tmp_path):
    plan = planned_holes(load_variant(tree(tmp_path, "on_failure: continue")))
    assert [h.hole_id for h in plan] == [str(i) for i in range(1, 9)]


def test_the_part_file_gives_a_hole_its_settings_and_the_tree_overrides_them(tmp_path):
    text = AO1.read_text().replace(
        '{id: "5", x_mm: 60, y_mm: 35, screw: M4, fit: coarse, chamfer_mm: 5.1}',
        '{id: "5", x_mm: 60, y_mm: 35, screw: M4, fit: coarse, chamfer_mm: 5.1, program: 7, '
        'torque_window_nm: [1.0, 1.5], attempts: 1}')
    (tmp_path / "part.yaml").write_text(text.replace("../models/", str(AO1.parent.parent / "models") + "/"))
    f = tree(tmp_path, """
        holes: [5, 4]
        overrides:
          5: {program: 9}
        """, part="part.yaml")
    plan = {h.hole_id: h for h in planned_holes(load_variant(f))}
    assert plan["5"].row() == ("5", 9, 1.0, 1.5, 1)  # the tree's program over the part's, the rest the part's
    assert plan["4"].row() == ("4", 1, 1.9, 2.5, 3)


@pytest.mark.parametrize(("each", "where", "message"), [
    ("holes: [1, 9]", "8:22", "part assembly_object_1 has no hole '9'"),
    ("holes: [1, 3, 1]", "8:25", "hole '1' listed twice"),
    ("holes: []", "8:18", "an empty list screws nothing"),
    ("holes: [1]\noverrides:\n  3: {program: 2}", "10:13", "overrides hole '3', which is not in holes"),
    ("overrides:\n  12: {program: 2}", "9:13", "has no hole '12'"),
    ("overrides:\n  3: {torque_window_nm: [1.1, 0.8]}", "9:35", "the low end must be below the high end"),
    ("overrides:\n  3: {torque_window_nm: [0, 1.1]}", "9:36", "torque_window_nm[0] must be > 0"),
    ("overrides:\n  3: {torque_window_nm: [.nan, 1.1]}", "9:36", "expected a finite number"),
    ("overrides:\n  3: {program: 201}", "9:26", "program must be >= 0 and <= 200, got 201"),
    ("overrides:\n  3: {attempts: 0}", "9:27", "attempts must be >= 1"),
])
def test_bad_holes_and_overrides_are_located(tmp_path, each, where, message):
    f = tree(tmp_path, each)
    found = errors(f)
    assert any(e.startswith(f"{f}:{where}:") and message in e for e in found), found


@pytest.mark.parametrize(("holes", "message"), [
    (['{id: "1", x_mm: -60, y_mm: -35}', '{id: "2", x_mm: 20, y_mm: -35}'], "2 holes cannot be registered"),
    (['{id: "1", x_mm: -60, y_mm: -35}', '{id: "2", x_mm: 0, y_mm: -35}', '{id: "3", x_mm: 60, y_mm: -35.3}'],
     "lie on one line"),
])
def test_a_part_too_small_to_register_is_refused_when_read(tmp_path, holes, message):
    lines = [f"  - {h[:-1]}, screw: M4, fit: coarse}}" for h in holes]
    (tmp_path / "small.yaml").write_text("\n".join([
        "name: small", "label: assembly_object_1",
        "top_face: {outline_mm: [[-75, -50], [75, -50], [75, 50], [-75, 50]]}",
        "body: {length_mm: 150, width_mm: 100, height_mm: 40}", "holes:", *lines]) + "\n")
    found = errors(tree(tmp_path, "holes: [1]", part="small.yaml"))
    assert len(found) == 1 and found[0].startswith(f"{tmp_path / 'small.yaml'}:6:3: part: ") and message in found[0]


def test_a_subset_of_one_hole_is_fine(tmp_path):
    assert [h.hole_id for h in planned_holes(load_variant(tree(tmp_path, "holes: [4]")))] == ["4"]


def test_a_bad_window_in_the_part_file_is_located(tmp_path):
    text = AO1.read_text().replace('{id: "2", x_mm: -20, y_mm: -35, screw: M4, fit: coarse, chamfer_mm: 5.1}',
                                   '{id: "2", x_mm: -20, y_mm: -35, screw: M4, fit: coarse, chamfer_mm: 5.1, '
                                   'torque_window_nm: [2.5, 1.9]}')
    part = tmp_path / "part.yaml"
    part.write_text(text.replace("../models/", str(AO1.parent.parent / "models") + "/"))
    found = errors(tree(tmp_path, "on_failure: continue", part="part.yaml"))
    line = next(i for i, t in enumerate(text.splitlines(), 1) if 'id: "2"' in t)
    assert any(e.startswith(f"{part}:{line}:") and "the low end must be below the high end" in e for e in found), found
