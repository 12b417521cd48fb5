"""Sections: one per controller -- gains, poles, loop analysis, responses.

Each part is its own function; a part whose dependency is missing (the engine, the
analysis layer) or that does not apply (no linear form for an MPC, no feedback for the
open loop) renders as a labelled gap with the reason.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.analysis import (
    bode_grid,
    closed_loop_poles,
    continuous_equivalent,
    frequency_response,
    input_loop,
    loop_gang_of_four,
    loop_margins,
)
from segctrl.analysis.settings import analysis_settings
from segctrl.controllers.common import regulated_loop, unread_states
from segctrl.estimation.analysis import output_feedback_loop, output_feedback_matrix
from segctrl.linearization import linearize
from segctrl.params import TransporterParams
from segctrl.plant.ideal import INPUT_NAMES
from segctrl.plotting.freq import plot_bode, plot_nyquist, plot_root_locus
from segctrl.plotting.gang import plot_gang_of_four
from segctrl.plotting.poles import plot_pole_map
from segctrl.report.catalog import ControllerEntry, controller_entries
from segctrl.report.context import ReportContext
from segctrl.report.document import Failed, Section, SectionUnavailable, Table, Unavailable
from segctrl.report.sections.responses import responses_part, solve_times_part

__all__ = ["controller_sections", "gains_rows", "negative_phase_margin_text", "root_locus_poles"]



#: Thrusts (N) are printed with the report's precision: its Table 2 differs in the fifth decimal.
THRUST_DECIMALS = 5


def _is_thrust(key: str) -> bool:
    return key.rsplit(".", 1)[-1] in ("thrust", "F_T", "equilibrium_thrust", "thrust_eq")


def _fmt_value(v: Any, thrust: bool = False) -> str:
    if v is None:
        return "not set"
    if thrust and isinstance(v, (int, float)) and not isinstance(v, bool):
        return f"{float(v):.{THRUST_DECIMALS}f}"
    a = np.asarray(v)
    if a.dtype.kind in "biuf" and a.ndim >= 1:
        if a.size > 24:
            return f"array of shape {a.shape}"
        return np.array2string(a.astype(float), precision=4, separator=", ", suppress_small=False,
                               max_line_width=100)
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def gains_rows(summary: dict[str, Any], prefix: str = "") -> list[list[str]]:
    """Flatten a controller summary into (setting, value) rows (nested dicts dotted)."""
    rows: list[list[str]] = []
    for k, v in summary.items():
        if k == "controller":
            continue
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            if not v:
                rows.append([key, "none"])
            elif "K" in v and "states" in v:
                rows.append([f"{key}.K ({', '.join(v.get('inputs', []))} from {', '.join(v['states'])})",
                             _fmt_value(v["K"])])
            else:
                rows += gains_rows(v, prefix=key + ".")
        else:
            rows.append([key, _fmt_value(v, thrust=_is_thrust(key))])
    return rows


def _plant(entry: ControllerEntry) -> Any:
    """The continuous linear model the loop is analysed on: the controller's design model.

    A user's plant's linearization (the model it was designed on); the AD Jacobian of the
    ideal plant at the entry's transporter otherwise (the closed form, to rounding).
    """
    if entry.model is not None and not isinstance(entry.model, TransporterParams):
        return linearize(plant=entry.model)
    return linearize(entry.params)


def _form(entry: ControllerEntry, sensors_ok: bool = False) -> Any:
    form = entry.controller.linear_form()
    if form is None:
        raise SectionUnavailable(f"{entry.label} is not linear (no linear form): loop analysis does not apply; "
                                 "its nonlinear responses and Monte Carlo results are below")
    if not sensors_ok and entry.controller.sensors() is not None:
        raise SectionUnavailable(f"{entry.label} runs on its sensors through an estimator: this analysis assumes "
                                 "state feedback (the output-feedback poles and margins are shown above)")
    return form


def _sensed(entry: ControllerEntry, plant: Any) -> tuple[Any, Any] | None:
    """(C, D) of the sensors linearized, for a loop on sensors; None for state feedback."""
    if entry.controller.sensors() is None:
        return None
    beta = float(entry.controller.estimator.beta)
    C, D, _ = entry.controller.sensors().linear_output(plant, entry.params.gravity, theta_star=-beta)
    return C, D


def _driven(form: Any) -> list[str]:
    return [n for i, n in enumerate(INPUT_NAMES) if np.any(form.Dc[i, :4] != 0) or np.any(form.Cc[i] != 0)]


#: Run statistics of an optimizing controller's summary: empty (None, 0) before it has run, so the
#: settings table leaves them out; the solve-time part shows them from the controller's runs.
RUN_STATISTICS = ("solve_time_median_ms", "solve_time_p95_ms", "solve_cpu_time_median_ms", "steps", "fallbacks",
                  "fallback_reasons", "osqp_iterations_median", "polish_failures", "inaccurate_solves",
                  "unconstrained_steps", "iterations_median", "cold_retries", "repolished")


def settings_summary(summary: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """The controller summary without the run statistics of a controller that has not run yet.

    Returns the (possibly reduced) summary and whether statistics were left out.
    """
    if "solve_time_median_ms" not in summary or summary.get("steps"):
        return summary, False
    return {k: v for k, v in summary.items() if k not in RUN_STATISTICS}, True


def _part_gains(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    summary = e.controller.summary()
    shown, dropped = settings_summary(summary)
    lim = e.controller.limits_
    sec.add(Table(["setting / gain", "value"], gains_rows(shown),
                  caption=f"{e.label}: design settings and gains (controller.summary())"
                          + ("; solve-time statistics are under 'Solve times', from the report's runs"
                             if dropped else "")))
    sec.text(f"Sample time {e.controller.dt:g} s; actuator limits |F_T| <= {lim.thrust_max:g} N, "
             f"|beta| <= {lim.beta_max:g} rad; rate limits {lim.thrust_rate_max:g} N/s, {lim.beta_rate_max:g} rad/s.")
    sec.summary["settings"] = summary


def _part_poles(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    form = _form(e, sensors_ok=True)
    plant = _plant(e)
    cd = _sensed(e, plant)
    if cd is None:
        res = closed_loop_poles(plant, form)
    else:  # the output-feedback loop [plant, held input, controller + estimator]

        res = closed_loop_poles(np.linalg.eigvals(output_feedback_matrix(plant, *cd, form)), dt=form.dt)
    d = res.to_dict()
    rows = [[complex(p["re"], p["im"]), p.get("abs"), complex(p["s_re"], p["s_im"]), p["natural_frequency_rad_s"],
             p["damping"]] for p in d["poles"]]

    if cd is None:
        reg, dropped = regulated_loop(plant.discretize(form.dt), form)
        stable = bool(np.max(np.abs(np.linalg.eigvals(reg)), initial=0.0) < 1.0)
    else:
        dropped, stable = [], bool(np.max(np.abs(res.poles)) < 1.0)
    verdict = "stable" if stable else "UNSTABLE"
    if dropped:
        verdict += (f" (regulated loop: the controller does not feed back {' and '.join(dropped)}; "
                    f"{'that state keeps its' if len(dropped) == 1 else 'they keep their'} open-loop pole at z = 1, "
                    "the unregulated position" + (" and speed" if len(dropped) > 1 else "") + ")")
    sec.add(Table(["pole z", "|z|", "s = ln(z)/dt (rad/s)", "wn (rad/s)", "damping"], rows,
                  caption=f"Closed-loop poles of the sampled loop (plant ZOH at {form.dt:g} s + controller): "
                          f"{verdict}"))
    s = res.s
    finite = s[np.isfinite(s)]
    sec.add(ctx.figure(plot_pole_map([("open loop", plant.poles()), ("closed loop", finite)],
                                     title=f"{e.label}: poles (s-plane equivalents)"),
                       f"poles_{e.key}", f"{e.label}: closed-loop poles (circles, s = ln z / dt) beside the "
                                         "open-loop poles (crosses), rad/s"))
    sec.summary["closed_loop_poles"] = d["poles"]
    sec.summary["stable"] = stable
    sec.summary["unregulated_states"] = list(dropped)


def _part_loops(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    form = _form(e, sensors_ok=True)
    cd = _sensed(e, _plant(e))
    names = _driven(form if cd is None else e.controller.controller.linear_form())
    if not names:
        raise SectionUnavailable(f"{e.label} has no feedback (constant input): there is no loop to break; "
                                 "its 'closed loop' is the open-loop plant")

    plant = _plant(e)
    # the design's [analysis] delay, in every analysed loop (state feedback and the loop on the sensors)
    settings = analysis_settings(e.design)
    delay = settings.delay
    rows, out = [], {}
    for name in names:
        if cd is None:
            L = input_loop(plant, form, name, **({"delay": delay} if delay else {}))
        else:
            L = output_feedback_loop(plant, *cd, form, ("F_T", "beta").index(name), delay)
        res = loop_margins(L, discrete_dt=form.dt, delay_in_loop=delay)
        m, shown = res.to_dict(), res.judged_dict()
        out[name] = shown
        disk = shown["disk_margin"]
        if not m["closed_loop_stable"]:  # margins of an unstable loop are no margins: how far it is unstable
            rho = m["spectral_radius"]
            how = f"spectral radius {rho:.4g}" if rho is not None else "Nyquist count"
            rows.append([name, *[None] * 11, f"no: UNSTABLE, {how}"])
            sec.text(f"{e.label}, loop broken at {name}: the closed loop is unstable ({how}), so no margins are "
                     "listed: there is no stable loop for them to measure the distance from.", kind="note")
        else:
            rows.append([name, shown["gain_margin_db"], shown["gain_margin_lower_db"], shown["gain_margin_upper_db"],
                         shown["phase_margin_deg"], shown["gain_crossover_rad_s"], disk["alpha"],
                         disk["gain_margin_db"], disk["phase_margin_deg"], shown["delay_margin_s"], shown["Ms"],
                         shown["Mt"], m["closed_loop_stable"]])
            if shown["phase_margin_deg"] is not None and shown["phase_margin_deg"] < 0:
                sec.text(negative_phase_margin_text(e.label, name, m), kind="note")
        w = bode_grid(form.dt)
        Lw = frequency_response(L.A, L.B, L.C, L.D, w, dt=form.dt)
        sec.add(ctx.figure(plot_bode(w, Lw, m, dt=form.dt, title=f"{e.label}: loop broken at {name}"),
                           f"bode_{e.key}_{name}", f"{e.label}: Bode plot of the loop broken at the plant input "
                                                   f"{name}, crossovers and margins marked"))
        sec.add(ctx.figure(plot_nyquist(Lw, m, title=f"{e.label}: Nyquist, loop broken at {name}"),
                           f"nyquist_{e.key}_{name}", f"{e.label}: Nyquist plot at {name}; the unstable plant "
                                                      "needs counter-clockwise encirclements of -1"))
        if cd is None:  # the root locus reads it as a state-feedback loop
            ctx.cache.setdefault("loops", {})[e.key] = (name, L)
    sec.add(Table(["broken at", "GM (dB)", "GM down (dB)", "GM up (dB)", "PM (deg)", "crossover (rad/s)",
                   "disk alpha", "disk GM (+-dB)", "disk PM (+-deg)", "delay margin (s)", "Ms", "Mt",
                   "closed loop stable"], rows,
                  caption=f"{e.label}: margins at the plant input (sampled loop, dt = {form.dt:g} s; "
                          + ("on the sensors through the estimator; " if cd is not None else "")
                          + (f"with the design's [analysis] delay of {delay:g} s at the plant input; " if delay else "")
                          + "GM: nearest gain margin; disk skew 0; an unstable loop has no margins)"))
    # the margin floor's judgement, segctrl design's words (segctrl.analysis.floor), of the loop shown
    warnings = settings.floor.judge(out, form.dt, "output feedback on the sensors" if cd is not None
                                    else "state feedback")
    floor = settings.floor
    if warnings:
        sec.text(f"Below the margin floor ({floor.source}): " + "; ".join(warnings) + ".")
    else:
        sec.text(f"Meets the margin floor ({floor.source}) at every crossover.")
    sec.summary["margins"] = out
    sec.summary["warnings"] = warnings


def negative_phase_margin_text(label: str, name: str, m: dict[str, Any]) -> str:
    """What a negative phase margin of a stable loop means, in words (``m``: loop_margins().to_dict())."""
    pm = float(m["phase_margin_deg"])
    n = len(m.get("crossovers", {}).get("gain", []) or [])
    count = f"{n} gain crossover{'s' if n != 1 else ''}" if n else "its gain crossovers"
    return (f"{label}, loop broken at {name}: the phase margin is negative ({pm:.2f} deg) and yet the loop is "
            f"stable ({count}). The plant is open-loop unstable, so stability needs the Nyquist curve to encircle "
            "-1 counter-clockwise, and it does; at the crossover at "
            f"{float(m['gain_crossover_rad_s']):.4g} rad/s the curve passes the unit circle {abs(pm):.2f} deg "
            f"beyond -180 deg. A phase change of {abs(pm):.2f} deg there in the lead direction would put it through "
            "-1: a negative phase margin on a stable loop is this distance to instability on the other side, not "
            "an unstable loop -- and a small one (a margin of 45 deg is the usual floor).")


def _part_gang(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    """S, T, PS, CS at the first driven plant input and theta, their peaks and the noise-to-input gain."""
    form = _form(e)
    names = _driven(form)
    if not names:
        raise SectionUnavailable(f"{e.label} has no feedback: there is no loop")
    delay = analysis_settings(e.design).delay
    g = loop_gang_of_four(_plant(e), form, names[0], "theta", bode_grid(form.dt), delay=delay)
    unit = "N" if names[0] == "F_T" else "rad"
    units = {"PS": f"rad/{unit}", "CS": f"{unit}/rad"}
    sec.add(ctx.figure(plot_gang_of_four(g.omega, g.responses, g.peaks, units=units, dt=form.dt,
                                         title=f"{e.label}: gang of four at {names[0]} / theta"),
                       f"gang_{e.key}", f"{e.label}: gang of four of the sampled loop, load disturbance at the plant "
                                        f"input {names[0]}, sensor noise on theta; peaks marked"))
    n = g.noise_to_input
    sec.text(f"Noise-to-input gain (theta noise -> {names[0]}): peak {n['peak']:.4g} {unit}/rad at "
             f"{n['omega']:.4g} rad/s; RMS {n['rms']:.4g} {unit} per rad RMS of white noise on theta each sample. "
             f"Peaks: |S| {g.peaks['S']['peak']:.4g}, |T| {g.peaks['T']['peak']:.4g}, "
             f"|PS| {g.peaks['PS']['peak']:.4g} rad/{unit}.")
    sec.summary["gang_of_four"] = g.to_dict()


def root_locus_poles(L: Any, form: Any, gains: Any) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Poles (z) of the regulated loop as the loop gain at the broken plant input is scaled.

    The loop L (plant states first, then the controller's) is closed with gain k; the plant
    states the controller neither reads nor needs (the unregulated position, or position
    and speed, see :func:`segctrl.controllers.common.regulated_loop`) keep their open-loop
    pole at z = 1 for every k and are dropped, so the verdict is that of the regulated loop.

    Parameters
    ----------
    L : control.StateSpace
        SISO discrete loop broken at a plant input (segctrl.analysis.input_loop).
    form : DiscreteLinearForm
        The controller form L was built from.
    gains : array_like
        Gain factors k (dimensionless, > 0).

    Returns
    -------
    poles : ndarray
        Shape (len(gains), n_regulated): closed-loop poles z at each k.
    nominal : ndarray
        The regulated closed-loop poles z at k = 1.
    dropped : list of str
        The dropped plant states ("x", or "x" and "x_dot").
    """
    A, B, C, D = (np.asarray(M, dtype=float) for M in (L.A, L.B, L.C, L.D))

    dropped = unread_states(form)
    keep = list(range(len(dropped), A.shape[0]))
    A, B, C = A[np.ix_(keep, keep)], B[keep], C[:, keep]
    d = float(D[0, 0])
    P = np.array([np.linalg.eigvals(A - k * B @ C / (1 + k * d)) for k in np.asarray(gains, dtype=float)])
    return P, np.linalg.eigvals(A - B @ C / (1 + d)), dropped


