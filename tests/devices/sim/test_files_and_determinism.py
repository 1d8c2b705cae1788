"""Cell, scenario and noise-profile files (path:line:col errors) and seed determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from screwdrive.devices.cell import load_cell, read_cell_file, register_device_type
from screwdrive.devices.clock import VirtualClock
from screwdrive.devices.sim.noise import Spread, Value, load_noise_profile
from screwdrive.devices.sim.scenario import load_scenario, loads_scenario
from screwdrive.spec.schema import SpecError
from screwdrive.trees import trees_root
from tests.support.sim import arrive, flange_over_hole, make_cell, run


def test_noise_profile_has_a_source_for_every_number():
    prof = load_noise_profile()
    assert prof.arm.repeatability_mm.scale == pytest.approx(0.0083)
    assert prof.arm_camera.width.value == 2448 and prof.arm_camera.pixel_um.value == 3.45
    assert prof.station_camera.width.value == 1920

    def walk(obj, path="noise"):
        if isinstance(obj, (Spread, Value)):
            assert obj.source.strip(), path
            return 1
        return sum(walk(getattr(obj, f), f"{path}.{f}") for f in getattr(obj, "__dataclass_fields__", {}))

    assert walk(prof) > 40


def test_noise_override_errors_point_into_the_scenario():
    sc = loads_scenario("noise:\n  docking:\n    x_mm: {dist: normal, scael: 3, source: x}\n", "s.yaml")
    with pytest.raises(SpecError) as e:
        load_noise_profile(overrides=sc.noise)
    assert "s.yaml:3:" in str(e.value) and 'did you mean "scale"' in str(e.value)


@pytest.mark.parametrize("path", sorted((trees_root() / "scenarios").glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_scenarios_load_and_build(path: Path):
    sc = load_scenario(path)
    cell = load_cell(None, VirtualClock(), seed=1, scenario=sc)
    assert cell.probe.world is not None and cell.probe.world.scenario.name == sc.name


def test_scenario_errors_have_locations(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("faults:\n  - {kind: glair, hole: '1'}\n  - {kind: device_drop, device: toaster}\n"
                 "  - {kind: nok, at: {time: 1, phase: docking}, hole: '1'}\n")
    with pytest.raises(SpecError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert f"{p}:2:" in msg and 'did you mean "glare"' in msg
    assert f"{p}:3:" in msg and "toaster" in msg
    assert f"{p}:4:" in msg and "exactly one of" in msg


def test_cell_file_errors_and_registry(tmp_path):
    text = (trees_root() / "cells" / "sim.yaml").read_text().replace("arm: {type: sim}", "arm: {type: ur_rtd}")
    p = tmp_path / "cell.yaml"
    p.write_text(text.replace("../parts/", str(trees_root() / "parts") + "/"))
    with pytest.raises(SpecError) as e:
        read_cell_file(p)
    assert f"{p}:" in str(e.value) and "ur_rtd" in str(e.value)
    register_device_type("arm", "ur_rtd", lambda spec, ctx: ctx.built["base"])  # a stand-in adapter
    try:
        cell = load_cell(p, VirtualClock(), seed=0)
        assert cell.arm is cell.base
    finally:
        from screwdrive.devices import cell as cell_mod

        cell_mod._REGISTRY.pop(("arm", "ur_rtd"))


def test_cell_carries_what_behaviours_need():
    cell, _ = make_cell()
    cal = cell.calibration
    assert set(cal.stations) == {"c1", "c2"} and cal.stations["c1"].measures == "roll"
    assert cal.T_B_WS.T.shape == (4, 4) and cal.camera_standoff_m == 0.25
    # at home after a nominal dock the arm camera looks straight down at the part, ~standoff away
    g = cell.probe.world.geometry
    T_B_C = cell.arm.flange_pose() @ g.T_F_C
    T_C_P = np.linalg.inv(T_B_C) @ cal.T_B_WS.T @ g.T_WS_P
    assert abs(T_C_P[2, 3] - 0.25) < 0.005 and np.allclose(T_C_P[:3, :3], np.diag([1, -1, -1]), atol=1e-6)


def _cycle(seed: int, scenario: str):
    cell, clock = make_cell(seed=seed, scenario=scenario)
    arrive(cell, clock)
    arm = run(clock, cell.arm_camera.capture()).result.image
    st = run(clock, cell.workstation.cameras["c1"].capture()).result.image
    run(clock, cell.arm.move_l(flange_over_hole(cell, "2", true_tool=False), 0.1, 1.0))
    r = run(clock, cell.screwdriver.start()).result
    w = cell.probe.world
    return w, arm, st, r, cell.base.pose(), cell.arm.flange_pose()


def test_same_seed_same_world_images_and_results():
    sc = "faults:\n  - {kind: extra_blob, x_mm: 3.0, y_mm: 4.0}\n"
    a, b, c = _cycle(9, sc), _cycle(9, sc), _cycle(10, sc)
    assert a[0].placement == b[0].placement and a[0].dock_error == b[0].dock_error
    assert np.array_equal(a[0].T_F_C, b[0].T_F_C) and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
    assert a[3] == b[3] and np.array_equal(a[4], b[4]) and np.array_equal(a[5], b[5])
    assert a[0].attempts == b[0].attempts
    assert a[0].placement != c[0].placement and not np.array_equal(a[1], c[1])


def test_placement_and_docking_overrides():
    cell, _ = make_cell(scenario="placement: {roll_deg: 2.0, x_mm: 1.0}\ndocking: {x_mm: 0, y_mm: 0, yaw_deg: 0}\n")
    w = cell.probe.world
    assert w.placement["roll_deg"] == 2.0 and w.placement["x_mm"] == 1.0 and w.dock_error == (0.0, 0.0, 0.0)
