"""The shape every device-driving leaf shares: start asynchronous jobs, poll them, stop on preemption.

A subclass says what "already done" means against recorded state and which device commands to
issue; this base runs them one after another without ever blocking a tick, turns device
errors into FAILURE with a message, and cancels the running job when the leaf is preempted.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

import py_trees
from py_trees.common import Status

from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.registry import NodeParams, attach_ports
from screwdrive.devices.interfaces import DeviceError, Job, JobState

Step = Callable[[], Job]
P = TypeVar("P", bound=NodeParams)


class DeviceJob(py_trees.behaviour.Behaviour, Generic[P]):
    """Base of leaves that run a short list of device jobs in order.

    Subclasses override ``steps()`` (return [] when the work is already done: idempotence) and,
    when they need to, ``finished(state)`` for the last job's result. The base stores ``params``
    and ``ctx`` and attaches ``self.bb`` with the node's declared ports. They override nothing of
    py_trees' own beyond what this base does.

    ``P`` is the leaf's parameter schema, so ``self.params`` has its fields' types: a leaf names
    its own nested class, ``class Dock(DeviceJob["Dock.Params"])`` (quoted: the class is being
    defined), or ``DeviceJob[NoParams]`` when it takes none.
    """

    def __init__(self, name: str, params: P, ctx: Context):
        super().__init__(name=name)
        self.params, self.ctx = params, ctx
        self.bb = attach_ports(self)  # exactly the blackboard keys the node declares
        self._steps: list[Step] = []
        self._job: Job | None = None
        self._failed = ""

    # -- hooks for subclasses ---------------------------------------------------------------
    def steps(self) -> list[Step]:
        """Device commands to issue in order; [] if recorded state says the work is done."""
        return []

    def finished(self, state: JobState) -> Status:
        """Called with the last job's final state when it succeeded."""
        return Status.SUCCESS

    def failed(self, state: JobState) -> None:
        """Called with a job's final state when it failed or was cancelled by the device."""

    def nothing_to_do(self) -> Status:
        """The status when ``steps()`` returned nothing (recorded state says the work is done)."""
        self.feedback_message = "already done"
        return Status.SUCCESS

    # -- py_trees -----------------------------------------------------------------------------
    def initialise(self) -> None:
        self._job, self._failed = None, ""
        try:
            self._steps = list(self.steps())
            self._next()
        except DeviceError as exc:
            self._failed = str(exc)

    def update(self) -> Status:
        if self._failed:
            self.feedback_message = self._failed
            return Status.FAILURE
        if self._job is None:
            return self.nothing_to_do()
        try:
            state = self._job.poll()
            while state.status == "succeeded" and self._steps:
                self._next()
                state = self._job.poll()
        except DeviceError as exc:
            self.feedback_message = str(exc)
            return Status.FAILURE
        if state.status == "running":
            self.feedback_message = state.message or "running"
            if state.progress:
                self.feedback_message += f" ({state.progress:.0%})"
            return Status.RUNNING
        self._job = None  # finished: nothing left to cancel
        if state.status == "succeeded":
            return self.finished(state)
        self.feedback_message = state.message or f"{state.status} ({state.code})"
        self.failed(state)
        return Status.FAILURE

    def terminate(self, new_status: Status) -> None:
        # Preempted (a safety stop, a timeout, a halt): stop what this leaf started. Called again
        # on an INVALID node by py_trees, so it must be safe to repeat.
        job, self._job = self._job, None
        if new_status == Status.INVALID and job is not None:
            try:
                job.cancel()
            except DeviceError as exc:
                self.logger.warning(f"{self.name}: cancel failed: {exc}")

    def _next(self) -> None:
        self._job = self._steps.pop(0)() if self._steps else self._job
