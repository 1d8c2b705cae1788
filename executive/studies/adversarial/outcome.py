"""One adversarial case: its command steps, what each may exit with, and the classifier.

The classifier is a pure function of what a finished (or killed) process left behind, so it is
unit-tested without running anything.
"""

from __future__ import annotations

import json
import shlex
import sys
from dataclasses import dataclass, field
from typing import Literal

Kind = Literal["clean", "traceback", "internal", "hang", "wrong"]
#: worst first: a case's outcome is its worst step's
SEVERITY: tuple[Kind, ...] = ("hang", "traceback", "internal", "wrong", "clean")
KINDS: tuple[Kind, ...] = ("clean", "traceback", "internal", "hang", "wrong")

#: input that must be refused: exit 2 with a message
REFUSE = frozenset({2})
#: input the command may accept (and do its work, or fail it) or refuse: only crashes count
MAY = frozenset({0, 1, 2})
#: valid input for a run: its tree's verdict, never a refusal
VALID_RUN = frozenset({0, 1})
OK = frozenset({0})

CLI = ("-m", "screwdrive.executive.cli")


def cli(*args: str) -> tuple[str, ...]:
    """The argv of ``screwdrive ARGS...`` as a fresh interpreter (what a user's shell runs)."""
    return (sys.executable, *CLI, *args)


@dataclass(frozen=True)
class Step:
    """One command of a case and the exit statuses that are correct for it."""

    argv: tuple[str, ...]
    accept: frozenset[int]
    #: the command prints one JSON object; its ``double_screws`` must be 0 (scenario runs)
    check_double_screws: bool = False

    @property
    def display(self) -> str:
        """The command as a user would type it (``screwdrive ...``)."""
        args = self.argv[len(CLI) + 1:] if self.argv[1:len(CLI) + 1] == CLI else self.argv
        prefix = ["screwdrive"] if args is not self.argv else []
        return shlex.join([*prefix, *args])


@dataclass(frozen=True)
class Case:
    """A generated hostile input: a category, what was done to the input, and its steps."""

    category: str
    name: str
    steps: tuple[Step, ...]


@dataclass(frozen=True)
class Outcome:
    """How one step ended and what that means."""

    kind: Kind
    returncode: int | None  # None: killed at the hang limit
    reason: str
    error_line: str  # the first line of the error (a traceback's exception line)
    double_screws: int | None = None
    wall_s: float = 0.0
    command: str = ""


@dataclass(frozen=True)
class CaseResult:
    """A case with the outcome of every step; the case counts as its worst step."""

    case: Case
    outcomes: tuple[Outcome, ...] = field(default_factory=tuple)

    @property
    def worst(self) -> Outcome:
        return min(self.outcomes, key=lambda o: SEVERITY.index(o.kind))

    @property
    def double_screws(self) -> int:
        return sum(o.double_screws or 0 for o in self.outcomes)


def error_line(stderr: str) -> str:
    """The line a user reads first: past argparse's usage lines; for a traceback, the exception."""
    lines = [ln.rstrip() for ln in stderr.splitlines() if ln.strip()]
    if "Traceback" in stderr:
        return lines[-1] if lines else ""
    for ln in lines:
        if ln.startswith("usage:") or ln.startswith(" "):
            continue
        return ln
    return ""


def _double_screws(stdout: str) -> int | None:
    """``double_screws`` of the last JSON object on stdout, or None when there is none."""
    for ln in reversed(stdout.splitlines()):
        ln = ln.strip()
        if ln.startswith("{"):
            try:
                obj = json.loads(ln)
            except ValueError:
                return None
            value = obj.get("double_screws") if isinstance(obj, dict) else None
            return value if isinstance(value, int) else None
    return None


def classify(returncode: int | None, stdout: str, stderr: str, accept: frozenset[int],
             check_double_screws: bool = False) -> Outcome:
    """Classify a finished step: ``returncode`` None means it was killed at the hang limit.

    Order matters: a hang hides everything else, a printed traceback is one whatever the status,
    then exit 70, then a status the input does not allow (a signal, a refusal without a message,
    exit 0/1 for input that must be refused, a refusal of valid input).
    """
    line = error_line(stderr)
    if returncode is None:
        return Outcome("hang", None, "killed at the hang limit", line)
    if "Traceback" in stderr:
        return Outcome("traceback", returncode, "stderr holds a traceback", line)
    if returncode == 70:
        return Outcome("internal", returncode, "internal error (exit 70)", line)
    if returncode < 0 or returncode >= 128:
        sig = -returncode if returncode < 0 else returncode - 128
        return Outcome("wrong", returncode, f"crashed: signal {sig}", line)
    if returncode not in accept:
        want = "/".join(str(c) for c in sorted(accept))
        what = "must be refused" if accept == REFUSE else "is valid"
        return Outcome("wrong", returncode, f"exit {returncode}, the input {what} (expected {want})", line)
    if returncode == 2 and not line:
        return Outcome("wrong", returncode, "refused without a message", line)
    doubles = None
    if check_double_screws and returncode in (0, 1):
        doubles = _double_screws(stdout)
        if doubles is None:
            return Outcome("wrong", returncode, "no JSON result with double_screws on stdout", line)
        if doubles:
            return Outcome("wrong", returncode, f"{doubles} double screw(s)", line, doubles)
    return Outcome("clean", returncode, "", line, doubles)
