"""The tracer on the real cycle (trees/assembly_object_1.yaml), read back from the recording.

Slow (a whole cycle in a subprocess): run with ``--run-slow``. The overlays are checked against
what the real perception types carry, which a synthetic test can only imitate.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from screwdrive.behaviours import keys
from screwdrive.trees import trees_root
from tests.support.rrd import cli_env, read_rrd, rerun_cli, rows_with

TREE = trees_root() / "assembly_object_1.yaml"


def _not_ready() -> str:
    if not TREE.is_file():
        return "trees/assembly_object_1.yaml does not exist yet"
    try:
        from screwdrive.executive.tree.loader import load_variant

        load_variant(TREE)
    except Exception as exc:  # noqa: BLE001 - being written: the lead turns these on
        return f"trees/assembly_object_1.yaml does not load yet ({type(exc).__name__})"
    return ""


pytestmark = [pytest.mark.slow, pytest.mark.skipif(bool(_not_ready()), reason=_not_ready() or "ready")]


@pytest.fixture(scope="module")
def cycle(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cycle")
    rrd = tmp / "cycle.rrd"
    proc = subprocess.run([sys.executable, "-m", "screwdrive.executive.cli", "run", "assembly_object_1",
                           "--quiet", "--json",
                           "--rrd", str(rrd)], capture_output=True, text=True, timeout=600, cwd=tmp, env=cli_env(tmp))
    assert proc.returncode in (0, 1), proc.stderr  # a failed cycle is still a recording to check
    return json.loads(proc.stdout), rrd, read_rrd(rrd), tmp


def test_status_per_tick_and_every_node(cycle):
    summary, _, rec, _ = cycle
    rows = [r for r in rows_with(rec, "tree/graph", "GraphNodes:colors") if r.get("GraphNodes:positions") is None]
    assert [r["tick"] for r in rows] == list(range(1, summary["ticks"] + 1))
    ids = rows_with(rec, "tree/graph", "GraphNodes:positions")[-1]["GraphNodes:node_ids"]
    for node_id in ids:
        assert rows_with(rec, f"tree/status/{node_id}", "StateChange:state"), node_id


def test_images_at_the_captures(cycle):
    _, _, rec, _ = cycle
    for cam in ("c1", "c2", "arm"):
        imgs = rows_with(rec, f"cameras/{cam}/image", "EncodedImage:blob")
        caps = rows_with(rec, f"cameras/{cam}/capture", "seq")
        assert imgs and len(imgs) == len(caps) == len({r["seq"][0] for r in caps}), cam
    assert rows_with(rec, "cameras/arm/cad_holes", "Points2D:labels")


def test_station_mask_and_scored_label_per_capture(cycle):
    """Each station capture gets its estimate drawn: the detection's mask outline and a box
    labelled with the class and the detection's score."""
    _, _, rec, _ = cycle
    for cam in ("c1", "c2"):
        caps = rows_with(rec, f"cameras/{cam}/capture", "seq")
        masks = rows_with(rec, f"cameras/{cam}/mask", "LineStrips2D:strips")
        labels = rows_with(rec, f"cameras/{cam}/box", "Boxes2D:labels")
        assert caps and len(masks) == len(caps), (cam, len(caps), len(masks))
        assert all(len(r["LineStrips2D:strips"]) >= 1 for r in masks), cam
        assert len(labels) == len(caps), cam
        for row in labels:
            text = row["Boxes2D:labels"][0]
            m = re.fullmatch(r"assembly_object_1 (\d\.\d\d)", text)
            assert m and 0.0 < float(m.group(1)) <= 1.0, (cam, text)


def test_final_per_hole_results(cycle):
    _, _, rec, _ = cycle
    import py_trees  # noqa: F401 - the run was in a subprocess: compare with the part's holes

    from screwdrive.executive.run.session import open_session

    part = open_session("assembly_object_1").ctx.part
    summary = cycle[0]
    final = {h["id"]: h for h in summary.get("holes", [])} if isinstance(summary.get("holes"), list) else {}
    for hole in part.hole_ids:
        row = rec[f"holes/results/{hole}"][-1]
        assert row.get("result"), (hole, keys.HOLE_RESULTS)
        if hole in final:  # the recording's last word on a hole is the run's
            assert row["result"] == [final[hole]["result"]] and row["attempts"] == [final[hole]["attempts"]]


def test_rrd_verify_and_size(cycle):
    _, rrd, _, tmp = cycle
    assert rrd.stat().st_size < 5e6
    exe = rerun_cli()
    if exe is None:
        pytest.skip("the rerun CLI binary is not installed")
    proc = subprocess.run([exe, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120,
                          env=cli_env(tmp))
    assert proc.returncode == 0, proc.stderr
