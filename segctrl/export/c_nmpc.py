r"""C code for the nonlinear MPC: casadi's generated SQP (sqpmethod + qrqp) inside the same step API.

The step is :meth:`segctrl.controllers.mpc_common.MPCBase.step` with
:meth:`segctrl.controllers.mpc_nonlinear.NonlinearMPC._solve`, written in C around casadi's C
code of the design's own solver Function and of its RK4 shooting interval:

1. the steady-state target from the speed command and the measured rider lean, the moving
   position reference clipped to ``y0 +- position_error_max``;
2. the bounds: the initial state fixed, the first input-rate row relative to the last applied
   input (free at the first sample);
3. the initial guess: the last solution shifted one sample ahead, its new last stage from the LQR
   law through the RK4 interval (with the last multipliers), or without one the LQR rollout on the
   RK4 model (no multipliers);
4. the acceptance of the Python step: converged; or, for the real-time iteration, its one SQP step;
   or a vanishing step whose iterate meets the constraints to 1e-4 (scaled); a rejected shifted
   solve is retried once from the cold guess, a rejected cold one falls back to the saturated LQR
   input (and the warm start is forgotten);
5. the rate limit from the last applied input (none at the first sample) and the magnitude limits.

casadi's generated solver returns 0 whatever its outcome and outputs no status, so its three loop
exits (converged, iteration limit, vanishing step) are made to set a status variable: the only
change to casadi's file, three ``break`` statements found by pattern (an ExportError names the
casadi version if they are not found exactly once each).

Double precision only; the IPOPT solver cannot be generated (a library, not generated code).
Compiling the generated solver takes about a minute at the shipped horizon of 30 (2.3 MB of C).
"""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from segctrl.export.c_linear import c_literal
from segctrl.export.c_mpc import _array, mpc_header
from segctrl.export.common import ExportError, c_identifier

__all__ = ["generate_nmpc_c"]

#: The loop exits of casadi's generated sqpmethod, and the status each sets (1 converged, 2 the
#: iteration limit, 3 a vanishing step).
_EXITS = (
    (r"if \(iter_count >= 0 && pr_inf < [^;]*?\) break;", 1),
    (r"if \(iter_count >= \d+\) break;", 2),
    (r"if \(iter_count >= 1 && iter_count >= 0 && dx_norminf <= [^;]*?\) break;", 3),
)
_FEASIBILITY_TOL = 1e-4  # as NonlinearMPC's _FEASIBILITY_TOL


def _casadi_version() -> str:
    """casadi's version string, as the generated code's provenance."""
    import casadi

    return str(getattr(casadi, "__version__", "?"))


def _patch_status(code: str, status_var: str) -> str:
    """casadi's generated solver with its loop exits setting ``status_var``."""

    out = code
    for pattern, value in _EXITS:
        found = re.findall(pattern, out)
        if len(found) != 1:
            raise ExportError(f"casadi {_casadi_version()}'s generated sqpmethod does not have the expected loop "
                              f"exit /{pattern}/ exactly once (found {len(found)}); the C step cannot read the "
                              "solver's status")
        def _set_status(m: re.Match[str], v: Any = value) -> str:
            return m.group(0).replace("break;", f"{{ {status_var} = {v}; break; }}")

        out = re.sub(pattern, _set_status, out)
    return out.replace('#include <math.h>\n', f'#include <math.h>\n\nint {status_var};\n', 1)


