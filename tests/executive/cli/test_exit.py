"""The command's exit statuses, mapped once in ``main`` for every command."""

from __future__ import annotations

import pytest

from screwdrive.executive.cli import main as cli
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.cli.vision import label
from screwdrive.spec.errors import UserError


def test_exit_statuses_are_distinct_and_documented() -> None:
    assert [int(e) for e in Exit] == [0, 1, 2, 70]
    assert Exit.for_signal(2) == 130 and Exit.for_signal(15) == 143
    assert "70 internal error" in cli.build_parser().epilog


def test_ctrl_c_in_label_exits_130_not_bad_input(monkeypatch, tmp_path, capsys) -> None:
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(label, "_run", interrupted)
    assert cli.main(["label", str(tmp_path), "--out", str(tmp_path / "d")]) == 130
    assert "interrupted" in capsys.readouterr().err


def test_a_user_error_anywhere_is_one_line_and_status_2(monkeypatch, capsys) -> None:
    def bad(args):
        raise UserError("cells/x.yaml:3:7: port: expected 1-65535, got 99999")

    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), "validate", bad))
    assert cli.main(["validate", "x.yaml"]) == Exit.INVALID
    err = capsys.readouterr().err
    assert err == "cells/x.yaml:3:7: port: expected 1-65535, got 99999\n"


def test_an_internal_error_is_70_never_1(monkeypatch, capsys) -> None:
    def broken(args):
        raise ZeroDivisionError("division by zero")

    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), "nodes", broken))
    monkeypatch.delenv("SCREWDRIVE_DEBUG", raising=False)
    assert cli.main(["nodes"]) == Exit.INTERNAL
    err = capsys.readouterr().err
    assert "internal error: ZeroDivisionError" in err and "Traceback" not in err


def _with_func(parser, command: str, func):
    for action in parser._subparsers._group_actions:
        action.choices[command].set_defaults(func=func)
    return parser


# every command the parser has (a module may add more than one: cli/trees/groot.py adds export and import)
@pytest.mark.parametrize("command", list(cli.build_parser()._subparsers._group_actions[0].choices))
def test_every_command_has_help(command: str, capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        cli.main([command, "--help"])
    assert stop.value.code == 0
    assert "usage: screwdrive" in capsys.readouterr().out


def test_an_internal_error_mid_run_marks_the_cycle_failed_and_halts_the_devices(monkeypatch, tmp_path, capsys):
    from screwdrive.behaviours.screwing import Screw
    from screwdrive.devices.cell import Cell
    from screwdrive.devices.clock import WallClock
    from screwdrive.executive.journal import Journal

    def broken(self):
        raise ZeroDivisionError("a bug in a leaf")

    halted: list[list[str]] = []
    monkeypatch.setattr(Screw, "update", broken)
    original = Cell.halt
    monkeypatch.setattr(Cell, "halt", lambda self: halted.append(original(self)) or halted[-1])
    monkeypatch.delenv("SCREWDRIVE_DEBUG", raising=False)
    journal = tmp_path / "j.sqlite"
    code = cli.main(["run", "assembly_object_1", "--quiet", "--no-trace", "--journal", str(journal),
                     "--out", str(tmp_path / "out")])
    assert code == Exit.INTERNAL
    assert "internal error: ZeroDivisionError: a bug in a leaf" in capsys.readouterr().err
    cycle = Journal(str(journal), WallClock()).cycles()[-1]
    assert cycle.status == "failed" and "a bug in a leaf" in cycle.message
    assert halted == [[]], "every device is told to stop, and each stop succeeded"


@pytest.mark.parametrize("value", ["-1", str(2**70), "1.5"])
def test_a_seed_the_journal_cannot_hold_is_bad_input_not_an_internal_error(value: str, capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        cli.main(["run", "demo", "--seed", value])
    assert stop.value.code == Exit.INVALID
    assert "--seed" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["run", "demo", "--rate", "1e9"], ["run", "demo", "--rate", "inf"],
                                  ["perceive", "holes", "x.png", "--part", "assembly_object_1",
                                   "--expect-rotation", "inf"]])
def test_flags_that_would_stall_a_run_or_mean_nothing_are_refused(argv: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == Exit.INVALID
    assert "error: argument" in capsys.readouterr().err


def test_numbers_in_flags_are_ascii_digits(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        cli.main(["run", "demo", "--setup-timeout", "١٢"])  # Python's float() would read 12
    assert stop.value.code == Exit.INVALID
    assert "ASCII digits" in capsys.readouterr().err
