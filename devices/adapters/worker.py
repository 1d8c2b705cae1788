"""Shared plumbing of the real adapters: jobs written by a worker thread, read by ``poll()``.

No tick may block (docs/architecture.md): every real adapter does its network or serial I/O on its own
background threads. A command creates a :class:`ThreadJob` at once, hands the work to the
adapter's :class:`Worker`, and returns the job; the work updates the job as it goes and the
behaviour's ``poll()`` only reads the latest state under a lock.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from screwdrive.devices.interfaces import DeviceError, JobState

log = logging.getLogger(__name__)


class JobCancelled(Exception):
    """Raised inside work when its job was cancelled, to unwind the worker quietly."""


class ThreadJob:
    """A :class:`screwdrive.devices.interfaces.Job` whose state a worker thread writes.

    ``on_cancel`` runs once on the adapter's worker (never in the caller's tick), e.g. to stopL
    the arm or delete a queued mission. Once terminal, the state never changes again.
    """

    def __init__(self, device: str, what: str, worker: Worker | None = None,
                 on_cancel: Callable[[], None] | None = None) -> None:
        self.device = device
        self.what = what
        self._lock = threading.Lock()
        self._state = JobState("running", 0.0, f"{device}: {what}: starting")
        self._cancel_requested = threading.Event()
        self._finished = threading.Event()
        self._worker = worker
        self._on_cancel = on_cancel

    # -- reader side (the tick) ----------------------------------------------------------------
    def poll(self) -> JobState:
        with self._lock:
            return self._state

    def cancel(self) -> None:
        with self._lock:
            if self._state.done:
                return
            self._state = JobState("cancelled", self._state.progress, f"{self.device}: {self.what}: cancelled")
        self._cancel_requested.set()
        self._finished.set()
        if self._on_cancel is not None and self._worker is not None:
            self._worker.submit_quiet(self._on_cancel, f"cancel {self.what}")

    # -- writer side (the worker) --------------------------------------------------------------
    @property
    def cancelled(self) -> bool:
        return self._cancel_requested.is_set()

    def check_cancelled(self) -> None:
        if self._cancel_requested.is_set():
            raise JobCancelled()

    def wait_cancelled(self, seconds: float) -> bool:
        """Sleep up to ``seconds``, waking early (True) if the job is cancelled."""
        return self._cancel_requested.wait(seconds)

    def wait_finished(self, seconds: float) -> bool:
        """Sleep up to ``seconds``, waking early (True) once the job is terminal (done or cancelled)."""
        return self._finished.wait(seconds)

    def running(self, message: str, progress: float | None = None) -> None:
        with self._lock:
            if self._state.done:
                return
            p = self._state.progress if progress is None else max(0.0, min(1.0, float(progress)))
            self._state = JobState("running", p, f"{self.device}: {message}")

    def succeed(self, message: str, result: object = None) -> None:
        self._finish(JobState("succeeded", 1.0, f"{self.device}: {message}", None, result))

    def fail(self, code: str, message: str, result: object = None) -> None:
        self._finish(JobState("failed", self.poll().progress, f"{self.device}: {message}", code, result))

    def _finish(self, state: JobState) -> None:
        with self._lock:
            if not self._state.done:
                self._state = state
        self._finished.set()


class Worker:
    """The background threads of one adapter (a small pool: a long mission poll must not hold up
    a stop). Work that raises fails its job with a message instead of escaping anywhere."""

    def __init__(self, device: str, threads: int = 3) -> None:
        self.device = device
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix=f"screwdrive-{device}")
        self._closed = False

    def run_job(self, job: ThreadJob, work: Callable[[ThreadJob], None]) -> ThreadJob:
        """Run ``work(job)`` in the background; return ``job`` at once."""
        if self._closed:
            job.fail("closed", "adapter is closed")
            return job

        def body() -> None:
            try:
                work(job)
            except JobCancelled:
                pass
            except DeviceError as exc:
                job.fail(exc.fault, exc.message)
            except Exception as exc:  # an adapter bug still ends as a failed job, never a hang
                log.exception("%s: %s crashed", self.device, job.what)
                job.fail("internal", f"{job.what}: {type(exc).__name__}: {exc}")
            else:
                if not job.poll().done:
                    job.succeed(f"{job.what}: done")

        try:
            self._pool.submit(body)
        except RuntimeError:  # pool shut down between the check and the submit
            job.fail("closed", "adapter is closed")
        return job

    def submit_quiet(self, fn: Callable[[], object], what: str) -> None:
        """Fire and forget; errors are logged (used for cancel and stop)."""
        if self._closed:
            return

        def body() -> None:
            try:
                fn()
            except Exception as exc:
                log.warning("%s: %s failed: %s", self.device, what, exc)

        with contextlib.suppress(RuntimeError):
            self._pool.submit(body)

    def close(self) -> None:
        self._closed = True
        self._pool.shutdown(wait=False, cancel_futures=True)
