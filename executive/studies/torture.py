"""Crash torture: run a cycle, SIGKILL it at random points, restart with ``--resume``, repeat until
done, then check that nothing was lost and no hole was screwed twice.

    python -m screwdrive.executive.studies.torture --kills 30 --rng 1 --workdir /tmp/torture [--json]

Each run is ``screwdrive run TREE --journal J --sim-state S --resume --no-trace --json`` in a
subprocess (through ``python -m screwdrive.executive.studies.torture child``, which only adds two test aids, both
named for what they are: ``--tick-sleep S`` paces the virtual-time run in wall time so kills land
in every phase, ``--crash-after POINT:N`` SIGKILLs the process right after the N-th journal write
of a kind, i.e. *between the journal write and the next tick*). The parent kills each run after a
seeded random wall delay, reads the kill point's phase from the sim-state (what the twin's devices
were doing at its last save) and the journal (an attempt open = mid-tightening), and after the
last run checks:

- the journal passes SQLite's ``PRAGMA integrity_check`` and its last cycle succeeded;
- the twin counted no double screw (``double_screws == 0``) and every hole that the journal has
  as OK holds exactly one seated screw (one OK tightening in the twin's truth), every other hole
  none;
- every tightening the twin performed is in the journal (its controller result counter), and no
  attempt is left open;
- a hole whose interrupted tightening had no result is flagged ``operator``, never screwed again.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from screwdrive.executive.cli.args import seed as seed_arg

JOURNAL_POINTS = ("start_attempt", "finish_attempt", "resume_cycle")


@dataclass
class Kill:
    run: int
    delay_s: float | None  # wall delay after start (None: a journal crash point)
    point: str  # where it landed: the twin's activity, and journal state
    rc: int | None


@dataclass
class TortureReport:
    tree: str
    seed: int
    rng: int
    kills: list[Kill] = field(default_factory=list)
    runs: int = 0
    final_rc: int | None = None
    final: dict = field(default_factory=dict)
    violations: list[str] = field(default_factory=list)
    holes: dict = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.violations

    def phases(self) -> dict[str, int]:
        return dict(collections.Counter(k.point for k in self.kills))

    def as_dict(self) -> dict:
        d = asdict(self)
        d["phases"] = self.phases()
        d["ok"] = self.ok
        return d


# -- the child: one `screwdrive run` with the two test aids -----------------------------------
def child(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m screwdrive.executive.studies.torture child")
    p.add_argument("--tick-sleep", type=float, default=0.0, help="wall seconds slept per tick (pacing only)")
    p.add_argument("--crash-after", default=None, help="POINT:N, POINT one of " + ", ".join(JOURNAL_POINTS))
    p.add_argument("--kill-at-sim-time", type=float, default=None, metavar="S",
                   help="SIGKILL when the run's virtual clock reaches S (a deterministic kill point)")
    p.add_argument("rest", nargs=argparse.REMAINDER)
    a = p.parse_args(argv)
    rest = a.rest[1:] if a.rest[:1] == ["--"] else a.rest
    if a.tick_sleep > 0:
        from screwdrive.devices.clock import VirtualClock

        original = VirtualClock.sleep_until

        def paced(self, t, _orig=original, _s=a.tick_sleep):
            time.sleep(_s)
            _orig(self, t)

        VirtualClock.sleep_until = paced  # type: ignore[method-assign]  # pacing this child process only
    if a.kill_at_sim_time is not None:
        from screwdrive.devices.clock import VirtualClock

        before_kill = VirtualClock.sleep_until

        def dying(self, t, _orig=before_kill, _at=a.kill_at_sim_time):
            if t >= _at:
                os.kill(os.getpid(), signal.SIGKILL)
            _orig(self, t)

        VirtualClock.sleep_until = dying  # type: ignore[method-assign]  # dies at a virtual time: this child only
    if a.crash_after:
        point, _, n = a.crash_after.partition(":")
        if point not in JOURNAL_POINTS:
            raise SystemExit(f"unknown crash point {point!r}")
        from screwdrive.executive.journal import Journal

        target, count = int(n or 1), [0]
        original_method = getattr(Journal, point)

        def crashing(self, *args, _orig=original_method, **kw):
            out = _orig(self, *args, **kw)  # committed ...
            count[0] += 1
            if count[0] == target:  # ... and the process dies before anything else happens
                os.kill(os.getpid(), signal.SIGKILL)
            return out

        setattr(Journal, point, crashing)
    from screwdrive.executive.cli.main import main

    return main(rest)


# -- the parent -------------------------------------------------------------------------------
def _run_args(tree: str, seed: int, journal: Path, state: Path, out: Path, scenario: str | None) -> list[str]:
    args = ["run", tree, "--seed", str(seed), "--journal", str(journal), "--sim-state", str(state), "--resume",
            "--no-trace", "--json", "--quiet", "--out", str(out)]
    if scenario:
        args += ["--scenario", scenario]
    return args


def _kill_point(journal: Path, state: Path) -> str:
    """Where the kill landed: the twin's activity at its last save; 'attempt open' when the journal
    has a tightening started without a result."""
    try:
        act = json.loads(state.read_text()).get("activity", ["?"])
    except (OSError, ValueError):
        act = ["startup (no state yet)"]
    label = "+".join(a for a in act if a != "safety_stop") or "idle"
    try:
        db = sqlite3.connect(f"file:{journal}?mode=ro", uri=True)
        try:
            open_n = db.execute("SELECT COUNT(*) FROM attempts WHERE state='started'").fetchone()[0]
        finally:
            db.close()
    except sqlite3.DatabaseError:
        open_n = 0
    if open_n and "tightening" not in label:
        label += " (attempt open)"
    return label


def check(journal: Path, state: Path) -> tuple[list[str], dict]:
    """The invariants after the last run: (violations, per-hole facts)."""
    bad: list[str] = []
    db = sqlite3.connect(str(journal))
    try:
        integrity = db.execute("PRAGMA integrity_check").fetchone()[0]
        if integrity != "ok":
            bad.append(f"journal integrity_check: {integrity}")
        cycle = db.execute("SELECT id, status FROM cycles ORDER BY id DESC LIMIT 1").fetchone()
        n_cycles = db.execute("SELECT COUNT(*) FROM cycles").fetchone()[0]
        if n_cycles != 1:
            bad.append(f"{n_cycles} cycles in the journal, expected the one resumed cycle")
        # success, or failure because the policy asks for an operator (checked per hole below)
        if cycle is None or cycle[1] not in ("success", "failure"):
            bad.append(f"last cycle did not finish: {cycle}")
        cid = cycle[0] if cycle else -1
        verdicts = dict(db.execute("SELECT hole_id, status FROM holes WHERE cycle_id=?", (cid,)).fetchall())
        attempts = db.execute("SELECT hole_id, state, result_seq, code FROM attempts WHERE cycle_id=? ORDER BY id",
                              (cid,)).fetchall()
    finally:
        db.close()
    st = json.loads(state.read_text())
    w = st["world"]
    holes = st["holes"]
    screwed = set(w["screwed"])
    if w["stats"]["double_screws"]:
        bad.append(f"twin counted {w['stats']['double_screws']} double screw(s)")
    ok_tightenings = collections.Counter(a["hole"] for a in w["attempts"] if a["ok"])
    facts = {}
    for h in holes:
        v = verdicts.get(h)
        facts[h] = {"journal": v, "seated": h in screwed, "ok_tightenings": ok_tightenings.get(h, 0),
                    "attempts": sum(1 for a in attempts if a[0] == h)}
        if v is None:
            bad.append(f"hole {h}: no verdict in the journal")
        if v == "operator" and not any(a[0] == h and a[1] == "unknown" for a in attempts):
            bad.append(f"hole {h}: flagged for the operator without an interrupted attempt")
        if v == "ok" and (h not in screwed or ok_tightenings.get(h, 0) != 1):
            bad.append(f"hole {h}: journal OK but the twin has {ok_tightenings.get(h, 0)} seated screw(s)")
        if v != "ok" and ok_tightenings.get(h, 0):
            bad.append(f"hole {h}: journal {v} but the twin seated a screw")
        if ok_tightenings.get(h, 0) > 1:
            bad.append(f"hole {h}: screwed {ok_tightenings[h]} times")
    seqs = sorted(a[2] for a in attempts if a[2] is not None)
    n_twin = len(w["attempts"])
    if seqs != list(range(1, n_twin + 1)):
        bad.append(f"journal result counters {seqs} do not cover the twin's {n_twin} tightenings")
    still_open = [a for a in attempts if a[1] == "started"]
    if still_open:
        bad.append(f"{len(still_open)} attempt(s) left open in the journal")
    for a in attempts:
        if a[1] == "unknown" and verdicts.get(a[0]) != "operator":
            bad.append(f"hole {a[0]}: an unknown outcome not flagged for the operator")
    return bad, facts


def torture(tree: str = "assembly_object_1", *, seed: int = 0, kills: int = 12, rng: int = 0,
            workdir: str | Path = "torture", scenario: str | None = None, tick_sleep: float = 0.0,
            journal_points: int = 3, cycle_wall_s: float = 10.0, timeout_s: float = 300.0,
            log=None) -> TortureReport:
    """``kills`` random wall-delay SIGKILLs plus ``journal_points`` kills right after journal writes
    (start_attempt, finish_attempt, set_hole_status in turn, at seeded occurrences), then one run
    to the end; the invariants are checked at the end."""
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    journal, state, out = work / "journal.sqlite", work / "sim-state.json", work / "out"
    for f in (journal, state, Path(f"{journal}-wal"), Path(f"{journal}-shm")):
        f.unlink(missing_ok=True)
    r = random.Random(rng)
    rep = TortureReport(tree, seed, rng)
    t_start = time.perf_counter()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    base = [sys.executable, "-m", "screwdrive.executive.studies.torture", "child", "--tick-sleep", str(tick_sleep)]
    run_args = _run_args(tree, seed, journal, state, out, scenario)
    # The plan: the random kills, with the journal crash points interleaved at seeded places.
    plan: list[tuple[str, object]] = [("wall", None)] * kills
    for i in range(journal_points):
        point = JOURNAL_POINTS[i % len(JOURNAL_POINTS)]
        plan.insert(r.randint(0, len(plan)), ("journal", f"{point}:{r.randint(1, 2)}"))
    mean_gap = cycle_wall_s / max(kills, 1)
    for kind, arg in plan:
        rep.runs += 1
        cmd = base + (["--crash-after", str(arg)] if kind == "journal" else []) + ["--", *run_args]
        mtime0 = state.stat().st_mtime_ns if state.exists() else None
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        delay = None
        if kind == "wall":
            # one in eight during start-up (imports, loading the journal and state), the others
            # after the run took up the state, spread so that the kills cover the cycle
            if r.random() < 0.125:
                delay = r.uniform(0.0, 1.0)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=delay)
            else:
                while proc.poll() is None and (state.stat().st_mtime_ns if state.exists() else None) == mtime0:
                    if time.perf_counter() - t0 > 60:
                        break
                    time.sleep(0.01)
                # a resumed run first redoes the cheap steps (capture, perceive): offset past them
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=r.uniform(0.8, 0.8 + 2.0 * mean_gap))
                delay = time.perf_counter() - t0  # from the start of the process
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
        try:
            outb, err = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            outb, err = proc.communicate()
            rep.violations.append(f"run {rep.runs} hung ({arg or kind})")
        point = _kill_point(journal, state) if proc.returncode == -signal.SIGKILL else "finished"
        if kind == "journal":
            point = f"after journal {str(arg).split(':')[0]} (before the next tick)" if proc.returncode == -9 \
                else "finished"
        rep.kills.append(Kill(rep.runs, None if delay is None else round(delay, 3), point, proc.returncode))
        if log:
            log(f"run {rep.runs}: {kind} {arg or f'{delay:.2f} s'} -> rc {proc.returncode}, {point}")
        if proc.returncode not in (-signal.SIGKILL, 0, 1):
            rep.violations.append(f"run {rep.runs} exited {proc.returncode}: {err.decode(errors='replace')[-400:]}")
            break
        if proc.returncode in (0, 1):  # finished (1: a hole needs the operator; checked below)
            rep.final_rc = proc.returncode
            try:
                rep.final = json.loads(outb.decode().strip().splitlines()[-1])
            except (ValueError, IndexError):
                rep.violations.append("the last run printed no JSON")
            break
    rep.kills = [k for k in rep.kills if k.rc == -signal.SIGKILL]
    # to the end
    while not rep.violations and rep.final_rc is None:
        rep.runs += 1
        done = subprocess.run(base + ["--", *run_args], capture_output=True, env=env, timeout=timeout_s)
        rep.final_rc = done.returncode
        if done.returncode in (0, 1):
            try:
                rep.final = json.loads(done.stdout.decode().strip().splitlines()[-1])
            except (ValueError, IndexError):
                rep.violations.append("the last run printed no JSON")
            break
        rep.violations.append(f"last run exited {done.returncode}: {done.stderr.decode(errors='replace')[-400:]}")
    if not rep.violations:
        bad, facts = check(journal, state)
        rep.violations += bad
        rep.holes = facts
        if rep.final.get("double_screws"):
            rep.violations.append(f"run --json reports double_screws={rep.final['double_screws']}")
    rep.wall_s = round(time.perf_counter() - t_start, 2)
    return rep


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["child"]:
        return child(argv[1:])
    p = argparse.ArgumentParser(prog="python -m screwdrive.executive.studies.torture",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--tree", default="assembly_object_1")
    p.add_argument("--seed", type=seed_arg, default=0, help="the twin's world seed")
    p.add_argument("--scenario", default=None)
    p.add_argument("--kills", type=int, default=30, help="random wall-delay kills")
    p.add_argument("--journal-points", type=int, default=3, help="kills right after a journal write")
    p.add_argument("--rng", type=int, default=0, help="seed of the kill delays")
    p.add_argument("--tick-sleep", type=float, default=0.0)
    p.add_argument("--workdir", default="torture")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    rep = torture(a.tree, seed=a.seed, kills=a.kills, rng=a.rng, workdir=a.workdir, scenario=a.scenario,
                  tick_sleep=a.tick_sleep, journal_points=a.journal_points,
                  log=None if a.json else lambda m: print(m, file=sys.stderr))
    if a.json:
        print(json.dumps(rep.as_dict(), indent=2))
    else:
        print(f"{len(rep.kills)} kills survived over {rep.runs} runs in {rep.wall_s} s; phases: {rep.phases()}")
        for h, f in rep.holes.items():
            print(f"  hole {h}: {f}")
        print("OK: nothing lost, no hole screwed twice" if rep.ok else "VIOLATIONS:\n  " + "\n  ".join(rep.violations))
    return 0 if rep.ok else 1


if __name__ == "__main__":
    sys.exit(main())
