"""The cycle's recorded state, as leaves see it: what is done, what was tried, what is left open.

Leaves decide "already done?" against a :class:`CycleRecord` before touching a device, and write
each attempt and verdict to it before they report. The executive's SQLite journal
(``screwdrive.executive.journal.Journal``) is the durable implementation a real run resumes from;
:class:`MemoryRecord` keeps the same state in memory for runs that need no file (building and
checking a tree, unit tests). Both follow the same rules:

- a hole's verdict is ``ok``, ``nok`` or ``operator`` (a person must look); no verdict: still to do;
- an attempt is ``started`` when it is opened and ``ok``, ``nok`` or ``unknown`` once finished;
  a started attempt without an outcome is *open* (a crash or a halt mid-tightening);
- ``finish_attempt`` with ``hole_status`` sets the attempt's outcome and the hole's verdict in one
  step, so neither can be recorded without the other;
- attempt counts include every attempt of the hole, open ones too;
- a counter a tree relies on (a ``retry`` node's failures) is kept here too, by a key naming
  the node (and the hole it works on), so a restarted run continues the count instead of
  granting a fresh budget. A counter never set is 0.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

from screwdrive.devices.clock import Clock

#: A finished hole's verdict.
HOLE_VERDICTS = ("ok", "nok", "operator")
#: An attempt's state: ``started`` until its outcome is recorded.
ATTEMPT_STATES = ("started", "ok", "nok", "unknown")


class OpenAttempt(Protocol):
    """What a leaf reads of an attempt left open: which one it is, and the controller's result
    counter before it started (to tell whether the screwdriver produced a result since)."""

    @property
    def id(self) -> int: ...

    @property
    def result_seq_before(self) -> int | None: ...


@runtime_checkable
class CycleRecord(Protocol):
    """The recorded state of the cycle being run: hole verdicts, tightening attempts, and the
    registered hole targets. Every method answers for the current cycle only."""

    def hole_status(self, hole_id: str) -> str | None:
        """'ok', 'nok', 'operator', or None while the hole is still to do."""
        ...

    def set_hole_status(self, hole_id: str, status: str, message: str = "") -> None:
        """Record (or replace) the hole's verdict."""
        ...

    def attempt_count(self, hole_id: str) -> int:
        """How many tightening attempts the hole has had, open ones included."""
        ...

    def open_attempt(self, hole_id: str) -> OpenAttempt | None:
        """The hole's latest attempt that started but has no outcome, or None."""
        ...

    def start_attempt(self, hole_id: str, program: int, target_pose: np.ndarray,
                      result_seq_before: int | None) -> int:
        """Open an attempt (state ``started``) before the screwdriver starts; its id."""
        ...

    def finish_attempt(self, attempt_id: int, state: str, *, torque_nm: float | None = None,
                       angle_deg: float | None = None, code: str = "", message: str = "",
                       attained_pose: np.ndarray | None = None, misalignment_mm: float | None = None,
                       result_seq: int | None = None, hole_status: str | None = None,
                       hole_message: str = "") -> None:
        """Record an attempt's outcome and, with ``hole_status``, the hole's verdict with it."""
        ...

    def save_registration(self, targets: dict[str, np.ndarray], base_pose: np.ndarray, marker: str,
                          method: str) -> None:
        """The cycle's hole targets (T_B_TCP) and where the base stood when the part was imaged."""
        ...

    def registration(self) -> tuple[dict[str, np.ndarray], np.ndarray, str] | None:
        """(targets, base pose, docking marker) saved for this cycle, or None."""
        ...

    def counter(self, key: str) -> int:
        """The cycle's counter ``key`` (0 when never counted)."""
        ...

    def increment_counter(self, key: str) -> int:
        """Add one to the cycle's counter ``key`` and return its new value (one durable write)."""
        ...

    def reset_counter(self, key: str) -> None:
        """Set the cycle's counter ``key`` back to 0."""
        ...


@dataclass(frozen=True)
class MemoryAttempt:
    """One attempt as :class:`MemoryRecord` keeps it (the journal's attempt row, less the cycle).
    Poses are left out of equality: arrays do not compare to one truth value."""

    id: int
    hole_id: str
    attempt: int  # 1 for the hole's first attempt
    state: str
    program: int | None = None
    target_pose: np.ndarray | None = field(default=None, compare=False)
    result_seq_before: int | None = None
    started_at: float | None = None
    torque_nm: float | None = None
    angle_deg: float | None = None
    code: str = ""
    message: str = ""
    attained_pose: np.ndarray | None = field(default=None, compare=False)
    misalignment_mm: float | None = None
    result_seq: int | None = None
    finished_at: float | None = None


