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


def cmd_bench_executors(args: argparse.Namespace) -> int:
    """The same seeded campaign cycles on the local pool and on a local Ray instance with the same
    CPUs: wall time of each, Ray's start-up apart, the overhead per cycle, and whether every
    seeded figure came out the same."""
    import logging
    import os
    import sys

    from screwdrive.executive.cli.studies.common import fail
    from screwdrive.executive.run.session import resolve_tree_path
    from screwdrive.executive.studies import campaign, executors
    from screwdrive.executive.studies.executors import ExecutorError, check_available

    ray_ex = executors.Executor("ray")
    try:
        check_available(ray_ex)
    except ExecutorError as exc:
        return fail(str(exc))
    import ray

    tree = str(resolve_tree_path(args.tree))
    specs = [campaign.CycleSpec(tree, s) for s in range(args.seed, args.seed + args.cycles)]
    stream = None if args.quiet or args.json else sys.stderr
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    local = campaign.cycle_run(specs, args.jobs, "local pool", stream)
    t_local = time.perf_counter() - t0
    t0 = time.perf_counter()
    ours = not ray.is_initialized()  # a caller's instance (a test's) is used as it is
    if ours:
        ray.init(address="local", num_cpus=args.jobs, include_dashboard=False, log_to_driver=False,
                 logging_level=logging.WARNING)
    t_start = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        on_ray = campaign.cycle_run(specs, args.jobs, "ray", stream, executor=ray_ex)
        t_ray = time.perf_counter() - t0
    finally:
        if ours:
            ray.shutdown()
    load1 = os.getloadavg()
    wall_keys = {"wall_s", "station_compute_ms", "station_branch_s", "parallel_saving_s"}
    differ = [f"seed {a['seed']}: {k}" for a, b in zip(local.results, on_ray.results, strict=True)
              for k in sorted(set(a) | set(b)) if k not in wall_keys and a.get(k) != b.get(k)]
    same = not differ
    out = {"tree": args.tree, "cycles": args.cycles, "jobs": args.jobs, "local_s": t_local, "ray_start_s": t_start,
           "ray_s": t_ray, "overhead_per_cycle_ms": 1000 * (t_ray - t_local) / args.cycles,
           "cycle_wall_median_s": statistics.median(r["wall_s"] for r in local.results),
           "same_results": same, "differ": differ[:20], "ray_retried": on_ray.stats.retried, "load_before": load0[0],
           "load_after": load1[0], "cpus": os.cpu_count()}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.cycles} cycles of {args.tree}, {args.jobs} CPUs (load {load0[0]:.1f} before, "
              f"{load1[0]:.1f} after, {os.cpu_count()} cores)")
        print(f"  local pool     {t_local:7.1f} s")
        print(f"  local Ray      {t_ray:7.1f} s  (+ {t_start:.1f} s to start the instance)")
        print(f"  overhead       {out['overhead_per_cycle_ms']:+7.0f} ms per cycle "
              f"(one cycle ~{out['cycle_wall_median_s']:.2f} s wall)")
        print(f"  seeded results {'identical' if same else 'DIFFER: ' + ', '.join(differ[:5])}; "
              f"{on_ray.stats.retried} retried")
    return Exit.OK if same else Exit.FAILED


def add_parser(sub) -> None:
    bench = sub.add_parser("bench", help="benchmarks (render, perception, cycle, trace, executors)",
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

    p = bsub.add_parser("executors", help="a campaign's cycles on the local pool vs a local Ray instance",
                        description="Wall time of the same seeded cycles on --executor local and --executor ray "
                                    "with the same CPUs, the overhead per cycle, and whether the results agree "
                                    "(needs the [cluster] extra).")
    p.add_argument("--tree", default="assembly_object_1")
    p.add_argument("--cycles", type=positive_int, default=200)
    p.add_argument("--seed", type=seed_arg, default=0)
    p.add_argument("--jobs", type=positive_int, default=2, help="processes / Ray CPUs (default 2)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_bench_executors)

    bench_perception.add_parser(bsub)
    bench_trace.add_parser(bsub)
    bench_reliability.add_parser(bsub)  # safety-stop campaign, device fault matrix
