"""Everything one run needs, assembled from a variant file: the checked tree, part, cell, clock,
journal and context — and closed again in one place."""

from __future__ import annotations

import concurrent.futures
import contextlib
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import py_trees

from screwdrive.behaviours.framework.context import Context
from screwdrive.devices.cell import Cell, load_cell, read_cell_file
from screwdrive.devices.clock import Clock, VirtualClock, WallClock
from screwdrive.devices.probe import TruthProbe
from screwdrive.executive.journal import Journal, JournalError
from screwdrive.executive.run.cell_identity import cell_identity
from screwdrive.executive.run.connect import wait_connected
from screwdrive.executive.run.runner import Runner, RunResult
from screwdrive.executive.tree.loader import Variant, build_tree, load_variant
from screwdrive.executive.tree.plan import planned_holes
from screwdrive.perception.part import Part, load_part
from screwdrive.spec import schema
from screwdrive.spec.schema import Mark, Problem, SpecError
from screwdrive.trees import trees_root

if TYPE_CHECKING:  # a type only: the twin's scenario module loads when a run names a scenario
    from typing_extensions import TypeIs  # typing.TypeIs is 3.13+; only mypy reads this

    from screwdrive.devices.sim.scenario import Scenario

DEFAULT_CELL = "cells/sim.yaml"


def resolve_tree_path(arg: str | Path, folder: str = "") -> Path:
    """A file given as a path, or as the name of a shipped one (``assembly_object_1``,
    ``cells/emulated``, ``scenarios/nok_retry``); with ``folder`` (``"scenarios"``, ``"cells"``) a
    bare name is looked up in that shipped folder too (``--scenario nok_retry``)."""
    p = Path(arg)
    if p.exists():
        return p
    roots = [trees_root()] + ([trees_root() / folder] if folder else [])
    for root in roots:
        for candidate in (root / p, root / f"{p}.yaml"):
            if candidate.is_file():
                return candidate
    return p  # the loader reports "file not found" at this path


def default_out_dir(variant: str, seed: int) -> Path:
    """runs/<variant>-<time>-s<seed>, always one folder inside runs/: the loader refuses variant names
    with separators, and this keeps a name that reached here another way (a Python caller) inside too."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", variant).lstrip(".") or "variant"
    return Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}-s{seed}"


@dataclass
class Session:
    variant: Variant
    ctx: Context
    tree: py_trees.trees.BehaviourTree
    clock: Clock
    rate_hz: float
    cell_path: Path
    seed: int
    cell: Cell
    part: Part
    journal: Journal
    scenario: Scenario | None = None
    resumed: bool = False
    out_dir: Path | None = None
    nothing_to_resume: bool = False  # --resume found the journal's last cycle already finished
    _executor: Any = field(default=None, repr=False)
    sim_state: Any = None  # screwdrive.devices.sim.state.SimStateStore with --sim-state, else None
    on_connect_wait: Callable[[str], None] | None = field(default=None, repr=False)  # "waiting for arm (...)"

    @property
    def probe(self) -> TruthProbe | None:
        """The twin's truth (``Cell.probe``); None on a real cell."""
        return self.cell.probe

    def execute(self, runner: Runner, setup_timeout: float = 15.0) -> RunResult:
        """Set the tree up, run it to the end with ``runner``, shut it down. The one place a session
        is run (the CLI adds signal handling around it, the harness does not)."""
        if self.nothing_to_resume:
            return RunResult("success", 0, 0.0, 0.0,
                             f"cycle #{self.journal.cycle_id} had already finished successfully: nothing to resume")
        try:
            connected = wait_connected(self.cell, stop=lambda: bool(runner.stop), on_wait=self.on_connect_wait)
            if not connected.ok:
                if runner.stop:
                    return RunResult("interrupted", 0, 0.0, connected.waited_s,
                                     f"halted by {runner.stop.signal_name} while connecting", runner.stop.signal_name)
                return RunResult("failure", 0, 0.0, connected.waited_s, "cannot connect: " + connected.message,
                                 extra={"connect": {"waited_s": round(connected.waited_s, 3),
                                                    "longest_gap_s": round(connected.longest_gap_s, 4)}})
            self.tree.setup(timeout=setup_timeout)
            return runner.run()
        except BaseException:
            # Whatever broke inside (a bug, a full disk), nothing may keep moving: the running leaves are
            # terminated (they cancel their jobs), then every device is told to stop, since the leaf
            # that raised may have started a job before it could report RUNNING.
            with contextlib.suppress(Exception):
                self.tree.interrupt()
            self.cell.halt()
            raise
        finally:
            self.tree.shutdown()

    def close(self, status: str, message: str = "") -> None:
        """Record the cycle's end in the journal and release threads and files."""
        if not self.nothing_to_resume:
            self.journal.save_node_statuses(node_statuses(self.tree.root))
            self.journal.finish_cycle(status, message)
        if self.sim_state is not None:  # the twin's last physical state on disk, then its lock released
            self.sim_state.save()
            self.sim_state.close()
        self.journal.close()  # released last, as it was taken first: a next run finds both free
        self.cell.close()
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)


