r"""The stability of the loop a run closes: the verdict's ``unstable_loop`` criterion.

For a controller with a linear local law (:meth:`segctrl.controllers.base.Controller.local_linear_form`)
on the ideal plant, the run's loop linearized at the upright point is the sampled-data loop of
:func:`segctrl.analysis.loops.form_blocks` (the plant's closed form, eqs. 3-4, held over the
form's dt) with the run's measurement delay of ``delay_steps`` samples. A delay of d whole
samples on every measurement and one on the plant input close the same loop (the delay is a
scalar ``z^-d`` in the one loop, commuting with the controller), so the delayed ZOH of
:func:`~segctrl.analysis.loops.delayed_zoh` at ``d * dt`` gives its poles. The largest |z| is the
metric ``loop_spectral_radius``; above 1 the run fails ``unstable_loop``
(:mod:`segctrl.simulate.verdict`).

A loop on sensors (an estimator's form reads the sensor vector, not the states) is the
output-feedback loop of :func:`segctrl.estimation.analysis.output_feedback_matrix`: the run's
plant, its sensors linearized (:meth:`segctrl.sensors.SensorSet.linear_output`, about the pitch
the form records as ``meta["sensor_theta_star"]``) and the form, with the measurement delay in
the loop. There too a delay of d samples on the measurements closes the same loop as one at the
plant input: the estimator's own copy of the input is inside the controller, undelayed in both,
and the scalar ``z^-d`` commutes with the rest (the accelerometer then reads the input acting d
samples before the one it reads without the delay, as the delayed loop's matrix has it). The
form the engine hands in is the controller's local law
(:meth:`~segctrl.controllers.base.Controller.local_linear_form`: a linear controller's own form;
an MPC's fallback dLQR, its first move near upright with the constraints inactive). A controller
without a local linear law (on the EKF) and a plant other than the ideal one are not evaluated
(NaN).

A batch's radii (:func:`loop_spectral_radii`, one small matrix exponential and eigenproblem per
distinct transporter and delay) run with the BLAS libraries on one thread where ``threadpoolctl``
is installed: a multithreaded BLAS wakes its workers for 6 x 6 products and, on a loaded machine,
a matrix exponential then takes milliseconds instead of a fraction of one (the reason of
:mod:`segctrl.studio.blas`). Results do not depend on it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis.loops import form_blocks
from segctrl.estimation.analysis import output_feedback_matrix
from segctrl.linearization import upright_closed_form
from segctrl.params import PARAMETER_DOCS, BatchParams, TransporterParams
from segctrl.sensors.model import SensorSet

__all__ = ["loop_spectral_radii", "loop_spectral_radius"]


def _evaluable(form: Any, sensors: Any) -> bool:
    return form is not None and (form.meta.get("measurement") != "sensors" or sensors is not None)


def loop_spectral_radius(form: Any, params: TransporterParams, delay_steps: int = 0,
                         sensors: SensorSet | None = None) -> float:
    """The largest |z| of the linearized closed loop of ``form`` on the ideal plant at ``params``.

    Parameters
    ----------
    form : DiscreteLinearForm or None
        The controller's linear form (its ``dt`` is the sample time).
    params : TransporterParams
        The simulated transporter.
    delay_steps : int
        Measurement delay (samples).
    sensors : SensorSet, optional
        The sensors a form on the sensor vector reads (the controller's
        :meth:`~segctrl.controllers.base.Controller.sensors`).

    Returns
    -------
    float
        Spectral radius (-) of the closed loop; NaN for a form that is None, or reads sensors
        and no ``sensors`` are given.
    """
    if not _evaluable(form, sensors):
        return math.nan
    plant = upright_closed_form(params)
    delay = int(delay_steps) * float(form.dt)
    if form.meta.get("measurement") == "sensors":
        theta_star = float(form.meta.get("sensor_theta_star", 0.0))
        C, D, _ = sensors.linear_output(plant, params.gravity, theta_star=theta_star)  # type: ignore[union-attr]
        return float(np.max(np.abs(np.linalg.eigvals(output_feedback_matrix(plant, C, D, form, delay)))))
    Ad, Bd, W = form_blocks(plant, form, delay=delay)
    nz = form.n_states
    top = np.hstack((Ad + Bd @ form.Dc @ W, Bd @ form.Cc))
    A = np.vstack((top, np.hstack((form.Bc @ W, form.Ac)))) if nz else top
    return float(np.max(np.abs(np.linalg.eigvals(A))))


_blas: dict[str, Any] = {}


@contextmanager
def _one_blas_thread() -> Iterator[None]:
    """BLAS on one thread within the block where threadpoolctl is installed; else nothing."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        yield
        return
    if "controller" not in _blas:
        _blas["controller"] = ThreadpoolController()
    with _blas["controller"].limit(limits=1, user_api="blas"):
        yield


def loop_spectral_radii(form: Any, params: TransporterParams | BatchParams, delay_steps: Any,
                        n: int, sensors: SensorSet | None = None) -> NDArray[np.float64]:
    """:func:`loop_spectral_radius` of each of n runs (per-run transporters and delays; each distinct
    pair computed once). NaN for every run when the form is None, or reads sensors and no
    ``sensors`` are given."""
    out = np.full(n, np.nan)
    if not _evaluable(form, sensors):
        return out
    delays = np.broadcast_to(np.asarray(delay_steps, dtype=np.int64), (n,))
    batch = isinstance(params, BatchParams) and len(params) > 1
    cache: dict[tuple[Any, ...], float] = {}
    one = None if batch else (params[0] if isinstance(params, BatchParams) else params)
    with _one_blas_thread():
        for i in range(n):
            p: Any = params[i] if batch else one  # type: ignore[index]
            key = (*(float(getattr(p, f)) for f in PARAMETER_DOCS), int(delays[i]))
            if key not in cache:
                cache[key] = loop_spectral_radius(form, p, int(delays[i]), sensors)
            out[i] = cache[key]
    return out
