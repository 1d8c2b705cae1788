"""What the page shows, gathered on the runner's thread from the tick observer and read by the
server's thread as plain values.

A subscriber of the tree's one ``StatusObserver`` (it reads each tick's changes, never walks the
tree): the tree's nodes with their status and words, the phase and the current hole from the
blackboard, the holes' verdicts from the journal (at most every 0.25 s of wall time: one query),
the safety state, and references to the last images (drawn only when the page asks:
``images.py``). The server's thread only ever sees copies taken under a lock.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import py_trees

from screwdrive.behaviours import keys
from screwdrive.behaviours.safety import WaitForClear
from screwdrive.executive.journal import Journal
from screwdrive.executive.run.observer import TickChanges

JOURNAL_EVERY_S = 0.25


@dataclass(frozen=True)
class NodeView:
    path: str
    name: str
    depth: int
    kind: str  # the behaviour's class
    leaf: bool
    status: str
    feedback: str


def _bb(key: str, default: Any = None) -> Any:
    return py_trees.blackboard.Blackboard.storage.get(key, default)


def _num(x: Any, digits: int = 3) -> float | None:
    try:
        value = float(x)
    except (TypeError, ValueError):
        return None
    return round(value, digits) if value == value and abs(value) != float("inf") else None


class PanelState:
    """The run as the page sees it. ``__call__`` is the tick subscriber (runner's thread);
    :meth:`snapshot` and :meth:`images` are for the server's thread."""

    def __init__(self, *, variant: str, hole_ids: list[str], journal: Journal, clock: Any,
                 ack_channels: Callable[[], list[str]], control_status: Callable[[], dict[str, Any]]) -> None:
        self.variant, self.hole_ids, self.journal, self.clock = variant, list(hole_ids), journal, clock
        self.ack_channels = ack_channels
        self.control_status = control_status
        self._lock = threading.Lock()
        self._nodes: dict[str, NodeView] = {}
        self._order: list[str] = []
        self._verdicts: dict[str, str] = {}
        self._journal_read = 0.0
        self._published: dict[str, Any] = {"tick": 0, "time_s": 0.0, "phase": "", "current_hole": "",
                                           "run": "connecting", "tree": [], "waiting_for": [],
                                           "holes": [{"id": h, "result": "pending", "attempts": 0, "torque_nm": None,
                                                      "angle_deg": None, "code": "", "message": ""}
                                                     for h in self.hole_ids],
                                           "safety": {"stopped": False, "source": "", "holding": "",
                                                      "awaiting_ack": False, "ack_channels": [], "events": []}}
        self._images: dict[str, Any] = {}
        self._version = 0
        self._ended: dict[str, Any] | None = None
        self.problem = ""

    # -- the runner's thread ----------------------------------------------------------------
    def __call__(self, tick: TickChanges) -> None:
        """Never breaks the run: what it cannot gather is reported once on the page and skipped."""
        try:
            self._gather(tick)
        except Exception as exc:  # noqa: BLE001 - the panel watches the run, it must not end it
            if not self.problem:
                self.problem = f"the panel could not read the run: {type(exc).__name__}: {exc}"

    def _gather(self, tick: TickChanges) -> None:
        if tick.structure_changed:
            paths = list(tick.ids.values())
            self._order = paths
            self._nodes = {p: n for p, n in self._nodes.items() if p in set(paths)}
        for change in tick.changes:
            node = change.node
            self._nodes[change.path] = NodeView(change.path, node.name, change.path.count("/"), type(node).__name__,
                                                not node.children, change.new.value, change.feedback)
        self.refresh(tick.tick)

    def refresh(self, tick: int | None = None) -> None:
        """Re-read the blackboard (and, now and then, the journal) and publish (runner's thread)."""
        now = time.perf_counter()
        if now - self._journal_read >= JOURNAL_EVERY_S or tick is None:
            self._journal_read = now
            with contextlib.suppress(Exception):  # the page shows the blackboard's view meanwhile
                self._verdicts = self.journal.hole_statuses()
        nodes = [self._nodes[p] for p in self._order if p in self._nodes]
        published = {
            "tick": tick if tick is not None else self._published.get("tick", 0),
            "time_s": round(self.clock.now(), 3),
            "phase": str(_bb(keys.PHASE, "") or ""),
            "current_hole": str(_bb(keys.CURRENT_HOLE, "") or ""),
            "run": "running",
            "tree": [asdict(n) for n in nodes],
            "waiting_for": _waiting_for(nodes),
            "holes": self._holes(),
            "safety": self._safety(nodes),
        }
        images = {"arm": (_bb(keys.ARM_FRAME), _bb(keys.HOLE_DETECTIONS), _bb(keys.HOLE_REGISTRATION)),
                  "station": (dict(_bb(keys.STATION_FRAMES) or {}), dict(_bb(keys.STATION_ESTIMATES) or {}))}
        with self._lock:
            self._published = published
            self._images = images
            self._version += 1

    def finish(self, outcome: str, message: str) -> None:
        """The run is over: the page says how it ended."""
        self.refresh()
        with self._lock:
            self._ended = {"outcome": outcome, "message": message}
            self._version += 1

    def _holes(self) -> list[dict[str, Any]]:
        results = _bb(keys.HOLE_RESULTS, {}) or {}
        rows = []
        for hole in self.hole_ids:
            r = results.get(hole)
            verdict = self._verdicts.get(hole)
            result = verdict or (r.result if r is not None and r.result != "ok" else None) or "pending"
            rows.append({"id": hole, "result": result, "attempts": r.attempts if r is not None else 0,
                         "torque_nm": _num(r.torque_nm) if r is not None else None,
                         "angle_deg": _num(r.angle_deg, 1) if r is not None else None,
                         "code": r.code if r is not None else "", "message": r.message if r is not None else ""})
        return rows

    def _safety(self, nodes: list[NodeView]) -> dict[str, Any]:
        stopped = bool(_bb(keys.SAFETY_STOPPED, False))
        holding = [n for n in nodes if n.kind == WaitForClear.__name__ and n.status == "RUNNING"]
        words = holding[0].feedback if holding else ""
        events = [{"source": e.source, "started_at": _num(e.started_at), "halted_at": _num(e.halted_at),
                   "cleared_at": _num(e.cleared_at), "message": e.message}
                  for e in (_bb(keys.SAFETY_EVENTS, []) or [])]
        return {"stopped": stopped, "source": str(_bb(keys.SAFETY_SOURCE, "") or ""), "holding": words,
                "awaiting_ack": stopped and "acknowledgement" in words and "waiting" in words,
                "ack_channels": self.ack_channels(), "events": events}

    # -- the server's thread ----------------------------------------------------------------
    @property
    def version(self) -> int:
        return self._version

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            out = dict(self._published)
            ended = self._ended
        out["variant"] = self.variant
        out["control"] = self.control_status()
        out["problem"] = self.problem
        if ended is not None:
            out["run"], out["ended"] = "ended", ended
        elif out["control"]["paused"]:
            out["run"] = "paused"
        return out

    def image_sources(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._images)


def _waiting_for(nodes: list[NodeView]) -> list[str]:
    """The running leaves and their own words: what the cell is doing or waiting for now."""
    return [f"{n.name}: {n.feedback}" if n.feedback else n.name for n in nodes if n.leaf and n.status == "RUNNING"]
