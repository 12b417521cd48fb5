r"""C code for the linear MPC: OSQP 1.x's embedded solver (``prob.codegen``) inside the same step API.

The step is :meth:`segctrl.controllers.mpc_common.MPCBase.step` with
:meth:`segctrl.controllers.mpc_linear.LinearMPC._solve`, written in C around OSQP's generated
solver (embedded mode 1: the QP matrices are fixed, per step only the bounds change):

1. the steady-state target from the speed command and the measured rider lean (the target
   map), the moving position reference clipped to ``y0 +- position_error_max``;
2. the unconstrained shortcut: the LQR plan over the horizon, taken when it meets every
   constraint (then it is the QP's optimum);
3. else the bound vectors, the warm start shifted one sample ahead (the last stage from the
   LQR law, the multipliers moved block by block), ``osqp_solve``;
4. a failed solve falls back to the saturated LQR input and forgets the warm start;
5. the rate limit from the last applied input (none at the first sample) and the magnitude
   limits.

What differs from the Python controller, by construction: OSQP's embedded solver has no
solution polishing and keeps its step size rho fixed (adapting rho needs a new factorization,
which embedded mode 1 does not have), so a constrained step stops at the tolerance eps_abs =
eps_rel of the design (scaled QP) instead of being polished; the unconstrained steps are
exact in both. ``segctrl sil`` states the input difference this gives.

Double precision only. The generated OSQP sources (folder ``osqp/``) are OSQP's own; the
wrapper ``NAME.c`` compiles with the strict flags, OSQP's files with ``-std=c99 -O2``.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from segctrl.export.c_linear import U_DOCS, U_FIELDS, W_DOCS, W_FIELDS, c_literal
from segctrl.export.common import ExportError, c_identifier

__all__ = ["MPC_W_FIELDS", "generate_mpc_c"]

MPC_W_FIELDS = (*W_FIELDS, "rider_lean")
MPC_W_DOCS = (*W_DOCS, "measured rider lean (rad), a disturbance the target accounts for")
_BIG = 1e30  # OSQP's "no bound" in the Python controller
#: OSQP tolerance and iteration limit of the embedded solver (scaled QP): without polishing, the
#: design's 1e-5 leaves constrained first moves ~0.5 N from the polished optimum the Python
#: controller applies; 1e-9 brings them to the polished solution's own accuracy.
EMBEDDED_EPS = 1e-9
EMBEDDED_MAX_ITER = 50000


def _array(name: str, values: Any, ctype: str = "double") -> str:
    flat = np.asarray(values).ravel()
    if flat.size == 0:
        return f"/* {name}: empty */"
    if ctype == "double":
        items = [c_literal(v) for v in flat.astype(float)]
    else:
        items = [str(int(v)) for v in flat]
    body = ",\n    ".join(", ".join(items[i:i + 6]) for i in range(0, len(items), 6))
    return f"static const {ctype} {name}[{flat.size}] = {{\n    {body}\n}};"


def embedded_rho(ctrl: Any) -> float:
    """The fixed ADMM step size of the embedded solver: the median of the step sizes the Python
    solver adapts to over a short constrained run (0.15 rad tilt, 10 steps, on a clone); the
    design's rho if no step solved a QP."""
    probe = ctrl.clone()
    probe.reset()
    rhos = []
    for k in range(10):
        probe.step(np.array([0.0, 0.0, 0.15 * (1 - k / 10), 0.0]), k * probe.dt, 0.0)
        ext = getattr(probe, "_ext", None)
        if probe.iterations_ and probe.iterations_[-1] > 0 and ext is not None:
            rhos.append(float(ext.info.rho_estimate))
    return float(np.median(rhos)) if rhos else float(ctrl.settings.rho)


