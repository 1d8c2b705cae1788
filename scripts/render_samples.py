"""Write sample twin images to a folder, to look at: arm views of both objects (plain, glare, extra
blob, screwed holes) and both station views, through the default sim cell.

    python scripts/render_samples.py out/samples [--seed 7]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from screwdrive.devices.cell import load_cell
from screwdrive.devices.clock import VirtualClock
from screwdrive.devices.sim.render import ArmRenderOptions, render_arm_view
from screwdrive.devices.sim.scenario import Fault, Scenario, Trigger
from screwdrive.perception.geometry import compose, invert
from screwdrive.perception.part import load_part
from screwdrive.trees import trees_root


def _run_to(clock: VirtualClock, job, step: float = 0.25):
    while job.poll().status == "running":
        clock.advance(step)
    return job.poll()


def _arrive(cell, clock: VirtualClock) -> None:
    _run_to(clock, cell.base.navigate("ws1"))
    _run_to(clock, cell.base.dock("ws1"))


def _save(folder: Path, name: str, image: np.ndarray) -> None:
    path = folder / f"{name}.png"
    cv2.imwrite(str(path), image)
    print(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("folder")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    folder = Path(args.folder)
    folder.mkdir(parents=True, exist_ok=True)
    for part_name in ("assembly_object_1", "assembly_object_2"):
        faults = [Fault("glare", Trigger(time=0.0), hole="2"), Fault("extra_blob", Trigger(time=0.0), x_mm=5.0,
                                                                    y_mm=-10.0)]
        for label, sc in (("plain", Scenario(part=part_name + ".yaml")),
                          ("glare_blob", Scenario(part=part_name + ".yaml", faults=faults))):
            clock = VirtualClock()
            part = load_part(trees_root() / "parts" / f"{part_name}.yaml")
            cell = load_cell(None, clock, seed=args.seed, scenario=sc, part=part)
            _arrive(cell, clock)
            frame = _run_to(clock, cell.arm_camera.capture()).result
            _save(folder, f"{part_name}_arm_{label}", frame.image)
            if label == "plain":
                for name, cam in cell.workstation.cameras.items():
                    _save(folder, f"{part_name}_station_{name}", _run_to(clock, cam.capture()).result.image)
                # screwed holes: the same view rendered with screws in holes 1 and 3
                w = cell.probe.world  # twin-only: the true extrinsics and part pose
                T_B_C = compose(cell.arm.flange_pose(), w.T_F_C)
                T_C_P = compose(invert(T_B_C), w.T_B_P(cell.base.pose()))
                r = render_arm_view(part, T_C_P, cell.arm_camera.intrinsics, np.random.default_rng(args.seed),
                                    ArmRenderOptions(screwed_holes=("1", "3")))
                _save(folder, f"{part_name}_arm_screwed", r.image)


if __name__ == "__main__":
    main()
