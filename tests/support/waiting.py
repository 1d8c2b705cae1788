"""Wait on adapter jobs and conditions with a wall-clock bound."""

from __future__ import annotations

import time


def wait_job(job, timeout_s: float = 5.0):
    deadline = time.monotonic() + timeout_s
    while not job.poll().done:
        if time.monotonic() > deadline:
            raise AssertionError(f"job still {job.poll()} after {timeout_s} s")
        time.sleep(0.01)
    return job.poll()


def wait_until(pred, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return bool(pred())
