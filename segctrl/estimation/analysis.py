r"""The output-feedback loop, analysed: closed-loop poles and margins at the plant input.

The sampled loop of the plant (ZOH at dt), its sensors linearized
(:meth:`~segctrl.sensors.SensorSet.linear_output`: :math:`y_k = C s_k + D u_{k-1}`, the
accelerometer feeling the input held over the previous interval) and the loop's
:class:`~segctrl.controllers.base.DiscreteLinearForm` on the sensor vector. Its state is
[s (4), u_{k-1} (2), z (nz)]. The margins break the loop at one plant input with the estimator's
own copy of the input left connected (the estimator inside the controller), the break point
at which LQR's guaranteed margins are lost to the estimator (Doyle 1978). A pure delay at the
plant input (``delay``, the design's analysed delay) is in the loop as on the states: the plant
is discretized exactly with it, its past inputs are states, and the accelerometer reads the
delayed input that acts on the plant.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis import loop_margins
from segctrl.analysis.loops import delayed_zoh
from segctrl.analysis.margins import check_delay
from segctrl.controllers.common import driven_inputs
from segctrl.errors import ParameterError
from segctrl.io import complex_list_json

__all__ = ["closed_loop_blocks", "output_feedback", "output_feedback_loop", "output_feedback_matrix"]


def _plant_with_delay(model: Any, dt: float, delay: float) -> tuple[NDArray[np.float64], NDArray[np.float64], int, int]:
    """The sampled plant with ``delay`` s at its input: ``(Phi_s, B_s, q, d)``.

    ``Phi_s`` (4, 4 + 2q) acts on [s, u_{k-1}, ..., u_{k-q}], ``B_s`` (4, 2) on u_k (the exact
    delayed ZOH, :func:`segctrl.analysis.loops.delayed_zoh`); the sensors' input term reads
    u_{k-1-d}, the input acting just before the sample, d = the whole samples of the delay.
    Without a delay: the model's ZOH (or the model itself when discrete), q = d = 0.
    """
    if not delay:
        disc = model if model.dt is not None else model.discretize(dt)
        return disc.A, disc.B, 0, 0
    if model.dt is not None:
        raise ParameterError("a delay at the plant input needs the continuous plant (it is discretized here "
                             "with the delay); got a discrete one")
    Ad, Bd = delayed_zoh(model.A, model.B, dt, delay)
    return Ad[:4], Bd[:4], (Ad.shape[0] - 4) // 2, math.floor(delay / dt + 1e-9)


def _blocks(model: Any, C: NDArray[np.float64], D: NDArray[np.float64], form: Any, P: NDArray[np.float64],
            delay: float = 0.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Closed-loop matrix with plant input P u (+ the broken channel) and the plant input matrix."""
    Phi, Bs, q, d = _plant_with_delay(model, form.dt, delay)
    A, Bin, _ = closed_loop_blocks(Phi, Bs, q, d, C, D, form, P)
    return A, Bin


def closed_loop_blocks(Phi: Any, Bs: Any, q: int, d: int, C: Any, D: Any, form: Any, P: NDArray[np.float64],
                       stack: Any = np) -> tuple[Any, Any, Any]:
    """The output-feedback loop assembled from the sampled plant and the linearized sensors.

    State [s (4), u_{k-1}, ..., u_{k-Q} (2 each, the plant's inputs, newest first; Q = max(q, d + 1)),
    z (nz)]. One implementation for every algebra the plant's matrices come in: numpy arrays, or
    the uncertain LFTs of :mod:`segctrl.robust` (``stack``: a namespace with ``hstack`` and
    ``vstack``, :mod:`segctrl.robust.uncertain` for those; numpy by default).

    Parameters
    ----------
    Phi : (4, 4 + 2q) matrix
        The sampled plant on [s, u_{k-1}, ..., u_{k-q}] (:func:`_plant_with_delay`).
    Bs : (4, 2) matrix
        The sampled plant's input matrix of u_k.
    q, d : int
        Stored inputs of the plant's delayed ZOH, and the delay's whole samples.
    C, D : (4, 4) and (4, 2) matrices
        The sensors, :math:`y_k = C s_k + D u_{k-1-d}` (the state itself: C = I, D = 0).
    form : DiscreteLinearForm
        The controller on [y; r].
    P : ndarray of shape (2, 2)
        Which plant inputs the controller drives (the identity; a zeroed channel is broken).

    Returns
    -------
    A : closed-loop state matrix; Bin : input matrix of the plant inputs; U : the controller's
    command as a row map of the loop state (u = U state).
    """
    Q = max(q, d + 1)
    nz = form.n_states
    n = 4 + 2 * Q + nz
    Dy, By = form.Dc[:, :4], form.Bc[:, :4]
    # the sensors read the input acting before the sample, u_{k-1-d}
    Dp = stack.hstack((np.zeros((4, 2 * d)), D, np.zeros((4, 2 * Q - 2 * d - 2))))
    # u = Cc z + Dy (C s + D u_{k-1-d})
    U = stack.hstack((Dy @ C, Dy @ Dp, form.Cc))
    Y = stack.hstack((C, Dp, np.zeros((4, nz))))
    rows_s = stack.hstack((Phi, np.zeros((4, 2 * Q - 2 * q)), np.zeros((4, nz)))) + Bs @ P @ U
    shift = np.zeros((2 * Q - 2, n))
    shift[:, 4:2 + 2 * Q] = np.eye(2 * Q - 2)
    rows_p = stack.vstack((P @ U, shift))
    rows_z = np.hstack((np.zeros((nz, 4 + 2 * Q)), form.Ac)) + By @ Y
    Bin = stack.vstack((Bs, np.eye(2), np.zeros((2 * Q - 2 + nz, 2))))
    return stack.vstack((rows_s, rows_p, rows_z)), Bin, U