def node_statuses(root: py_trees.behaviour.Behaviour) -> list[tuple[str, str, str]]:
    """(path, status, feedback message) of every node: its name and its parents', '/'-joined."""
    out: list[tuple[str, str, str]] = []

    def walk(node: py_trees.behaviour.Behaviour, prefix: str) -> None:
        path = f"{prefix}/{node.name}" if prefix else node.name
        out.append((path, node.status.name, node.feedback_message or ""))
        for child in node.children:
            walk(child, path)

    walk(root, "")
    return out


def scenario_part(scenario: Scenario) -> Part | None:
    """The part a scenario puts on the twin's station (None: the tree's or the cell's). Its path is
    relative to the scenario file, else a shipped part (``assembly_object_2.yaml`` or
    ``parts/assembly_object_2.yaml``); a file that is not there is reported at the scenario's `part:`."""
    if not scenario.part:
        return None
    rel = Path(scenario.part)
    base = Path(scenario.source).parent if scenario.source else Path.cwd()
    candidates = [rel] if rel.is_absolute() else [base / rel, trees_root() / "parts" / rel, trees_root() / rel]
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        raise SpecError([Problem(_scenario_part_mark(scenario),
                                 f"scenario part file not found: {scenario.part} (looked for {candidates[0]})")])
    return load_part(found)


def _scenario_part_mark(scenario: Scenario) -> Mark:
    source = scenario.source or "<scenario>"
    with contextlib.suppress(SpecError, OSError):
        data = schema.load(scenario.source)
        if isinstance(data, schema.LDict) and "part" in data:
            return data.value_mark("part")
    return Mark(source, 1, 1)


def cell_path_for(variant: Variant, cell_arg: str | None) -> Path:
    if cell_arg:
        return resolve_tree_path(cell_arg, "cells")
    return variant.cell or trees_root() / DEFAULT_CELL


def _is_scenario(value: object) -> TypeIs[Scenario]:
    """A loaded scenario (not a path or a name of one), told apart without importing the twin when
    no scenario was asked for."""
    if value is None:
        return False
    from screwdrive.devices.sim.scenario import Scenario

    return isinstance(value, Scenario)


def make_clock(cell_file, cell_path: Path) -> Clock:
    """The run's one clock. Virtual time needs every device simulated: a real adapter (or an
    emulator behind one) lives in real time."""
    all_sim = all(spec.type == "sim" for spec in cell_file.devices.values())
    if cell_file.clock == "virtual" and not all_sim:
        real = ", ".join(f"{role} ({spec.type})" for role, spec in cell_file.devices.items() if spec.type != "sim")
        raise SpecError([Problem(Mark(str(cell_path), 1, 1),
                                 f"clock: virtual, but {real} run in real time; use clock: auto or wall")])
    if cell_file.clock == "wall" or not all_sim:
        return WallClock()
    return VirtualClock()


