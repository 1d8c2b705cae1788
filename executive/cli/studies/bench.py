"""``screwdrive bench ...``: the benchmarks behind the README's figures (measured, never asserted)."""

from __future__ import annotations

import argparse
import json
import statistics
import time

from screwdrive.executive.cli.args import positive_int
from screwdrive.executive.cli.args import seed as seed_arg
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.studies import bench_perception, bench_reliability, bench_trace


def cmd_bench_render(args: argparse.Namespace) -> int:
    from screwdrive.devices.sim.bench import bench_render

    out = bench_render(repeats=args.repeats)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:<28} {v:.1f}" if isinstance(v, float) else f"{k:<28} {v}")
    return Exit.OK


def cmd_bench_cycle(args: argparse.Namespace) -> int:
    """Wall time of whole simulated cycles, in this process (no tracing)."""
    from screwdrive.executive.run.runner import Runner
    from screwdrive.executive.run.session import open_session

    walls, sims, results = [], [], []
    for i in range(args.cycles):
        session = open_session(args.tree, seed=args.seed + i, journal=":memory:", overrides={"method": args.method})
        session.tree.setup(timeout=15)
        t0 = time.perf_counter()
        result = Runner(session.tree, session.clock, rate_hz=session.rate_hz, max_time_s=900).run()
        walls.append(time.perf_counter() - t0)
        sims.append(result.time_s)
        results.append(result.outcome)
        session.tree.shutdown()
        session.close(result.outcome)
    out = {"tree": args.tree, "method": args.method, "cycles": args.cycles,
           "wall_s_median": statistics.median(walls), "wall_s_max": max(walls),
           "sim_s_median": statistics.median(sims), "outcomes": {o: results.count(o) for o in set(results)}}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.tree} ({args.method}): {args.cycles} cycles, wall median {out['wall_s_median']:.2f} s "
              f"(max {out['wall_s_max']:.2f} s), simulated median {out['sim_s_median']:.1f} s, "
              f"outcomes {out['outcomes']}")
    return Exit.OK


def add_parser(sub) -> None:
    bench = sub.add_parser("bench", help="benchmarks (render, perception, cycle, trace)",
                           description="Measured figures for the README: each prints a table, --json for scripts.")
    bsub = bench.add_subparsers(dest="bench", metavar="BENCH")
    bench.set_defaults(func=lambda args: (bench.print_help(), Exit.INVALID)[1])

    p = bsub.add_parser("render", help="twin render time of an arm and a station image (one core)")
    p.add_argument("--repeats", type=positive_int, default=10)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_render)

    p = bsub.add_parser("cycle", help="wall time of whole simulated cycles")
    p.add_argument("--tree", default="assembly_object_1")
    p.add_argument("--cycles", type=positive_int, default=5)
    p.add_argument("--seed", type=seed_arg, default=1)
    p.add_argument("--method", choices=("default", "paper"), default="default")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_cycle)

    bench_perception.add_parser(bsub)
    bench_trace.add_parser(bsub)
    bench_reliability.add_parser(bsub)  # safety-stop campaign, device fault matrix
