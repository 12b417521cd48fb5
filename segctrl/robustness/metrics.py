r"""Campaign statistics: upright fraction with a Wilson interval, percentiles, worst samples,
failure rates binned by each uncertain parameter; export to CSV, Parquet and pandas.

The Wilson score interval for k successes in n trials at :math:`z = 1.959964` (95 %) is

.. math::

    \frac{\hat p + z^2/2n}{1 + z^2/n} \pm \frac{z}{1 + z^2/n}
    \sqrt{\frac{\hat p (1 - \hat p)}{n} + \frac{z^2}{4 n^2}}, \qquad \hat p = k/n,

which unlike the normal approximation stays inside [0, 1] and keeps its coverage at
p near 0 or 1 -- exactly where a good controller's upright fraction lies.

Percentiles use the inverted-CDF definition (each is an actual sample value), which is
well defined with the ``inf`` settling times of runs that tip or never settle.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import SegctrlError
from segctrl.io import atomic_path
from segctrl.robustness.uncertainty import KEYS, TRANSPORTER_KEYS, UncertaintySpec

__all__ = ["PERCENTILES", "SUMMARY_METRICS", "binned_failure_rate", "percentiles", "simulate_command",
           "summarize", "to_csv", "to_dataframe", "to_parquet", "wilson_interval"]

Z95 = 1.959963984540054
PERCENTILES = (5.0, 50.0, 95.0, 99.0)
SUMMARY_METRICS = ("max_abs_theta", "settling_time", "peak_thrust", "peak_beta", "time_saturated", "speed_error",
                   "control_energy", "time_upright")


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (lo, hi) for k successes out of n (n >= 1)."""
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # at k = 0 (k = n) the bound is exactly 0 (1); avoid a rounding residue of 1e-18
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def percentiles(values: NDArray[np.float64], qs: Sequence[float] = PERCENTILES) -> dict[str, float]:
    """``{"p5": .., "p50": .., ...}`` (inverted-CDF), plus "mean" of the finite values and "max"."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    if v.size == 0:
        return {f"p{q:g}": math.nan for q in qs} | {"mean": math.nan, "max": math.nan}
    out = {f"p{q:g}": float(np.percentile(v, q, method="inverted_cdf")) for q in qs}
    finite = v[np.isfinite(v)]
    out["mean"] = float(finite.mean()) if finite.size else math.inf
    out["max"] = float(v.max())
    return out


def binned_failure_rate(values: NDArray, failed: NDArray[np.bool_], bins: int = 10,
                        integer: bool = False) -> list[dict[str, Any]]:
    """Failure rate per bin of one parameter: equal-width bins over the sampled range.

    Returns
    -------
    list of dict
        ``lo``, ``hi`` (bin edges, parameter units), ``n``, ``failures``, ``rate`` and ``ci95``.
    """
    x = np.asarray(values, dtype=float)
    f = np.asarray(failed, dtype=bool)
    if x.size == 0:
        return []
    if integer:
        edges = np.arange(np.floor(x.min()), np.floor(x.max()) + 2) - 0.5
    else:
        lo, hi = float(x.min()), float(x.max())
        edges = np.linspace(lo, hi if hi > lo else lo + 1.0, bins + 1)
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    out = []
    for b in range(len(edges) - 1):
        sel = which == b
        nb, kb = int(sel.sum()), int(f[sel].sum())
        out.append({"lo": float(edges[b]), "hi": float(edges[b + 1]), "n": nb, "failures": kb,
                    "rate": kb / nb if nb else None, "ci95": list(wilson_interval(kb, nb)) if nb else None})
    return out


def simulate_command(design_path: str, params: Any, scenario: Any) -> str:
    """The ``segctrl simulate`` command line running one sample alone, exactly.

    ``--plant-set`` perturbs the plant while the controller stays designed for the design's
    transporter (as in the campaign); the scenario goes through ``--t-end``, ``--theta0``,
    ``--push`` and ``--scenario-set`` (initial speed, slope, speed command, noise, noise seed,
    delay and limit overrides).
    """
    parts = ["segctrl", "simulate", design_path]
    for key in TRANSPORTER_KEYS:
        parts += ["--plant-set", f"{key}={getattr(params, key)!r}"]
    d = scenario.to_dict()
    parts += ["--t-end", repr(d["t_end"]), "--theta0", repr(d["theta0"])]
    for p in scenario.pushes:
        parts += ["--push", f"{p.force!r},{p.duration!r},{p.time!r}"]
    sets = [f"x_dot0={d['x_dot0']!r}", f"slope={d['slope']!r}",
            f"speed_command=[{', '.join(f'[{t!r}, {v!r}]' for t, v in d['speed_command'])}]",
            f"noise_std=[{', '.join(repr(v) for v in d['noise_std'])}]", f"noise_seed={d['noise_seed']}",
            f"delay_steps={d['delay_steps']}"]
    sets += [f"{k}={v!r}" for k, v in (d["limits"] or {}).items() if math.isfinite(v)]
    for item in sets:
        parts += ["--scenario-set", item]
    return shlex.join([*parts, "--json"])


def _bool(x: NDArray) -> NDArray[np.bool_]:
    return np.asarray(x, dtype=float) > 0.5


#: The verdict's criteria counted in a summary's ``failed`` (stored 0/1 per run), beside ``tipped``.
FAILED_FLAGS = ("overspeed", "runaway", "not_settled", "unstable_loop")


def _ok_summary(store: Any, controller: str, n_samples: int) -> dict[str, Any]:
    """``ok``, ``ok_fraction`` and ``ok_ci95`` (Wilson) of the stored verdicts, ``failed`` (runs failing each
    criterion) and ``settle_unjudged`` (upright runs too short to judge settling); None without them."""
    if "ok" not in store.metrics:
        return {"ok": None, "ok_fraction": None, "ok_ci95": None, "failed": None, "settle_unjudged": None}
    ok = _bool(store.metric(controller, "ok", n_samples))
    n, k = int(ok.size), int(ok.sum())
    failed = {name: int(_bool(store.metric(controller, name, n_samples)).sum())
              for name in (*FAILED_FLAGS, "speed_tracking") if name in store.metrics}  # the last: under riders
    unjudged = int(_bool(store.metric(controller, "settle_unjudged", n_samples)).sum()) \
        if "settle_unjudged" in store.metrics else None
    return {"ok": k, "ok_fraction": k / n if n else math.nan, "ok_ci95": list(wilson_interval(k, n)),
            "failed": failed, "settle_unjudged": unjudged}


def summarize(store: Any, controller: str, n_samples: int, spec: UncertaintySpec, *, worst: int = 10,
              bins: int = 10, campaign_path: str = "DESIGN", controller_arg: str | None = None,
              seed: int = 0, options: Sequence[str] = ()) -> dict[str, Any]:
    """Summary of one controller's stored results over samples ``0..n_samples-1``.

    Returns
    -------
    dict
        ``samples`` (stored count), ``upright``, ``upright_fraction``, ``ci95`` ([lo, hi]),
        ``ok`` (runs whose whole verdict is ok: upright, no overspeed or runaway, tracking the speed
        command, settled, a stable loop; :mod:`segctrl.simulate.verdict`), ``ok_fraction`` and
        ``ok_ci95`` (the same Wilson interval; None for a store made before the verdict was stored),
        ``failed`` (runs failing each of overspeed, runaway, not_settled, unstable_loop; ``tipped``
        beside it) and ``settle_unjudged`` (upright runs that ended too soon after their last
        disturbance to judge settling: ok, counted apart),
        ``percentiles`` (per metric), ``worst`` (rows with parameters, metrics, the exact
        ``rerun`` command -- ``segctrl montecarlo DESIGN --rerun IDX`` -- and the nearest
        ``simulate`` command line; ``options`` end the ``rerun``: those that made the campaign's
        design, e.g. ``--rider``) and ``failure_by_parameter`` (per uncertain column, bins).
    """
    tipped = _bool(store.metric(controller, "tipped", n_samples))
    n = int(tipped.size)
    k = int(n - tipped.sum())
    lo, hi = wilson_interval(k, n)
    out: dict[str, Any] = {
        "samples": n, "upright": k, "tipped": n - k, "upright_fraction": k / n if n else math.nan,
        "ci95": [lo, hi],
        **_ok_summary(store, controller, n_samples),
        "percentiles": {m: percentiles(store.metric(controller, m, n_samples)) for m in SUMMARY_METRICS},
    }
    order = (("tipped", True), ("time_upright", False), ("max_abs_theta", True))
    rows = store.rows(controller, order=order, limit=worst, n_samples=n_samples) if worst else []
    for r in rows:
        r["rerun"] = shlex.join(["segctrl", "montecarlo", campaign_path, "--rerun", str(r["idx"]),
                                 "--controllers", controller_arg or controller, "--seed", str(seed), *options])
    out["worst"] = rows
    by: dict[str, Any] = {}
    cols = [c for c in store.columns if c != "noise_seed"]
    uncertain = set(spec.uncertain_keys)
    if spec.anthropometry is not None:
        uncertain |= {"com_height", "rider_inertia"}
    for c in cols:
        base = c if not c.startswith("push") or c.startswith("push_") else "push_" + c.split("_", 1)[1]
        if c in uncertain or (c.startswith("push") and base in uncertain):
            vals = store.sample_column(controller, c, n_samples)
            by[c] = binned_failure_rate(vals, tipped, bins, integer=KEYS.get(c) is not None and KEYS[c].integer)
    out["failure_by_parameter"] = by
    return out


# ----------------------------------------------------------------------------- export
def to_dataframe(store: Any) -> Any:
    """All (controller, sample) rows of a store as a pandas DataFrame."""
    import pandas as pd

    frames = [pd.DataFrame(rows, columns=store.field_names) for rows in store.iter_frames()]
    if not frames:
        return pd.DataFrame(columns=store.field_names)
    df = pd.concat(frames, ignore_index=True)
    df["tipped"] = df["tipped"].astype(bool)
    return df


def to_csv(store: Any, path: str | Path) -> None:
    """Write every row to CSV, streamed in batches (memory bounded), atomically."""
    import csv

    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(store.field_names)
        for rows in store.iter_frames():
            w.writerows([[repr(v) if isinstance(v, float) else v for v in r] for r in rows])


def to_parquet(store: Any, path: str | Path) -> None:
    """Write every row to Parquet (pyarrow), one row group per batch, atomically."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise SegctrlError("Parquet export needs pyarrow: pip install 'segctrl[montecarlo]'") from None

    names = store.field_names
    with atomic_path(path) as tmp:
        writer = None
        try:
            for rows in store.iter_frames():
                cols = list(zip(*rows, strict=True))
                table = pa.table({nm: list(c) for nm, c in zip(names, cols, strict=True)})
                if writer is None:
                    writer = pq.ParquetWriter(str(tmp), table.schema)
                writer.write_table(table)
            if writer is None:
                pq.write_table(pa.table({nm: [] for nm in names}), str(tmp))
        finally:
            if writer is not None:
                writer.close()
