"""Argument helpers every command shares: ``--set`` overrides and the usage error."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from screwdrive.spec.errors import UserError


class UsageError(UserError):
    """A command-line argument that cannot be used."""


def add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a top-level tree parameter (repeatable); VALUE is read as YAML")


def overrides(pairs: Sequence[str] | None) -> dict[str, Any]:
    """``--set NAME=VALUE`` pairs as a dict; a malformed pair is a :class:`UsageError`."""
    from screwdrive.executive.tree.loader import parse_override

    out: dict[str, Any] = {}
    for text in pairs or ():
        try:
            name, value = parse_override(text)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        out[name] = value
    return out
