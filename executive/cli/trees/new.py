"""``screwdrive new variant NAME --part PART [-o DIR]``: a variant tree to start from, for a part.

The tree written is the shipped cycle (the paper's Fig. 2: safety hold, drive and dock while the
station cameras estimate the part, align, perceive the holes, screw each one, park) with its
includes and cell named as shipped files, so it works wherever it is written, and it validates as
written. Its screwing parameters are those of a shipped variant of the same part where there is
one, else placeholders to set for the part's screws.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from screwdrive.executive.cli.args import UsageError
from screwdrive.executive.cli.exit import Exit

#: What a variant of a part no shipped tree screws starts with (the twin's program 1 is M4's).
DEFAULTS = {"program": 1, "torque_min_nm": 1.0, "torque_max_nm": 3.0}

TEMPLATE = """\
# {name}: a variant of part {part_name} ({holes} holes), written by `screwdrive new variant`.
# The shipped cycle: a safety stop halts everything at once; the base drives and docks while the
# station cameras estimate the part's tilt and height; the arm aligns its camera to the part's
# plane, images it and registers the holes to the CAD pattern; then each hole is screwed, with
# retries, and the arm parks. `subtrees/...` and `cells/sim.yaml` are the shipped files.
# To screw only some holes, or a hole with its own program, torque window or attempts:
#   for_each_hole: {{holes: [1, 3], overrides: {{3: {{torque_window_nm: [1.0, 1.4]}}}}, ...}}
variant: {name}
description: {holes} holes of {part_name}{source_note}
part: {part}
cell: cells/sim.yaml
parameters:
  goal: ws1                # map goal in front of the workstation (the cell file's geometry.goals)
  marker: ws1              # the workstation's docking marker
  program: {program}               # the screw controller's program for these screws{program_note}
  torque_min_nm: {torque_min_nm}       # accept a tightening only inside this final-torque window
  torque_max_nm: {torque_max_nm}
  screw_attempts: 3        # tightenings per hole before it is recorded NOK
  perceive_attempts: 3     # arm images before the cycle gives up
  on_failure: continue     # a NOK hole: continue with the next hole, or stop the cycle
  arm_ack: operator        # arm protective stop: operator acknowledges (or auto)
  drive_timeout_s: 300.0
tree:
  selector:
    name: Cell
    memory: false
    children:
      - include: subtrees/safety_hold.yaml
        with: {{arm_ack: $arm_ack}}
      - sequence:
          name: Cycle
          memory: true
          children:
            - parallel:
                name: Arrive and perceive
                policy: success_on_all
                children:
                  - timeout:
                      name: Drive in time
                      seconds: $drive_timeout_s
                      child:
                        sequence:
                          name: Drive and dock
                          memory: true
                          children:
                            - navigate: {{name: Navigate to the station, goal: $goal}}
                            - dock: {{name: Dock at the marker, marker: $marker}}
                  - retry:
                      name: Station pose
                      attempts: 2
                      child:
                        sequence:
                          name: Capture and estimate
                          memory: true
                          children:
                            - capture_station: {{name: Capture station images}}
                            - estimate_station_pose: {{name: Estimate tilt and height}}
            - align_arm: {{name: Align camera to the part}}
            - include: subtrees/perceive_holes.yaml
              with: {{attempts: $perceive_attempts}}
            - for_each_hole:
                name: Every hole
                on_failure: $on_failure
                child:
                  include: subtrees/screw_hole.yaml
                  with:
                    program: $program
                    attempts: $screw_attempts
                    torque_min_nm: $torque_min_nm
                    torque_max_nm: $torque_max_nm
            - finish: {{name: Park and report}}
