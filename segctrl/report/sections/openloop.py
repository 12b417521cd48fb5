"""Sections: open-loop poles and structure; Table 2; the thrust-sensitivity law."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from segctrl.analysis import controllability, modes, observability, sensitivity_law, transporter_transfers, tune_thrust
from segctrl.analysis._common import fmt_complex
from segctrl.controllers.open_loop import REPORT_THRUST
from segctrl.linearization import linearize
from segctrl.params import TransporterParams
from segctrl.plant.ideal import equilibrium_thrust
from segctrl.plotting.openloop import plot_sensitivity_law, plot_table2
from segctrl.plotting.poles import plot_pole_map
from segctrl.plotting.timeplot import plot_open_loop
from segctrl.report.catalog import TASK_BETA, TASK_DISTANCE, open_loop_thrust, tuned_thrust
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, Table
from segctrl.reproduce import TABLE2_BETA, reproduce_table2, row_tolerance
from segctrl.simulate.openloop import simulate_open_loop

__all__ = ["TASK_BETA", "TASK_DISTANCE", "poles_section", "sensitivity_section", "table2_section"]

#: Thrust errors |F_T - F*| (N) of the sensitivity check.
SENSITIVITY_ERRORS = tuple(10.0 ** -k for k in range(1, 10))
# The report's Task (10 m before tipping at beta = 0.1 rad on the linear model), TASK_DISTANCE and
# TASK_BETA, is segctrl.report.catalog's: the baseline open loop of another vehicle is tuned for it.


def _pole_rows(poles: np.ndarray) -> list[list[Any]]:
    rows = []
    for z in poles:
        re = float(z.real)
        kind = "unstable" if re > 1e-9 else ("marginal" if abs(re) <= 1e-9 else "stable")
        tc = math.inf if abs(re) <= 1e-9 else 1.0 / abs(re)
        doubling = math.log(2.0) / re if re > 1e-9 else None
        rows.append([complex(z), kind, tc, doubling])
    return rows


def poles_section(ctx: ReportContext) -> Section:
    """Open-loop poles, modes, controllability and observability tables."""
    strict = ctx.options.strict
    lin = linearize(ctx.params)
    poles = lin.poles()
    sec = Section("open-loop-poles", "Open-loop poles, controllability and observability")
    note = ctx.ideal_plant_note("These poles are those of")
    if note:
        sec.text(note, kind="note")
    sec.add(Table(["pole (rad/s)", "class", "time constant (s)", "doubling time (s)"], _pole_rows(poles),
                  caption="Eigenvalues of A at the upright"))
    lam = float(np.max(poles.real))
    sec.text(f"The upright is a saddle: one unstable pole at +{lam:.4f} rad/s (an error doubles every "
             f"{math.log(2) / lam:.3f} s), its mirror image at -{lam:.4f} rad/s, and a double integrator "
             "at 0 (position and speed have no restoring force). No constant input can hold it: "
             "only feedback moves the unstable pole.")
    sec.add(ctx.figure(plot_pole_map([("open loop", poles)], title="Open-loop poles"), "openloop_poles",
                       "Open-loop poles in the s-plane (rad/s); dotted rays: damping ratio 0.3 and 0.7"))
    sec.summary["open_loop_poles"] = [complex(z) for z in poles]
    sec.summary["unstable_pole"] = lam
    sec.part("Modes with eigenvectors in state names", lambda: _modes(ctx, sec, lin), strict=strict)
    sec.part("Controllability per input set", lambda: _controllability(ctx, sec, lin), strict=strict)
    sec.part("Observability per sensor set", lambda: _observability(ctx, sec, lin), strict=strict)
    sec.part("Transfer functions", lambda: _transfers(ctx, sec, lin), strict=strict)
    return sec


def _transfers(ctx: ReportContext, sec: Section, lin: Any) -> None:
    """The SISO channels F_T/beta -> theta/x: G(s), poles, zeros, DC gain, what an RHP zero implies."""
    def zs(v: list[complex]) -> str:
        return ", ".join(fmt_complex(z) for z in v) or "none"

    rows, out = [], {}
    for key, tf in transporter_transfers(lin).items():
        d = tf.to_dict()
        rows.append([f"{tf.input} -> {tf.output}", d["tf"], zs(tf.poles), zs(tf.zeros), zs(tf.cancelled),
                     "inf" if math.isinf(tf.dc_gain) else tf.dc_gain, "yes" if not tf.minimum_phase else "no"])
        out[key] = d
    sec.add(Table(["channel", "G(s) (units: m or rad per N or rad)", "poles (rad/s)", "zeros (rad/s)",
                   "cancelled (hidden modes)", "DC gain", "non-minimum phase"], rows,
                  caption="Open-loop transfer functions at the upright (SISO channels of eqs. 3-4)"))
    for key, d in out.items():
        for lim in d["limits"]:
            sec.text(f"{key}: {lim}.", kind="note")
    sec.summary["transfer_functions"] = out


INPUT_SETS = ("F_T", "beta", "F_T+beta")
SENSOR_SETS = ("theta", "theta+theta_dot", "x", "x+theta", "x+theta+theta_dot")


def _direction(d: dict[str, Any], drop: float = 1e-6) -> str:
    terms = [f"{float(v.real if isinstance(v, complex) else v):+.4g} {k}" for k, v in d.items()
             if abs(complex(v)) > drop]
    return " ".join(terms) or "0"


def _hidden(modes: list[dict[str, Any]]) -> str:
    seen, out = set(), []
    for m in modes:
        key = (round(m["re"], 9), round(m["im"], 9), _direction(m.get("direction", {})))
        if key in seen:
            continue
        seen.add(key)
        z = complex(m["re"], m["im"])
        out.append(f"{z.real:+.4g}{'' if z.imag == 0 else f'{z.imag:+.4g}j'} ({m.get('kind', '')}): "
                   f"{_direction(m.get('direction', {}))}")
    return "; ".join(out) or "none"


def _modes(ctx: ReportContext, sec: Section, lin: Any) -> None:
    res = modes(lin)
    rows = []
    for m in res.modes:
        d = m.to_dict()
        rows.append([complex(m.eigenvalue), d["kind"], d["multiplicity"], "yes" if d["defective"] else "no",
                     d["time_constant_s"], d["doubling_time_s"], _direction(d["direction"])])
    sec.add(Table(["eigenvalue (rad/s)", "class", "mult.", "Jordan block", "time constant (s)",
                   "doubling time (s)", "direction (state names)"], rows,
                  caption="Modes of the open loop (segctrl.analysis.eigen)"))
    sec.summary["modes"] = [m.to_dict() for m in res.modes]


def _controllability(ctx: ReportContext, sec: Section, lin: Any) -> None:
    rows, verdicts, out = [], [], {}
    for inputs in INPUT_SETS:
        r = controllability(lin, inputs)
        d = r.to_dict()
        out[inputs] = d
        g = d.get("gramian") or {}
        rows.append([inputs, f"{d['rank']}/{d['n_states']}", d["controllable"], d["stabilizable"],
                     _hidden(d["uncontrollable_modes"]), g.get("condition_number"), g.get("horizon_s")])
        unstable = [p for p in d["pbh"] if p["re"] > 1e-9]
        balances = all(p["full_rank"] for p in unstable)
        verdicts.append(f"{inputs}: {'can' if balances else 'cannot'} balance the rider (unstable mode "
                        f"{'controllable' if balances else 'uncontrollable'}); "
                        + ("can also regulate speed and position." if d["controllable"] else
                           "cannot regulate speed and position (uncontrollable: "
                           f"{_hidden(d['uncontrollable_modes'])})."))
    sec.add(Table(["input set", "Kalman rank", "controllable", "stabilizable", "uncontrollable modes",
                   "Gramian condition number", "Gramian horizon (s)"], rows,
                  caption="Controllability per input set (scaled Kalman SVD, PBH per eigenvalue)"))
    for v in verdicts:
        sec.text(v, kind="note")
    sec.summary["controllability"] = out


def _observability(ctx: ReportContext, sec: Section, lin: Any) -> None:
    rows, out = [], {}
    for sensors in SENSOR_SETS:
        d = observability(lin, sensors).to_dict()
        out[sensors] = d
        g = d.get("gramian") or {}
        rows.append([sensors, f"{d['rank']}/{d['n_states']}", d["observable"], d["detectable"],
                     _hidden(d["unobservable_modes"]), g.get("condition_number")])
    sec.add(Table(["sensor set", "rank", "observable", "detectable", "unobservable modes",
                   "Gramian condition number"], rows,
                  caption="Observability per sensor set (theta+theta_dot is an IMU, x a wheel encoder)"))
    blind = [k for k, d in out.items() if not d["observable"]]
    seeing = [k for k, d in out.items() if d["observable"]]
    if blind:
        sec.text(f"Not observable: {', '.join(blind)} (they do not see "
                 f"{_hidden(out[blind[0]]['unobservable_modes'])}); observable: {', '.join(seeing) or 'none'}. "
                 "A controller that regulates position needs a position measurement.", kind="note")
    sec.summary["observability"] = out


def table2_section(ctx: ReportContext) -> Section:
    """The report's Table 2 re-run on the section 3.4 model, row by row."""
    p = ctx.params
    sec = Section("table2", "Open loop: the report's Table 2 reproduced")
    note = ctx.ideal_plant_note("Table 2 is an experiment on")
    if note:
        sec.text(note, kind="note")
    if p != type(p)():
        sec.text("Note: this design's transporter differs from the report's; Table 2 is the report's "
                 "experiment and is reproduced on the report's transporter.", kind="note")

        p = TransporterParams()
    rows = reproduce_table2(p)
    table = [[f"{r.thrust:.5f}", r.report_x, r.x, f"{100 * r.rel_x:+.2f} %", f"{100 * row_tolerance(r.thrust):.0f} %",
              r.report_time, r.time, r.report_theta, r.theta, r.direction, r.ok] for r in rows]
    sec.add(Table(["F_T (N)", "x report (m)", "x segctrl (m)", "diff", "tol", "t report (s)", "t segctrl (s)",
                   "theta report (rad)", "theta segctrl (rad)", "tips", "within tol"], table,
                  caption=f"Table 2: constant thrust, beta = {TABLE2_BETA} rad, from rest, until |theta| = pi/2; "
                          "every number from the linear model (section 3.4), as in the report",
                  fmt="{:.6g}"))
    n_ok = sum(r.ok for r in rows)
    worst_x = max(abs(r.rel_x) for r in rows)
    worst_t = max(abs(r.d_time) for r in rows)
    sec.text(f"{n_ok} of {len(rows)} rows within tolerance; largest tip-distance difference "
             f"{100 * worst_x:.2f} %, largest tip-time difference {worst_t:.3f} s (the report prints 2 "
             "decimals). The 86.07x rows are ill-conditioned: the tip distance moves metres per "
             "millinewton there (see the sensitivity law below).")
    f_star = float(equilibrium_thrust(TABLE2_BETA, p, linear=True))
    sec.add(ctx.figure(plot_table2(rows, f_star), "table2",
                       "Table 2, report (circles) vs segctrl (crosses): tip distance and time vs thrust error"))
    best = simulate_open_loop(p, thrust=REPORT_THRUST, beta=TABLE2_BETA, model="linear", n_points=600)
    sec.add(ctx.figure(plot_open_loop(best), "openloop_best",
                       f"The report's best setting, F_T = {REPORT_THRUST:.5f} N, beta = 0.1 rad (its Figure 16), "
                       "linear model"))
    sec.summary.update({"rows": [r.to_dict() for r in rows], "rows_ok": n_ok, "rows_total": len(rows),
                        "all_ok": n_ok == len(rows), "max_rel_x": worst_x, "max_abs_d_time": worst_t,
                        "equilibrium_thrust_linear": f_star})
    return sec


