r"""C code for the nonlinear MPC on segctrl's own SQP: the compiled Newton/Riccati solver, transcribed.

The default C export of :class:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC`
(``segctrl export --target c``; ``--mpc-solver casadi`` gives :mod:`segctrl.export.c_nmpc`'s
casadi-generated SQP instead). The step is the one both MPC exports share (``mpc_step.c.tmpl``:
the targets, the moving position reference, the fallback to the saturated LQR input, the rate and
magnitude limits), around ``mpc_nonlinear_own_solver.c.tmpl``: a loop-for-loop transcription of
:func:`segctrl.controllers.mpc_nonlinear_newton.solve_newton` for one run (the warm start from the
last solution shifted one sample, its interior Jacobians reused by the first QP; Gauss-Newton SQP
iterations, each QP with every constraint by the Riccati recursions of
:mod:`segctrl.controllers.mpc_nonlinear_riccati`, its active set by a primal-dual, then a primal
active-set method; the same stopping rules and limits). Where the Python step would hand the sample
to casadi's ``sqpmethod`` (no convergence), the C falls back to the saturated LQR input, counts it
and forgets the warm start; the Python step that decides the same is the design's with the setting
``fallback = "lqr"`` (:func:`segctrl.export.sil_qp.python_counterpart`).

*The model from the one source of the equations.* The RK4 intervals' accelerations and their
derivatives are C functions generated here by tracing
:func:`segctrl.plant.equations.ideal_accel` (it uses ``+ - * /`` only): once on real numbers, and
once on complex numbers for the derivative in the rider's angle by a complex step, with numba's
complex arithmetic (CPython's product and quotient), so the C evaluates the same operations in
the same order as the compiled Python kernels: the same values to the last bit where the compilers
keep IEEE semantics (no ``-ffast-math``, no contraction into fused multiply-adds).

Static memory only, ``<math.h>`` only (``sin``, ``cos``, ``sqrt``, ``fabs``), double precision.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from segctrl.controllers.mpc_nonlinear_newton import (
    COMPLEX_STEP,
    MAX_ACTIVE,
    MAX_ITER,
    PDAS_MAX,
    RATIO_MAX,
    STEP_TOL,
    SWITCH_TOL,
    newton_problem,
)
from segctrl.export.c_mpc import mpc_header, mpc_source
from segctrl.export.c_parts import c_array, c_literal
from segctrl.export.common import ExportError, c_identifier, check_no_time_limit
from segctrl.export.template import render
from segctrl.plant.equations import IDEAL_CONSTANT_NAMES, ideal_accel

__all__ = ["NONLINEAR_MPC_SOLVERS", "accel_c", "generate_nmpc_own_c"]

#: The C exports of the nonlinear MPC (``segctrl export --mpc-solver``): segctrl's SQP (default; its QPs by an
#: active-set method), casadi's generated SQP (the reference).
NONLINEAR_MPC_SOLVERS = ("active_set", "casadi")



#: The traced functions' argument names.
_ARGS = ("sp", "cp", "td", "F", "push", *IDEAL_CONSTANT_NAMES)


class _Tape:
    """The C statements of a traced function, one temporary per operation."""

    def __init__(self) -> None:
        #: (names defined, names read, C lines) per operation
        self.ops: list[tuple[tuple[str, ...], tuple[str, ...], list[str]]] = []
        self.n = 0

    def real(self, expr: str, reads: tuple[str, ...] = ()) -> _Real:
        self.n += 1
        name = f"t{self.n}"
        self.ops.append(((name,), reads, [f"    const double {name} = {expr};"]))
        return _Real(self, name)

    def code(self, outputs: tuple[str, ...]) -> list[str]:
        """The lines the ``outputs`` need, in order (the unused operations left out)."""
        need = set(outputs)
        keep: list[list[str]] = []
        for defs, reads, lines in reversed(self.ops):
            if need.intersection(defs):
                need.update(reads)
                keep.append(lines)
        return [ln for lines in reversed(keep) for ln in lines]


def _operand(tape: _Tape, v: Any) -> str:
    if isinstance(v, _Real):
        return v.name
    if isinstance(v, float | int):
        return c_literal(float(v))
    raise TypeError(f"cannot trace {type(v).__name__}")


class _Real:
    """A traced real number (a C double)."""

    def __init__(self, tape: _Tape, name: str) -> None:
        self.tape, self.name = tape, name

    def binary(self, other: Any, op: str, swap: bool = False) -> Any:
        """``self op other`` (``other op self`` if ``swap``), traced."""
        if isinstance(other, _Complex):
            return _Complex.of(self.tape, self).binary(other, op, swap)
        a, b = self.name, _operand(self.tape, other)
        if swap:
            a, b = b, a
        return self.tape.real(f"{a} {op} {b}", (a, b))

    def __add__(self, o: Any) -> Any: return self.binary(o, "+")
    def __radd__(self, o: Any) -> Any: return self.binary(o, "+", True)
    def __sub__(self, o: Any) -> Any: return self.binary(o, "-")
    def __rsub__(self, o: Any) -> Any: return self.binary(o, "-", True)
    def __mul__(self, o: Any) -> Any: return self.binary(o, "*")
    def __rmul__(self, o: Any) -> Any: return self.binary(o, "*", True)
    def __truediv__(self, o: Any) -> Any: return self.binary(o, "/")
    def __rtruediv__(self, o: Any) -> Any: return self.binary(o, "/", True)


class _Complex:
    """A traced complex number with numba's arithmetic (a real operand promoted to complex(x, 0);
    CPython's product and quotient, :func:`numba.cpython.numbers.complex_div_impl`)."""

    def __init__(self, tape: _Tape, re: _Real, im: _Real) -> None:
        self.tape, self.re, self.im = tape, re, im

    @staticmethod
    def of(tape: _Tape, v: Any) -> _Complex:
        if isinstance(v, _Complex):
            return v
        re = v if isinstance(v, _Real) else tape.real(_operand(tape, v))
        return _Complex(tape, re, tape.real("0.0"))

    def binary(self, other: Any, op: str, swap: bool = False) -> _Complex:
        """``self op other`` (``other op self`` if ``swap``), traced with numba's complex arithmetic."""
        t = self.tape
        x, y = self, _Complex.of(t, other)
        if swap:
            x, y = y, x
        a, b, c, d = x.re, x.im, y.re, y.im
        if op in "+-":
            return _Complex(t, a.binary(c, op), b.binary(d, op))
        if op == "*":
            ac, bd, ad, bc = a * c, b * d, a * d, b * c
            return _Complex(t, ac - bd, ad + bc)
        # the quotient: the branch on |c| >= |d| as a C conditional (both branches' operations as numba's)
        t.n += 1
        qr, qi = f"q{t.n}r", f"q{t.n}i"
        t.ops.append(((qr, qi), (a.name, b.name, c.name, d.name), [
            f"    double {qr}, {qi};",
            f"    if (fabs({c.name}) >= fabs({d.name})) {{",
            f"        const double ratio = {d.name} / {c.name}, denom = {c.name} + {d.name} * ratio;",
            f"        {qr} = ({a.name} + {b.name} * ratio) / denom;",
            f"        {qi} = ({b.name} - {a.name} * ratio) / denom;",
            "    } else {",
            f"        const double ratio = {c.name} / {d.name}, denom = {c.name} * ratio + {d.name};",
            f"        {qr} = ({a.name} * ratio + {b.name}) / denom;",
            f"        {qi} = ({b.name} * ratio - {a.name}) / denom;",
            "    }",
        ]))
        return _Complex(t, _Real(t, qr), _Real(t, qi))

    def __add__(self, o: Any) -> _Complex: return self.binary(o, "+")
    def __radd__(self, o: Any) -> _Complex: return self.binary(o, "+", True)
    def __sub__(self, o: Any) -> _Complex: return self.binary(o, "-")
    def __rsub__(self, o: Any) -> _Complex: return self.binary(o, "-", True)
    def __mul__(self, o: Any) -> _Complex: return self.binary(o, "*")
    def __rmul__(self, o: Any) -> _Complex: return self.binary(o, "*", True)
    def __truediv__(self, o: Any) -> _Complex: return self.binary(o, "/")
    def __rtruediv__(self, o: Any) -> _Complex: return self.binary(o, "/", True)


