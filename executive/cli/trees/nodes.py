"""``screwdrive nodes [NAME]``: every node type a tree file may use, from the declarations in the
code; with NAME, one type with its whole description."""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import re
import textwrap

from screwdrive.behaviours.framework.registry import NodeSpec, node_spec
from screwdrive.executive.cli.exit import Exit

WIDTH = 110  # the listing's line length
INDENT = 25  # where a summary starts (after "  name" padded)
#: A sentence ends at . ! or ? followed by a space and a capital, a backquote or a parenthesis
#: ("0.5 mm" and "e.g. the" are not ends).
_SENTENCE_END = re.compile(r"(?<=[.!?])\s+(?=[A-Z`(])")


def description(spec: NodeSpec) -> str:
    """The node type's whole description: its class's docstring, or the declaration's text for the
    py_trees types declared without a class of ours."""
    from screwdrive.executive.tree.catalogue import BEHAVIOUR_MODULES

    for module_name in BEHAVIOUR_MODULES:
        for obj in vars(importlib.import_module(module_name)).values():
            declared = node_spec(obj) if inspect.isclass(obj) else None
            if declared is not None and declared.name == spec.name:
                return inspect.cleandoc(obj.__doc__ or spec.doc)
    return spec.doc


def summary(text: str) -> str:
    """The first sentence of the description's first paragraph, whole (never cut mid-sentence)."""
    paragraph = " ".join(text.split("\n\n", 1)[0].split())
    return _SENTENCE_END.split(paragraph, 1)[0]


def _wrapped(text: str, first: str) -> str:
    return textwrap.fill(text, WIDTH, initial_indent=first, subsequent_indent=" " * INDENT)


def _json(spec: NodeSpec) -> dict:
    from screwdrive.spec.schema import schema_rows

    return {"name": spec.name, "kind": spec.kind, "category": spec.category, "doc": spec.doc,
            "description": description(spec),
            "parameters": [{"name": n, "type": t, "default": d} for n, t, d in schema_rows(spec.params)],
            "reads": list(spec.reads), "writes": list(spec.writes)}


def _params_and_keys(spec: NodeSpec, indent: str) -> list[str]:
    from screwdrive.spec.schema import schema_rows

    out = [f"{indent}{n:<20} {t:<28} {'default ' + d if d != '(required)' else 'required'}"
           for n, t, d in schema_rows(spec.params)]
    if spec.reads:
        out.append(f"{indent}reads  {', '.join(spec.reads)}")
    if spec.writes:
        out.append(f"{indent}writes {', '.join(spec.writes)}")
    return out


def show_one(spec: NodeSpec) -> None:
    print(f"{spec.name} ({spec.kind}, {spec.category})")
    print()
    print(textwrap.indent(description(spec), "  "))
    rows = _params_and_keys(spec, "  ")
    if rows:
        print()
        print("parameters and blackboard keys:" if spec.reads or spec.writes else "parameters:")
        print("\n".join(rows))


def run(args: argparse.Namespace) -> int:
    from screwdrive.executive.cli.args import UsageError
    from screwdrive.executive.tree.catalogue import default_registry
    from screwdrive.spec.schema import did_you_mean

    registry = default_registry()
    if args.name:
        spec = registry.get(args.name)
        if spec is None:
            raise UsageError(f"no node type {args.name!r}" + did_you_mean(args.name, registry.names())
                             + " (`screwdrive nodes` lists them)")
        if args.json:
            print(json.dumps(_json(spec), indent=2))
        else:
            show_one(spec)
        return Exit.OK
    specs = registry.specs()
    if args.json:
        print(json.dumps([_json(s) for s in specs], indent=2))
        return Exit.OK
    for kind in ("composite", "decorator", "leaf"):
        group = [s for s in specs if s.kind == kind]
        if not group:
            continue
        print(f"{kind}s:")
        for s in group:
            print(_wrapped(summary(description(s)), f"  {s.name:<{INDENT - 3}} "))
            for line in _params_and_keys(s, "      "):
                print(line)
        print()
    print("`screwdrive nodes NAME` prints one type's whole description.")
    return Exit.OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("nodes", help="list node types with their parameters",
                       description="Every node type a tree file may use, with its parameters (type, default), "
                                   "blackboard keys and what it does; with NAME, that type's whole description.")
    p.add_argument("name", nargs="?", metavar="NAME", help="one node type (for example for_each_hole)")
    p.add_argument("--json", action="store_true", help="machine-readable list")
    p.set_defaults(func=run)
