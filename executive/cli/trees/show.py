"""``screwdrive show FILE``: print the compiled tree (unicode, or Graphviz dot)."""

from __future__ import annotations

import argparse

import py_trees

from screwdrive.executive.cli.args import add_set, overrides
from screwdrive.executive.cli.exit import Exit


def run(args: argparse.Namespace) -> int:
    from screwdrive.executive.run.session import compile_only

    variant, tree = compile_only(args.file, overrides=overrides(args.set))
    if args.dot:
        print(py_trees.display.dot_tree(tree.root).to_string())
    else:
        print(f"variant {variant.variant} ({variant.path})")
        print(py_trees.display.unicode_tree(tree.root))
    return Exit.OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("show", help="print the compiled tree",
                       description="Compile a tree file and print it as py_trees renders it.")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--dot", action="store_true", help="print Graphviz dot instead of the unicode tree")
    p.add_argument("--cell", metavar="CELL", help="cell file (default: the tree's `cell:` or the twin)")
    add_set(p)
    p.set_defaults(func=run)
