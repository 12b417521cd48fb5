"""Robustness Monte Carlo: uncertainty specs, per-sample streams, a resumable results store,
serial / process / Dask executors, and the campaign that ties them to the closed-loop engine.

Typical use::

    from segctrl import load_design
    from segctrl.robustness import run_campaign, open_store, to_dataframe

    res = run_campaign(load_design("designs/robust.toml"), samples=2000,
                       controllers=["design", "open_loop"], store="robust.sqlite")
    res.controllers["lqr"]["upright_fraction"], res.controllers["lqr"]["ci95"]
    with open_store("robust.sqlite") as db:
        df = to_dataframe(db)

Nothing heavy is imported here: dask, pandas and pyarrow load only in the functions that
need them.
"""

from __future__ import annotations

from typing import Any

from segctrl._lazy import lazy_getattr as _lazy_getattr

__all__ = [
    "Anthropometry",
    "CampaignResult",
    "ResultStore",
    "UncertaintySpec",
    "binned_failure_rate",
    "draw_samples",
    "make_executor",
    "open_store",
    "parse_uncertainty",
    "rerun_sample",
    "run_campaign",
    "summarize",
    "to_csv",
    "to_dataframe",
    "to_parquet",
    "wilson_interval",
]

_LAZY = {
    "Anthropometry": "segctrl.robustness.anthropometry",
    "CampaignResult": "segctrl.robustness.campaign",
    "rerun_sample": "segctrl.robustness.campaign",
    "run_campaign": "segctrl.robustness.campaign",
    "ResultStore": "segctrl.robustness.store",
    "UncertaintySpec": "segctrl.robustness.uncertainty",
    "parse_uncertainty": "segctrl.robustness.uncertainty",
    "draw_samples": "segctrl.robustness.sampling",
    "make_executor": "segctrl.robustness.executors",
    "binned_failure_rate": "segctrl.robustness.metrics",
    "summarize": "segctrl.robustness.metrics",
    "to_csv": "segctrl.robustness.metrics",
    "to_dataframe": "segctrl.robustness.metrics",
    "to_parquet": "segctrl.robustness.metrics",
    "wilson_interval": "segctrl.robustness.metrics",
}


def open_store(path: Any) -> Any:
    """Open a campaign's SQLite store for reading (a context manager)."""
    from segctrl.robustness.store import ResultStore

    return ResultStore.open(path)


__getattr__ = _lazy_getattr(__name__, _LAZY)
