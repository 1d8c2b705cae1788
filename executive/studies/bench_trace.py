"""``screwdrive bench trace``: what tracing costs, measured in one process.

Runs the same tree (on the twin, virtual clock) alternately without and with the tracer writing a
recording, and prints the median tick time both ways, the time tracing adds per tick and the
recording's size per simulated cycle. Targets: < 1 ms added per tick, < 5 MB per cycle.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from screwdrive.executive.cli.args import seed as seed_arg
from screwdrive.trees import trees_root

DEFAULT_TREES = ("assembly_object_1", "demo")


def default_tree() -> str:
    for name in DEFAULT_TREES:
        if (trees_root() / f"{name}.yaml").is_file():
            return name
    return "demo"


def _one_run(tree: str, traced: bool, rrd: Path, seed: int, max_ticks: int) -> dict:
    from screwdrive.executive.run.runner import Runner
    from screwdrive.executive.run.session import open_session

    session = open_session(tree, seed=seed)
    runner = Runner(session.tree, session.clock, rate_hz=session.rate_hz)
    tracer = None
    if traced:
        from screwdrive.executive.trace.tracer import Tracer, TraceSink

        tracer = Tracer(session.tree, session.clock, session.ctx, TraceSink(rrd=rrd))  # subscribes itself
    times: list[float] = []
    t0 = [0.0]

    def pre(tree) -> None:
        t0[0] = time.perf_counter()

    def post(tree) -> None:
        times.append(time.perf_counter() - t0[0])
        if len(times) >= max_ticks:
            runner.stop.request("SIGINT")  # a bound on runaway trees; the outcome says so

    session.tree.add_pre_tick_handler(pre)
    runner.post_tick.append(post)  # post-tick handlers run after the observer: a tick's time includes tracing
    session.tree.setup(timeout=15.0)
    try:
        result = runner.run()
    finally:
        session.tree.shutdown()
        if tracer is not None:
            tracer.close()
    return {"times": times, "outcome": result.outcome, "ticks": result.ticks, "sim_s": result.time_s,
            "bytes": rrd.stat().st_size if traced and rrd.exists() else 0}


def measure(tree: str, repeats: int = 3, seed: int = 0, max_ticks: int = 100_000, keep: Path | None = None) -> dict:
    """Alternate untraced and traced runs ``repeats`` times; medians over every tick of each kind."""
    plain: list[float] = []
    traced: list[float] = []
    sizes, ticks, outcomes = [], [], set()
    with tempfile.TemporaryDirectory(prefix="screwdrive-bench-") as tmp:
        for i in range(repeats):
            a = _one_run(tree, False, Path(tmp) / "none.rrd", seed, max_ticks)
            rrd = (keep if keep and i == repeats - 1 else Path(tmp) / f"trace{i}.rrd")
            b = _one_run(tree, True, rrd, seed, max_ticks)
            plain += a["times"]
            traced += b["times"]
            sizes.append(b["bytes"])
            ticks.append(b["ticks"])
            outcomes |= {a["outcome"], b["outcome"]}
    med_plain = statistics.median(plain) * 1e3
    med_traced = statistics.median(traced) * 1e3
    return {
        "tree": tree, "repeats": repeats, "ticks_per_cycle": ticks[-1], "outcomes": sorted(outcomes),
        "median_tick_ms_untraced": round(med_plain, 4), "median_tick_ms_traced": round(med_traced, 4),
        "added_ms_per_tick": round(med_traced - med_plain, 4),
        "p90_tick_ms_traced": round(statistics.quantiles(traced, n=10)[-1] * 1e3, 4) if len(traced) > 10 else None,
        "bytes_per_cycle": int(statistics.median(sizes)),
        "mb_per_cycle": round(statistics.median(sizes) / 1e6, 3),
        "targets_met": (med_traced - med_plain) < 1.0 and statistics.median(sizes) < 5e6,
    }


def cmd_bench_trace(args: argparse.Namespace) -> int:
    res = measure(args.tree or default_tree(), repeats=args.repeats, seed=args.seed, max_ticks=args.max_ticks,
                  keep=args.keep)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"tree {res['tree']}: {res['ticks_per_cycle']} ticks per cycle, {res['repeats']} runs each way "
              f"({', '.join(res['outcomes'])})")
        print(f"  median tick without tracing  {res['median_tick_ms_untraced']:8.3f} ms")
        print(f"  median tick with tracing     {res['median_tick_ms_traced']:8.3f} ms")
        print(f"  added per tick               {res['added_ms_per_tick']:8.3f} ms   (target < 1 ms)")
        print(f"  recording per cycle          {res['mb_per_cycle']:8.3f} MB   (target < 5 MB)")
    return 0 if res["targets_met"] else 1


def add_parser(bench_subparsers) -> argparse.ArgumentParser:
    """Registers ``bench trace`` on the ``screwdrive bench`` sub-subparsers."""
    p = bench_subparsers.add_parser("trace", help="tracing overhead: tick time with and without, MB per cycle",
                                    description=__doc__.split("\n\n")[1],
                                    formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tree", help=f"tree to run (default: {' if present, else '.join(DEFAULT_TREES)})")
    p.add_argument("--repeats", type=int, default=3, help="runs each way, alternating (default 3)")
    p.add_argument("--seed", type=seed_arg, default=0)
    p.add_argument("--max-ticks", type=int, default=100_000, help="stop a run after this many ticks")
    p.add_argument("--keep", type=Path, metavar="RRD", help="keep the last traced run's recording here")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=cmd_bench_trace)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="screwdrive bench")
    add_parser(parser.add_subparsers(dest="bench", required=True))
    args = parser.parse_args(["trace", *(argv if argv is not None else sys.argv[1:])])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
