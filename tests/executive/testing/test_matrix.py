"""`screwdrive test`: a small scenario matrix, the deliberately broken tree, bad input, JUnit."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from screwdrive.executive.cli.main import main as cli_main
from screwdrive.executive.testing import matrix
from screwdrive.trees import trees_root

HERE = Path(__file__).parent
SCENARIOS = trees_root() / "scenarios"


def test_a_small_matrix_passes_on_two_jobs(tmp_path, capsys):
    junit = tmp_path / "junit.xml"
    code = cli_main(["test", "assembly_object_1", "--scenarios", str(SCENARIOS / "nok_hole_fails.yaml"),
                            "--scenarios", str(SCENARIOS / "base_stop_docking.yaml"), "--seeds", "1-2",
                            "--jobs", "2", "--junit", str(junit)])
    out, err = capsys.readouterr()
    assert code == 0, out + err
    assert "nok_hole_fails" in out and "base_stop_docking" in out and "passed: 4 of 4 runs passed" in out
    assert "[4/4]" in err  # progress on stderr
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite.get("tests") == "4" and suite.get("failures") == "0"
    assert {c.get("name") for c in suite.iter("testcase")} == {
        "nok_hole_fails[seed=1]", "nok_hole_fails[seed=2]", "base_stop_docking[seed=1]", "base_stop_docking[seed=2]"}


def test_a_tree_without_the_screw_retry_fails_with_a_readable_reason(tmp_path, capsys):
    junit = tmp_path / "j.xml"
    code = cli_main(["test", str(HERE / "data" / "no_screw_retry.yaml"), "--scenarios",
                            str(SCENARIOS / "nok_retry.yaml"), "--seeds", "0", "--junit", str(junit), "-q"])
    out, _ = capsys.readouterr()
    assert code == 1
    reason = "hole 3: expected ok after 2 attempt(s), got nok after 1 attempt(s), TORQUE_LOW"
    assert f"seed 0: {reason}" in out and "FAILED: 0 of 1 runs passed" in out
    failure = ET.parse(junit).getroot().find("testsuite/testcase/failure")
    assert failure.get("message") == reason and "no_screw_retry seed 0: failure" in failure.text


def test_bad_input_is_reported_before_any_run(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nfaults:\n  - {kind: nok, hole: '3', attempts: 0}\nexpect: {status: fine}\n")
    assert cli_main(["test", "assembly_object_1", "--scenarios", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:3:5: scenario.faults[0]: nok attempts must be >= 1" in err
    assert f"{bad}:4:18: scenario.expect.status: expected one of success, failure, time_limit" in err
    assert cli_main(["test", "assembly_object_1", "--seeds", "3-1"]) == 2
    assert "bad seed range" in capsys.readouterr().err
    assert cli_main(["test", "assembly_object_1", "--scenarios", str(tmp_path / "nowhere")]) == 2
    assert "no such scenario file or folder" in capsys.readouterr().err


def test_every_shipped_scenario_loads_with_its_expectation():
    files = matrix.scenario_files([str(SCENARIOS)])
    assert len(files) >= 14
    from screwdrive.devices.sim.scenario import load_scenario

    expects = {f.stem: load_scenario(f).expect for f in files}
    assert expects["nok_hole_fails"].status == "failure" and expects["nok_hole_fails"].nok == {"3": 3}
    assert expects["nok_retry"].attempts == {"3": 2}
    assert all(e.safety_stops == 1 for name, e in expects.items() if "stop" in name)
