"""Bad input: broken tree, part, cell and scenario files (a corpus, and hypothesis fuzzing
of the loaders) give exit 2 with ``path:line:col: message`` and never a traceback; broken images
and ONNX models give a clear error. (Serial lines, HTTP replies and workstation messages:
tests/adapters — garbage, timeouts, wrong token, oversized, malformed — counted in the README.)"""

from __future__ import annotations

import re
import string
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from screwdrive.executive.cli.main import main
from screwdrive.executive.tree.loader import load_variant
from screwdrive.spec.schema import SpecError, loads
from tests.support.paths import REPO

CORPUS = Path(__file__).parent / "corpus"
TREE = REPO / "trees" / "assembly_object_1.yaml"
LOC = re.compile(r"^\S+:\d+:\d+: \S")

# file -> (command, fragment expected in the first error line)
CASES = {
    "tree_yaml_syntax.yaml": ("validate", "tree_yaml_syntax.yaml:4:1: YAML syntax error"),
    "tree_tab_indent.yaml": ("validate", "tree_tab_indent.yaml:3:1: YAML syntax error"),
    "tree_unknown_node.yaml": ("validate", "tree_unknown_node.yaml:3:3: unknown node type 'sequense'"),
    "tree_dup_key.yaml": ("validate", "tree_dup_key.yaml:2:1: duplicate key 'variant'"),
    "tree_no_children.yaml": ("validate", "tree_no_children.yaml:3:38: composite sequence has no children"),
    "tree_bad_param_type.yaml": ("validate", "tree_bad_param_type.yaml:4:15: retry.attempts: expected an integer"),
    "tree_undefined_param.yaml": ("validate", "tree_undefined_param.yaml:3:19: undefined parameter $nowhere"),
    "tree_missing_include.yaml": ("validate", "tree_missing_include.yaml:3:12: include file not found"),
    "tree_not_mapping.yaml": ("validate", "tree_not_mapping.yaml:1:1: expected a mapping"),
    "tree_binary.yaml": ("validate", "tree_binary.yaml:3:1: YAML error: unacceptable character"),
    "tree_bad_tag.yaml": ("validate", "tree_bad_tag.yaml:1:10: cannot read this value"),
    "tree_missing_part.yaml": ("validate", "tree_missing_part.yaml:2:7: part file not found"),
    "tree_bad_cell.yaml": ("run", "broken_cell.yaml:2:8: cell.clock: expected one of auto, virtual, wall"),
    "tree_bad_part.yaml": ("run", "broken_part.yaml:3:21: part.holes[0].x_mm: expected a number"),
    "scenario_bad_kind.yaml": ("scenario", "scenario_bad_kind.yaml:3:12: scenario.faults[0].kind: expected one of"),
    "scenario_bad_trigger.yaml": ("scenario", "scenario_bad_trigger.yaml:3:42: scenario.faults[0].at.phase"),
    "scenario_negative_time.yaml": ("scenario", "scenario_negative_time.yaml:3:50: scenario.faults[0].at.time "
                                                "must be >= 0, got -3"),
    "scenario_not_mapping.yaml": ("scenario", "scenario_not_mapping.yaml:1:1: a scenario file must be a mapping"),
    # every number finite and in range, and names that stay names (support/ holds the parts and
    # cells these trees point at)
    "tree_timeout_nan.yaml": ("validate", "tree_timeout_nan.yaml:3:22: timeout.seconds: expected a finite number, "
                                          "got nan"),
    "tree_set_nan.yaml": ("validate", "tree_set_nan.yaml:2:14: --set drive_timeout_s=nan: expected a finite number"),
    "tree_speed_zero.yaml": ("validate", "tree_speed_zero.yaml:3:26: approach_hole.speed must be > 0, got 0"),
    "tree_torque_inverted.yaml": ("validate", "tree_torque_inverted.yaml:3:58: screw: torque_max_nm (2) must be > "
                                              "torque_min_nm (3)"),
    "tree_program_negative.yaml": ("validate", "tree_program_negative.yaml:3:20: screw.program must be >= 0 and "
                                               "<= 200, got -7"),
    "tree_variant_path.yaml": ("validate", "tree_variant_path.yaml:1:10: variant: '../../..' is not a usable name"),
    "tree_part_negative_height.yaml": ("run", "part_negative_height.yaml:4:50: part.body.height_mm must be > 0, "
                                              "got -40"),
    "tree_part_hole_outside.yaml": ("run", "part_hole_outside.yaml:7:5: part.holes[1]: hole '2' at (90, 0) mm is "
                                           "outside the top face outline"),
    "tree_cell_tick_nan.yaml": ("run", "cell_tick_nan.yaml:7:10: cell.tick_hz: expected a finite number, got nan"),
    "tree_cell_bad_port.yaml": ("run", "cell_bad_port.yaml:10:59: cell.devices.base.options.port must be >= 1 and "
                                       "<= 65535, got 99999"),
    "tree_cell_zero_intrinsics.yaml": ("run", "cell_zero_intrinsics.yaml:32:37: cell.calibration.arm_camera.fx must "
                                              "be > 0, got 0"),
    "scenario_clear_nan.yaml": ("scenario", "scenario_clear_nan.yaml:3:62: scenario.faults[0].clear_after_s: "
                                            "expected a finite number, got nan"),
    "scenario_bad_name.yaml": ("scenario", "scenario_bad_name.yaml:1:7: scenario: name '../../escape' is not a "
                                           "usable name"),
    "tree_part_two_holes.yaml": ("validate", "part_two_holes.yaml:6:3: part: 2 holes cannot be registered"),
    "scenario_missing_part.yaml": ("scenario", "scenario_missing_part.yaml:2:7: scenario part file not found"),
}
# extra arguments a case needs (a flag value is the bad input, the file only declares the parameter)
EXTRA_ARGS = {"tree_set_nan.yaml": ["--set", "drive_timeout_s=.nan"]}


