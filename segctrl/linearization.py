r"""Linear models: the exact Jacobian of the plant, the closed form, the report's errata.

:func:`linearize` differentiates the nonlinear plant with casadi's automatic
differentiation at any operating point. :func:`upright_closed_form` is the
closed form of eqs. (3)-(4) at the upright point,

.. math::

    \Delta = a_1 c - b^2,\quad
    A = \begin{bmatrix}0&1&0&0\\0&0&-b^2 g/\Delta&0\\0&0&0&1\\0&0&a_1 b g/\Delta&0\end{bmatrix},\quad
    B = \begin{bmatrix}0&0\\c/\Delta&-b^2 g/\Delta\\0&0\\-b/\Delta&a_1 b g/\Delta\end{bmatrix},

with :math:`a_1 = M + I_{O,w}/R^2 + M_u`, :math:`b = M_u L_G`, :math:`c = M_u L_G^2 + I_{G,u}`.
:func:`report_printed_matrices` is the matrix printed in the report's section 3.3,
and :data:`REPORT_ERRATA` lists where it differs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.errors import ParameterError, suggest
from segctrl.params import TransporterParams
from segctrl.plant.ideal import INPUT_NAMES, INPUT_UNITS, STATE_NAMES, STATE_UNITS, IdealPlant
from segctrl.validation import Interval

__all__ = [
    "REPORT_ERRATA",
    "LinearModel",
    "errata_table",
    "linearize",
    "report_printed_matrices",
    "upright_closed_form",
]

#: A model's sample time (s): finite and > 0 (None, continuous time, is checked apart).
SAMPLE_TIME: Interval = Interval(0.0, math.inf, closed="neither", unit="s")


@dataclass(frozen=True)
class LinearModel:
    """A linear state-space model ``x' = A x + B u, y = C x + D u`` with names.

    Parameters
    ----------
    A : ndarray of shape (n, n)
    B : ndarray of shape (n, m)
    C : ndarray of shape (p, n), optional
        Identity (all states measured) if omitted.
    D : ndarray of shape (p, m), optional
        Zero if omitted.
    state_names, input_names, output_names : tuple of str, optional
        Names; generic ``x0..``, ``u0..``, ``y0..`` if omitted.
    state_units, input_units : tuple of str, optional
    dt : float or None
        Sample time (s) for a discrete-time model; None for continuous time.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64] | None = None
    D: NDArray[np.float64] | None = None
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    state_units: tuple[str, ...] = ()
    input_units: tuple[str, ...] = ()
    dt: float | None = None
    operating_point: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        A = np.atleast_2d(np.asarray(self.A, dtype=float))
        n = A.shape[0]
        if A.shape != (n, n):
            raise ParameterError(f"A has shape {A.shape}: must be square")
        B = np.asarray(self.B, dtype=float)
        if B.ndim == 1:
            B = B.reshape(n, -1)
        if B.shape[0] != n:
            raise ParameterError(f"B has shape {B.shape}: expected ({n}, m)")
        m = B.shape[1]
        C = np.eye(n) if self.C is None else np.atleast_2d(np.asarray(self.C, dtype=float))
        if C.shape[1] != n:
            raise ParameterError(f"C has shape {C.shape}: expected (p, {n})")
        p = C.shape[0]
        D = np.zeros((p, m)) if self.D is None else np.atleast_2d(np.asarray(self.D, dtype=float))
        if D.shape != (p, m):
            raise ParameterError(f"D has shape {D.shape}: expected ({p}, {m})")
        for name, mat in (("A", A), ("B", B), ("C", C), ("D", D)):
            if not np.all(np.isfinite(mat)):
                raise ParameterError(f"{name} has non-finite entries")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "D", D)
        defaults = {
            "state_names": tuple(f"x{i}" for i in range(n)),
            "input_names": tuple(f"u{i}" for i in range(m)),
            "output_names": (self.state_names or tuple(f"x{i}" for i in range(n)))
            if self.C is None else tuple(f"y{i}" for i in range(p)),
            "state_units": ("",) * n,
            "input_units": ("",) * m,
        }
        sizes = {"state_names": n, "input_names": m, "output_names": p, "state_units": n,
                 "input_units": m}
        for attr, default in defaults.items():
            value = tuple(getattr(self, attr)) or default
            if len(value) != sizes[attr]:
                raise ParameterError(f"{attr} has {len(value)} entries: expected {sizes[attr]}")
            object.__setattr__(self, attr, value)
        if self.dt is not None:
            object.__setattr__(self, "dt", SAMPLE_TIME.check("dt", self.dt))

    # ---------------------------------------------------------------- shape
    @property
    def n_states(self) -> int:
        """Number of states n."""
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        """Number of inputs m."""
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        """Number of outputs p."""
        return self.C.shape[0]

    @property
    def is_discrete(self) -> bool:
        """True for a sampled-data model (dt set)."""
        return self.dt is not None

    # ------------------------------------------------------------- selection
    def _index(self, names: str | list[str] | tuple[str, ...], pool: tuple[str, ...], kind: str) -> list[int]:
        if isinstance(names, str):
            names = [n for n in names.split("+") if n]
        out = []
        for name in names:
            if name not in pool:
                raise ParameterError(f"unknown {kind} '{name}'{suggest(name, pool)}; valid: {', '.join(pool)}")
            out.append(pool.index(name))
        return out

    def select_inputs(self, names: str | list[str] | tuple[str, ...]) -> LinearModel:
        """Keep only the named inputs (``"F_T"``, ``"beta"``, ``"F_T+beta"``)."""
        idx = self._index(names, self.input_names, "input")
        return LinearModel(self.A, self.B[:, idx], self.C, self.D[:, idx], self.state_names,
                           tuple(self.input_names[i] for i in idx), self.output_names,
                           self.state_units, tuple(self.input_units[i] for i in idx), self.dt,
                           self.operating_point)

    def with_outputs(self, names: str | list[str] | tuple[str, ...]) -> LinearModel:
        """Measure only the named states (``"theta+theta_dot"``): C rows of the identity."""
        idx = self._index(names, self.state_names, "state")
        C = np.eye(self.n_states)[idx]
        return LinearModel(self.A, self.B, C, np.zeros((len(idx), self.n_inputs)), self.state_names,
                           self.input_names, tuple(self.state_names[i] for i in idx),
                           self.state_units, self.input_units, self.dt, self.operating_point)

    # ------------------------------------------------------------ conversion
    def to_statespace(self) -> Any:
        """python-control ``StateSpace`` with the same names (and dt)."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, 0 if self.dt is None else self.dt,
                          states=list(self.state_names), inputs=list(self.input_names),
                          outputs=list(self.output_names))

    def to_control(self, name: str = "transporter") -> Any:
        """python-control ``StateSpace`` named ``name``, with named states, inputs and outputs (and dt).

        Parameters
        ----------
        name : str
            System name (python-control's ``interconnect`` connects signals by these names).

        Returns
        -------
        control.StateSpace
            Continuous time (dt = 0) or discrete at ``self.dt`` (s); states in the model's units
            (m, m/s, rad, rad/s), inputs F_T (N) and beta (rad) for the transporter.
        """
        import control

        outputs = list(self.output_names)
        generic = outputs == [f"y{i}" for i in range(self.n_outputs)]
        if generic and self.C.shape == self.A.shape and np.array_equal(self.C, np.eye(self.n_states)):
            outputs = list(self.state_names)  # all states measured: the outputs are the states
        return control.ss(self.A, self.B, self.C, self.D, 0 if self.dt is None else self.dt,
                          states=list(self.state_names), inputs=list(self.input_names), outputs=outputs, name=name)

    def discretize(self, dt: float) -> LinearModel:
        """Zero-order-hold discretization at sample time dt (s), via the block exponential."""
        from scipy.linalg import expm

        if self.dt is not None:
            raise ParameterError("model is already discrete")
        dt = SAMPLE_TIME.check("dt", dt)
        n, m = self.n_states, self.n_inputs
        blk = np.zeros((n + m, n + m))
        blk[:n, :n] = self.A * dt
        blk[:n, n:] = self.B * dt
        e = expm(blk)
        return LinearModel(e[:n, :n], e[:n, n:], self.C, self.D, self.state_names, self.input_names,
                           self.output_names, self.state_units, self.input_units, float(dt),
                           self.operating_point)

    def poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of A, sorted by real part then imaginary part."""
        ev = np.linalg.eigvals(self.A)
        return ev[np.lexsort((ev.imag, ev.real))]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "states": list(self.state_names),
            "inputs": list(self.input_names),
            "outputs": list(self.output_names),
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "dt": self.dt,
        }


