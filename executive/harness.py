"""Run a tree to completion on the twin and get everything back: the integrator's test API.

    from executive.harness import run_tree
    result = run_tree("trees/my_variant.yaml", seed=3, scenario="trees/scenarios/nok_retry.yaml")
    assert result.ok, result.explain()

``run_tree`` ticks the tree on virtual time (a simulated cycle takes about a second of wall
time) and returns a ``CycleResult`` with the status, per-hole results, safety events, the twin's
world (its truth and counters) and the journal path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import py_trees

from executive.report import summary
from executive.runner import Runner, RunResult, node_path
from executive.session import Session, open_session


@dataclass
class CycleResult:
    """What one run did. ``summary`` is exactly what ``screwdrive run --json`` prints."""

    status: str  # success, failure, time_limit, interrupted
    summary: dict
    run: RunResult
    world: Any  # devices.sim.world.SimWorld on the twin, else None
    journal_path: str
    reached: set[str] = field(default_factory=set)  # paths of every node that ever ticked
    recording: Path | None = None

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
    """Post-tick handler recording every node that ticked (for 'node reached / never reached')."""

    def __init__(self) -> None:
        self.paths: set[str] = set()

    def __call__(self, tree: py_trees.trees.BehaviourTree) -> None:
        for node in tree.root.iterate():
            if node.status != py_trees.common.Status.INVALID:
                self.paths.add(node_path(node))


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
    runner.post_tick.append(reached)
    tracer = None
    if record is not None:
        from executive.tracer import Tracer, TraceSink

        tracer = Tracer(session.tree, session.clock, session.ctx, TraceSink(rrd=Path(record)))
        runner.post_tick.append(tracer)
    if session_hook is not None:
        session_hook(session, runner)
    try:
        session.tree.setup(timeout=15)
        result = runner.run()
    finally:
        session.tree.shutdown()
        if tracer is not None:
            tracer.close()
    report = summary(session, result)
    session.close(result.outcome, result.message)
    return CycleResult(result.outcome, report, result, session.world, session.journal.path, reached.paths,
                       Path(record) if record is not None else None)
