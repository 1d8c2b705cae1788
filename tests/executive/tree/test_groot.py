"""Groot2 / BehaviorTree.CPP v4 XML: export, import, the round trip of the shipped variants (same
compiled tree), BT.CPP's own parser (behaviortreepy) and its rules, and import errors located in
the XML."""

from __future__ import annotations

import shutil
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import behaviortreepy as btpy
import pytest
from hypothesis import given
from hypothesis import strategies as st

from screwdrive.executive.run.session import compile_only
from screwdrive.executive.tree.compare import differences
from screwdrive.executive.tree.groot import values
from screwdrive.executive.tree.groot.export import export_groot
from screwdrive.executive.tree.groot.importer import import_groot
from screwdrive.spec.schema import SpecError
from screwdrive.trees import trees_root
from tests.support import btcpp
from tests.support.paths import EXAMPLES

VARIANTS = ("assembly_object_1", "assembly_object_2", "demo")


def shipped(name: str) -> Path:
    return trees_root() / f"{name}.yaml"


def round_trip(src: Path, tmp: Path, edit=None) -> tuple[Path, object]:
    xml = export_groot(src)
    if edit is not None:
        xml = edit(xml)
    (tmp / "t.xml").write_text(xml)
    result = import_groot(tmp / "t.xml", tmp / "t.yaml")
    (tmp / "t.yaml").write_text(result.text)
    return tmp / "t.yaml", result


def same_tree(a: Path, b: Path) -> list[str]:
    return differences(compile_only(a)[1].root, compile_only(b)[1].root)


def write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(textwrap.dedent(text).lstrip("\n"))
    return p


# -- the round trip ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", VARIANTS)
def test_round_trip_gives_the_same_compiled_tree(name, tmp_path):
    back, result = round_trip(shipped(name), tmp_path)
    assert same_tree(shipped(name), back) == []
    if name != "demo":  # the shipped subtrees come back as includes, not inline copies
        assert set(result.includes) == {"safety_hold", "perceive_holes", "screw_hole"} and not result.inlined
        assert "include: subtrees/screw_hole.yaml" in result.text


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.yaml")))
def test_examples_round_trip_beside_their_own_parts(name, tmp_path):
    """An integrator's tree with its own part file: the import written beside the original."""
    shutil.copytree(EXAMPLES, tmp_path / "examples")
    src = tmp_path / "examples" / name
    back, _ = round_trip(src, src.parent)
    assert same_tree(src, back) == []


def test_compare_sees_what_differs(tmp_path):
    """The helper the round trip relies on: a parameter, a name and an order are differences."""
    assert same_tree(shipped("assembly_object_1"), shipped("assembly_object_1")) == []
    diff = same_tree(shipped("assembly_object_1"), shipped("assembly_object_2"))
    assert diff and all("Tighten: parameters" in d for d in diff)
    a = write(tmp_path, "a.yaml", """
        variant: v
        tree: {sequence: {memory: true, children: [{wait: {name: A, seconds: 1}}, {wait: {name: B, seconds: 1}}]}}
        """)
    b = write(tmp_path, "b.yaml", """
        variant: v
        tree: {sequence: {memory: true, children: [{wait: {name: B, seconds: 1}}, {wait: {name: A, seconds: 1}}]}}
        """)
    c = write(tmp_path, "c.yaml", """
        variant: v
        tree: {sequence: {memory: false, children: [{wait: {name: A, seconds: 1}}, {wait: {name: B, seconds: 2}}]}}
        """)
    assert any("name 'A' != 'B'" in d for d in same_tree(a, b))
    assert len(same_tree(a, c)) == 2  # memory, and B's seconds


def test_unusual_values_and_forms_round_trip(tmp_path):
    """Values whose plain port string would read back differently, references, literal dollars, and
    composites that have no BT.CPP built-in form."""
    sub = write(tmp_path, "mine/sub.yaml", """
        parameters: {secs: null, label: "$$price"}
        tree: {wait: {name: $label, seconds: $secs}}
        """)
    src = write(tmp_path, "v.yaml", """
        variant: odd.variant
        parameters: {mem: true, word: "yes", n: 3, cost: "$$5"}
        tree:
          sequence:
            memory: $mem
            children:
              - parallel:
                  policy: success_on_all
                  synchronise: false
                  children:
                    - set_blackboard: {key: /x/y, value: {a: [1, "2"]}}
                    - check_blackboard: {key: /x/z, value: $word}
                    - set_blackboard: {key: /x/w, value: "true"}
              - selector:
                  memory: true
                  children:
                    - capture_station: {cameras: [c2, c1], lights: false}
                    - tick_counter: {name: "{braces}", ticks: $n}
              - include: mine/sub.yaml
                name: Sub
                with: {secs: 2}
              - include: mine/sub.yaml
                with: {secs: $n}
              - wait: {name: $cost, seconds: 1}
        """)
    assert sub.is_file()
    back, result = round_trip(src, tmp_path)
    assert same_tree(src, back) == []
    assert result.variant == "odd.variant"
    xml = export_groot(src)
    assert 'cameras="c2;c1"' in xml and '<sequence memory="{mem}">' in xml and "<Fallback>" in xml
    assert btcpp.problems(xml) == []
    # without its file the subtree is written inline, named, its ports filled: the same tree still
    back, result = round_trip(src, tmp_path, lambda x: x.replace(' _file="mine/sub.yaml"', ""))
    assert result.inlined == ("sub",) and "include" not in result.text
    assert same_tree(src, back) == []


