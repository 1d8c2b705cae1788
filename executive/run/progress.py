"""Progress lines for a person following a run: a line whenever a step starts running, moves on to
another of its sub-states, or fails, and a line of its own for each safety stop and its clearance.

A subscriber of the tree's ``StatusObserver`` (``runner.subscribe(Progress(clock))``): it reads
only the tick's status changes and the safety events ``safety_stopped`` and ``halt_motion``
publish on the blackboard, never walks the tree. Each line has the run's clock time, the step, the
cycle's phase (hole k of n) and the step's own words; a later sub-state of a running step leaves
the status column blank::

    [   37.70 s] RUNNING  Tighten [hole 3 (3 of 8)] — screwdriver: selecting
    [   37.95 s]          Tighten [hole 3 (3 of 8)] — screwdriver: tightening
    [   38.10 s] SAFETY STOP: arm protective stop at 38.10 s — arm protective stop
    [   38.10 s] RUNNING  Wait for clearance [hole 3 (3 of 8)] — arm protective stop: no unlock before 5 s after it
    [   44.20 s] SAFETY CLEARED: arm protective stop, cleared after 6.10 s
"""

from __future__ import annotations

import re
import sys
from collections.abc import Sequence
from typing import TextIO

import py_trees
from py_trees.common import Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.results import SafetyEvent
from screwdrive.behaviours.safety import SafetyStopped
from screwdrive.devices.clock import Clock
from screwdrive.executive.run.observer import StatusChange, TickChanges

#: Conditions whose FAILURE is an ordinary "no" (the safety check answers "clear" every tick of a
#: normal run), not a step that failed: no line for them.
QUIET_FAILURES: tuple[type[py_trees.behaviour.Behaviour], ...] = (SafetyStopped,)

# A device job's share done, which a leaf appends to its words: the figure of the tick the line is
# printed in (nearly always 0% when a sub-state begins), so it is left out of the line.
_SHARE_DONE = re.compile(r"\s*\(\d+%\)$")
# Figures that count within one sub-state ("3.5 s left", "step 2"): a new figure is not a new sub-state.
_FIGURE = re.compile(r"\d+(?:\.\d+)?")


def words(feedback: str) -> str:
    """A leaf's words as a progress line shows them: without its share done."""
    return _SHARE_DONE.sub("", feedback)


def sub_state(feedback: str) -> str:
    """What a running leaf is doing, with the figures that count within it masked: a line is due
    when this changes ("selecting" -> "tightening"), not when a figure moves on."""
    return _FIGURE.sub("#", words(feedback))


class Progress:
    """Prints ``RUNNING`` when a leaf starts running, a blank-status line when a running leaf moves
    to another sub-state, ``FAILURE`` when a leaf fails, and ``SAFETY STOP`` / ``SAFETY CLEARED``
    lines for the stops the safety branch records.

    Only leaves: composites and decorators echo their children. ``quiet_failures``: behaviour
    classes whose failures are answers, not faults.
    """

    def __init__(self, clock: Clock, stream: TextIO | None = None,
                 quiet_failures: tuple[type[py_trees.behaviour.Behaviour], ...] = QUIET_FAILURES) -> None:
        self.clock = clock
        self.stream = stream
        self.quiet_failures = quiet_failures
        self._phase_before: object = None  # the phase when this tick began
        self._stops_seen = 0  # safety events already announced
        self._clearances_seen: set[int] = set()  # indexes of the events whose clearance was announced

    def __call__(self, tick: TickChanges) -> None:
        storage = py_trees.blackboard.Blackboard.storage
        phase = storage.get(keys.PHASE)
        before, self._phase_before = self._phase_before, phase
        events = storage.get(keys.SAFETY_EVENTS)
        self._safety(events if isinstance(events, list) else [])  # first: it is why the tree changed course
        for change in tick.changes:
            if change.node.children:
                continue
            if change.status_changed and self._news(change):
                # A step that finished in this tick worked in the phase the tick began in: the hole loop
                # moves on to the next hole (and rewrites the phase) in the very tick its child fails.
                shown = phase if change.new == Status.RUNNING or not before else before
                self._line(change, change.new.value, f" [{shown}]" if shown else "")
            elif (not change.status_changed and change.new == Status.RUNNING
                  and sub_state(change.feedback) != sub_state(change.old_feedback)):
                self._line(change, "", f" [{phase}]" if phase else "")

    def _news(self, change: StatusChange) -> bool:
        if change.new == Status.RUNNING:
            return True
        return change.new == Status.FAILURE and not isinstance(change.node, self.quiet_failures)

    def _safety(self, events: Sequence[SafetyEvent]) -> None:
        if len(events) < self._stops_seen:  # another run's record (the blackboard was cleared)
            self._stops_seen, self._clearances_seen = 0, set()
        for i, event in enumerate(events):
            what = event.source.replace("_", " ")
            if i >= self._stops_seen:
                self._stops_seen = i + 1
                said = f" — {event.message}" if event.message else ""
                self._print(f"SAFETY STOP: {what} at {event.started_at:.2f} s{said}")
            if event.cleared_at is not None and i not in self._clearances_seen:
                self._clearances_seen.add(i)
                self._print(f"SAFETY CLEARED: {what}, cleared after {event.cleared_at - event.started_at:.2f} s")

    def _line(self, change: StatusChange, status: str, where: str) -> None:
        shown = words(change.feedback)
        self._print(f"{status:<8} {change.node.name}{where}" + (f" — {shown}" if shown else ""))

    def _print(self, text: str) -> None:
        # stderr looked up at print time, so pytest's capsys (which swaps sys.stderr) sees the lines
        print(f"[{self.clock.now():8.2f} s] {text}", file=self.stream or sys.stderr)
