"""Streams every tick to rerun: the live tree, what the robot saw, where everything is.

Only the trace room (this module, ``views`` and ``layout``) imports rerun. A ``Tracer`` subscribes
itself to its tree's ``StatusObserver`` when it is made, so it logs every tick of that tree
(whoever ticks it) from the tick's status changes, without walking the tree; it never raises into
the tick (each kind of failure is caught and warned about once). What goes where:

    tree/graph              GraphNodes + GraphEdges: the tree laid out as a tree (on structure change);
                            every tick one GraphNodes row of status colours (ids/positions by latest-at)
    tree/status/<path>      StateChange per node (a lane in the state timeline view), on change
    tree/log                TextLog: status changes and feedback; failures at WARN (composites) / ERROR (leaves),
                            INFO when a selector above absorbs them; hole results (NOK: ERROR)
    blackboard/<key>        scalars as Scalars, strings as TextDocument, poses/objects as AnyValues, on change
    cameras/<c1|c2|arm>/... JPEG image per capture + overlays (mask outline, box + label, edge points,
                            fitted line; detections, CAD holes with ids, residuals; truth/ from the twin)
    world/...               3D: base, arm base, flange, camera, TCP, part + holes, targets vs attained,
                            world/truth/ the twin's ground truth
    plots/...               tilt angles, height, registration residual, per-hole torque/angle/misalignment
    holes/results/<id>      AnyValues: each hole's final result (id, result, attempts, torque_nm, angle_deg, ...)
    holes/traces/<id>       LineStrips2D: the tightening trace, angle (deg) vs torque (N m x 100)

Timelines: ``tick`` (sequence) and ``time`` (the run's clock, virtual or wall, as a duration).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
import rerun as rr
import rerun.blueprint as rrb
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.results import HoleResult, StationPose
from screwdrive.behaviours.screwing import FINISHED
from screwdrive.devices.clock import Clock
from screwdrive.devices.interfaces import Frame
from screwdrive.executive.cli.trace_options import DEFAULT_BIND, DEFAULT_GRPC_PORT, add_trace_arguments
from screwdrive.executive.run.observer import StatusObserver, TickChanges
from screwdrive.executive.run.session import Session
from screwdrive.executive.trace import views as tv
from screwdrive.executive.trace.layout import NodeInfo, layout
from screwdrive.perception.holes import HoleDetections
from screwdrive.perception.registration import Registration
from screwdrive.perception.station import StationEstimate

__all__ = ["Tracer", "TraceSink", "add_trace_arguments", "blueprint", "tracer_from_args"]

APP_ID = "screwdrive"

STATUS_COLOURS = {  # RGBA
    Status.SUCCESS: 0x3CB371FF,
    Status.FAILURE: 0xE5484DFF,
    Status.RUNNING: 0x3B82F6FF,
    Status.INVALID: 0xA0A0A0FF,
}
_NUMBERS = re.compile(r"[-+]?\d[\d.:]*")
STATES = [s.value for s in (Status.SUCCESS, Status.FAILURE, Status.RUNNING, Status.INVALID)]


@dataclass
class TraceSink:
    """Where a trace goes. The file is always written when ``rrd`` is set."""

    rrd: Path | None = None
    viewer: bool = False           # spawn a native viewer
    connect: str | None = None     # stream to a running viewer (rerun+http://host:port/proxy)
    web_port: int | None = None    # serve the web viewer on this port and a gRPC stream
    web_bind: str = DEFAULT_BIND
    grpc_port: int = DEFAULT_GRPC_PORT
    recording_id: str | None = None


@dataclass
class WebEndpoints:
    viewer_url: str
    grpc_url: str
    helper: subprocess.Popen | None = field(default=None, repr=False)


class Tracer:
    """Traces ``tree``: ``Tracer(tree, clock, ctx, sink)`` subscribes to the tree's observer, then
    every tick is logged; ``tracer.close()`` at the end. ``ctx``: the run's context (its cell and
    part draw the 3D world), or None."""

    def __init__(self, tree: py_trees.trees.BehaviourTree, clock: Clock, ctx: Context | None = None,
                 sink: TraceSink | None = None, *, stream=None):
        self.tree, self.clock, self.ctx = tree, clock, ctx
        self.sink = sink or TraceSink()
        self.stream = stream
        self.ticks = 0
        self.web: WebEndpoints | None = None
        self._warned: set[str] = set()
        self._nodes: list[NodeInfo] = []
        self._index: dict[str, int] = {}
        self._colours = np.zeros(0, dtype=np.uint32)
        self._status: dict[str, tuple[Status, str]] = {}
        self._bb: dict[str, Any] = {}
        self._hole_seen: dict[str, Any] = {}
        self._closed = False
        self.rec = rr.RecordingStream(APP_ID, recording_id=self.sink.recording_id)
        self._open_sinks()
        self.images = tv.Images(self.rec)
        self.world = tv.World(self.rec, ctx, self._warn)
        self.observer = StatusObserver.attach(tree)
        self.observer.subscribe(self)

    # -- sinks ------------------------------------------------------------------------------
    def _open_sinks(self) -> None:
        s = self.sink
        sinks: list[Any] = []
        if s.rrd is not None:
            Path(s.rrd).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(s.rrd)))
        if s.viewer:
            url = self._spawn_viewer()
            if url:
                sinks.append(rr.GrpcSink(url))
        if s.connect:
            if _reachable(s.connect):
                sinks.append(rr.GrpcSink(s.connect))
            else:
                self._say(f"no rerun viewer answers at {s.connect}; not streaming to it"
                          + (f" (the recording is still written to {s.rrd})" if s.rrd else ""))
        grpc_uri = None
        if s.web_port is not None:
            try:
                server = rr.GrpcServerSink(bind_ip=s.web_bind, port=s.grpc_port)
                sinks.append(server)
                grpc_uri = server.uri
            except Exception as exc:  # noqa: BLE001 - port taken, bad address
                self._say(f"cannot serve the gRPC stream on {s.web_bind}:{s.grpc_port}: {exc}")
        if sinks:
            self.rec.set_sinks(*sinks)
        self.rec.send_blueprint(blueprint(), make_active=True, make_default=True)
        if grpc_uri and s.web_port is not None:  # grpc_uri is only set with a web_port
            self.web = self._serve_web(grpc_uri, s.web_port)

    def _spawn_viewer(self) -> str | None:
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            self._say("--viewer: no display (DISPLAY/WAYLAND_DISPLAY unset), not spawning a viewer"
                      + (f"; the recording is written to {self.sink.rrd}" if self.sink.rrd else "")
                      + "; use --web to watch from another machine")
            return None
        port = _free_port()
        try:
            self.rec.spawn(port=port, connect=False)
        except Exception as exc:  # noqa: BLE001
            self._say(f"--viewer: could not start the rerun viewer: {exc}")
            return None
        return f"rerun+http://127.0.0.1:{port}/proxy"

    def _serve_web(self, grpc_uri: str, web_port: int) -> WebEndpoints | None:
        """The web viewer page. rerun 0.41's in-process web server always binds 0.0.0.0, so for any
        other bind address the bundled ``rerun`` CLI serves the page (``--bind`` honoured)."""
        s = self.sink
        host = s.web_bind
        shown = host if host not in ("0.0.0.0", "::") else socket.gethostname()  # noqa: S104
        grpc_url = grpc_uri.replace("0.0.0.0", shown) if "0.0.0.0" in grpc_uri else grpc_uri  # noqa: S104
        helper = None
        try:
            exe = _rerun_cli()
            if host in ("0.0.0.0", "::") or exe is None:  # noqa: S104
                if exe is None and host not in ("0.0.0.0", "::"):  # noqa: S104
                    self._say("the rerun CLI is missing; the web viewer page binds all interfaces")
                rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc_url)
            else:
                helper = subprocess.Popen(  # noqa: S603
                    [exe, "--serve-web", "--bind", host, "--web-viewer-port", str(web_port), grpc_url],
                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                _wait_port(host, web_port, 10.0)
        except Exception as exc:  # noqa: BLE001
            self._say(f"--web: cannot serve the web viewer on {host}:{web_port}: {exc}")
            return None
        viewer = f"http://{shown}:{web_port}/?url={urllib.parse.quote(grpc_url, safe='')}"
        self._say(f"web viewer: {viewer}  (gRPC stream {grpc_url})")
        return WebEndpoints(viewer, grpc_url, helper)

    # -- the observer's subscriber ----------------------------------------------------------
    def __call__(self, tick: TickChanges) -> None:
        """Log one tick. Called by the tree's observer with the tick's changes."""
        if self._closed or not rr.is_enabled(self.rec):  # what the method does, but typed
            return
        self.ticks += 1
        try:
            self.rec.set_time("tick", sequence=self.ticks)
            self.rec.set_time("time", duration=float(self.clock.now()))
        except Exception as exc:  # noqa: BLE001
            self._warn("timeline", exc)
            return
        for name, step in (("tree", lambda: self._log_tree(tick)), ("blackboard", self._log_blackboard),
                           ("world", self.world.tick)):
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - tracing must never break a run
                self._warn(name, exc)

    def _log_tree(self, tick: TickChanges) -> None:
        if tick.structure_changed or not self._nodes:
            self._nodes = layout(tick.root)
            self._index = {n.id: i for i, n in enumerate(self._nodes)}
            self._colours = np.array([STATUS_COLOURS[n.node.status] for n in self._nodes], dtype=np.uint32)
            self._log_structure()
        for change in tick.changes:
            self._colours[self._index[change.path]] = STATUS_COLOURS[change.new]
        self.rec.log("tree/graph", rr.GraphNodes.from_fields(colors=self._colours))  # ids/positions: latest-at
        for change in tick.changes:
            self._log_change(self._nodes[self._index[change.path]], change.new, change.feedback)

    def _log_change(self, n: NodeInfo, st: Status, fb: str) -> None:
        """A node's lane and log line, unless all that changed is a number in its feedback."""
        old = self._status.get(n.id)  # what was last logged for this node
        if old is not None and old[0] == st and (old[1] == fb or _quiet(old[1]) == _quiet(fb)):
            return  # nothing new (a countdown in the feedback is not news)
        self._status[n.id] = (st, fb)
        if old is None or old[0] != st:
            self.rec.log(["tree", "status", *n.parts], rr.StateChange(state=st.value))
        if st == Status.INVALID and (old is None or not fb):
            return
        level = rr.TextLogLevel.INFO
        if st == Status.FAILURE and not _absorbed(n.node):
            level = rr.TextLogLevel.ERROR if n.kind == "leaf" else rr.TextLogLevel.WARN
        elif old is not None and old[0] == st:
            level = rr.TextLogLevel.DEBUG  # feedback changed only
        msg = f"{st.value:<8} {n.id}" + (f" — {fb}" if fb else "")
        self.rec.log("tree/log", rr.TextLog(msg, level=level))

    def _log_structure(self) -> None:
        nodes = self._nodes
        self._ids = [n.id for n in nodes]
        labels = [n.parts[-1] for n in nodes]
        self.rec.log("tree/graph", rr.GraphNodes(
            self._ids, positions=[(n.x, n.y) for n in nodes], labels=labels, show_labels=True,
            radii=[14.0 if n.kind != "leaf" else 11.0 for n in nodes], colors=self._colours))
        self.rec.log("tree/graph", rr.GraphEdges([(n.parent, n.id) for n in nodes if n.parent],
                                                 graph_type=rr.GraphType.Directed))
        self.rec.log("tree/structure", rr.AnyValues(node_ids=self._ids, kinds=[n.kind for n in nodes],
                                                    types=[type(n.node).__name__ for n in nodes]))
        cfg = rr.StateConfiguration(values=STATES, labels=STATES,
                                    colors=np.array([STATUS_COLOURS[Status(v)] for v in STATES], dtype=np.uint32))
        for n in nodes:
            self.rec.log(["tree", "status", *n.parts], cfg, static=True)
        self._status = {k: v for k, v in self._status.items() if k in set(self._ids)}

    # -- blackboard ----------------------------------------------------------------------------
    def _log_blackboard(self) -> None:
        storage = py_trees.blackboard.Blackboard.storage
        for key, value in list(storage.items()):
            try:
                fp = tv.fingerprint(value)
                old = self._bb.get(key, self)  # self: a sentinel that no value equals
                if old is not self and _same(old, fp):
                    continue
                self._bb[key] = fp
                self._log_key(key, value)
            except Exception as exc:  # noqa: BLE001
                self._warn(f"blackboard {key}", exc)

    def _log_key(self, key: str, value: Any) -> None:
        """A view for each cycle key (the value is the type ``keys`` declares), else the generic one."""
        path: list[object] = ["blackboard", *[p for p in key.strip("/").split("/") if p]]
        if key == keys.STATION_FRAMES:
            self._station_frames(value)
        elif key == keys.ARM_FRAME:
            self._frame("arm", value)
        elif key == keys.STATION_ESTIMATES:
            self._station_estimates(value)
        elif key == keys.STATION_POSE:
            self._station_pose(value, path)
        elif key == keys.HOLE_DETECTIONS:
            self._detections(value, path)
        elif key == keys.HOLE_REGISTRATION:
            self._registration(value, path)
        elif key == keys.HOLE_TARGETS:
            self._targets(value, path)
        elif key == keys.HOLE_RESULTS:
            self._hole_results(value)
        else:
            self._generic(key, path, value)

    def _station_frames(self, frames: dict[str, Frame]) -> None:
        for name, frame in frames.items():
            self._frame(name, frame)

    def _frame(self, name: str, frame: Frame) -> None:
        self.images.frame(name, frame)

    def _station_estimates(self, estimates: dict[str, StationEstimate]) -> None:
        for name, est in estimates.items():
            if self.images.station_estimate(name, est):
                tv.log_scalar(self.rec, f"plots/station/tilt_deg/{name}", est.tilt_deg)

    def _station_pose(self, pose: StationPose, path: list[object]) -> None:
        self.rec.log(path, rr.AnyValues(roll_deg=pose.roll_deg, pitch_deg=pose.pitch_deg,
                                        height_mm=pose.height_mm, label=pose.label))
        tv.station_pose_scalars(self.rec, pose)

    def _detections(self, detections: HoleDetections, path: list[object]) -> None:
        self.images.detections(detections)
        self.rec.log(path, rr.AnyValues(count=len(detections.holes), method=detections.method))

    def _targets(self, targets: dict[str, np.ndarray], path: list[object]) -> None:
        self.world.targets(targets)
        self.rec.log(path, rr.AnyValues(holes=[str(k) for k in targets]))

    def _generic(self, key: str, path: list[object], value: Any) -> None:
        if value is None:
            self.rec.log(path, rr.TextDocument("None"))
        elif isinstance(value, bool):
            self.rec.log(path, rr.Scalars(float(value)))
        elif isinstance(value, (int, float, np.integer, np.floating)):
            tv.log_scalar(self.rec, "/".join(map(str, path)), float(value))
        elif isinstance(value, str):
            self.rec.log(path, rr.TextDocument(value))
        elif (T := tv.as_pose(value)) is not None:
            self.rec.log(path, rr.AnyValues(**tv.pose_summary(T)))
        elif isinstance(value, np.ndarray):
            if value.size <= tv.MAX_BLACKBOARD_ARRAY:
                self.rec.log(path, rr.AnyValues(value=value.astype(float).ravel().tolist(), shape=list(value.shape)))
            else:
                self.rec.log(path, rr.AnyValues(shape=list(value.shape), dtype=str(value.dtype)))
        elif isinstance(value, (list, tuple)):
            self.rec.log(path, rr.AnyValues(length=len(value), items=[repr(x)[:120] for x in value[:20]]))
        else:
            fields = tv.scalar_fields(value)
            if isinstance(value, dict) and not fields:
                fields = {"keys": [str(k) for k in value]}
            fields = fields or {"repr": repr(value)[:500]}
            self.rec.log(path, rr.AnyValues(**fields))

    def _registration(self, reg: Registration, path: list[object]) -> None:
        detections: HoleDetections | None = py_trees.blackboard.Blackboard.storage.get(keys.HOLE_DETECTIONS)
        residuals = self.images.registration(reg, detections)
        tv.log_scalar(self.rec, "plots/registration/rms_px", reg.rms_px)
        for hid, r in residuals.items():
            tv.log_scalar(self.rec, f"plots/registration/residual_px/{hid}", r)
        self.rec.log(path, rr.AnyValues(**tv.registration_fields(reg)))
        T_B_F = tv.as_pose(py_trees.blackboard.Blackboard.storage.get(keys.ARM_VIEW_POSE))
        T_F_C = self.world.calib.get("T_F_C")
        if reg.plane_pose is not None and T_B_F is not None and T_F_C is not None:
            self.world.part_estimate(T_B_F @ T_F_C @ reg.plane_pose.T_C_P)

    def _hole_results(self, results: dict[str, HoleResult]) -> None:
        for hid, res in results.items():
            fp = tv.obj_print(res)  # the dict is rewritten whenever any hole changes: log only the ones that did
            if self._hole_seen.get(hid) == fp:
                continue
            self._hole_seen[hid] = fp
            self._hole_result(res)

    def _hole_result(self, res: HoleResult) -> None:
        hid = res.id
        fields = tv.hole_result_fields(res)
        self.rec.log(["holes", "results", hid], rr.AnyValues(**fields))
        for plot, value in (("torque_nm", res.torque_nm), ("angle_deg", res.angle_deg),
                            ("misalignment_mm", res.misalignment_mm), ("attempts", res.attempts)):
            tv.log_scalar(self.rec, f"plots/holes/{plot}/{hid}", value)
        xy = tv.trace_xy(res.trace)
        if xy is not None:
            a, t = xy
            self.rec.log(["holes", "traces", hid], rr.LineStrips2D([np.column_stack([a, t * 100.0])], labels=[hid]))
        ok = res.result == "ok"
        if res.result in FINISHED:  # where the tip was when the hole's verdict came
            attained = self.world.tcp_in_base()
            if attained is not None:
                self.rec.log(["world", "base", "arm", "holes", "attained", hid],
                             rr.Points3D([attained[:3, 3]], labels=[hid], radii=0.0015,
                                         colors=[60, 220, 60] if ok else [230, 60, 60]))
        level = (rr.TextLogLevel.INFO if ok else
                 rr.TextLogLevel.WARN if res.result == "pending" else rr.TextLogLevel.ERROR)
        extra = ", ".join(f"{k} {fields[k]:.3g}" if isinstance(fields[k], float) else f"{k} {fields[k]}"
                          for k in ("attempts", "torque_nm", "angle_deg", "misalignment_mm", "code")
                          if fields.get(k) not in (None, ""))
        self.rec.log("tree/log", rr.TextLog(f"hole {hid}: {res.result} ({extra})", level=level))

    # -- end -----------------------------------------------------------------------------------
    def close(self) -> None:
        """Flush and close every sink; safe to call twice. A --web run keeps serving until here."""
        if self._closed:
            return
        self._closed = True
        try:
            self.rec.flush(timeout_sec=10.0)
        except Exception as exc:  # noqa: BLE001
            self._warn("flush", exc)
        if self.web and self.web.helper is not None:
            self.web.helper.terminate()
            try:
                self.web.helper.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.web.helper.kill()
        try:
            self.rec.disconnect()
        except Exception as exc:  # noqa: BLE001
            self._warn("disconnect", exc)

    def __enter__(self) -> Tracer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- messages ------------------------------------------------------------------------------
    def _say(self, message: str) -> None:
        print(f"screwdrive: trace: {message}", file=self.stream or sys.stderr)

    def _warn(self, kind: str, exc: BaseException) -> None:
        if kind in self._warned:
            return
        self._warned.add(kind)
        self._say(f"warning: could not log {kind} ({type(exc).__name__}: {exc}); "
                  "the run goes on, later errors of this kind are not reported")