def sensitivity_section(ctx: ReportContext) -> Section:
    """Time and distance before tipping vs the thrust error; the tuned thrust for 10 m."""
    p = ctx.params
    sec = Section("sensitivity", "Open loop: the thrust-sensitivity law and the tuned thrust")
    note = ctx.ideal_plant_note("The sensitivity law is that of")
    if note:
        sec.text(note, kind="note")
    f_star = float(equilibrium_thrust(TASK_BETA, p, linear=True))
    dF, t_tip, x_tip = [], [], []
    for e in SENSITIVITY_ERRORS:
        for s in (1.0, -1.0):
            # atol 1e-15: the initial pitch error ~ dF/(a1 g) must not sit under the absolute
            # tolerance (with the default 1e-12 rad the run acts as if dF were off by ~1e-10 N).
            run = simulate_open_loop(p, thrust=f_star + s * e, beta=TASK_BETA, model="linear", t_end=120.0,
                                     atol=1e-15)
            if run.tip is not None:
                dF.append(s * e)
                t_tip.append(run.tip.time)
                x_tip.append(run.tip.x)
    dF_a, t_a, x_a = np.array(dF), np.array(t_tip), np.array(x_tip)
    # Slope of t_tip vs ln|dF|: the law predicts -1/lambda.
    slope = float(np.polyfit(np.log(np.abs(dF_a)), t_a, 1)[0])
    sec.text(f"Open loop at beta = {TASK_BETA} rad on the linear model (section 3.4), thrust F* + dF with "
             f"F* = a1 g beta = {f_star:.5f} N (steady lean of the linear model). Each factor 10 in |dF| buys "
             f"{abs(slope) * math.log(10):.3f} s "
             f"of upright time (fitted slope {slope:.4f} s per e-fold of |dF|): the thrust error grows "
             "through the unstable pole, so every extra metre costs a further decimal of thrust.")
    sec.summary.update({"equilibrium_thrust": f_star, "beta": TASK_BETA,
                        "points": [{"dF": a, "t_tip": b, "x_tip": c} for a, b, c in zip(dF, t_tip, x_tip,
                                                                                      strict=True)],
                        "fitted_dt_per_efold": slope})
    law = sec.part("The sensitivity law (analysis)", lambda: _law(ctx, sec), strict=ctx.options.strict)

    kw = law or {}
    sec.add(ctx.figure(plot_sensitivity_law(dF_a, t_a, x_a, **kw), "sensitivity_law",
                       "Time and distance before tipping vs |F_T - F*|, simulator points"
                       + (" over the law" if law else " (law not available)")))
    if not law:  # with the law, its table above holds the simulator points beside it: printed once
        rows = [[a, b, c] for a, b, c in zip(dF, t_tip, x_tip, strict=True)]
        sec.add(Table(["dF (N)", "t_tip simulator (s)", "x_tip simulator (m)"], rows,
                      caption="Simulator points (linear model, DOP853 rtol 1e-11, atol 1e-15, tip as an integrator "
                              "event)", fmt="{:.6g}"))
    sec.part("Tuned thrust for the report's 10 m Task", lambda: _tuned(ctx, sec), strict=ctx.options.strict)
    sec.part("The open loop on the linear model and on the nonlinear plant", lambda: _two_models(ctx, sec),
             strict=ctx.options.strict)
    return sec


