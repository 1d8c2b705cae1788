"""Time on the executive's one clock: a ``wait`` leaf and a clock-aware ``timeout`` decorator.

py_trees' own ``Timeout`` and waits read ``time.monotonic()``, which is wrong on the twin's
virtual clock; these read ``ctx.clock`` instead.
"""

from __future__ import annotations

from typing import Literal

import py_trees
from py_trees.common import Status

from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.registry import NodeParams, register
from screwdrive.spec.schema import NonNegative, Positive


@register("timeout", kind="decorator", category="decorator")
class Timeout(py_trees.decorators.Timeout):
    """Fails its child (and stops it) when it runs longer than ``seconds`` on the executive's clock."""

    class Params(NodeParams):
        seconds: Positive

        def __post_init__(self) -> None:
            if self.seconds <= 0:
                raise ValueError(f"seconds must be > 0, got {self.seconds}")

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, params: Params, ctx: Context):
        super().__init__(name=name, child=child, duration=params.seconds)
        self.clock = ctx.clock

    def initialise(self) -> None:
        self.finish_time = self.clock.now() + self.duration
        self.feedback_message = ""

    def update(self) -> Status:
        now = self.clock.now()
        if self.decorated.status == Status.RUNNING and now >= self.finish_time:
            self.feedback_message = f"timed out after {self.duration:g} s"
            self.decorated.stop(Status.INVALID)
            return Status.FAILURE
        if self.decorated.status == Status.RUNNING:
            self.feedback_message = f"{self.finish_time - now:.1f} s left"
        return self.decorated.status


@register("wait", category="timing")
class Wait(py_trees.behaviour.Behaviour):
    """Stays RUNNING for ``seconds`` on the executive's clock, then returns ``then``."""

    class Params(NodeParams):
        seconds: NonNegative
        then: Literal["success", "failure"] = "success"

        def __post_init__(self) -> None:
            if self.seconds < 0:
                raise ValueError(f"seconds must be >= 0, got {self.seconds}")

    def __init__(self, name: str, params: Params, ctx: Context):
        super().__init__(name=name)
        self.params, self.clock = params, ctx.clock
        self._until = 0.0

    def initialise(self) -> None:
        self._until = self.clock.now() + self.params.seconds

    def update(self) -> Status:
        left = self._until - self.clock.now()
        if left > 1e-9:
            self.feedback_message = f"{left:.1f} s left"
            return Status.RUNNING
        return Status.SUCCESS if self.params.then == "success" else Status.FAILURE