def _absorbed(node: py_trees.behaviour.Behaviour) -> bool:
    """A failure a selector above took in its stride (a condition saying "no"), not a fault."""
    p = node.parent
    while p is not None:
        if isinstance(p, py_trees.composites.Selector):
            return p.status != Status.FAILURE
        p = p.parent
    return False


def _quiet(feedback: str) -> str:
    return _NUMBERS.sub("#", feedback)


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001 - e.g. numpy element-wise comparison
        return False


# -- blueprint ----------------------------------------------------------------------------------
def blueprint() -> rrb.Blueprint:
    """Tree graph and state lanes on the left, cameras and 3D in the middle, log and plots on the right."""
    # Forces off: the tracer lays the tree out itself (layout.py); forces would pull it apart.
    tree_view = rrb.GraphView(origin="tree/graph", name="Tree",
                              force_link=rrb.archetypes.ForceLink(enabled=False),
                              force_many_body=rrb.archetypes.ForceManyBody(enabled=False),
                              force_position=rrb.archetypes.ForcePosition(enabled=False),
                              force_collision_radius=rrb.archetypes.ForceCollisionRadius(enabled=False),
                              force_center=rrb.archetypes.ForceCenter(enabled=False))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                tree_view,
                rrb.StateTimelineView(origin="tree/status", name="Node status"),
                row_shares=[3, 2]),
            rrb.Vertical(
                rrb.Horizontal(
                    rrb.Spatial2DView(origin="cameras/c1", name="Station c1"),
                    rrb.Spatial2DView(origin="cameras/c2", name="Station c2"),
                    rrb.Spatial2DView(origin="cameras/arm", name="Arm camera")),
                rrb.Spatial3DView(origin="world", name="World"),
                row_shares=[2, 3]),
            rrb.Vertical(
                rrb.TextLogView(origin="tree/log", name="Log"),
                rrb.TimeSeriesView(origin="plots/station", name="Station tilt and height"),
                rrb.TimeSeriesView(origin="plots/registration", name="Registration residual"),
                rrb.TimeSeriesView(origin="plots/holes", name="Holes: torque, angle, misalignment"),
                rrb.Spatial2DView(origin="holes/traces", name="Tightening traces (angle vs torque x100)"),
                row_shares=[3, 2, 2, 2, 2]),
            column_shares=[3, 4, 3]),
        collapse_panels=True)


