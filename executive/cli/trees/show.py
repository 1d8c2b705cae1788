"""``screwdrive show FILE``: the compiled tree with each node's type and parameters, and with
``--journal`` each node's last status in a run of it (or py_trees' Graphviz dot with ``--dot``)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

import py_trees

from screwdrive.executive.cli.args import UsageError, add_set, overrides
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.tree.loader import NodeDesc

#: How a status reads in the listing (INVALID: never ticked in that run, or preempted and reset).
MARKS = {"SUCCESS": "✔ SUCCESS", "FAILURE": "✘ FAILURE", "RUNNING": "… RUNNING", "INVALID": "- not ticked"}


def value_text(value: Any) -> str:
    """A parameter value as a tree file would write it (None fields of a dataclass left out)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        items = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
        return "{" + ", ".join(f"{k}: {value_text(v)}" for k, v in items.items() if v is not None) + "}"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {value_text(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    return f"{value:g}" if isinstance(value, float) else str(value)


def params_text(desc: NodeDesc) -> str:
    if not dataclasses.is_dataclass(desc.params):
        return ""
    return " ".join(f"{f.name}={value_text(getattr(desc.params, f.name))}" for f in dataclasses.fields(desc.params))


def render(root: NodeDesc, statuses: dict[str, tuple[str, str]] | None = None) -> list[str]:
    """One line per node, indented as the tree: type, "name", parameters; with ``statuses`` (node
    path -> (status, message)) the node's last status and message."""
    lines: list[str] = []

    def walk(desc: NodeDesc, path: str, lead: str, branch: str) -> None:
        line = f"{lead}{branch}{desc.spec.name} \"{desc.name}\""
        params = params_text(desc)
        if params:
            line += f"  {params}"
        if statuses is not None:
            status, message = statuses.get(path, ("", ""))
            line += f"   [{MARKS.get(status, 'not recorded')}{': ' + message if message else ''}]"
        lines.append(line)
        child_lead = lead + ("    " if branch == "└── " else "│   " if branch else "")
        for i, child in enumerate(desc.children):
            walk(child, f"{path}/{child.name}", child_lead, "└── " if i == len(desc.children) - 1 else "├── ")

    walk(root, root.name, "", "")
    return lines


def journal_statuses(path: str, cycle: int | None, variant: str) -> dict[str, tuple[str, str]]:
    """node path -> (status, message) of a journal's cycle (the last one by default)."""
    from screwdrive.devices.clock import WallClock
    from screwdrive.executive.journal import Journal

    if not Path(path).is_file():
        raise UsageError(f"{path}: no such journal")
    jr = Journal(path, WallClock(), readonly=True)
    try:
        cycles = {c.id: c for c in jr.cycles()}
        if not cycles:
            raise UsageError(f"{path}: the journal has no cycle")
        cid = cycle if cycle is not None else max(cycles)
        if cid not in cycles:
            raise UsageError(f"{path}: no cycle {cid} (it has {', '.join(map(str, sorted(cycles)))})")
        if cycles[cid].variant != variant:
            print(f"screwdrive: note: cycle {cid} of {path} ran variant {cycles[cid].variant!r}, not {variant!r}",
                  file=sys.stderr)
        found = jr.node_statuses(cid)
        if not found:
            print(f"screwdrive: note: cycle {cid} of {path} has no node statuses (the run did not end, or an "
                  "older screwdrive wrote it)", file=sys.stderr)
        return found
    finally:
        jr.close()


def run(args: argparse.Namespace) -> int:
    from screwdrive.executive.run.session import compile_only

    variant, tree = compile_only(args.file, overrides=overrides(args.set))
    if args.dot:
        print(py_trees.display.dot_tree(tree.root).to_string())
        return Exit.OK
    statuses = journal_statuses(args.journal, args.cycle, variant.variant) if args.journal else None
    print(f"variant {variant.variant} ({variant.path})")
    print("\n".join(render(variant.root, statuses)))
    return Exit.OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("show", help="print the compiled tree, with a run's statuses from its journal",
                       description="Compile a tree file and print it: each node's type, name and parameters; "
                                   "with --journal, each node's last status in that journal's run.")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--dot", action="store_true", help="print Graphviz dot instead of the listing")
    p.add_argument("--journal", metavar="JOURNAL", help="a run's journal: show each node's last status in it")
    p.add_argument("--cycle", type=int, metavar="N", help="with --journal: the cycle to show (default: the last)")
    p.add_argument("--cell", metavar="CELL", help="cell file (default: the tree's `cell:` or the twin)")
    add_set(p)
    p.set_defaults(func=run)
