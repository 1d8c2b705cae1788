"""The command line as a user meets it: exit codes, messages, no tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from screwdrive.executive.cli.main import main
from screwdrive.executive.tree.catalogue import default_registry


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "screwdrive.executive.cli", *args], capture_output=True, text=True,
                          timeout=120)


def test_run_demo_json(capsys):
    assert main(["run", "demo", "--json", "--quiet", "--set", "holes=2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "success" and out["variant"] == "demo" and out["clock"] == "virtual"
    assert out["time_s"] > 5.0 and out["ticks"] > 100


def test_failing_tree_exits_1(tmp_path, capsys):
    f = tmp_path / "v.yaml"
    f.write_text("variant: v\ntree: {failure: {}}\n")
    assert main(["run", str(f), "--quiet"]) == 1
    assert "failure" in capsys.readouterr().out


def test_validate_reports_all_errors_and_exits_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(textwrap.dedent("""\
        variant: v
        tree:
          sequence:
            memory: true
            children:
              - sucess: {}
              - retry: {child: {success: {}}}
        """))
    proc = run_cli("validate", "demo", str(bad))
    assert proc.returncode == 2
    assert "demo: ok" in proc.stdout
    assert f"{bad}:6:9: unknown node type 'sucess'" in proc.stderr
    assert f"{bad}:7:" in proc.stderr and "Traceback" not in proc.stderr
    assert "2 errors" in proc.stderr


def test_run_missing_file_and_bad_set_exit_2(tmp_path):
    proc = run_cli("run", str(tmp_path / "none.yaml"))
    assert proc.returncode == 2 and "file not found" in proc.stderr and "Traceback" not in proc.stderr
    proc = run_cli("run", "demo", "--set", "nonsense")
    assert proc.returncode == 2 and "expected name=value" in proc.stderr


def test_show_unicode_and_dot(capsys):
    assert main(["show", "demo"]) == 0
    out = capsys.readouterr().out
    assert "Arrive and perceive" in out and "Screw one hole" in out
    assert main(["show", "demo", "--dot"]) == 0
    assert capsys.readouterr().out.lstrip().startswith(("digraph", "strict digraph"))


def test_nodes_lists_every_registered_type_with_parameters(capsys):
    assert main(["nodes", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert {n["name"] for n in listed} == set(default_registry().names())
    retry = next(n for n in listed if n["name"] == "retry")
    assert retry["parameters"] == [{"name": "attempts", "type": "int", "default": "(required)"}]
    assert main(["nodes"]) == 0
    text = capsys.readouterr().out
    assert "timeout" in text and "seconds" in text


def test_help_for_each_command():
    for cmd in ("validate", "show", "nodes", "run"):
        proc = run_cli(cmd, "--help")
        assert proc.returncode == 0 and "usage: screwdrive" in proc.stdout
