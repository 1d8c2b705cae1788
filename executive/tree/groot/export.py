"""A tree file (and its includes) as BehaviorTree.CPP v4 XML for Groot2.

One ``<BehaviorTree>`` for the variant and one per included subtree file, each include a
``<SubTree ID=...>`` whose attributes are the include's ``with:`` (``$name`` becomes BT.CPP's
``{name}``); a file's ``parameters:`` are the ports of its ``<SubTree>`` model, with their
defaults. What BT.CPP has no place for rides on ``_``-attributes of ``<BehaviorTree>``, which
BT.CPP keeps as non-port attributes (it writes ``_fullpath`` there itself): ``_variant`` (when
the name is not a valid ID), ``_description``, ``_part``, ``_cell`` and ``_file`` (a subtree's
path, relative to the variant file). The file is checked first, exactly as ``validate`` does.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from screwdrive.behaviours.framework.registry import Registry
from screwdrive.executive.tree.groot import model, values
from screwdrive.executive.tree.loader import load_variant, resolve_relative
from screwdrive.spec import schema
from screwdrive.spec.schema import LDict
from screwdrive.trees import trees_root


class _Exporter:
    def __init__(self, registry: Registry, variant_path: Path):
        self.registry = registry
        self.variant_dir = variant_path.parent
        self.ids: dict[Path, str] = {}
        self.trees: dict[str, ET.Element] = {}
        self.models: dict[str, ET.Element] = {}
        self.controls: set[str] = set()

    def reserve(self, wanted: str) -> str:
        base = model.safe_id(wanted)
        taken = set(self.trees) | model.BTCPP_BUILTINS | set(self.registry.names())
        out, n = base, 1
        while out in taken:
            n += 1
            out = f"{base}_{n}"
        self.trees[out] = ET.Element("BehaviorTree", {"ID": out})
        return out

    def file_attr(self, path: Path) -> str:
        """The subtree's path as a variant beside the original would include it."""
        try:
            shipped = path.relative_to(trees_root().resolve()).as_posix()
            if resolve_relative(self.variant_dir / "x.yaml", shipped) == path:
                return shipped
        except ValueError:
            pass
        return Path(os.path.relpath(path, self.variant_dir)).as_posix()

    def tree(self, tid: str, data: LDict, file: Path, meta: dict[str, str]) -> None:
        bt = self.trees[tid]
        bt.attrib.update({k: v for k, v in meta.items() if v})
        params = data.get("parameters") or {}
        if params:
            sub = ET.Element("SubTree", {"ID": tid, "editable": "true"})
            for name, default in params.items():
                attrs = {"name": str(name)}
                plain = schema.plain(default)
                if (cpp := values.cpp_type_of_value(plain)) is not None:
                    attrs["type"] = cpp
                if plain is not None:  # a default is literal as written: no $reference, no $$ escape
                    attrs["default"] = values.encode(values.yaml_literal(plain))
                ET.SubElement(sub, "input_port", attrs)
            self.models[tid] = sub
        bt.append(self.node(data["tree"], file))

    def include(self, raw: LDict, file: Path) -> ET.Element:
        path = resolve_relative(file, str(raw["include"]))
        tid = self.ids.get(path)
        if tid is None:
            tid = self.ids[path] = self.reserve(path.stem)
            data = schema.load(path)
            self.tree(tid, data, path, {"_file": self.file_attr(path),
                                        "_description": str(data.get("description") or "")})
        attrs = {"ID": tid}
        if raw.get("name") is not None:
            attrs["name"] = str(raw["name"])
        for k, v in (raw.get("with") or {}).items():
            attrs[str(k)] = values.encode(schema.plain(v))
        return ET.Element("SubTree", attrs)

    def node(self, raw: LDict, file: Path) -> ET.Element:
        if "include" in raw:
            return self.include(raw, file)
        type_name, body = next(iter(raw.items()))
        spec = self.registry.get(str(type_name))
        assert spec is not None  # load_variant checked every node type
        body = body or {}
        params = {k: schema.plain(v) for k, v in body.items() if k not in ("name", "children", "child")}
        form = model.builtin_form(spec, params) if spec.kind == "composite" else None
        if form is not None:
            tag, attrs = form
        else:
            tag, types = spec.name, model.param_types(spec)
            attrs = {k: values.encode(v, types.get(k)) for k, v in params.items()}
            if spec.kind == "composite":
                self.controls.add(spec.name)
        if body.get("name") is not None:  # a node's name may be a $reference (an include's name may not)
            attrs = {"name": values.encode(schema.plain(body["name"]), str), **attrs}
        element = ET.Element(tag, attrs)
        kids = body.get("children") or ([body["child"]] if body.get("child") is not None else [])
        for child in kids:
            element.append(self.node(child, file))
        return element


def export_groot(path: str | Path, registry: Registry | None = None) -> str:
    """The BT.CPP v4 XML of tree file ``path``; raise SpecError (every problem) when it does not load."""
    if registry is None:
        from screwdrive.executive.tree.catalogue import default_registry

        registry = default_registry()
    variant = load_variant(path, registry=registry)
    data = schema.load(variant.path)
    ex = _Exporter(registry, variant.path)
    main = ex.reserve(variant.variant)
    meta: dict[str, Any] = {"_variant": variant.variant if main != variant.variant else "",
                            "_description": str(data.get("description") or "")}
    for key in ("part", "cell"):
        if data.get(key) is not None:
            meta["_" + key] = str(data[key])
    ex.tree(main, data, variant.path, meta)
    root = ET.Element("root", {"BTCPP_format": "4", "main_tree_to_execute": main})
    root.extend(ex.trees.values())
    nodes = ET.SubElement(root, "TreeNodesModel")
    nodes.extend(ex.models[t] for t in ex.trees if t in ex.models)
    nodes.extend(model.palette(registry, ex.controls))
    ET.indent(root, space="  ")
    text = ET.tostring(root, encoding="unicode")
    return f'<?xml version="1.0" encoding="UTF-8"?>\n<!-- screwdrive export groot {variant.path.name} -->\n{text}\n'


def subtree_trees(path: Path, registry: Registry) -> dict[str, tuple[ET.Element, ET.Element | None]]:
    """The ``<BehaviorTree>`` and ``<SubTree>`` model of subtree file ``path`` and of each file it
    includes, by ID, as :func:`export_groot` writes them (for the importer: does a tree of an XML
    still mean what the file says?)."""
    ex = _Exporter(registry, path.parent)
    tid = ex.ids[path] = ex.reserve(path.stem)
    ex.tree(tid, schema.load(path), path, {})
    return {t: (bt, ex.models.get(t)) for t, bt in ex.trees.items()}