def open_loop_on_both_models(params: Any, thrust: float = REPORT_THRUST, beta: float = TASK_BETA,
                             distance: float = TASK_DISTANCE, tuned: Any = None) -> dict[str, dict[str, Any]]:
    """The open loop's numbers on the linear model and on the nonlinear plant, named by model.

    Parameters
    ----------
    params : TransporterParams
    thrust : float
        Constant thrust F_T (N) of the run from rest.
    beta : float
        Constant lean (rad).
    distance : float
        Target distance (m) of the tuned thrust (tips backward after this far).
    tuned : TuneResult, optional
        The linear model's :func:`segctrl.analysis.tune_thrust` at these ``params``, ``distance``
        and ``beta`` when already computed (the report's cached one); computed here otherwise.

    Returns
    -------
    dict
        ``{"linear": {...}, "nonlinear": {...}}``, each with "balance_thrust" (N; a1 g beta for
        the linear model, a1 g tan(beta) for the nonlinear plant), "tuned_thrust" (N, from
        :func:`segctrl.analysis.tune_thrust` for that model), "tuned_tip_time" (s), and the run of
        ``thrust``: "tip_time" (s), "tip_x" (m), "direction".
    """
    out: dict[str, dict[str, Any]] = {}
    for model in ("linear", "nonlinear"):
        result = tuned if model == "linear" and tuned is not None else tune_thrust(params, distance, beta, model)
        tuned_d = result.to_dict()
        run = simulate_open_loop(params, thrust=thrust, beta=beta, model=model)
        tip = run.tip
        out[model] = {"balance_thrust": float(equilibrium_thrust(beta, params, linear=model == "linear")),
                      "tuned_thrust": float(tuned_d["thrust"]), "tuned_tip_time": float(tuned_d["tip_time"]),
                      "thrust": float(thrust), "beta": float(beta),
                      "tip_time": None if tip is None else float(tip.time),
                      "tip_x": None if tip is None else float(tip.x),
                      "direction": None if tip is None else tip.direction}
    return out


