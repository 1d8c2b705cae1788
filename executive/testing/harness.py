"""Run a tree to completion on the twin and get everything back: the integrator's test API.

    from screwdrive.executive.testing.harness import run_tree
    result = run_tree("trees/my_variant.yaml", seed=3, scenario="trees/scenarios/nok_retry.yaml")
    assert result.ok, result.explain()

``run_tree`` ticks the tree on virtual time (a simulated cycle takes about a second of wall
time) and returns a ``CycleResult`` with the status, per-hole results, safety events, the twin's
truth probe (``result.probe``: screwed holes, counters, events; ``result.twin`` the whole simulated
world for twin-only studies) and the journal path.

``Screwdrive`` is the same with a home for its files (journals, recordings): the object the
pytest fixture ``screwdrive`` hands a test (see ``screwdrive.executive.testing.plugin``). Check results with
``screwdrive.executive.testing.assertions``; ``parse_seeds`` reads ``1-20,25``-style seed lists.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import py_trees

from screwdrive.devices.probe import TruthProbe
from screwdrive.devices.sim.probe import require_twin_world
from screwdrive.devices.sim.scenario import Scenario, load_scenario
from screwdrive.devices.sim.world import SimWorld
from screwdrive.executive.run.observer import TickChanges
from screwdrive.executive.run.report import summary
from screwdrive.executive.run.runner import Runner, RunResult, node_path
from screwdrive.executive.run.session import Session, open_session, resolve_tree_path


@dataclass
class CycleResult:
    """What one run did. ``summary`` is exactly what ``screwdrive run --json`` prints."""

    status: str  # success, failure, time_limit, interrupted
    summary: dict
    run: RunResult
    probe: TruthProbe | None  # the twin's truth; None on a real cell
    journal_path: str
    reached: set[str] = field(default_factory=set)  # paths of every node that ever ticked
    recording: Path | None = None
    scenario: Scenario | None = None  # the scenario the run used (its ``expect`` included)

    @property
    def ok(self) -> bool:
        return self.status == "success"

    @property
    def holes(self) -> dict[str, dict]:
        return {h["id"]: h for h in self.summary["holes"]}

    @property
    def safety_stops(self) -> list[dict]:
        return self.summary["safety_stops"]

    @property
    def safety_events(self) -> list[dict]:
        """Alias of ``safety_stops``: source, started_at, halted_at, ticks_to_halt, cleared_at."""
        return self.summary["safety_stops"]

    @property
    def twin(self) -> SimWorld:
        """The whole simulated world (placement, docking error, faults, attempts), for twin-only
        studies and tests; a ValueError on a real cell."""
        return require_twin_world(self.probe, "CycleResult.twin")

    @property
    def journal(self) -> str:
        return self.journal_path

    @property
    def time_s(self) -> float:
        return self.run.time_s

    @property
    def ticks(self) -> int:
        return self.run.ticks

    def explain(self) -> str:
        """One paragraph a person can read when an assertion fails."""
        bad = [f"{h['id']}: {h['result']} after {h['attempts']} attempt(s) ({h['code'] or 'no code'})"
               for h in self.summary["holes"] if h["result"] != "ok"]
        stops = [f"{s['source']} at {s['started_at']} s" for s in self.safety_stops]
        return (f"{self.summary['variant']} seed {self.summary['seed']}: {self.status} after {self.time_s:.1f} s — "
                f"{self.run.message}" + (f"; holes not OK: {'; '.join(bad)}" if bad else "")
                + (f"; safety stops: {', '.join(stops)}" if stops else ""))


class _Reached:
    """Observer subscriber recording every node that ticked (for 'node reached / never reached').

    A node that ticked left INVALID at least once, so the status changes say it all. Paths are
    plain names from the root (``node_path``), as the assertions match them: repeated sibling
    names count as one node.
    """

    def __init__(self) -> None:
        self.paths: set[str] = set()

    def __call__(self, tick: TickChanges) -> None:
        for change in tick.changes:
            if change.new != py_trees.common.Status.INVALID:
                self.paths.add(node_path(change.node))


def run_tree(tree: str | Path, *, cell: str | None = None, seed: int = 0, scenario: Any = None,
             overrides: dict[str, Any] | None = None, journal: str | Path | None = None, resume: bool = False,
             max_time_s: float = 900.0, out_dir: str | Path | None = None, record: str | Path | None = None,
             session_hook=None) -> CycleResult:
    """Load ``tree`` with a cell (the twin by default), a seed, a scenario and parameter overrides,
    tick it to completion and return what happened. ``record`` writes a rerun recording there.
    ``session_hook(session)`` may inspect or add post-tick handlers before the run starts."""
    session: Session = open_session(tree, cell=cell, seed=seed, overrides=overrides, scenario=scenario,
                                    journal=journal if journal is not None else ":memory:", resume=resume,
                                    out_dir=out_dir)
    runner = Runner(session.tree, session.clock, rate_hz=session.rate_hz, max_time_s=max_time_s)
    reached = _Reached()
    runner.subscribe(reached)
    tracer = None
    if record is not None:
        from screwdrive.executive.trace.tracer import Tracer, TraceSink

        # subscribes itself to the tree's observer (the runner's): every tick is recorded
        tracer = Tracer(session.tree, session.clock, session.ctx, TraceSink(rrd=Path(record)))
    if session_hook is not None:
        session_hook(session, runner)
    try:
        result = session.execute(runner)
    finally:
        if tracer is not None:
            tracer.close()
    report = summary(session, result)
    session.close(result.outcome, result.message)
    return CycleResult(result.outcome, report, result, session.probe, session.journal.path, reached.paths,
                       Path(record) if record is not None else None, session.scenario)


def parse_seeds(text: str | int | list[int]) -> list[int]:
    """``"1-20"``, ``"1,4,9"``, ``"1-5,10"`` (or an int, or a list) -> a sorted list of distinct seeds."""
    if isinstance(text, int):
        return [text]
    if isinstance(text, list | tuple):
        return sorted({int(s) for s in text})
    seeds: set[int] = set()
    for part in str(text).replace(" ", "").split(","):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            a, b = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ValueError(f"bad seed list {text!r}: use N, N-M or a comma-separated mix (1-20,25)") from None
        if b < a:
            raise ValueError(f"bad seed range {part!r}: {b} < {a}")
        seeds.update(range(a, b + 1))
    if not seeds:
        raise ValueError(f"bad seed list {text!r}: no seeds")
    return sorted(seeds)


def _resolve(arg: str | Path, base_dir: Path | None) -> str | Path:
    """A relative path that exists beside the test (``base_dir``) wins; else a path or a shipped name."""
    if base_dir is not None and not Path(arg).is_absolute():
        for candidate in (base_dir / arg, base_dir / f"{arg}.yaml"):
            if candidate.is_file():
                return candidate
    return arg


class Screwdrive:
    """Runs trees on the twin and keeps each run's files (journal, recording) under ``out_dir``.

    ``base_dir``: relative tree and scenario paths are looked up there first (the pytest fixture
    passes the test file's folder), then as given, then among the shipped files
    (``assembly_object_1``, ``scenarios/nok_retry``). ``record=True`` records every run.
    """

    def __init__(self, out_dir: str | Path, *, base_dir: str | Path | None = None, record: bool = False,
                 cell: str | None = None, max_time_s: float = 900.0) -> None:
        self.out_dir = Path(out_dir)
        self.base_dir = Path(base_dir) if base_dir is not None else None
        self.record, self.cell, self.max_time_s = record, cell, max_time_s
        self.results: list[CycleResult] = []

    def scenario(self, path: str | Path) -> Scenario:
        """Load (and validate) a scenario file, resolved like ``run``'s."""
        return load_scenario(resolve_tree_path(_resolve(path, self.base_dir), "scenarios"))

    def run(self, tree: str | Path, *, seed: int = 0, scenario: str | Path | Scenario | None = None,
            set: dict[str, Any] | None = None, cell: str | None = None, record: bool | None = None,
            journal: str | Path | None = None, resume: bool = False, max_time_s: float | None = None,
            session_hook=None) -> CycleResult:
        """Tick ``tree`` to completion on virtual time; ``set`` overrides tree parameters (as
        ``--set``). The journal is kept (``result.journal_path``); ``record=True`` also writes a
        rerun recording (``result.recording``)."""
        tree = _resolve(tree, self.base_dir)
        if scenario is not None and not isinstance(scenario, Scenario):
            scenario = self.scenario(scenario)
        name = Path(str(tree)).stem
        sc = f"-{scenario.name}" if scenario is not None else ""
        run_dir = self.out_dir / f"{len(self.results) + 1:03d}-{name}{sc}-s{seed}"
        run_dir.mkdir(parents=True, exist_ok=True)
        rec = self.record if record is None else record
        result = run_tree(tree, cell=cell or self.cell, seed=seed, scenario=scenario, overrides=set,
                          journal=journal if journal is not None else run_dir / "journal.sqlite", resume=resume,
                          max_time_s=max_time_s if max_time_s is not None else self.max_time_s, out_dir=run_dir,
                          record=run_dir / "recording.rrd" if rec else None, session_hook=session_hook)
        self.results.append(result)
        return result