def output_feedback_matrix(model: Any, C: NDArray[np.float64], D: NDArray[np.float64], form: Any,
                           delay: float = 0.0) -> NDArray[np.float64]:
    """State matrix of the closed output-feedback loop [s; u_{k-1}, ...; z] (no saturation, no command),
    with ``delay`` s at the plant input (both channels; the estimator keeps its own copy of the input)."""
    return _blocks(model, C, D, form, np.eye(2), check_delay(delay, None))[0]


def output_feedback_loop(model: Any, C: NDArray[np.float64], D: NDArray[np.float64], form: Any,
                         input_index: int = 0, delay: float = 0.0) -> Any:
    """The loop broken at plant input ``input_index`` (0: F_T, 1: beta): a SISO control.StateSpace L.

    ``delay`` (s): a pure delay at the plant input, in the loop's realization (pass it to
    :func:`~segctrl.analysis.margins.loop_margins` as ``delay_in_loop``).
    """
    import control

    if input_index not in (0, 1):
        raise ParameterError(f"input_index = {input_index!r}: 0 (F_T) or 1 (beta)")
    P = np.eye(2)
    P[input_index, input_index] = 0.0
    Phi, Bs, q, d = _plant_with_delay(model, form.dt, check_delay(delay, None))
    A, Bin, U = closed_loop_blocks(Phi, Bs, q, d, C, D, form, P)
    e = np.zeros((2, 1))
    e[input_index, 0] = 1.0
    return control.ss(A, Bin @ e, -(e.T @ U), [[0.0]], form.dt)


def output_feedback(loop: Any, model: Any, params: Any, delay: float = 0.0) -> dict[str, Any]:
    """The ``output_feedback`` entry of ``segctrl design --json`` for an estimator's loop.

    Parameters
    ----------
    loop : OutputFeedback
        With a linear local law (a linear controller, or an MPC near upright with its constraints
        inactive, :meth:`~segctrl.controllers.base.Controller.local_linear_form`, on a linear
        estimator).
    model : LinearModel
        The continuous plant the loop was designed for.
    params : TransporterParams
        Gravity for the sensor model.
    delay : float
        Pure delay (s) at the plant input in the analysed loop (the design's analysed delay).

    Returns
    -------
    dict
        ``closed_loop_poles`` (``{"re", "im"}`` objects, z), ``stable``, ``spectral_radius`` (max |z|),
        ``delay_s``, ``margins`` (per driven input, the
        :meth:`~segctrl.analysis.margins.MarginsResult.judged_dict`: none for an unstable loop),
        ``estimator``.
    """
    form = loop.local_linear_form()
    if form is None:
        raise ParameterError(f"{loop.name}: the loop on the sensors has no linear local law to analyse (an EKF)")
    beta = float(loop.estimator.beta)
    C, D, _ = loop.sensors().linear_output(model, params.gravity, theta_star=-beta)
    poles = np.linalg.eigvals(output_feedback_matrix(model, C, D, form, delay))
    names = driven_inputs(loop.controller.local_linear_form())
    margins = {name: loop_margins(output_feedback_loop(model, C, D, form, ("F_T", "beta").index(name), delay),
                                  discrete_dt=form.dt, delay_in_loop=delay).judged_dict() for name in names}
    radius = float(np.max(np.abs(poles)))
    return {"estimator": loop.estimator.name,
            "closed_loop_poles": complex_list_json(sorted(poles, key=lambda p: -abs(p))),
            "stable": bool(radius < 1.0), "spectral_radius": radius, "delay_s": float(delay), "margins": margins}
