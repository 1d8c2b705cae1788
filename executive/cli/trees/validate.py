"""``screwdrive validate FILE...``: check tree files and their includes without running them."""

from __future__ import annotations

import argparse
import sys

from screwdrive.executive.cli.args import add_set, overrides
from screwdrive.executive.cli.exit import Exit


def run(args: argparse.Namespace) -> int:
    from screwdrive.executive.run.session import resolve_tree_path
    from screwdrive.executive.tree.catalogue import default_registry
    from screwdrive.executive.tree.loader import load_variant
    from screwdrive.spec.schema import SpecError

    status = Exit.OK
    registry = default_registry()
    for f in args.files:
        try:
            v = load_variant(resolve_tree_path(f), overrides(args.set), registry)
        except SpecError as exc:
            print(exc, file=sys.stderr)
            print(f"{f}: {len(exc.problems)} error{'s' if len(exc.problems) != 1 else ''}", file=sys.stderr)
            status = Exit.INVALID
            continue
        print(f"{f}: ok — variant {v.variant}, {v.node_count} nodes, {len(v.files)} file(s)")
    return status


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="check tree files without running them",
                       description="Check tree files (and their includes): syntax, node types, parameters, "
                                   "children. Every error as path:line:col; exit 2 if any.")
    p.add_argument("files", nargs="+", metavar="FILE")
    add_set(p)
    p.set_defaults(func=run)
