"""The operator's commands, applied between ticks on the runner's own thread.

The server's thread only queues a :class:`Command`; :meth:`PanelControl.hold` (the runner's
``hold`` hook, called before every tick) applies the queue, so the journal, the blackboard and the
devices are touched from one thread only, and never in the middle of a tick.

What each command does, and why it is safe:

- **pause**: the runner stops ticking before its next tick. No leaf advances and nothing new
  starts: no next step of a leaf, no next leaf. A device command already under way is not
  interrupted: a move finishes at its target and a rundown ends with its result (aborting it would
  leave a tightening of unknown outcome); on the twin, whose devices live on the virtual clock,
  they hold exactly where they are. The devices' own safety controllers keep working; a stop that
  happens during a pause is seen by the safety branch on the first tick after resume, which halts
  everything before any leaf runs. Ctrl-C, SIGTERM and the panel's abort still end a paused run.
- **resume**: ticking starts again, at the tick rate (no burst of ticks to catch up).
- **abort**: the same path as SIGINT: the runner's stop request, so every running behaviour is
  terminated (its device stopped) and the run ends ``interrupted`` with status 130.
- **acknowledge**: an operator acknowledgement at the run's clock time, on the cell's operator
  channels (``Cell.operator_channels``), the same question the safety hold asks of the
  workstation's button and the console: it unlocks a protective stop or a reset e-stop only when
  the tree's own recovery rule says it may.
- **retry** / **skip**: only for a hole flagged ``operator`` (a tightening of unknown outcome that
  a person has checked). Retry makes the hole to do again with a fresh retry budget (the hole loop
  screws it when it comes back to it, or ``run --resume`` when the loop has finished); skip gives
  it the verdict ``nok`` ("skipped by NAME"), so it is never screwed in this cycle.

Every command, refused ones included, is journaled (``operator_actions``) with who, where from,
the UTC wall time, the run's clock time and the tick.
"""

from __future__ import annotations

import concurrent.futures
import queue
import threading
import time
from dataclasses import dataclass, replace
from typing import Any

import py_trees

from screwdrive.behaviours import keys
from screwdrive.behaviours.results import HoleResult
from screwdrive.devices.clock import Clock
from screwdrive.executive.journal import Journal
from screwdrive.executive.run.runner import StopRequest

ACTIONS = ("pause", "resume", "abort", "acknowledge", "retry", "skip")
HOLE_ACTIONS = ("retry", "skip")
CHANNEL_NAME = "the operator panel"
POLL_S = 0.05  # how often a held run looks at its queue (wall seconds)
MAX_WHO = 64


class CommandError(ValueError):
    """A command that cannot even be queued (an unknown action, no name)."""


@dataclass(frozen=True)
class Command:
    action: str
    who: str
    origin: str = ""
    hole_id: str = ""


@dataclass(frozen=True)
class Answer:
    ok: bool
    message: str
    tick: int | None = None


def command(action: str, who: object, origin: str = "", hole_id: object = "") -> Command:
    """A checked command: a known action, who gave it (a name of at most 64 printable
    characters), and the hole for retry and skip."""
    if action not in ACTIONS:
        raise CommandError(f"unknown action {action!r} (one of {', '.join(ACTIONS)})")
    name = str(who or "").strip()
    if not name or len(name) > MAX_WHO or not name.isprintable():
        raise CommandError(f"say who you are: a name of 1-{MAX_WHO} printable characters")
    hole = str(hole_id or "").strip()
    if action in HOLE_ACTIONS and not hole:
        raise CommandError(f"{action} needs a hole")
    return Command(action, name, origin, hole if action in HOLE_ACTIONS else "")