def linearize(
    params: TransporterParams | None = None,
    state: ArrayLike | None = None,
    inputs: ArrayLike | None = None,
    *,
    plant: IdealPlant | None = None,
) -> LinearModel:
    """Exact Jacobians A = df/ds, B = df/du of the nonlinear plant (casadi AD).

    Parameters
    ----------
    params : TransporterParams, optional
        Physical parameters (the report's defaults if omitted).
    state : array_like of shape (4,), optional
        Operating state [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s); upright rest
        if omitted.
    inputs : array_like of shape (2,), optional
        Operating input [F_T, beta] (N, rad); zero if omitted.
    plant : IdealPlant, optional
        A plant to linearize instead (e.g. with a slope).

    Returns
    -------
    LinearModel
        With C = I, D = 0 and the state/input names and units.
    """
    import casadi as ca

    plant = plant if plant is not None else IdealPlant(params)
    s0 = np.zeros(4) if state is None else np.asarray(state, dtype=float).reshape(4)
    u0 = np.zeros(2) if inputs is None else np.asarray(inputs, dtype=float).reshape(2)
    f = plant.casadi_rhs()
    s = ca.SX.sym("s", 4)
    u = ca.SX.sym("u", 2)
    jac = ca.Function("plant_jacobian", [s, u], [ca.jacobian(f(s, u), s), ca.jacobian(f(s, u), u)])
    A, B = (np.array(m) + 0.0 for m in jac(s0, u0))  # + 0.0 clears casadi's -0
    return LinearModel(A, B, state_names=STATE_NAMES, input_names=INPUT_NAMES,
                       state_units=STATE_UNITS, input_units=INPUT_UNITS,
                       operating_point={"state": s0.tolist(), "input": u0.tolist()})


