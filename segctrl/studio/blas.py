"""One BLAS thread while the studio computes.

The studio's computations are many small matrix operations on two threads of its own (the
views, and the responses on the batch engine). A multithreaded BLAS (OpenBLAS, as numpy's
and scipy's wheels ship it) wakes its worker threads for products as small as these, and on
two cores they compete with the studio's own threads: a 6 x 6 matrix exponential then takes
milliseconds instead of microseconds. :func:`one_blas_thread` limits the BLAS libraries
loaded in the process to one thread while any studio computation runs (counted across
threads; the previous limits come back when the last one ends), with ``threadpoolctl``
(the studio extra); without it, it does nothing. Results do not depend on it: products this
small run on one thread either way.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = ["on_one_blas_thread", "one_blas_thread"]

F = TypeVar("F", bound=Callable[..., Any])

_lock = threading.Lock()
_active = 0
_limiter: Any = None
_controller: Any = None


def _limit() -> Any:
    """Limit the loaded BLAS libraries to one thread; the limiter, or None without threadpoolctl."""
    global _controller
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return None
    import scipy.linalg  # noqa: F401  (scipy's own BLAS loaded before the libraries are listed)

    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Within the block (and any other thread's, overlapping), BLAS runs on one thread."""
    global _active, _limiter
    with _lock:
        if _active == 0:
            _limiter = _limit()
        _active += 1
    try:
        yield
    finally:
        with _lock:
            _active -= 1
            if _active == 0 and _limiter is not None:
                _limiter.restore_original_limits()
                _limiter = None


def on_one_blas_thread(fn: F) -> F:
    """Decorator: ``fn`` runs within :func:`one_blas_thread`."""
    @functools.wraps(fn)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        with one_blas_thread():
            return fn(*args, **kwargs)
    return wrapped  # type: ignore[return-value]
