"""Where a study's independent runs execute: this machine's process pool, or Ray.

A study (a campaign, a capability study, a scenario matrix) is a list of independent tasks, each a
picklable item handed to a module-level function that never raises (it turns its own failure into
a result). ``run_tasks`` runs them and returns the results in the order of the items, whatever
order they finished in, so a report built from them is the same on either executor; each task's
randomness comes from its own seed, never from where or when it ran.

- ``local``: ``jobs`` = 1 runs in this process; more runs a ``multiprocessing`` pool of ``jobs``.
- ``ray`` / ``ray:ADDRESS``: one Ray task per item, results taken as they finish (``ray.wait``).
  Plain ``ray`` starts a private local instance with ``num_cpus=jobs``; ``ray:ADDRESS`` joins an
  existing cluster (``ray.init(address=ADDRESS)``, e.g. ``ray:head:6379``), whose CPUs decide the
  parallelism. A task whose worker dies (a killed process, a lost node) is re-run elsewhere by
  Ray (``max_retries`` on system failures); every task signs in with a small ledger actor when
  it starts, so the run knows how many tasks started more than once (``TaskStats.retried``). A
  task lost for good after its retries becomes a failed result (``on_lost``), never a crash.

What reaches a Ray worker: the items themselves (file *paths*, seeds, overrides) and, through
``ship``, the files those paths name. A path inside the installed package's ``trees/`` folder
(shipped trees, subtrees, parts, cells, scenarios, models) becomes its shipped name, which every
worker resolves against its own installed copy of ``screwdrive`` (the same version must be
installed on every node: ``pip install 'screwdrive[cluster]'``). Any other file (an integrator's
own tree, part, cell or scenario) is shipped in Ray's ``runtime_env`` ``working_dir``: the
deepest folder holding all such files, zipped by Ray and unpacked as each worker's current
directory, so the path becomes relative to it and the files it refers to relatively come along.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import socket
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from screwdrive.spec.errors import UserError

T = TypeVar("T")
R = TypeVar("R")

#: How often Ray re-runs a task whose worker died (Ray's own default for tasks is 3).
RETRIES = 3

#: Left out of a shipped working_dir: journals, recordings, caches, version control.
SHIP_EXCLUDES = [".git", "**/__pycache__", "runs", "*.sqlite", "*.sqlite-*", "*.rrd", ".venv"]

INSTALL_HINT = "pip install 'screwdrive[cluster]' (or pip install 'ray>=2.40')"


class ExecutorError(UserError):
    """An executor that cannot be used as asked (a malformed --executor, Ray not installed, a
    cluster that cannot be reached)."""


@dataclass(frozen=True)
class Executor:
    """``--executor``: ``local``, ``ray`` (a local Ray instance) or ``ray`` at ``address``."""

    kind: str = "local"
    address: str | None = None

    @property
    def label(self) -> str:
        return self.kind + (f":{self.address}" if self.address else "")


LOCAL = Executor()


def parse_executor(text: str) -> Executor:
    """``local``, ``ray`` or ``ray:ADDRESS`` (``ray:HOST:PORT``, ``ray:auto``, ``ray:ray://HOST:10001``)."""
    head, _, rest = text.strip().partition(":")
    if head == "local" and not rest:
        return LOCAL
    if head == "ray":
        if _ and not rest.strip():
            raise ExecutorError(f"executor {text!r}: ray: needs an address after the colon (ray:HOST:6379)")
        return Executor("ray", rest.strip() or None)
    raise ExecutorError(f"executor {text!r}: expected local, ray or ray:ADDRESS (e.g. ray:head:6379)")


def executor_arg(text: str) -> Executor:
    """argparse ``type=`` for ``--executor``."""
    import argparse

    try:
        return parse_executor(text)
    except ExecutorError as exc:
        raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[-1]) from None


def check_available(executor: Executor) -> None:
    """Raise ``ExecutorError`` when ``executor`` needs a library that is not installed."""
    if executor.kind == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ExecutorError(f"--executor {executor.label} needs Ray, which is not installed: "
                                f"{INSTALL_HINT}") from None