@dataclass(frozen=True)
class MemoryVerdict:
    """A hole's verdict, with the attempt count when it was given."""

    status: str
    attempts: int
    message: str = ""


def _pose(T: np.ndarray | None) -> np.ndarray | None:
    # A copy: the caller's array may change after it is recorded.
    return None if T is None else np.array(T, dtype=float)


class MemoryRecord:
    """A :class:`CycleRecord` in memory: one cycle, gone with the process.

    ``clock`` (optional) stamps attempts as the journal does; without it they carry no times.
    """

    def __init__(self, clock: Clock | None = None) -> None:
        self.clock = clock
        self._attempts: dict[int, MemoryAttempt] = {}
        self._verdicts: dict[str, MemoryVerdict] = {}
        self._registration: tuple[dict[str, np.ndarray], np.ndarray, str] | None = None
        self._counters: dict[str, int] = {}
        self._ids = itertools.count(1)

    def _now(self) -> float | None:
        return self.clock.now() if self.clock is not None else None

    # -- holes ------------------------------------------------------------------------------
    def hole_status(self, hole_id: str) -> str | None:
        verdict = self._verdicts.get(hole_id)
        return verdict.status if verdict is not None else None

    def set_hole_status(self, hole_id: str, status: str, message: str = "") -> None:
        self._verdicts[hole_id] = MemoryVerdict(status, self.attempt_count(hole_id), message)

    def verdicts(self) -> dict[str, MemoryVerdict]:
        """Every hole's verdict so far (for tests and reports)."""
        return dict(self._verdicts)

    # -- attempts ---------------------------------------------------------------------------
    def attempt_count(self, hole_id: str) -> int:
        return sum(1 for a in self._attempts.values() if a.hole_id == hole_id)

    def open_attempt(self, hole_id: str) -> MemoryAttempt | None:
        started = [a for a in self._attempts.values() if a.hole_id == hole_id and a.state == "started"]
        return max(started, key=lambda a: a.id) if started else None

    def start_attempt(self, hole_id: str, program: int, target_pose: np.ndarray,
                      result_seq_before: int | None) -> int:
        attempt = MemoryAttempt(next(self._ids), hole_id, self.attempt_count(hole_id) + 1, "started",
                                program=program, target_pose=_pose(target_pose),
                                result_seq_before=result_seq_before, started_at=self._now())
        self._attempts[attempt.id] = attempt
        return attempt.id

    def finish_attempt(self, attempt_id: int, state: str, *, torque_nm: float | None = None,
                       angle_deg: float | None = None, code: str = "", message: str = "",
                       attained_pose: np.ndarray | None = None, misalignment_mm: float | None = None,
                       result_seq: int | None = None, hole_status: str | None = None,
                       hole_message: str = "") -> None:
        if attempt_id not in self._attempts:
            raise KeyError(f"no attempt #{attempt_id} in this record")
        finished = replace(self._attempts[attempt_id], state=state, torque_nm=torque_nm, angle_deg=angle_deg,
                           code=code, message=message, attained_pose=_pose(attained_pose),
                           misalignment_mm=misalignment_mm, result_seq=result_seq, finished_at=self._now())
        self._attempts[attempt_id] = finished
        if hole_status is not None:  # the same write as the outcome, as in the journal's transaction
            self._verdicts[finished.hole_id] = MemoryVerdict(hole_status, self.attempt_count(finished.hole_id),
                                                             hole_message)

    def attempts(self, hole_id: str | None = None) -> list[MemoryAttempt]:
        """Attempts in the order they were started, of one hole or of all (for tests and reports)."""
        return [a for _, a in sorted(self._attempts.items()) if hole_id is None or a.hole_id == hole_id]

    # -- registration -----------------------------------------------------------------------
    def save_registration(self, targets: dict[str, np.ndarray], base_pose: np.ndarray, marker: str,
                          method: str) -> None:
        self._registration = ({h: np.array(T, dtype=float) for h, T in targets.items()},
                              np.array(base_pose, dtype=float), marker or "")

    def registration(self) -> tuple[dict[str, np.ndarray], np.ndarray, str] | None:
        if self._registration is None:
            return None
        targets, base_pose, marker = self._registration
        return {h: T.copy() for h, T in targets.items()}, base_pose.copy(), marker

    # -- counters ---------------------------------------------------------------------------
    def counter(self, key: str) -> int:
        return self._counters.get(key, 0)

    def increment_counter(self, key: str) -> int:
        self._counters[key] = self.counter(key) + 1
        return self._counters[key]

    def reset_counter(self, key: str) -> None:
        self._counters.pop(key, None)

    def counters(self) -> dict[str, int]:
        """Every counter that is not 0 (for tests and reports)."""
        return dict(self._counters)
