"""Sections: the model and its parameters; the linearization and the report's errata."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from segctrl.linearization import REPORT_ERRATA, design_linear_model, errata_table, linearize, upright_closed_form
from segctrl.params import PARAMETER_DOCS
from segctrl.plant.ideal import equilibrium_thrust
from segctrl.report.context import ReportContext
from segctrl.report.document import Preformatted, Section, Table

__all__ = ["linearization_section", "model_section"]

#: The report's open-loop lean (rad) at which both balance thrusts are shown.
BALANCE_BETA = 0.1

EQUATIONS = """\
State s = [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s), input u = [F_T, beta] (N, rad).
Rider angle from the vertical phi = theta + beta; rider COM G at x + Lg sin(phi), Lg cos(phi).

  [ a1            b cos(phi) ] [ x_ddot     ]   [ F_T + b sin(phi) theta_dot^2 ]
  [ b cos(phi)    c          ] [ theta_ddot ] = [ b g sin(phi)                 ]     (report eqs. 1-2)

  a1 = M + Io_w/R^2 + Mu      b = Mu Lg      c = Mu Lg^2 + Ig_u
Linearized at the upright (report eqs. 3-4, section 3.4):
  a1 x_ddot + b theta_ddot = F_T,   c theta_ddot + b x_ddot - b g (theta + beta) = 0"""


def model_section(ctx: ReportContext) -> Section:
    """The transporter: equations of motion, parameters, derived constants."""
    p = ctx.params
    sec = Section("model", "The model and its parameters")
    d = ctx.design
    sec.text(f"Design '{d.name}' from {d.source}" + (f": {d.description}" if d.description else "."))
    if len(ctx.designs) > 1:
        others = ", ".join(f"'{x.name}' ({x.source})" for x in ctx.designs[1:])
        sec.text(f"Further designs compared: {others}. The model sections below use the first "
                 "design's transporter; each controller is designed and evaluated on its own design's.")
    note = ctx.ideal_plant_note("The equations below are")
    if note:
        sec.text(note, kind="note")
    sec.text("A planar wheeled inverted pendulum (the report's section 3.2): the wheel-base rolls "
             "without slip under the thrust F_T; the rider-handlebar pivots about the axle, leaning "
             "beta on top of the pitch theta. The nonlinear plant solves the 2x2 mass matrix without "
             "small-angle forms.")
    sec.add(Preformatted(EQUATIONS))
    values = p.to_dict()
    rows = [[name, sym, values[name], unit, meaning] for name, (sym, unit, meaning) in PARAMETER_DOCS.items()]
    sec.add(Table(["parameter", "symbol", "value", "unit", "meaning"], rows,
                  caption="Transporter parameters (report Figure 12 unless the design overrides them)",
                  fmt="{:.6g}"))

    f_lin = float(equilibrium_thrust(BALANCE_BETA, p, linear=True))
    f_non = float(equilibrium_thrust(BALANCE_BETA, p, linear=False))
    derived = [
        ["a1 = M + Io_w/R^2 + Mu", p.a1, "kg", "effective translational mass"],
        ["b = Mu Lg", p.coupling, "kg m", "rider coupling"],
        ["c = Mu Lg^2 + Ig_u", p.pitch_inertia, "kg m^2", "rider inertia about the axle"],
        ["E = Mu Lg g", p.gravity_torque, "N m/rad", "gravity torque per radian"],
        ["det = a1 c - b^2", p.mass_matrix_det, "kg^2 m^2", "upright mass-matrix determinant"],
        [f"F* = a1 g beta, beta = {BALANCE_BETA:g} rad", f"{f_lin:.5f}", "N",
         "balance thrust of the linear model (section 3.4: Table 2, sensitivity law)"],
        [f"F* = a1 g tan(beta), beta = {BALANCE_BETA:g} rad", f"{f_non:.5f}", "N",
         "balance thrust of the nonlinear plant (closed-loop runs, Monte Carlo)"],
    ]
    sec.add(Table(["derived constant", "value", "unit", "meaning"], derived,
                  caption="Derived constants (computed from the parameters)", fmt="{:.6g}"))
    sec.summary["parameters"] = values
    sec.summary["derived"] = {"a1": p.a1, "coupling": p.coupling, "pitch_inertia": p.pitch_inertia,
                              "gravity_torque": p.gravity_torque, "mass_matrix_det": p.mass_matrix_det,
                              "balance_thrust_linear": f_lin, "balance_thrust_nonlinear": f_non,
                              "balance_beta": BALANCE_BETA}
    return sec


def _matrix_table(name: str, m: np.ndarray, rows: tuple[str, ...], cols: tuple[str, ...], caption: str) -> Table:
    return Table([name, *cols], [[r, *map(float, m[i])] for i, r in enumerate(rows)], caption=caption,
                 fmt="{:.6g}")


def linearization_section(ctx: ReportContext) -> Section:
    """A and B at the upright (casadi AD), cross-checked with the closed form; errata."""
    p = ctx.params
    lin = linearize(p)
    closed = upright_closed_form(p)
    sec = Section("linearization", "The linearization and the report's errata")
    note = ctx.ideal_plant_note("This linearization is that of")
    if note:
        sec.text(note, kind="note")
        model = design_linear_model(replace(ctx.design, sections={**ctx.design.sections, "plant": ctx.plant_spec}))
        if model.A.shape == (4, 4) and not np.allclose(model.A, closed.A, rtol=0.0, atol=1e-12):
            sec.summary["design_model"] = {"plant": ctx.plant_type, "A": model.A.tolist(), "B": model.B.tolist()}
            sec.add(_matrix_table("A", model.A, model.state_names, model.state_names,
                                  f"A of the {ctx.plant_type} plant's design model (its own equations linearized "
                                  "at the upright rest state)"))
            sec.add(_matrix_table("B", model.B, model.state_names, model.input_names,
                                  f"B of the {ctx.plant_type} plant's design model"))
    dev = float(max(np.max(np.abs(lin.A - closed.A)), np.max(np.abs(lin.B - closed.B))))
    sec.text("x' = A x + B u at the upright rest point, from casadi's automatic differentiation of the "
             f"nonlinear plant; the closed form of eqs. (3)-(4) agrees to {dev:.1e} (max abs difference).")
    sec.add(_matrix_table("A", lin.A, lin.state_names, lin.state_names,
                          "A: row i is the derivative of state i, column j the state it depends on"))
    sec.add(_matrix_table("B", lin.B, lin.state_names, lin.input_names, "B: columns F_T (per N) and beta (per rad)"))
    errata = errata_table(p)
    why = {e["entry"].split(" ")[0]: e for e in REPORT_ERRATA}
    rows = []
    for e in errata:
        key = f"{e['matrix']}[{e['row']},{e['col']}]"
        known = why.get(key, {})
        rows.append([key, known.get("printed", ""), e["printed"], known.get("correct", ""), e["correct"],
                     known.get("why", "")])
    sec.add(Table(["entry (0-based)", "printed", "printed value", "correct", "correct value", "why"], rows,
                  caption=f"Errata of the report's printed state-space matrix (section 3.3): {len(rows)} entries "
                          "differ from eqs. (3)-(4) and the AD Jacobian", fmt="{:+.6g}"))
    sec.summary.update({"A": lin.A.tolist(), "B": lin.B.tolist(), "closed_form_max_abs_diff": dev,
                        "errata": [{"entry": r[0], "printed": r[2], "correct": r[4]} for r in rows]})
    return sec