def _part_root_locus(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    """Locus of the regulated closed-loop poles as the loop gain at the plant input is scaled."""
    form = _form(e)
    loops = ctx.cache.get("loops", {})
    if e.key not in loops:
        raise SectionUnavailable("no loop at the plant input (see the loop analysis above)")
    name, L = loops[e.key]
    n = 60 if ctx.options.fast else 240
    gains = np.logspace(-1.5, 1.5, n)
    P, nominal_z, dropped = root_locus_poles(L, form, gains)
    S = continuous_equivalent(P, form.dt)
    nominal = continuous_equivalent(nominal_z, form.dt)
    kind = "PID gain" if e.type.startswith("pid") else "loop gain"
    without = (f"; regulated loop, without the unregulated {' and '.join(dropped)} (open-loop pole at z = 1 "
               "for every k)" if dropped else "")
    sec.add(ctx.figure(plot_root_locus(gains, S, nominal=nominal, open_loop=_plant(e).poles(),
                                       gain_label=f"{kind} factor k at {name}",
                                       title=f"{e.label}: root locus, controller gain x k at {name}"),
                       f"rootlocus_{e.key}", f"{e.label}: root locus as the controller's {kind} at {name} is "
                                             f"scaled by k from 0.03 to 30 (s = ln z / dt, rad/s){without}"))
    stable = np.all(np.abs(P) < 1, axis=1)
    lo = float(gains[stable].min()) if stable.any() else None
    hi = float(gains[stable].max()) if stable.any() else None
    sec.text((f"The regulated loop (without the unregulated {' and '.join(dropped)}) is s" if dropped else "S")
             + f"table for gain factors k in [{lo:.3g}, {hi:.3g}] of the swept range [0.0316, 31.6] "
             f"(gain margin down {20 * np.log10(lo):.1f} dB, up {20 * np.log10(hi):.1f} dB on this grid)."
             if lo is not None else "No gain factor in the swept range stabilizes the loop.")
    sec.summary["root_locus_stable_gain_range"] = [lo, hi]
    sec.summary["root_locus_unregulated_states"] = list(dropped)


def _part_lqr_sweep(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    """Closed-loop poles as the LQR/LQI input weight R is scaled by rho (the class redesigns at each rho)."""
    c = e.controller
    if c.with_input_weight(1.0) is None:
        raise SectionUnavailable(f"{e.label} has no input weight R (only the LQ designs, LQR and LQI)")
    n = 25 if ctx.options.fast else 49
    rhos = np.logspace(-4, 4, n)

    def poles(ctrl: Any) -> np.ndarray:
        return np.asarray(ctrl.design_poles(), dtype=complex)

    P = [poles(c.with_input_weight(float(rho))) for rho in rhos]
    nominal = continuous_equivalent(poles(c), c.dt)
    S = continuous_equivalent(np.array(P), c.dt)
    sec.add(ctx.figure(plot_root_locus(rhos, S, nominal=nominal, open_loop=_plant(e).poles(),
                                       gain_label="R weight factor rho",
                                       title=f"{e.label}: LQR weight sweep, R x rho"),
                       f"lqr_sweep_{e.key}", f"{e.label}: closed-loop poles of the LQR redesigned with R x rho, "
                                             "rho from 1e-4 (cheap control) to 1e4 (expensive control), rad/s"))
    sec.summary["lqr_sweep_rho"] = [float(rhos[0]), float(rhos[-1])]


def _part_responses(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    responses_part(ctx, sec, e)


def _part_solve_times(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    solve_times_part(ctx, sec, e)


def _controller_section(ctx: ReportContext, e: ControllerEntry) -> Section:
    sec = Section(f"controller-{e.key}", f"Controller: {e.label}", level=3)
    if e.design is not None:
        sec.text(f"Design '{e.design.name}' from {e.design.source}"
                 + (f": {e.design.description}" if e.design.description else "."))
    if not e.ok:
        if e.unavailable:
            sec.add(Unavailable(e.label, e.unavailable))
            sec.summary["not_available"] = e.unavailable
        else:
            sec.add(Failed(e.label, e.error or "not built"))
            sec.summary["failed"] = e.error
        return sec
    strict = ctx.options.strict
    sec.part("Gains", lambda: _part_gains(ctx, sec, e), strict=strict)
    sec.part("Closed-loop poles", lambda: _part_poles(ctx, sec, e), strict=strict)
    sec.part("Loop at the plant input (Bode, Nyquist, margins)", lambda: _part_loops(ctx, sec, e), strict=strict)
    if e.type != "open_loop":
        sec.part("Gang of four", lambda: _part_gang(ctx, sec, e), strict=strict)
        sec.part("Root locus", lambda: _part_root_locus(ctx, sec, e), strict=strict)
    if e.type in ("lqr", "lqi"):
        sec.part("LQR weight sweep", lambda: _part_lqr_sweep(ctx, sec, e), strict=strict)
    sec.part("Time responses", lambda: _part_responses(ctx, sec, e), strict=strict)
    if e.type.startswith("mpc"):
        sec.part("Solve times", lambda: _part_solve_times(ctx, sec, e), strict=strict)
    return sec


def controller_sections(ctx: ReportContext) -> list[Section]:
    """A heading section listing the controllers, then one sub-section per controller."""
    entries = controller_entries(ctx)
    head = Section("controllers", "Controllers")
    rows = []
    for e in entries:
        status = ("built" if e.ok else
                  f"not available: {e.unavailable}" if e.unavailable else f"FAILED: {e.error}")
        rows.append([e.label, e.type, e.design.source if e.design is not None else "class defaults", status])
    head.add(Table(["controller", "type", "design", "status"], rows,
                   caption="Controllers of this report, each designed for and evaluated on the report's transporter"))
    head.summary["controllers"] = [{"key": e.key, "type": e.type, "ok": e.ok, "unavailable": e.unavailable,
                                    "error": e.error} for e in entries]
    return [head] + [_controller_section(ctx, e) for e in entries]
