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

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.errors import ParameterError, suggest
from segctrl.params import TransporterParams
from segctrl.plant.ideal import INPUT_NAMES, INPUT_UNITS, STATE_NAMES, STATE_UNITS, IdealPlant
from segctrl.plant.registry import plant_from_design

__all__ = [
    "REPORT_ERRATA",
    "LinearModel",
    "design_linear_model",
    "design_model",
    "errata_table",
    "linearize",
    "numeric_jacobians",
    "report_printed_matrices",
    "upright_closed_form",
]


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
        if self.dt is not None and not (np.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"dt = {self.dt!r}: must be None (continuous) or > 0 s")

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
        if not (np.isfinite(dt) and dt > 0):
            raise ParameterError(f"dt = {dt!r}: must be > 0 s")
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


def numeric_jacobians(rhs: Any, s0: ArrayLike, u0: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""A = df/ds, B = df/du of ``rhs(s, u)`` at (s0, u0) by central differences.

    Each column is :math:`(f(x + h e_i) - f(x - h e_i)) / (2h)` with the step
    :math:`h_i = \epsilon^{1/3} \max(1, |x_i|)` (:math:`\epsilon` the float64 machine epsilon,
    :math:`\epsilon^{1/3} \approx 6\times10^{-6}`), which balances the truncation error
    :math:`O(h^2)` against the rounding error :math:`O(\epsilon/h)`: about 1e-10 relative on
    smooth equations. The steps are exact binary numbers (``(x + h) - x`` is used as h). All
    columns are evaluated in one batch call of ``rhs`` (states (2(ns+nu), ns)).

    Parameters
    ----------
    rhs : callable
        ``rhs(s, u) -> s_dot`` on batches: states (n, ns), inputs (n, nu) -> (n, ns).
    s0 : array_like of shape (ns,)
        Operating state.
    u0 : array_like of shape (nu,)
        Operating input.

    Returns
    -------
    A : ndarray of shape (ns, ns)
    B : ndarray of shape (ns, nu)
    """
    s0 = np.asarray(s0, dtype=float).ravel()
    u0 = np.asarray(u0, dtype=float).ravel()
    x0 = np.concatenate((s0, u0))
    ns, nx = s0.size, x0.size
    h = np.cbrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(x0))
    h = (x0 + h) - x0
    X = np.tile(x0, (2 * nx, 1))
    idx = np.arange(nx)
    X[idx, idx] += h
    X[nx + idx, idx] -= h
    F = np.asarray(rhs(X[:, :ns], X[:, ns:]), dtype=float)
    J = ((F[:nx] - F[nx:]) / (2.0 * h)[:, None]).T
    return J[:, :ns] + 0.0, J[:, ns:] + 0.0


def linearize(
    params: TransporterParams | None = None,
    state: ArrayLike | None = None,
    inputs: ArrayLike | None = None,
    *,
    plant: Any = None,
) -> LinearModel:
    """Jacobians A = df/ds, B = df/du of the nonlinear plant.

    Exact (casadi's automatic differentiation) for a plant with a casadi form
    (:meth:`~segctrl.plant.protocol.PlantBase.casadi_rhs`), such as the ideal plant; by
    central differences of the plant's own ``rhs`` otherwise (:func:`numeric_jacobians`).

    Parameters
    ----------
    params : TransporterParams, optional
        Physical parameters (the report's defaults if omitted).
    state : array_like of shape (ns,), optional
        Operating state, e.g. [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s); the
        plant's upright rest state (``plant.initial_state()``) if omitted.
    inputs : array_like of shape (2,), optional
        Operating input [F_T, beta] (N, rad); zero if omitted.
    plant : Plant, optional
        A plant to linearize instead (e.g. with a slope, or a user's plant).

    Returns
    -------
    LinearModel
        With C = I, D = 0 and the plant's state/input names and units.
    """
    plant = plant if plant is not None else IdealPlant(params)
    ns = int(plant.n_states)
    s0 = np.asarray(plant.initial_state(), dtype=float) if state is None else \
        np.asarray(state, dtype=float).reshape(ns)
    u0 = np.zeros(2) if inputs is None else np.asarray(inputs, dtype=float).reshape(2)
    f = plant.casadi_rhs()
    if f is None:
        A, B = numeric_jacobians(plant.rhs, s0, u0)
    else:
        import casadi as ca

        s = ca.SX.sym("s", ns)
        u = ca.SX.sym("u", 2)
        jac = ca.Function("plant_jacobian", [s, u], [ca.jacobian(f(s, u), s), ca.jacobian(f(s, u), u)])
        A, B = (np.array(m) + 0.0 for m in jac(s0, u0))  # + 0.0 clears casadi's -0
    return LinearModel(A, B, state_names=tuple(plant.state_names), input_names=tuple(plant.input_names),
                       state_units=tuple(plant.state_units), input_units=tuple(plant.input_units),
                       operating_point={"state": s0.tolist(), "input": u0.tolist()})


def design_model(design: Any) -> TransporterParams | LinearModel:
    """What a design's controller is designed on: its plant's design model.

    The transporter parameters (the closed form of eqs. 3-4 at the upright point) for a
    plant that says so (:meth:`~segctrl.plant.protocol.PlantBase.design_params`: the ideal and
    the slip plant), else the linearization of the plant's own ``rhs`` at its upright rest
    state (:func:`linearize`). A plant with other than the four canonical states must give
    its design parameters.

    Raises
    ------
    ParameterError
        For a plant whose linearization is not the transporter's four-state model.
    """
    plant = plant_from_design(design)
    nominal = plant.design_params()
    if nominal is not None:
        return nominal  # type: ignore[no-any-return]
    if int(plant.n_states) != 4:
        raise ParameterError(f"plant {plant.name!r}: has {plant.n_states} states; a controller is designed on "
                             "the four [x, x_dot, theta, theta_dot]: give the plant a design_params()")
    return linearize(plant=plant)


def design_linear_model(design: Any) -> LinearModel:
    """The continuous linear model of :func:`design_model` (the closed form for parameters)."""
    model = design_model(design)
    return model if isinstance(model, LinearModel) else upright_closed_form(model)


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
