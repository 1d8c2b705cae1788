"""The twin's physical state on disk, so it survives a crash of the robot PC as the real world would.

``screwdrive run --sim-state PATH`` keeps one JSON file with the twin's physical truth: the world's
draws (placement, docking error, true extrinsics), which holes hold a screw (and which were partly
driven by an aborted rundown), the platform pose and dock, the arm pose and joints, the
screwdriver controller's program, result counter and last result, the lights, fault and phase
bookkeeping, the random streams' states, the counters (``WorldStats``), the tightening truths,
the events, and the virtual clock's time. It is loaded at start when the file exists.

It is written atomically (temp file, fsync, ``os.replace``, fsync of the folder) whenever it
changes: after every tick in which anything physical changed, and at once, from inside the
device, when a tightening starts or ends (``SimWorld.changed``), so a SIGKILL between the
journal's "attempt started" and the next tick still finds the rundown on disk.

One run at a time keeps the file: :class:`SimStateStore` holds its single-writer lock
(``PATH.lock``, ``devices/writer_lock.py``) from attach to close, so a second run on the same
twin is refused naming the holder; the lock dies with its process, so a crashed run's resume is
never blocked.

What physically happens when the PC dies (the twin's decisions, documented in the README):

- **Platform and arm stop where they are** (UR: the RTDE control script's watchdog stops the arm
  when its host goes away; MiR: the executive's move is aborted with its host). The state holds
  the pose at the last save (at most one tick old); a motion in progress does not resume.
- **The screwdriver controller finishes a running rundown on its own** and stores its result and
  counter, as a Kolver does when the PC dies mid-tightening: on load, a tightening in progress is
  completed with the outcome the twin had decided at its start (seated or NOK). The next run's
  ``screw`` re-check then finds a newer result than the journal's attempt and records it, instead
  of screwing the hole again.
- **Time goes on from the last save**: the virtual clock starts at the saved time.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np

from screwdrive.devices.interfaces import TighteningResult
from screwdrive.devices.sim.probe import require_twin_world, twin_world
from screwdrive.devices.sim.world import AttemptTruth, Event, WorldStats
from screwdrive.devices.writer_lock import WriterLock
from screwdrive.spec.errors import UserError

FORMAT = "screwdrive-sim-state"
VERSION = 1


class SimStateError(UserError):
    """The state file cannot be used (unreadable, another seed's or another part's): the user's
    ``--sim-state`` argument is wrong, so the CLI reports it as invalid input."""


def _m(T: Any) -> list:
    return np.asarray(T, dtype=float).tolist()


def _jsonable(x: Any) -> Any:
    """numpy scalars and arrays, tuples, sets: to plain JSON types."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (set, frozenset)):
        return sorted(_jsonable(v) for v in x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None if np.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def _truth_from(d: dict) -> AttemptTruth:
    names = {f.name for f in fields(AttemptTruth)}
    d = {k: v for k, v in d.items() if k in names}
    if d.get("tip_P_mm") is not None:
        d["tip_P_mm"] = tuple(d["tip_P_mm"])
    return AttemptTruth(**d)


def _result_from(d: dict | None) -> TighteningResult | None:
    if d is None:
        return None
    d = dict(d)
    d["trace"] = tuple(tuple(s) for s in d.get("trace", ()))
    return TighteningResult(**d)


def activity(cell: Any) -> list[str]:
    """What the twin's devices are physically doing now (the phase of a kill point)."""
    world, out = require_twin_world(cell, "the sim state"), []
    base, arm, driver = cell.base, cell.arm, cell.screwdriver
    m = getattr(base, "_motion", None)
    if m is not None:
        out.append({"dock": "docking", "navigate": "navigating"}.get(m["kind"], m["kind"] + "ing"))
    if getattr(arm, "_motion", None) is not None:
        out.append("arm_moving")
    if getattr(driver, "_pending", None) is not None:
        out.append("tightening")
    t = world.clock.now()
    caps = world.phase_starts.get("capturing", [])
    if caps and t - caps[-1] < 0.25:
        out.append("capturing")
    if world.any_stop(t):
        out.append("safety_stop")
    return out or ["idle"]


def snapshot(cell: Any) -> dict:
    """The twin's physical state now, as plain JSON data."""
    w = require_twin_world(cell, "the sim state")
    base, arm, driver, ws = cell.base, cell.arm, cell.screwdriver, cell.workstation
    base_pose = base._current_pose()
    arm_pose, arm_q = arm._current()
    pending = None
    if driver._pending is not None and not driver._pending["final"]["done"]:
        p = driver._pending
        pending = {"t0": p["t0"], "truth": asdict(p["truth"]), "code": p["code"], "program": p["program"],
                   "T": p["T"], "trace": p["trace"], "double": p["double"]}
    partial = sorted({a.hole for a in w.attempts if a.code == "ABORTED" and a.hole is not None} - w.screwed)
    return _jsonable({
        "format": FORMAT, "version": VERSION,
        "seed": w.seed, "part": w.part.name, "holes": list(w.part.hole_ids),
        "time": w.clock.now(),
        "activity": activity(cell),
        "world": {
            "placement": w.placement, "T_WS_P": _m(w.T_WS_P), "dock_error": list(w.dock_error),
            "T_F_C": _m(w.T_F_C), "T_F_TCP": _m(w.T_F_TCP), "T_WS_C": {k: _m(v) for k, v in w.T_WS_C.items()},
            "screwed": sorted(w.screwed), "partially_driven": partial,
            "phase_starts": w.phase_starts,
            "faults": [{"start": fs.start, "unlocked": fs.unlocked, "used": fs.used} for fs in w.faults],
            # the twin's own protective stops (a tool pushed into the part): one may still hold the arm
            "collisions": [{"start": fs.start, "unlocked": fs.unlocked, "clear_after_s": fs.fault.clear_after_s}
                           for fs in w.collisions],
            "rng": {k: r.bit_generator.state for k, r in w.rng.items()},
            "stats": asdict(w.stats),
            "attempts": [asdict(a) for a in w.attempts],
            "events": [{"t": e.t, "kind": e.kind, "device": e.device, "message": e.message, "data": e.data}
                       for e in w.events],
        },
        "base": {"pose": _m(base_pose), "at_goal": base._at_goal if base._motion is None else None,
                 "docked": base._docked if base._motion is None else None},
        "arm": {"pose": _m(arm_pose), "q": _m(arm_q)},
        "screwdriver": {"program": driver._program, "seq": driver._seq,
                        "last": asdict(driver._last) if driver._last is not None else None,
                        "pending": pending},
        "workstation": {"lights": ws._lights_at(w.clock.now()),
                        "camera_seq": {n: c._seq for n, c in ws.cameras.items()}},
        "arm_camera_seq": cell.arm_camera._seq,
    })


def restore(cell: Any, state: dict) -> None:
    """Put ``state`` (from :func:`snapshot`) into the twin. A tightening that was running is
    completed by the controller on its own (see the module notes)."""
    w = require_twin_world(cell, "the sim state")
    if state.get("format") != FORMAT:
        raise SimStateError("not a screwdrive sim-state file")
    if int(state.get("version", 0)) > VERSION:
        raise SimStateError(f"sim-state version {state['version']} is newer than this screwdrive ({VERSION})")
    if state["seed"] != w.seed or state["part"] != w.part.name:
        raise SimStateError(f"the state is of seed {state['seed']} and part {state['part']!r}, this run of seed "
                            f"{w.seed} and part {w.part.name!r}; refusing to mix two worlds")
    if w.clock.is_virtual:
        w.clock.sleep_until(float(state["time"]))
    s = state["world"]
    w.placement = dict(s["placement"])
    w.T_WS_P = np.array(s["T_WS_P"])
    w.dock_error = tuple(s["dock_error"])
    w.T_F_C, w.T_F_TCP = np.array(s["T_F_C"]), np.array(s["T_F_TCP"])
    w.T_WS_C = {k: np.array(v) for k, v in s["T_WS_C"].items()}
    w.screwed = set(s["screwed"])
    w.phase_starts = {k: list(v) for k, v in s["phase_starts"].items()}
    if len(s["faults"]) != len(w.faults):
        raise SimStateError(f"the state has {len(s['faults'])} scenario faults, this run {len(w.faults)}: "
                            "resume with the same scenario")
    for fs, d in zip(w.faults, s["faults"], strict=True):
        fs.start, fs.unlocked, fs.used = d["start"], bool(d["unlocked"]), int(d["used"])
    w.collisions = [_collision_from(d) for d in s.get("collisions", [])]
    for k, st in s["rng"].items():
        if k in w.rng:
            w.rng[k].bit_generator.state = st
    w.stats = WorldStats(**s["stats"])
    w.attempts = [_truth_from(a) for a in s["attempts"]]
    w.events = [Event(e["t"], e["kind"], e["device"], e["message"], e["data"]) for e in s["events"]]
    base, arm, driver, ws = cell.base, cell.arm, cell.screwdriver, cell.workstation
    base._pose, base._motion, base._job = np.array(state["base"]["pose"]), None, None
    base._at_goal, base._docked = state["base"]["at_goal"], state["base"]["docked"]
    arm._pose, arm._q, arm._motion, arm._job = np.array(state["arm"]["pose"]), np.array(state["arm"]["q"]), None, None
    d = state["screwdriver"]
    driver._program, driver._seq, driver._last = int(d["program"]), int(d["seq"]), _result_from(d["last"])
    driver._job, driver._running, driver._pending = None, False, None
    ws._lights = [(-np.inf, bool(state["workstation"]["lights"]))]
    for n, seq in state["workstation"]["camera_seq"].items():
        if n in ws.cameras:
            ws.cameras[n]._seq = int(seq)
    cell.arm_camera._seq = int(state.get("arm_camera_seq", 0))
    p = d["pending"]
    if p is not None:  # the controller finished the rundown while the PC was down
        truth = _truth_from(p["truth"])
        trace = tuple(tuple(x) for x in p["trace"])
        w.log("crash_completion", driver.name, "the controller finished the rundown the crashed PC started",
              hole=truth.hole)
        driver._complete(p["t0"], truth, p["code"], int(p["program"]), float(p["T"]), trace, bool(p["double"]))


def write_atomic(path: Path, text: str) -> None:
    """temp file in the same folder, fsync, os.replace, fsync the folder: all or nothing."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:
        dfd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def read_state(path: str | Path) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SimStateError(f"{path}: not a readable sim-state file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise SimStateError(f"{path}: not a screwdrive sim-state file")
    return data


class SimStateStore:
    """Keeps one cell's twin in step with its file: loads it at attach, saves on change. Made by
    :meth:`attach`, which takes the file's lock: a store without the lock writes nothing."""

    def __init__(self, path: str | Path, cell: Any):
        if twin_world(cell) is None:
            raise SimStateError("--sim-state needs the digital twin (a cell with simulated devices)")
        self.path, self.cell = Path(path), cell
        self.loaded = False
        self.saves = 0
        self._last_body: str | None = None
        self._lock: WriterLock | None = None

    @classmethod
    def attach(cls, path: str | Path, cell: Any) -> SimStateStore:
        """Take the file's single-writer lock (held until :meth:`close`; two runs on one twin would
        each seat the same screws), load the file when it exists, and keep it in step from now on."""
        store = cls(path, cell)
        store._lock = WriterLock.acquire(store.path, "sim state")
        try:
            if store.path.exists():
                try:
                    restore(cell, read_state(store.path))
                except (KeyError, TypeError, ValueError) as exc:
                    raise SimStateError(f"{store.path}: damaged sim-state file ({type(exc).__name__}: {exc})") \
                        from None
                except SimStateError as exc:
                    raise SimStateError(f"{store.path}: {exc}") from None
                store.loaded = True
            require_twin_world(cell).on_change.append(store.save_if_changed)
            store.save_if_changed()
        except BaseException:
            store.close()
            raise
        return store

    def close(self) -> None:
        """Stop keeping the file (a writer without the lock must not write) and release its lock."""
        world = twin_world(self.cell)
        if world is not None and self.save_if_changed in world.on_change:
            world.on_change.remove(self.save_if_changed)
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.release()

    def save_if_changed(self) -> bool:
        if self._lock is None:
            return False
        state = snapshot(self.cell)
        t = state.pop("time")
        act = state.pop("activity")
        body = json.dumps(state, sort_keys=True)
        if body == self._last_body:
            return False
        self._last_body = body
        state["time"], state["activity"] = t, act
        write_atomic(self.path, json.dumps(state))
        self.saves += 1
        return True

    def on_tick(self, tree: Any = None) -> None:
        """A post-tick handler: the tick's physical changes are on disk before the next tick."""
        self.save_if_changed()

    def save(self) -> None:
        self._last_body = None
        self.save_if_changed()


def _collision_from(d: dict) -> Any:
    """A restored collision: the protective stop the twin's physics raised, latched as it was."""
    from screwdrive.devices.sim.scenario import Fault, Trigger
    from screwdrive.devices.sim.world import COLLISION_CAUSE_S, FaultState

    fs = FaultState(Fault(kind="arm_protective_stop", at=Trigger(time=float(d["start"])),
                          clear_after_s=float(d.get("clear_after_s", COLLISION_CAUSE_S))), start=float(d["start"]))
    fs.unlocked = bool(d["unlocked"])
    return fs
