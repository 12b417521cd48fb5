"""Worker processes that compute a build's slow, independent results while it renders.

The controllers without a linear form (the MPCs) are stepped run by run: their scenario
runs, recovery searches and Monte Carlo samples are most of a default build's CPU time,
while the main process spends its time drawing figures. At the start of a build
(:mod:`segctrl.report.prefetch`) those jobs are submitted to a pool of spawned worker
processes; the sections then read their results from the build's cache, waiting only
for what is not done yet. Each job rebuilds its controller from the design text, so its
result is the one the main process would have computed.

A job whose worker died (out of memory, killed) is recomputed in the main process, so a
lost worker costs time, never a section.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from segctrl.robustness.executors import ProcessExecutor, spawn_pool

__all__ = ["Background", "Gathered", "Pending", "PoolExecutor", "timed_job"]


#: One thread per worker: the workers and the main process share the machine's cores.
_THREAD_VARS = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class Pending:
    """A result computed in the background: ``resolve()`` waits for it.

    Parameters
    ----------
    future : Future
        The job (a process-pool or thread future).
    fallback : callable, optional
        Recomputes the result in this process if the worker died.
    transform : callable, optional
        Applied to the job's result (e.g. picking one part of it).
    """

    def __init__(self, future: Future, fallback: Callable[[], Any] | None = None,
                 transform: Callable[[Any], Any] | None = None, owner: Background | None = None,
                 timed: bool = False) -> None:
        self.future = future
        self.timed = timed
        self.fallback = fallback
        self.transform = transform
        self.owner = owner
        self._value: Any = None
        self._resolved = False

    def resolve(self) -> Any:
        """The result (the job's, or the fallback's if its worker died), computed once."""
        from concurrent.futures.process import BrokenProcessPool

        if not self._resolved:
            t0 = time.perf_counter()
            try:
                value = self.future.result()
                if self.timed:  # (result, worker CPU s) of timed_job
                    value = value[0]
            except BrokenProcessPool:
                if self.fallback is None:
                    raise
                value = self.fallback()
            if self.owner is not None:  # the time this process spent waiting for its workers
                self.owner.waited_s += time.perf_counter() - t0
            self._value = value if self.transform is None else self.transform(value)
            self._resolved = True
        return self._value


def timed_job(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    """Worker-process wrapper: ``(fn(*args), the CPU seconds this process spent on it)``."""
    t0 = time.process_time()
    value = fn(*args)
    return value, time.process_time() - t0


class Gathered:
    """Several background results combined into one: ``combine({name: result})``."""

    def __init__(self, parts: dict[str, Pending], combine: Callable[[dict[str, Any]], Any]) -> None:
        self.parts = parts
        self.combine = combine

    def resolve(self) -> Any:
        """Wait for every part, then combine them."""
        return self.combine({k: p.resolve() for k, p in self.parts.items()})


class Background:
    """A pool of ``workers`` spawned processes (one thread each), plus one thread.

    Parameters
    ----------
    workers : int
        Worker processes (>= 1).
    """

    def __init__(self, workers: int) -> None:
        self.workers = int(workers)
        self.closed = False
        #: Seconds the build spent waiting for a background result (the workers were the slower side).
        self.waited_s = 0.0
        #: Worker CPU seconds of the finished jobs of :meth:`submit`, by job name (the Monte Carlo's
        #: chunks are not among them: they run through :meth:`executor`).
        self.job_cpu_s: dict[str, float] = {}
        self._pool: Any = None
        self._threads: Any = None

    @property
    def pool(self) -> Any:
        """The process pool, started on first use."""
        if self._pool is None:
            self._pool = spawn_pool(self.workers, _THREAD_VARS)
        return self._pool

    def submit(self, fn: Callable[..., Any], *args: Any, fallback: bool = True) -> Pending:
        """Run ``fn(*args)`` (picklable, module level) in a worker process.

        The worker's CPU time for the job is recorded in :attr:`job_cpu_s` (by the job's name) when
        it ends, so that a build can say where its workers' time went.
        """
        name = getattr(fn, "__qualname__", repr(fn))
        future = self.pool.submit(timed_job, fn, *args)

        def record(f: Future) -> None:
            if not f.cancelled() and f.exception() is None:
                self.job_cpu_s.setdefault(name, 0.0)
                self.job_cpu_s[name] += f.result()[1]
        future.add_done_callback(record)
        return Pending(future, (lambda: fn(*args)) if fallback else None, owner=self, timed=True)

    def thread(self, fn: Callable[[], Any]) -> Pending:
        """Run ``fn()`` in this process's background thread (for work that waits on the pool)."""
        if self._threads is None:
            from concurrent.futures import ThreadPoolExecutor

            self._threads = ThreadPoolExecutor(max_workers=1, thread_name_prefix="segctrl-report")
        return Pending(self._threads.submit(fn), owner=self)

    def executor(self) -> PoolExecutor:
        """A Monte Carlo executor (``imap_unordered``) on this pool."""
        return PoolExecutor(self)

    def close(self) -> None:
        """Cancel what has not started and release the workers."""
        self.closed = True
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        if self._threads is not None:
            self._threads.shutdown(wait=True, cancel_futures=True)
            self._threads = None
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class PoolExecutor(ProcessExecutor):
    """The Monte Carlo executor (:class:`~segctrl.robustness.executors.ProcessExecutor`) on a
    :class:`Background` pool, which the build owns and closes."""

    def __init__(self, background: Background) -> None:
        super().__init__(workers=background.workers)
        self.background = background

    def _ensure(self) -> Any:
        return self.background.pool

    def close(self) -> None:
        """The pool belongs to the build."""

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "shared_with": "report build"}
