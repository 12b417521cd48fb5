r"""The transporter's uncertain upright model, from uncertain physical parameters.

:func:`upright_plant` writes the closed form of :func:`segctrl.linearization.upright_closed_form`
(eqs. (3)-(4) at the upright) with the chosen ``[transporter]`` parameters as
:func:`~segctrl.robust.uncertain.ureal` parameters and the others at their values:

.. math::

    a_1 = M + I_w/R^2 + M_u, \quad b = M_u L_G, \quad c = M_u L_G^2 + I_G, \quad
    \det = (M + I_w/R^2)\,c + M_u I_G \;(= a_1 c - b^2),

    A = \begin{bmatrix} 0&1&0&0\\ 0&0&-b^2g/\det&0\\ 0&0&0&1\\ 0&0&a_1 b g/\det&0\end{bmatrix},\quad
    B = \begin{bmatrix} 0&0\\ c/\det&-b^2g/\det\\ 0&0\\ -b/\det&a_1 b g/\det\end{bmatrix}

(the determinant written without the cancelling :math:`M_u^2L_G^2` terms, so that the LFT
is small). The state is (x, x_dot, theta, theta_dot), the inputs (F_T, beta).
:func:`state_feedback_loop` closes ``u = -K x`` on chosen inputs; :func:`input_loop` breaks
that loop at one plant input, for :func:`~segctrl.robust.wcdiskmargin`. Continuous time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from segctrl.errors import ParameterError, suggest
from segctrl.params import TransporterParams
from segctrl.robust.system import UncertainSystem, uss
from segctrl.robust.uncertain import UncertainExpression, as_expression, ureal
from segctrl.validation import Interval, shown

__all__ = ["UNCERTAIN_FIELDS", "box_entry", "input_loop", "state_feedback_loop", "upright_plant"]

#: The ``[transporter]`` parameters that may be uncertain.
UNCERTAIN_FIELDS: tuple[str, ...] = ("base_mass", "rider_mass", "wheel_inertia", "rider_inertia",
                                     "wheel_radius", "com_height", "gravity")

_FINITE = Interval(unit="")


def box_entry(name: Any, rng: Any, *, what: str = "box") -> tuple[float, float]:
    """One entry of an explicit parameter box, checked: the check every box goes through.

    Parameters
    ----------
    name : str
        A ``[transporter]`` parameter that may be uncertain (:data:`UNCERTAIN_FIELDS`).
    rng : pair of float
        Its range (low, high), in the parameter's unit (kg, m, kg m^2, m/s^2).
    what : str
        The word the messages start with (``"box"``, ``"tune box"``, ``"uncertain"``).

    Returns
    -------
    (float, float)
        ``(low, high)``, finite, low < high.

    Raises
    ------
    ParameterError
        For a parameter the plant does not have (with the closest name; rider_height is said to
        derive com_height and rider_inertia), a range that is not two finite numbers, or low >= high.
    """
    if name not in UNCERTAIN_FIELDS:
        extra = (" (it is not a plant parameter: it derives com_height and rider_inertia; give those)"
                 if name == "rider_height" else suggest(str(name), UNCERTAIN_FIELDS))
        raise ParameterError(f"{what} parameter {shown(name)}: the plant has no such parameter{extra}; "
                             f"allowed: {', '.join(UNCERTAIN_FIELDS)}")
    try:
        low, high = rng
    except (TypeError, ValueError):
        raise ParameterError(f"{what} {name} = {shown(rng)}: allowed: a pair (low, high)") from None
    lo = float(_FINITE.check(f"{what} {name} low", low))
    hi = float(_FINITE.check(f"{what} {name} high", high))
    if not lo < hi:
        raise ParameterError(f"{what} {name}: low = {shown(lo)} {'>' if lo > hi else '='} high = {shown(hi)}; "
                             "allowed: low < high")
    return lo, hi


def upright_plant(box: Mapping[str, tuple[float, float]], params: TransporterParams | None = None) -> UncertainSystem:
    """The uncertain upright model (module docstring), full state out.

    Parameters
    ----------
    box : mapping of str -> (low, high)
        The uncertain ``[transporter]`` parameters (:data:`UNCERTAIN_FIELDS`) and their ranges
        (in the parameter's unit: kg, m, kg m^2); the nominal is the value in ``params``.
    params : TransporterParams, optional
        The nominal transporter (default: the report's).

    Returns
    -------
    UncertainSystem
        4 states, inputs (F_T [N], beta [rad]), outputs the state.

    Raises
    ------
    ParameterError
        For a parameter the plant does not have, a range that is not two numbers, low >= high,
        or a nominal outside (low, high) (each naming the parameter, the value and what is allowed).
    """
    p = params if params is not None else TransporterParams()
    values: dict[str, Any] = {}
    for name, rng in box.items():
        low, high = box_entry(name, rng, what="uncertain")
        values[name] = ureal(name, getattr(p, name), low, high)
    v: dict[str, UncertainExpression | float] = {n: values.get(n, getattr(p, n)) for n in UNCERTAIN_FIELDS}
    mm, mu, iw, ig, r, lg, g = (v[n] for n in UNCERTAIN_FIELDS)
    a1p = as_expression(mm) + as_expression(iw) * as_expression(r) ** -2
    a1 = a1p + mu
    b = as_expression(mu) * lg
    c = b * lg + ig
    inv_det = (a1p * c + as_expression(mu) * ig) ** -1
    x12 = -(b * b) * g * inv_det
    x32 = a1 * b * g * inv_det
    A = [[0, 1, 0, 0], [0, 0, x12, 0], [0, 0, 0, 1], [0, 0, x32, 0]]
    B = [[0, 0], [c * inv_det, x12], [0, 0], [-b * inv_det, x32]]
    return uss(A, B, np.eye(4).tolist(), np.zeros((4, 2)).tolist())


def _gain(K: Any, n: int, inputs: Sequence[int], nu: int) -> np.ndarray:
    k = np.atleast_2d(np.asarray(K, dtype=float))
    if k.shape != (len(inputs), n) or not np.all(np.isfinite(k)):
        raise ParameterError(f"gain K: shape {k.shape}: allowed: finite, ({len(inputs)}, {n})")
    if any(not 0 <= i < nu for i in inputs):
        raise ParameterError(f"inputs = {list(inputs)}: allowed: indices in 0..{nu - 1}")
    return k


def state_feedback_loop(plant: UncertainSystem, K: Any, inputs: Sequence[int] = (0,)) -> UncertainSystem:
    """The closed loop ``x' = (A - B_in K) x`` of state feedback ``u_in = -K x``.

    Parameters
    ----------
    plant : UncertainSystem
    K : array of shape (len(inputs), n)
        The gain (input units per state unit).
    inputs : sequence of int
        The plant inputs driven by the feedback (default: the first, F_T).
    """
    k = _gain(K, plant.n, inputs, plant.nu)
    a, b = plant.entries_a(), plant.entries_b()
    acl = [[a[i][j] - sum((b[i][m] * float(k[r, j]) for r, m in enumerate(inputs)), as_expression(0.0))
            for j in range(plant.n)] for i in range(plant.n)]
    return uss(acl, dt=plant.dt)


def input_loop(plant: UncertainSystem, K: Any, inputs: Sequence[int] = (0,)) -> UncertainSystem:
    """The loop ``L = K (sI - A)^{-1} B_in`` broken at the plant input(s), closed as ``u = -L u``."""
    k = _gain(K, plant.n, inputs, plant.nu)
    b = plant.entries_b()
    return uss(plant.entries_a(), [[b[i][m] for m in inputs] for i in range(plant.n)], k.tolist(),
               np.zeros((len(inputs), len(inputs))).tolist(), dt=plant.dt)
