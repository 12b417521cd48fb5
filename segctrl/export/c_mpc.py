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

The C is kept in template files (``segctrl/export/templates/mpc_*``): ``mpc_step.c.tmpl`` is the
step both MPCs share (targets, fallback, saturation, output), ``mpc_linear_solver.c.tmpl`` this
MPC's solver around OSQP, ``mpc_header.h.tmpl`` the header of both. Everything the C needs from the
design comes from :meth:`~segctrl.controllers.mpc_linear.LinearMPC.solver_problem`.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from segctrl.controllers.mpc_linear import NO_BOUND
from segctrl.export.c_parts import U_DOCS, U_FIELDS, W_DOCS, W_FIELDS, c_array, c_literal
from segctrl.export.common import ExportError, c_identifier
from segctrl.export.template import render, template_text

__all__ = ["MPC_W_FIELDS", "generate_mpc_c", "mpc_header", "mpc_source"]

MPC_W_FIELDS = (*W_FIELDS, "rider_lean")
MPC_W_DOCS = (*W_DOCS, "measured rider lean (rad), a disturbance the target accounts for")
#: OSQP tolerance and iteration limit of the embedded solver (scaled QP): without polishing, the
#: design's 1e-5 leaves constrained first moves ~0.5 N from the polished optimum the Python
#: controller applies; 1e-9 brings them to the polished solution's own accuracy.
EMBEDDED_EPS = 1e-9
EMBEDDED_MAX_ITER = 50000


def embedded_rho(ctrl: Any) -> float:
    """The fixed ADMM step size of the embedded solver: the median of the step sizes the Python
    solver adapts to over a short constrained run (0.15 rad tilt, 10 steps, on a clone); the
    design's rho if no step solved a QP."""
    probe = ctrl.clone()
    probe.reset()
    rhos = []
    for k in range(10):
        probe.step(np.array([0.0, 0.0, 0.15 * (1 - k / 10), 0.0]), k * probe.dt, 0.0)
        rho = probe.solver_rho()
        if probe.iterations_ and probe.iterations_[-1] > 0 and rho is not None:
            rhos.append(rho)
    return float(np.median(rhos)) if rhos else float(ctrl.settings.rho)


