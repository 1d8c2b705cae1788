"""The ``screwdrive`` command's exit statuses, defined once for every command."""

from __future__ import annotations

import signal
from enum import IntEnum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from screwdrive.executive.run.runner import RunResult


class Exit(IntEnum):
    """What a script can tell from the status alone.

    ``FAILED`` is the work's own verdict (a tree that failed, a hole NOK, a check that found a
    problem); ``INVALID`` is input the user must correct (a file, a flag, an image); ``INTERNAL`` is a
    failure inside screwdrive itself, never to be confused with a failed tree. A signal N gives
    ``128 + N`` (see :func:`for_signal`), as shells do.
    """

    OK = 0
    FAILED = 1
    INVALID = 2
    INTERNAL = 70  # sysexits.h EX_SOFTWARE

    @staticmethod
    def for_signal(signum: int) -> int:
        """The status of a run halted by signal ``signum`` (130 for Ctrl-C, 143 for SIGTERM)."""
        return 128 + signum

    @classmethod
    def for_run(cls, result: RunResult) -> int:
        """A run's status: its tree's verdict, a time limit as a failure, a signal as 128+N."""
        if result.outcome == "interrupted":
            sig = signal.Signals[result.signal_name] if result.signal_name else signal.SIGINT
            return cls.for_signal(sig.value)
        return cls.OK if result.outcome == "success" else cls.FAILED


EPILOG = ("exit status: 0 success, 1 the tree or the work failed, 2 invalid input, 70 internal error, "
          "128+N halted by signal N (130 Ctrl-C)")
