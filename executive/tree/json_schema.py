"""A JSON Schema (draft 2020-12) of tree files, generated from the node registry.

Editors that read JSON Schema (VS Code's YAML extension with ``# yaml-language-server:
$schema=...``) then complete node types and parameters and flag mistakes as they are typed. It
says what the loader checks by types and ranges: each node type with its parameters (type,
range, default, description), ``children:`` for composites and one ``child:`` for decorators,
includes, and a ``$name`` reference wherever a parameter value may stand. What only the loader
can know (an include's parameters, a part's hole ids, relations between fields) stays the
loader's: ``screwdrive validate`` is still the check.
"""

from __future__ import annotations

import dataclasses
import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin, get_type_hints

from screwdrive.behaviours.framework.registry import NodeSpec, Registry
from screwdrive.spec.schema import Range, type_name

DIALECT = "https://json-schema.org/draft/2020-12/schema"
REF = {"$ref": "#/$defs/parameter_reference"}
PARAMETER_NAME = "^[A-Za-z_][A-Za-z0-9_]*$"


def _ranges(tp: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for r in getattr(tp, "__metadata__", ()):
        if isinstance(r, Range):
            for attr, key in (("gt", "exclusiveMinimum"), ("ge", "minimum"), ("lt", "exclusiveMaximum"),
                              ("le", "maximum")):
                if getattr(r, attr) is not None:
                    out[key] = getattr(r, attr)
    return out


def type_schema(tp: Any) -> dict[str, Any]:
    """The JSON Schema of a value of type hint ``tp``, as the loader's converter reads it."""
    if get_origin(tp) is Annotated:
        base = type_schema(get_args(tp)[0])
        return {**base, **_ranges(tp)}
    origin = get_origin(tp)
    if tp is Any:
        return {}
    if tp is type(None):
        return {"type": "null"}
    if origin is Literal:
        return {"enum": list(get_args(tp))}
    if origin in (Union, types.UnionType):
        return {"anyOf": [type_schema(a) for a in get_args(tp)]}
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return {"type": "integer"}
    if tp is float:
        return {"type": "number"}
    if tp is str:
        return {"type": ["string", "number"]}  # the converter reads a number as its text (hole ids like 1)
    if origin in (list, tuple):
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            return {"type": "array", "prefixItems": [type_schema(a) for a in args], "items": False,
                    "minItems": len(args), "maxItems": len(args)}
        return {"type": "array", **({"items": type_schema(args[0])} if args else {})}
    if origin is dict:
        _, value = get_args(tp) or (str, Any)
        return {"type": "object", "additionalProperties": type_schema(value)}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _object(tp, refs=False)
    return {}


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _jsonable(dataclasses.asdict(value))
    return value


def _object(cls: type, *, refs: bool) -> dict[str, Any]:
    """A dataclass schema as an object; ``refs``: a ``$name`` may stand for any field (a node's parameters)."""
    hints = get_type_hints(cls, include_extras=True)
    props: dict[str, Any] = {}
    required = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        tp = hints[f.name]
        schema = type_schema(tp)
        prop: dict[str, Any] = {"anyOf": [schema, REF]} if refs else dict(schema)
        doc = f.metadata.get("doc") if f.metadata else None
        prop["description"] = (f"{doc} " if doc else "") + f"({type_name(tp)})"
        if f.default is not dataclasses.MISSING:
            prop["default"] = _jsonable(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            prop["default"] = _jsonable(f.default_factory())
        else:
            required.append(f.name)
        props[f.name] = prop
    out: dict[str, Any] = {"type": "object", "properties": props, "additionalProperties": False}
    if required:
        out["required"] = required
    return out


def node_schema(spec: NodeSpec) -> dict[str, Any]:
    """The body of one node type: ``name``, its parameters, and its children."""
    body = _object(spec.params, refs=True)
    props = {"name": {"type": ["string", "number"], "description": "the node's name (default: from its type)"},
             **body["properties"]}
    required = list(body.get("required", []))
    if spec.kind == "composite":
        props["children"] = {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/node"},
                             "description": "the child nodes, in order"}
        required.append("children")
    elif spec.kind == "decorator":
        props["child"] = {"$ref": "#/$defs/node", "description": "the one child node"}
        required.append("child")
    keys = [f"reads {', '.join(spec.reads)}" if spec.reads else "", f"writes {', '.join(spec.writes)}"
            if spec.writes else ""]
    out: dict[str, Any] = {"type": "object", "description": " ".join(
        [spec.doc, *(f"({k})" for k in keys if k)]).strip(), "properties": props, "additionalProperties": False}
    if required:
        out["required"] = required
    else:  # `success:` with nothing after it is a node too
        out["type"] = ["object", "null"]
    return out


def tree_file_schema(registry: Registry | None = None) -> dict[str, Any]:
    """The schema of a variant or subtree file, with every node type of ``registry``."""
    if registry is None:
        from screwdrive.executive.tree.catalogue import default_registry

        registry = default_registry()
    specs = registry.specs()
    nodes = [{"type": "object", "properties": {s.name: {"$ref": f"#/$defs/{s.name}"}}, "required": [s.name],
              "additionalProperties": False, "description": s.doc} for s in specs]
    include = {"type": "object", "description": "reuse a subtree file (parameters: + tree:)",
               "properties": {"include": {"type": "string", "description": "path relative to this file "
                                                                           "(else a shipped file)"},
                              "with": {"type": "object", "description": "the subtree's parameters",
                                       "propertyNames": {"pattern": PARAMETER_NAME}},
                              "name": {"type": ["string", "number"]}},
               "required": ["include"], "additionalProperties": False}
    defs: dict[str, Any] = {
        "parameter_reference": {"type": "string", "pattern": r"^\$[A-Za-z_][A-Za-z0-9_]*$",
                                "description": "$name: a parameter of this file"},
        "node": {"anyOf": [*nodes, include], "description": "a node: one key, its type (or include:)"},
        **{s.name: node_schema(s) for s in specs},
    }
    return {
        "$schema": DIALECT,
        "title": "screwdrive tree file",
        "description": "A variant file (variant:, part:, cell:, parameters:, tree:) or a subtree file "
                       "(parameters:, tree:). Generated from the node registry by `screwdrive schema`.",
        "type": "object",
        "properties": {
            "variant": {"type": "string", "pattern": "^[A-Za-z0-9][A-Za-z0-9_.-]*$",
                        "description": "the product variant's name (names the run folders)"},
            "description": {"type": ["string", "number"]},
            "part": {"type": "string", "description": "the part file (CAD a priori data), relative to this file"},
            "cell": {"type": "string", "description": "the default cell file; --cell overrides"},
            "parameters": {"type": "object", "propertyNames": {"pattern": PARAMETER_NAME},
                           "description": "defaults; --set name=value overrides; $name refers to one"},
            "tree": {"$ref": "#/$defs/node"},
        },
        "required": ["tree"],
        "additionalProperties": False,
        "if": {"not": {"required": ["variant"]}},
        "then": {"properties": {"part": False, "cell": False}},
        "$defs": defs,
    }
