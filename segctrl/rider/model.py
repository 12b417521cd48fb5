r"""The rider's dynamics: the one realization of the human-operator model of :mod:`segctrl.rider.settings`.

The rider perceives the speed error e = v_wish - v (m/s) and its rate e' (m/s^2: the rate of
the wish, known to the rider, minus the acceleration he feels) and, a delay tau later, leans

.. math:: \beta_r(s) = e^{-\tau s}\, \frac{K_p\,(e(s) + T_L\, e'(s))}{(T_I s + 1)(T_N s + 1)}
          = e^{-\tau s}\, Y_p(s)\, e(s),

then limited to ``lean_max`` and ``lean_rate_max`` (the body's limits act after the delay, on
the lean itself). Taking the acceleration as a perceived signal keeps the realization proper
when both lags are zero (a pure lead), and is what a rider does: he feels the push of the
platform on his feet before he sees the speed change.

:func:`rider_dynamics` gives the rational part as a state-space model (continuous time, inputs
[e, e'], output the undelayed lean command); :func:`rider_response` its frequency response on
e alone, delay included. Simulation and analysis both start here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.rider.settings import RiderSettings

__all__ = ["RiderDynamics", "rider_dynamics", "rider_response"]


@dataclass(frozen=True)
class RiderDynamics:
    """The rational part of the rider model: x' = A x + B [e, e'], lean_cmd = C x + D [e, e'].

    Attributes
    ----------
    A : ndarray of shape (n, n)
        n = number of nonzero lags (0, 1 or 2), units 1/s.
    B : ndarray of shape (n, 2)
    C : ndarray of shape (1, n)
    D : ndarray of shape (1, 2)
        Inputs: speed error (m/s) and its rate (m/s^2); output: lean (rad) before the delay.
    delay : float
        The perception-to-action delay tau (s), applied to the output.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]
    delay: float

    @property
    def order(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])


def rider_dynamics(rider: RiderSettings) -> RiderDynamics:
    """The state-space realization of the rider's lags (a chain of first-order lags on K_p (e + T_L e')).

    Parameters
    ----------
    rider : RiderSettings

    Returns
    -------
    RiderDynamics
    """
    m = rider.gain * np.array([[1.0, rider.lead]])  # the lag chain's input: K_p (e + T_L e')
    lags = [t for t in (rider.lag, rider.neuromuscular) if t > 0.0]
    n = len(lags)
    if n == 0:
        return RiderDynamics(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), m, rider.delay)
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    for i, t in enumerate(lags):  # x_i' = (in_i - x_i) / t, in_0 = m, in_i = x_{i-1}
        A[i, i] = -1.0 / t
        if i == 0:
            B[0] = m[0] / t
        else:
            A[i, i - 1] = 1.0 / t
    C = np.zeros((1, n))
    C[0, -1] = 1.0
    return RiderDynamics(A, B, C, np.zeros((1, 2)), rider.delay)


def rider_response(rider: RiderSettings, omega: ArrayLike, *, delay: bool = True) -> NDArray[np.complex128]:
    """Y_p(j omega): the lean (rad) per speed error (m/s) at each frequency, the delay included.

    Parameters
    ----------
    rider : RiderSettings
    omega : array_like
        Frequencies (rad/s).
    delay : bool
        Include the factor e^{-j omega tau}.

    Returns
    -------
    ndarray of complex
    """
    s = 1j * np.asarray(omega, dtype=float)
    y = rider.gain * (rider.lead * s + 1.0) / ((rider.lag * s + 1.0) * (rider.neuromuscular * s + 1.0))
    return np.asarray(y * np.exp(-s * rider.delay) if delay else y, dtype=complex)
