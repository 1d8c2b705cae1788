"""``screwdrive schema``: a JSON Schema of tree files, from the node declarations, for editors."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from screwdrive.executive.cli.exit import Exit


def run(args: argparse.Namespace) -> int:
    from screwdrive.executive.tree.json_schema import tree_file_schema
    from screwdrive.spec.errors import UserError

    text = json.dumps(tree_file_schema(), indent=2) + "\n"
    if args.output is None:
        sys.stdout.write(text)
        return Exit.OK
    try:
        Path(args.output).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{args.output}: cannot write: {exc.strerror or exc}") from None
    print(f"wrote {args.output} (add `# yaml-language-server: $schema={args.output}` to a tree file)",
          file=sys.stderr)
    return Exit.OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("schema", help="a JSON Schema of tree files, for editors",
                       description="Write a JSON Schema (draft 2020-12) of tree files generated from the node "
                                   "declarations: every node type with its parameters (types, ranges, defaults, "
                                   "descriptions), composites, decorators and includes. With VS Code's YAML "
                                   "extension, `# yaml-language-server: $schema=FILE.json` at the top of a tree "
                                   "file completes and checks it as you type.")
    p.add_argument("-o", "--output", metavar="FILE.json", help="write here instead of stdout")
    p.set_defaults(func=run)
