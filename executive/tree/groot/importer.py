"""BehaviorTree.CPP v4 XML (as ``export`` writes it, or as Groot2 saved it after an edit) back to
a tree file.

A ``<SubTree>`` becomes an ``include:`` when its tree corresponds to a subtree file and still
means what that file says: the file named by the tree's ``_file`` attribute, else
``subtrees/<ID>.yaml``, looked up relative to the output file like any include (so the shipped
subtrees are found), and compared with the XML's tree as ``export`` would write it. Otherwise
(no such file, or the tree was edited in Groot2) the subtree is written inline, its ports
replaced by the values the ``<SubTree>`` gives them (or their defaults): the result means the same
in both cases. Every problem is reported at the XML's line and column.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from screwdrive.behaviours.framework.registry import NodeSpec, Registry
from screwdrive.executive.tree.groot import model, values
from screwdrive.executive.tree.groot.export import subtree_trees
from screwdrive.executive.tree.groot.xml_read import Element, read_xml
from screwdrive.executive.tree.loader import resolve_relative
from screwdrive.spec.schema import Converter, LDict, Problem, SpecError, did_you_mean


@dataclass(frozen=True)
class Imported:
    """A tree file made from an XML: its text, and which subtrees became includes or were inlined."""

    text: str
    variant: str
    includes: tuple[str, ...]
    inlined: tuple[str, ...]


@dataclass
class _Tree:
    element: Element
    ports: dict[str, str | None]  # port -> default (None: required), from the <SubTree> model


class _Flow(dict):
    """A mapping written in flow style (a leaf's parameters, an include's `with:`)."""


class _Dumper(yaml.SafeDumper):
    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)  # list items indented under their key, as the shipped trees are


_Dumper.add_representer(_Flow, lambda d, data: d.represent_mapping("tag:yaml.org,2002:map", data, flow_style=True))


class _Importer:
    def __init__(self, path: Path, registry: Registry, out: Path):
        self.path, self.registry, self.out = path, registry, out
        self.problems: list[Problem] = []
        self.trees: dict[str, _Tree] = {}
        self.targets: dict[str, str | None] = {}
        self.includes: list[str] = []
        self.inlined: list[str] = []

    def error(self, at: Element, message: str) -> None:
        self.problems.append(at.at(message))

    # -- the document ---------------------------------------------------------------------------
    def read(self, root: Element) -> str | None:
        if root.tag != "root":
            self.error(root, f'expected <root BTCPP_format="4"> at the top, found <{root.tag}>')
            return None
        fmt = root.attrs.get("BTCPP_format")
        if fmt != "4":
            self.error(root, 'expected BTCPP_format="4" on <root> (BehaviorTree.CPP v4 XML)'
                       + (f', found "{fmt}"' if fmt is not None else ""))
        models: dict[str, Element] = {}
        for child in root.children:
            if child.tag == "BehaviorTree":
                tid = child.attrs.get("ID")
                if not tid:
                    self.error(child, "<BehaviorTree> needs an ID attribute")
                elif tid in self.trees:
                    first = self.trees[tid].element.mark.line
                    self.error(child, f"tree {tid!r} is defined twice (first at line {first})")
                elif len(child.children) != 1:
                    self.error(child, f"<BehaviorTree ID={tid!r}> must have exactly 1 child, "
                               f"found {len(child.children)}")
                else:
                    self.trees[tid] = _Tree(child, {})
            elif child.tag == "TreeNodesModel":
                for m in child.children:
                    if m.tag == "SubTree" and m.attrs.get("ID"):
                        models[m.attrs["ID"]] = m
            elif child.tag == "include":
                self.error(child, "<include> is not supported: export the tree again (one file holds every tree)")
            else:
                self.error(child, f"unexpected <{child.tag}> in <root>: expected <BehaviorTree> or <TreeNodesModel>")
        for tid, m in models.items():
            if tid in self.trees:
                ports = {p.attrs.get("name", ""): p.attrs.get("default") for p in m.children
                         if p.tag in ("input_port", "output_port", "inout_port")}
                self.trees[tid] = _Tree(self.trees[tid].element, ports)
        main = root.attrs.get("main_tree_to_execute") or (next(iter(self.trees)) if len(self.trees) == 1 else None)
        if main is None:
            self.error(root, "main_tree_to_execute is missing and there is more than one <BehaviorTree>")
        elif main not in self.trees:
            self.error(root, f"main_tree_to_execute={main!r}: no <BehaviorTree> has that ID"
                       + did_you_mean(main, self.trees))
            return None
        return main

    def document(self, main: str) -> dict[str, Any]:
        tree = self.trees[main]
        attrs = tree.element.attrs
        doc: dict[str, Any] = {"variant": attrs.get("_variant") or main}
        for key in ("description", "part", "cell"):
            if attrs.get("_" + key):
                doc[key] = attrs["_" + key]
        params = {}
        for name, default in tree.ports.items():
            value = self.value(tree.element, name, default, None) if default is not None else None
            params[name] = value[1:] if isinstance(value, str) and value.startswith("$$") else value  # literal
        if params:
            doc["parameters"] = params
        doc["tree"] = self.node(tree.element.children[0], main, None, (main,))
        return doc

    # -- values ---------------------------------------------------------------------------------
    def value(self, at: Element, port: str, text: str, tp: Any) -> Any:
        try:
            return values.decode(text, tp)
        except values.BadValue as exc:
            self.error(at, f"<{at.tag}> {port}={text!r}: {exc}")
            return None

    def scoped(self, at: Element, value: Any, tid: str, subst: dict[str, Any] | None) -> Any:
        """A decoded value in the scope of tree ``tid``: a reference must be one of its ports, and
        inside an inlined subtree it is replaced by what the port was given."""
        if isinstance(value, str) and (m := values.REF.match(value)):
            port = m.group(1)
            if port not in self.trees[tid].ports:
                self.error(at, f"<{at.tag}> uses {{{port}}}, which is not a port of tree {tid!r} "
                           f"(declare it in <TreeNodesModel><SubTree ID={tid!r}>)"
                           + did_you_mean(port, self.trees[tid].ports))
                return value
            return subst[port] if subst is not None else value
        return value

    def name(self, el: Element, tid: str, subst: dict[str, Any] | None) -> Any:
        return self.scoped(el, self.value(el, "name", el.attrs["name"], str), tid, subst)

    # -- nodes ----------------------------------------------------------------------------------
    def node(self, el: Element, tid: str, subst: dict[str, Any] | None, stack: tuple[str, ...]) -> Any:
        if el.tag == "SubTree":
            return self.subtree(el, tid, subst, stack)
        for attr in el.attrs:
            if attr in model.CONDITION_ATTRIBUTES:
                self.error(el, f"<{el.tag}> {attr}: BehaviorTree.CPP's pre- and post-conditions have no "
                           "equivalent in a tree file")
        if el.tag in model.BUILTIN_FORMS or el.tag == model.PARALLEL:
            return self.builtin(el, tid, subst, stack)
        spec = self.registry.get(el.tag)
        if spec is None:
            known = [*self.registry.names(), *model.BUILTIN_FORMS, model.PARALLEL, "SubTree"]
            what = (f"BehaviorTree.CPP's {el.tag} has no equivalent among screwdrive's node types"
                    if el.tag in model.BTCPP_BUILTINS else f"unknown node type <{el.tag}>")
            self.error(el, what + did_you_mean(el.tag, known) + " (`screwdrive nodes` lists them)")
            return None
        body: dict[str, Any] = {}
        if "name" in el.attrs:
            body["name"] = self.name(el, tid, subst)
        body.update(self.params(el, spec, tid, subst))
        return {spec.name: self.children(el, spec.kind, body, tid, subst, stack)}

    def children(self, el: Element, kind: str, body: dict[str, Any], tid: str, subst: dict[str, Any] | None,
                 stack: tuple[str, ...]) -> dict[str, Any]:
        n = len(el.children)
        if kind == "leaf" and n:
            self.error(el, f"<{el.tag}> is a leaf: expected no children, found {n}")
        elif kind == "decorator" and n != 1:
            self.error(el, f"<{el.tag}> is a decorator: expected exactly 1 child, found {n}")
        elif kind == "composite" and not n:
            self.error(el, f"<{el.tag}> is a control node: expected 1 or more children, found none")
        kids = [self.node(c, tid, subst, stack) for c in el.children]
        if kind == "decorator" and kids:
            body["child"] = kids[0]
        elif kind == "composite":
            body["children"] = kids
        return body if kind != "leaf" else _Flow(body)

    def builtin(self, el: Element, tid: str, subst: dict[str, Any] | None, stack: tuple[str, ...]) -> Any:
        body: dict[str, Any] = {"name": self.name(el, tid, subst)} if "name" in el.attrs else {}
        allowed = {"name"} | ({"success_count", "failure_count"} if el.tag == model.PARALLEL else set())
        for attr in el.attrs:
            if attr not in allowed and not attr.startswith("_"):
                self.error(el, f"<{el.tag}> has no port {attr!r}" + (
                    "; expected success_count, failure_count" if el.tag == model.PARALLEL else ""))
        if el.tag == model.PARALLEL:
            try:
                body["policy"] = model.parallel_policy(el.attrs)
            except ValueError as exc:
                self.error(el, str(exc))
            type_name = "parallel"
        else:
            type_name, memory = model.BUILTIN_FORMS[el.tag]
            body["memory"] = memory
        return {type_name: self.children(el, "composite", body, tid, subst, stack)}

    def params(self, el: Element, spec: NodeSpec, tid: str, subst: dict[str, Any] | None) -> dict[str, Any]:
        types = model.param_types(spec)
        keys = {kp.name: kp for kp in model.key_ports(spec)}
        out: dict[str, Any] = {}
        bad: set[str] = set()
        for attr, text in el.attrs.items():
            if attr == "name" or attr.startswith("_"):
                continue
            if attr in keys:
                if text.strip() != "{" + keys[attr].key + "}":
                    self.error(el, f"<{el.tag}> {attr}: the node's blackboard key {keys[attr].key} is fixed; "
                               f"it cannot be remapped to {text!r}")
                continue
            if attr not in types:
                self.error(el, f"<{el.tag}> has no port {attr!r}" + did_you_mean(attr, [*types, *keys])
                           + (f"; expected {', '.join(types)}" if types else "; it takes none"))
                continue
            before = len(self.problems)
            value = self.value(el, attr, text, types[attr])
            if len(self.problems) == before:  # a value that could not be read is said once, not again as null
                out[attr] = self.scoped(el, value, tid, subst)
            else:
                bad.add(attr)
        self.check(el, spec, out, bad)
        return out

    def check(self, el: Element, spec: NodeSpec, params: dict[str, Any], bad: set[str]) -> None:
        """Types, ranges and required parameters, at the element's line (references are checked by the loader)."""
        refs = {k for k, v in params.items() if isinstance(v, str) and values.REF.match(v)} | bad
        src = LDict({k: (v[1:] if isinstance(v, str) and v.startswith("$$") else v)
                     for k, v in params.items() if k not in refs})
        src.mark, src.key_marks, src.value_marks = el.mark, {}, {}
        conv = Converter()
        conv.dataclass(spec.params, src, f"<{el.tag}>", el.mark)
        self.problems.extend(p for p in conv.problems
                             if not any(f"missing required parameter {r!r}" in p.message for r in refs))

    def subtree(self, el: Element, tid: str, subst: dict[str, Any] | None, stack: tuple[str, ...]) -> Any:
        target = el.attrs.get("ID", "")
        if target not in self.trees:
            self.error(el, f"<SubTree ID={target!r}>: no <BehaviorTree> has that ID" + did_you_mean(target, self.trees))
            return None
        if target in stack:
            self.error(el, "SubTree cycle: " + " -> ".join((*stack, target)))
            return None
        tree = self.trees[target]
        given: dict[str, Any] = {}
        for attr, text in el.attrs.items():
            if attr in ("ID", "name") or attr.startswith("_"):
                continue
            if attr not in tree.ports:
                self.error(el, f"<SubTree ID={target!r}> has no port {attr!r}" + did_you_mean(attr, tree.ports)
                           + (f"; its ports: {', '.join(tree.ports)}" if tree.ports else "; it has none"))
                continue
            text = "{" + attr + "}" if text == "{=}" else text  # BT.CPP's shorthand for the same name
            given[attr] = self.scoped(el, self.value(el, attr, text, None), tid, subst)
        if el.attrs.get("_autoremap", "").strip().lower() == "true":  # BT.CPP: a port meets the caller's namesake
            for port in tree.ports:
                if port not in given and port in self.trees[tid].ports:
                    given[port] = self.scoped(el, "$" + port, tid, subst)
        file = self.include_target(target)
        if file is not None:
            self.includes.append(target)
            node: dict[str, Any] = {"include": file}
            if given:
                node["with"] = _Flow(given)
            if "name" in el.attrs:
                node["name"] = el.attrs["name"]
            return node
        self.inlined.append(target)
        inner: dict[str, Any] = {}
        for port, default in tree.ports.items():
            if port in given:
                inner[port] = given[port]
            elif default is not None:
                inner[port] = self.scoped(el, self.value(el, port, default, None), tid, subst)
            else:
                self.error(el, f"<SubTree ID={target!r}>: port {port!r} has no default; give it on the <SubTree>")
        out = self.node(tree.element.children[0], target, inner, (*stack, target))
        if "name" in el.attrs and isinstance(out, dict) and out:
            if "include" in out:
                out["name"] = el.attrs["name"]
            else:
                body = next(iter(out.values()))
                named = values.yaml_literal(el.attrs["name"])  # an include's name is literal, a node's may refer
                body_named = {"name": named, **{k: v for k, v in body.items() if k != "name"}}
                out = {next(iter(out)): _Flow(body_named) if isinstance(body, _Flow) else body_named}
        return out

    # -- includes -------------------------------------------------------------------------------
    def include_target(self, tid: str) -> str | None:
        if tid not in self.targets:
            tree = self.trees[tid]
            candidates = [c for c in (tree.element.attrs.get("_file"), f"subtrees/{tid}.yaml") if c]
            self.targets[tid] = next((c for c in dict.fromkeys(candidates) if self.same(tid, c)), None)
        return self.targets[tid]

    def same(self, tid: str, include: str) -> bool:
        path = resolve_relative(self.out, include)
        if not path.is_file():
            return False
        try:
            exported = subtree_trees(path, self.registry)
        except (SpecError, KeyError, TypeError, AttributeError, StopIteration, AssertionError):
            # a file of that name that is no valid subtree file (nothing checked it): it cannot be
            # what the XML's tree came from, so the tree is written inline
            return False
        if model.safe_id(path.stem) not in exported or next(iter(exported)) != tid:
            return False
        for xid, (bt, sub) in exported.items():
            if xid not in self.trees:
                return False
            mine = self.trees[xid]
            if _canon_et(bt[0]) != _canon(mine.element.children[0]):
                return False
            ports = {p.get("name", ""): p.get("default") for p in sub} if sub is not None else {}
            if ports != mine.ports:
                return False
        return True


