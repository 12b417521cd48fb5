r"""C code for the linear MPC: OSQP 1.x's embedded solver (``prob.codegen``) inside the same step API.

The step is :meth:`segctrl.controllers.mpc_common.MPCBase.step` with
:meth:`segctrl.controllers.mpc_linear.LinearMPC._solve`, written in C around OSQP's generated
solver (embedded mode 2; per step only the bounds change, and the step size as it adapts):

1. the steady-state target from the speed command and the measured rider lean (the target
   map), the moving position reference clipped to ``y0 +- position_error_max``;
2. the unconstrained shortcut: the LQR plan over the horizon, taken when it meets every
   constraint (then it is the QP's optimum);
3. else the bound vectors, the warm start shifted one sample ahead (the last stage from the
   LQR law, the multipliers moved block by block), ``osqp_solve``;
4. a failed solve falls back to the saturated LQR input and forgets the warm start;
5. the rate limit from the last applied input (none at the first sample) and the magnitude
   limits.

The solver decides as the Python controller's OSQP does: the design's settings (eps_abs, eps_rel,
max_iter, rho at reset, the step size adapted every ``adaptive_rho_interval`` iterations), in
OSQP's embedded mode 2, which refactors the KKT system when the step size adapts or a bound
changes a constraint's type, as the library does (mode 1 keeps the setup's factorization: a fixed
step size, which, solved to 1e-9 in 50,000 iterations in place of polishing, fell back to the LQR
on 16 of 300 random states where Python fell back on 4).
``NAME_reset`` sets the step size back to the design's, as the Python controller's new solver at
reset has it.

What differs, by construction: OSQP's embedded code has no solution polishing. A solved QP is
instead continued from where it stopped through the tolerances of
:meth:`~segctrl.controllers.mpc_linear.LinearMPC.refine_tolerances` (1e-7, then 1e-9: the
continuations the Python controller makes where its polish fails), and the step size is then
set back to the one the first solve ended with (the Python controller sets it back after its
continuations too), so the next solve starts alike; the fallback decision is the first solve's
in both. The applied inputs differ by the continued iterate's distance from the polished optimum
(~1e-4 N); ``segctrl sil`` states it, on its scenarios and on a battery of random states.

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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from segctrl.controllers.mpc_linear import NO_BOUND
from segctrl.export.c_parts import U_DOCS, U_FIELDS, W_DOCS, W_FIELDS, c_array, c_literal
from segctrl.export.common import ExportError, c_identifier
from segctrl.export.template import render, template_text

__all__ = ["MPC_W_FIELDS", "generate_mpc_c", "mpc_header", "mpc_source", "readme_tolerances"]

MPC_W_FIELDS = (*W_FIELDS, "rider_lean")
MPC_W_DOCS = (*W_DOCS, "measured rider lean (rad), a disturbance the target accounts for")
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
    settings["polishing"] = False  # not in OSQP's embedded code: the continuations stand in for it
    (eps_a, iter_a), (eps_b, iter_b) = ctrl.refine_tolerances()
    prob = osqp.OSQP()
    prob.setup(sp.triu(pb.H, format="csc"), np.array(pb.q), pb.A.copy(), np.array(pb.l), np.array(pb.u),
               **settings)
    tmp = Path(tempfile.mkdtemp(prefix="segctrl-osqp-"))
    try:
        prob.codegen(str(tmp / "osqp"), prefix=f"{n}_qp_", parameters="matrices", force_rewrite=True,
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
        f"#define RHO0 {c_literal(settings['rho'])}", f"#define REFINE_EPS_A {c_literal(eps_a)}",
        f"#define REFINE_ITER_A {iter_a}", f"#define REFINE_EPS_B {c_literal(eps_b)}",
        f"#define REFINE_ITER_B {iter_b}",
    ])
    source = mpc_source(n, "linear MPC", (f"{n}.h", "osqp.h", f"{n}_qp_workspace.h"), defs, data,
                        "mpc_linear_solver.c.tmpl", {},
                        {"locals": ", d", "lean": "d", "solve": "        if (solve(y, xs, us, uo)) {\n"})
    files[f"{n}.h"] = _header(n, ctrl)
    files[f"{n}.c"] = source
    files["README.md"] = render("mpc_linear_README.md.tmpl", name=n, horizon=str(s.horizon), dt=f"{ctrl.dt:g}",
                                inputs=str(s.inputs), osqp_version=_osqp_version(),
                                **readme_tolerances(settings, ctrl.refine_tolerances()))
    return files


def readme_tolerances(settings: Mapping[str, Any],
                      refine: tuple[tuple[float, int], tuple[float, int]]) -> dict[str, str]:
    """The generated solver's tolerances and limits as the README states them (its placeholders).

    Parameters
    ----------
    settings : Mapping
        The OSQP settings the solver is generated with (the design's, polishing off).
    refine : tuple
        The continuations of a solved QP, ((eps, max_iter), (eps, max_iter)) (scaled QP), from
        :meth:`~segctrl.controllers.mpc_linear.LinearMPC.refine_tolerances`.
    """
    (eps_a, iter_a), (eps_b, iter_b) = refine
    return {"eps_abs": f"{settings['eps_abs']:g}", "eps_rel": f"{settings['eps_rel']:g}",
            "max_iter": str(int(settings["max_iter"])), "rho": f"{settings['rho']:g}",
            "rho_interval": str(int(settings["adaptive_rho_interval"])), "eps_a": f"{eps_a:g}",
            "iter_a": str(iter_a), "eps_b": f"{eps_b:g}", "iter_b": str(iter_b),
            "iter_total": str(int(settings["max_iter"]) + iter_a + iter_b)}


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
