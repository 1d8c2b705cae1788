"""``screwdrive``: check, show and run variant trees; list node types.

Exit status everywhere: 0 success, 1 the tree (or the work) failed, 2 invalid input,
128+N halted by signal N (130 for Ctrl-C). Errors are one line each, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import textwrap
from collections.abc import Sequence

import py_trees
from screwdrive.behaviours import keys
from screwdrive.devices.sim.state import SimStateError
from screwdrive.executive.cli.cell import doctor as doctor_cli
from screwdrive.executive.cli.cell import emulate as emulate_cli
from screwdrive.executive.cli.cell import journal as journal_cli
from screwdrive.executive.cli.cell import station as station_cli
from screwdrive.executive.cli.studies import bench as bench_cli
from screwdrive.executive.cli.studies import campaign as campaign_cli
from screwdrive.executive.cli.trace_options import add_trace_arguments
from screwdrive.executive.cli.trees import test as matrix_cli
from screwdrive.executive.cli.vision import label as label_cli
from screwdrive.executive.cli.vision import perceive as perceive_cli
from screwdrive.executive.journal import JournalError
from screwdrive.executive.run.report import hole_table, summary
from screwdrive.executive.run.runner import Runner, halt_on_signals
from screwdrive.executive.run.session import compile_only, open_session, resolve_tree_path
from screwdrive.executive.tree.catalogue import default_registry
from screwdrive.executive.tree.loader import load_variant, parse_override
from screwdrive.spec.schema import SpecError, schema_rows

EXIT_OK, EXIT_FAILED, EXIT_INVALID = 0, 1, 2


class UsageError(Exception):
    """A command-line argument that cannot be used (exit 2)."""


def _err(message: str) -> None:
    print(message, file=sys.stderr)


def _overrides(pairs: Sequence[str] | None) -> dict:
    out = {}
    for text in pairs or ():
        try:
            name, value = parse_override(text)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        out[name] = value
    return out


# -- validate ---------------------------------------------------------------------------------
def cmd_validate(args: argparse.Namespace) -> int:
    status = EXIT_OK
    registry = default_registry()
    for f in args.files:
        try:
            v = load_variant(resolve_tree_path(f), _overrides(args.set), registry)
        except SpecError as exc:
            _err(str(exc))
            _err(f"{f}: {len(exc.problems)} error{'s' if len(exc.problems) != 1 else ''}")
            status = EXIT_INVALID
            continue
        print(f"{f}: ok — variant {v.variant}, {v.node_count} nodes, {len(v.files)} file(s)")
    return status


# -- show -------------------------------------------------------------------------------------
def cmd_show(args: argparse.Namespace) -> int:
    variant, tree = compile_only(args.file, overrides=_overrides(args.set))
    if args.dot:
        print(py_trees.display.dot_tree(tree.root).to_string())
    else:
        print(f"variant {variant.variant} ({variant.path})")
        print(py_trees.display.unicode_tree(tree.root))
    return EXIT_OK


# -- nodes ------------------------------------------------------------------------------------
def cmd_nodes(args: argparse.Namespace) -> int:
    specs = default_registry().specs()
    if args.json:
        print(json.dumps([{
            "name": s.name, "kind": s.kind, "category": s.category, "doc": s.doc,
            "parameters": [{"name": n, "type": t, "default": d} for n, t, d in schema_rows(s.params)],
            "reads": list(s.reads), "writes": list(s.writes)} for s in specs], indent=2))
        return EXIT_OK
    for kind in ("composite", "decorator", "leaf"):
        group = [s for s in specs if s.kind == kind]
        if not group:
            continue
        print(f"{kind}s:")
        for s in group:
            print(f"  {s.name:<22} {s.doc}")
            for n, t, d in schema_rows(s.params):
                print(f"      {n:<20} {t:<28} {'default ' + d if d != '(required)' else 'required'}")
            if s.reads:
                print(f"      reads  {', '.join(s.reads)}")
            if s.writes:
                print(f"      writes {', '.join(s.writes)}")
        print()
    return EXIT_OK


# -- run --------------------------------------------------------------------------------------
class Progress:
    """Prints a line to stderr whenever a step starts running or fails, so a person can follow the
    run: clock time, the step, the phase (hole k of n) and the step's own words."""

    def __init__(self, clock, stream=sys.stderr) -> None:
        self.clock, self.stream = clock, stream
        self._running: set[int] = set()
        self._failed: set[int] = set()

    def __call__(self, tree: py_trees.trees.BehaviourTree) -> None:
        phase = py_trees.blackboard.Blackboard.storage.get(keys.PHASE)
        where = f" [{phase}]" if phase else ""
        running, failed = set(), set()
        for node in tree.root.iterate():
            if node.children:
                continue
            if node.status == py_trees.common.Status.RUNNING:
                running.add(id(node))
                if id(node) not in self._running:
                    self._line("RUNNING", node, where)
            elif node.status == py_trees.common.Status.FAILURE and node.name != "Safety stop?":
                failed.add(id(node))
                if id(node) not in self._failed:
                    self._line("FAILURE", node, where)
        self._running, self._failed = running, failed

    def _line(self, status: str, node, where: str) -> None:
        msg = f" — {node.feedback_message}" if node.feedback_message else ""
        print(f"[{self.clock.now():8.2f} s] {status:<8} {node.name}{where}{msg}", file=self.stream)