def generate_nmpc_c(ctrl: Any, name: str, *, precision: str = "double") -> dict[str, str]:
    """The C library of a :class:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC`: ``{file name: text}``.

    Raises
    ------
    ExportError
        Single precision, the IPOPT solver, or a time limit (the C step has no clock).
    """
    import casadi as ca

    s = ctrl.settings
    if precision != "double":
        raise ExportError("the nonlinear MPC is exported in double precision only; use --precision double")
    if s.solver == "ipopt":
        raise ExportError('solver = "ipopt" cannot be generated as C (IPOPT is a library, not generated code); '
                          'use solver = "sqpmethod" or "rti"')
    if s.time_limit_s > 0:
        raise ExportError(f"time_limit = {s.time_limit_s} s: the C step has no wall-clock limit; remove it")
    n = c_identifier(name)
    solver, F = ctrl.solver_, ctrl.interval_
    # the interval under the library's own name (the solver keeps casadi's name "nmpc" inside its file)
    xb, ub, d = ca.SX.sym("x", 4), ca.SX.sym("u", s.n_inputs), ca.SX.sym("d")
    F_named = ca.Function(f"{n}_rk4", [xb, ub, d], [F(xb, ub, d)])
    tmp = Path(tempfile.mkdtemp(prefix="segctrl-casadi-"))
    try:
        cg = ca.CodeGenerator(f"{n}_casadi.c", {"with_header": True})
        cg.add(solver)
        cg.add(F_named)
        cg.generate(str(tmp) + "/")
        code = (tmp / f"{n}_casadi.c").read_text(encoding="utf-8")
        header = (tmp / f"{n}_casadi.h").read_text(encoding="utf-8")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    code = _patch_status(code, f"{n}_sqp_status")
    N, m = int(s.horizon), int(s.n_inputs)
    mdl = ctrl.model_
    rb = np.asarray(mdl.rate_bound, dtype=float)
    big = 1e300  # "no bound" in the tables below: written as INFINITY by the step

    def inf_to_big(v: Any) -> Any:
        a = np.asarray(v, dtype=float)
        return np.where(np.isposinf(a), big, np.where(np.isneginf(a), -big, a))

    rate_scaled = np.asarray(getattr(ctrl, "_rate_scaled", np.full(m, np.inf)), dtype=float)
    data = "\n".join([
        _array("SX", ctrl._sx), _array("SU", ctrl._su), _array("K", ctrl.K_), _array("KB", ctrl._Kb),
        _array("TMAP", mdl.target_map), _array("UB", mdl.u_bound),
        _array("RB", np.where(np.isfinite(rb), rb, 0.0)), _array("HAS_RB", np.isfinite(rb).astype(int), "int"),
        _array("RS", inf_to_big(rate_scaled)),
        _array("LBW0", inf_to_big(ctrl._lbw)), _array("UBW0", inf_to_big(ctrl._ubw)),
        _array("LBG0", inf_to_big(ctrl._lbg)), _array("UBG0", inf_to_big(ctrl._ubg)),
        _array("IX", ctrl._ix, "int"), _array("IU", ctrl._iu, "int"), _array("IE", ctrl._ie, "int"),
        _array("SHIFT", ctrl._shift_w, "int"), _array("IDX", s.input_index, "int"),
    ])
    defs = f"""#define NW {ctrl._nw}
#define NG {len(ctrl._lbg)}
#define HN {N}
#define M {m}
#define G_RATE0 {-1 if ctrl._g_rate0 is None else int(ctrl._g_rate0)}
#define RTI {int(s.solver == 'rti')}
#define TMAX {c_literal(s.theta_max / ctrl._sx[2])}
#define EMAX {c_literal(s.position_error_max)}
#define DT {c_literal(ctrl.dt)}
#define FEAS_TOL {c_literal(_FEASIBILITY_TOL)}
#define BIG {c_literal(big)}
#define SZ_ARG {max(int(solver.sz_arg()), int(F_named.sz_arg()))}
#define SZ_RES {max(int(solver.sz_res()), int(F_named.sz_res()))}
#define SZ_IW {max(int(solver.sz_iw()), int(F_named.sz_iw()))}
#define SZ_W {max(int(solver.sz_w()), int(F_named.sz_w()))}"""
    source = _SOURCE.replace("@DEFS@", defs).replace("@DATA@", data).replace("NAME", n)
    return {f"{n}_casadi.c": code, f"{n}_casadi.h": header, f"{n}.h": _header(n, ctrl), f"{n}.c": source,
            "README.md": _readme(n, ctrl)}