def upright_closed_form(params: TransporterParams | None = None) -> LinearModel:
    """Closed-form A, B of eqs. (3)-(4) at the upright point (see the module docstring)."""
    p = params if params is not None else TransporterParams()
    a1, b, c, g, det = p.a1, p.coupling, p.pitch_inertia, p.gravity, p.mass_matrix_det
    A = np.array([[0, 1, 0, 0], [0, 0, -b * b * g / det, 0], [0, 0, 0, 1], [0, 0, a1 * b * g / det, 0]])
    B = np.array([[0, 0], [c / det, -b * b * g / det], [0, 0], [-b / det, a1 * b * g / det]])
    return LinearModel(A, B, state_names=STATE_NAMES, input_names=INPUT_NAMES,
                       state_units=STATE_UNITS, input_units=INPUT_UNITS,
                       operating_point={"state": [0.0] * 4, "input": [0.0, 0.0]})


def report_printed_matrices(params: TransporterParams | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A and B exactly as printed in the report's section 3.3 (with its sign errors)."""
    p = params if params is not None else TransporterParams()
    a1, b, c, g, det = p.a1, p.coupling, p.pitch_inertia, p.gravity, p.mass_matrix_det
    A = np.array([[0, 1, 0, 0], [0, 0, b * b * g / det, 0], [0, 0, 0, 1], [0, 0, a1 * b * g / det, 0]])
    B = np.array([[0, 0], [c / det, b * b * g / det], [0, 0], [-b / det, -a1 * b * g / det]])
    return A, B


#: The entries where the report's printed state-space matrix (section 3.3) differs from
#: its own eqs. (3)-(4) and from the AD Jacobian. Indices are 0-based (row, column).
REPORT_ERRATA: tuple[dict[str, str], ...] = (
    {
        "matrix": "A", "entry": "A[1,2] (x_ddot from theta)",
        "printed": "+Mu^2 Lg^2 g / det", "correct": "-Mu^2 Lg^2 g / det",
        "why": "Solving eqs. (3)-(4) by Cramer's rule gives x_ddot = (C F_T - B E (theta+beta))/det: "
               "leaning forward makes the base decelerate (the rider's weight pulls the base back "
               "through the coupling term). The report wrote the right-hand side as "
               "[F_T, -a5 (x3+beta)] although eq. (4) moves +E(theta+beta) to the right.",
    },
    {
        "matrix": "B", "entry": "B[1,1] (x_ddot from beta)",
        "printed": "+Mu^2 Lg^2 g / det", "correct": "-Mu^2 Lg^2 g / det",
        "why": "beta enters eq. (4) only through (theta + beta), so B[:,1] must equal A[:,2]; "
               "same sign slip as A[1,2].",
    },
    {
        "matrix": "B", "entry": "B[3,1] (theta_ddot from beta)",
        "printed": "-(M + Io_w/R^2 + Mu) Mu Lg g / det", "correct": "+(M + Io_w/R^2 + Mu) Mu Lg g / det",
        "why": "beta enters eq. (4) only through (theta + beta), so B[3,1] = A[3,2] > 0: a forward "
               "lean offset accelerates the forward fall. The printed A[3,2] has the right sign, "
               "the printed B[3,1] does not (it follows the report's intermediate theta_ddot "
               "expression, whose gravity term also has the wrong sign).",
    },
)


def errata_table(params: TransporterParams | None = None, *, atol: float = 1e-12) -> list[dict[str, Any]]:
    """Compare the printed matrix with the AD Jacobian entry by entry.

    Returns one row per differing entry: ``{"matrix", "row", "col", "printed", "correct"}``
    with numeric values at ``params``; the explanation is in :data:`REPORT_ERRATA`.
    """
    lin = linearize(params)
    Ap, Bp = report_printed_matrices(params)
    rows: list[dict[str, Any]] = []
    for name, printed, exact in (("A", Ap, lin.A), ("B", Bp, lin.B)):
        for i, j in zip(*np.nonzero(~np.isclose(printed, exact, rtol=1e-9, atol=atol)), strict=True):
            rows.append({"matrix": name, "row": int(i), "col": int(j),
                         "printed": float(printed[i, j]), "correct": float(exact[i, j])})
    return rows