def test_a_subtree_edited_in_groot_is_written_inline_with_its_ports_filled(tmp_path):
    def edit(xml: str) -> str:
        old = '<retract name="Retract" approach_mm="{approach_mm}" speed="{speed}" />'
        assert old in xml
        return xml.replace(old, '<retract name="Retract" approach_mm="{approach_mm}" speed="0.1" />')

    back, result = round_trip(shipped("assembly_object_1"), tmp_path, edit)
    assert result.inlined == ("screw_hole",) and "screw_hole" not in result.includes
    diff = same_tree(shipped("assembly_object_1"), back)
    assert len(diff) == 1 and diff[0].endswith("Retract: parameters (('name', 'Retract'), ('params', ('Params', "
                                               "(('approach_mm', 30.0), ('speed', 0.05), ('acceleration', 0.5)))))"
                                               " != (('name', 'Retract'), ('params', ('Params', (('approach_mm', "
                                               "30.0), ('speed', 0.1), ('acceleration', 0.5)))))")


@given(st.one_of(st.integers(), st.floats(allow_nan=False), st.booleans(), st.none(), st.text(),
                 st.lists(st.text(max_size=5), max_size=3), st.dictionaries(st.text(max_size=3), st.integers())))
def test_every_value_reads_back_as_itself(value):
    literal = values.yaml_literal(value)
    assert values._same(values.decode(values.encode(literal)), literal)


# -- BehaviorTree.CPP's own parser and rules --------------------------------------------------

def _factory(xml: str, ticks: list[str]) -> btpy.BehaviorTreeFactory:
    """A BT.CPP factory with every node type of the XML's TreeNodesModel registered: actions succeed,
    conditions fail (no safety stop), decorators pass their child's status through."""
    factory = btpy.BehaviorTreeFactory()

    def action(node):
        ticks.append(node.name())
        return btpy.NodeStatus.SUCCESS

    def condition(node):
        ticks.append(node.name())
        return btpy.NodeStatus.FAILURE

    for m in ET.fromstring(xml).find("TreeNodesModel"):
        if m.tag == "Action":
            factory.register_simple_action(m.get("ID"), action)
        elif m.tag == "Condition":
            factory.register_simple_condition(m.get("ID"), condition)
        elif m.tag == "Decorator":
            factory.register_simple_decorator(m.get("ID"), lambda status, node: status)
    return factory


def _portless(xml: str) -> str:
    """The XML without the ports of our own nodes (behaviortreepy's simple nodes cannot declare
    any), with every SubTree port given (behaviortreepy's BT.CPP 4.8 drops a SubTree model's string
    defaults, which BT.CPP 4.10 applies itself)."""
    root = ET.fromstring(xml)
    models = {m.get("ID"): m for m in root.find("TreeNodesModel") if m.tag == "SubTree"}
    for el in root.iter():
        if el.tag == "SubTree" and el.get("ID") in models:
            for port in models[el.get("ID")]:
                el.attrib.setdefault(port.get("name"), port.get("default", ""))
        elif el.tag != "root" and el.tag[:1].islower():
            el.attrib = {k: v for k, v in el.attrib.items() if k == "name"}
    return ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize("name", VARIANTS)
def test_behaviortree_cpp_parses_the_export_and_ticks_the_same_leaves_in_order(name):
    xml = export_groot(shipped(name))
    ticks: list[str] = []
    factory = _factory(xml, ticks)
    factory.register_behavior_tree_from_text(xml)  # BT.CPP's VerifyXML: structure, node types, subtrees
    assert set(factory.registered_behavior_trees()) >= {ET.fromstring(xml).get("main_tree_to_execute")}
    tree = _factory(xml, ticks).create_tree_from_text(_portless(xml))
    assert tree.tick_while_running(0) == btpy.NodeStatus.SUCCESS
    root = compile_only(shipped(name))[1].root
    leaves = [n.name for n in root.iterate() if not n.children]
    if name == "demo":  # repeat runs its child `holes` times in py_trees; BT.CPP's stub decorator once
        leaves = list(dict.fromkeys(leaves))
    # the safety hold's branch stops at its condition (no stop): the rest in py_trees' order, each once
    skipped = set() if name == "demo" else {"Halt all motion", "Wait for clearance"}
    assert ticks == [n for n in leaves if n not in skipped]


def test_behaviortree_cpp_refuses_a_broken_export():
    """The parse above can fail: a decorator with two children is refused by BT.CPP itself."""
    xml = export_groot(shipped("assembly_object_1"))
    broken = xml.replace('<align_arm name="Align camera to the part" />',
                         '<retry attempts="2"><align_arm /><finish /></retry>')
    with pytest.raises(RuntimeError, match="must have exactly 1 child"):
        _factory(broken, []).register_behavior_tree_from_text(broken)