def cmd_run(args: argparse.Namespace) -> int:
    try:
        session = open_session(args.file, cell=args.cell, seed=args.seed, overrides=_overrides(args.set),
                               rate_hz=args.rate, scenario=args.scenario, journal=args.journal,
                               resume=args.resume, out_dir=args.out,
                               sim_state=args.sim_state)  # issue 9: --sim-state
    except (JournalError, SimStateError) as exc:
        _err(f"screwdrive: {exc}")
        return EXIT_INVALID
    runner = Runner(session.tree, session.clock, rate_hz=session.rate_hz, max_time_s=args.max_time)
    if not args.quiet:
        runner.post_tick.append(Progress(session.clock))
        if session.resumed:
            _err(f"resuming cycle #{session.journal.cycle_id} from {session.journal.path}")
    from screwdrive.executive.trace.tracer import tracer_from_args

    tracer = tracer_from_args(args, session, out_dir=session.out_dir)
    if tracer is not None:
        runner.post_tick.append(tracer)
    try:
        with halt_on_signals(runner.stop):
            result = session.execute(runner, setup_timeout=args.setup_timeout)
    finally:
        if tracer is not None:
            tracer.close()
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
        _err(f"screwdrive: {result.message}; running behaviours were stopped")
    return result.exit_code


# -- parser -----------------------------------------------------------------------------------
def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a top-level tree parameter (repeatable); VALUE is read as YAML")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="screwdrive",
        description="Behaviour-tree executive for vision-guided mobile screwdriving. Trees are YAML files, "
                    "one per product variant; the default cell is the digital twin (trees/cells/sim.yaml).",
        epilog="exit status: 0 success, 1 failed, 2 invalid input, 128+N halted by signal N",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("validate", help="check tree files without running them",
                       description="Check tree files (and their includes): syntax, node types, parameters, "
                                   "children. Every error as path:line:col; exit 2 if any.")
    p.add_argument("files", nargs="+", metavar="FILE")
    _add_set(p)
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("show", help="print the compiled tree",
                       description="Compile a tree file and print it as py_trees renders it.")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--dot", action="store_true", help="print Graphviz dot instead of the unicode tree")
    p.add_argument("--cell", metavar="CELL", help="cell file (default: the tree's `cell:` or the twin)")
    _add_set(p)
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("nodes", help="list node types with their parameters",
                       description="Every node type a tree file may use, with its parameters (type, default), "
                                   "blackboard keys and a one-line description.")
    p.add_argument("--json", action="store_true", help="machine-readable list")
    p.set_defaults(func=cmd_nodes)

    p = sub.add_parser("run", help="run a tree on a cell (the twin by default)",
                       description=textwrap.dedent("""\
                           Tick a tree until its root succeeds or fails, the time limit, or Ctrl-C/SIGTERM
                           (which stops every running behaviour and its devices). Progress goes to stderr.
                           FILE is a path or the name of a shipped tree (e.g. assembly_object_1)."""),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE")
    p.add_argument("--cell", metavar="CELL", help="cell file (default: the tree's `cell:` or trees/cells/sim.yaml)")
    p.add_argument("--seed", type=int, default=0, help="seed of the twin's world (default 0)")
    _add_set(p)
    p.add_argument("--max-time", type=float, metavar="S", help="stop after S seconds of run time (exit 1)")
    p.add_argument("--rate", type=float, metavar="HZ", help="tick rate (default: the cell's tick_hz, else 20)")
    p.add_argument("--scenario", metavar="FILE",
                   help="twin scenario: placement, noise overrides, faults (a path, or a name in trees/scenarios/)")
    p.add_argument("--journal", metavar="PATH", help="journal (SQLite) to record into (default: OUT/journal.sqlite)")
    p.add_argument("--resume", action="store_true",
                   help="take up the journal's last unfinished cycle of this variant (finished holes are skipped)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: runs/<variant>-<time>-s<seed>)")
    p.add_argument("--sim-state", metavar="PATH",  # issue 9: the twin's physical state across crashes
                   help="twin only: keep the twin's physical state (screws, poses, controller result) in PATH, "
                        "loaded at start when it exists, saved on every change; with --resume, survives a crash")
    p.add_argument("--json", action="store_true", help="print one JSON object at the end")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--setup-timeout", type=float, default=15.0, metavar="S",
                   help="time allowed for behaviours' setup (device connections), wall seconds")
    add_trace_arguments(p)
    p.set_defaults(func=cmd_run)

    for module in (journal_cli, perceive_cli, bench_cli, campaign_cli, matrix_cli, label_cli, emulate_cli,
                   doctor_cli, station_cli):
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_INVALID
    try:
        return args.func(args)
    except SpecError as exc:
        _err(str(exc))
        return EXIT_INVALID
    except UsageError as exc:
        _err(f"screwdrive: {exc}")
        return EXIT_INVALID
    except KeyboardInterrupt:
        _err("screwdrive: interrupted")
        return 130
    except Exception as exc:  # last resort: a user sees one line, a developer can ask for more
        if os.environ.get("SCREWDRIVE_DEBUG"):
            raise
        _err(f"screwdrive: internal error: {type(exc).__name__}: {exc} (set SCREWDRIVE_DEBUG=1 for details)")
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