def accel_c(fn: Callable[..., tuple[Any, Any]] = ideal_accel) -> str:
    """C functions of the accelerations ``fn`` (:func:`~segctrl.plant.equations.ideal_accel`):

    ``accel(sp, cp, td, F, push, b, a1, c, bg, lg, sa, ca, mgsa, &x_ddot, &theta_ddot)`` and
    ``accel_dphi(sp, cp, td, F, &dx_ddot, &dtheta_ddot)``, the derivatives in the rider's angle by
    the complex step of :data:`COMPLEX_STEP` through sin and cos (the constants from the table ``KC``).
    """
    names = _ARGS
    t = _Tape()
    args = [_Real(t, n) for n in names]
    xdd, thdd = fn(*args)
    real = ["static void accel(" + ", ".join(f"double {n}" for n in names) + ", double *xdd, double *thdd)",
            "{", *t.code((xdd.name, thdd.name)), f"    *xdd = {xdd.name};", f"    *thdd = {thdd.name};", "}"]
    t = _Tape()
    sp, cp, td, F = (_Real(t, n) for n in ("sp", "cp", "td", "F"))
    h = c_literal(COMPLEX_STEP)
    spc = _Complex(t, sp, t.real(f"{h} * cp", ("cp",)))
    cpc = _Complex(t, cp, t.real(f"-{h} * sp", ("sp",)))
    ks = [t.real(f"KC[{i}]") for i in range(len(IDEAL_CONSTANT_NAMES))]
    a, b = fn(spc, cpc, td, F, 0.0, *ks)
    cplx = ["static void accel_dphi(double sp, double cp, double td, double F, double *dxdd, double *dthdd)",
            "{", *t.code((a.im.name, b.im.name)), f"    *dxdd = {a.im.name} / {h};",
            f"    *dthdd = {b.im.name} / {h};", "}"]
    return "\n".join([*real, "", *cplx]) + "\n"


