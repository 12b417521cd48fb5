"""The engine's side of pushback: the law of :mod:`segctrl.controllers.pushback` around a policy.

A controller that carries pushback (:meth:`segctrl.controllers.base.Controller.pushback`) runs in
the kernel through its own policy (its linear form's, or its batched policy) wrapped in a
:class:`PushbackPolicy`: each sample the law reads the measured wheel speed and the thrust applied
at the last sample, and the inner policy sees the pitch offset by the tilt. A controller stepped
one run at a time applies the same law in its own :meth:`~segctrl.controllers.pushback.Pushback.step`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers.pushback import DutyMeter, PushbackLaw, PushbackSettings
from segctrl.simulate.kernel import Policy

__all__ = ["PushbackPolicy", "engine_form", "with_pushback"]


class PushbackPolicy(Policy):
    """``inner`` (a policy of n runs) with the pushback law of each run around it.

    Parameters
    ----------
    inner : Policy
    settings : PushbackSettings
    meter : DutyMeter
        Its no-load speed a scalar or one per run of the chunk.
    dt : float
        The controller's sample time (s).
    """

    def __init__(self, inner: Any, settings: PushbackSettings, meter: DutyMeter, dt: float) -> None:
        self.inner, self.settings, self.meter, self.dt = inner, settings, meter, float(dt)
        self.law = PushbackLaw(settings, meter, dt, 0 if np.ndim(meter.no_load_speed) == 0
                               else int(np.size(meter.no_load_speed)))
        self.w_seen: NDArray[np.float64] | None = None

    def reset(self, n: int) -> None:
        self.inner.reset(n)
        self.law = PushbackLaw(self.settings, self.meter, self.dt, n)

    def take(self, idx: NDArray[np.int64]) -> PushbackPolicy:
        out = PushbackPolicy(self.inner.take(idx), self.settings, self.meter.take(idx), self.dt)
        out.law = self.law.take(idx)
        return out

    def command(self, w: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        self.law.update(w[:, 1])
        self.w_seen = self.law.shifted(w)
        return np.asarray(self.inner.command(self.w_seen, t), dtype=float)

    def update(self, w: NDArray[np.float64], u: NDArray[np.float64], u_sat: NDArray[np.float64]) -> None:
        self.inner.update(w if self.w_seen is None else self.w_seen, u, u_sat)
        self.law.applied(u_sat[:, 0])

    def set_rider_lean(self, lean: float) -> None:
        self.inner.set_rider_lean(lean)

    def set_rider_leans(self, lean: NDArray[np.float64]) -> None:
        self.inner.set_rider_leans(lean)

    def set_upright(self, alive: NDArray[np.bool_]) -> None:
        self.inner.set_upright(alive)

    def known_input(self, extra: NDArray[np.float64]) -> None:
        self.inner.known_input(extra)

    def tilt_back(self) -> NDArray[np.float64] | None:
        return self.law.tilt


def with_pushback(policy: Any, controller: Any, runs: slice | None = None) -> Any:
    """``policy`` wrapped in the pushback of ``controller`` if it carries one, else ``policy`` itself.

    The law wraps the policy where it sees the states (:meth:`~segctrl.simulate.kernel.Policy.on_states`):
    the policy itself, or, for a loop on sensors, the state feedback its estimators feed (the duty
    measured from the estimated wheel speed, the pitch offset on the estimate). ``policy`` must be the
    controller's own: for a loop on sensors its batched policy, never the estimator joined into one
    linear form (:func:`engine_form`).

    ``runs``: the chunk's runs, for a duty meter with one no-load speed per run of the batch.
    """
    carried = controller.pushback()
    if carried is None:
        return policy
    settings, meter = carried
    if runs is not None and np.ndim(meter.no_load_speed):
        meter = meter.take(runs)
    dt = float(controller.dt)
    return policy.on_states(lambda inner: PushbackPolicy(inner, settings, meter, dt))


def engine_form(controller: Any) -> Any:
    """The linear form the engine runs ``controller`` on, or None (its batched policy, or stepped).

    The controller's :meth:`~segctrl.controllers.base.Controller.linear_form`, except for a loop on
    sensors that carries a pushback: its form joins the estimator and the state feedback into one,
    while the pushback runs between the two (on the estimates), so the engine runs it on its batched
    policy (:meth:`segctrl.estimation.loop.OutputFeedback.batch_policy`) or steps it. The form still
    is the loop's law while the tilt is 0, for the analyses (poles, margins).
    """
    form = controller.linear_form()
    if form is not None and controller.pushback() is not None and controller.sensors() is not None:
        return None
    return form
