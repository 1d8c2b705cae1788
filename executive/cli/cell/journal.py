"""``screwdrive journal PATH``: list a journal's cycles, or export them for quality control."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from screwdrive.devices.clock import WallClock
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.journal import Journal, JournalError


def cmd_journal(args: argparse.Namespace) -> int:
    if not Path(args.path).is_file():
        print(f"screwdrive: {args.path}: no such journal", file=sys.stderr)
        return Exit.INVALID
    try:
        jr = Journal(args.path, WallClock())
        if not jr.integrity_ok():
            print(f"screwdrive: {args.path}: the journal fails SQLite's integrity check", file=sys.stderr)
            return Exit.INVALID
        if args.export:
            text = jr.export(args.export)
            if args.output:
                Path(args.output).write_text(text)
                print(f"wrote {args.output}")
            else:
                sys.stdout.write(text)
            return Exit.OK
        cycles = jr.cycles()
        if not cycles:
            print("no cycles recorded")
        for c in cycles:
            holes = jr.hole_statuses(c.id)
            ok = sum(1 for s in holes.values() if s == "ok")
            attempts = len(jr.attempts(c.id))
            print(f"#{c.id:<4} {c.started_wall}  {c.variant:<20} seed {c.seed!s:<5} {c.status:<11} "
                  f"holes ok {ok}/{len(holes) if holes else 0}, {attempts} attempts  {c.message}")
        return Exit.OK
    except JournalError as exc:
        print(f"screwdrive: {exc}", file=sys.stderr)
        return Exit.INVALID


def add_parser(sub) -> None:
    p = sub.add_parser("journal", help="list a journal's cycles or export them (CSV/JSON)",
                       description="List the cycles of a run journal (SQLite), or export every cycle and "
                                   "hole attempt as CSV (one row per attempt) or JSON (nested).")
    p.add_argument("path", metavar="PATH")
    p.add_argument("--export", choices=("csv", "json"), help="export instead of listing")
    p.add_argument("-o", "--output", metavar="FILE", help="write the export here instead of stdout")
    p.set_defaults(func=cmd_journal)
