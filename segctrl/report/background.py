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

from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from segctrl.robustness.executors import ProcessExecutor, spawn_pool

__all__ = ["Background", "Gathered", "Pending", "PoolExecutor"]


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
                 transform: Callable[[Any], Any] | None = None) -> None:
        self.future = future
        self.fallback = fallback
        self.transform = transform
        self._value: Any = None
        self._resolved = False

    def resolve(self) -> Any:
        """The result (the job's, or the fallback's if its worker died), computed once."""
        from concurrent.futures.process import BrokenProcessPool

        if not self._resolved:
            try:
                value = self.future.result()
            except BrokenProcessPool:
                if self.fallback is None:
                    raise
                value = self.fallback()
            self._value = value if self.transform is None else self.transform(value)
            self._resolved = True
        return self._value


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
        self._pool: Any = None
        self._threads: Any = None

    @property
    def pool(self) -> Any:
        """The process pool, started on first use."""
        if self._pool is None:
            self._pool = spawn_pool(self.workers, _THREAD_VARS)
        return self._pool

    def submit(self, fn: Callable[..., Any], *args: Any, fallback: bool = True) -> Pending:
        """Run ``fn(*args)`` (picklable, module level) in a worker process."""
        return Pending(self.pool.submit(fn, *args), (lambda: fn(*args)) if fallback else None)

    def thread(self, fn: Callable[[], Any]) -> Pending:
        """Run ``fn()`` in this process's background thread (for work that waits on the pool)."""
        if self._threads is None:
            from concurrent.futures import ThreadPoolExecutor

            self._threads = ThreadPoolExecutor(max_workers=1, thread_name_prefix="segctrl-report")
        return Pending(self._threads.submit(fn))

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