# -- helpers -----------------------------------------------------------------------------------
def _free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _reachable(url: str, timeout: float = 1.0) -> bool:
    u = urllib.parse.urlparse(url.replace("rerun+", "", 1))
    try:
        with socket.create_connection((u.hostname or "127.0.0.1", u.port or DEFAULT_GRPC_PORT), timeout=timeout):
            return True
    except OSError:
        return False


def _wait_port(host: str, port: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    raise TimeoutError(f"nothing listens on {host}:{port} after {timeout:g} s")


def _rerun_cli() -> str | None:
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


# -- command line ------------------------------------------------------------------------------
def tracer_from_args(args: argparse.Namespace, session: Session, out_dir: Path | None) -> Tracer | None:
    """The run's tracer, or None with --no-trace. ``args``: parsed with ``add_trace_arguments``;
    ``out_dir``: the run's output folder (default: the session's)."""
    if args.no_trace:
        return None
    rrd = args.rrd
    if rrd is None:
        out_dir = out_dir or session.out_dir
        if out_dir is None:
            out_dir = Path("runs") / f"{session.variant.variant}-{time.strftime('%Y%m%d-%H%M%S')}"
        rrd = Path(out_dir) / "trace.rrd"
    sink = TraceSink(rrd=Path(rrd), viewer=args.viewer, connect=args.connect, web_port=args.web,
                     web_bind=args.web_bind, grpc_port=args.grpc_port)
    return Tracer(session.tree, session.clock, session.ctx, sink)
