"""``screwdrive``: the command. Assembles the subcommands and maps errors to exit statuses, once.

Every command lives in its own module under ``cli/`` (``trees/``: files and runs; ``cell/``: the
devices and their records; ``studies/``: campaigns and benchmarks; ``vision/``: perception tools)
and returns an :class:`~screwdrive.executive.cli.exit.Exit`. A :class:`~screwdrive.spec.errors.UserError`
that escapes a command is printed as its one-line message with status 2; anything else is an
internal error (70), printed in one line too (``SCREWDRIVE_DEBUG=1`` re-raises it for a traceback).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from screwdrive.executive.cli.cell import doctor, emulate, journal, station
from screwdrive.executive.cli.exit import EPILOG, Exit
from screwdrive.executive.cli.studies import bench, calibrate, campaign, capability
from screwdrive.executive.cli.trees import groot, nodes, panel, run, schema, show, test, trace, validate
from screwdrive.executive.cli.trees import new as new_tree
from screwdrive.executive.cli.vision import label, perceive
from screwdrive.spec.errors import UserError

#: The subcommands, in the order ``screwdrive --help`` lists them.
COMMANDS = (validate, show, nodes, new_tree, groot, schema, run, panel, test, trace, journal, doctor, emulate, station,
            perceive, label, campaign, capability, calibrate, bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="screwdrive",
        description="Behaviour-tree executive for vision-guided mobile screwdriving. Trees are YAML files, "
                    "one per product variant; the default cell is the digital twin (trees/cells/sim.yaml).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return Exit.INVALID
    try:
        return int(args.func(args))
    except UserError as exc:
        text = str(exc)
        # Located errors (path:line:col ...) stand on their own; others get the program's name.
        print(text if ":" in text.split(" ", 1)[0] else f"screwdrive: {text}", file=sys.stderr)
        return Exit.INVALID
    except KeyboardInterrupt:
        print("screwdrive: interrupted", file=sys.stderr)
        return Exit.for_signal(2)
    except BrokenPipeError:  # `screwdrive ... | head`: the reader left, nothing is wrong
        sys.stderr.close()
        return Exit.OK
    except Exception as exc:  # last resort: a user sees one line, a developer can ask for more
        if os.environ.get("SCREWDRIVE_DEBUG"):
            raise
        print(f"screwdrive: internal error: {type(exc).__name__}: {exc} (set SCREWDRIVE_DEBUG=1 for details)",
              file=sys.stderr)
        return Exit.INTERNAL


if __name__ == "__main__":
    sys.exit(main())
