"""Open loop (constant F_T, beta) on any plant, batch-first, through the closed-loop engine.

The report's open-loop experiment on the ideal *or* the slip plant (or any
:class:`~segctrl.plant.protocol.Plant`), for n runs at once (different thrusts, leans,
tilts, parameters): the grid sweeps and the CLI's ``simulate --open-loop --plant slip``
both run through :func:`open_loop_batch`. It is the engine's loop
(:func:`~segctrl.simulate.kernel.run_numpy`) with a constant input per run
(:class:`~segctrl.simulate.kernel.ConstantPolicy`), no actuator limits, and one plant
step per sample: the plant's own ``step`` (the slip plant's ROS2, RK4 otherwise). Tip
detection is the engine's (``|theta| >= pi/2``, located by linear interpolation inside
the step, the run frozen there), and the loop stops when every run has tipped.

Slip metrics come from the plant's monitor (:class:`~segctrl.plant.slip.SlipMonitor`,
the one source for the closed loop too); zeros / NaN on a plant without one:

* ``max_slip_speed`` (m/s): max over the run of ``|R*wheel_rate - x_dot|``;
* ``slip_time`` (s): time with ``|R*wheel_rate - x_dot| > SLIP_SPEED_THRESHOLD``
  (the step in which the rider tips counts up to the tip only);
* ``slip_onset_time`` (s) and ``slip_onset_theta`` (rad): when the wheels first
  slipped, and the pitch then (NaN if they never did);
* ``slip_events``: number of separate slip intervals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.constants import TIP_ANGLE
from segctrl.errors import ParameterError
from segctrl.limits import check_run
from segctrl.simulate import metrics as M
from segctrl.simulate.kernel import ConstantPolicy, KernelSetup, run_numpy
from segctrl.simulate.openloop import OpenLoopResult, TipEvent, check_open_loop_inputs
from segctrl.validation import Interval

__all__ = ["OpenLoopBatch", "open_loop_batch", "plant_step", "simulate_open_loop_plant"]


def plant_step(plant: Any, s: NDArray[np.float64], u: NDArray[np.float64], push: Any,
               h: float) -> NDArray[np.float64]:
    """One fixed step h (s) of ``plant`` with u and push held: ``plant.step`` (RK4 by default)."""
    return plant.step(s, u, push, h)


@dataclass(frozen=True)
class OpenLoopBatch:
    """Per-run outcome of :func:`open_loop_batch`; every field an array of shape (n,).

    Attributes
    ----------
    tipped : bool
    tip_time : float
        Tip time (s), NaN if upright at t_end.
    distance : float
        Base position x at the tip (m) -- the report's "distance before tipping" --
        or at t_end if the rider stayed up.
    direction : int
        +1 tipped forward (theta = +pi/2), -1 backward, 0 upright.
    t_stop : float
        Tip time or t_end (s).
    max_slip_speed, slip_time, slip_onset_time, slip_onset_theta, slip_events
        See the module docstring (m/s, s, s, rad, count); zeros/NaN on the ideal plant.
    final_state : ndarray of shape (n, n_states)
    """

    tipped: NDArray[np.bool_]
    tip_time: NDArray[np.float64]
    distance: NDArray[np.float64]
    direction: NDArray[np.int64]
    t_stop: NDArray[np.float64]
    max_slip_speed: NDArray[np.float64]
    slip_time: NDArray[np.float64]
    slip_onset_time: NDArray[np.float64]
    slip_onset_theta: NDArray[np.float64]
    slip_events: NDArray[np.int64]
    final_state: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.tipped.shape[0])

    def row(self, i: int) -> dict[str, Any]:
        """JSON-ready summary of run i."""
        direction = {1: "forward", -1: "backward"}.get(int(self.direction[i]))
        return {
            "tipped": bool(self.tipped[i]),
            "tip_time": float(self.tip_time[i]) if self.tipped[i] else None,
            "distance": float(self.distance[i]),
            "direction": direction,
            "max_slip_speed": float(self.max_slip_speed[i]),
            "slip_time": float(self.slip_time[i]),
            "slip_onset_time": None if np.isnan(self.slip_onset_time[i]) else float(self.slip_onset_time[i]),
            "slip_onset_theta": None if np.isnan(self.slip_onset_theta[i]) else float(self.slip_onset_theta[i]),
            "slip_events": int(self.slip_events[i]),
        }


#: Ranges of an open-loop batch's scalar settings, declared once (the thrust and lean:
#: :func:`segctrl.simulate.openloop.check_open_loop_inputs`).
OPEN_LOOP_CONSTRAINTS: dict[str, Interval] = {
    "t_end": Interval(0.0, math.inf, closed="neither", unit="s"),  # its upper limit: segctrl.limits.check_run
    "step": Interval(0.0, 0.05, closed="right", unit="s"),
    "theta0": Interval(-TIP_ANGLE, TIP_ANGLE, closed="neither", unit="rad", low_text="-pi/2", high_text="pi/2"),
}


def _as_column(value: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ParameterError(f"{name}: shape {arr.shape}, expected a scalar or ({n},)")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: every value must be finite")
    return arr


def open_loop_batch(
    plant: Any,
    thrust: ArrayLike,
    beta: ArrayLike,
    theta0: ArrayLike = 0.0,
    *,
    t_end: float = 30.0,
    step: float = 1e-3,
    n: int | None = None,
    record: bool = False,
) -> tuple[OpenLoopBatch, dict[str, NDArray[np.float64]]]:
    """Run n open loops with constant thrust and lean from rest (tilt theta0).

    Parameters
    ----------
    plant : Plant
        May carry per-run parameters (BatchParams, BatchSlipParams) of length n.
    thrust, beta, theta0 : float or array of shape (n,)
        Thrust F_T (N), lean offset beta (rad), initial pitch (rad).
    t_end : float
        Final time (s) for runs that do not tip.
    step : float
        Fixed integration step (s); t_end is split into ceil(t_end / step) equal steps.
    n : int, optional
        Number of runs, if every input is a scalar and the plant's parameters are arrays.
    record : bool
        Also return the trajectories (all steps): ``{"t": (K+1,), "states": (n, K+1, ns)}``,
        the interpolated tip state in the step of the tip, NaN after it.

    Returns
    -------
    OpenLoopBatch, dict
    """
    t_end = OPEN_LOOP_CONSTRAINTS["t_end"].check("t_end", t_end)
    step = OPEN_LOOP_CONSTRAINTS["step"].check("step", step)
    sizes = [np.size(v) for v in (thrust, beta, theta0)]
    n_runs = int(n if n is not None else max(sizes))
    F = _as_column(thrust, n_runs, "thrust")
    B = _as_column(beta, n_runs, "beta")
    th0 = _as_column(theta0, n_runs, "theta0")
    for i in np.flatnonzero(np.abs(th0) >= TIP_ANGLE)[:1]:
        OPEN_LOOP_CONSTRAINTS["theta0"].check("theta0" if np.ndim(theta0) == 0 else f"theta0[{i}]", float(th0[i]))

    check_open_loop_inputs(F, B)
    check_run(t_end, step)
    ns = int(plant.n_states)
    s0 = np.array([np.asarray(plant.initial_state(float(a), 0.0), dtype=float) for a in th0]).reshape(n_runs, ns)
    K = int(np.ceil(t_end / step - 1e-9))
    h = t_end / K
    no_push = np.zeros((n_runs, 0))
    setup = KernelSetup(
        dt=h, n_sub=1, n_steps=K, s0=s0, r_grid=np.broadcast_to(np.zeros(1), (n_runs, K + 1)),
        lean_grid=np.broadcast_to(np.zeros(1), (K + 1,)), push_force=no_push, push_duration=no_push,
        push_time=no_push, noise_std=np.zeros((n_runs, 4)), noise_seed=np.zeros(n_runs, dtype=np.int64),
        delay=np.zeros(n_runs, dtype=np.int64), limits=np.full((n_runs, 4), np.inf), band=TIP_ANGLE)
    out = run_numpy(setup, plant, ConstantPolicy(np.column_stack((F, B))), record=record, compact=not record)
    raw, s = out["raw"], out["s_final"]
    tipped = raw[:, M.TIPPED] > 0
    tip_time = np.where(tipped, raw[:, M.TIP_TIME], np.nan)
    slip = out["monitor"].result(onset=True)
    zeros, nans = np.zeros(n_runs), np.full(n_runs, np.nan)
    res = OpenLoopBatch(
        tipped=tipped, tip_time=tip_time, distance=s[:, 0].copy(), direction=raw[:, M.TIP_DIR].astype(np.int64),
        t_stop=np.where(tipped, tip_time, K * h), max_slip_speed=slip.get("max_slip_speed", zeros),
        slip_time=slip.get("slip_time", zeros), slip_onset_time=slip.get("slip_onset_time", nans),
        slip_onset_theta=slip.get("slip_onset_theta", nans),
        slip_events=np.asarray(slip.get("slip_events", zeros), dtype=np.int64), final_state=s)
    extra: dict[str, NDArray[np.float64]] = {}
    if record:
        traj = out["plant_states"] if ns != 4 else out["states"]
        traj = np.concatenate((traj, np.full((n_runs, 1, ns), np.nan)), axis=1)
        last = np.sum(np.isfinite(traj[:, :, 0]), axis=1)  # samples kept before the tip (or K + 1)
        for i in np.flatnonzero(tipped):
            traj[i, last[i]] = s[i]  # the interpolated tip state, in the step of the tip
        width = int(np.max(last + tipped))
        traj = traj[:, :width]
        extra = {"t": np.arange(width) * h, "states": traj}
    return res, extra


def simulate_open_loop_plant(
    plant: Any,
    *,
    thrust: float,
    beta: float,
    theta0: float = 0.0,
    t_end: float = 30.0,
    step: float = 1e-3,
) -> tuple[OpenLoopResult, dict[str, Any]]:
    """One open-loop run on ``plant`` (fixed step), as an :class:`OpenLoopResult`.

    Returns
    -------
    OpenLoopResult
        States with the plant's own names (six for the slip plant); the last sample
        is the interpolated tip state.
    dict
        The run's summary (:meth:`OpenLoopBatch.row`), with slip metrics.
    """
    res, extra = open_loop_batch(plant, thrust, beta, theta0, t_end=t_end, step=step, record=True)
    t, states = extra["t"], extra["states"][0]
    keep = ~np.isnan(states[:, 0])
    t, states = t[keep], states[keep]
    if res.tipped[0]:
        t[-1] = res.tip_time[0]
    tip = None
    if res.tipped[0]:
        tip = TipEvent(float(res.tip_time[0]), float(states[-1, 0]), float(states[-1, 2]),
                       "forward" if res.direction[0] > 0 else "backward")
    inputs = np.tile([float(thrust), float(beta)], (len(t), 1))
    result = OpenLoopResult(t=t, states=states, inputs=inputs, tip=tip, model=str(plant.name),
                            state_names=tuple(plant.state_names))
    return result, res.row(0)