def _header(n: str, ctrl: Any) -> str:
    return mpc_header(n, ctrl, "nonlinear MPC, casadi SQP", f"""
 * Sample time {ctrl.dt!r} s, horizon {ctrl.settings.horizon}, solver {ctrl.settings.solver}. Not reentrant
 * (static state, casadi's static memory). */""", "solves (with retries), cold retries, LQR fallbacks",
                      ("solves", "retries", "fallbacks"))


def _readme(n: str, ctrl: Any) -> str:

    s = ctrl.settings
    return f"""# {n}: generated C nonlinear MPC

The design's nonlinear MPC (horizon {s.horizon}, sample time **{ctrl.dt:g} s**, inputs {s.inputs}, solver
{s.solver}) as C: `{n}.h`/`{n}.c` (the step: targets, bounds, shifted guess, acceptance, cold retry, LQR
fallback, limits) around casadi {_casadi_version()}'s generated solver and RK4 interval in `{n}_casadi.c`
(static memory, no malloc; math.h, stdarg.h, stdio.h).

Build: `cc -std=c99 -O2 -c {n}.c {n}_casadi.c` and link both (and libm).

`void {n}_step(const {n}_input *in, {n}_output *out)` once per sample: in x (m), x_dot (m/s), theta (rad),
theta_dot (rad/s), speed_command (m/s), rider_lean (rad); out F_T (N), beta (rad), within the limits.
`{n}_reset()` before a run. The only change to casadi's file: its three SQP loop exits set
`{n}_sqp_status` (1 converged, 2 iteration limit, 3 vanishing step), which the step's acceptance reads.
"""