def mpc_source(n: str, what: str, includes: tuple[str, ...], defs: str, data: str, solver: str,
               solver_fields: dict[str, str], step_fields: dict[str, str]) -> str:
    """The step library ``n.c`` of an MPC: the shared skeleton (``mpc_step.c.tmpl``) around its solver.

    Parameters
    ----------
    n : str
        The library's name (the prefix of its types and functions).
    what : str
        What generated it, in the first line's parentheses.
    includes : tuple of str
        The headers it includes, in order (``<math.h>`` or a quoted name).
    defs, data : str
        The ``#define`` lines and the ``static const`` tables of the design.
    solver : str
        The template of the solver part (state, reset, init, counters, solve, ``saturate``).
    solver_fields : dict of str
        Its placeholders' values besides ``name`` and ``saturate``.
    step_fields : dict of str
        The skeleton's MPC-specific parts: ``locals`` (more locals of the step), ``lean`` (the
        variable holding the rider lean), ``solve`` (the lines from the call of the solve to the
        ``if (...) {`` of its success).
    """
    body = render(solver, name=n, saturate=template_text("mpc_saturate.c.tmpl"), **solver_fields)
    lines = "\n".join(f"#include {h}" if h.startswith("<") else f'#include "{h}"' for h in includes)
    return render("mpc_step.c.tmpl", name=n, what=what, includes=lines, defs=defs, data=data, solver=body,
                  **step_fields)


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
    pb = ctrl.solver_problem()
    N, m = int(pb.horizon), int(pb.n_inputs)
    nxv, nuv, nz, nc = pb.n_state_vars, pb.n_input_vars, pb.n_vars, pb.n_constraints
    settings = dict(pb.osqp_settings)
    settings["polishing"] = False  # not in OSQP's embedded code: a tighter tolerance stands in for it
    settings["eps_abs"] = settings["eps_rel"] = EMBEDDED_EPS
    settings["max_iter"] = EMBEDDED_MAX_ITER
    settings["rho"] = embedded_rho(ctrl)
    prob = osqp.OSQP()
    prob.setup(sp.triu(pb.H, format="csc"), np.array(pb.q), pb.A.copy(), np.array(pb.l), np.array(pb.u),
               **settings)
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
    rate_scaled = np.where(np.isfinite(pb.rate_scaled), pb.rate_scaled, NO_BOUND)
    rb = np.asarray(pb.rate_bound, dtype=float)
    data = "\n".join([
        c_array("SX", pb.state_scale), c_array("SU", pb.input_scale), c_array("K", pb.gain),
        c_array("KB", pb.gain_scaled), c_array("AB", pb.A_scaled), c_array("BB", pb.B_scaled),
        c_array("TMAP", pb.target_map), c_array("UB", pb.u_bound),
        c_array("RB", np.where(np.isfinite(rb), rb, 0.0)), c_array("HAS_RB", np.isfinite(rb).astype(int), "int"),
        c_array("RS", rate_scaled), c_array("PLAN_X", pb.plan_x), c_array("PLAN_U", pb.plan_u),
        c_array("PLAN_Y", pb.plan_y), c_array("L0", pb.l), c_array("U0", pb.u),
        c_array("SHIFT_Z", pb.shift_primal, "int"), c_array("SHIFT_Y", pb.shift_dual, "int"),
        c_array("IDX", pb.input_index, "int"),
    ])
    r_rate = pb.rows_rate.start if pb.rows_rate is not None else -1
    defs = "\n".join([
        f"#define NXV {nxv}", f"#define NUV {nuv}", f"#define NZ {nz}", f"#define NC {nc}", f"#define HN {N}",
        f"#define M {m}", f"#define R_UB {pb.rows_input.start}", f"#define R_RATE {r_rate}",
        f"#define R_TLO {pb.rows_theta_lo.start}", f"#define R_THI {pb.rows_theta_hi.start}",
        f"#define HAS_RATE {int(pb.has_rate)}", f"#define SHORTCUT {int(pb.shortcut)}",
        f"#define WARM_SHIFT {int(s.warm_start == 'shift')}",
        f"#define ACCEPT_INACCURATE {int(bool(s.accept_inaccurate))}",
        f"#define TMAX {c_literal(pb.theta_max_scaled)}", f"#define EMAX {c_literal(pb.position_error_max)}",
        f"#define DT {c_literal(pb.dt)}", f"#define BIG {c_literal(NO_BOUND)}",
    ])
    source = mpc_source(n, "linear MPC", (f"{n}.h", "osqp.h", f"{n}_qp_workspace.h"), defs, data,
                        "mpc_linear_solver.c.tmpl", {},
                        {"locals": ", d", "lean": "d", "solve": "        if (solve(y, xs, us, uo)) {\n"})
    files[f"{n}.h"] = _header(n, ctrl)
    files[f"{n}.c"] = source
    files["README.md"] = render("mpc_linear_README.md.tmpl", name=n, horizon=str(s.horizon), dt=f"{ctrl.dt:g}",
                                inputs=str(s.inputs), osqp_version=_osqp_version(), eps=f"{s.eps_abs:g}")
    return files


def _header(n: str, ctrl: Any) -> str:
    notes = (f"\n * Sample time {ctrl.dt!r} s, horizon {ctrl.settings.horizon}. Not reentrant (static state, "
             "OSQP's static workspace). */")
    return mpc_header(n, ctrl, "linear MPC on OSQP's embedded solver", notes,
                      "QP solves (not the shortcut), LQR fallbacks", ("qp_solves", "fallbacks"))


def mpc_header(n: str, ctrl: Any, what: str, notes: str, counters_doc: str, counters: tuple[str, ...]) -> str:
    """The header of a generated MPC step library ``n`` (``mpc_header.h.tmpl``).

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
    fields = "\n".join(f"    double {f};{' ' * (14 - len(f))}/* {d} */"
                       for f, d in zip(MPC_W_FIELDS, MPC_W_DOCS, strict=True))
    outs = "\n".join(f"    double {f};{' ' * (14 - len(f))}/* {d} */" for f, d in zip(U_FIELDS, U_DOCS, strict=True))
    decls = "\n".join(f"long {n}_{c}(void);" for c in counters)
    return render("mpc_header.h.tmpl", name=n, guard=n.upper(), what=what, notes=notes, dt=c_literal(ctrl.dt),
                  fields=fields, outs=outs, counters_doc=counters_doc, decls=decls)


def _osqp_version() -> str:
    import osqp

    return str(getattr(osqp, "__version__", "1.x"))
