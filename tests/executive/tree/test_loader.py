"""The tree-file loader: happy paths compile to real py_trees objects; every error class is
reported as path:line:col with the line asserted."""

from __future__ import annotations

import textwrap
from pathlib import Path

import py_trees
import pytest

from screwdrive.behaviours.framework.context import Context
from screwdrive.devices.clock import VirtualClock
from screwdrive.executive.tree.loader import build_tree, load_variant, parse_override
from screwdrive.spec.schema import SpecError


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(textwrap.dedent(text).lstrip("\n"))
    return p


def errors(path: Path, **overrides) -> list[str]:
    with pytest.raises(SpecError) as info:
        load_variant(path, overrides)
    return [str(p) for p in info.value.problems]


def build(path: Path, **overrides) -> py_trees.behaviour.Behaviour:
    v = load_variant(path, overrides)
    return build_tree(v, Context(clock=VirtualClock())).root


# -- happy paths ------------------------------------------------------------------------------

def test_composites_and_decorators_compile_to_py_trees_classes(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          selector:
            name: Root
            memory: false
            children:
              - sequence:
                  memory: true
                  children:
                    - retry: {attempts: 3, child: {failure: {}}}
                    - inverter: {child: {success: {}}}
              - parallel:
                  policy: success_on_one
                  children: [{running: {}}, {success: {}}]
              - one_shot: {child: {success: {}}}
              - eternal_guard: {key: /go, value: true, child: {success: {}}}
        """)
    root = build(f)
    assert isinstance(root, py_trees.composites.Selector) and root.name == "Root" and not root.memory
    seq, par, one, guard = root.children
    assert isinstance(seq, py_trees.composites.Sequence) and seq.memory
    assert isinstance(seq.children[0], py_trees.decorators.Retry) and seq.children[0].num_failures == 3
    assert isinstance(seq.children[1], py_trees.decorators.Inverter)
    assert isinstance(par, py_trees.composites.Parallel)
    assert isinstance(par.policy, py_trees.common.ParallelPolicy.SuccessOnOne)
    assert isinstance(one, py_trees.decorators.OneShot)
    assert isinstance(guard, py_trees.decorators.EternalGuard)


def test_default_names_are_readable_and_unique_among_siblings(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          sequence:
            memory: true
            children: [{success: {}}, {success: {}}, {tick_counter: {ticks: 1}}]
        """)
    root = build(f)
    assert [c.name for c in root.children] == ["Success", "Success #2", "TickCounter"]


def test_parameters_defaults_refs_and_set_override(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        parameters: {n: 2, label: hello}
        tree:
          sequence:
            name: $label
            memory: true
            children:
              - tick_counter: {ticks: $n}
              - set_blackboard: {key: /price, value: $$5}
        """)
    v = load_variant(f)
    assert v.parameters == {"n": 2, "label": "hello"}
    assert v.root.children[0].params.ticks == 2 and v.root.name == "hello"
    assert v.root.children[1].params.value == "$5"
    v2 = load_variant(f, {"n": 7})
    assert v2.root.children[0].params.ticks == 7


def test_include_with_parameters_and_nested_include(tmp_path):
    write(tmp_path, "subtrees/inner.yaml", """
        parameters: {ticks: 1}
        tree: {tick_counter: {ticks: $ticks}}
        """)
    write(tmp_path, "subtrees/outer.yaml", """
        parameters: {ticks: 1, key: /a}
        tree:
          sequence:
            memory: true
            children:
              - include: inner.yaml
                with: {ticks: $ticks}
              - set_blackboard: {key: $key, value: 1}
        """)
    f = write(tmp_path, "v.yaml", """
        variant: v
        parameters: {t: 4}
        tree:
          include: subtrees/outer.yaml
          name: Twice
          with: {ticks: $t, key: /b}
        """)
    v = load_variant(f)
    assert v.root.name == "Twice"
    assert v.root.children[0].params.ticks == 4 and v.root.children[1].params.key == "/b"
    assert len(v.files) == 3


def test_timeout_uses_the_executive_clock(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree: {timeout: {seconds: 2, child: {running: {}}}}
        """)
    clock = VirtualClock()
    tree = build_tree(load_variant(f), Context(clock=clock))
    tree.tick()
    assert tree.root.status == py_trees.common.Status.RUNNING
    clock.advance(1.9)
    tree.tick()
    assert tree.root.status == py_trees.common.Status.RUNNING
    clock.advance(0.2)
    tree.tick()
    assert tree.root.status == py_trees.common.Status.FAILURE
    assert "timed out" in tree.root.feedback_message