@dataclass(frozen=True)
class TaskStats:
    """How a batch of tasks ran: where, how many workers answered, how many tasks were re-run after
    their worker died (``retried``) and how many were lost even so (``lost``)."""

    executor: str
    tasks: int
    workers: int
    retried: int = 0
    lost: int = 0
    retried_items: tuple[int, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {"executor": self.executor, "tasks": self.tasks, "workers": self.workers, "retried": self.retried,
                "lost": self.lost}


@dataclass(frozen=True)
class TaskRun:
    results: list
    stats: TaskStats


# ------------------------------------------------------------------------------ shipping files

@dataclass(frozen=True)
class Shipment:
    """How the files of a study reach the workers: ``portable(path)`` is the name to hand a worker,
    ``working_dir`` the folder Ray ships (None: every file is a shipped one)."""

    working_dir: str | None = None
    names: dict[str, str] = field(default_factory=dict)

    def portable(self, path: str | None) -> str | None:
        return None if path is None else self.names.get(str(path), str(path))


def plan_shipment(executor: Executor, paths: Iterable[str | Path | None]) -> Shipment:
    """The shipment for ``paths`` on ``executor`` (the local pool shares this file system)."""
    if executor.kind != "ray":
        return Shipment()
    from screwdrive.trees import trees_root

    root = trees_root().resolve()
    names: dict[str, str] = {}
    own: dict[str, Path] = {}
    for p in paths:
        if p is None:
            continue
        full = Path(p).resolve()
        if full.is_relative_to(root):
            names[str(p)] = full.relative_to(root).as_posix()
        elif full.exists():
            own[str(p)] = full
    if not own:
        return Shipment(None, names)
    base = Path(os.path.commonpath([str(f.parent) for f in own.values()]))
    for p, full in own.items():
        names[p] = full.relative_to(base).as_posix()
    return Shipment(str(base), names)


# ------------------------------------------------------------------------------ running

def run_tasks(fn: Callable[[T], R], items: Sequence[T], *, jobs: int = 1, executor: Executor = LOCAL,
              on_lost: Callable[[T, str], R], on_done: Callable[[int, int, int, R], None] | None = None,
              initializer: Callable[[], None] | None = None, start_method: str = "spawn",
              working_dir: str | None = None) -> TaskRun:
    """``fn`` on every item; results in the order of ``items``. ``on_done(done, total, index,
    result)`` is called as each finishes; ``on_lost(item, reason)`` stands in for a task that could
    not be run at all (Ray: its worker died on every try)."""
    if executor.kind == "ray":
        return _run_ray(fn, items, jobs, executor, on_lost, on_done, initializer, working_dir)
    results: list[Any] = [None] * len(items)
    for done, (i, r) in enumerate(_local(fn, items, jobs, initializer, start_method), start=1):
        results[i] = r
        if on_done:
            on_done(done, len(items), i, r)
    workers = 1 if jobs <= 1 or len(items) <= 1 else min(jobs, len(items))
    return TaskRun(results, TaskStats("local", len(items), workers))


def _local(fn, items, jobs, initializer, start_method) -> Iterator[tuple[int, Any]]:
    if jobs <= 1 or len(items) <= 1:
        for i, item in enumerate(items):
            yield i, fn(item)
        return
    methods = mp.get_all_start_methods()
    ctx = mp.get_context(start_method if start_method in methods else "spawn")
    with ctx.Pool(min(jobs, len(items)), initializer=initializer) as pool:
        yield from pool.imap_unordered(_Indexed(fn), list(enumerate(items)))


class _Indexed:
    """Picklable ``(i, item) -> (i, fn(item))`` for ``imap_unordered``."""

    def __init__(self, fn) -> None:
        self.fn = fn

    def __call__(self, pair):
        return pair[0], self.fn(pair[1])


# ------------------------------------------------------------------------------ Ray

_initialised_here: set[int] = set()  # worker processes that ran the initializer


def _ray_task(fn, index: int, item, ledger, initializer):
    """One item on a Ray worker: sign in with the ledger (a second sign-in of the same index means
    Ray re-ran it), run the per-process initializer once, then ``fn``."""
    import ray

    pid = os.getpid()
    ray.get(ledger.start.remote(index, socket.gethostname(), pid))
    if initializer is not None and pid not in _initialised_here:
        initializer()
        _initialised_here.add(pid)
    return fn(item)


class _Ledger:
    """Which worker started which task, and how often (an actor: tasks on any node reach it)."""

    def __init__(self) -> None:
        self.starts: dict[int, list[tuple[str, int]]] = {}

    def start(self, index: int, host: str, pid: int) -> int:
        self.starts.setdefault(index, []).append((host, pid))
        return len(self.starts[index])

    def summary(self) -> dict[int, list[tuple[str, int]]]:
        return self.starts


def _connect(ray, executor: Executor, jobs: int) -> bool:
    """Start or join Ray as ``executor`` says; True when this call started it (and must stop it)."""
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
    try:
        if executor.address:
            ray.init(address=executor.address, **kwargs)
        else:
            ray.init(address="local", num_cpus=max(1, jobs), **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ExecutorError(f"--executor {executor.label}: cannot start or reach Ray: "
                            f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    return True


def _run_ray(fn, items, jobs, executor, on_lost, on_done, initializer, working_dir) -> TaskRun:
    check_available(executor)
    import ray
    from ray.exceptions import RayError

    started = _connect(ray, executor, jobs)
    try:
        ledger: Any = ray.remote(num_cpus=0)(_Ledger).remote()
        opts: dict[str, Any] = {"num_cpus": 1, "max_retries": RETRIES, "retry_exceptions": False}
        if working_dir:
            opts["runtime_env"] = {"working_dir": working_dir, "excludes": SHIP_EXCLUDES}
        task = ray.remote(_ray_task).options(**opts)
        refs = {task.remote(fn, i, item, ledger, initializer): i for i, item in enumerate(items)}
        results: list[Any] = [None] * len(items)
        pending, done, lost = list(refs), 0, 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                i = refs[ref]
                try:
                    results[i] = ray.get(ref)
                except RayError as exc:  # its worker died on every try: a failed result, not a crash
                    lost += 1
                    results[i] = on_lost(items[i], f"lost on Ray after {RETRIES} retries: "
                                                   f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
                done += 1
                if on_done:
                    on_done(done, len(items), i, results[i])
        starts: dict[int, list[tuple[str, int]]] = {}
        with contextlib.suppress(RayError):  # the ledger went with its node: the results stand, retries unknown
            starts = ray.get(ledger.summary.remote(), timeout=30)
        retried = tuple(sorted(i for i, w in starts.items() if len(w) > 1))
        workers = len({w for ws in starts.values() for w in ws})
        return TaskRun(results, TaskStats(executor.label, len(items), workers, len(retried), lost, retried))
    finally:
        if started:
            ray.shutdown()

