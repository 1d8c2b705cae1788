"""How each node type of the registry appears in BehaviorTree.CPP v4 XML.

- ``sequence`` and ``selector`` are BT.CPP's own controls, which have the same semantics as
  py_trees': ``memory: true`` is ``Sequence`` / ``Fallback`` (resume at the running child),
  ``memory: false`` is ``ReactiveSequence`` / ``ReactiveFallback`` (re-check from the first child
  every tick). ``parallel`` is BT.CPP's ``Parallel``: ``success_on_all`` is ``success_count=-1``,
  ``success_on_one`` is ``success_count=1``, and both fail on the first failure
  (``failure_count=1``), as py_trees' parallel does. Groot2 knows these, so they need no model.
  A composite whose form cannot be one of them (``memory: $ref``, ``synchronise: false``) is
  written under its own name with its own ``<Control>`` model.
- Every decorator and leaf keeps its registry name as its BT.CPP ID (snake_case: no clash with
  BT.CPP's CamelCase built-ins, whose semantics differ from ours: our ``retry`` counts in the
  journal, our ``timeout`` reads the executive's clock). Their ``<TreeNodesModel>`` entries come
  from the declarations: one ``<input_port>`` per parameter (type, default, description), and
  the blackboard keys the node reads and writes as ``<input_port>`` / ``<output_port>`` /
  ``<inout_port>`` bound by default to that key (``{/holes/targets}``): fixed keys, never remapped.
- A leaf whose declaration says it is a condition (its description starts with "Condition") is a
  ``<Condition>``, every other leaf an ``<Action>``.

BT.CPP's rules for names and ports are those of its ``src/xml_parsing.cpp`` (``validateModelName``,
``validatePortName``) and ``src/basic_types.cpp`` (``findForbiddenChar``, ``IsAllowedPortName``).
"""

from __future__ import annotations

import dataclasses
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any, get_type_hints

from screwdrive.behaviours.framework.registry import NodeSpec, Registry
from screwdrive.executive.tree.groot import values
from screwdrive.spec.schema import Range, type_name

#: BT.CPP v4's built-in node types (``BehaviorTreeFactory``'s constructor, src/bt_factory.cpp).
_BUILTIN_NAMES = (
    "Fallback AsyncFallback Sequence AsyncSequence SequenceWithMemory SequenceStar Parallel ParallelAll "
    "ReactiveSequence ReactiveFallback IfThenElse WhileDoElse TryCatch Inverter RetryUntilSuccessful "
    "KeepRunningUntilFailure Repeat Timeout Delay RunOnce ForceSuccess ForceFailure AlwaysSuccess AlwaysFailure "
    "Script ScriptCondition SetBlackboard Sleep UnsetBlackboard SubTree Precondition Switch2 Switch3 Switch4 "
    "Switch5 Switch6 LoopInt LoopBool LoopDouble LoopString WasEntryUpdated SkipUnlessUpdated WaitValueUpdate"
)
BTCPP_BUILTINS = frozenset(_BUILTIN_NAMES.split())
#: Characters BT.CPP refuses in a model or port name (``findForbiddenChar``).
FORBIDDEN = set(" \t\n\r<>&\"'/\\:*?|.")
#: BT.CPP's attributes that are not ports: pre- and post-conditions (``PreCondNames``, ``PostCondNames``).
CONDITION_ATTRIBUTES = frozenset(("_failureIf", "_successIf", "_skipIf", "_while", "_onSuccess", "_onFailure",
                                  "_onHalted", "_post"))

_MEMORY_FORMS = {("sequence", True): "Sequence", ("sequence", False): "ReactiveSequence",
                 ("selector", True): "Fallback", ("selector", False): "ReactiveFallback"}
BUILTIN_FORMS = {tag: key for key, tag in _MEMORY_FORMS.items()}
PARALLEL = "Parallel"
_SUCCESS_COUNT = {"success_on_all": "-1", "success_on_one": "1"}


def safe_id(text: str) -> str:
    """``text`` as a BT.CPP model name: forbidden characters become ``_``."""
    out = "".join("_" if c in FORBIDDEN or ord(c) < 32 else c for c in text) or "tree"
    return "tree_" + out if out in ("Root", "root") else out


