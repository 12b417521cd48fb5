r"""The output-feedback loop, analysed: closed-loop poles and margins at the plant input.

The sampled loop of the plant (ZOH at dt), its sensors linearized
(:meth:`~segctrl.sensors.SensorSet.linear_output`: :math:`y_k = C s_k + D u_{k-1}`, the
accelerometer feeling the input held over the previous interval) and the loop's
:class:`~segctrl.controllers.base.DiscreteLinearForm` on the sensor vector. Its state is
[s (4), u_{k-1} (2), z (nz)]. The margins break the loop at one plant input with the estimator's
own copy of the input left connected (the estimator inside the controller), the break point
at which LQR's guaranteed margins are lost to the estimator (Doyle 1978).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis import loop_margins
from segctrl.controllers.common import driven_inputs
from segctrl.errors import ParameterError
from segctrl.io import complex_list_json

__all__ = ["output_feedback", "output_feedback_loop", "output_feedback_matrix"]


def _blocks(model: Any, C: NDArray[np.float64], D: NDArray[np.float64], form: Any, P: NDArray[np.float64]) -> tuple[
        NDArray[np.float64], NDArray[np.float64]]:
    """Closed-loop matrix with plant input P u (+ the broken channel) and the plant input matrix."""
    d = model if model.dt is not None else model.discretize(form.dt)
    Ad, Bd = d.A, d.B
    nz = form.n_states
    Dy, By = form.Dc[:, :4], form.Bc[:, :4]
    # u = Cc z + Dy (C s + D p)
    U = np.hstack((Dy @ C, Dy @ D, form.Cc))
    Y = np.hstack((C, D, np.zeros((4, nz))))
    rows_s = np.hstack((Ad, np.zeros((4, 2)), np.zeros((4, nz)))) + Bd @ P @ U
    rows_p = P @ U
    rows_z = np.hstack((np.zeros((nz, 6)), form.Ac)) + By @ Y
    Bin = np.vstack((Bd, np.eye(2), np.zeros((nz, 2))))
    return np.vstack((rows_s, rows_p, rows_z)), Bin


def output_feedback_matrix(model: Any, C: NDArray[np.float64], D: NDArray[np.float64], form: Any) -> NDArray[
        np.float64]:
    """State matrix of the closed output-feedback loop [s; u_{k-1}; z] (no saturation, no command)."""
    return _blocks(model, C, D, form, np.eye(2))[0]


def output_feedback_loop(model: Any, C: NDArray[np.float64], D: NDArray[np.float64], form: Any,
                         input_index: int = 0) -> Any:
    """The loop broken at plant input ``input_index`` (0: F_T, 1: beta): a SISO control.StateSpace L."""
    import control

    if input_index not in (0, 1):
        raise ParameterError(f"input_index = {input_index!r}: 0 (F_T) or 1 (beta)")
    P = np.eye(2)
    P[input_index, input_index] = 0.0
    A, Bin = _blocks(model, C, D, form, P)
    e = np.zeros((2, 1))
    e[input_index, 0] = 1.0
    Dy = form.Dc[:, :4]
    Cl = -(e.T @ np.hstack((Dy @ C, Dy @ D, form.Cc)))
    return control.ss(A, Bin @ e, Cl, [[0.0]], form.dt)


def output_feedback(loop: Any, model: Any, params: Any) -> dict[str, Any]:
    """The ``output_feedback`` entry of ``segctrl design --json`` for an estimator's loop.

    Parameters
    ----------
    loop : OutputFeedback
        With a linear form (a linear controller on a linear estimator).
    model : LinearModel
        The continuous plant the loop was designed for.
    params : TransporterParams
        Gravity for the sensor model.

    Returns
    -------
    dict
        ``closed_loop_poles`` (``{"re", "im"}`` objects, z), ``stable``, ``margins`` (per driven input, the
        :class:`~segctrl.analysis.margins.MarginsResult` dict), ``estimator``.
    """
    form = loop.linear_form()
    beta = float(loop.estimator.beta)
    C, D, _ = loop.sensors().linear_output(model, params.gravity, theta_star=-beta)
    poles = np.linalg.eigvals(output_feedback_matrix(model, C, D, form))
    names = driven_inputs(loop.controller.linear_form())
    margins = {name: loop_margins(output_feedback_loop(model, C, D, form, ("F_T", "beta").index(name)),
                                  discrete_dt=form.dt).to_dict() for name in names}
    return {"estimator": loop.estimator.name,
            "closed_loop_poles": complex_list_json(sorted(poles, key=lambda p: -abs(p))),
            "stable": bool(np.max(np.abs(poles)) < 1.0), "margins": margins}
