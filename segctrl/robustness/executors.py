"""Executors: run chunk tasks serially, on local processes, or on a Dask cluster.

An executor maps a picklable, module-level function over an iterator of small tasks and
yields the results *as they complete* (any order), keeping at most ``max_pending`` tasks
in flight so memory stays bounded by the chunk size, not by the number of samples. The
results do not depend on the executor: each task carries everything (design text, seed,
sample indices) its worker needs to regenerate its samples.

Dask: given a scheduler address the executor connects a ``distributed.Client`` to that
cluster; without one it starts a ``LocalCluster`` of ``workers`` single-threaded worker
processes on loopback. A worker that dies mid-campaign loses only its in-flight tasks,
which the scheduler reruns on the others (``distributed`` allows three such losses per
task before giving up), so the campaign completes with identical results.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from segctrl.errors import SegctrlError, suggest

__all__ = ["EXECUTORS", "DaskExecutor", "Executor", "ExecutorError", "ProcessExecutor", "SerialExecutor",
           "make_executor"]

EXECUTORS = ("serial", "processes", "dask")


class ExecutorError(SegctrlError, ValueError):
    """Bad executor settings, or a backend that is not installed or not reachable."""


class Executor:
    """Base class: ``imap_unordered(fn, tasks)`` yields ``fn(task)`` results as they finish."""

    name = "executor"
    workers = 1
    #: threads each task may use (None: the engine's default, e.g. both cores)
    task_threads: int | None = 1

    def imap_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        raise NotImplementedError

    def close(self) -> None:
        """Release workers / connections."""

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "workers": self.workers}

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class SerialExecutor(Executor):
    """In this process, one task after the other (the engine may still use both cores)."""

    name = "serial"
    task_threads = None

    def imap_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        for task in tasks:
            yield fn(task)


def exit_with_parent(parent: int, period: float = 0.5) -> None:
    """In a worker process: exit as soon as the process that started it is gone.

    A parent killed with SIGKILL cannot shut its pool down, and an idle worker would wait on
    its task queue for ever; a daemon thread notices the re-parenting and ends the worker.

    Parameters
    ----------
    parent : int
        The pool owner's pid, taken in the owner (a worker may start after it died).
    period : float
        Seconds between checks.
    """
    import threading
    import time

    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(period)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="segctrl-exit-with-parent", daemon=True).start()


#: Thread-count variables a Monte Carlo worker sets to 1 (one thread per worker process).
WORKER_THREAD_VARS: tuple[str, ...] = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS")


def _worker_init(parent: int, thread_vars: tuple[str, ...]) -> None:
    for var in thread_vars:
        os.environ.setdefault(var, "1")
    exit_with_parent(parent)


def spawn_pool(workers: int, thread_vars: tuple[str, ...] = WORKER_THREAD_VARS) -> Any:
    """A ``ProcessPoolExecutor`` of ``workers`` spawned processes (each starts clean).

    Each worker sets the ``thread_vars`` to 1 unless they are set, and exits when this
    process does (:func:`exit_with_parent`).
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(), tuple(thread_vars)))


#: How often (s) a process pool's waiting loop looks for chunks its pool cancelled.
_POLL_S = 0.5
_SHUT_DOWN = "the worker pool was shut down before every chunk ran; finished chunks are stored: continue with --resume"


