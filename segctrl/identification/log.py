"""A ride log as :func:`~segctrl.identification.identify` reads it.

The log is a CSV with a header line, as ``segctrl simulate --save-trajectory`` writes it
(:meth:`segctrl.simulate.results.ClosedLoopResult.to_csv`): a time column ``t`` (s), the inputs
``F_T`` (N) and, when it varies, ``beta`` (rad; a ``rider_lean`` column, when there is one, is added
to it: the total lean the plant saw), and the measured channels. Which channels are measured
depends on the design:

* a design with ``[sensors]``: the raw sensor vector ``encoder`` (m), ``gyro`` (rad/s), ``accel_t``,
  ``accel_n`` (m/s^2), of the fitted sensors, under the sensors' own channel names
  (:data:`segctrl.sensors.model.SENSOR_CHANNELS`), as the simulator writes them. Logs written before
  the simulator named them so carry that vector under the measured states' names ``x_meas``,
  ``x_dot_meas``, ``theta_meas``, ``theta_dot_meas`` (in this order): those are read as the sensor
  channels when the raw names are absent (the result's notes say so);
* a design without: the noisy states ``x_meas``, ``x_dot_meas``, ``theta_meas``, ``theta_dot_meas``.

True-state columns (``x``, ``theta``, ...) are never used (the result says so when they are
present). ``columns`` maps the log's own names: ``{"F_T": "motor_force", ...}``.

The time stamps must rise; the sample period is the median step. A gap (a step of two to ten
periods) splits the log there, with a warning; a step that is not a whole number of periods, or
a longer gap, is refused. A NaN or infinite value is refused with its row and column, except in a
measured channel, where it is left out of the fit with a warning.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import FileAccessError, ParameterError

__all__ = ["INPUT_COLUMNS", "MEASURED_STATE_COLUMNS", "SENSOR_LOG_CHANNELS", "STATE_COLUMNS", "RideLog",
           "check_channels", "log_channels", "read_log"]

#: The measured state channels of a design without sensors.
MEASURED_STATE_COLUMNS: tuple[str, ...] = ("x_meas", "x_dot_meas", "theta_meas", "theta_dot_meas")
#: The raw sensor channels of a design with sensors, each with the sensor it needs.
SENSOR_LOG_CHANNELS: tuple[tuple[str, str], ...] = (("encoder", "encoder"), ("gyro", "gyro"),
                                                    ("accel_t", "accelerometer"), ("accel_n", "accelerometer"))
#: The true-state columns a simulated log has (ignored).
STATE_COLUMNS: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot")
#: The input columns (``beta`` optional).
INPUT_COLUMNS: tuple[str, ...] = ("F_T", "beta")
#: The longest gap split over (in sample periods); longer ones are refused.
MAX_GAP_STEPS = 10


@dataclass(frozen=True)
class RideLog:
    """A ride log, checked.

    Attributes
    ----------
    t : ndarray of shape (n,)
        Time (s), rising.
    thrust, beta : ndarray of shape (n,)
        Thrust F_T (N) and total lean input beta (rad), held over the next interval.
    channels : dict of str to ndarray of shape (n,)
        The measured channels by name (NaN where a value is left out).
    dt : float
        Sample period (s).
    pieces : list of (int, int)
        Contiguous stretches [start, stop) of rows (split at gaps).
    notes : list of str
        What the reader did (columns ignored, gaps split over, values left out).
    source : str
        Where the log came from.
    """

    t: NDArray[np.float64]
    thrust: NDArray[np.float64]
    beta: NDArray[np.float64]
    channels: dict[str, NDArray[np.float64]]
    dt: float
    pieces: list[tuple[int, int]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    source: str = "<data>"

    def __len__(self) -> int:
        return int(self.t.shape[0])


def log_channels(sensors: Any) -> list[tuple[str, str | None]]:
    """The measured channels a design's log has: (channel, fallback column), in the sensor vector's order.

    ``sensors`` is the design's :class:`~segctrl.sensors.SensorSet` or None.
    """
    if sensors is None:
        return [(c, None) for c in MEASURED_STATE_COLUMNS]
    return [(name, MEASURED_STATE_COLUMNS[i]) for i, (name, sensor) in enumerate(SENSOR_LOG_CHANNELS)
            if sensors.has(sensor)]


def _read_csv(path: str | os.PathLike[str]) -> tuple[list[str], NDArray[np.float64]]:
    p = Path(path)
    if not p.exists():
        raise FileAccessError(f"log '{os.fspath(path)}' cannot be read: no such file")
    if p.is_dir():
        raise FileAccessError(f"log '{os.fspath(path)}' cannot be read: it is a directory")
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError:
        raise ParameterError(f"log '{os.fspath(path)}': not a CSV text file (not UTF-8 text)") from None
    except OSError as exc:
        raise FileAccessError(f"log '{os.fspath(path)}' cannot be read: {exc.strerror}") from None
    lines = [ln for ln in lines if ln.strip()]
    if len(lines) < 2:
        raise ParameterError(f"log '{os.fspath(path)}': not a CSV log (needs a header line and data rows)")
    header = [h.strip() for h in lines[0].split(",")]
    rows = []
    for i, ln in enumerate(lines[1:], start=2):
        cells = ln.split(",")
        if len(cells) != len(header):
            raise ParameterError(f"log '{os.fspath(path)}' line {i}: {len(cells)} values, the header has "
                                 f"{len(header)} columns (not a CSV log?)")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            bad = next(c for c in cells if not _is_float(c))
            raise ParameterError(f"log '{os.fspath(path)}' line {i}: {bad.strip()!r} is not a number "
                                 "(not a CSV log of numbers?)") from None
    return header, np.array(rows, dtype=float)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_log(log: str | os.PathLike[str] | Mapping[str, Any], sensors: Any = None, *,
             columns: Mapping[str, str] | None = None) -> RideLog:
    """Read and check a ride log (see the module docstring).

    Parameters
    ----------
    log : path or mapping
        A CSV file, or columns by name (arrays of one length).
    sensors : SensorSet, optional
        The design's sensors (None: the log measures the states).
    columns : mapping, optional
        Our name -> the log's column name, for logs named otherwise.

    Raises
    ------
    ParameterError
        A log that is not a CSV of numbers, misses ``t``, ``F_T`` or a channel of the design, has
        time that does not rise or is irregular, or a NaN/infinite time or input (row and column named).
    FileAccessError
        A file that does not exist or cannot be read.
    """
    if isinstance(log, Mapping):
        source = "<data>"
        data = {str(k): np.asarray(v, dtype=float).ravel() for k, v in log.items()}
        lengths = {len(v) for v in data.values()}
        if len(lengths) != 1:
            raise ParameterError(f"log: columns of different lengths {sorted(lengths)}")
    else:
        source = os.fspath(log)
        header, rows = _read_csv(log)
        data = {h: rows[:, j] for j, h in enumerate(header)}
    notes: list[str] = []
    mapping = dict(columns or {})
    known = {"t", *INPUT_COLUMNS, "rider_lean", *MEASURED_STATE_COLUMNS, *(c for c, _ in SENSOR_LOG_CHANNELS)}
    for ours, theirs in mapping.items():
        if ours not in known:
            raise ParameterError(f"--columns {ours}={theirs}: {ours!r} is not a log column; allowed: "
                                 f"{', '.join(sorted(known))}")
        if theirs not in data:
            raise ParameterError(f"--columns {ours}={theirs}: the log has no column {theirs!r}; it has "
                                 f"{', '.join(data)}")

    def col(name: str) -> NDArray[np.float64] | None:
        key = mapping.get(name, name)
        return data.get(key)

    def label(name: str) -> str:
        return mapping.get(name, name)

    t = col("t")
    if t is None:
        raise ParameterError(f"log {source}: no time column 't' (s); columns: {', '.join(data)}")
    thrust = col("F_T")
    if thrust is None:
        raise ParameterError(f"log {source}: no input column 'F_T' (N, the thrust applied); columns: "
                             f"{', '.join(data)}")
    beta = col("beta")
    beta = np.zeros_like(t) if beta is None else beta
    lean = col("rider_lean")
    if lean is not None:
        beta = beta + lean
        notes.append("beta: the log's beta plus its rider_lean (the total lean the plant saw)")
    for name, vals in (("t", t), ("F_T", thrust), ("beta", beta)):
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            raise ParameterError(f"log {source}: row {int(bad[0]) + 1}, column {label(name)!r}: "
                                 f"{float(vals[bad[0]])!r} "
                                 "(time and inputs must be finite numbers)")
    if t.size < 2:
        raise ParameterError(f"log {source}: {t.size} row; a fit needs many")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        raise ParameterError(f"log {source}: row {i + 2}, column {label('t')!r}: t = {float(t[i + 1])!r} after "
                             f"{float(t[i])!r} (time must rise)")
    dt = float(np.median(steps))
    ratio = steps / dt
    whole = np.round(ratio)
    off = np.flatnonzero(np.abs(ratio - whole) > 1e-3)
    if off.size:
        i = int(off[0])
        raise ParameterError(f"log {source}: row {i + 2}: time step {steps[i]:.6g} s is not a whole number of the "
                             f"log's period {dt:.6g} s (irregular time stamps: resample the log first)")
    long = np.flatnonzero(whole > MAX_GAP_STEPS)
    if long.size:
        i = int(long[0])
        raise ParameterError(f"log {source}: row {i + 2}: a gap of {steps[i]:.6g} s ({int(whole[i])} periods; "
                             f"at most {MAX_GAP_STEPS} are split over): cut the log there")
    cuts = [int(i) + 1 for i in np.flatnonzero(whole > 1)]
    for i in cuts:
        notes.append(f"warning: a gap of {steps[i - 1]:.6g} s before row {i + 1}: the fit is split there")
    bounds = [0, *cuts, int(t.size)]
    pieces = list(itertools.pairwise(bounds))

    channels: dict[str, NDArray[np.float64]] = {}
    missing: list[str] = []
    for name, fallback in log_channels(sensors):
        arr = col(name)
        if arr is None and fallback is not None and name not in mapping:
            arr = col(fallback)
            if arr is not None:
                notes.append(f"{name}: read from column {label(fallback)!r} (the name older simulator logs give it)")
        if arr is None:
            missing.append(name if fallback is None else f"{name} (or {fallback})")
            continue
        arr = np.array(arr, dtype=float)
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            notes.append(f"warning: column {name!r}: {bad.size} non-finite value(s), first at row {int(bad[0]) + 1}, "
                         "left out of the fit")
            arr[bad] = math.nan
        channels[name] = arr
    raw = [c for c, _ in SENSOR_LOG_CHANNELS if c in data]
    if missing and sensors is None and raw:
        raise ParameterError(f"log {source}: its channels {', '.join(raw)} are raw sensor readings: they do not "
                             "match a design without [sensors] (give the design the log was ridden on)")
    if missing:
        what = "the design's sensors" if sensors is not None else "a design without [sensors]"
        raise ParameterError(f"log {source}: no column for {', '.join(missing)}, which {what} measure; columns: "
                             f"{', '.join(data)} (--columns NAME=COLUMN maps other names)")
    ignored = [c for c in STATE_COLUMNS if c in data]
    if ignored:
        notes.append(f"true-state columns {', '.join(ignored)} ignored (only measured channels are used)")
    return RideLog(t=np.asarray(t, dtype=float), thrust=np.asarray(thrust, dtype=float),
                   beta=np.asarray(beta, dtype=float), channels=channels, dt=dt, pieces=pieces, notes=notes,
                   source=source)


def check_channels(log: RideLog, sensors: Any, gravity: float) -> None:
    """Refuse a log whose channels are not what the design measures (a raw-sensor log read as states, or
    the reverse): with sensors, the accelerometer's body-axis channel reads about g; without, the pitch
    rate channel is the rate of the pitch channel.

    Raises
    ------
    ParameterError
        Naming the channel, what it holds and what the design expects.
    """
    ch = log.channels
    if sensors is not None and "accel_n" in ch:
        mean = float(np.nanmean(ch["accel_n"]))
        if not 0.5 * gravity <= mean <= 1.5 * gravity:
            raise ParameterError(f"log {log.source}: channel accel_n averages {mean:.3g} m/s^2, the body-axis "
                                 f"accelerometer reads about g = {gravity:g}: the log's channels do not match the "
                                 "design's sensors (a log of the states needs a design without [sensors])")
    if sensors is None and "theta_meas" in ch and "theta_dot_meas" in ch:
        rate = np.diff(ch["theta_meas"]) / log.dt
        ref = ch["theta_dot_meas"][:-1]
        ok = np.isfinite(rate) & np.isfinite(ref)
        scale = float(np.sqrt(np.mean(ref[ok] ** 2))) if ok.any() else 0.0
        if scale > 1.0 and abs(float(np.mean(ref[ok]))) > 0.8 * scale:
            raise ParameterError(f"log {log.source}: channel theta_dot_meas averages {float(np.mean(ref[ok])):.3g} "
                                 "rad/s, not a pitch rate of a balancing vehicle: the log's channels do not match a "
                                 "design without [sensors] (a log of raw sensors: name the design with its "
                                 "[sensors])")
