"""The SQLite results store, the statistics and the exports (no engine needed)."""

from __future__ import annotations

import math
import sqlite3

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segctrl.robustness.metrics import (
    binned_failure_rate,
    percentiles,
    to_csv,
    to_dataframe,
    to_parquet,
    wilson_interval,
)
from segctrl.robustness.progress import Progress
from segctrl.robustness.store import ResultStore, StoreError

COLS = ["rider_mass", "delay_steps", "noise_seed"]
METS = ["tipped", "max_abs_theta", "settling_time"]


def make_store(path):
    return ResultStore.create(path, meta={"design_text": "x = 1", "seed": "3"}, columns=COLS, metrics=METS)


def chunk(idx, rng):
    idx = np.asarray(idx)
    cols = {"rider_mass": rng.uniform(40, 110, idx.size), "delay_steps": rng.integers(0, 3, idx.size),
            "noise_seed": rng.integers(0, 2**63 - 1, idx.size)}
    mets = {"tipped": rng.random(idx.size) < 0.3, "max_abs_theta": rng.random(idx.size) * 1.6,
            "settling_time": np.where(rng.random(idx.size) < 0.2, np.inf, rng.random(idx.size) * 5)}
    return cols, mets


def test_roundtrip_is_bit_exact_and_missing_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    with make_store(tmp_path / "a.sqlite") as db:
        cols, mets = chunk(range(0, 10), rng)
        db.write_chunk("lqr", np.arange(10), cols, mets)
        cols2, mets2 = chunk(range(20, 25), rng)
        db.write_chunk("lqr", np.arange(20, 25), cols2, mets2)
        assert db.count("lqr") == 15 and db.count("other") == 0
        todo = np.concatenate(list(db.missing("lqr", 30, 4)))
        assert todo.tolist() == list(range(10, 20)) + list(range(25, 30))
        assert all(c.size <= 4 for c in db.missing("lqr", 30, 4))
        got = db.metric("lqr", "max_abs_theta")
        assert np.array_equal(got, np.concatenate([mets["max_abs_theta"], mets2["max_abs_theta"]]))
        assert np.array_equal(db.metric("lqr", "settling_time")[:10], mets["settling_time"])  # inf survives
        assert np.array_equal(db.sample_column("lqr", "noise_seed")[:10], cols["noise_seed"])
    with ResultStore.open(tmp_path / "a.sqlite") as db:
        assert db.meta["design_text"] == "x = 1" and db.meta["seed"] == "3"


def test_duplicates_are_refused_and_leave_nothing_half_written(tmp_path):
    rng = np.random.default_rng(1)
    with make_store(tmp_path / "a.sqlite") as db:
        cols, mets = chunk(range(5), rng)
        db.write_chunk("lqr", np.arange(5), cols, mets)
        cols, mets = chunk(range(3, 8), rng)
        with pytest.raises(StoreError, match="already hold"):
            db.write_chunk("lqr", np.arange(3, 8), cols, mets)
        assert db.count("lqr") == 5  # the failed chunk's new samples 5..7 were rolled back
        assert db.conn.execute("SELECT COUNT(*) FROM samples").fetchone()[0] == 5


def test_create_refuses_existing_and_open_refuses_foreign(tmp_path):
    make_store(tmp_path / "a.sqlite").close()
    with pytest.raises(StoreError, match="--resume"):
        make_store(tmp_path / "a.sqlite")
    with pytest.raises(StoreError, match="does not exist"):
        ResultStore.open(tmp_path / "missing.sqlite")
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE meta (key TEXT, value TEXT)").connection.commit()
    with pytest.raises(StoreError, match="not a segctrl Monte Carlo store"):
        ResultStore.open(other)


