"""``screwdrive journal PATH``: list a journal's cycles, or export them for quality control.

A reader only: the journal is opened read-only (no lock, nothing written), so it can be listed
while a run writes it, and from a read-only file or folder. A damaged journal is listed or
exported as far as SQLite can still read it, and what could not be read is said on stderr (exit 2).
"""

from __future__ import annotations

import argparse
import sqlite3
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
        jr = Journal(args.path, WallClock(), readonly=True)
        try:
            return _read(jr, args)
        finally:
            jr.close()
    except JournalError as exc:
        print(f"screwdrive: {exc}", file=sys.stderr)
        return Exit.INVALID


def _read(jr: Journal, args: argparse.Namespace) -> int:
    """List or export ``jr``; INVALID when something could not be read (a script must not take a
    partial export for the whole journal)."""
    try:
        damage = jr.damage()
    except sqlite3.DatabaseError as exc:  # too damaged to be checked: read what can be read
        damage = [str(exc)]
    source, lost = jr.recovered() if damage else (jr, list(jr.read_notes))
    if args.export:
        text = source.export(args.export)
        if args.output:
            Path(args.output).write_text(text)
            print(f"wrote {args.output}")
        else:
            sys.stdout.write(text)
    else:
        _list(source)
    if damage or lost:
        print(_what_was_not_read(args.path, damage, lost, "exported" if args.export else "listed"), file=sys.stderr)
        return Exit.INVALID
    return Exit.OK


def _list(jr: Journal) -> None:
    cycles = jr.cycles()
    if not cycles:
        print("no cycles recorded")
    for c in cycles:
        holes = jr.hole_statuses(c.id)
        ok = sum(1 for s in holes.values() if s == "ok")
        attempts = len(jr.attempts(c.id))
        # UTC when recorded (schema 2); an older journal has only the local time of day it was started
        print(f"#{c.id:<4} {c.started_utc or c.started_wall}  {c.variant:<20} seed {c.seed!s:<5} {c.status:<11} "
              f"holes ok {ok}/{len(holes) if holes else 0}, {attempts} attempts  {c.message}")
        details = [f"cell {c.identity}"] if c.identity.known else []
        if c.finished_utc:
            details.append(f"finished {c.finished_utc}")
        if details:
            print("      " + ", ".join(details))


def _what_was_not_read(path: str, damage: list[str], lost: list[str], done: str) -> str:
    """One line: the damage SQLite found and what is missing from what was listed or exported."""
    head = (f"screwdrive: {path}: the journal is damaged (SQLite quick_check: {damage[0]}"
            f"{f' and {len(damage) - 1} more' if len(damage) > 1 else ''}); {done} what could be read"
            if damage else f"screwdrive: {path}: {done} what could be read")
    return f"{head}; not read: {'; '.join(lost)}" if lost else f"{head}; every row was read"


def add_parser(sub) -> None:
    p = sub.add_parser("journal", help="list a journal's cycles or export them (CSV/JSON)",
                       description="List the cycles of a run journal (SQLite), or export every cycle and "
                                   "hole attempt as CSV (one row per attempt) or JSON (nested). The journal "
                                   "is only read (it may be read-only, or in use by a run); a damaged one is "
                                   "read as far as it goes, and what could not be read is reported (exit 2).")
    p.add_argument("path", metavar="PATH")
    p.add_argument("--export", choices=("csv", "json"), help="export instead of listing")
    p.add_argument("-o", "--output", metavar="FILE", help="write the export here instead of stdout")
    p.set_defaults(func=cmd_journal)
