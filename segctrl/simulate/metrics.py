r"""Per-run closed-loop metrics, accumulated while the run goes (no trajectory needed).

Every engine path (numpy, numba, solve_ivp, per-run controller) fills the same raw
accumulator array of shape (n, :data:`N_RAW`), and :func:`finalize` turns it into the
metrics below. Controller samples are :math:`t_k = k\,dt`, :math:`k = 0..K`,
:math:`K\,dt = t_{end}`; "applied" samples are those with k < K whose input was applied
while the rider was upright.

=============================  =======  ==========================================================
metric                         unit     definition
=============================  =======  ==========================================================
``tipped``                     bool     |theta| reached pi/2 (checked every RK4 substep)
``time_upright``               s        tip time (interpolated inside the substep), else t_end
``tip_direction``              --       +1 forward (theta -> +pi/2), -1 backward, 0 not tipped
``max_abs_theta``              rad      max |theta| over all substeps while upright
``settling_time``              s        earliest sample time after which |theta| stays within
                                        ``settle_band`` (default 0.01 rad, about 0.57 deg) at every
                                        later sample through t_end: :math:`t_{k^*+1}` with
                                        :math:`k^*` the last sample outside the band; 0 if never
                                        outside; inf if tipped or still outside at t_end
``peak_thrust``                N        max |F_T| applied (after limits)
``peak_beta``                  rad      max |beta| applied by the actuator (rider lean excluded)
``time_saturated``             --       fraction of applied samples at which a magnitude or rate
                                        limit changed the command
``speed_error``                m/s      RMS of x_dot - r over applied samples (true speed)
``control_energy``             N^2 s    :math:`\sum_k F_{T,k}^2\,dt`, the integral of F_T^2 under ZOH
``final_x``                    m        base position at the end (or at the tip)
``final_speed``                m/s      x_dot at the end (or at the tip)
``max_speed``                  m/s      max |x_dot| at the samples while upright and at the end
``speed_tracking_rms``         m/s      RMS of x_dot - r over the applied samples from the run's
                                        tracking start (the last change of the speed command plus
                                        the scenario's ``tracking_settle_time``) on; NaN when no
                                        sample counts (no command, or the run too short)
``settle_theta_amplitude``     rad      half the peak-to-peak of theta over the applied samples from
                                        the run's settling deadline (its last disturbance plus the
                                        scenario's ``settle_time``) on; NaN when no sample counts
``settle_thrust_amplitude``    N        the same for the applied F_T: how far the thrust swings
                                        about the steady thrust that holds the run's steady state
``settle_window``              s        the time those amplitudes cover (applied samples x dt)
``speed_growth``               m/s^2    growth of |x_dot| over the last ``runaway_hold`` s of the
                                        run (from the sample ``runaway_hold`` before the end to the
                                        end), divided by that time; NaN if the run tipped before
=============================  =======  ==========================================================

``loop_spectral_radius`` (the largest |z| of the linearized closed loop, with the run's
delay; for a loop on sensors, through its sensors) is added beside these by the engine for a
controller with a linear form on the ideal plant (:func:`segctrl.simulate.loop.loop_spectral_radius`),
NaN otherwise.

The verdict built on these (upright, overspeed, runaway, speed tracking, settling, loop
stability) is
:mod:`segctrl.simulate.verdict`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["METRIC_NAMES", "N_RAW", "accumulate_late", "finalize", "new_raw"]

#: Raw accumulator columns.
TIPPED, TIP_TIME, TIP_DIR, MAX_THETA, LAST_OUT, PEAK_F, PEAK_B, N_SAT, N_APPLIED, SPEED_SQ, ENERGY, \
    FINAL_X, FINAL_V, MAX_SPEED, TRACK_SQ, TRACK_N, SET_TH_MIN, SET_TH_MAX, SET_F_MIN, SET_F_MAX, SET_N, \
    HOLD_V, HOLD_T = range(23)
N_RAW = 23

METRIC_NAMES: tuple[str, ...] = (
    "tipped", "time_upright", "tip_direction", "max_abs_theta", "settling_time", "peak_thrust",
    "peak_beta", "time_saturated", "speed_error", "control_energy", "final_x", "final_speed",
    "max_speed", "speed_tracking_rms", "settle_theta_amplitude", "settle_thrust_amplitude", "settle_window",
    "speed_growth",
)


def new_raw(n: int) -> NDArray[np.float64]:
    """A fresh accumulator array of shape (n, N_RAW)."""
    raw = np.zeros((n, N_RAW))
    raw[:, TIP_TIME] = np.inf
    raw[:, LAST_OUT] = -1.0
    raw[:, SET_TH_MIN] = raw[:, SET_F_MIN] = np.inf
    raw[:, SET_TH_MAX] = raw[:, SET_F_MAX] = -np.inf
    raw[:, HOLD_T] = np.nan
    return raw


def accumulate_late(raw: NDArray[np.float64], alive: NDArray[np.bool_], k: int, dt: float,
                    settle_start: NDArray[np.int64], hold_start: int, theta: NDArray[np.float64],
                    thrust: NDArray[np.float64], speed: NDArray[np.float64]) -> None:
    """Add applied sample k of the runs to the settling and hold accumulators (in place).

    Parameters
    ----------
    raw : ndarray of shape (n, N_RAW)
    alive : ndarray of bool of shape (n,)
        The runs still upright.
    k : int
        Sample index; ``dt`` (s) its spacing.
    settle_start : ndarray of int of shape (n,)
        Each run's first sample of the settling window (its settling deadline).
    hold_start : int
        The sample ``runaway_hold`` before the end, where |x_dot| is held for ``speed_growth``.
    theta, thrust, speed : ndarray of shape (n,)
        True pitch (rad), applied F_T (N) and true x_dot (m/s) at sample k.
    """
    late = alive & (settle_start <= k)
    if late.any():
        raw[late, SET_TH_MIN] = np.minimum(raw[late, SET_TH_MIN], theta[late])
        raw[late, SET_TH_MAX] = np.maximum(raw[late, SET_TH_MAX], theta[late])
        raw[late, SET_F_MIN] = np.minimum(raw[late, SET_F_MIN], thrust[late])
        raw[late, SET_F_MAX] = np.maximum(raw[late, SET_F_MAX], thrust[late])
        raw[late, SET_N] += 1.0
    if k == hold_start:
        raw[alive, HOLD_V] = np.abs(speed[alive])
        raw[alive, HOLD_T] = k * dt


def finalize(raw: NDArray[np.float64], dt: float, t_end: float, n_steps: int) -> dict[str, NDArray]:
    """Metrics (dict of arrays of shape (n,)) from the raw accumulators.

    Parameters
    ----------
    raw : ndarray of shape (n, N_RAW)
    dt : float
        Controller sample time (s).
    t_end : float
        Run duration (s), ``n_steps * dt``.
    n_steps : int
        Number of controller intervals K.
    """
    tipped = raw[:, TIPPED] > 0.5
    applied = np.maximum(raw[:, N_APPLIED], 1.0)
    last_out = raw[:, LAST_OUT]
    settling = np.where(last_out < 0, 0.0, (last_out + 1.0) * dt)
    settling = np.where(tipped | (last_out >= n_steps), np.inf, settling)
    counted = raw[:, SET_N] > 0
    with np.errstate(invalid="ignore"):
        hold_len = t_end - raw[:, HOLD_T]
    return {
        "tipped": tipped,
        "time_upright": np.where(tipped, raw[:, TIP_TIME], t_end),
        "tip_direction": raw[:, TIP_DIR].astype(np.int64),
        "max_abs_theta": raw[:, MAX_THETA].copy(),
        "settling_time": settling,
        "peak_thrust": raw[:, PEAK_F].copy(),
        "peak_beta": raw[:, PEAK_B].copy(),
        "time_saturated": raw[:, N_SAT] / applied,
        "speed_error": np.sqrt(raw[:, SPEED_SQ] / applied),
        "control_energy": raw[:, ENERGY].copy(),
        "final_x": raw[:, FINAL_X].copy(),
        "final_speed": raw[:, FINAL_V].copy(),
        "max_speed": np.maximum(raw[:, MAX_SPEED], np.abs(raw[:, FINAL_V])),
        "speed_tracking_rms": np.where(raw[:, TRACK_N] > 0, np.sqrt(raw[:, TRACK_SQ] / np.maximum(
            raw[:, TRACK_N], 1.0)), np.nan),
        "settle_theta_amplitude": np.where(counted, 0.5 * (raw[:, SET_TH_MAX] - raw[:, SET_TH_MIN]), np.nan),
        "settle_thrust_amplitude": np.where(counted, 0.5 * (raw[:, SET_F_MAX] - raw[:, SET_F_MIN]), np.nan),
        "settle_window": raw[:, SET_N] * dt,
        "speed_growth": np.where(tipped | ~(hold_len > 0), np.nan,
                                 (np.abs(raw[:, FINAL_V]) - raw[:, HOLD_V]) / np.where(hold_len > 0, hold_len, 1.0)),
    }