def open_session(tree: str | Path, cell: str | None = None, seed: int = 0,
                 overrides: dict[str, Any] | None = None, rate_hz: float | None = None,
                 scenario: str | Path | Scenario | None = None, journal: str | Path | None = None,
                 resume: bool = False, out_dir: str | Path | None = None,
                 sim_state: str | Path | None = None, force: bool = False) -> Session:
    """Check the variant, load part, cell (and the twin's world), open the journal, build the
    tree. Raises SpecError for bad files, JournalError for an unusable journal.
    ``sim_state``: a file keeping the twin's physical state across process crashes (loaded when it
    exists, saved on every change; devices/sim/state.py); SimStateError when unusable.
    ``force``: resume the journal's cycle even when another cell recorded it (refused otherwise)."""
    py_trees.blackboard.Blackboard.clear()  # py_trees' blackboard is process-wide: start each run clean
    variant = load_variant(resolve_tree_path(tree), overrides)
    part = load_part(variant.part) if variant.part else None
    cell_path = cell_path_for(variant, cell)
    cell_file = read_cell_file(cell_path)
    clock = make_clock(cell_file, cell_path)
    if scenario is not None and not _is_scenario(scenario):
        from screwdrive.devices.sim.scenario import load_scenario

        scenario = load_scenario(resolve_tree_path(scenario, "scenarios"))
    # The scenario's part is what the twin's station physically holds; the tree still expects its
    # own, so a mismatch is for perception's label and hole gates to catch, as on a real cell.
    station_part = scenario_part(scenario) if _is_scenario(scenario) else None
    the_cell = load_cell(cell_path, clock, seed=seed, scenario=scenario, part=station_part or part)
    part = part or the_cell.part
    out = Path(out_dir) if out_dir else None
    journal_path = Path(journal) if journal else ((out or default_out_dir(variant.variant, seed)) / "journal.sqlite")
    identity = cell_identity(cell_path, cell_file, seed, scenario if _is_scenario(scenario) else None)
    # The journal first: its single-writer lock refuses a second run on the same cycle before that
    # run has read (or written) anything, the twin's state included. Both stay locked until close.
    jr = Journal(journal_path, clock)
    store = None
    try:
        if sim_state is not None:  # load the twin's physical state (crash persistence)
            from screwdrive.devices.sim.state import SimStateStore

            store = SimStateStore.attach(sim_state, the_cell)
        resumed = nothing_to_resume = False
        if resume:
            resumed = jr.resume_cycle(variant.variant, identity, force=force) is not None
            last = jr.last_cycle()
            # The last cycle already finished (a crash after its end was committed): a resume has
            # nothing to do, so a script may loop `--resume` until exit 0. A new cycle needs no --resume.
            if not resumed and last is not None and last.status == "success":
                nothing_to_resume = True
                jr.cycle_id = last.id
        if not resumed and not nothing_to_resume:
            jr.begin_cycle(variant.variant, str(variant.path), part.name, str(cell_path), seed, identity)
        if not nothing_to_resume:
            jr.save_hole_plan([h.row() for h in planned_holes(variant)])
    except BaseException:  # a refused run must not keep the files locked, nor the devices connecting
        jr.close()
        if store is not None:
            store.close()
        with contextlib.suppress(Exception):
            the_cell.close()
        raise
    executor = None if clock.is_virtual else concurrent.futures.ThreadPoolExecutor(1, "perception")
    ctx = Context(clock=clock, cell=the_cell, part=part, record=jr, variant=variant.variant,
                  settings=dict(variant.parameters), executor=executor, operator_ack=the_cell.operator_acknowledged,
                  probe=the_cell.probe)
    bt = build_tree(variant, ctx)
    ctx.tick_source = lambda: bt.count
    if store is not None:  # each tick's physical changes are on disk before the next tick
        bt.add_post_tick_handler(store.on_tick)
    return Session(variant, ctx, bt, clock, rate_hz or the_cell.tick_hz, cell_path, seed, the_cell, part, jr,
                   scenario if _is_scenario(scenario) else None, resumed, out or journal_path.parent,
                   nothing_to_resume=nothing_to_resume, _executor=executor, sim_state=store)


def compile_only(tree: str | Path,
                 overrides: dict[str, Any] | None = None) -> tuple[Variant, py_trees.trees.BehaviourTree]:
    """The checked, built tree without a cell or journal (for `show`): behaviours touch devices only
    when they run, never when built."""
    py_trees.blackboard.Blackboard.clear()
    variant = load_variant(resolve_tree_path(tree), overrides)
    part = load_part(variant.part) if variant.part else None
    ctx = Context(clock=VirtualClock(), part=part, variant=variant.variant, settings=dict(variant.parameters))
    return variant, build_tree(variant, ctx)


__all__ = ["JournalError", "Session", "compile_only", "open_session", "resolve_tree_path"]