class PanelControl:
    """Pause, pacing, acknowledgements and hole decisions for one run.

    ``speed``: on a virtual clock, how many virtual seconds pass per wall second while the panel
    is up, so a person can follow the twin (0: unpaced, as fast as the ticks compute). On a wall
    clock it is ignored: the runner keeps the tick rate.
    """

    def __init__(self, *, clock: Clock, tree: py_trees.trees.BehaviourTree, journal: Journal,
                 stop: StopRequest, hole_ids: list[str], speed: float = 1.0) -> None:
        self.clock, self.tree, self.journal, self.stop = clock, tree, journal, stop
        self.hole_ids = list(hole_ids)
        self.speed = speed
        self.paused = False
        self.paused_at_tick: int | None = None
        self.closed = False
        self._acks: list[float] = []
        self._queue: queue.SimpleQueue[tuple[Command, concurrent.futures.Future[Answer]]] = queue.SimpleQueue()
        self._wake = threading.Event()
        self._lock = threading.Lock()
        self._wall_ref = time.perf_counter()
        self._virt_ref = clock.now()

    # -- any thread -------------------------------------------------------------------------
    def submit(self, cmd: Command) -> concurrent.futures.Future[Answer]:
        """Queue ``cmd`` for the runner's thread; the future has its answer once applied. An abort
        also requests the stop at once, so a run still connecting (not ticking yet) ends too."""
        future: concurrent.futures.Future[Answer] = concurrent.futures.Future()
        if self.closed:
            future.set_result(Answer(False, "the run has ended"))
            return future
        if cmd.action == "abort" and not self.stop:
            self.stop.request("SIGINT", f"the operator panel ({cmd.who})")
        self._queue.put((cmd, future))
        self._wake.set()
        return future

    def acknowledged(self, since: float) -> bool:
        """The operator channel: an acknowledgement on the panel at or after clock time ``since``."""
        with self._lock:
            return any(t >= since for t in self._acks)

    # -- the runner's thread ------------------------------------------------------------------
    def hold(self) -> bool:
        """The runner's hook before each tick: apply queued commands, hold while paused, pace
        virtual time. True when the run was held by a pause."""
        held = rebased = False
        while True:
            self._apply_queue()
            if self.stop:
                return held
            if self.paused:
                held = True
                self._sleep(POLL_S)
                continue
            if held and not rebased:
                self._rebase()
                rebased = True
            delay = self._pace_delay()
            if delay <= 0:
                return held
            self._sleep(min(delay, POLL_S))

    def apply(self) -> None:
        """Apply the queued commands now, without holding (the runner's thread)."""
        self._apply_queue()

    def close(self) -> None:
        """The run is over: journal what is still queued (an abort that ended it) and refuse the rest."""
        self._apply_queue(final=True)
        self.closed = True
        self._apply_queue(final=True)  # a command queued while closing

    def _sleep(self, seconds: float) -> None:
        self._wake.wait(seconds)
        self._wake.clear()

    def _rebase(self) -> None:
        self._wall_ref, self._virt_ref = time.perf_counter(), self.clock.now()

    def _pace_delay(self) -> float:
        if not self.clock.is_virtual or self.speed <= 0:
            return 0.0
        delay = self._wall_ref + (self.clock.now() - self._virt_ref) / self.speed - time.perf_counter()
        if delay < -0.5:  # ticks slower than the pace (heavy perception): carry on, never race to catch up
            self._rebase()
            return 0.0
        return delay

    def _apply_queue(self, final: bool = False) -> None:
        while True:
            try:
                cmd, future = self._queue.get_nowait()
            except queue.Empty:
                return
            try:
                answer = self._final(cmd) if final else self._apply(cmd)
            except Exception as exc:  # noqa: BLE001 - the page gets the reason; the run goes on
                answer = Answer(False, f"{type(exc).__name__}: {exc}")
            if not future.done():
                future.set_result(answer)

    def _final(self, cmd: Command) -> Answer:
        if cmd.action == "abort":
            return self._journaled(cmd, Answer(True, "aborted: every running behaviour was stopped"))
        return Answer(False, "the run has ended")

    def _apply(self, cmd: Command) -> Answer:
        tick = self.tree.count
        if cmd.action == "pause":
            if self.paused:
                return self._journaled(cmd, Answer(False, f"already paused since tick {self.paused_at_tick}", tick))
            self.paused, self.paused_at_tick = True, tick
            return self._journaled(cmd, Answer(True, f"paused after tick {tick}: nothing new starts", tick))
        if cmd.action == "resume":
            if not self.paused:
                return self._journaled(cmd, Answer(False, "not paused", tick))
            self.paused, self.paused_at_tick = False, None
            return self._journaled(cmd, Answer(True, f"resumed at tick {tick}", tick))
        if cmd.action == "abort":
            return self._journaled(cmd, Answer(True, "aborted: every running behaviour is stopped", tick))
        if cmd.action == "acknowledge":
            now = self.clock.now()
            with self._lock:
                self._acks.append(now)
            return self._journaled(cmd, Answer(True, f"acknowledged at {now:.2f} s", tick))
        return self._decide(cmd, tick)

    def _decide(self, cmd: Command, tick: int) -> Answer:
        hole = cmd.hole_id
        if hole not in self.hole_ids:
            return self._journaled(cmd, Answer(False, f"no hole {hole!r} in this part", tick))
        verdict = self.journal.hole_status(hole)
        if verdict != "operator":
            return self._journaled(cmd, Answer(False, f"hole {hole} is {verdict or 'still to do'}, not flagged "
                                                      "for the operator", tick))
        if cmd.action == "retry":
            answer = Answer(True, f"hole {hole} is to do again (fresh retry budget)", tick)
            self.journal.record_operator_action("retry", cmd.who, origin=cmd.origin, hole_id=hole, tick=tick,
                                                outcome=answer.message, retry_hole=True)
            _show_hole(hole, result="pending", message=f"retry by {cmd.who}")
            return answer
        message = f"skipped by {cmd.who} (was flagged for the operator)"
        answer = Answer(True, f"hole {hole} skipped: nok, not screwed in this cycle", tick)
        self.journal.record_operator_action("skip", cmd.who, origin=cmd.origin, hole_id=hole, tick=tick,
                                            outcome=answer.message, hole_status="nok", hole_message=message)
        _show_hole(hole, result="nok", message=message)
        return answer

    def _journaled(self, cmd: Command, answer: Answer) -> Answer:
        outcome = answer.message if answer.ok else f"refused: {answer.message}"
        self.journal.record_operator_action(cmd.action, cmd.who, origin=cmd.origin, hole_id=cmd.hole_id,
                                            tick=answer.tick if answer.tick is not None else self.tree.count,
                                            outcome=outcome)
        return answer

    def status(self) -> dict[str, Any]:
        """For the page: paused (since which tick), the pace, whether the run still takes commands."""
        return {"paused": self.paused, "paused_at_tick": self.paused_at_tick, "speed": self.speed,
                "virtual": self.clock.is_virtual, "accepting": not self.closed}


def _show_hole(hole_id: str, **changes: Any) -> None:
    """The hole's row on the blackboard follows the decision (the tracer and the report read it)."""
    storage = py_trees.blackboard.Blackboard.storage
    results = dict(storage.get(keys.HOLE_RESULTS) or {})
    results[hole_id] = replace(results.get(hole_id) or HoleResult(hole_id), **changes)
    py_trees.blackboard.Blackboard.set(keys.HOLE_RESULTS, results)
