"""The Dask executor's LocalCluster starts only once the campaign passed its own checks."""

from __future__ import annotations

import pytest

from segctrl.cli import main

distributed = pytest.importorskip("distributed", reason="dask.distributed not installed")


@pytest.fixture
def started(monkeypatch):
    """Record every LocalCluster start (and refuse it: these runs must never get that far)."""
    calls: list[dict] = []

    def fake_cluster(*args, **kwargs):
        calls.append(kwargs)
        raise RuntimeError("the LocalCluster was started")

    monkeypatch.setattr(distributed, "LocalCluster", fake_cluster)
    return calls


@pytest.mark.parametrize("extra, fragment", [
    (["--controllers", "no_such_controller"], "no_such_controller"),
    (["--samples", "20000000"], "samples"),
])
def test_bad_or_refused_run_does_not_start_the_cluster(started, capsys, extra, fragment):
    code = main(["montecarlo", "designs/robust.toml", "--executor", "dask", "--workers", "2",
                 "--store", ":memory:", *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert fragment in err and len(err.strip().splitlines()) == 1
    assert started == []


def test_cluster_starts_on_first_use(started):
    from segctrl.robustness.executors import DaskExecutor

    ex = DaskExecutor(workers=2)
    assert started == [] and ex.workers == 2 and ex.client is None
    with pytest.raises(RuntimeError, match="LocalCluster was started"):
        next(ex.imap_unordered(abs, [-1]))
    assert started and started[0]["n_workers"] == 2 and started[0]["threads_per_worker"] == 1
    ex.close()
