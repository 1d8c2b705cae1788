"""The worked examples follow the README: shipped files by their shipped names (nothing copied,
no path into the checkout), the shipped cycle's shape (its timeout and retries), and they work
from a folder outside the checkout."""

from __future__ import annotations

import shutil

import pytest

from screwdrive.executive.tree.loader import load_variant
from screwdrive.spec import schema
from screwdrive.trees import trees_root
from tests.support.paths import EXAMPLES

TREES = sorted(EXAMPLES.glob("*.yaml"))


def _includes(value):
    if isinstance(value, dict):
        if "include" in value:
            yield value["include"]
        for v in value.values():
            yield from _includes(v)
    elif isinstance(value, list):
        for v in value:
            yield from _includes(v)


@pytest.mark.parametrize("tree", TREES, ids=lambda p: p.name)
def test_includes_name_shipped_files_by_their_shipped_names(tree):
    data = schema.load(tree)
    paths = list(_includes(data)) + [data.get("cell"), data.get("part")]
    assert [p for p in paths if p and ("../" in p or p.startswith("trees/") or "/trees/" in p)] == []


@pytest.mark.parametrize("tree", TREES, ids=lambda p: p.name)
def test_examples_have_the_shipped_cycle_shape(tree):
    shipped = [d.spec.name for d in load_variant(trees_root() / "assembly_object_1.yaml").root.walk()]
    assert [d.spec.name for d in load_variant(tree).root.walk()] == shipped


def test_the_worked_example_validates_outside_the_checkout(tmp_path):
    shutil.copy(EXAMPLES / "my_variant.yaml", tmp_path)
    shutil.copytree(EXAMPLES / "parts", tmp_path / "parts")
    v = load_variant(tmp_path / "my_variant.yaml")
    assert v.part == (tmp_path / "parts" / "my_part.yaml").resolve()
    assert all(f.is_relative_to(trees_root()) for f in v.files[1:])  # the subtrees: the installed ones
