r"""C code for the linear MPC on segctrl's own QP solver: the condensed QP, dual active set, warm started.

The default C export of :class:`~segctrl.controllers.mpc_linear.LinearMPC`
(``segctrl export --target c``; ``--mpc-solver osqp`` gives :mod:`segctrl.export.c_mpc`'s OSQP
code instead). The step is the one both MPC exports share (``mpc_step.c.tmpl``: the targets,
the moving position reference, the fallback to the saturated LQR input, the MPC's rate and
magnitude limits), around the algorithm of the batched Monte Carlo path
(:class:`~segctrl.controllers.mpc_batch.BatchLinearMPC`, :mod:`segctrl.controllers.mpc_batch_kernel`):

1. the LQR plan over the horizon, taken when it meets every constraint (then it is the QP's
   optimum), as ``mpc_pre``;
2. else the *condensed* QP (:class:`~segctrl.controllers.mpc_batch.CondensedQP`: the states
   eliminated through the dynamics; variables the N m scaled input moves and the N pitch slacks),
   its centre and bounds from the scaled initial deviation, as ``mpc_qp``, solved by the dual
   active-set method of :func:`segctrl.controllers.qp_batch.solve_one` (Goldfarb--Idnani, range
   space, the Cholesky factor of the active block of :math:`S = C G^{-1} C^\top` grown and
   down-dated), started from the last solve's active set moved one stage ahead; every iterate is
   the exact minimizer on its active set, so the result is the QP's optimum to rounding;
3. a solve that fails (iteration limit, infeasible, a non-finite move) falls back to the saturated
   LQR input and forgets the active set.

*No stored S or M.* The batch kernel keeps the dense :math:`S` (m, m) and :math:`M = G^{-1} C^\top`
(n, m) -- 1.8 MB for the shipped design's 350 rows and 150 variables. The C keeps only what they are
made of, checked against the condensed QP at export (:class:`ExportError` where a design's QP is not
of this form): :math:`G^{-1}` block diagonal (the moves' block as a packed triangle, each slack's a
scalar), the constraint rows as their structure (unit rows for the input bounds and slacks,
differences for the rates, the pitch's impulse response ``HT`` as a Toeplitz row), so an entry
:math:`S_{ij} = c_i^\top G^{-1} c_j` is a product with one column of :math:`G^{-1} C^\top`, formed when
constraint j is added, and the constraint values are :math:`C z` at the current iterate. The
arithmetic differs from the batch kernel's by rounding only; the decisions (the shortcut, the
fallbacks) are the kernel's.

No dynamic memory, only ``<math.h>`` (``sqrt``, ``hypot``); double precision. Everything comes from
:meth:`~segctrl.controllers.mpc_linear.LinearMPC.solver_problem` and
:func:`~segctrl.controllers.mpc_batch.condensed_qp`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.controllers.mpc_batch import condensed_qp
from segctrl.controllers.mpc_linear import NO_BOUND
from segctrl.export.c_mpc import mpc_header, mpc_source
from segctrl.export.c_parts import c_array, c_literal
from segctrl.export.common import ExportError, c_identifier, check_no_time_limit
from segctrl.export.template import render

__all__ = ["MPC_SOLVERS", "QPStructure", "generate_mpc_qp_c", "qp_structure"]

#: The C exports of the linear MPC (``segctrl export --mpc-solver``): segctrl's active-set QP (default),
#: OSQP's embedded code (the reference).
MPC_SOLVERS = ("active_set", "osqp")
#: Largest entry of the condensed QP that its structured form may leave out (it is rounding).
_STRUCTURE_TOL = 1e-12
#: The pivot tolerance of qp_batch.solve_one's Cholesky updates (a dependent constraint).
_PIV_TOL = 1e-12
#: qp_batch's "no bound": a bound at or beyond this magnitude is none.
_QP_NO_BOUND = 1e20


class QPStructure:
    """The condensed QP of a linear MPC in the structured form the C stores (see the module docstring).

    Attributes
    ----------
    g_inv_moves : ndarray of shape (N m, N m)
        The moves' block of G^-1.
    g_inv_slack : float
        G^-1 of each slack.
    center_moves : ndarray of shape (N m, 4)
        The centre's moves from the scaled initial deviation.
    center_slack : float
        The centre's slacks (a constant).
    impulse : ndarray of shape (N, m)
        The pitch at stage k + 1 per scaled move k stages earlier.
    free_pitch : ndarray of shape (N, 4)
        The pitch rows' dependence on the scaled initial deviation.
    shift : ndarray of int of shape (rows,)
    rows : ndarray of int of shape (5,)
        Starts of the input-bound, rate (-1: none), pitch-lower, pitch-upper and slack rows.
    tol : float
    max_iter : int
    """

    def __init__(self, mpc: Any) -> None:
        pb = mpc.solver_problem()
        cq = condensed_qp(mpc)
        N, m = int(pb.horizon), int(pb.n_inputs)
        nuv = N * m
        qp = cq.qp
        G_inv, C = qp.G_inv, qp.C
        r_ub, r_rate, r_tlo, r_thi, r_eps = (int(v) for v in cq.rows)
        n, rows = qp.n, qp.m
        expect_rows = nuv * (2 if pb.has_rate else 1) + 3 * N
        bad: list[str] = []
        if n != nuv + N or rows != expect_rows or r_ub != 0 or r_eps != rows - N:
            bad.append(f"sizes {rows} x {n}")
        else:
            if np.max(np.abs(G_inv[:nuv, nuv:]), initial=0.0) > 0.0:
                bad.append("G couples moves and slacks")
            ge = np.diag(G_inv[nuv:, nuv:])
            if np.max(np.abs(G_inv[nuv:, nuv:] - np.diag(ge))) > 0.0 or np.ptp(ge) > 0.0:
                bad.append("the slacks' G is not a multiple of the identity")
            if np.max(np.abs(cq.Z[nuv:]), initial=0.0) > 0.0 or np.max(np.abs(cq.zc[:nuv]), initial=0.0) > 0.0 \
                    or np.ptp(cq.zc[nuv:]) > 0.0:
                bad.append("the centre's slacks are not a constant")
            impulse = np.array(C[r_tlo:r_tlo + N, :m])
            built = self._rows(N, m, impulse, pb.has_rate)
            if np.max(np.abs(built - C)) > _STRUCTURE_TOL * max(1.0, float(np.max(np.abs(C)))):
                bad.append("the constraint rows")
            D = cq.D
            theta = np.zeros(rows, dtype=bool)
            theta[r_tlo:r_eps] = True
            if np.max(np.abs(D[~theta]), initial=0.0) > 0.0 or np.max(np.abs(D[r_tlo:r_thi] - D[r_thi:r_eps])) > 0.0:
                bad.append("the bounds' dependence on the state")
        if bad:
            raise ExportError(f"the linear MPC's condensed QP is not of the form the active-set C stores ({bad[0]}); "
                              "export it with --mpc-solver osqp")
        self.g_inv_moves = np.array(G_inv[:nuv, :nuv])
        self.g_inv_slack = float(G_inv[nuv, nuv])
        self.center_moves = np.array(cq.Z[:nuv])
        self.center_slack = float(cq.zc[nuv])
        self.impulse = impulse
        self.free_pitch = np.array(cq.D[r_tlo:r_thi])
        self.shift = np.array(cq.shift, dtype=np.int64)
        self.rows = np.array([r_ub, r_rate, r_tlo, r_thi, r_eps], dtype=np.int64)
        self.tol = float(qp.tol)
        self.max_iter = int(qp.max_iter)
        self.n_vars, self.n_rows = n, rows

    @staticmethod
    def _rows(N: int, m: int, impulse: np.ndarray, has_rate: bool) -> np.ndarray:
        """The constraint matrix the C's structured rows stand for (for the check at export)."""
        nuv = N * m
        moves = [np.hstack([np.eye(nuv), np.zeros((nuv, N))])]
        if has_rate:
            D = np.eye(N) - np.eye(N, k=-1)
            moves.append(np.hstack([np.kron(D, np.eye(m)), np.zeros((nuv, N))]))
        T = np.zeros((N, nuv))
        for k in range(N):
            for j in range(k + 1):
                T[k, j * m:(j + 1) * m] = impulse[k - j]
        E = np.eye(N)
        return np.vstack([*moves, np.hstack([T, E]), np.hstack([T, -E]), np.hstack([np.zeros((N, nuv)), E])])


