"""Perception as a job: computed off the tick on a real cell, inline (and so deterministic) on the twin.

A station or arm image takes tens of milliseconds to process. On the wall clock that would stall
the tree, so it runs on the session's worker thread (OpenCV and onnxruntime release the GIL) and
the leaf polls it like any device job. On the virtual clock the runner waits for each tick anyway,
so computing inline keeps a seeded run exactly reproducible.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from screwdrive.behaviours.framework.context import Context
from screwdrive.devices.interfaces import DoneJob, Job, JobState


class FutureJob:
    """A Job backed by a concurrent.futures Future."""

    def __init__(self, future: Future, what: str):
        self._future, self._what = future, what

    def poll(self) -> JobState:
        if not self._future.done():
            return JobState("running", message=f"computing {self._what}")
        if self._future.cancelled():
            return JobState("cancelled", message=f"{self._what} cancelled")
        exc = self._future.exception()
        if exc is not None:
            return JobState("failed", message=f"{self._what}: {type(exc).__name__}: {exc}", code="COMPUTE_ERROR")
        return JobState("succeeded", 1.0, result=self._future.result())

    def cancel(self) -> None:
        self._future.cancel()  # a computation already under way finishes and is dropped


def start_compute(ctx: Context, what: str, fn: Callable[..., Any], *args: Any) -> Job:
    """Run ``fn(*args)`` as a job: on ``ctx.executor`` if there is one, else now."""
    if ctx.executor is not None:
        return FutureJob(ctx.executor.submit(fn, *args), what)
    try:
        return DoneJob(JobState("succeeded", 1.0, result=fn(*args)))
    except Exception as exc:  # perception raising is a FAILURE of the leaf, never of the tick
        return DoneJob(JobState("failed", message=f"{what}: {type(exc).__name__}: {exc}", code="COMPUTE_ERROR"))
