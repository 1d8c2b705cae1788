"""The one clock of a run.

Every timeout, every device model and every journal timestamp reads the same clock: the
monotonic wall clock on a real cell, a virtual clock that the runner advances on the twin.
It lives in ``devices`` (the lowest layer that needs time) so the twin's devices and the
behaviours can both take it without importing the executive.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """Seconds since an arbitrary origin, never going backwards."""

    @property
    def is_virtual(self) -> bool: ...

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None:
        """Wait until ``now() >= t``: a real wait on a wall clock, a jump on a virtual one."""
        ...


class WallClock:
    """``time.monotonic()``, shifted so a run starts near zero."""

    is_virtual = False

    def __init__(self) -> None:
        self._origin = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._origin

    def sleep_until(self, t: float) -> None:
        delay = t - self.now()
        if delay > 0:
            time.sleep(delay)


class VirtualClock:
    """Simulated time, advanced only by whoever drives the run (the runner, a test)."""

    is_virtual = True

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"a clock never goes backwards (dt={dt})")
        self._t += dt

    def sleep_until(self, t: float) -> None:
        if t > self._t:
            self._t = float(t)