@pytest.mark.parametrize("name", VARIANTS)
def test_the_export_follows_behaviortree_cpp_rules(name):
    xml = export_groot(shipped(name))
    assert btcpp.problems(xml) == []
    root = ET.fromstring(xml)
    model = {m.get("ID"): m for m in root.find("TreeNodesModel")}
    screw = model["screw"]
    assert screw.tag == "Action" and model["safety_stopped"].tag == "Condition"
    assert {p.get("name"): (p.tag, p.get("type"), p.get("default")) for p in screw}["program"] == (
        "input_port", "int", None)
    assert ("output_port", None, "{/holes/results}") in {(p.tag, p.get("type"), p.get("default")) for p in screw}


def test_the_rules_check_can_fail():
    xml = export_groot(shipped("assembly_object_1"))
    assert any("port with name [speeed]" in p for p in btcpp.problems(xml.replace('speed="{speed}"',
                                                                                   'speeed="{speed}"', 1)))
    assert any("Can't find a tree" in p for p in btcpp.problems(xml.replace('SubTree ID="screw_hole"',
                                                                             'SubTree ID="screw_holes"')))


# -- import errors ----------------------------------------------------------------------------

def _import_errors(tmp_path: Path, xml: str) -> list[str]:
    f = tmp_path / "bad.xml"
    f.write_text(xml)
    with pytest.raises(SpecError) as info:
        import_groot(f, tmp_path / "bad.yaml")
    return [str(p) for p in info.value.problems]


def _doc(body: str) -> str:
    return ('<root BTCPP_format="4" main_tree_to_execute="v">\n  <BehaviorTree ID="v">\n'
            f"{body}\n  </BehaviorTree>\n</root>\n")


@pytest.mark.parametrize(("body", "line", "expected"), [
    ('    <Sequence>\n      <wiat seconds="1"/>\n    </Sequence>', 4, "unknown node type <wiat> (did you mean"),
    ('    <wait seconds="soon"/>', 3, "<wait> seconds='soon': expected a number"),
    ('    <wait seconds="-1"/>', 3, "seconds must be >= 0, got -1"),
    ('    <wait secs="1"/>', 3, "<wait> has no port 'secs'"),
    ("    <wait/>", 3, "missing required parameter 'seconds'"),
    ('    <wait seconds="{t}"/>', 3, "uses {t}, which is not a port of tree 'v'"),
    ('    <SubTree ID="nope"/>', 3, "<SubTree ID='nope'>: no <BehaviorTree> has that ID"),
    ('    <Parallel failure_count="2"><success/></Parallel>', 3, "failure_count='2'"),
    ('    <retry attempts="2"/>', 3, "expected exactly 1 child, found 0"),
    ('    <RetryUntilSuccessful num_attempts="2"><success/></RetryUntilSuccessful>', 3,
     "BehaviorTree.CPP's RetryUntilSuccessful has no equivalent"),
    ('    <success _skipIf="x"/>', 3, "pre- and post-conditions have no equivalent"),
    ('    <finish holes_results="{other}"/>', 3, "blackboard key /holes/results is fixed"),
    ('    <navigate goal="{@goal}"/>', 3, "expected {name}, a port of this tree"),
])
def test_import_errors_are_located_in_the_xml(tmp_path, body, line, expected):
    errs = _import_errors(tmp_path, _doc(body))
    assert any(e.startswith(f"{tmp_path / 'bad.xml'}:{line}:") and expected in e for e in errs), errs


def test_import_refuses_what_is_not_btcpp_v4_xml(tmp_path):
    unclosed = "<root BTCPP_format='4'>\n<oops>\n</root>"
    assert ":3:3: XML syntax error: mismatched tag" in _import_errors(tmp_path, unclosed)[0]
    assert 'expected BTCPP_format="4"' in _import_errors(tmp_path, _doc("<success/>").replace(
        ' BTCPP_format="4"', ' BTCPP_format="3"'))[0]
    bomb = '<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY a "aaaa">]>\n<root BTCPP_format="4"/>'
    assert "DOCTYPE is not allowed" in _import_errors(tmp_path, bomb)[0]


def test_subtree_shorthands_of_btcpp_are_understood(tmp_path):
    """``{=}`` and ``_autoremap`` pass the caller's parameter of the same name, as BT.CPP does."""
    def edit(xml: str) -> str:
        old = ('<SubTree ID="screw_hole" program="{program}" attempts="{screw_attempts}" '
               'torque_min_nm="{torque_min_nm}" torque_max_nm="{torque_max_nm}" />')
        assert old in xml
        new = '<SubTree ID="screw_hole" _autoremap="true" program="{=}" attempts="{screw_attempts}" />'
        return xml.replace(old, new)

    back, result = round_trip(shipped("assembly_object_1"), tmp_path, edit)
    assert "with: {program: $program, attempts: $screw_attempts, torque_min_nm: $torque_min_nm" in result.text
    assert same_tree(shipped("assembly_object_1"), back) == []
