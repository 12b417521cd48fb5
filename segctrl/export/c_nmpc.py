r"""C code for the nonlinear MPC: casadi's generated SQP (sqpmethod + qrqp) inside the same step API.

The reference export, ``segctrl export --target c --mpc-solver casadi`` (the default is segctrl's own
SQP, :mod:`segctrl.export.c_nmpc_own`); ``segctrl sil --mpc-solver casadi`` holds it to the Python step
on casadi's SQP.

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

The step is the skeleton the linear MPC's C shares (``segctrl/export/templates/mpc_step.c.tmpl``)
around this MPC's solver part (``mpc_nonlinear_solver.c.tmpl``); everything the C needs from the
design comes from :meth:`~segctrl.controllers.mpc_nonlinear.NonlinearMPC.solver_problem`.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from segctrl.export.c_mpc import mpc_header, mpc_source
from segctrl.export.c_parts import c_array, c_literal
from segctrl.export.common import ExportError, c_identifier, check_no_time_limit
from segctrl.export.template import render

__all__ = ["generate_nmpc_c"]

#: The loop exits of casadi's generated sqpmethod, and the status each sets (1 converged, 2 the
#: iteration limit, 3 a vanishing step).
_EXITS = (
    (r"if \(iter_count >= 0 && pr_inf < [^;]*?\) break;", 1),
    (r"if \(iter_count >= \d+\) break;", 2),
    (r"if \(iter_count >= 1 && iter_count >= 0 && dx_norminf <= [^;]*?\) break;", 3),
)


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
    check_no_time_limit(ctrl)
    n = c_identifier(name)
    pb = ctrl.solver_problem()
    solver, F = pb.solver, pb.interval
    # the interval under the library's own name (the solver keeps casadi's name "nmpc" inside its file)
    xb, ub, d = ca.SX.sym("x", 4), ca.SX.sym("u", pb.n_inputs), ca.SX.sym("d")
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
    N, m = int(pb.horizon), int(pb.n_inputs)
    rb = np.asarray(pb.rate_bound, dtype=float)
    big = 1e300  # "no bound" in the tables below: written as INFINITY by the step

    def inf_to_big(v: Any) -> Any:
        a = np.asarray(v, dtype=float)
        return np.where(np.isposinf(a), big, np.where(np.isneginf(a), -big, a))

    data = "\n".join([
        c_array("SX", pb.state_scale), c_array("SU", pb.input_scale), c_array("K", pb.gain),
        c_array("KB", pb.gain_scaled), c_array("TMAP", pb.target_map), c_array("UB", pb.u_bound),
        c_array("RB", np.where(np.isfinite(rb), rb, 0.0)), c_array("HAS_RB", np.isfinite(rb).astype(int), "int"),
        c_array("RS", inf_to_big(pb.rate_scaled)),
        c_array("LBW0", inf_to_big(pb.lbw)), c_array("UBW0", inf_to_big(pb.ubw)),
        c_array("LBG0", inf_to_big(pb.lbg)), c_array("UBG0", inf_to_big(pb.ubg)),
        c_array("IX", pb.ix, "int"), c_array("IU", pb.iu, "int"), c_array("IE", pb.ie, "int"),
        c_array("SHIFT", pb.shift, "int"), c_array("IDX", pb.input_index, "int"),
    ])
    defs = "\n".join([
        f"#define NW {pb.n_vars}", f"#define NG {pb.n_constraints}", f"#define HN {N}", f"#define M {m}",
        f"#define G_RATE0 {-1 if pb.g_rate0 is None else int(pb.g_rate0)}",
        f"#define RTI {int(pb.solver_name == 'rti')}", f"#define TMAX {c_literal(pb.theta_max_scaled)}",
        f"#define EMAX {c_literal(pb.position_error_max)}", f"#define DT {c_literal(pb.dt)}",
        f"#define FEAS_TOL {c_literal(pb.feasibility_tol)}", f"#define BIG {c_literal(big)}",
        f"#define SZ_ARG {max(int(solver.sz_arg()), int(F_named.sz_arg()))}",
        f"#define SZ_RES {max(int(solver.sz_res()), int(F_named.sz_res()))}",
        f"#define SZ_IW {max(int(solver.sz_iw()), int(F_named.sz_iw()))}",
        f"#define SZ_W {max(int(solver.sz_w()), int(F_named.sz_w()))}",
    ])
    solve = ("        int ok = solve(y, xs, us, r, rider_lean, uo);\n"
             "        for (i = 0; i < M && ok; ++i) if (!finite(uo[i])) ok = 0;\n"
             "        if (ok) {\n")
    source = mpc_source(n, "nonlinear MPC", ("<math.h>", f"{n}.h", f"{n}_casadi.h"), defs, data,
                        "mpc_nonlinear_solver.c.tmpl", {}, {"locals": "", "lean": "rider_lean", "solve": solve})
    return {f"{n}_casadi.c": code, f"{n}_casadi.h": header, f"{n}.h": _header(n, ctrl), f"{n}.c": source,
            "README.md": _readme(n, ctrl)}


def _header(n: str, ctrl: Any) -> str:
    return mpc_header(n, ctrl, "nonlinear MPC, casadi SQP", f"""
 * Sample time {ctrl.dt!r} s, horizon {ctrl.settings.horizon}, solver {ctrl.settings.solver}. Not reentrant
 * (static state, casadi's static memory). */""", "solves (with retries), cold retries, LQR fallbacks",
                      ("solves", "retries", "fallbacks"))


def _readme(n: str, ctrl: Any) -> str:
    s = ctrl.settings
    return render("mpc_nonlinear_README.md.tmpl", name=n, horizon=str(s.horizon), dt=f"{ctrl.dt:g}",
                  inputs=str(s.inputs), solver=str(s.solver), casadi_version=_casadi_version())
