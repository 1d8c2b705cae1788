"""The JSON Schema of tree files: valid draft 2020-12, the shipped trees pass it, mistakes fail it."""

from __future__ import annotations

import jsonschema
import pytest
import yaml

from screwdrive.executive.tree.json_schema import tree_file_schema
from screwdrive.trees import trees_root
from tests.support.paths import EXAMPLES

TREE_FILES = sorted([*trees_root().glob("*.yaml"), *(trees_root() / "subtrees").glob("*.yaml"),
                     *EXAMPLES.glob("*.yaml")])


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    schema = tree_file_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.mark.parametrize("path", TREE_FILES, ids=lambda p: p.name)
def test_shipped_trees_validate(validator, path):
    assert [e.message for e in validator.iter_errors(yaml.safe_load(path.read_text()))] == []


@pytest.mark.parametrize("text", [
    "variant: v\ntree: {wait: {seconds: soon}}",             # a wrong parameter type
    "variant: v\ntree: {wait: {seconds: 1, secs: 2}}",       # an unknown parameter
    "variant: v\ntree: {wait: {}}",                          # a missing required parameter
    "variant: v\ntree: {retry: {attempts: 0, child: {success: {}}}}",  # out of the declared range
    "variant: v\ntree: {sequence: {memory: true, children: []}}",      # a composite without children
    "variant: v\ntree: {inverter: {}}",                       # a decorator without its child
    "variant: v\ntree: {sucess: {}}",                         # an unknown node type
    "variant: v\ntree: {wait: {seconds: $1x}}",               # not a reference, not a number
    "parameters: {}\npart: p.yaml\ntree: {success: }",        # a subtree file with a part
])
def test_mistakes_fail(validator, text):
    assert list(validator.iter_errors(yaml.safe_load(text)))


def test_references_includes_and_null_bodies_pass(validator):
    text = """
variant: v
parameters: {t: 2}
tree:
  sequence:
    memory: true
    children:
      - wait: {seconds: $t, then: failure}
      - include: subtrees/screw_hole.yaml
        with: {attempts: 2}
      - success:
"""
    assert [e.message for e in validator.iter_errors(yaml.safe_load(text))] == []


def test_parameters_carry_type_default_and_description():
    defs = tree_file_schema()["$defs"]
    seconds = defs["timeout"]["properties"]["seconds"]
    assert seconds["anyOf"][0]["type"] == "number" and "exclusiveMinimum" in seconds["anyOf"][0]
    assert defs["repeat"]["properties"]["times"]["default"] == -1
    assert defs["repeat"]["properties"]["times"]["anyOf"][0]["minimum"] == -1
    assert defs["parallel"]["properties"]["policy"]["anyOf"][0]["enum"] == ["success_on_all", "success_on_one"]
    assert "writes /holes/results" in defs["screw"]["description"]