def _argv(cmd: str, path: Path, tmp_path: Path) -> list[str]:
    if cmd == "validate":
        return ["validate", str(path)]
    run = ["run", "--max-time", "0.1", "--no-trace", "--quiet", "--out", str(tmp_path / "o")]
    if cmd == "scenario":
        return run[:1] + [str(TREE), "--scenario", str(path)] + run[1:]
    return run[:1] + [str(path)] + run[1:]


@pytest.mark.parametrize("name", sorted(CASES))
def test_corpus_file_gives_exit_2_with_location(name, tmp_path, capsys):
    cmd, fragment = CASES[name]
    rc = main(_argv(cmd, CORPUS / name, tmp_path) + EXTRA_ARGS.get(name, []))
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    first = err.splitlines()[0]
    assert LOC.match(first), first
    assert fragment in err, err


def test_every_corpus_file_is_covered():
    files = {p.name for p in CORPUS.glob("*.yaml")} - {"broken_cell.yaml", "broken_part.yaml"}
    assert files == set(CASES)


# -- hypothesis fuzzing of the loaders ----------------------------------------------------------
YAMLISH = st.text(alphabet=string.printable + "äé\u00a0", max_size=300)
KEYS = st.sampled_from(["variant", "tree", "parameters", "part", "cell", "description", "sequence", "selector",
                        "children", "memory", "retry", "attempts", "child", "include", "with", "wait", "seconds",
                        "success", "$x", "parallel", "policy", "timeout"])
LEAF = st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True), st.text(max_size=8), KEYS)
DOCS = st.recursive(LEAF, lambda c: st.one_of(st.lists(c, max_size=4), st.dictionaries(KEYS, c, max_size=4)),
                    max_leaves=20)


def _dump(doc) -> str:
    import yaml

    return yaml.safe_dump(doc, allow_unicode=True)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(YAMLISH)
def test_fuzz_yamlspec_loads_raises_only_spec_error(text):
    try:
        loads(text, "fuzz.yaml")
    except SpecError as exc:
        assert all(p.mark.line >= 1 and p.mark.col >= 1 for p in exc.problems)
        assert str(exc).startswith("fuzz.yaml:")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(text=st.one_of(YAMLISH, DOCS.map(_dump), DOCS.map(lambda d: _dump({"variant": "v", "tree": d}))))
def test_fuzz_load_variant_raises_only_spec_error(text, tmp_path):
    path = tmp_path / "fuzz.yaml"
    path.write_text(text)
    try:
        load_variant(path)
    except SpecError as exc:
        for line in str(exc).splitlines():
            if line.startswith(" "):  # continuation of a YAML library message
                continue
            assert LOC.match(line), line


# -- images and ONNX models ---------------------------------------------------------------------
def _write_images(tmp: Path) -> dict[str, Path]:
    import cv2

    out = {}
    imgs = {"black.png": np.zeros((480, 640), np.uint8), "white.png": np.full((480, 640), 255, np.uint8),
            "tiny.png": np.zeros((1, 1), np.uint8), "huge.png": np.zeros((8000, 8000), np.uint8),
            "uint16.png": np.full((64, 64), 4000, np.uint16), "rgba.png": np.zeros((64, 64, 4), np.uint8)}
    for name, img in imgs.items():
        cv2.imwrite(str(tmp / name), img)
        out[name] = tmp / name
    (tmp / "empty.png").write_bytes(b"")
    out["empty.png"] = tmp / "empty.png"
    good = cv2.imencode(".png", np.random.default_rng(0).integers(0, 255, (200, 200), np.uint8))[1].tobytes()
    (tmp / "truncated.png").write_bytes(good[: len(good) // 3])
    out["truncated.png"] = tmp / "truncated.png"
    (tmp / "text.png").write_text("this is not an image\n")
    out["text.png"] = tmp / "text.png"
    out["missing.png"] = tmp / "missing.png"
    return out


def _perceive(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "screwdrive.executive.cli", "perceive", *args], capture_output=True,
                          text=True, timeout=120)


def test_bad_images_and_models_give_a_clear_error_no_traceback(tmp_path):
    images = _write_images(tmp_path)
    (tmp_path / "notamodel.onnx").write_bytes(b"\x08\x01garbage, not protobuf" * 10)
    (tmp_path / "empty.onnx").write_bytes(b"")
    tried = 0
    for name, img in images.items():
        for step in (["holes", "--part", "assembly_object_1"], ["station", "--part", "assembly_object_1"]):
            r = _perceive([*step, str(img)])
            tried += 1
            assert "Traceback" not in r.stderr, (name, step, r.stderr)
            assert r.returncode in (0, 1, 2), (name, r.returncode, r.stderr)
            if name in ("empty.png", "truncated.png", "text.png", "missing.png"):
                assert r.returncode == 2 and name in r.stderr, (name, r.stderr)
            elif r.returncode != 0:
                assert (r.stderr + r.stdout).strip(), name
    for model in ("notamodel.onnx", "empty.onnx", "missing.onnx"):
        r = _perceive(["station", "--part", "assembly_object_1", "--model", str(tmp_path / model),
                       str(images["black.png"])])
        tried += 1
        assert r.returncode == 2, (model, r.returncode, r.stderr)
        assert "Traceback" not in r.stderr and model in r.stderr, r.stderr
    assert tried == 2 * len(images) + 3