def _canon(el: Element) -> tuple:
    return (el.tag, tuple(sorted((k, v) for k, v in el.attrs.items() if not k.startswith("_"))),
            tuple(_canon(c) for c in el.children))


def _canon_et(el: ET.Element) -> tuple:
    return (el.tag, tuple(sorted((k, v) for k, v in el.attrib.items() if not k.startswith("_"))),
            tuple(_canon_et(c) for c in el))


def import_groot(xml_path: str | Path, out: str | Path | None = None, registry: Registry | None = None) -> Imported:
    """The tree file of a BT.CPP v4 XML; ``out`` is where it will be written (includes are relative
    to it; default: beside the XML). Raise SpecError with every problem, located in the XML."""
    if registry is None:
        from screwdrive.executive.tree.catalogue import default_registry

        registry = default_registry()
    path = Path(xml_path)
    out_path = Path(out) if out is not None else path.with_suffix(".yaml")
    imp = _Importer(path, registry, out_path.resolve())
    main = imp.read(read_xml(path))
    doc = imp.document(main) if main is not None and not imp.problems else None
    if imp.problems or doc is None:
        raise SpecError(imp.problems or [Problem(read_xml(path).mark, "no tree to import")])
    text = f"# imported from {path.name} by screwdrive import groot\n" + yaml.dump(
        doc, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=120, default_flow_style=False)
    return Imported(text, str(doc["variant"]), tuple(dict.fromkeys(imp.includes)), tuple(dict.fromkeys(imp.inlined)))
