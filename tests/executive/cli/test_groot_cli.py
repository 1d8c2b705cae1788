"""``screwdrive export groot``, ``import groot`` and ``schema`` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

from screwdrive.executive.cli.main import main
from screwdrive.executive.run.session import compile_only
from screwdrive.executive.tree.compare import differences
from screwdrive.trees import trees_root


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "screwdrive.executive.cli", *args], capture_output=True, text=True,
                          timeout=120)


def test_export_then_import_by_shipped_name(tmp_path, capsys):
    xml, back = tmp_path / "ao2.xml", tmp_path / "ao2.yaml"
    assert main(["export", "groot", "assembly_object_2", "-o", str(xml)]) == 0
    assert xml.read_text().count("<BehaviorTree ") == 4
    assert main(["import", "groot", str(xml), "-o", str(back)]) == 0
    err = capsys.readouterr().err
    assert "variant assembly_object_2" in err and "includes safety_hold, perceive_holes, screw_hole" in err
    assert main(["validate", str(back)]) == 0
    original = compile_only(trees_root() / "assembly_object_2.yaml")[1].root
    assert differences(original, compile_only(back)[1].root) == []


def test_export_to_stdout_and_import_to_stdout(tmp_path, capsys):
    assert main(["export", "groot", "demo"]) == 0
    xml = capsys.readouterr().out
    assert xml.startswith('<?xml version="1.0" encoding="UTF-8"?>') and 'main_tree_to_execute="demo"' in xml
    (tmp_path / "demo.xml").write_text(xml)
    assert main(["import", "groot", str(tmp_path / "demo.xml")]) == 0
    assert "variant: demo" in capsys.readouterr().out


def test_bad_xml_exits_2_with_its_line(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text('<root BTCPP_format="4" main_tree_to_execute="v">\n<BehaviorTree ID="v">\n'
                   '<navigate goal="ws1" speed="2"/>\n</BehaviorTree>\n</root>\n')
    proc = run_cli("import", "groot", str(bad), "-o", str(tmp_path / "out.yaml"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"{bad}:3:1: <navigate> has no port 'speed'; expected goal" in proc.stderr
    assert not (tmp_path / "out.yaml").exists()


def test_an_import_that_would_not_validate_is_not_written(tmp_path):
    bad = tmp_path / "v.xml"
    bad.write_text('<root BTCPP_format="4" main_tree_to_execute="v">\n<BehaviorTree ID="v" _part="parts/none.yaml">\n'
                   '<success/>\n</BehaviorTree>\n</root>\n')
    proc = run_cli("import", "groot", str(bad), "-o", str(tmp_path / "v.yaml"))
    assert proc.returncode == 2 and "part file not found: parts/none.yaml" in proc.stderr
    assert f"{tmp_path / 'v.yaml'}:" in proc.stderr and not (tmp_path / "v.yaml").exists()


def test_export_of_a_bad_tree_exits_2(tmp_path):
    f = tmp_path / "v.yaml"
    f.write_text("variant: v\ntree: {sucess: {}}\n")
    proc = run_cli("export", "groot", str(f))
    assert proc.returncode == 2 and f"{f}:2:8: unknown node type 'sucess'" in proc.stderr


def test_schema_to_a_file(tmp_path, capsys):
    out = tmp_path / "tree.schema.json"
    assert main(["schema", "-o", str(out)]) == 0
    schema = json.loads(out.read_text())
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema" and "screw" in schema["$defs"]
    assert "yaml-language-server: $schema=" in capsys.readouterr().err