class ProcessExecutor(Executor):
    """A pool of ``workers`` local processes (spawned, so each starts clean), one thread each."""

    name = "processes"

    def __init__(self, workers: int | None = None, max_pending: int | None = None) -> None:
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ExecutorError(f"workers = {workers}: must be >= 1")
        self.max_pending = max_pending or 2 * self.workers
        self._pool: Any = None

    def _ensure(self) -> Any:
        if self._pool is None:
            self._pool = spawn_pool(self.workers)
        return self._pool

    def imap_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        pool = self._ensure()
        it = iter(tasks)
        pending: set[Any] = set()
        try:
            while True:
                while len(pending) < self.max_pending:
                    try:
                        pending.add(pool.submit(fn, next(it)))
                    except StopIteration:
                        break
                    except RuntimeError as exc:  # "cannot schedule new futures after shutdown"
                        raise ExecutorError(_SHUT_DOWN) from exc
                if not pending:
                    return
                done, pending = wait(pending, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                if not done:
                    # a future cancelled by the pool's shutdown(cancel_futures=True) is done but never
                    # wakes wait(): look for it, or this loop waits forever on a closed pool
                    done = {fut for fut in pending if fut.done()}
                    pending -= done
                for fut in done:
                    if fut.cancelled():
                        raise ExecutorError(_SHUT_DOWN)
                    try:
                        result = fut.result()
                    except BrokenProcessPool as exc:
                        raise ExecutorError(f"a worker process died ({exc}); finished chunks are stored: "
                                            "continue with --resume") from None
                    yield result
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """Tasks on a Dask ``distributed`` cluster.

    Parameters
    ----------
    scheduler : str or None
        Scheduler address (``tcp://host:8786``); None starts a LocalCluster on loopback.
    workers : int or None
        Worker processes of the LocalCluster (ignored with a scheduler address).
    client : distributed.Client or None
        An existing client to use (tests, notebooks); not closed by :meth:`close`.
    max_pending : int or None
        Tasks in flight; default 2 per worker thread.

    Notes
    -----
    A scheduler address is connected to at once (a wrong one is reported before any work);
    the LocalCluster is started only when the first tasks are mapped, so a campaign that
    its own checks refuse (bad input, too large) never pays for the cluster's start.
    """

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int | None = None, client: Any = None,
                 max_pending: int | None = None) -> None:
        try:
            import distributed
        except ImportError:
            raise ExecutorError("name = 'dask': the Dask executor needs dask.distributed: "
                                "pip install 'segctrl[montecarlo]'") from None
        self._own = client is None
        self._cluster: Any = None
        self._max_pending = max_pending
        self.client: Any = None
        self.scheduler: str | None = scheduler
        if client is None and scheduler:
            try:
                client = distributed.Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise ExecutorError(f"scheduler = {scheduler!r}: cannot connect ({exc})") from None
        if client is not None:
            self._adopt(client)
        else:  # a LocalCluster of this many single-threaded workers, started on first use
            self.workers = int(workers or os.cpu_count() or 1)
            self.max_pending = max_pending or 2 * self.workers

    def _adopt(self, client: Any) -> None:
        self.client = client
        self.scheduler = self.scheduler or client.scheduler.address
        threads = sum(client.nthreads().values()) or 1
        self.workers = len(client.nthreads()) or 1
        self.max_pending = self._max_pending or 2 * threads

    def _ensure(self) -> Any:
        """The client, starting the LocalCluster if it is not running yet."""
        if self.client is None:
            import distributed

            self._cluster = distributed.LocalCluster(
                n_workers=self.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
            self._adopt(distributed.Client(self._cluster))
        return self.client

    def imap_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        from distributed import as_completed

        client = self._ensure()
        it = iter(tasks)
        ac = as_completed()
        n_pending = 0

        def submit() -> bool:
            try:
                task = next(it)
            except StopIteration:
                return False
            ac.add(client.submit(fn, task, pure=False, retries=1))
            return True

        while n_pending < self.max_pending and submit():
            n_pending += 1
        try:
            for fut in ac:
                n_pending -= 1
                result = fut.result()
                fut.release()
                if submit():
                    n_pending += 1
                yield result
        finally:
            for fut in list(ac.futures):
                fut.cancel()

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "workers": self.workers,
                "scheduler": self.scheduler if self.scheduler else "local cluster (not started)"}

    def close(self) -> None:
        if self._own and self.client is not None:
            self.client.close()
            if self._cluster is not None:
                self._cluster.close()
            self.client = self._cluster = None


def make_executor(name: str, *, workers: int | None = None, scheduler: str | None = None) -> Executor:
    """An executor by name: "serial", "processes" or "dask"."""
    if name not in EXECUTORS:
        raise ExecutorError(f"unknown executor '{name}'{suggest(name, EXECUTORS)}; valid: {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise ExecutorError(f"workers = {workers}: must be >= 1")
    if scheduler and name != "dask":
        raise ExecutorError(f"scheduler = {scheduler!r}: needs the dask executor (name = 'dask', got {name!r})")
    if name == "serial":
        return SerialExecutor()
    if name == "processes":
        return ProcessExecutor(workers)
    return DaskExecutor(scheduler=scheduler, workers=workers)
