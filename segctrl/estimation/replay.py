"""How well an estimator tracked the truth in a run: replayed from the recorded sensor vectors.

The engine records, at every controller sample, the sensor vector the controller saw and the
input the actuator applied; an estimator is deterministic given both, so running it again on
them gives exactly the estimates the loop used, beside the true states of the same samples.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["accelerometer_tilt", "error_metrics", "estimation_metrics", "replay_estimates", "sampled_estimates",
           "trajectory_metrics"]


def replay_estimates(estimator: Any, measurements: NDArray[np.float64], inputs: NDArray[np.float64]) -> NDArray[
        np.float64]:
    """Estimates (K, 4) of an estimator (a copy, reset) run on sensor vectors (K, 4) and applied inputs (K, 2)."""
    est = copy.deepcopy(estimator)
    est.reset()
    out = np.empty((measurements.shape[0], 4))
    for k in range(measurements.shape[0]):
        out[k] = est.estimate(measurements[k])
        est.advance(inputs[k])
    return out


def accelerometer_tilt(measurements: NDArray[np.float64]) -> NDArray[np.float64]:
    """The accelerometer-only tilt atan2(-accel_t, accel_n) (rad) of sensor vectors (K, 4)."""
    return np.arctan2(-measurements[:, 2], measurements[:, 3])


def _on_grid(result: Any) -> int:
    """Rows of a ClosedLoopResult at controller samples (a tipped run has one extra row at the tip)."""
    return len(result.t) - 1 if result.metrics.get("tipped") else len(result.t)


def estimation_metrics(result: Any, loop: Any) -> dict[str, Any]:
    """``estimator`` and the RMS and max |true - estimated| pitch (rad) and speed (m/s) of a run.

    Parameters
    ----------
    result : ClosedLoopResult
        A run of ``loop``.
    loop : Controller
        The loop that ran: an :class:`~segctrl.estimation.loop.OutputFeedback`, or a controller on
        the states (then ``estimator`` is "none" and the errors are the scenario's noise).
    """
    n = _on_grid(result)
    return trajectory_metrics(result.states[:n], result.measurements[:n], result.inputs[:n], loop)


def trajectory_metrics(states: NDArray[np.float64], measurements: NDArray[np.float64], inputs: NDArray[np.float64],
                       loop: Any) -> dict[str, Any]:
    """:func:`estimation_metrics` from sampled trajectories (K, 4), (K, 4), (K, 2); rows after a tip (NaN) dropped."""
    truth, est, name = sampled_estimates(states, measurements, inputs, loop)
    return error_metrics(truth, est, name)


def sampled_estimates(states: NDArray[np.float64], measurements: NDArray[np.float64], inputs: NDArray[np.float64],
                      loop: Any) -> tuple[NDArray[np.float64], NDArray[np.float64], str]:
    """(true states (K', 4), the estimates the loop used (K', 4), estimator name) of sampled trajectories.

    Rows after a tip (NaN) are dropped; for a controller on the states ("none") the estimate is
    what it measured (the states plus the scenario's noise).
    """
    keep = np.isfinite(states[:, 2])
    truth, meas, u = states[keep], measurements[keep], inputs[keep]
    estimator = None if loop is None else loop.estimator  # None: ``measurements`` are what it saw
    if estimator is None:
        return truth, meas, "none"
    return truth, replay_estimates(estimator, meas, u), estimator.name


def error_metrics(truth: NDArray[np.float64], est: NDArray[np.float64], name: str) -> dict[str, Any]:
    """``estimator`` and the RMS and max |true - estimated| pitch (rad) and speed (m/s) of (K, 4) arrays."""
    e_th = truth[:, 2] - est[:, 2]
    e_v = truth[:, 1] - est[:, 1]
    return {"estimator": name, "estimation_rms_theta": float(np.sqrt(np.mean(e_th ** 2))),
            "estimation_max_theta": float(np.max(np.abs(e_th))),
            "estimation_rms_speed": float(np.sqrt(np.mean(e_v ** 2))),
            "estimation_max_speed": float(np.max(np.abs(e_v)))}
