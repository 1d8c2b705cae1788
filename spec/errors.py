"""The one base of every error a user can cause or fix: a bad file, flag, image, model or address.

``screwdrive`` maps a :class:`UserError` to its one-line message and exit code 2 in one place
(``executive.cli.main``); anything else that escapes is an internal error. Each module keeps its own
subclass (``SpecError``, ``JournalError``, ...) so callers can still catch the narrow kind.
"""

from __future__ import annotations


class UserError(Exception):
    """Input the user can correct; the message says what and where (file:line:col where known)."""