def test_shipped_demo_tree_validates():
    from screwdrive.trees import trees_root

    v = load_variant(trees_root() / "demo.yaml")
    assert v.variant == "demo" and v.node_count >= 5


# -- every error class, with its line -----------------------------------------------------------

def test_yaml_syntax_error_has_line_and_column(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          sequence: {memory: true
            children: []
        """)
    (e,) = errors(f)
    assert e.startswith(f"{f}:4:") and "YAML syntax error" in e


def test_unknown_node_type_suggests_the_right_one(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          sequnce:
            memory: true
            children: [{success: {}}]
        """)
    (e,) = errors(f)
    assert e.startswith(f"{f}:3:3:") and "unknown node type 'sequnce'" in e and 'did you mean "sequence"' in e


def test_unknown_missing_and_mistyped_parameters_all_reported(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          sequence:
            memory: true
            children:
              - tick_counter: {tiks: 3}
              - tick_counter: {ticks: many}
              - retry: {child: {success: {}}}
              - sequence: {memory: maybe, children: [{success: {}}]}
        """)
    es = errors(f)
    assert any(e.startswith(f"{f}:6:") and "unknown parameter 'tiks'" in e and 'did you mean "ticks"' in e for e in es)
    assert any(e.startswith(f"{f}:6:") and "missing required parameter 'ticks'" in e for e in es)
    assert any(e.startswith(f"{f}:7:31:") and "expected an integer" in e for e in es)
    assert any(e.startswith(f"{f}:8:") and "missing required parameter 'attempts'" in e for e in es)
    assert any(e.startswith(f"{f}:9:") and "memory" in e and "expected true or false" in e for e in es)
    assert len(es) == 5


def test_parameter_range_check_reports_at_the_node(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree: {retry: {attempts: 0, child: {success: {}}}}
        """)
    (e,) = errors(f)
    assert e.startswith(f"{f}:2:") and "attempts must be >= 1" in e


def test_undefined_parameter_reference(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        parameters: {ticks: 3}
        tree:
          tick_counter: {ticks: $tick}
        """)
    (e,) = errors(f)
    assert e.startswith(f"{f}:4:25:") and "undefined parameter $tick" in e and 'did you mean "ticks"' in e


def test_missing_include_file(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          sequence:
            memory: true
            children:
              - include: subtrees/nowhere.yaml
        """)
    (e,) = errors(f)
    assert e.startswith(f"{f}:6:18:") and "include file not found" in e and "nowhere.yaml" in e


def test_include_cycle(tmp_path):
    write(tmp_path, "a.yaml", """
        tree: {include: b.yaml}
        """)
    write(tmp_path, "b.yaml", """
        tree:
          sequence:
            memory: true
            children: [{include: a.yaml}]
        """)
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree: {include: a.yaml}
        """)
    (e,) = errors(f)
    assert "b.yaml:4:" in e and "include cycle: v.yaml -> a.yaml -> b.yaml -> a.yaml" in e


def test_composite_without_children(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          sequence:
            memory: true
            children:
              - selector: {memory: false, children: []}
              - parallel: {policy: success_on_all}
        """)
    es = errors(f)
    assert any(e.startswith(f"{f}:6:") and "composite selector has no children" in e for e in es)
    assert any(e.startswith(f"{f}:7:") and "composite parallel has no children" in e for e in es)


def test_decorator_without_exactly_one_child(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          sequence:
            memory: true
            children:
              - inverter: {}
              - retry:
                  attempts: 2
                  children: [{success: {}}, {failure: {}}]
              - inverter:
                  child: [{success: {}}, {failure: {}}]
        """)
    es = errors(f)
    assert any(e.startswith(f"{f}:6:") and "needs exactly one child" in e for e in es)
    assert any(e.startswith(f"{f}:9:") and "takes exactly one `child:`" in e for e in es)
    assert any(e.startswith(f"{f}:11:") and "exactly one child, got a list of 2" in e for e in es)


def test_node_with_two_type_keys(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          success: {}
          failure: {}
        """)
    (e,) = errors(f)
    assert e.startswith(f"{f}:3:3:") and "exactly one key" in e


