"""``screwdrive run FILE``: tick a tree on a cell (the twin by default) until it finishes."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap

from screwdrive.executive.cli.args import add_set, overrides, positive_float, tick_rate
from screwdrive.executive.cli.args import seed as seed_arg
from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.cli.trace_options import add_trace_arguments
from screwdrive.executive.panel.bind import bind_arg, token_arg


def run(args: argparse.Namespace) -> int:
    from screwdrive.executive.run.console_ack import console_channel
    from screwdrive.executive.run.progress import Progress
    from screwdrive.executive.run.report import hole_table, summary
    from screwdrive.executive.run.runner import Runner, halt_on_signals
    from screwdrive.executive.run.session import open_session

    session = open_session(args.file, cell=args.cell, seed=args.seed, overrides=overrides(args.set),
                           rate_hz=args.rate, scenario=args.scenario, journal=args.journal,
                           resume=args.resume, out_dir=args.out, sim_state=args.sim_state,
                           force=args.force)
    runner = Runner(session.tree, session.clock, rate_hz=session.rate_hz, max_time_s=args.max_time)
    console = console_channel(session.clock)
    if console is not None:  # a person at this terminal can acknowledge a stop with Enter
        name, ack = console
        session.cell.operator_channels.append((name, ack.acknowledged))
    if not args.quiet:
        runner.subscribe(Progress(session.clock))
        session.on_connect_wait = lambda words: print(f"connecting: {words}", file=sys.stderr, flush=True)
        if session.resumed:
            print(f"resuming cycle #{session.journal.cycle_id} from {session.journal.path}", file=sys.stderr)
    panel = None
    if args.panel is not None:  # the operator panel: pause, abort, acknowledge, hole decisions, over HTTP
        from screwdrive.executive.panel.launch import open_panel

        try:
            panel = open_panel(session, runner, args.panel, args.panel_token, args.panel_speed)
        except BaseException:
            session.close("failed", "the operator panel could not start")
            raise
    from screwdrive.executive.trace.tracer import tracer_from_args  # imports rerun: only when running

    tracer = tracer_from_args(args, session, out_dir=session.out_dir)  # subscribes itself to the tick observer
    try:
        with halt_on_signals(runner.stop):
            result = session.execute(runner, setup_timeout=args.setup_timeout)
        if panel is not None:
            panel.finish(result.outcome, result.message)
    except Exception as exc:  # the devices are stopped by then; the cycle must not stay 'running'
        session.close("failed", f"internal error: {type(exc).__name__}: {exc}")
        raise
    finally:
        if tracer is not None:
            tracer.close()
        if panel is not None:  # after the page has read how the run ended
            panel.close()
    report = summary(session, result)
    session.close(result.outcome, result.message)
    if args.json:
        print(json.dumps(report))
    else:
        if report["holes"] and session.variant.variant != "demo":
            print(hole_table(report["holes"]))
        stops = report["safety_stops"]
        if stops:
            print(f"safety stops: {len(stops)} ("
                  + ", ".join(f"{s['source']} at {s['started_at']:.1f} s" for s in stops) + ")")
        print(f"{session.variant.variant}: {result.outcome} after {result.time_s:.2f} s {report['clock']} time, "
              f"{result.ticks} ticks ({result.wall_s:.2f} s wall) — {result.message}")
        print(f"journal: {session.journal.path}")
        if tracer is not None and tracer.sink.rrd is not None:
            print(f"recording: {tracer.sink.rrd} (open with: rerun {tracer.sink.rrd})")
    if result.outcome == "interrupted":
        print(f"screwdrive: {result.message}; running behaviours were stopped", file=sys.stderr)
    return Exit.for_run(result)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a tree on a cell (the twin by default)",
                       description=textwrap.dedent("""\
                           Tick a tree until its root succeeds or fails, the time limit, or Ctrl-C/SIGTERM
                           (which stops every running behaviour and its devices). Progress goes to stderr.
                           FILE is a path or the name of a shipped tree (e.g. assembly_object_1)."""),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE")
    p.add_argument("--cell", metavar="CELL", help="cell file (default: the tree's `cell:` or trees/cells/sim.yaml)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the twin's world (default 0)")
    add_set(p)
    p.add_argument("--max-time", type=positive_float, metavar="S", help="stop after S seconds of run time (exit 1)")
    p.add_argument("--rate", type=tick_rate, metavar="HZ", help="tick rate (default: the cell's tick_hz, else 20)")
    p.add_argument("--scenario", metavar="FILE",
                   help="twin scenario: placement, noise overrides, faults (a path, or a name in trees/scenarios/)")
    p.add_argument("--journal", metavar="PATH", help="journal (SQLite) to record into (default: OUT/journal.sqlite)")
    p.add_argument("--resume", action="store_true",
                   help="take up the journal's last unfinished cycle of this variant (finished holes are skipped)")
    p.add_argument("--force", action="store_true",
                   help="with --resume: take the cycle up even when another cell recorded it (another cell "
                        "file, device configuration or twin world; refused without --force)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: runs/<variant>-<time>-s<seed>)")
    p.add_argument("--sim-state", metavar="PATH",
                   help="twin only: keep the twin's physical state (screws, poses, controller result) in PATH, "
                        "loaded at start when it exists, saved on every change; with --resume, survives a crash")
    p.add_argument("--json", action="store_true", help="print one JSON object at the end")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--setup-timeout", type=positive_float, default=15.0, metavar="S",
                   help="time allowed for behaviours' setup (device connections), wall seconds")
    p.add_argument("--panel", type=bind_arg, metavar="[HOST:]PORT",
                   help="serve the operator panel (a web page: state, pause/resume, abort, acknowledge, hole "
                        "decisions) on loopback, or on HOST with a token; needs the [panel] extra")
    p.add_argument("--panel-token", type=token_arg, metavar="TOKEN",
                   help="the token every panel request must carry (default: none on loopback, else generated "
                        "and printed)")
    p.add_argument("--panel-speed", type=positive_float, default=1.0, metavar="X",
                   help="with --panel on the twin: virtual seconds per wall second, so a person can follow "
                        "(default 1)")
    add_trace_arguments(p)
    p.set_defaults(func=run)