def qp_structure(mpc: Any) -> QPStructure:
    """The structured condensed QP of a linear MPC (:class:`QPStructure`), or an ExportError."""
    return QPStructure(mpc)


def _packed_lower(A: np.ndarray) -> np.ndarray:
    """The lower triangle of A row by row (entry (i, k), k <= i, at i (i + 1) / 2 + k)."""
    return np.concatenate([A[i, :i + 1] for i in range(A.shape[0])])


def generate_mpc_qp_c(ctrl: Any, name: str, *, precision: str = "double") -> dict[str, str]:
    """The C library of a :class:`~segctrl.controllers.mpc_linear.LinearMPC` on the active-set QP.

    Returns
    -------
    dict
        ``{"NAME.h": ..., "NAME.c": ..., "README.md": ...}``.

    Raises
    ------
    ExportError
        Single precision, a wall-clock limit per solve, or a QP not of the stored form.
    """
    if precision != "double":
        # measured: a float build (violations to 1e-5, pivots to 1e-6) meets the SIL scenarios (6e-7 rad), but on
        # 4 of 300 random states its active set ends "infeasible" (a near-dependent row with no multiplier to drop)
        # where the double solve succeeds: it would fall back where Python does not
        raise ExportError("the linear MPC's active-set C is exported in double precision only: in float, degenerate "
                          "active sets of the condensed QP (input, rate and pitch rows nearly dependent) make the "
                          "dual active-set method stop where double precision solves; use --precision double")
    s = ctrl.settings
    check_no_time_limit(ctrl)
    n = c_identifier(name)
    pb = ctrl.solver_problem()
    st = qp_structure(ctrl)
    N, m = int(pb.horizon), int(pb.n_inputs)
    nuv = N * m
    r_ub, r_rate, r_tlo, r_thi, r_eps = (int(v) for v in st.rows)
    rb = np.asarray(pb.rate_bound, dtype=float)
    rate_scaled = np.where(np.isfinite(pb.rate_scaled), pb.rate_scaled, NO_BOUND)
    plan_theta = np.asarray(pb.plan_x)[6::4]  # the pitch at stages 1..N from dx0, as the batch kernel checks it
    data = "\n".join([
        c_array("SX", pb.state_scale), c_array("SU", pb.input_scale), c_array("K", pb.gain),
        c_array("TMAP", pb.target_map), c_array("UB", pb.u_bound),
        c_array("RB", np.where(np.isfinite(rb), rb, 0.0)), c_array("HAS_RB", np.isfinite(rb).astype(int), "int"),
        c_array("RS", rate_scaled), c_array("PLAN_U", pb.plan_u), c_array("PLAN_TH", plan_theta),
        c_array("ZU", st.center_moves), c_array("HT", st.impulse), c_array("DTH", st.free_pitch),
        c_array("GI", _packed_lower(st.g_inv_moves)), c_array("SHIFT", st.shift, "short"),
        c_array("IDX", pb.input_index, "int"),
    ])
    defs = "\n".join([
        f"#define HN {N}", f"#define M {m}", f"#define NUV {nuv}", f"#define NV {st.n_vars}",
        f"#define NR {st.n_rows}", f"#define QMAX {min(st.n_rows, st.n_vars) + 1}",
        f"#define R_UB {r_ub}", f"#define R_RATE {r_rate}", f"#define R_TLO {r_tlo}", f"#define R_THI {r_thi}",
        f"#define R_EPS {r_eps}", f"#define HAS_RATE {int(pb.has_rate)}", f"#define SHORTCUT {int(pb.shortcut)}",
        f"#define TMAX {c_literal(pb.theta_max_scaled)}", f"#define EMAX {c_literal(pb.position_error_max)}",
        f"#define DT {c_literal(pb.dt)}", f"#define BIG {c_literal(NO_BOUND)}",
        f"#define NOB {c_literal(_QP_NO_BOUND)}",
        f"#define GE {c_literal(st.g_inv_slack)}", f"#define ZCE {c_literal(st.center_slack)}",
        f"#define TOL {c_literal(st.tol)}", f"#define MAXIT {st.max_iter}", f"#define PIV_TOL {c_literal(_PIV_TOL)}",
    ])
    source = mpc_source(n, "linear MPC, active-set QP", ("<math.h>", f"{n}.h"), defs, data,
                        "mpc_qp_solver.c.tmpl", {},
                        {"locals": ", d", "lean": "d", "solve": "        if (solve(y, xs, us, uo)) {\n"})
    notes = (f"\n * Sample time {ctrl.dt!r} s, horizon {s.horizon}: the condensed QP ({st.n_vars} variables, "
             f"{st.n_rows} rows)\n * by the dual active-set method, warm started. Not reentrant (static state). */")
    header = mpc_header(n, ctrl, "linear MPC, active-set QP", notes,
                        "QP solves (not the shortcut), LQR fallbacks", ("qp_solves", "fallbacks"))
    readme = render("mpc_qp_README.md.tmpl", name=n, horizon=str(s.horizon), dt=f"{ctrl.dt:g}", inputs=str(s.inputs),
                    n_vars=str(st.n_vars), n_rows=str(st.n_rows), tol=f"{st.tol:g}", max_iter=str(st.max_iter))
    return {f"{n}.h": header, f"{n}.c": source, "README.md": readme}
