"""Running the cases, the report, its table, and the ``bench reliability adversarial`` command.

Each step is a fresh interpreter in its own session (so a hang is killed with every child it
started) under a memory cap (so an unbounded read of /dev/zero or a decompression bomb fails in
the child instead of starving the machine), with SCREWDRIVE_DEBUG unset (a traceback on stderr is
then always a finding).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

from screwdrive.executive.studies.adversarial import hostile, specs
from screwdrive.executive.studies.adversarial.outcome import KINDS, Case, CaseResult, Outcome, Step, classify

Generator = Callable[[random.Random, Path, int], list[Case]]
CATEGORIES: dict[str, Generator] = {
    "tree": specs.tree_cases,
    "part": specs.part_cases,
    "cell": specs.cell_cases,
    "scenario": specs.scenario_cases,
    "flags": hostile.flag_cases,
    "hostile": hostile.hostile_cases,
    "image": hostile.image_cases,
    "journal": hostile.journal_cases,
}
MEMORY_CAP_BYTES = 6 * 1024**3
EXAMPLES = 8


#: sets the cap, then becomes the step's command (a preexec_fn is unsafe with the worker threads)
_CAPPED = ("import os, resource, sys; resource.setrlimit(resource.RLIMIT_AS, ({0}, {0})); "
           "os.execv(sys.argv[1], sys.argv[1:])")


def capped(argv: tuple[str, ...], cap: int = MEMORY_CAP_BYTES) -> tuple[str, ...]:
    """``argv`` run under an address-space cap of ``cap`` bytes."""
    return (sys.executable, "-c", _CAPPED.format(cap), *argv)


def run_step(step: Step, timeout_s: float, cwd: Path) -> Outcome:
    """Run one step to its end or to the hang limit (then kill its whole session) and classify it."""
    env = {k: v for k, v in os.environ.items() if k != "SCREWDRIVE_DEBUG"}
    env.setdefault("OMP_NUM_THREADS", "1")  # the machine's cores are shared
    t0 = time.perf_counter()
    proc = subprocess.Popen(capped(step.argv), cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
        code: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):  # it ended just now
            os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        code = None
    res = classify(code, out.decode("utf-8", "replace"), err.decode("utf-8", "replace"), step.accept,
                   step.check_double_screws)
    return Outcome(res.kind, res.returncode, res.reason, res.error_line[:300], res.double_screws,
                   round(time.perf_counter() - t0, 2), step.display)


def run_case(case: Case, timeout_s: float, cwd: Path) -> CaseResult:
    return CaseResult(case, tuple(run_step(s, timeout_s, cwd) for s in case.steps))


@dataclass(frozen=True)
class CategoryCounts:
    category: str
    cases: int
    clean: int
    traceback: int
    internal: int
    hang: int
    wrong: int
    double_screws: int


@dataclass(frozen=True)
class Report:
    seed: int
    cases_per_category: int
    timeout_s: float
    wall_s: float
    results: tuple[CaseResult, ...]

    def counts(self) -> list[CategoryCounts]:
        rows = []
        for cat in dict.fromkeys(r.case.category for r in self.results):
            rs = [r for r in self.results if r.case.category == cat]
            n = {k: sum(r.worst.kind == k for r in rs) for k in KINDS}
            rows.append(CategoryCounts(cat, len(rs), n["clean"], n["traceback"], n["internal"], n["hang"],
                                       n["wrong"], sum(r.double_screws for r in rs)))
        return rows

    def non_clean(self) -> list[CaseResult]:
        return [r for r in self.results if r.worst.kind != "clean"]

    def to_json(self) -> dict:
        return {
            "seed": self.seed, "cases_per_category": self.cases_per_category, "timeout_s": self.timeout_s,
            "wall_s": self.wall_s, "categories": [asdict(c) for c in self.counts()],
            "cases": [{"category": r.case.category, "name": r.case.name, "outcome": r.worst.kind,
                       "steps": [{**asdict(o), "accept": sorted(s.accept)} for o, s in zip(r.outcomes, r.case.steps,
                                                                                            strict=True)]}
                      for r in self.results],
        }

    def table(self, examples: int = EXAMPLES) -> str:
        head = ("category", "cases", "clean", "tracebacks", "internal errors", f"hangs (> {self.timeout_s:g} s)",
                "wrong", "double screws")
        rows = [(c.category, c.cases, c.clean, c.traceback, c.internal, c.hang, c.wrong, c.double_screws)
                for c in self.counts()]
        total = ("total", *(sum(int(r[i]) for r in rows) for i in range(1, len(head))))
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in (*rows, total)]
        bad = self.non_clean()
        if bad:
            lines += ["", f"worst examples (first {min(examples, len(bad))} of {len(bad)} non-clean cases):"]
            for r in bad[:examples]:
                o = r.worst
                lines.append(f"- [{r.case.category}] {o.kind}: {r.case.name} — {o.reason}")
                lines.append(f"    $ {o.command}")
                if o.error_line:
                    lines.append(f"    {o.error_line}")
        return "\n".join(lines)


def generate(seed: int, n: int, work: Path, categories: tuple[str, ...] = tuple(CATEGORIES),
             timeout_s: float = 60.0) -> list[Case]:
    """Every category's cases; each category has its own seeded generator, so adding a category
    does not change another's cases."""
    cases: list[Case] = []
    for i, cat in enumerate(categories):
        r = random.Random(f"{seed}:{cat}:{i}")
        if cat == "journal":
            cases += hostile.journal_cases(r, work, n, timeout_s)
        else:
            cases += CATEGORIES[cat](r, work, n)
    return cases


def run_adversarial(cases: int = 10, seed: int = 0, timeout_s: float = 60.0, jobs: int = 1,
                    categories: tuple[str, ...] = tuple(CATEGORIES), work: Path | None = None,
                    extra: tuple[Case, ...] = (), log: Callable[[str], None] | None = None) -> Report:
    """Generate and run the cases; ``extra`` are run too (the tests' deliberately broken ones)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="screwdrive-adversarial-") as tmp:
        root = work or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        all_cases = [*generate(seed, cases, root, categories, timeout_s), *extra]

        def one(case: Case) -> CaseResult:
            res = run_case(case, timeout_s, root)
            if log:
                w = res.worst
                log(f"[{case.category}] {w.kind:<9} {case.name[:90]}" + (f" — {w.reason}" if w.kind != "clean" else ""))
            return res

        with ThreadPoolExecutor(max_workers=jobs) as pool:
            results = tuple(pool.map(one, all_cases))
        # the sandboxes hold read-only files and directories: make them removable
        for p in root.rglob("*"):
            if p.is_file() and not p.is_symlink():
                p.chmod(0o644)
    return Report(seed, cases, timeout_s, round(time.perf_counter() - t0, 1), results)


def cmd_adversarial(args: argparse.Namespace) -> int:
    """``bench reliability adversarial``: print the table (or ``--json``); exit 1 if any case is
    not clean (a finding), 0 otherwise."""
    log = None if args.json else (lambda m: print(m, file=sys.stderr, flush=True))
    work = Path(args.keep) if args.keep else None
    report = run_adversarial(args.cases, args.seed, args.timeout, args.jobs, work=work, log=log)
    if args.json:
        print(json.dumps(report.to_json()))
    else:
        print(f"adversarial run: seed {report.seed}, {report.cases_per_category} case(s) per category, "
              f"hang limit {report.timeout_s:g} s, {report.wall_s:.0f} s wall")
        print(report.table())
    return 1 if report.non_clean() else 0
