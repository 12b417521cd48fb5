"""The results store: one SQLite file per campaign, written per chunk in transactions.

Tables:

``meta(key, value)``
    ``format``, ``design_text`` (the design file verbatim), ``design_source``, ``design_name``,
    ``seed``, ``segctrl_version``, ``created_utc``, ``columns`` and ``metrics`` (JSON lists),
    ``settings`` (JSON: t_end, uncertainty spec), ``controllers`` (JSON: label -> class and
    parameters of the controller that ran under it) -- what a resume must match.
``samples(idx, <parameter columns>)``
    One row per sample index: the sampled parameters (shared by every controller).
``results(controller, idx, <metric columns>)``
    One row per (controller, sample); the primary key makes a duplicate impossible.

A chunk's samples and results are inserted in one transaction (``synchronous=FULL``,
WAL journal), so a campaign killed at any instant -- Ctrl-C or SIGKILL -- leaves only
whole chunks behind, and :meth:`ResultStore.missing` tells a resume exactly which
samples are still to run. Floats are stored as 8-byte IEEE values, so what is read back
is bit-identical to what was computed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sqlite3
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import SegctrlError
from segctrl.io import complex_json, writable

__all__ = ["FORMAT", "ResultStore", "StoreError", "jsonable"]

FORMAT = "segctrl-montecarlo-1"


class StoreError(SegctrlError, ValueError):
    """A results store is missing, of another campaign, or corrupt."""


def jsonable(value: Any) -> Any:
    """A JSON-ready, comparable form of a controller parameter (numbers, arrays, dataclasses, ...).

    Non-finite floats become "inf" / "-inf" / "nan", complex numbers ``{"re", "im"}``
    (:func:`segctrl.io.complex_json`), arrays and tuples lists, dataclasses (TransporterParams,
    InputLimits, settings objects)
    ``{"__class__": name, field: value, ...}``, an object with ``get_params`` (a controller or an
    estimator inside a loop on sensors) ``{"__class__": "module:Class", param: value, ...}``;
    anything else its ``repr``.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else str(v)
    if isinstance(value, (complex, np.complexfloating)):
        return jsonable(complex_json(value))
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"__class__": type(value).__name__,
                **{f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}}
    get_params = getattr(value, "get_params", None)
    if callable(get_params) and not isinstance(value, type):
        klass = type(value)
        return {"__class__": f"{klass.__module__}:{klass.__qualname__}", **jsonable(get_params())}
    return repr(value)


def _check_stored(kind: str, name: str, stored: Sequence[str]) -> None:
    """StoreError unless ``name`` is one of the ``stored`` metrics or columns."""
    if name not in stored:
        raise StoreError(f"unknown {kind} '{name}'; stored: {', '.join(stored)}")


def _first_samples(query: str, args: list[Any], n_samples: int | None, idx: str) -> tuple[str, list[Any]]:
    """``query`` (and its ``args``) restricted to the samples ``idx < n_samples``; as is for None."""
    if n_samples is None:
        return query, args
    return f"{query} {'AND' if ' WHERE ' in query else 'WHERE'} {idx} < ?", [*args, n_samples]


def _ident(name: str) -> str:
    if not name.replace("_", "").isalnum():
        raise StoreError(f"bad column name {name!r}")
    return f'"{name}"'


def _sql_type(name: str) -> str:
    return "INTEGER" if name in ("noise_seed", "delay_steps", "tipped", "tip_direction", "overspeed", "runaway",
                                 "not_settled", "settle_unjudged", "unstable_loop", "ok") else "REAL"