def generate_mpc_c(ctrl: Any, name: str, *, precision: str = "double") -> dict[str, str]:
    """The C library of a :class:`~segctrl.controllers.mpc_linear.LinearMPC`: ``{relative path: text}``.

    The OSQP files come from ``OSQP.codegen`` into the folder ``osqp/``.

    Raises
    ------
    ExportError
        Single precision, or a setting the C step does not implement (a time limit).
    """
    import osqp
    import scipy.sparse as sp

    if precision != "double":
        raise ExportError("the linear MPC is exported in double precision only (OSQP's float build would change "
                          "its tolerances); use --precision double")
    s = ctrl.settings
    if s.time_limit_s > 0:
        raise ExportError(f"time_limit = {s.time_limit_s} s: the C step has no wall-clock limit; remove it")
    n = c_identifier(name)
    N, m = int(s.horizon), int(s.n_inputs)
    nxv, nuv, nz = ctrl._nxv, ctrl._nuv, ctrl._nz
    nc = int(ctrl._Acon.shape[0])
    settings = dict(ctrl._osqp_settings)
    settings["polishing"] = False  # not in OSQP's embedded code: a tighter tolerance stands in for it
    settings["eps_abs"] = settings["eps_rel"] = EMBEDDED_EPS
    settings["max_iter"] = EMBEDDED_MAX_ITER
    settings["rho"] = embedded_rho(ctrl)
    prob = osqp.OSQP()
    prob.setup(sp.triu(ctrl._H, format="csc"), ctrl._q, ctrl._Acon, ctrl._l.copy(), ctrl._u.copy(), **settings)
    tmp = Path(tempfile.mkdtemp(prefix="segctrl-osqp-"))
    try:
        prob.codegen(str(tmp / "osqp"), prefix=f"{n}_qp_", parameters="vectors", force_rewrite=True,
                     include_codegen_src=True, compile=False)
        files: dict[str, str] = {}
        for path in sorted((tmp / "osqp").rglob("*")):
            rel = path.relative_to(tmp)
            if path.is_file() and (path.suffix in (".c", ".h")) and path.name not in ("emosqp.c",):
                files[str(rel)] = path.read_text(encoding="utf-8")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    mdl = ctrl.model_
    rate_scaled = np.where(np.isfinite(ctrl._rate_scaled), ctrl._rate_scaled, _BIG)
    rb = np.asarray(mdl.rate_bound, dtype=float)
    data = "\n".join([
        _array("SX", ctrl._sx), _array("SU", ctrl._su), _array("K", ctrl.K_), _array("KB", ctrl._Kb),
        _array("AB", ctrl._Ab), _array("BB", ctrl._Bb), _array("TMAP", mdl.target_map),
        _array("UB", mdl.u_bound), _array("RB", np.where(np.isfinite(rb), rb, 0.0)),
        _array("HAS_RB", np.isfinite(rb).astype(int), "int"), _array("RS", rate_scaled),
        _array("PLAN_X", ctrl._plan_x), _array("PLAN_U", ctrl._plan_u), _array("PLAN_Y", ctrl._plan_y),
        _array("L0", ctrl._l), _array("U0", ctrl._u),
        _array("SHIFT_Z", ctrl._shift_z, "int"), _array("SHIFT_Y", ctrl._shift_dual(np.arange(nc, dtype=float))
                                                       .astype(int), "int"),
        _array("IDX", s.input_index, "int"),
    ])
    r_rate = ctrl._r_rate.start if ctrl._has_rate else -1
    defs = f"""#define NXV {nxv}
#define NUV {nuv}
#define NZ {nz}
#define NC {nc}
#define HN {N}
#define M {m}
#define R_UB {ctrl._r_ubound.start}
#define R_RATE {r_rate}
#define R_TLO {ctrl._r_theta_lo.start}
#define R_THI {ctrl._r_theta_hi.start}
#define HAS_RATE {int(ctrl._has_rate)}
#define SHORTCUT {int(ctrl._shortcut)}
#define WARM_SHIFT {int(s.warm_start == 'shift')}
#define ACCEPT_INACCURATE {int(bool(s.accept_inaccurate))}
#define TMAX {c_literal(ctrl._tmax_scaled)}
#define EMAX {c_literal(s.position_error_max)}
#define DT {c_literal(ctrl.dt)}
#define BIG {c_literal(_BIG)}"""
    header = _header(n, ctrl)
    source = _SOURCE.replace("@DEFS@", defs).replace("@DATA@", data).replace("NAME", n)
    files[f"{n}.h"] = header
    files[f"{n}.c"] = source
    files["README.md"] = _readme(n, ctrl)
    return files


