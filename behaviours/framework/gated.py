"""A decorator that may decline to tick its child: py_trees' ``Decorator.tick`` with one gate.

py_trees' own ``EternalGuard`` overrides ``tick()`` the same way. Used where ticking the child would
itself be wrong: ``for_each_hole`` with no hole left (the child would run without a current hole),
``retry`` whose budget a previous run of the same cycle already spent (it would be one more try).
"""

from __future__ import annotations

from collections.abc import Iterator

import py_trees
from py_trees.common import Status


class GatedDecorator(py_trees.decorators.Decorator):
    """Ticks its child only while :meth:`child_may_run` says so; ``update()`` decides the status."""

    def child_may_run(self) -> bool:
        return True

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        if self.child_may_run():
            yield from self.decorated.tick()
        new_status = self.update()
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self
