"""A process pool shut down while a campaign waits on it: the wait ends with a clear error.

``ProcessPoolExecutor.shutdown(cancel_futures=True)`` marks the queued futures cancelled but
never wakes a ``concurrent.futures.wait`` on them. A report build that failed (``strict``) closed
its pool while its background thread waited on Monte Carlo chunks, and hung for ever.
"""

from __future__ import annotations

import threading
import time

import pytest

from segctrl.robustness.executors import ExecutorError, ProcessExecutor


def test_closing_the_pool_ends_a_waiting_map_with_an_executor_error():
    ex = ProcessExecutor(workers=1, max_pending=6)
    outcome: dict[str, object] = {}
    first = threading.Event()

    def consume() -> None:
        try:
            for _ in ex.imap_unordered(time.sleep, [0.3] * 40):
                first.set()
        except ExecutorError as exc:
            outcome["error"] = exc
        outcome["done"] = True

    t = threading.Thread(target=consume, daemon=True)
    t.start()
    assert first.wait(60)  # the worker is up and one chunk came back
    ex.close()  # shutdown(wait=True, cancel_futures=True), as a failed build does
    t.join(20)
    assert not t.is_alive(), "the map still waits on futures the pool cancelled"
    assert outcome.get("done") and "shut down" in str(outcome.get("error"))
    with pytest.raises(ExecutorError, match="--resume"):
        raise outcome["error"]  # type: ignore[misc]