def _header(n: str, ctrl: Any) -> str:
    notes = (f"\n * Sample time {ctrl.dt!r} s, horizon {ctrl.settings.horizon}. Not reentrant (static state, "
             "OSQP's static workspace). */")
    return mpc_header(n, ctrl, "linear MPC on OSQP's embedded solver", notes,
                      "QP solves (not the shortcut), LQR fallbacks", ("qp_solves", "fallbacks"))


def mpc_header(n: str, ctrl: Any, what: str, notes: str, counters_doc: str, counters: tuple[str, ...]) -> str:
    """The header of a generated MPC step library ``n``.

    Parameters
    ----------
    n : str
        The library's name (the prefix of its types and functions).
    ctrl : MPCBase
        The controller (its sample time, s).
    what : str
        What generated it, in the first line's parentheses.
    notes : str
        The rest of the opening comment, from its first line break to its ``*/``.
    counters_doc, counters : str, tuple of str
        What the run counters count, and their names (``long <n>_<counter>(void)``).
    """
    N = n.upper()
    fields = "\n".join(f"    double {f};{' ' * (14 - len(f))}/* {d} */"
                       for f, d in zip(MPC_W_FIELDS, MPC_W_DOCS, strict=True))
    outs = "\n".join(f"    double {f};{' ' * (14 - len(f))}/* {d} */" for f, d in zip(U_FIELDS, U_DOCS, strict=True))
    decls = "\n".join(f"long {n}_{c}(void);" for c in counters)
    return f"""/* {n}.h -- generated by segctrl export --target c ({what}). Do not edit.{notes}
#ifndef {N}_H
#define {N}_H

#ifdef __cplusplus
extern "C" {{
#endif

typedef double {n}_real;
#define {N}_DT {c_literal(ctrl.dt)}   /* sample time (s) */

typedef struct {{
{fields}
}} {n}_input;

typedef struct {{
{outs}
}} {n}_output;

void {n}_init(void);
void {n}_reset(void);
void {n}_step(const {n}_input *in, {n}_output *out);
/* Counters since the last reset: {counters_doc}. */
{decls}

#ifdef __cplusplus
}}
#endif

#endif /* {N}_H */
"""


def _readme(n: str, ctrl: Any) -> str:
    s = ctrl.settings
    return f"""# {n}: generated C linear MPC

The design's linear MPC (horizon {s.horizon}, sample time **{ctrl.dt:g} s**, inputs {s.inputs}) as C:
`{n}.h`/`{n}.c` (the step: targets, LQR shortcut, bounds, warm start, fallback, limits) around OSQP
{_osqp_version()}'s generated embedded solver in `osqp/` (static workspace, no dynamic memory).

Build: `cc -std=c99 -O2 -Iosqp -Iosqp/inc/public -Iosqp/inc/private {n}.c osqp/{n}_qp_workspace.c osqp/src/*.c`

`void {n}_step(const {n}_input *in, {n}_output *out)` once per sample: in x (m), x_dot (m/s), theta (rad),
theta_dot (rad/s), speed_command (m/s), rider_lean (rad); out F_T (N), beta (rad), within the limits.
`{n}_reset()` before a run. Differences from the Python controller: no solution polishing and a fixed
ADMM step size in OSQP's embedded code, so constrained steps stop at eps = {s.eps_abs:g} (scaled QP).
"""


def _osqp_version() -> str:
    import osqp

    return str(getattr(osqp, "__version__", "1.x"))