def _two_models(ctx: ReportContext, sec: Section) -> None:
    thrust = open_loop_thrust(ctx)  # the baseline's: the report's 86.07374 N, or tuned for this vehicle
    whose = "the report's" if thrust == REPORT_THRUST else "the open loop's"
    d = open_loop_on_both_models(ctx.params, thrust=thrust, tuned=tuned_thrust(ctx))  # the linear tune: once
    lin, non = d["linear"], d["nonlinear"]

    def tip(r: dict[str, Any]) -> str:
        if r["tip_time"] is None:
            return "does not tip"
        return f"tips {r['direction']} at {r['tip_time']:.2f} s after {abs(r['tip_x']):.2f} m"

    sec.add(Table(["quantity", "linear model (section 3.4)", "nonlinear plant"], [
        ["balance thrust F* (N)", f"a1 g beta = {lin['balance_thrust']:.5f}",
         f"a1 g tan(beta) = {non['balance_thrust']:.5f}"],
        [f"thrust for {TASK_DISTANCE:g} m, tipping backward (N)", f"{lin['tuned_thrust']:.5f}",
         f"{non['tuned_thrust']:.5f}"],
        [f"F_T = {thrust:.5f} N from rest", tip(lin), tip(non)],
    ], caption=f"The open loop at beta = {TASK_BETA} rad on both models (tuned thrusts from "
               "segctrl.analysis.tune_thrust for each model)"))
    sec.text(f"Which model: Table 2, the sensitivity law and the tuned thrust above are the linear model's, "
             f"as in the report. The nonlinear plant balances at a1 g tan(beta) = {non['balance_thrust']:.5f} N, "
             f"{non['balance_thrust'] - lin['balance_thrust']:.3f} N above the linear model's "
             f"{lin['balance_thrust']:.5f} N; {whose} {thrust:.5f} N is therefore "
             f"{non['balance_thrust'] - thrust:.3f} N short of it on the nonlinear plant, which "
             f"{tip(non)} instead of the linear model's {tip(lin).removeprefix('tips ')}. "
             "The controller sections, the Monte Carlo and the recommendation run the nonlinear plant: "
             "their open-loop numbers are the nonlinear plant's.")
    sec.summary["models"] = d


