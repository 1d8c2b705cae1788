"""``screwdrive bench reliability``: the README's reliability figures, measured on the twin.

- **safety**: randomized scenarios (one per seed): 1-3 base scanner stops and arm protective
  stops at random times or random moments of a phase (navigating, docking, arm moves,
  tightening, capturing), random durations, and (mostly) an operator acknowledgement where the
  policy needs one. Measured by the twin: motion commanded during a stop, ticks from a stop to
  the halt, screws started during a stop, double screws, and whether the cycle completed after
  clearance (it must, unless the policy asks for an operator and none comes).
- **faults**: the device fault matrix on the twin: every device dropped or slowed at the start
  of every phase it takes part in; the tree must recover or fail with a message naming the
  device, and the journal must hold every tightening the twin performed.

The crash torture figures come from ``python -m screwdrive.executive.studies.torture``; bad-input figures from
``tests/reliability`` (its corpus and the hypothesis runs) — see executive/RELIABILITY_README_SECTION.md.
- **adversarial**: hostile inputs (mutated files, flags, hostile files, images, journals) run as
  real ``screwdrive`` subprocesses under a hang limit; see ``executive/studies/adversarial``.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from dataclasses import dataclass, field

from screwdrive.devices.sim.scenario import Fault, FaultKind, Phase, Scenario, Trigger

TREE = "assembly_object_1"
PHASES: tuple[Phase, ...] = ("navigating", "docking", "arm_moving", "tightening", "capturing")
#: how many times each phase starts in a nominal assembly_object_1 cycle (for occurrences)
PHASE_COUNTS = {"navigating": 1, "docking": 1, "arm_moving": 25, "tightening": 8, "capturing": 3}
STOP_KINDS: tuple[FaultKind, ...] = ("base_safety_stop", "arm_protective_stop")


# -- safety -----------------------------------------------------------------------------------
def safety_scenario(seed: int) -> tuple[Scenario, bool]:
    """A random safety scenario; also whether every stop that needs an operator gets one."""
    r = random.Random(seed)
    faults: list[Fault] = []
    acked_all = True
    for _ in range(r.randint(1, 3)):
        kind = r.choice(STOP_KINDS)
        clear = round(r.uniform(0.3, 8.0), 2)
        if r.random() < 0.25:
            t = round(r.uniform(0.0, 75.0), 2)
            at = Trigger(time=t)
            ack_at = Trigger(time=round(t + clear + r.uniform(0.1, 5.0), 2))
        else:
            phase = r.choice(PHASES)
            occ = r.randint(1, PHASE_COUNTS[phase])
            delay = round(r.uniform(0.0, 1.5), 2)
            at = Trigger(phase=phase, occurrence=occ, delay_s=delay)
            ack_at = Trigger(phase=phase, occurrence=occ, delay_s=round(delay + clear + r.uniform(0.1, 5.0), 2))
        needs_ack = kind == "arm_protective_stop"  # the shipped tree: arm stops need an operator
        require_ack = kind == "base_safety_stop" and r.random() < 0.2
        faults.append(Fault(kind, at=at, clear_after_s=clear, require_ack=require_ack))
        if needs_ack or require_ack:
            if r.random() < 0.9:
                faults.append(Fault("operator_ack", at=ack_at))
            else:
                acked_all = False
    return Scenario(name=f"safety-{seed}", description="randomized safety stops", faults=faults), acked_all


@dataclass
class SafetyRun:
    seed: int
    status: str
    stops_fired: int
    stops_recorded: int
    max_ticks_to_halt: int | None
    motion_during_stop: int
    screws_during_stop: int
    double_screws: int
    operator_expected: bool  # a stop that needs an operator fired and none came
    completed: bool
    holes_ok: int
    phases: list[str] = field(default_factory=list)
    message: str = ""

    @property
    def violations(self) -> list[str]:
        v = []
        if self.motion_during_stop:
            v.append(f"{self.motion_during_stop} motion command(s) during a stop")
        if self.screws_during_stop:
            v.append(f"{self.screws_during_stop} screw(s) started during a stop")
        if self.double_screws:
            v.append(f"{self.double_screws} double screw(s)")
        if self.max_ticks_to_halt is not None and self.max_ticks_to_halt > 1:
            v.append(f"{self.max_ticks_to_halt} ticks from stop to halt")
        if self.stops_recorded < 1 and self.stops_fired:
            v.append("stops fired but none recorded")
        if not self.completed and not self.operator_expected:
            v.append(f"cycle did not complete after clearance: {self.status} — {self.message}")
        return v


def run_safety_seed(seed: int, tree: str = TREE, max_time_s: float = 250.0) -> SafetyRun:
    from screwdrive.executive.testing.harness import run_tree

    scenario, acked_all = safety_scenario(seed)
    res = run_tree(tree, seed=seed, scenario=scenario, max_time_s=max_time_s)
    w = res.twin
    fired = [fs for fs in w.faults if fs.fault.kind in STOP_KINDS and fs.start is not None
             and fs.start <= w.clock.now()]
    need_op = any(fs.fault.kind == "arm_protective_stop" or fs.fault.require_ack for fs in fired)
    halts = [s["ticks_to_halt"] for s in res.safety_stops if s["ticks_to_halt"] is not None]
    holes = res.summary["holes"]
    completed = res.status in ("success", "failure") and all(h["result"] != "pending" for h in holes)
    phases: list[str] = sorted({fs.fault.at.phase or "time" for fs in fired})
    return SafetyRun(seed, res.status, len(fired), len(res.safety_stops), max(halts) if halts else None,
                     w.stats.motion_commands_during_stop, w.stats.screws_started_during_stop, w.stats.double_screws,
                     need_op and not acked_all, completed, sum(h["result"] == "ok" for h in holes), phases,
                     res.run.message)


def safety_campaign(seeds: range | list[int], tree: str = TREE, log=None) -> dict:
    runs = []
    for s in seeds:
        run = run_safety_seed(s, tree)
        runs.append(run)
        if log:
            log(f"seed {s}: {run.status}, {run.stops_fired} stop(s) {run.phases}, halt <= {run.max_ticks_to_halt} "
                f"tick(s), {len(run.violations)} violation(s)")
    violations = {r.seed: r.violations for r in runs if r.violations}
    phases: dict[str, int] = {}
    for r in runs:
        for p in r.phases:
            phases[p] = phases.get(p, 0) + 1
    return {
        "seeds": len(runs), "stops_fired": sum(r.stops_fired for r in runs),
        "stop_triggers": phases,
        "motion_commands_during_stop": sum(r.motion_during_stop for r in runs),
        "screws_started_during_stop": sum(r.screws_during_stop for r in runs),
        "double_screws": sum(r.double_screws for r in runs),
        "max_ticks_to_halt": max((r.max_ticks_to_halt or 0) for r in runs) if runs else None,
        "completed": sum(r.completed for r in runs),
        "waiting_for_operator_by_policy": sum((not r.completed) and r.operator_expected for r in runs),
        "all_holes_ok": sum(r.holes_ok == 8 for r in runs),
        "violations": violations,
    }


# -- device fault matrix ----------------------------------------------------------------------
#: the phases each device takes part in (a fault is injected at the start of each)
DEVICE_PHASES: dict[str, tuple[Phase, ...]] = {
    "base": ("navigating", "docking"),
    "arm": ("arm_moving", "capturing", "tightening"),
    "screwdriver": ("tightening",),
    "arm_camera": ("capturing",),
    "workstation": ("capturing",),
}


@dataclass
class FaultCase:
    device: str
    kind: FaultKind  # device_drop (disconnect), device_slow (slow reply)
    phase: Phase
    clear_after_s: float | None
    status: str = ""
    message: str = ""
    fired: bool = False
    problems: list[str] = field(default_factory=list)


def fault_cases(full: bool = True) -> list[FaultCase]:
    cases = []
    for dev, phases in DEVICE_PHASES.items():
        for ph in phases:
            cases.append(FaultCase(dev, "device_drop", ph, None))  # permanent: the tree must fail, naming it
            if full:
                cases.append(FaultCase(dev, "device_drop", ph, 3.0))  # transient: recover (retry) or fail clearly
                cases.append(FaultCase(dev, "device_slow", ph, None))  # slow replies: finish, slower
    return cases


def _names_device(message: str, device: str) -> bool:
    m = message.lower()
    aliases = {"arm_camera": ("arm_camera", "arm camera", "camera"), "workstation": ("workstation", "c1", "c2"),
               "base": ("base", "mir"), "arm": ("arm", "ur"), "screwdriver": ("screwdriver", "kolver")}
    return any(a in m for a in aliases[device])


def run_fault_case(case: FaultCase, tree: str = TREE, seed: int = 0) -> FaultCase:
    import sqlite3
    import tempfile
    from pathlib import Path

    from screwdrive.executive.testing.harness import run_tree

    occ = 2 if case.phase == "tightening" else 1
    f = Fault(case.kind, at=Trigger(phase=case.phase, occurrence=occ, delay_s=0.05), device=case.device,
              clear_after_s=case.clear_after_s, factor=3.0 if case.kind == "device_slow" else 1.0)
    with tempfile.TemporaryDirectory() as tmp:
        jpath = Path(tmp) / "j.sqlite"
        res = run_tree(tree, seed=seed, scenario=Scenario(name="fault", faults=[f]), journal=jpath, max_time_s=200)
        w = res.twin
        case.fired = any(fs.start is not None for fs in w.faults)
        case.status, case.message = res.status, res.run.message
        db = sqlite3.connect(str(jpath))
        try:
            seqs = sorted(r[0] for r in db.execute("SELECT result_seq FROM attempts WHERE result_seq IS NOT NULL"))
            open_n = db.execute("SELECT COUNT(*) FROM attempts WHERE state='started'").fetchone()[0]
            integrity = db.execute("PRAGMA integrity_check").fetchone()[0]
            why = "; ".join(f"{h}: {m}" for h, m in
                            db.execute("SELECT hole_id, message FROM holes WHERE message != ''"))
        finally:
            db.close()
    p = case.problems
    if integrity != "ok":
        p.append(f"journal integrity: {integrity}")
    if seqs != list(range(1, len(w.attempts) + 1)):
        p.append(f"journal results {seqs} do not cover the twin's {len(w.attempts)} tightening(s)")
    if w.stats.double_screws:
        p.append(f"{w.stats.double_screws} double screw(s)")
    if res.status == "failure":  # the run's message, or the failed holes' messages in the journal
        case.message = res.run.message + (f" [{why}]" if why else "")
        if not _names_device(case.message, case.device):
            p.append(f"failure message does not name {case.device}: {case.message!r}")
    # fail-safe policy: a base or arm whose safety state cannot be read holds the cell in a safety
    # stop (source '<device>_unreachable') until it answers again
    held = res.status == "time_limit" and any(s["source"] == f"{case.device}_unreachable"
                                              for s in res.safety_stops)
    if held:
        case.status, case.message = "held", f"safety hold: {case.device}_unreachable"
    elif res.status not in ("success", "failure"):
        p.append(f"neither recovered nor failed: {res.status} ({res.run.message})")
    if case.kind == "device_slow" and res.status != "success":
        p.append(f"a slow {case.device} made the cycle fail: {res.run.message}")
    if open_n and res.status == "success":
        p.append(f"{open_n} attempt(s) left open after a successful cycle")
    return case


def fault_matrix(full: bool = True, log=None) -> dict:
    cases = []
    for c in fault_cases(full):
        run_fault_case(c)
        cases.append(c)
        if log:
            log(f"{c.device:<12} {c.kind:<12} {c.phase:<11} clear={c.clear_after_s}: {c.status} — {c.message[:90]}"
                + (f"  PROBLEMS: {c.problems}" if c.problems else ""))
    return {"cases": len(cases), "fired": sum(c.fired for c in cases),
            "recovered": sum(c.status == "success" for c in cases),
            "failed_naming_device": sum(c.status == "failure" and not c.problems for c in cases),
            "held_fail_safe": sum(c.status == "held" for c in cases),
            "problems": {f"{c.device}/{c.kind}/{c.phase}/{c.clear_after_s}": c.problems for c in cases if c.problems}}


# -- CLI --------------------------------------------------------------------------------------
def cmd_bench_reliability(args: argparse.Namespace) -> int:
    if args.what == "adversarial":  # its own report: a table of outcome kinds per input category
        from screwdrive.executive.studies.adversarial.run import cmd_adversarial

        return cmd_adversarial(args)
    log = None if args.json else (lambda m: print(m, file=sys.stderr))
    out: dict = {}
    t0 = time.perf_counter()
    if args.what in ("safety", "all"):
        out["safety"] = safety_campaign(range(args.first_seed, args.first_seed + args.seeds), log=log)
    if args.what in ("faults", "all"):
        out["faults"] = fault_matrix(full=True, log=log)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out, indent=None if args.json else 2))
    bad = bool(out.get("safety", {}).get("violations")) or bool(out.get("faults", {}).get("problems"))
    return 1 if bad else 0


def add_parser(bench_subparsers) -> None:
    from screwdrive.executive.cli.args import positive_float, positive_int

    p = bench_subparsers.add_parser("reliability", help="safety-stop campaign and device fault matrix on the twin",
                                    description=__doc__.split("\n\n")[0])
    p.add_argument("what", nargs="?", choices=("safety", "faults", "all", "adversarial"), default="all",
                   help="all = safety + faults; adversarial: hostile inputs against the command line "
                        "(executive/studies/adversarial)")
    p.add_argument("--seeds", type=int, default=300, help="safety scenarios (one cycle each, ~1 s)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    adv = p.add_argument_group("adversarial")
    adv.add_argument("--cases", type=positive_int, default=10, help="cases per input category (default 10)")
    adv.add_argument("--seed", type=int, default=0, help="seed of the case generators (default 0)")
    adv.add_argument("--timeout", type=positive_float, default=60.0, metavar="S",
                     help="hang limit of each command, wall seconds; killed beyond it (default 60)")
    adv.add_argument("--jobs", type=positive_int, default=1, help="commands run at once (default 1)")
    adv.add_argument("--keep", metavar="DIR", help="write the cases into DIR (a new folder) and keep them")
    p.set_defaults(func=cmd_bench_reliability)