_SOURCE = r"""/* NAME.c -- generated by segctrl export --target c (linear MPC). Do not edit. */
#include "NAME.h"
#include "osqp.h"
#include "NAME_qp_workspace.h"

@DEFS@

@DATA@

static double l[NC], u[NC], zp[NZ], yp[NC], xw[NZ], y0w[NC], duw[NUV];
static double x_ref, u_prev[M];
static int first, have_plan;
static long n_solves, n_fallbacks;

static double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }
static double absval(double v) { return v < 0 ? -v : v; }
static int finite(double v) { return v == v && v - v == 0.0; }

static void reset_solver(void)
{
    int i;
    have_plan = 0;
    for (i = 0; i < NZ; ++i) xw[i] = 0.0;
    for (i = 0; i < NC; ++i) y0w[i] = 0.0;
    osqp_warm_start(&NAME_qp_solver, xw, y0w);
}

void NAME_reset(void)
{
    int i;
    x_ref = 0.0;
    for (i = 0; i < M; ++i) u_prev[i] = 0.0;
    for (i = 0; i < NC; ++i) { l[i] = L0[i]; u[i] = U0[i]; }
    first = 1;
    n_solves = 0;
    n_fallbacks = 0;
    reset_solver();
}

void NAME_init(void) { NAME_reset(); }
long NAME_qp_solves(void) { return n_solves; }
long NAME_fallbacks(void) { return n_fallbacks; }

static void saturate(double *v)
{
    int i;
    for (i = 0; i < M; ++i) {
        if (!first && HAS_RB[i]) v[i] = clip(v[i], u_prev[i] - RB[i], u_prev[i] + RB[i]);
        v[i] = clip(v[i], -UB[i], UB[i]);
    }
}

/* returns 1 and the input in u_opt, or 0 when the solve failed */
static int solve(const double *y, const double *xs, const double *us, double *u_opt)
{
    double dx0[4], usb[M], ths;
    int i, j, k;
    for (i = 0; i < 4; ++i) dx0[i] = (y[i] - xs[i]) / SX[i];
    for (i = 0; i < M; ++i) usb[i] = us[i] / SU[i];
    if (SHORTCUT) {
        int ok = 1;
        for (k = 0; k < NUV; ++k)
            duw[k] = PLAN_U[4 * k] * dx0[0] + PLAN_U[4 * k + 1] * dx0[1] + PLAN_U[4 * k + 2] * dx0[2]
                          + PLAN_U[4 * k + 3] * dx0[3];
        for (k = 0; k < HN && ok; ++k)
            for (i = 0; i < M; ++i)
                if (absval(usb[i] + duw[k * M + i]) > 1.0) ok = 0;
        if (ok && HAS_RATE) {
            for (k = 1; k < HN && ok; ++k)
                for (i = 0; i < M; ++i)
                    if (absval(duw[k * M + i] - duw[(k - 1) * M + i]) > RS[i]) ok = 0;
            if (ok && !first)
                for (i = 0; i < M; ++i)
                    if (absval(duw[i] - (u_prev[i] - us[i]) / SU[i]) > RS[i]) ok = 0;
        }
        if (ok) {
            for (k = 0; k < NXV; ++k)
                xw[k] = PLAN_X[4 * k] * dx0[0] + PLAN_X[4 * k + 1] * dx0[1] + PLAN_X[4 * k + 2] * dx0[2]
                        + PLAN_X[4 * k + 3] * dx0[3];
            for (k = 1; k <= HN && ok; ++k)
                if (absval(xw[4 * k + 2] + xs[2] / SX[2]) > TMAX) ok = 0;
        }
        if (ok) {
            for (k = 0; k < NXV; ++k) zp[k] = xw[k];
            for (k = 0; k < NUV; ++k) zp[NXV + k] = duw[k];
            for (k = NXV + NUV; k < NZ; ++k) zp[k] = 0.0;
            if (WARM_SHIFT) {
                for (k = 0; k < NC; ++k) y0w[k] = 0.0;
                for (k = 0; k < NXV; ++k)
                    y0w[k] = PLAN_Y[4 * k] * dx0[0] + PLAN_Y[4 * k + 1] * dx0[1] + PLAN_Y[4 * k + 2] * dx0[2]
                             + PLAN_Y[4 * k + 3] * dx0[3];
                for (k = 0; k < NC; ++k) yp[k] = y0w[SHIFT_Y[k]];
            }
            have_plan = 1;
            for (i = 0; i < M; ++i) u_opt[i] = us[i] + zp[NXV + i] * SU[i];
            return 1;
        }
    }
    /* the bound vectors */
    for (i = 0; i < 4; ++i) { l[i] = -dx0[i]; u[i] = -dx0[i]; }
    for (k = 0; k < HN; ++k)
        for (i = 0; i < M; ++i) { l[R_UB + k * M + i] = -1.0 - usb[i]; u[R_UB + k * M + i] = 1.0 - usb[i]; }
    if (HAS_RATE) {
        for (i = 0; i < M; ++i) {
            if (first) { l[R_RATE + i] = -BIG; u[R_RATE + i] = BIG; }
            else {
                double dprev = (u_prev[i] - us[i]) / SU[i];
                l[R_RATE + i] = dprev - RS[i];
                u[R_RATE + i] = dprev + RS[i];
            }
        }
    }
    ths = xs[2] / SX[2];
    for (k = 0; k < HN; ++k) { l[R_TLO + k] = -TMAX - ths; u[R_THI + k] = TMAX - ths; }
    osqp_update_data_vec(&NAME_qp_solver, OSQP_NULL, l, u);
    if (WARM_SHIFT && have_plan) {
        /* the last plan one sample ahead, its new last stage from the LQR law */
        double xN[4], uN[M];
        for (k = 0; k < NZ; ++k) xw[k] = zp[SHIFT_Z[k]];
        for (i = 0; i < 4; ++i) xN[i] = zp[NXV - 4 + i];
        for (i = 0; i < M; ++i) {
            uN[i] = 0.0;
            for (j = 0; j < 4; ++j) uN[i] -= KB[4 * i + j] * xN[j];
        }
        for (i = 0; i < 4; ++i) {
            double v = 0.0;
            for (j = 0; j < 4; ++j) v += AB[4 * i + j] * xN[j];
            for (j = 0; j < M; ++j) v += BB[M * i + j] * uN[j];
            xw[NXV - 4 + i] = v;
        }
        for (i = 0; i < M; ++i) xw[NXV + NUV - M + i] = uN[i];
        for (i = 0; i < 4; ++i) xw[i] = -l[i];
        osqp_warm_start(&NAME_qp_solver, xw, yp);
    }
    osqp_solve(&NAME_qp_solver);
    ++n_solves;
    {
        OSQPInt status = NAME_qp_solver.info->status_val;
        const OSQPFloat *x = NAME_qp_solver.solution->x, *yy = NAME_qp_solver.solution->y;
        if (!(status == OSQP_SOLVED || (status == OSQP_SOLVED_INACCURATE && ACCEPT_INACCURATE))) return 0;
        for (k = 0; k < NZ; ++k) zp[k] = x[k];
        if (WARM_SHIFT) for (k = 0; k < NC; ++k) yp[k] = yy[SHIFT_Y[k]];
        have_plan = 1;
        for (i = 0; i < M; ++i) {
            u_opt[i] = us[i] + zp[NXV + i] * SU[i];
            if (!finite(u_opt[i])) return 0;
        }
    }
    return 1;
}

void NAME_step(const NAME_input *in, NAME_output *out)
{
    double y[4], xs[4], us[M], uo[M], r, d;
    int i, j;
    y[0] = in->x; y[1] = in->x_dot; y[2] = in->theta; y[3] = in->theta_dot;
    r = finite(in->speed_command) ? in->speed_command : 0.0;
    d = finite(in->rider_lean) ? in->rider_lean : 0.0;
    for (i = 0; i < 4 + M; ++i) {
        double v = TMAP[2 * i] * r + TMAP[2 * i + 1] * d;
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
        if (solve(y, xs, us, uo)) {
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