def _law(ctx: ReportContext, sec: Section) -> dict[str, Any]:
    grid = np.logspace(-10, 0, 200)
    pos = sensitivity_law(ctx.params, TASK_BETA, grid)
    neg = sensitivity_law(ctx.params, TASK_BETA, -grid)
    law = pos.law.to_dict()
    pts = np.array([p["dF"] for p in sec.summary["points"]])
    pred = sensitivity_law(ctx.params, TASK_BETA, pts)
    t_sim = np.array([p["t_tip"] for p in sec.summary["points"]])
    x_sim = np.array([p["x_tip"] for p in sec.summary["points"]])
    dt = np.asarray(pred.t_tip) - t_sim
    dx = np.asarray(pred.x_tip) - x_sim
    rows = [[a, b, c, d, e] for a, b, c, d, e in zip(pts, t_sim, np.asarray(pred.t_tip), x_sim,
                                                      np.asarray(pred.x_tip), strict=True)]
    sec.add(Table(["dF (N)", "t_tip simulator (s)", "t_tip law (s)", "x_tip simulator (m)", "x_tip law (m)"], rows,
                  caption="The law (segctrl.analysis.sensitivity_law, exact closed form of the linear model) against "
                          "the simulator points (linear model, DOP853 rtol 1e-11, atol 1e-15, tip as an integrator "
                          "event)", fmt="{:.6g}"))
    lam = float(pos.law.lam)
    sec.text(f"Law: t_tip = arccosh(1 + pi a1 g / (2|dF|)) / lambda with lambda = {lam:.4f} 1/s, i.e. "
             f"about ln(c/|dF|)/lambda, {math.log(10) / lam:.3f} s per decade of |dF|. Largest law - simulator "
             f"difference over the points: {np.max(np.abs(dt)):.2e} s in time, {np.max(np.abs(dx)):.2e} m in "
             "distance.")
    sec.summary["law"] = law
    sec.summary["law_max_abs_dt"] = float(np.max(np.abs(dt)))
    sec.summary["law_max_abs_dx"] = float(np.max(np.abs(dx)))
    return {"law_dF": grid, "law_t": np.vstack((np.asarray(pos.t_tip), np.asarray(neg.t_tip))),
            "law_x": np.vstack((np.asarray(pos.x_tip), np.asarray(neg.x_tip)))}