def test_exports_agree(tmp_path):
    pd = pytest.importorskip("pandas")
    rng = np.random.default_rng(2)
    with make_store(tmp_path / "a.sqlite") as db:
        for c in ("lqr", "open_loop"):
            cols, mets = chunk(range(6), np.random.default_rng(2))
            db.write_chunk(c, np.arange(6), cols, mets)
        df = to_dataframe(db)
        assert list(df.columns) == ["controller", "idx", *COLS, *METS] and len(df) == 12
        to_csv(db, tmp_path / "a.csv")
        back = pd.read_csv(tmp_path / "a.csv")
        assert np.array_equal(back["max_abs_theta"].to_numpy(), df["max_abs_theta"].to_numpy())
        assert back["noise_seed"].tolist() == df["noise_seed"].tolist()
        pytest.importorskip("pyarrow")
        to_parquet(db, tmp_path / "a.parquet")
        pq = pd.read_parquet(tmp_path / "a.parquet")
        assert np.array_equal(pq["max_abs_theta"].to_numpy(), df["max_abs_theta"].to_numpy())
        assert pq["controller"].tolist() == df["controller"].tolist()
    del rng


# ----------------------------------------------------------------------------- statistics
@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 5000), frac=st.floats(0.0, 1.0))
def test_wilson_matches_scipy(n, frac):
    from scipy.stats import binomtest

    k = round(frac * n)
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ci.low, abs=1e-9) and hi == pytest.approx(ci.high, abs=1e-9)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_textbook_case():
    # Agresti & Coull (1998) style check: 0 failures in 100 -> upper bound 3.70 %
    lo, hi = wilson_interval(0, 100)
    assert lo == 0.0 and hi == pytest.approx(0.0370, abs=1e-4)


def test_percentiles_with_inf_and_nan():
    p = percentiles(np.array([1.0, 2.0, 3.0, np.inf, np.nan]), (50.0, 99.0))
    assert p["p50"] == 2.0 and p["p99"] == math.inf and p["max"] == math.inf and p["mean"] == 2.0


def test_binned_failure_rate():
    x = np.array([40.0, 45.0, 50.0, 90.0, 100.0, 110.0])
    failed = np.array([False, False, False, True, True, False])
    bins = binned_failure_rate(x, failed, bins=2)
    assert [b["n"] for b in bins] == [3, 3] and [b["failures"] for b in bins] == [0, 2]
    assert bins[1]["rate"] == pytest.approx(2 / 3)
    ints = binned_failure_rate(np.array([0, 0, 1, 2, 2, 2]), np.array([0, 1, 0, 1, 1, 0], bool), integer=True)
    assert [(b["lo"], b["n"], b["failures"]) for b in ints] == [(-0.5, 2, 1), (0.5, 1, 0), (1.5, 3, 2)]


def test_progress_bar_only_when_enabled():
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    quiet = io.StringIO()
    Progress(stream=quiet)(5, 10)
    assert quiet.getvalue() == ""  # not a TTY: silent
    tty = Tty()
    bar = Progress(stream=tty, min_interval=0.0)
    bar(0, 10)
    bar(10, 10)
    out = tty.getvalue()
    assert "10/10" in out and "samples/s" in out and "ETA" in out and out.endswith("\n")
    assert Progress(enabled=False, stream=Tty()).enabled is False


def test_readers_restrict_to_the_first_samples_and_name_unknown_fields(tmp_path):
    rng = np.random.default_rng(1)
    with make_store(tmp_path / "n.sqlite") as db:
        cols, mets = chunk(range(8), rng)
        db.write_chunk("lqr", np.arange(8), cols, mets)
        assert np.array_equal(db.metric("lqr", "max_abs_theta", n_samples=5), mets["max_abs_theta"][:5])
        assert np.array_equal(db.column("rider_mass", n_samples=3), cols["rider_mass"][:3])
        assert db.column("idx").tolist() == list(range(8))
        assert np.array_equal(db.sample_column("lqr", "noise_seed", n_samples=4), cols["noise_seed"][:4])
        assert [r["idx"] for r in db.rows("lqr", n_samples=6, limit=4)] == [0, 1, 2, 3]
        assert len(db.rows("lqr")) == 8
        with pytest.raises(StoreError, match="unknown metric 'tip'; stored: tipped, max_abs_theta"):
            db.metric("lqr", "tip")
        with pytest.raises(StoreError, match="unknown column 'mass'; stored: rider_mass"):
            db.column("mass")
        with pytest.raises(StoreError, match="unknown column 'idx'"):
            db.sample_column("lqr", "idx")
