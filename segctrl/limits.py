"""Resource limits: estimate the memory and compute time of a command before any work.

A typo (``--samples 1000000000000``, ``--t-end 1e9``) must not run numpy into a
MemoryError nor start a campaign that would run for years: every entry point that
sizes work from user input (a run's length, a Monte Carlo campaign, a report, a sweep
grid, a recovery grid) asks this module first, and a request above a limit raises
:class:`ResourceLimitError` naming the field, the value, the estimate and the limit,
within milliseconds.

The limits (also in the README, "Resource limits")
--------------------------------------------------
- :data:`MAX_T_END` = 3600 s of simulated time per run (:data:`segctrl.constants.MAX_T_END`):
  an hour of riding. A transporter's battery lasts one to two hours, and every question of
  this toolkit (balance, recovery, tracking, tipping distance) is answered within minutes.
- :data:`MAX_RUN_STEPS` = 10,000,000 integration steps per run (``t_end / substep``, and
  ``t_end / dt`` controller steps): 3600 s at the default 1 ms step is 3.6 million; a finer
  step is allowed for shorter runs.
- :data:`MAX_SAMPLES` = 10,000,000 Monte Carlo samples per campaign or report: the Wilson
  interval of an upright fraction is then +-0.03 percentage points at worst, far below any
  difference between controllers; beyond that only the memory and the hours grow.
- :data:`MAX_GRID_RUNS` = 1,000,000 runs per sweep grid (points x plants) or recovery grid.
- :data:`MAX_MEMORY_BYTES` = 2 GiB estimated for the arrays one command holds at once
  (the campaign's summary reads every sample's parameters and metrics per controller).
- :data:`MAX_COMPUTE_S` = 24 h of estimated compute, per worker process: a campaign that
  needs more is split by the user (``--resume`` extends a store), not started by a typo.
- :data:`MAX_DELAY_STEPS` = 1000 samples of pure delay (:data:`segctrl.constants.MAX_DELAY_STEPS`),
  for the simulations' measurement delay and the analysed delay (``--delay``, ``[analysis] delay``)
  alike: the analysed loop holds two states per delayed sample (``4 + 2 q`` for q samples), and its
  margins cost about the cube of that per frequency, so a delay of seconds at 100 Hz is hours of
  analysis and gigabytes; a measurement that old cannot balance anything anyway.

The estimates use conservative (fast-machine) rates, :data:`ENGINE_RATE` and
:data:`STEPPED_RATE`, so that they only refuse what cannot be meant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from segctrl.constants import MAX_DELAY_STEPS, MAX_T_END
from segctrl.errors import ParameterError

__all__ = [
    "ENGINE_RATE",
    "MAX_COMPUTE_S",
    "MAX_DELAY_STEPS",
    "MAX_GRID_RUNS",
    "MAX_MEMORY_BYTES",
    "MAX_RUN_STEPS",
    "MAX_SAMPLES",
    "MAX_T_END",
    "STEPPED_RATE",
    "Estimate",
    "ResourceLimitError",
    "check_batch",
    "check_campaign",
    "check_count",
    "check_delay",
    "check_run",
    "delay_analysis_seconds",
    "fmt_bytes",
    "fmt_seconds",
]

#: Most integration (or controller) steps of one run.
MAX_RUN_STEPS: int = 10_000_000
#: Most Monte Carlo samples of one campaign or report.
MAX_SAMPLES: int = 10_000_000
#: Most runs of one sweep grid or recovery grid.
MAX_GRID_RUNS: int = 1_000_000
#: Largest estimated memory of one command (bytes).
MAX_MEMORY_BYTES: int = 2 * 1024**3
#: Largest estimated compute time of one command, per worker process (s).
MAX_COMPUTE_S: float = 24 * 3600.0

#: Run-substeps per second of the batch engine (numba, one process): 7e6 measured on a shared
#: two-core machine (10,000-sample campaign of designs/robust.toml), rounded up.
ENGINE_RATE: float = 1e7
#: Controller steps per second of a stepped controller (an MPC, one run at a time): 3,500
#: measured for the linear MPC, rounded up.
STEPPED_RATE: float = 5e3
#: Compute time (s) of a design's margins with 100 samples of analysed delay: the loop stores one
#: past input per delayed sample and its margins cost grows with the cube of its states (31 s
#: measured for ``segctrl design lqr --delay 1.0`` at dt = 0.01 s on a quiet two-core machine,
#: 5.4 s at 0.5 s; 1.5 s of it is the command's start).
DELAY_ANALYSIS_S_AT_100: float = 30.0

#: Bytes per controller step of one stored trajectory (time, states, inputs, references).
TRAJECTORY_BYTES: int = 16 * 8
#: Bytes per run a batch holds (initial state, per-run parameters, metrics).
BATCH_RUN_BYTES: int = 64 * 8


class ResourceLimitError(ParameterError):
    """A request whose estimated size, memory or time is above a limit of :mod:`segctrl.limits`."""


@dataclass(frozen=True)
class Estimate:
    """What a request would cost.

    Attributes
    ----------
    runs : int
        Closed- or open-loop runs.
    steps : float
        Integration steps over all runs.
    bytes : float
        Memory held at once (bytes).
    seconds : float
        Compute time at the module's rates, per worker (s).
    """

    runs: int
    steps: float
    bytes: float
    seconds: float

    def describe(self) -> str:
        """``"about 1.2 GB of memory and 3.4 h of compute"``."""
        return f"about {fmt_bytes(self.bytes)} of memory and {fmt_seconds(self.seconds)} of compute"


def fmt_bytes(n: float) -> str:
    """Bytes as text with a binary unit (``"2 GiB"``)."""
    if not math.isfinite(n):
        return "unbounded"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def fmt_seconds(s: float) -> str:
    """Seconds as text in the largest fitting unit (``"3.4 h"``)."""
    if not math.isfinite(s):
        return "unbounded time"
    for unit, size, start in (("years", 365.25 * 86400, 365.25 * 86400), ("days", 86400, 2 * 86400),
                              ("h", 3600, 3600), ("min", 60, 60)):
        if s >= start:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"


def _number(field: str, value: object) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ParameterError(f"{field} = {value!r}: expected a number") from None
    if not math.isfinite(v):
        raise ParameterError(f"{field} = {value!r}: must be finite")
    return v


def _refuse(field: str, value: object, what: str, limit: str) -> ResourceLimitError:
    return ResourceLimitError(f"{field} = {value!r}: {what}; the limit is {limit} (segctrl.limits, README "
                              "'Resource limits')")


def check_count(field: str, value: int, limit: int, what: str = "") -> int:
    """Refuse a count above ``limit`` (samples, grid points) before anything is allocated.

    Parameters
    ----------
    field : str
        The option or argument named in the message (``samples``, ``--samples``).
    value : int
        The count.
    limit : int
        The largest allowed count.
    what : str
        What is counted, for the message (``"samples"``).
    """
    if value > limit:
        raise _refuse(field, value, f"{value:,} {what}".rstrip() + " is too many", f"{limit:,} {what}".rstrip())
    return value


def check_delay(field: str, value: object, dt: float) -> int:
    """Refuse a pure delay longer than :data:`MAX_DELAY_STEPS` samples of ``dt``, before any loop is built.

    The analysed loop (:func:`segctrl.analysis.loops.delayed_zoh`) stores one past input per
    delayed sample: a delay of q samples adds ``q`` times the inputs to its states, and every
    margin is evaluated on them (``--delay 1e6`` would ask for petabytes).

    Parameters
    ----------
    field : str
        The option or key named in the message (``--delay``, ``[analysis] delay``).
    value : float
        The delay (s), finite and >= 0.
    dt : float
        The controller's sample period (s).

    Returns
    -------
    int
        The delay in whole samples, rounded up (a fractional part is one more stored input).
    """
    tau = _number(field, value)
    if tau < 0:
        raise ParameterError(f"{field} = {value!r} s: must be >= 0 s")
    step = _number("dt", dt)
    samples = tau / step
    if samples > MAX_DELAY_STEPS + 1e-9:
        raise _refuse(field, value, f"{tau:g} s at dt = {step:g} s is {samples:,.4g} samples of delay",
                      f"{MAX_DELAY_STEPS:,} samples ({MAX_DELAY_STEPS * step:g} s at this dt)")
    return math.ceil(samples - 1e-9)


def delay_analysis_seconds(samples: int) -> float:
    """Estimated compute time (s) of the margins of a loop analysed with ``samples`` of pure delay.

    Cubic in the samples (:data:`DELAY_ANALYSIS_S_AT_100` at 100); zero without a delay.
    """
    return DELAY_ANALYSIS_S_AT_100 * (max(int(samples), 0) / 100.0) ** 3


def check_run(t_end: float, step: float, *, dt: float | None = None, field: str = "t_end") -> Estimate:
    """Refuse a run longer than :data:`MAX_T_END` or with more than :data:`MAX_RUN_STEPS` steps.

    Parameters
    ----------
    t_end : float
        Run length (s).
    step : float
        Integration step (s) (the RK4 substep).
    dt : float, optional
        Controller sample time (s).
    field : str
        Name of the run length in the message (``t_end``, ``--t-end``).

    Returns
    -------
    Estimate
        Of the one run.
    """
    t = _number(field, t_end)
    h = _number("substep", step)
    if t > MAX_T_END:
        raise _refuse(field, t_end, f"a run of {t:.4g} s simulated time is too long", f"{MAX_T_END:g} s")
    if h <= 0:
        raise ParameterError(f"substep = {step!r} s: must be > 0")
    steps = t / h
    if steps > MAX_RUN_STEPS:
        raise _refuse("substep", step, f"{t:g} s at {h:g} s is {steps:.3g} integration steps",
                      f"{MAX_RUN_STEPS:,} steps per run")
    ctrl_steps = t / dt if dt else steps
    if ctrl_steps > MAX_RUN_STEPS:
        raise _refuse(field, t_end, f"{t:g} s at dt = {dt:g} s is {ctrl_steps:.3g} controller steps",
                      f"{MAX_RUN_STEPS:,} steps per run")
    return Estimate(1, steps, ctrl_steps * TRAJECTORY_BYTES, steps / ENGINE_RATE)


def _check_estimate(field: str, value: object, est: Estimate, workers: int) -> Estimate:
    if est.bytes > MAX_MEMORY_BYTES:
        raise _refuse(field, value, f"{est.runs:,} runs need {est.describe()}",
                      f"{fmt_bytes(MAX_MEMORY_BYTES)} of memory")
    per_worker = est.seconds / max(1, workers)
    if per_worker > MAX_COMPUTE_S:
        raise _refuse(field, value, f"{est.runs:,} runs need {est.describe()}"
                      + (f" ({fmt_seconds(per_worker)} on each of {workers} workers)" if workers > 1 else ""),
                      f"{fmt_seconds(MAX_COMPUTE_S)} of compute per worker")
    return est


def check_batch(field: str, value: object, runs: int, t_end: float, step: float, *,
                grid: bool = True, workers: int = 1, t_field: str = "t_end") -> Estimate:
    """Refuse a batch of ``runs`` runs (a sweep grid, a recovery grid) that cannot fit.

    Parameters
    ----------
    field, value
        The option that sized the batch and its value, for the message.
    runs : int
        Number of runs.
    t_end, step : float
        Run length and integration step (s).
    grid : bool
        Also hold ``runs`` to :data:`MAX_GRID_RUNS`.
    workers : int
        Worker processes sharing the work.
    t_field : str
        Name of the run length in the message.
    """
    run = check_run(t_end, step, field=t_field)
    if grid and runs > MAX_GRID_RUNS:
        raise _refuse(field, value, f"{runs:,} runs is too many", f"{MAX_GRID_RUNS:,} runs")
    est = Estimate(runs, runs * run.steps, runs * BATCH_RUN_BYTES, runs * run.steps / ENGINE_RATE)
    return _check_estimate(field, value, est, workers)


def check_campaign(samples: int, t_end: float, *, substep: float = 1e-3, dt: float = 0.01,
                   linear: int = 1, stepped: int = 0, stepped_samples: int | None = None,
                   param_columns: int = 24, metric_columns: int = 24, workers: int = 1,
                   field: str = "samples") -> Estimate:
    """Refuse a Monte Carlo campaign (or a report's) above the limits, before any store is made.

    Parameters
    ----------
    samples : int
        Samples per controller.
    t_end : float
        Run length (s).
    substep, dt : float
        Integration step and controller sample time (s).
    linear, stepped : int
        Controllers run in batches by the engine, and stepped run by run (the MPCs).
    stepped_samples : int, optional
        Samples of the stepped controllers (the report's ``nonlinear_samples``); default ``samples``.
    param_columns, metric_columns : int
        Columns stored per sample (its parameters) and per sample and controller (its metrics).
        The summary holds them as float64, twice (sorting for percentiles): the memory estimate.
    workers : int
        Worker processes sharing the work.
    field : str
        The option named in the message.
    """
    check_count(field, samples, MAX_SAMPLES, "samples")
    ns = samples if stepped_samples is None else stepped_samples
    check_count("nonlinear_samples" if stepped_samples is not None else field, ns, MAX_SAMPLES, "samples")
    run = check_run(t_end, substep, dt=dt)
    runs = samples * linear + ns * stepped
    seconds = samples * linear * run.steps / ENGINE_RATE + ns * stepped * (t_end / dt) / STEPPED_RATE
    mem = 2 * 8.0 * (samples * param_columns + (samples * linear + ns * stepped) * metric_columns)
    est = Estimate(runs, runs * run.steps, mem, seconds)
    return _check_estimate(field, samples, est, workers)
