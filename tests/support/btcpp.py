"""BehaviorTree.CPP v4's rules for an XML tree, as its parser applies them, for checking exports.

From BT.CPP 4.10's ``src/xml_parsing.cpp`` (``VerifyXML``: <root>, one <TreeNodesModel>, a
<BehaviorTree> with an ID and exactly one child, a <SubTree> without children whose ID is not a
node type, every element a known node type, a decorator with one child, a control with at least
one, a leaf with none; ``validateModelName``, ``validatePortName``; ``createNodeFromXML``: every
port attribute must be a port of the node's model, "a port with name [..] is found in the XML but
not in the providedPorts()"; ``recursivelyCreateSubtree``: a mandatory SubTree port must be
remapped, and trees must not recurse) and ``src/basic_types.cpp`` (``findForbiddenChar``,
``IsAllowedPortName``, ``IsReservedAttribute``). behaviortreepy checks the first group with
BT.CPP's own code; its simple nodes cannot declare ports, so the port rules are checked here.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from screwdrive.executive.tree.groot.model import BTCPP_BUILTINS, CONDITION_ATTRIBUTES, FORBIDDEN

#: Ports of the BT.CPP built-ins an export uses (their providedPorts()).
BUILTIN_PORTS = {"Sequence": set(), "ReactiveSequence": set(), "Fallback": set(), "ReactiveFallback": set(),
                 "Parallel": {"success_count", "failure_count"}}
MODEL_TAGS = {"Action": "leaf", "Condition": "leaf", "Decorator": "decorator", "Control": "control"}


def _model_name_problem(name: str) -> str | None:
    if not name:
        return "empty model name"
    if name in ("Root", "root"):
        return "'Root' is reserved"
    bad = next((c for c in name if c in FORBIDDEN or ord(c) < 32), None)
    return f"forbidden character {bad!r} in {name!r}" if bad else None


def _port_name_ok(name: str) -> bool:
    return bool(name) and name[0].isalpha() and not any(c in FORBIDDEN for c in name) and name not in (
        "name", "ID", "_autoremap") and name not in CONDITION_ATTRIBUTES


def problems(text: str) -> list[str]:
    """Every way ``text`` breaks BT.CPP v4's rules ([] when it follows them)."""
    root = ET.fromstring(text)
    out: list[str] = []
    if root.tag != "root":
        return ["The XML must have a root node called <root>"]
    if root.get("BTCPP_format") != "4":
        out.append('<root> lacks BTCPP_format="4"')
    models_roots = root.findall("TreeNodesModel")
    if len(models_roots) > 1:
        out.append("Only a single node <TreeNodesModel> is supported")
    kinds: dict[str, str] = {}
    ports: dict[str, set[str]] = {}
    mandatory: dict[str, set[str]] = {}
    for m in (models_roots[0] if models_roots else []):
        mid = m.get("ID")
        if not mid:
            out.append(f"<{m.tag}> in TreeNodesModel: the attribute [ID] is mandatory")
            continue
        if (why := _model_name_problem(mid)) is not None:
            out.append(f"model {mid}: {why}")
        names = {p.get("name", "") for p in m if p.tag in ("input_port", "output_port", "inout_port")}
        for n in names:
            if not _port_name_ok(n):
                out.append(f"model {mid}: port name {n!r} is not allowed")
        if m.tag == "SubTree":
            ports["SubTree:" + mid] = names
            mandatory[mid] = {p.get("name", "") for p in m if p.get("default") is None}
        elif m.tag in MODEL_TAGS:
            kinds[mid], ports[mid] = MODEL_TAGS[m.tag], names
        else:
            out.append(f"unknown model element <{m.tag}>")
    trees = {bt.get("ID", ""): bt for bt in root.findall("BehaviorTree")}
    main = root.get("main_tree_to_execute")
    if main not in trees:
        out.append(f"main_tree_to_execute={main!r} is not a <BehaviorTree>")
    registered = set(kinds) | BTCPP_BUILTINS
    edges: dict[str, set[str]] = {t: set() for t in trees}

    def visit(el: ET.Element, tree: str) -> None:
        n = len(el)
        if el.tag == "SubTree":
            sid = el.get("ID", "")
            edges[tree].add(sid)
            if n:
                out.append(f"<SubTree ID={sid!r}> should not have any child")
            if sid in registered:
                out.append(f"<SubTree ID={sid!r}> uses the name of a registered node")
            if sid not in trees:
                out.append(f"<SubTree ID={sid!r}>: Can't find a tree with name: {sid}")
            remapped = {a for a in el.attrib if _port_name_ok(a)}
            undeclared = remapped - ports.get("SubTree:" + sid, set())
            if undeclared:
                out.append(f"<SubTree ID={sid!r}> remaps {sorted(undeclared)}, not ports of its model")
            missing = mandatory.get(sid, set()) - remapped
            if missing:
                out.append(f"<SubTree ID={sid!r}>: mandatory ports {sorted(missing)} not remapped")
            return
        if el.tag not in registered:
            out.append(f"Node not recognized: {el.tag}")
            return
        if (why := _model_name_problem(el.tag)) is not None:
            out.append(why)
        kind = kinds.get(el.tag) or ("control" if el.tag in BUILTIN_PORTS else "?")
        if kind == "decorator" and n != 1:
            out.append(f"The node '{el.tag}' must have exactly 1 child")
        if kind == "control" and n == 0:
            out.append(f"The node '{el.tag}' must have 1 or more children")
        if kind == "leaf" and n:
            out.append(f"The node '{el.tag}' must not have any child")
        declared = ports.get(el.tag, BUILTIN_PORTS.get(el.tag, set()))
        for attr in el.attrib:
            if _port_name_ok(attr) and attr not in declared:
                out.append(f"a port with name [{attr}] is found in the XML (<{el.tag}>) but not in its model")
        for child in el:
            visit(child, tree)

    for tid, bt in trees.items():
        if (why := _model_name_problem(tid)) is not None:
            out.append(f"<BehaviorTree ID={tid!r}>: {why}")
        if tid in registered:
            out.append(f"<BehaviorTree ID={tid!r}> uses the name of a registered Node")
        if len(bt) != 1:
            out.append(f"The tag <BehaviorTree> with ID '{tid}' must have exactly 1 child")
        for child in bt:
            visit(child, tid)

    def recurses(t: str, seen: tuple[str, ...]) -> bool:
        return any(s in seen or recurses(s, (*seen, s)) for s in edges.get(t, ()))

    out.extend(f"Recursive behavior tree cycle detected: tree '{t}'" for t in trees if recurses(t, (t,)))
    return out