def builtin_form(spec: NodeSpec, params: dict[str, Any]) -> tuple[str, dict[str, str]] | None:
    """The BT.CPP built-in (element, attributes) of a composite with these written parameters, if any."""
    if spec.name in ("sequence", "selector"):
        memory = params.get("memory")
        return (_MEMORY_FORMS[(spec.name, memory)], {}) if isinstance(memory, bool) and set(params) == {"memory"} \
            else None
    if spec.name == "parallel":
        policy, sync = params.get("policy"), params.get("synchronise", True)
        if policy not in _SUCCESS_COUNT or set(params) - {"policy", "synchronise"}:
            return None
        if policy == "success_on_all" and sync is not True:  # success_on_one ignores it, as py_trees does
            return None
        if policy == "success_on_one" and not isinstance(sync, bool):
            return None
        return PARALLEL, {"success_count": _SUCCESS_COUNT[str(policy)], "failure_count": "1"}
    return None


def parallel_policy(attrs: dict[str, str]) -> str:
    """The policy of a BT.CPP ``Parallel`` (BT.CPP's defaults: success_count -1, failure_count 1);
    raise ValueError when py_trees has no such parallel."""
    success, failure = attrs.get("success_count", "-1").strip(), attrs.get("failure_count", "1").strip()
    if failure != "1":
        raise ValueError(f"Parallel failure_count={failure!r}: a py_trees parallel fails on the first failure; "
                         "expected 1")
    for policy, count in _SUCCESS_COUNT.items():
        if success == count:
            return policy
    raise ValueError(f"Parallel success_count={success!r}: expected -1 (success_on_all) or 1 (success_on_one)")


@dataclass(frozen=True)
class KeyPort:
    """A blackboard key of a node as a BT.CPP port bound to that key."""

    name: str
    direction: str  # input_port | output_port | inout_port
    key: str


def key_ports(spec: NodeSpec) -> list[KeyPort]:
    """The node's fixed blackboard keys as ports; a key named by a parameter (``<key>``) is that parameter."""
    fields = {f.name for f in dataclasses.fields(spec.params)}
    out = []
    for key in dict.fromkeys((*spec.reads, *spec.writes)):
        if key.startswith("<"):
            continue
        name = re.sub(r"[^A-Za-z0-9_]", "_", key.strip("/")) or "key"
        name = ("bb_" + name) if not name[0].isalpha() else name
        while name in fields:
            name += "_key"
        direction = ("inout_port" if key in spec.reads and key in spec.writes
                     else "input_port" if key in spec.reads else "output_port")
        out.append(KeyPort(name, direction, key))
    return out


def model_tag(spec: NodeSpec) -> str:
    if spec.kind == "composite":
        return "Control"
    if spec.kind == "decorator":
        return "Decorator"
    return "Condition" if spec.doc.lstrip().lower().startswith("condition") else "Action"


def param_types(spec: NodeSpec) -> dict[str, Any]:
    hints = get_type_hints(spec.params, include_extras=True)
    return {f.name: hints[f.name] for f in dataclasses.fields(spec.params) if f.init}


def _description(field: dataclasses.Field, tp: Any) -> str:
    ranges = [str(r) for r in getattr(tp, "__metadata__", ()) if isinstance(r, Range)]
    text = type_name(tp) + (f", {' and '.join(ranges)}" if ranges else "")
    doc = field.metadata.get("doc") if field.metadata else None
    return f"{doc} ({text})" if doc else text


def node_model(spec: NodeSpec) -> ET.Element:
    """The ``<TreeNodesModel>`` entry of one node type, from its declaration."""
    element = ET.Element(model_tag(spec), {"ID": spec.name})
    hints = param_types(spec)
    for f in dataclasses.fields(spec.params):
        if not f.init:
            continue
        attrs = {"name": f.name, "type": values.cpp_type(hints[f.name])}
        default: Any = dataclasses.MISSING
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        if default is not dataclasses.MISSING and default is not None:
            attrs["default"] = values.encode(list(default) if isinstance(default, tuple) else default, hints[f.name])
        port = ET.SubElement(element, "input_port", attrs)
        port.text = _description(f, hints[f.name]) + ("" if default is not dataclasses.MISSING else ", required")
    for kp in key_ports(spec):
        port = ET.SubElement(element, kp.direction, {"name": kp.name, "default": "{" + kp.key + "}"})
        port.text = f"blackboard key {kp.key} (fixed)"
    if spec.doc:
        fields = ET.SubElement(element, "MetadataFields")
        ET.SubElement(fields, "Metadata", {"description": spec.doc})
    return element


def palette(registry: Registry, used_controls: set[str]) -> list[ET.Element]:
    """Every leaf and decorator of the registry (Groot2's palette), and the composites used in their own form."""
    return [node_model(s) for s in registry.specs() if s.kind != "composite" or s.name in used_controls]