class ResultStore:
    """A campaign's SQLite file (see the module docstring).

    Use :meth:`create` for a new campaign and :meth:`open` to resume or read one.
    """

    def __init__(self, path: str | Path, conn: sqlite3.Connection) -> None:
        self.path = Path(path)
        self.conn = conn
        self.meta = {k: v for k, v in conn.execute("SELECT key, value FROM meta")}
        if self.meta.get("format") != FORMAT:
            raise StoreError(f"{path}: not a segctrl Monte Carlo store (format {self.meta.get('format')!r})")
        self.columns: list[str] = json.loads(self.meta["columns"])
        self.metrics: list[str] = json.loads(self.meta["metrics"])

    # ------------------------------------------------------------------ opening
    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(str(path), timeout=30.0, isolation_level=None)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")
        return conn

    @classmethod
    def create(cls, path: str | Path, *, meta: Mapping[str, str], columns: Sequence[str],
               metrics: Sequence[str]) -> ResultStore:
        """Create a new store; refuses to overwrite an existing file.

        Parameters
        ----------
        meta : mapping of str to str
            Campaign description (design_text, seed, segctrl_version, settings, ...).
        columns : sequence of str
            Per-sample parameter columns.
        metrics : sequence of str
            Per-run metric columns.
        """
        p = Path(path)
        if p.exists():
            raise StoreError(f"store '{p}' already exists: pass --resume to continue that campaign, "
                             "or choose another --store")

        with writable(p, "store"):
            p.parent.mkdir(parents=True, exist_ok=True)
        # built under a temporary name and linked into place complete: a reader (a progress watcher,
        # a second campaign) never sees a half-created store, nor locks it while it is set up
        tmp = p.with_name(f".{p.name}.{os.getpid()}.creating")
        conn = cls._connect(tmp)
        try:
            conn.execute("BEGIN")
            conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            cols = ", ".join(f"{_ident(c)} {_sql_type(c)} NOT NULL" for c in columns)
            conn.execute(f"CREATE TABLE samples (idx INTEGER PRIMARY KEY, {cols})")
            mets = ", ".join(f"{_ident(m)} {_sql_type(m)}" for m in metrics)
            conn.execute(f"CREATE TABLE results (controller TEXT NOT NULL, idx INTEGER NOT NULL, {mets}, "
                         "PRIMARY KEY (controller, idx)) WITHOUT ROWID")
            rows = {**meta, "format": FORMAT, "columns": json.dumps(list(columns)),
                    "metrics": json.dumps(list(metrics)),
                    "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
            conn.executemany("INSERT INTO meta VALUES (?, ?)", [(k, str(v)) for k, v in rows.items()])
            conn.execute("COMMIT")
            conn.close()  # checkpoints the WAL into the file: nothing is left beside it
            try:
                os.link(tmp, p)  # atomic, and never replaces a store that appeared meanwhile
            except FileExistsError:
                raise StoreError(f"store '{p}' already exists: pass --resume to continue that campaign, "
                                 "or choose another --store") from None
            except OSError:  # a file system without hard links: the rename is still atomic
                os.replace(tmp, p)
        finally:
            conn.close()
            for leftover in (tmp, tmp.with_name(tmp.name + "-wal"), tmp.with_name(tmp.name + "-shm")):
                leftover.unlink(missing_ok=True)
        return cls(p, cls._connect(p))

    @classmethod
    def open(cls, path: str | Path) -> ResultStore:
        """Open an existing store."""
        p = Path(path)
        if not p.is_file():
            raise StoreError(f"store '{p}' does not exist")
        conn = None
        try:
            conn = cls._connect(p)
            return cls(p, conn)
        except sqlite3.DatabaseError as exc:  # not SQLite at all, or not a segctrl store
            if conn is not None:
                conn.close()
            raise StoreError(f"store '{p}' is not a readable SQLite store ({exc}): give the store of a "
                             "campaign, or another --store for a new one") from None

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def set_meta(self, key: str, value: str) -> None:
        """Update one meta entry (e.g. the sample count when a resume extends a campaign)."""
        self.conn.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, str(value)))
        self.meta[key] = str(value)

    def record_controllers(self, described: Mapping[str, Any]) -> None:
        """Record which controller runs under each label; refuse a label that ran another one.

        Parameters
        ----------
        described : mapping of str to dict
            label -> ``{"class": "module:Class", "params": {...}}`` (JSON-ready).

        Raises
        ------
        StoreError
            A label already in the store with results from a different class or parameters
            (a resume must continue the same controller). New labels are added.
        """
        stored = json.loads(self.meta.get("controllers", "{}"))
        for label, desc in described.items():
            old = stored.get(label)
            if old is not None and self.count(label) > 0 and \
                    json.dumps(old, sort_keys=True) != json.dumps(desc, sort_keys=True):
                diff = sorted(k for k in {*old.get("params", {}), *desc.get("params", {})}
                              if old.get("params", {}).get(k) != desc.get("params", {}).get(k))
                what = f"class {old.get('class')} -> {desc.get('class')}" if old.get("class") != desc.get("class") \
                    else f"parameters {', '.join(diff)}"
                raise StoreError(f"store '{self.path}': controller '{label}' was run with other settings ({what}); "
                                 "resume with the same controller, or choose another store")
        self.set_meta("controllers", json.dumps({**stored, **described}, sort_keys=True))

    def controllers_run(self) -> dict[str, Any]:
        """label -> class and parameters of the controller recorded under it (empty for old stores)."""
        return dict(json.loads(self.meta.get("controllers", "{}")))

    # ------------------------------------------------------------------ writing
    def write_chunk(self, controller: str, indices: NDArray[np.int64], columns: Mapping[str, NDArray],
                    metrics: Mapping[str, NDArray]) -> None:
        """Insert one chunk's samples and one controller's results in a single transaction.

        A sample already stored (by another controller) must be identical; a (controller,
        sample) already stored is an error -- resume never runs a sample twice.
        """
        idx = np.asarray(indices, dtype=np.int64)
        srows = list(zip(idx.tolist(), *(np.asarray(columns[c]).tolist() for c in self.columns), strict=True))
        mrows = list(zip([controller] * idx.size, idx.tolist(),
                         *(np.asarray(metrics[m]).tolist() for m in self.metrics), strict=True))
        ph_s = ", ".join("?" * (len(self.columns) + 1))
        ph_m = ", ".join("?" * (len(self.metrics) + 2))
        conn = self.conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            conn.executemany(f"INSERT OR IGNORE INTO samples VALUES ({ph_s})", srows)
            conn.executemany(f"INSERT INTO results VALUES ({ph_m})", mrows)
            conn.execute("COMMIT")
        except sqlite3.IntegrityError as exc:
            conn.execute("ROLLBACK")
            raise StoreError(f"{self.path}: results for controller '{controller}' already hold some of samples "
                             f"{idx.min()}..{idx.max()} ({exc})") from None
        except BaseException:
            conn.execute("ROLLBACK")
            raise

    # ------------------------------------------------------------------ reading
    def count(self, controller: str | None = None) -> int:
        """Number of stored results (of one controller, or all)."""
        if controller is None:
            return int(self.conn.execute("SELECT COUNT(*) FROM results").fetchone()[0])
        return int(self.conn.execute("SELECT COUNT(*) FROM results WHERE controller = ?",
                                     (controller,)).fetchone()[0])

    def controllers(self) -> list[str]:
        """Controllers with stored results, sorted by name."""
        rows = self.conn.execute("SELECT DISTINCT controller FROM results ORDER BY controller").fetchall()
        return [r[0] for r in rows]

    def done_mask(self, controller: str, n_samples: int) -> NDArray[np.bool_]:
        """Boolean mask (n_samples,) of the samples stored for ``controller``."""
        mask = np.zeros(n_samples, dtype=bool)
        cur = self.conn.execute("SELECT idx FROM results WHERE controller = ? AND idx < ?", (controller, n_samples))
        while True:
            rows = cur.fetchmany(65536)
            if not rows:
                break
            mask[np.fromiter((r[0] for r in rows), dtype=np.int64, count=len(rows))] = True
        return mask

    def missing(self, controller: str, n_samples: int, chunk_size: int) -> Iterator[NDArray[np.int64]]:
        """Chunks (index arrays of at most ``chunk_size``) of the samples still to run."""
        todo = np.flatnonzero(~self.done_mask(controller, n_samples))
        for start in range(0, todo.size, chunk_size):
            yield todo[start:start + chunk_size]

    def metric(self, controller: str, name: str, n_samples: int | None = None) -> NDArray:
        """One metric column for ``controller`` ordered by sample index."""
        _check_stored("metric", name, self.metrics)
        q, args = _first_samples(f"SELECT {_ident(name)} FROM results WHERE controller = ?", [controller],
                                 n_samples, "idx")
        cur = self.conn.execute(q + " ORDER BY idx", args)  # streamed: no Python list of n rows
        return np.fromiter((np.nan if r[0] is None else r[0] for r in cur), dtype=float)

    def column(self, name: str, n_samples: int | None = None) -> NDArray:
        """One sample-parameter column ordered by index (all samples, or those < n_samples)."""
        if name != "idx":
            _check_stored("column", name, self.columns)
        q, args = _first_samples(f"SELECT {_ident(name)} FROM samples", [], n_samples, "idx")
        rows = self.conn.execute(q + " ORDER BY idx", args).fetchall()
        return np.array([r[0] for r in rows])

    def sample_column(self, controller: str, name: str, n_samples: int | None = None) -> NDArray:
        """A parameter column over the samples ``controller`` has results for, ordered by index
        (aligned with :meth:`metric`)."""
        _check_stored("column", name, self.columns)
        q, args = _first_samples(f"SELECT s.{_ident(name)} FROM results r JOIN samples s ON s.idx = r.idx "
                                 "WHERE r.controller = ?", [controller], n_samples, "r.idx")
        cur = self.conn.execute(q + " ORDER BY r.idx", args)
        dtype = np.int64 if _sql_type(name) == "INTEGER" else float
        return np.fromiter((r[0] for r in cur), dtype=dtype)

    def rows(self, controller: str, order: Sequence[tuple[str, bool]] = (("idx", False),),
             limit: int | None = None, n_samples: int | None = None) -> list[dict[str, Any]]:
        """Joined sample + result rows for ``controller`` as dicts, sorted and limited in SQL.

        ``order`` is a sequence of (field, descending) pairs; ties are broken by sample index.
        """
        parts = []
        for k, desc in order:
            if k != "idx" and k not in self.metrics and k not in self.columns:
                raise StoreError(f"cannot order by unknown field '{k}'")
            parts.append(f"{'s.idx' if k == 'idx' else _ident(k)} {'DESC' if desc else 'ASC'}")
        cols = ", ".join(f"s.{_ident(c)}" for c in self.columns)
        mets = ", ".join(f"r.{_ident(m)}" for m in self.metrics)
        q, args = _first_samples(f"SELECT s.idx, {cols}, {mets} FROM results r JOIN samples s ON s.idx = r.idx "
                                 "WHERE r.controller = ?", [controller], n_samples, "s.idx")
        q += f" ORDER BY {', '.join(parts)}, s.idx ASC"
        if limit is not None:
            q += " LIMIT ?"
            args.append(int(limit))
        names = ["idx", *self.columns, *self.metrics]
        return [dict(zip(names, r, strict=True)) for r in self.conn.execute(q, args)]

    def iter_frames(self, batch: int = 100_000) -> Iterator[list[tuple[Any, ...]]]:
        """All joined rows (controller, idx, columns..., metrics...) in batches, for export."""
        cols = ", ".join(f"s.{_ident(c)}" for c in self.columns)
        mets = ", ".join(f"r.{_ident(m)}" for m in self.metrics)
        cur = self.conn.execute(f"SELECT r.controller, s.idx, {cols}, {mets} FROM results r "
                                "JOIN samples s ON s.idx = r.idx ORDER BY r.controller, s.idx")
        while True:
            rows = cur.fetchmany(batch)
            if not rows:
                return
            yield rows

    @property
    def field_names(self) -> list[str]:
        """Names of the exported fields, in order."""
        return ["controller", "idx", *self.columns, *self.metrics]
