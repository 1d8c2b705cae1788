"""``screwdrive export groot TREE`` and ``screwdrive import groot FILE.xml``: BehaviorTree.CPP v4
XML for Groot2, and back to a tree file."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from screwdrive.executive.cli.exit import Exit


def _write(text: str, out: str | None) -> None:
    if out is None:
        sys.stdout.write(text)
        return
    from screwdrive.spec.errors import UserError

    try:
        Path(out).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{out}: cannot write: {exc.strerror or exc}") from None


def run_export(args: argparse.Namespace) -> int:
    from screwdrive.executive.run.session import resolve_tree_path
    from screwdrive.executive.tree.groot.export import export_groot

    _write(export_groot(resolve_tree_path(args.tree)), args.output)
    if args.output:
        print(f"wrote {args.output}", file=sys.stderr)
    return Exit.OK


def _checked(text: str, where: Path) -> None:
    """Load the imported tree as it will stand at ``where`` (its includes, part and cell relative to
    it), so a file that would not validate is never written."""
    from screwdrive.executive.tree.loader import load_variant
    from screwdrive.spec.schema import Mark, Problem, SpecError

    folder = where.parent if where.parent.is_dir() and os.access(where.parent, os.W_OK) else None
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", dir=folder, encoding="utf-8", delete=False) as f:
        f.write(text)
    try:
        load_variant(f.name)
    except SpecError as exc:
        # located in the text that would have been written: say so, with the reason of each
        raise SpecError([Problem(Mark(str(where), p.mark.line, p.mark.col), p.message)
                         for p in exc.problems]) from None
    finally:
        os.unlink(f.name)


def run_import(args: argparse.Namespace) -> int:
    from screwdrive.executive.tree.groot.importer import import_groot

    result = import_groot(args.file, args.output)
    _checked(result.text, Path(args.output) if args.output else Path(args.file).with_suffix(".yaml"))
    _write(result.text, args.output)
    if args.output:
        parts = [f"wrote {args.output}: variant {result.variant}"]
        if result.includes:
            parts.append("includes " + ", ".join(result.includes))
        if result.inlined:
            parts.append("inlined " + ", ".join(result.inlined) + " (no matching subtree file)")
        print("; ".join(parts), file=sys.stderr)
    return Exit.OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a tree in another tool's format (groot: BehaviorTree.CPP v4 XML)",
                       description="Write a tree file in another tool's format.")
    fmt = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    g = fmt.add_parser("groot", help="BehaviorTree.CPP v4 XML for Groot2, with a TreeNodesModel from the registry",
                       description="Write TREE (and every subtree it includes) as BehaviorTree.CPP v4 XML: one "
                                   "<BehaviorTree> per file, <SubTree> for each include, and a <TreeNodesModel> "
                                   "of every node type with its ports, generated from the node declarations.")
    g.add_argument("tree", metavar="TREE", help="a tree file, or the name of a shipped one")
    g.add_argument("-o", "--output", metavar="FILE.xml", help="write here instead of stdout")
    g.set_defaults(func=run_export)

    p = sub.add_parser("import", help="read a tree from another tool's format (groot: BehaviorTree.CPP v4 XML)",
                       description="Write a tree file from another tool's format.")
    fmt = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    g = fmt.add_parser("groot", help="BehaviorTree.CPP v4 XML (from export groot, or saved by Groot2) to YAML",
                       description="Write the YAML tree file of a BehaviorTree.CPP v4 XML. A <SubTree> that still "
                                   "matches its subtree file (its _file, else subtrees/<ID>.yaml, relative to the "
                                   "output) becomes an include; any other is written inline. Errors as "
                                   "file:line:col, exit 2; the result is validated before it is written.")
    g.add_argument("file", metavar="FILE.xml")
    g.add_argument("-o", "--output", metavar="TREE.yaml", help="write here instead of stdout (includes are "
                   "relative to it; without it, to a file beside FILE.xml)")
    g.set_defaults(func=run_import)