"""


def _part_file(arg: str) -> Path:
    """PART as a path, or a shipped part's name (``assembly_object_2``, ``parts/assembly_object_2``)."""
    from screwdrive.trees import trees_root

    p = Path(arg)
    if p.is_file():
        return p.resolve()
    for candidate in (trees_root() / "parts" / p, trees_root() / "parts" / f"{p}.yaml", trees_root() / p,
                      trees_root() / f"{p}.yaml"):
        if candidate.is_file():
            return candidate.resolve()
    raise UsageError(f"--part {arg}: no such part file (a path, or a shipped part: "
                     + ", ".join(sorted(q.stem for q in (trees_root() / "parts").glob("*.yaml"))) + ")")


def _shipped_settings(part: Path) -> tuple[dict, str]:
    """The screwing parameters of a shipped variant of this part, and which one; else the defaults."""
    from screwdrive.executive.tree.loader import load_variant
    from screwdrive.spec.schema import SpecError
    from screwdrive.trees import trees_root

    for tree in sorted(trees_root().glob("*.yaml")):
        try:
            v = load_variant(tree)
        except SpecError:
            continue
        if v.part is not None and v.part.resolve() == part and all(k in v.parameters for k in DEFAULTS):
            return {k: v.parameters[k] for k in DEFAULTS}, tree.stem
    return dict(DEFAULTS), ""


def _part_ref(part: Path, out: Path) -> str:
    """How the tree names its part: a shipped part by its shipped name, else relative to the tree."""
    from screwdrive.trees import trees_root

    root = trees_root().resolve()
    if part.is_relative_to(root):
        return part.relative_to(root).as_posix()
    try:
        return Path(os.path.relpath(part, out.parent.resolve())).as_posix()
    except ValueError:  # another drive: only an absolute path reaches it
        return str(part)


def write_variant(name: str, part_arg: str, out_dir: Path, force: bool = False) -> Path:
    from screwdrive.perception.part import load_part
    from screwdrive.spec.schema import name_problem

    problem = name_problem(name)
    if problem is not None:
        raise UsageError(f"variant name {name!r}: {problem}")
    part_path = _part_file(part_arg)
    part = load_part(part_path)  # a part that cannot be used is refused here, located, not in the tree
    out = out_dir / f"{name}.yaml"
    if out.exists() and not force:
        raise UsageError(f"{out} exists; choose another name or -o DIR, or --force to replace it")
    settings, source = _shipped_settings(part_path)
    text = TEMPLATE.format(
        name=name, part_name=part.name, holes=len(part.holes), part=_part_ref(part_path, out),
        source_note=f" (screwing as the shipped {source})" if source else "",
        program_note=f" (as the shipped {source})" if source else " (set it for your screws)",
        **{k: f"{v:g}" if isinstance(v, float) else v for k, v in settings.items()})
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{out}: cannot write it ({exc.strerror or exc})") from None
    return out


def run(args: argparse.Namespace) -> int:
    out = write_variant(args.name, args.part, Path(args.output), args.force)
    print(f"wrote {out}")
    print(f"check it: screwdrive validate {out}    run it on the twin: screwdrive run {out}")
    return Exit.OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("new", help="write a new variant tree to start from",
                       description="Write a file to start from. `new variant NAME --part PART` writes NAME.yaml: "
                                   "the shipped cycle for that part, ready to validate and run on the twin.")
    kinds = p.add_subparsers(dest="kind", metavar="KIND", required=True)
    v = kinds.add_parser("variant", help="a variant tree for a part",
                         description="Write NAME.yaml: the shipped cycle (safety hold, drive and dock with station "
                                     "perception, align, perceive holes, screw every hole, park) for PART.")
    v.add_argument("name", metavar="NAME", help="the variant's name (and the file's)")
    v.add_argument("--part", required=True, metavar="PART",
                   help="the part file: a path, or a shipped part's name (assembly_object_1)")
    v.add_argument("-o", "--output", default=".", metavar="DIR", help="the folder to write it in (default: here)")
    v.add_argument("--force", action="store_true", help="replace NAME.yaml if it exists")
    v.set_defaults(func=run)