def _matrix(name: str, a: Any) -> str:
    a = np.atleast_2d(np.asarray(a, dtype=float))
    rows = ", ".join("{" + ", ".join(c_literal(v) for v in row) + "}" for row in a)
    return f"static const double {name}[{a.shape[0]}][{a.shape[1]}] = {{{rows}}};"


def _vector(name: str, a: Any) -> str:
    vals = ", ".join("INFINITY" if np.isposinf(v) else c_literal(v) for v in np.asarray(a, dtype=float).ravel())
    return f"static const double {name}[] = {{{vals}}};"


def generate_nmpc_own_c(ctrl: Any, name: str, *, precision: str = "double") -> dict[str, str]:
    """The C library of a :class:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC` on segctrl's SQP.

    Returns
    -------
    dict
        ``{"NAME.h": ..., "NAME.c": ..., "README.md": ...}``.

    Raises
    ------
    ExportError
        Single precision, a time limit, a plant whose NLP does not use the ideal equations, or
        the real-time iteration (its one SQP step per sample is casadi's: ``--mpc-solver casadi``).
        The design's ``solver`` "sqpmethod" or "ipopt" is exported too: the C converges to the same
        KKT point (its Python counterpart is the compiled SQP, ``fallback = "lqr"``).
    """
    s = ctrl.settings
    if precision != "double":
        raise ExportError("the nonlinear MPC's SQP C is exported in double precision only; use --precision double")
    if s.solver == "rti":
        raise ExportError('solver = "rti": the nonlinear MPC\'s own C runs the SQP to convergence, not one SQP step '
                          'per sample; export the real-time iteration with --mpc-solver casadi')
    check_no_time_limit(ctrl)
    pb = ctrl.solver_problem()
    if not pb.ideal_equations:
        raise ExportError("the nonlinear MPC predicts with its plant's own equations: its own SQP C predicts with "
                          "the ideal plant's; export it with --mpc-solver casadi")
    pr = newton_problem(ctrl)
    n = c_identifier(name)
    N, m = int(pb.horizon), int(pb.n_inputs)
    rb = np.asarray(pb.rate_bound, dtype=float)
    rate = np.asarray(pr["rate"], dtype=float)
    if np.any(np.isneginf(rate)) or np.any(np.isnan(rate)):
        raise ExportError("the nonlinear MPC's scaled rate bounds must be positive or infinite")
    data = "\n".join([
        c_array("SXS", pr["sx"]), c_array("SU", pr["su"]), c_array("K", pb.gain),
        c_array("TMAP", pb.target_map), c_array("UB", pb.u_bound),
        c_array("RB", np.where(np.isfinite(rb), rb, 0.0)), c_array("HAS_RB", np.isfinite(rb).astype(int), "int"),
        _vector("RS", rate), c_array("KC", pr["k"]), _matrix("QBW", pr["Qb"]), _matrix("RBW", pr["Rb"]),
        _matrix("PBW", pr["Pb"]), _matrix("KBW", pr["Kb"]), c_array("IDX", pb.input_index, "int"),
    ])
    defs = "\n".join([
        f"#define HN {N}", f"#define M {m}", f"#define NRK4 {int(pr['n_rk4'])}", f"#define HRK {c_literal(pr['h'])}",
        f"#define TMAX {c_literal(pr['tmax'])}", f"#define SL1 {c_literal(pr['slack_l1'])}",
        f"#define SL2 {c_literal(pr['slack_l2'])}", f"#define STEP_TOL {c_literal(pr['step_tol'])}",
        f"#define MAX_ITER {int(pr['max_iter'])}", f"#define MAX_ACTIVE {int(pr['max_active'])}",
        f"#define PDAS_MAX {int(PDAS_MAX)}", f"#define RATIO_MAX {c_literal(RATIO_MAX)}",
        f"#define SWITCH_TOL {c_literal(SWITCH_TOL)}", f"#define EMAX {c_literal(pb.position_error_max)}",
        f"#define DT {c_literal(pb.dt)}",
    ])
    solve = ("        int ok = solve(y, xs, us, r, rider_lean, uo);\n"
             "        for (i = 0; i < M && ok; ++i) if (!finite(uo[i])) ok = 0;\n"
             "        if (ok) {\n")
    source = mpc_source(n, "nonlinear MPC, segctrl SQP", ("<math.h>", f"{n}.h"), defs, data,
                        "mpc_nonlinear_own_solver.c.tmpl", {"accel": accel_c()},
                        {"locals": ", rider_lean", "lean": "rider_lean", "solve": solve})
    notes = (f"\n * Sample time {ctrl.dt!r} s, horizon {s.horizon}: Gauss-Newton SQP with a Riccati QP on every "
             f"constraint,\n * at most {MAX_ITER} iterations of {MAX_ACTIVE} active-set changes, step tolerance "
             f"{STEP_TOL:g}. Not reentrant (static state). */")
    header = mpc_header(n, ctrl, "nonlinear MPC, segctrl SQP", notes, "SQP solves, LQR fallbacks",
                        ("solves", "fallbacks"))
    readme = render("mpc_nonlinear_own_README.md.tmpl", name=n, horizon=str(s.horizon), dt=f"{ctrl.dt:g}",
                    inputs=str(s.inputs), max_iter=str(MAX_ITER), step_tol=f"{STEP_TOL:g}")
    return {f"{n}.h": header, f"{n}.c": source, "README.md": readme}
