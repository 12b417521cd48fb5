r"""Helpers shared by the controllers: the plant a design starts from, checked settings.

Every transporter controller is designed from a *plant*: a :class:`~segctrl.params.TransporterParams`
(linearized here in closed form at the upright point), or a continuous-time
:class:`~segctrl.linearization.LinearModel` with the four states ``x, x_dot, theta, theta_dot``
and the two inputs ``F_T, beta`` (e.g. from :func:`segctrl.linearization` at another operating
point). Settings are validated here in one place and every failure is a
:class:`~segctrl.errors.ControllerError` naming the field, the value and what is allowed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.analysis.ctrb_obsv import uncontrollable_modes as modes
from segctrl.controllers.input_limits import as_limits
from segctrl.errors import ControllerError
from segctrl.linearization import LinearModel, linearize, upright_closed_form
from segctrl.params import TransporterParams
from segctrl.plant.protocol import Plant
from segctrl.validation import Choice, Interval, SettingError, check_setting

__all__ = [
    "COMMON_CONSTRAINTS",
    "DT_CONSTRAINT",
    "INPUT_SETS",
    "as_limits",
    "as_matrix",
    "check_declared",
    "check_dt",
    "check_pd",
    "check_psd",
    "describe_mode",
    "driven_inputs",
    "loop_poles",
    "plant_model",
    "regulated_loop",
    "sampled_closed_loop_matrix",
    "uncontrollable_modes",
    "unread_states",
]

#: The input sets a transporter controller may drive.
INPUT_SETS: tuple[str, ...] = ("F_T", "beta", "F_T+beta")
STATE_NAMES: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot")
INPUT_NAMES: tuple[str, ...] = ("F_T", "beta")


def plant_model(plant: Any = None) -> tuple[Any, TransporterParams | None]:
    """The continuous linear model (4 states, inputs F_T and beta) a design starts from.

    Parameters
    ----------
    plant : TransporterParams, LinearModel, Plant or None
        Parameters (linearized at the upright point by the closed form of eqs. (3)-(4)),
        a continuous-time LinearModel of the transporter, a plant object (its design model:
        the closed form of its ``design_params()``, else its own equations linearized at the
        upright rest state), or None for the report's defaults.

    Returns
    -------
    model : LinearModel
        Continuous time, all four states measured.
    params : TransporterParams or None
        The parameters, when known.
    """
    if isinstance(plant, Plant):  # a plant object: its design model
        nominal = plant.design_params()
        if nominal is not None:
            return plant_model(nominal)
        model, _ = plant_model(linearize(plant=plant))
        return model, plant.params if isinstance(plant.params, TransporterParams) else None
    if plant is None or isinstance(plant, TransporterParams):
        return upright_closed_form(plant), plant if plant is not None else TransporterParams()
    if isinstance(plant, LinearModel):
        if plant.is_discrete:
            raise ControllerError(f"plant: a continuous-time LinearModel is needed (got dt = {plant.dt}); "
                                  "the controller discretizes it itself at its dt")
        if plant.n_states != 4 or tuple(plant.input_names) != INPUT_NAMES:
            raise ControllerError(f"plant: expected the transporter's model with states {STATE_NAMES} and inputs "
                                  f"{INPUT_NAMES}; got states {plant.state_names}, inputs {plant.input_names}")
        return LinearModel(plant.A, plant.B, state_names=plant.state_names, input_names=plant.input_names,
                           state_units=plant.state_units, input_units=plant.input_units,
                           operating_point=plant.operating_point), None
    raise ControllerError(f"plant: expected TransporterParams, a LinearModel, a Plant or None, got "
                          f"{type(plant).__name__}")


#: The sample time's range (s), every controller type's ``dt``.
DT_CONSTRAINT: Interval = Interval(0.0, 1.0, closed="right", unit="s")


def check_dt(dt: Any) -> float:
    """A sample time (s): finite and in (0, 1] (:data:`DT_CONSTRAINT`)."""
    return DT_CONSTRAINT.check("dt", dt, error=SettingError)


def check_choice(field: str, value: Any, valid: tuple[str, ...]) -> str:
    """A string setting that must be one of ``valid``."""
    return Choice(tuple(valid)).check(field, value, error=SettingError)


def check_number(field: str, value: Any, *, minimum: float | None = None, strict: bool = False,
                 maximum: float | None = None, allow_inf: bool = False) -> float:
    """A real number setting, optionally bounded (``strict``: the minimum itself is excluded)."""
    low = -float("inf") if minimum is None else minimum
    high = float("inf") if maximum is None else maximum
    return Interval(low, high, closed="right" if strict else "both", finite=not allow_inf).check(
        field, value, error=SettingError)


def check_declared(cls: Any, name: str, value: Any) -> Any:
    """``value`` of the setting ``name`` checked against its declaration in ``cls.CONSTRAINTS``.

    The one Python check of a declared setting: the same :class:`~segctrl.validation.Interval`,
    :class:`~segctrl.validation.Choice` or :class:`~segctrl.validation.Flag` checks the design
    file's value and drives the studio's form. ``None`` (not given) passes.

    Raises
    ------
    SettingError
        Naming the setting, its value and what is allowed.
    """
    return check_setting({**COMMON_CONSTRAINTS, **cls.CONSTRAINTS}, name, value)


#: Constraints of the settings every controller type has (``limits``: :data:`LIMIT_CONSTRAINTS`).
COMMON_CONSTRAINTS: dict[str, Any] = {"dt": DT_CONSTRAINT}


#: Largest magnitude of a weight entry (Q, R, N of the LQ designs): a weight means its ratio to
#: the others, and a ratio of 1e100 is far beyond double precision's 16 digits (the Riccati
#: solution no longer sees the smaller weights); it keeps the weights' sums and products (squares
#: up to 1e200) from overflow (``Q = 1e308`` overflowed with numpy's RuntimeWarning).
WEIGHT_BOUND: float = 1e100


def as_matrix(field: str, value: ArrayLike, shape: tuple[int, int], *, diag_ok: bool = True) -> NDArray[np.float64]:
    """A finite matrix of the given shape; a vector of the diagonal is accepted if ``diag_ok``."""
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(f"{field}: expected a numeric matrix of shape {shape}, got {value!r}") from None
    if diag_ok and shape[0] == shape[1] and M.ndim <= 1 and M.size == shape[0]:
        M = np.diag(M.reshape(-1))
    if M.shape != shape:
        raise ControllerError(f"{field} has shape {M.shape}: expected {shape}"
                              + (f" (or its diagonal, {shape[0]} numbers)" if diag_ok and shape[0] == shape[1] else ""))
    bad = np.argwhere(~np.isfinite(M))
    if bad.size:
        i, j = (int(k) for k in bad[0])
        raise SettingError(f"{field}[{i}, {j}] = {float(M[i, j])!r}: must be finite ({len(bad)} non-finite entries)")
    big = np.argwhere(np.abs(M) > WEIGHT_BOUND)
    if big.size:
        i, j = (int(k) for k in big[0])
        raise SettingError(f"{field}[{i}, {j}] = {float(M[i, j])!r}: must be in [-{WEIGHT_BOUND:g}, {WEIGHT_BOUND:g}] "
                           "(a weight's meaning is its ratio to the others)")
    return M


def _check_symmetric(field: str, M: NDArray[np.float64]) -> None:
    scale = max(1.0, float(np.max(np.abs(M))))
    if not np.allclose(M, M.T, rtol=0, atol=1e-10 * scale):
        i, j = np.unravel_index(np.argmax(np.abs(M - M.T)), M.shape)
        raise ControllerError(f"{field} is not symmetric: {field}[{i},{j}] = {M[i, j]:g} but "
                              f"{field}[{j},{i}] = {M[j, i]:g}")


def check_psd(field: str, M: NDArray[np.float64]) -> NDArray[np.float64]:
    """Symmetric positive semidefinite (eigenvalues >= -1e-12 * scale)."""
    _check_symmetric(field, M)
    ev = np.linalg.eigvalsh(0.5 * (M + M.T))
    if ev.min() < -1e-12 * max(1.0, float(np.abs(ev).max())):
        raise ControllerError(f"{field} is not positive semidefinite: smallest eigenvalue {ev.min():.6g} < 0")
    return 0.5 * (M + M.T)


def check_pd(field: str, M: NDArray[np.float64]) -> NDArray[np.float64]:
    """Symmetric positive definite."""
    _check_symmetric(field, M)
    ev = np.linalg.eigvalsh(0.5 * (M + M.T))
    if ev.min() <= 1e-14 * max(1.0, float(np.abs(ev).max())):
        raise ControllerError(f"{field} is not positive definite: smallest eigenvalue {ev.min():.6g} <= 0")
    return 0.5 * (M + M.T)


def uncontrollable_modes(A: NDArray[np.float64], B: NDArray[np.float64], *, discrete: bool = False,
                         tol: float | None = None) -> list[dict[str, Any]]:
    """Eigenvalues of (A, B) the input cannot move: :func:`segctrl.analysis.ctrb_obsv.uncontrollable_modes`.

    The one routine (and tolerance) of the analysis layer, so the controllers refuse
    exactly the modes ``segctrl analyze`` reports.

    Returns
    -------
    list of dict
        ``{"eigenvalue": complex, "multiplicity": int, "stable": bool, "kind": str,
        "direction": ndarray (n,)}``.
    """
    return modes(A, B, discrete=discrete, tol=tol)


def describe_mode(mode: dict[str, Any], names: tuple[str, ...] = STATE_NAMES) -> str:
    """One line naming a mode: eigenvalue, multiplicity and its direction in state names."""
    lam = mode["eigenvalue"]
    re = 0.0 if abs(lam.real) < 1e-6 else lam.real
    val = f"{re:.4g}" if abs(lam.imag) < 1e-6 else f"{re:.4g}{lam.imag:+.4g}j"
    mult = f" (multiplicity {mode['multiplicity']})" if mode["multiplicity"] > 1 else ""
    terms = [f"{float(np.real(c)):+.3g} {nm}" for c, nm in zip(mode["direction"], names, strict=False)
             if abs(c) > 1e-6]
    return f"eigenvalue {val}{mult}, direction {' '.join(terms) or '0'}"


def sampled_closed_loop_matrix(plant_d: Any, form: Any) -> NDArray[np.float64]:
    """State matrix of plant (ZOH-discrete, 4 states, inputs [F_T, beta]) + controller form.

    The closed-loop state is [x, x_dot, theta, theta_dot, z]; speed command zero, no
    saturation, no delay.
    """
    Ad, Bd = plant_d.A, plant_d.B
    D4, B4 = form.Dc[:, :4], form.Bc[:, :4]
    nz = form.n_states
    top = np.hstack((Ad + Bd @ D4, Bd @ form.Cc))
    if nz == 0:
        return top
    return np.vstack((top, np.hstack((B4, form.Ac))))


def driven_inputs(form: Any) -> list[str]:
    """Names of the plant inputs the form feeds back to (nonzero rows of Cc or Dc[:, :4])."""
    return [name for i, name in enumerate(INPUT_NAMES)
            if np.any(form.Dc[i, :4] != 0) or np.any(form.Cc[i] != 0)]


def unread_states(form: Any) -> list[str]:
    """The leading plant states a linear controller does not read and nothing needs: "x", or "x" and
    "x_dot" (a controller that reads neither position nor speed, as PID on beta), else none.

    Parameters
    ----------
    form : DiscreteLinearForm
        The controller (its Dc and Bc columns of x and x_dot are all zero when it ignores them).
    """
    reads = [bool(np.any(form.Dc[:, i] != 0) or np.any(form.Bc[:, i] != 0)) for i in range(2)]
    if reads[0]:
        return []
    return ["x"] if reads[1] else ["x", "x_dot"]


def regulated_loop(plant_d: Any, form: Any) -> tuple[NDArray[np.float64], list[str]]:
    """The sampled closed loop without the plant states the controller ignores and nothing needs.

    x does not act on any other state (column 0 of A and Ad is zero outside the x row), nor
    does x_dot outside the x row; so when the controller reads neither x (nor x_dot), the
    closed loop is block triangular and its poles are those returned here plus one
    open-loop pole at z = 1 per dropped state (the uncontrolled position, or the double
    integrator of position and speed for a PID on beta).

    Returns
    -------
    matrix : ndarray
        Closed-loop state matrix over the kept plant states and the controller state.
    dropped : list of str
        The dropped plant states ("x", or "x" and "x_dot"), empty if none.
    """
    dropped = unread_states(form)
    keep = list(range(len(dropped), 4))
    Ad, Bd = plant_d.A[np.ix_(keep, keep)], plant_d.B[keep]
    D, Bw = form.Dc[:, keep], form.Bc[:, keep]
    top = np.hstack((Ad + Bd @ D, Bd @ form.Cc))
    if form.n_states == 0:
        return top, dropped
    return np.vstack((top, np.hstack((Bw, form.Ac)))), dropped


def loop_poles(plant_d: Any, form: Any) -> tuple[NDArray[np.complex128], NDArray[np.complex128], list[str]]:
    """Poles of a designed loop: plant (ZOH-discrete) + controller form.

    Returns
    -------
    poles : ndarray
        Eigenvalues of :func:`sampled_closed_loop_matrix` (z).
    regulated_poles : ndarray
        Those of :func:`regulated_loop`: without the plant states nothing regulates.
    unregulated : list of str
        The dropped plant states ("x", or "x" and "x_dot").
    """
    reg, dropped = regulated_loop(plant_d, form)
    return np.linalg.eigvals(sampled_closed_loop_matrix(plant_d, form)), np.linalg.eigvals(reg), dropped
