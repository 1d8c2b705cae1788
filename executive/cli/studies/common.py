"""What the study commands share: resolving the tree argument and reporting bad input."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.studies.executors import LOCAL, ExecutorError, check_available, executor_arg
from screwdrive.spec.errors import UserError

#: Errors a study reports as bad input (exit 2): files, values, paths. Anything else is internal.
INPUT_ERRORS = (UserError, OSError, ValueError)


def fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return Exit.INVALID


def resolve_tree(args: argparse.Namespace) -> str | None:
    """Resolve ``args.tree`` like `screwdrive run` does (a path or a shipped tree's name); the
    problem, if any, as a message."""
    from screwdrive.executive.run.session import resolve_tree_path

    args.tree = str(resolve_tree_path(args.tree))
    if not Path(args.tree).is_file():
        return f"no tree file {args.tree!r}"
    return None


def add_executor_argument(p: argparse.ArgumentParser) -> None:
    """``--executor local|ray[:ADDRESS]``: where the study's independent runs execute."""
    p.add_argument("--executor", type=executor_arg, default=LOCAL, metavar="local|ray[:ADDRESS]",
                   help="local: this machine, --jobs processes (default); ray: a local Ray instance with --jobs "
                        "CPUs; ray:HOST:6379: an existing Ray cluster (needs the [cluster] extra)")


def executor_problem(args: argparse.Namespace) -> str | None:
    """Why ``args.executor`` cannot be used here (Ray not installed), as a message."""
    try:
        check_available(args.executor)
    except ExecutorError as exc:
        return str(exc)
    return None