_SOURCE = r"""/* NAME.c -- generated by segctrl export --target c (nonlinear MPC). Do not edit. */
#include <math.h>
#include "NAME.h"
#include "NAME_casadi.h"

@DEFS@

@DATA@

extern int NAME_sqp_status;

static double w_prev[NW], lam_g[NG], lam_x[NW], w0[NW], lbw[NW], ubw[NW], lbg[NG], ubg[NG];
static double w_sol[NW], g_sol[NG], lg_sol[NG], lx_sol[NW], f_sol;
static double x_ref, u_prev[M], rider_lean;
static int first, have_prev, mem;
static long n_solves, n_retries, n_fallbacks;
static const casadi_real *arg[SZ_ARG];
static casadi_real *res[SZ_RES];
static casadi_int iw[SZ_IW];
static casadi_real wk[SZ_W];

static double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }
static int finite(double v) { return v == v && v - v == 0.0; }
static double unbig(double v) { return v >= BIG ? INFINITY : (v <= -BIG ? -INFINITY : v); }

static void reset_solver(void) { have_prev = 0; }

void NAME_reset(void)
{
    int i;
    x_ref = 0.0;
    for (i = 0; i < M; ++i) u_prev[i] = 0.0;
    first = 1;
    n_solves = n_retries = n_fallbacks = 0;
    reset_solver();
}

void NAME_init(void)
{
    mem = nmpc_checkout();
    NAME_rk4_checkout();
    NAME_reset();
}
long NAME_solves(void) { return n_solves; }
long NAME_retries(void) { return n_retries; }
long NAME_fallbacks(void) { return n_fallbacks; }

/* x+ = F(x, u, d) on the scaled state and input: the RK4 interval */
static void interval(const double *x, const double *u, double d, double *xn)
{
    arg[0] = x; arg[1] = u; arg[2] = &d;
    res[0] = xn;
    NAME_rk4(arg, res, iw, wk, 0);
}

static void lqr_stage(const double *x, const double *xs, const double *us, double r, int k, double *u)
{
    double xref[4];
    int i, j;
    for (i = 0; i < 4; ++i) xref[i] = (xs[i] + (i == 0 ? r * DT * k : 0.0)) / SX[i];
    for (i = 0; i < M; ++i) {
        double v = 0.0;
        for (j = 0; j < 4; ++j) v += KB[4 * i + j] * (x[j] - xref[j]);
        u[i] = clip(us[i] / SU[i] - v, -1.0, 1.0);
    }
}

static void initial_guess(const double *x0b, const double *xs, const double *us, double r, double d)
{
    int i, k;
    if (have_prev) {
        double xN[4], uN[M], xn[4];
        for (i = 0; i < NW; ++i) w0[i] = w_prev[SHIFT[i]];
        for (i = 0; i < 4; ++i) xN[i] = w_prev[IX[4 * HN + i]];
        lqr_stage(xN, xs, us, r, HN, uN);
        for (i = 0; i < M; ++i) w0[IU[M * (HN - 1) + i]] = uN[i];
        interval(xN, uN, d, xn);
        for (i = 0; i < 4; ++i) w0[IX[4 * HN + i]] = xn[i];
        for (i = 0; i < 4; ++i) w0[IX[i]] = x0b[i];
        return;
    }
    {
        double x[4], u[M], xn[4];
        for (i = 0; i < NW; ++i) w0[i] = 0.0;
        for (i = 0; i < 4; ++i) x[i] = x0b[i];
        for (k = 0; k < HN; ++k) {
            for (i = 0; i < 4; ++i) w0[IX[4 * k + i]] = x[i];
            lqr_stage(x, xs, us, r, k, u);
            for (i = 0; i < M; ++i) w0[IU[M * k + i]] = u[i];
            interval(x, u, d, xn);
            for (i = 0; i < 4; ++i) x[i] = xn[i];
        }
        for (i = 0; i < 4; ++i) w0[IX[4 * HN + i]] = x[i];
        for (k = 0; k < HN; ++k) {
            double e = fabs(w0[IX[4 * (k + 1) + 2]]) - TMAX;
            w0[IE[k]] = e > 0.0 ? e : 0.0;
        }
    }
}

/* one solve from the current guess: 1 and the driven inputs in u_opt, or 0 (rejected) */
static int solve_once(const double *x0b, const double *xs, const double *us, const double *par, double r,
                      double d, double *u_opt)
{
    int i, ok;
    initial_guess(x0b, xs, us, r, d);
    arg[0] = w0; arg[1] = par; arg[2] = lbw; arg[3] = ubw; arg[4] = lbg; arg[5] = ubg;
    arg[6] = have_prev ? lam_x : 0; arg[7] = have_prev ? lam_g : 0;
    res[0] = w_sol; res[1] = &f_sol; res[2] = g_sol; res[3] = lx_sol; res[4] = lg_sol; res[5] = 0;
    NAME_sqp_status = 0;
    nmpc(arg, res, iw, wk, mem);
    ++n_solves;
    for (i = 0; i < NW; ++i) if (!finite(w_sol[i])) return 0;
    ok = NAME_sqp_status == 1;
    if (RTI && NAME_sqp_status == 2) ok = 1;  /* one SQP step per sample is the method */
    else if (!ok && NAME_sqp_status == 3) {  /* a vanishing step: accepted if it meets the constraints */
        double viol = 0.0;
        for (i = 0; i < NG; ++i) {
            if (lbg[i] - g_sol[i] > viol) viol = lbg[i] - g_sol[i];
            if (g_sol[i] - ubg[i] > viol) viol = g_sol[i] - ubg[i];
        }
        for (i = 0; i < NW; ++i) {
            if (lbw[i] - w_sol[i] > viol) viol = lbw[i] - w_sol[i];
            if (w_sol[i] - ubw[i] > viol) viol = w_sol[i] - ubw[i];
        }
        ok = viol <= FEAS_TOL;
    }
    if (!ok) return 0;
    for (i = 0; i < NW; ++i) { w_prev[i] = w_sol[i]; lam_x[i] = lx_sol[i]; }
    for (i = 0; i < NG; ++i) lam_g[i] = lg_sol[i];
    have_prev = 1;
    for (i = 0; i < M; ++i) u_opt[i] = w_sol[IU[i]] * SU[i];
    return 1;
}

static int solve(const double *y, const double *xs, const double *us, double r, double d, double *u_opt)
{
    double x0b[4], par[4 + 4 + M + 2];
    int i;
    for (i = 0; i < 4; ++i) x0b[i] = y[i] / SX[i];
    for (i = 0; i < NW; ++i) { lbw[i] = unbig(LBW0[i]); ubw[i] = unbig(UBW0[i]); }
    for (i = 0; i < NG; ++i) { lbg[i] = unbig(LBG0[i]); ubg[i] = unbig(UBG0[i]); }
    for (i = 0; i < 4; ++i) { lbw[IX[i]] = x0b[i]; ubw[IX[i]] = x0b[i]; }
    if (G_RATE0 >= 0 && !first)
        for (i = 0; i < M; ++i) {
            lbg[G_RATE0 + i] = u_prev[i] / SU[i] - unbig(RS[i]);
            ubg[G_RATE0 + i] = u_prev[i] / SU[i] + unbig(RS[i]);
        }
    for (i = 0; i < 4; ++i) { par[i] = y[i]; par[4 + i] = xs[i]; }
    for (i = 0; i < M; ++i) par[8 + i] = us[i];
    par[8 + M] = r;
    par[9 + M] = d;
    if (solve_once(x0b, xs, us, par, r, d, u_opt)) return 1;
    if (have_prev && !RTI) {  /* retry once from the cold guess */
        reset_solver();
        ++n_retries;
        return solve_once(x0b, xs, us, par, r, d, u_opt);
    }
    return 0;
}

static void saturate(double *v)
{
    int i;
    for (i = 0; i < M; ++i) {
        if (!first && HAS_RB[i]) v[i] = clip(v[i], u_prev[i] - RB[i], u_prev[i] + RB[i]);
        v[i] = clip(v[i], -UB[i], UB[i]);
    }
}

void NAME_step(const NAME_input *in, NAME_output *out)
{
    double y[4], xs[4], us[M], uo[M], r;
    int i, j;
    y[0] = in->x; y[1] = in->x_dot; y[2] = in->theta; y[3] = in->theta_dot;
    r = finite(in->speed_command) ? in->speed_command : 0.0;
    rider_lean = finite(in->rider_lean) ? in->rider_lean : 0.0;
    for (i = 0; i < 4 + M; ++i) {
        double v = TMAP[2 * i] * r + TMAP[2 * i + 1] * rider_lean;
        if (i < 4) xs[i] = v; else us[i - 4] = v;
    }
    if (!(finite(y[0]) && finite(y[1]) && finite(y[2]) && finite(y[3]))) {
        for (i = 0; i < M; ++i) uo[i] = clip(us[i], -UB[i], UB[i]);
        saturate(uo);
        ++n_fallbacks;
    } else {
        x_ref = clip(x_ref, y[0] - EMAX, y[0] + EMAX);
        xs[0] = x_ref;
        for (i = 0; i < M; ++i) us[i] = clip(us[i], -UB[i], UB[i]);
        int ok = solve(y, xs, us, r, rider_lean, uo);
        for (i = 0; i < M && ok; ++i) if (!finite(uo[i])) ok = 0;
        if (ok) {
            saturate(uo);
        } else {
            ++n_fallbacks;
            reset_solver();
            for (i = 0; i < M; ++i) {
                double v = us[i];
                for (j = 0; j < 4; ++j) v -= K[4 * i + j] * (y[j] - xs[j]);
                uo[i] = v;
            }
            saturate(uo);
        }
    }
    x_ref += r * DT;
    for (i = 0; i < M; ++i) u_prev[i] = uo[i];
    first = 0;
    out->F_T = 0.0;
    out->beta = 0.0;
    for (i = 0; i < M; ++i) {
        if (IDX[i] == 0) out->F_T = uo[i]; else out->beta = uo[i];
    }
}
"""