def _tuned(ctx: ReportContext, sec: Section) -> None:
    d = tuned_thrust(ctx).to_dict()
    pr = d["precision"]
    sec.add(Table(["quantity", "value"], [
        ["tuned F_T (N)", f"{d['thrust']:.12f}"], ["F* (N)", f"{d['equilibrium_thrust']:.12f}"],
        ["dF (N)", f"{d['dF']:+.6e}"], ["tip x (m)", f"{d['tip_x']:.9f}"], ["tip time (s)", f"{d['tip_time']:.6f}"],
        ["law's thrust (N)", f"{d['law_thrust']:.12f}"], ["dx_tip/dF (m/N)", f"{pr['dx_dF_m_per_N']:.5g}"],
        ["thrust precision (N)", f"{pr['thrust_N']:.2g}"], ["tip-x precision (m)", f"{pr['tip_x_m']:.2g}"],
        ["simulations", d["evaluations"]],
        [f"report's {REPORT_THRUST:.5f} N minus tuned (N)", f"{REPORT_THRUST - d['thrust']:+.3e}"],
    ], caption=f"Tuned thrust for the report's Task: {TASK_DISTANCE:g} m before tipping at beta = {TASK_BETA} rad, "
               "linear model (segctrl.analysis.tune_thrust, Brent on the simulator)"))
    sec.text(f"The report's five decimals (1e-5 N) move the tip by {abs(pr['dx_dF_m_per_N']) * 1e-5:.3f} m: "
             f"its {REPORT_THRUST:.5f} N is {REPORT_THRUST - d['thrust']:+.2e} N from the thrust that gives exactly "
             f"{TASK_DISTANCE:g} m.")
    sec.summary["tuned_thrust"] = d
