"""Ticks a tree at a fixed rate on the run's one clock until it finishes, a time limit, or a signal.

On a virtual clock the runner *is* time: each tick advances the clock by one period, so a
simulated minute takes as long as its ticks take to compute. On the wall clock it sleeps to
hold the rate. Ctrl-C / SIGTERM halt the tree: ``root.stop(INVALID)`` calls ``terminate()`` on
every running behaviour, which is where devices are told to stop.
"""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Literal

import py_trees
from py_trees.common import Status

from screwdrive.devices.clock import Clock
from screwdrive.executive.run.observer import StatusObserver, Subscriber

Outcome = Literal["success", "failure", "time_limit", "interrupted"]


@dataclass
class RunResult:
    """How a run ended."""

    outcome: Outcome
    ticks: int
    time_s: float  # on the run's clock (virtual or wall)
    wall_s: float
    message: str = ""
    signal_name: str = ""
    extra: dict = field(default_factory=dict)


class StopRequest:
    """Set from a signal handler; the runner checks it between ticks (handlers must not tick)."""

    def __init__(self) -> None:
        self.signal_name = ""
        self.reason = ""

    def __bool__(self) -> bool:
        return bool(self.signal_name)

    def request(self, signal_name: str, reason: str = "") -> None:
        """``reason``: who halted, in words, when it was not a signal (the operator panel's abort
        takes the same path as SIGINT and names ``signal_name`` SIGINT)."""
        self.reason = reason
        self.signal_name = signal_name


@contextlib.contextmanager
def halt_on_signals(stop: StopRequest) -> Iterator[StopRequest]:
    """Route SIGINT and SIGTERM to ``stop`` for the duration (main thread only)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {}

    def handler(signum, frame):
        stop.request(signal.Signals(signum).name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def wait_for_signal(poll_s: float = 0.2) -> str:
    """Block until SIGINT or SIGTERM (for long-running servers: emulators, the station); returns
    the signal's name."""
    stop = StopRequest()
    with halt_on_signals(stop):
        while not stop:
            time.sleep(poll_s)
    return stop.signal_name


TickHandler = Callable[[py_trees.trees.BehaviourTree], None]


@dataclass
class Runner:
    """Ticks ``tree`` every ``1 / rate_hz`` seconds of ``clock`` until done.

    ``observer`` is the tree's one ``StatusObserver``: ``runner.subscribe(fn)`` has ``fn`` called
    with each tick's status changes (progress lines, tracer, harness) without walking the tree.
    ``post_tick`` handlers run after every tick with the tree itself (for checks that read the
    tree's count or stop the run); ``max_time_s`` is measured on the run's clock, less the time the
    run was held (paused by the operator).
    """

    tree: py_trees.trees.BehaviourTree
    clock: Clock
    rate_hz: float = 20.0
    max_time_s: float | None = None
    post_tick: list[TickHandler] = field(default_factory=list)
    stop: StopRequest = field(default_factory=StopRequest)
    #: called between ticks, before each one: may hold the run there (the operator panel's pause and
    #: its pacing of virtual time) and returns True when it held, so the tick rate starts afresh
    #: instead of catching up with a burst of ticks
    hold: Callable[[], bool] | None = None
    observer: StatusObserver = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")
        self.observer = StatusObserver.attach(self.tree)

    def subscribe(self, subscriber: Subscriber) -> Subscriber:
        """Call ``subscriber(TickChanges)`` after every tick (see ``screwdrive.executive.run.observer``)."""
        return self.observer.subscribe(subscriber)

    def halt(self) -> None:
        """Stop every running behaviour (their terminate() stops the devices)."""
        self.tree.root.stop(Status.INVALID)

    def run(self) -> RunResult:
        period = 1.0 / self.rate_hz
        start, wall0 = self.clock.now(), time.perf_counter()
        ticks = 0
        outcome: Outcome | None = None
        message = ""
        schedule = start  # when tick 0 was due: moved on by a hold, so a pause is not caught up
        held_s = 0.0  # clock time spent held (paused): not run time, so not held against max_time_s
        while outcome is None:
            if not self.stop and self.hold is not None:
                before = self.clock.now()
                if self.hold():
                    held_s += self.clock.now() - before
                    schedule = self.clock.now() - ticks * period
            if self.stop:
                outcome, message = "interrupted", f"halted by {self.stop.reason or self.stop.signal_name}"
                break
            self.tree.tick(post_tick_handler=self._post_tick)
            ticks += 1
            status = self.tree.root.status
            if status == Status.SUCCESS:
                outcome, message = "success", "tree succeeded"
            elif status == Status.FAILURE:
                outcome = "failure"
                message = failure_reason(self.tree.root)
            elif self.max_time_s is not None and self.clock.now() - start - held_s + period > self.max_time_s + 1e-9:
                outcome, message = "time_limit", f"time limit of {self.max_time_s:g} s reached"
            else:
                self.clock.sleep_until(schedule + ticks * period)
        if outcome in ("interrupted", "time_limit"):
            self.halt()
        return RunResult(outcome, ticks, self.clock.now() - start, time.perf_counter() - wall0, message,
                         self.stop.signal_name)

    def _post_tick(self, tree: py_trees.trees.BehaviourTree) -> None:
        for handler in self.post_tick:
            handler(tree)


def node_path(node: py_trees.behaviour.Behaviour) -> str:
    parts = []
    at: py_trees.behaviour.Behaviour | None = node
    while at is not None:
        parts.append(at.name)
        at = at.parent
    return "/".join(reversed(parts))


def failure_reason(root: py_trees.behaviour.Behaviour) -> str:
    """Why the tree failed, for a person: follow the failure down from the root (a sequence's failed
    child, a selector's last one, a decorator's child) and report the deepest node on that path
    that said why."""
    node: py_trees.behaviour.Behaviour | None = root
    best: py_trees.behaviour.Behaviour | None = None
    while node is not None:
        if node.feedback_message:
            best = node
        failed = [c for c in getattr(node, "children", []) if c.status == Status.FAILURE]
        node = failed[-1] if failed else None
    if best is None:
        return "tree failed"
    return f"{node_path(best)}: {best.feedback_message}"
