"""``screwdrive nodes``: every node type a tree file may use, from the declarations in the code."""

from __future__ import annotations

import argparse
import json

from screwdrive.executive.cli.exit import Exit


def run(args: argparse.Namespace) -> int:
    from screwdrive.executive.tree.catalogue import default_registry
    from screwdrive.spec.schema import schema_rows

    specs = default_registry().specs()
    if args.json:
        print(json.dumps([{
            "name": s.name, "kind": s.kind, "category": s.category, "doc": s.doc,
            "parameters": [{"name": n, "type": t, "default": d} for n, t, d in schema_rows(s.params)],
            "reads": list(s.reads), "writes": list(s.writes)} for s in specs], indent=2))
        return Exit.OK
    for kind in ("composite", "decorator", "leaf"):
        group = [s for s in specs if s.kind == kind]
        if not group:
            continue
        print(f"{kind}s:")
        for s in group:
            print(f"  {s.name:<22} {s.doc}")
            for n, t, d in schema_rows(s.params):
                print(f"      {n:<20} {t:<28} {'default ' + d if d != '(required)' else 'required'}")
            if s.reads:
                print(f"      reads  {', '.join(s.reads)}")
            if s.writes:
                print(f"      writes {', '.join(s.writes)}")
        print()
    return Exit.OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("nodes", help="list node types with their parameters",
                       description="Every node type a tree file may use, with its parameters (type, default), "
                                   "blackboard keys and a one-line description.")
    p.add_argument("--json", action="store_true", help="machine-readable list")
    p.set_defaults(func=run)