def test_include_with_unknown_parameter_and_missing_required(tmp_path):
    write(tmp_path, "s.yaml", """
        parameters: {key: null}
        tree: {set_blackboard: {key: $key}}
        """)
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          include: s.yaml
          with: {kee: /x}
        """)
    es = errors(f)
    assert any(e.startswith(f"{f}:4:10:") and "no parameter 'kee'" in e and 'did you mean "key"' in e for e in es)
    assert any(e.startswith(f"{f}:3:") and "'key' has no default" in e for e in es)


def test_the_shipped_screw_subtree_needs_the_includers_torque_window(tmp_path):
    # a default window would accept any tightening of a tree that forgot to give the joint's own
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          include: subtrees/screw_hole.yaml
          with: {attempts: 2}
        """)
    es = errors(f)
    assert any("'torque_min_nm' has no default" in e for e in es)
    assert any("'torque_max_nm' has no default" in e for e in es)


def test_unknown_top_level_key_and_missing_variant(tmp_path):
    f = write(tmp_path, "v.yaml", """
        varient: v
        tree: {success: {}}
        """)
    es = errors(f)
    assert any(e.startswith(f"{f}:1:1:") and "unknown key 'varient'" in e and 'did you mean "variant"' in e for e in es)
    assert any("`variant:`" in e and "required" in e for e in es)


def test_missing_part_file(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        part: parts/none.yaml
        tree: {success: {}}
        """)
    (e,) = errors(f)
    assert e.startswith(f"{f}:2:7:") and "part file not found" in e


def test_errors_in_included_file_carry_that_files_path(tmp_path):
    sub = write(tmp_path, "s.yaml", """
        tree:
          tick_counter: {ticks: x}
        """)
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree: {include: s.yaml}
        """)
    (e,) = errors(f)
    assert e.startswith(f"{sub}:2:25:")


def test_set_override_unknown_or_mistyped(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        parameters: {count: 2}
        tree: {tick_counter: {ticks: $count}}
        """)
    (e,) = errors(f, cuont=3)
    assert "--set cuont" in e and 'did you mean "count"' in e
    (e,) = errors(f, count="lots")
    assert e.startswith(f"{f}:2:14:") and "--set count='lots'" in e


def test_all_errors_of_a_file_at_once(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          sequence:
            memory: true
            children:
              - sucess: {}
              - tick_counter: {}
              - inverter: {}
        """)
    es = errors(f)
    assert [int(e.split(":")[1]) for e in es] == [6, 7, 8]


def test_duplicate_keys_are_errors(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree: {tick_counter: {ticks: 1, ticks: 2}}
        """)
    (e,) = errors(f)
    assert e.startswith(f"{f}:2:") and "duplicate key 'ticks'" in e


@pytest.mark.parametrize("text, value", [("n=3", 3), ("n=2.5", 2.5), ("flag=true", True), ("s=abc", "abc"),
                                         ("s=", "")])
def test_parse_override(text, value):
    assert parse_override(text)[1] == value


def test_parse_override_rejects_garbage():
    with pytest.raises(ValueError):
        parse_override("no-equals")


def test_a_variant_outside_the_checkout_can_use_shipped_subtrees_and_parts(tmp_path):
    f = write(tmp_path, "my_variant.yaml", """
        variant: mine
        part: parts/assembly_object_1.yaml
        tree:
          include: subtrees/safety_hold.yaml
        """)
    v = load_variant(f)
    from screwdrive.trees import trees_root

    assert v.part == (trees_root() / "parts/assembly_object_1.yaml").resolve()
    assert v.root.name == "Safety hold" and (trees_root() / "subtrees/safety_hold.yaml").resolve() in v.files


def test_a_local_file_wins_over_the_shipped_one(tmp_path):
    write(tmp_path, "subtrees/safety_hold.yaml", """
        tree: {success: {name: Mine}}
        """)
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree: {include: subtrees/safety_hold.yaml}
        """)
    assert load_variant(f).root.name == "Mine"


def test_eternal_guard_ticks_its_child_only_while_the_comparison_holds(tmp_path):
    f = write(tmp_path, "v.yaml", """
        variant: v
        tree:
          eternal_guard: {key: /go, value: true, child: {success: {}}}
        """)
    py_trees.blackboard.Blackboard.clear()
    tree = build_tree(load_variant(f), Context(clock=VirtualClock()))
    py_trees.blackboard.Blackboard.set("/go", True)
    tree.tick()
    assert tree.root.status == py_trees.common.Status.SUCCESS
    py_trees.blackboard.Blackboard.set("/go", False)
    tree.tick()
    assert tree.root.status == py_trees.common.Status.FAILURE
