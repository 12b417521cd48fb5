"""A state-feedback batch policy fed by a linear estimator: n loops on sensors at once.

The engine batches a controller without a linear form through its ``batch_policy()`` (the
MPCs). :class:`EstimatedPolicy` puts a linear estimator (:class:`~segctrl.estimation.base.EstimatorForm`)
in front of such a policy: at each sample it estimates [x, x_dot, theta, theta_dot] of every run
from its sensor vector, hands the estimates (with the command) to the inner policy, and advances
the estimators with the input the actuators applied (the command as the engine's magnitude and
rate limits left it), as :class:`~segctrl.estimation.loop.OutputFeedback` does for one run stepped
and the joined linear form does in the kernels (its anti-windup term), so that a run decides the
same either way, also where a campaign's actuator is weaker than the controller's limit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.simulate.kernel import LinearPolicy, Policy

__all__ = ["EstimatedPolicy"]


class EstimatedPolicy(Policy):
    """The batch policy ``inner`` on the estimates of the linear estimator ``form`` (n runs).

    Parameters
    ----------
    inner : Policy
        The state-feedback controller's batch policy (e.g. the batched linear MPC's).
    form : EstimatorForm
        The estimator, on the sensor vector [encoder, gyro, accel_t, accel_n].
    """

    def __init__(self, inner: Any, form: Any) -> None:
        self.inner, self.form = inner, form
        self.compiled_interval = bool(inner.compiled_interval)
        self.measures_lean = bool(inner.measures_lean)
        self.z = np.tile(form.z0, (0, 1))
        self.w_hat: NDArray[np.float64] | None = None

    @classmethod
    def on_linear_form(cls, inner: Any, form: Any) -> EstimatedPolicy:
        """The linear state feedback ``inner`` (a :class:`~segctrl.controllers.base.DiscreteLinearForm`)
        on the estimates of ``form``: the two apart, where a law runs between them (a pushback)."""
        return cls(LinearPolicy(inner), form)

    def reset(self, n: int) -> None:
        self.inner.reset(n)
        self.z = np.tile(self.form.z0, (n, 1))
        self.w_hat = None

    def take(self, idx: NDArray[np.int64]) -> EstimatedPolicy:
        out = EstimatedPolicy(self.inner.take(idx), self.form)
        out.z = self.z[idx]
        return out

    def set_rider_lean(self, lean: float) -> None:
        self.inner.set_rider_lean(lean)

    def set_upright(self, alive: NDArray[np.bool_]) -> None:
        self.inner.set_upright(alive)

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        w_hat = np.array(w, dtype=float)
        w_hat[:, :4] = self.form.estimate(self.z, w[:, :4])
        self.w_hat = w_hat
        return np.asarray(self.inner.command(w_hat, t), dtype=float)

    def update(self, w: NDArray[np.float64], u: NDArray[np.float64], u_sat: NDArray[np.float64]) -> None:
        w_hat = self.w_hat if self.w_hat is not None else w
        self.inner.update(w_hat, u, u_sat)
        self.z = self.form.update(self.z, w[:, :4], u_sat)

    def set_rider_leans(self, lean: NDArray[np.float64]) -> None:
        self.inner.set_rider_leans(lean)

    def known_input(self, extra: NDArray[np.float64]) -> None:
        self.inner.known_input(extra)

    def tilt_back(self) -> NDArray[np.float64] | None:
        return self.inner.tilt_back()

    def on_states(self, wrap: Callable[[Policy], Policy]) -> EstimatedPolicy:
        """The same estimators feeding ``wrap(inner)``: a law on the states runs on the estimates."""
        out = EstimatedPolicy(wrap(self.inner), self.form)
        out.z, out.w_hat = self.z, self.w_hat
        return out
