"""``screwdrive emulate [mir|dashboard|kolver|station|all]``: the protocol emulators, for rehearsal.

Addresses come from the cell file (default ``trees/cells/emulated.yaml``) so the emulators listen
exactly where the cell's real adapters will connect: the base's ``host``/``port``/``user``/
``password``, the screwdriver's serial ``port`` (the emulator makes it a symlink to its pty), the
workstation's ``port``/``token``; the dashboard on the arm's ``dashboard_port`` (29999). The MiR
emulator's goals and docking markers are the cell's ``geometry``. Prints one line per emulator,
then ``ready``, and runs until Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from screwdrive.executive.cli.args import positive_float
from screwdrive.executive.run.runner import wait_for_signal

DEFAULT_CELL = "trees/cells/emulated.yaml"
KINDS = ("mir", "dashboard", "kolver", "station")


def _cell_settings(path: Path | None) -> dict[str, Any]:
    """Options of each role plus geometry, read from the cell file (empty if none given)."""
    if path is None or not path.exists():
        return {}
    from screwdrive.devices.cell import read_cell_file
    cf = read_cell_file(path)
    out: dict[str, Any] = {role: (spec.type, dict(spec.options or {})) for role, spec in cf.devices.items()}
    out["goals"] = {n: tuple(v) for n, v in cf.geometry.goals.items()}
    out["markers"] = {n: tuple(m.dock_pose) for n, m in cf.geometry.markers.items()}
    out["path"] = path
    return out


def start_emulators(kinds: list[str], cell: Path | None, speedup: float = 1.0, faults: dict | None = None,
                    out=sys.stdout) -> list[Any]:
    """Start the named emulators (in this process, on daemon threads); return them (each has stop())."""
    s = _cell_settings(cell)
    faults = faults or {}
    started: list[Any] = []

    def opts(role: str, type_name: str) -> dict:
        t, o = s.get(role, (None, {}))
        return o if t == type_name else {}

    try:
        if "mir" in kinds:
            from screwdrive.devices.emulators.mir import MirEmulator

            o = opts("base", "mir_rest")
            mir = MirEmulator(host="127.0.0.1", port=int(o.get("port", 8080)), user=o.get("user", "distributor"),
                              password=o.get("password") or "distributor", speedup=speedup,
                              goals=s.get("goals"), markers=s.get("markers"), faults=faults.get("mir"))
            started.append(mir.start())
            print(f"mir: MiR REST API v2.0.0 at http://127.0.0.1:{mir.port}/api/v2.0.0 (user {mir.user}); "
                  f"faults: POST /_emulator/faults", file=out)
        if "dashboard" in kinds:
            from screwdrive.devices.emulators.dashboard import DashboardEmulator

            o = opts("arm", "ur_rtde")
            dashboard = DashboardEmulator(port=int(o.get("dashboard_port", 29999)))
            started.append(dashboard.start())
            print(f"dashboard: UR dashboard server at 127.0.0.1:{dashboard.port}", file=out)
        if "kolver" in kinds:
            from screwdrive.devices.emulators.kolver import DEFAULT_LINK, KolverEmulator

            o = opts("screwdriver", "kolver_serial")
            kolver = KolverEmulator(link=o.get("port", DEFAULT_LINK), tighten_s=1.0 / max(speedup, 1e-3) * 0.5,
                                    faults=faults.get("kolver"))
            started.append(kolver.start())
            print(f"kolver: controller on {kolver.slave_name} (symlink {kolver.link})", file=out)
        if "station" in kinds:
            from screwdrive.devices.emulators.station import EmulatedStationHardware
            from screwdrive.devices.station.server import StationServer

            o = opts("workstation", "station_tcp")
            hw = EmulatedStationHardware(s.get("path"))
            srv = StationServer(hw, token=o.get("token") or "emulated-secret", port=int(o.get("port", 5700)))
            started.append(srv.start())
            print(f"station: workstation server at 127.0.0.1:{srv.port} (cameras {', '.join(hw.camera_names)})",
                  file=out)
    except BaseException:
        for e in started:
            e.stop()
        raise
    return started


def cmd_emulate(args: argparse.Namespace) -> int:
    kinds = list(KINDS) if args.which == "all" else [args.which]
    cell: Path | None
    if args.cell:
        cell = Path(args.cell)
        if not cell.exists():
            print(f"error: cell file not found: {cell}", file=sys.stderr)
            return 2
    else:
        cell = Path(DEFAULT_CELL) if Path(DEFAULT_CELL).exists() else None
    faults: dict[str, dict] = {"mir": {}, "kolver": {}}
    if args.mir_estop:
        faults["mir"]["emergency_stop"] = True
    if args.mir_abort:
        faults["mir"]["abort_next"] = args.mir_abort
    if args.kolver_nok:
        faults["kolver"]["nok_next"] = args.kolver_nok
    if args.kolver_garbage:
        faults["kolver"]["garbage_next"] = args.kolver_garbage
    try:
        emus = start_emulators(kinds, cell, args.speedup, faults)
    except OSError as exc:
        print(f"error: cannot start the emulators: {exc} (is one already running on that port?)", file=sys.stderr)
        return 1
    except Exception as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("ready", flush=True)
    try:
        wait_for_signal()
    finally:
        for e in emus:
            e.stop()
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("emulate", help="start device protocol emulators (MiR, UR dashboard, Kolver, station)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("which", nargs="?", default="all", choices=[*KINDS, "all"])
    p.add_argument("--cell", metavar="FILE", help=f"cell file to take addresses from (default {DEFAULT_CELL})")
    p.add_argument("--speedup", type=positive_float, default=1.0, help="MiR motion and Kolver tightening speed-up")
    p.add_argument("--mir-estop", action="store_true", help="start the MiR in emergency stop")
    p.add_argument("--mir-abort", type=int, default=0, metavar="N", help="abort the next N MiR missions")
    p.add_argument("--kolver-nok", type=int, default=0, metavar="N", help="the next N tightenings are NOK")
    p.add_argument("--kolver-garbage", type=int, default=0, metavar="N", help="the next N results are garbage lines")
    p.set_defaults(func=cmd_emulate)
    return p
