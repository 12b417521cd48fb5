"""Sections: the quantified recommendation, and the summary that opens the page.

The recommendation puts the report's open loop (its best setting, F_T = 86.07374 N,
beta = 0.1 rad) beside every feedback controller on the same scenarios and the same
Monte Carlo samples, so the report's conclusion -- only active feedback keeps the
rider upright -- becomes numbers. Nothing here is computed anew: it reads the runs of
the controller sections, the campaign of the Monte Carlo section and the recovery
searches (all cached in the build), so every number agrees with the section it comes
from.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from segctrl.controllers.open_loop import REPORT_BETA, REPORT_THRUST
from segctrl.plotting.recommendation import plot_recommendation
from segctrl.report.catalog import LABELS, controller_entries
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, SectionUnavailable, Table, Unavailable, thrust_text
from segctrl.report.sections.montecarlo import campaign, sensor_text
from segctrl.report.sections.recovery import CRITERION, CRITERION_DEFAULT, recovery
from segctrl.report.sections.responses import controller_runs, run_verdict
from segctrl.report.sections.rider import rider_verdict
from segctrl.simulate.verdict import failure_words

__all__ = ["conclusion_section", "recommendation_rows", "recommendation_section"]

#: Initial pitch of the report's tilt scenario (rad).
TILT_THETA0 = 0.2

#: (metric key, axis label) of the recommendation figure.
PANELS = (
    ("ride_time_upright", "ride: time upright (s)"),
    ("ride_distance", "ride: distance travelled (m)"),
    ("ride_speed_error", "ride: speed-tracking error RMS (m/s)"),
    ("tilt_time_upright", "0.2 rad tilt: time upright (s)"),
    ("upright_fraction", "Monte Carlo upright fraction"),
    ("ok_fraction", "Monte Carlo ok fraction (whole verdict)"),
    ("peak_thrust", "peak |F_T| over the scenarios (N)"),
    ("max_theta0", "largest recoverable tilt (rad)"),
    ("max_push", "largest recoverable push (N, 0.2 s)"),
)


def capability(controller: Any) -> str:
    """What a controller can and cannot do with a speed command, in words."""
    note = str(controller.speed_note)
    if controller.tracks_speed:
        return f"follows a speed command ({note})" if note else "follows a speed command"
    return f"does not follow a speed command ({note})" if note else "does not follow a speed command"


def recommendation_rows(ctx: ReportContext) -> list[dict[str, Any]]:
    """One dict of numbers per built controller (see :data:`PANELS`), with what is missing."""
    mc: dict[str, Any] | None
    mc_reason = None
    try:
        mc = campaign(ctx)
    except SectionUnavailable as exc:
        mc, mc_reason = None, str(exc)
    rows = []
    for e in controller_entries(ctx):
        if not e.ok:
            continue
        runs = controller_runs(ctx, e)
        ride, tilt = runs["ride"][0].metrics, runs["tilt"][0].metrics
        ride_v, tilt_v = run_verdict(runs["ride"][0], e.controller), run_verdict(runs["tilt"][0], e.controller)
        peak = max(float(r.metrics["peak_thrust"]) for r, _ in runs.values())
        rec = recovery(ctx, e)
        ride_run = runs["ride"][0]
        pushes = () if ride_run.scenario is None else ride_run.scenario.pushes
        t_push = min((float(p.time) for p in pushes), default=None)
        before = None
        if t_push is not None and ride_run.t is not None and len(ride_run.t):
            keep = np.asarray(ride_run.t) < t_push
            before = float(np.max(np.abs(np.asarray(ride_run.states)[keep, 1]))) if keep.any() else None
        row: dict[str, Any] = {
            "key": e.key, "label": e.label, "type": e.type,
            "ride_time_upright": float(ride["time_upright"]), "ride_distance": float(ride["final_x"]),
            "ride_speed_error": float(ride["speed_error"]),
            "ride_tipped": bool(ride["tipped"]), "tilt_time_upright": float(tilt["time_upright"]),
            "tilt_tipped": bool(tilt["tipped"]), "peak_thrust": peak,
            "max_theta0": rec["tilt"]["value"], "max_theta0_bracket": rec["tilt"]["bracket"],
            "max_push": rec["push"]["value"], "max_push_bracket": rec["push"]["bracket"],
            "tilt_recovered": rec["tilt"]["max_recovered"], "push_recovered": rec["push"]["max_recovered"],
            "recovery_criterion": rec["criterion"],
            "ride_ok": ride_v["ok"], "ride_failed": ride_v["failed"], "ride_max_speed": float(ride["max_speed"]),
            "ride_push_time": t_push, "ride_max_speed_before_push": before,
            "ride_speed_tracking_rms": ride_v["speed_tracking_rms"],
            "tilt_ok": tilt_v["ok"], "tilt_failed": tilt_v["failed"],
            "tracks_speed": bool(e.controller.tracks_speed),
            "capability": capability(e.controller),
            "inputs": list(e.controller.actuators()),
        }
        s = (mc or {}).get("controllers", {}).get(e.key)
        if s is not None:
            row.update(upright_fraction=s["upright_fraction"], upright_fraction_ci=list(s["ci95"]),
                       mc_samples=s["samples"], ok_fraction=s.get("ok_fraction"),
                       ok_fraction_ci=None if s.get("ok_ci95") is None else list(s["ok_ci95"]))
        else:
            row.update(upright_fraction=None, upright_fraction_ci=None, mc_samples=0,
                       mc_missing=mc_reason or "not in the campaign", ok_fraction=None, ok_fraction_ci=None)
        row["on_sensors"] = sensor_text(mc, e.key) if mc else None  # the loop a user builds: on its sensors
        rows.append(row)
    return rows


def _verdict(rows: list[dict[str, Any]]) -> list[str]:
    """Sentences computed from the rows."""
    out = []
    ol = next((r for r in rows if r["type"] == "open_loop"), None)
    fb = [r for r in rows if r["type"] != "open_loop"]
    if ol is not None:
        whose = "the report's open loop" if ol["label"].startswith(LABELS["open_loop"]) else ol["label"]
        text = (f"On the nonlinear plant, {whose} tips after {ol['ride_time_upright']:.2f} s on "
                "the ride scenario "
                f"({ol['ride_distance']:.2f} m travelled) and after {ol['tilt_time_upright']:.2f} s from a "
                "0.2 rad tilt")
        if ol.get("upright_fraction") is not None:
            lo, hi = ol["upright_fraction_ci"]
            text += (f"; {100 * ol['upright_fraction']:.1f} % of its {ol['mc_samples']} Monte Carlo samples stay "
                     f"upright (95 % interval {100 * lo:.1f}-{100 * hi:.1f} %)")
        out.append(text + ".")
    upright_all = [r for r in fb if not r["ride_tipped"] and not r["tilt_tipped"]]
    if fb:
        out.append(f"{len(upright_all)} of {len(fb)} feedback controllers keep the rider upright through both "
                   "the ride and the 0.2 rad tilt: " + (", ".join(r["label"] for r in upright_all) or "none") + ".")
        odd = [r for r in fb if not r["tilt_tipped"] and _recovers_less(r, TILT_THETA0)]
        if odd:
            crit = CRITERION_DEFAULT
            out[-1] += (" Upright here means not tipped within the 16-s run. The recovery searches (the recovery "
                        f"section) judge by a stricter criterion -- back within |theta| <= {crit.theta_band:g} "
                        f"rad {crit.time:g} s after the disturbance, |x_dot| within "
                        f"{crit.speed_max:.2f} m/s and not still growing, so a runaway counts as a "
                        "failure -- which is why " + "; ".join(f"{r['label']} {recovers(r)}" for r in odd)
                        + f" although upright through this {TILT_THETA0:g} rad tilt.")
        ok_all = [r for r in fb if r["ride_ok"] and r["tilt_ok"]]
        out.append(f"{len(ok_all)} of {len(fb)} pass the whole verdict on both (upright; speed within the "
                   "top speed of 20 km/h plus 15 % (else overspeed) and coming back to at most the top speed, not "
                   "still growing, at the end (else runaway); on the ride, tracking its speed command to 0.5 m/s "
                   "RMS from 3 s after its last change; pitch and thrust settled 5 s after the last disturbance; "
                   "a stable loop): "
                   + (", ".join(r["label"] for r in ok_all) or "none") + ".")
        for r in fb:
            if r in ok_all:
                continue
            fails = [f"ride: {failure_words(r['ride_failed'])}" if r["ride_failed"] else "",
                     f"tilt: {failure_words(r['tilt_failed'])}" if r["tilt_failed"] else ""]
            rms = r.get("ride_speed_tracking_rms")
            out.append(f"{r['label']} balances" if not (r["ride_tipped"] or r["tilt_tipped"]) else r["label"])
            before = r.get("ride_max_speed_before_push")
            where = ""
            fast = "runaway" in r["ride_failed"] or "overspeed" in r["ride_failed"]
            if fast and before is not None and before < r["ride_max_speed"]:
                where = f" after the push at {r['ride_push_time']:g} s, {before:.2f} m/s before it"
            out[-1] += (f" but fails {'; '.join(f for f in fails if f)} (max |x_dot| on the ride "
                        f"{r['ride_max_speed']:.2f} m/s{where}" + (f", tracking error {rms:.2f} m/s RMS"
                                                                  if rms is not None else "")
                        + f"); it {r['capability']}.")
    sensed = [r for r in fb if r.get("on_sensors")]
    if sensed:  # what a user builds: the same controllers on what the transporter measures
        out.append("The rankings below feed back the true state plus noise; on the sensors the transporter has "
                   "(gyro with bias, accelerometer on the pitching body, 90-count encoders): "
                   + "; ".join(f"{r['label']} {r['on_sensors']}" for r in sensed) + ".")
    with_mc = [r for r in fb if r.get("upright_fraction") is not None]
    if with_mc:
        groups = {g: [r for r in with_mc if actuator_set(r) == g] for g in ACTUATOR_SETS}
        groups[None] += [r for r in with_mc if actuator_set(r) == "none"]
        best: dict[str | None, dict[str, Any]] = {}
        for g, members in groups.items():
            if members:
                best[g] = max(members, key=_rank)
                out.append(_ranking(g, members, best[g]))
        if "thrust" in best and "lean" in best:
            out.append(_lean_gain(best["thrust"], best["lean"]))
        ref = best.get("thrust") or best.get(None) or next(iter(best.values()))
        if ol is not None and ol.get("upright_fraction") is not None:
            sep = _frac(ref)[1][0] > _frac(ol)[1][1]
            what = "ok" if ref.get("ok_fraction") is not None else "upright"
            out.append(f"The 95 % intervals of {_named(ref)}'s {what} fraction and the open loop's "
                       + ("do not overlap: the difference is not sampling noise." if sep else
                          "overlap: more samples are needed to separate them."))
    return out


#: The actuator sets the recommendation ranks within (:func:`actuator_set`), in the order stated:
#: thrust alone (the transporter as built), a lean actuator, and rows that do not say (None).
ACTUATOR_SETS: tuple[str | None, ...] = ("thrust", "lean", None)
#: What each actuator set means, where a ranking is stated.
SET_WORDS: dict[str | None, str] = {
    "thrust": "on thrust alone (F_T: the transporter as built)",
    "lean": ("with a lean actuator (controllers that move beta, the rider-handlebar lean: a system that adjusts "
             "the lean in real time, which the transporter as built does not have)"),
    None: "",
}


def actuator_set(r: dict[str, Any]) -> str | None:
    """"thrust" for a row moving F_T alone, "lean" for one that moves beta, "none" for one moving neither (the
    open loop), None when the row does not say."""
    inputs = r.get("inputs")
    if inputs is None:
        return None
    if not inputs:
        return "none"
    return "lean" if "beta" in inputs else "thrust"


def _named(r: dict[str, Any]) -> str:
    """A row's label; the report's labels already end in ``[inputs]`` (catalog.with_inputs)."""
    return str(r["label"])


def _frac(r: dict[str, Any]) -> tuple[float, list[float]]:
    """The ok fraction and its interval (the upright fraction where no ok is stored)."""
    if r.get("ok_fraction") is not None:
        return r["ok_fraction"], r["ok_fraction_ci"]
    return r["upright_fraction"], r["upright_fraction_ci"]


def _rank(r: dict[str, Any]) -> tuple[float, bool, float]:
    """Ranked by the lower end of the 95 % interval of the ok fraction (20 of 20 is weaker evidence than
    999 of 1000; the upright fraction where no ok is stored), then the scenario verdicts."""
    return _frac(r)[1][0], bool(r["ride_ok"] and r["tilt_ok"]), r["max_theta0"]


def _described(r: dict[str, Any]) -> str:
    f, (lo, hi) = _frac(r)
    what = "ok" if r.get("ok_fraction") is not None else "upright"
    return (f"{_named(r)}, {100 * f:.1f} % {what} (95 % interval {100 * lo:.1f}-{100 * hi:.1f} %, "
            f"{r['mc_samples']} samples; {100 * r['upright_fraction']:.1f} % upright)")


def _ranking(group: str | None, members: list[dict[str, Any]], best: dict[str, Any]) -> str:
    """The most robust controller of one actuator set, and the best of that set that passes both scenarios."""
    scope = f", {SET_WORDS[group]}" if SET_WORDS[group] else ""
    text = (f"Most robust on the Monte Carlo samples by the full verdict (the lower end of the 95 % interval "
            f"of the ok fraction){scope}: {_described(best)}; it {recovers(best)}, and {best['capability']}.")
    if not (best["ride_ok"] and best["tilt_ok"]):
        fails = [f"the ride ({failure_words(best['ride_failed'])})" if best["ride_failed"] else "",
                 f"the tilt ({failure_words(best['tilt_failed'])})" if best["tilt_failed"] else ""]
        text += f" On the report's scenarios it fails {' and '.join(f for f in fails if f)}."
        passing = [r for r in members if r["ride_ok"] and r["tilt_ok"]]
        if passing:
            text += (" Of the controllers that also pass the ride and the tilt, the most robust is "
                     f"{_described(max(passing, key=_rank))}.")
        else:
            text += " No controller of this set with Monte Carlo results passes both the ride and the tilt."
    return text


def _lean_gain(thrust: dict[str, Any], lean: dict[str, Any]) -> str:
    """What a lean actuator adds, as its own finding: the best with beta against the best on thrust alone."""
    (ft, (tlo, thi)), (fl, (llo, lhi)) = _frac(thrust), _frac(lean)
    diff = 100 * (fl - ft)
    if llo > thi:
        verdict = "the intervals do not overlap: the lean actuator is a real gain on these samples"
    elif tlo > lhi:
        verdict = "the intervals do not overlap: thrust alone does better on these samples"
    else:
        verdict = "the intervals overlap: these samples do not separate them"
    return (f"What a lean actuator would add (a separate finding, not a ranking of the vehicle as built): the "
            f"best controller moving beta, {_named(lean)}, against the best on thrust alone, {_named(thrust)}: "
            f"{diff:+.1f} percentage points of {'ok' if lean.get('ok_fraction') is not None else 'upright'} "
            f"fraction; {verdict}. A controller moving beta also counts beta_max in its tilt bound (see the "
            "recovery section).")



def _recovers_less(r: dict[str, Any], theta0: float) -> bool:
    """The row's recovery search recovers no tilt as large as ``theta0`` (rad)."""
    tilt = r.get("tilt_recovered", r["max_theta0"])
    return tilt is None or float(tilt) < theta0


def recovers(r: dict[str, Any]) -> str:
    """What a row's recovery searches found, in words ("none" when not even the smallest probe recovered)."""
    tilt, push = r.get("tilt_recovered", r["max_theta0"]), r.get("push_recovered", r["max_push"])
    t = "no tilt probed" if tilt is None else f"tilts up to {tilt:.3f} rad"
    p = "no push probed" if push is None else f"pushes up to {push:.0f} N for 0.2 s"
    return f"recovers {t} and {p}"


def _verdict_cell(ok: bool, failed: list[str]) -> str:
    """``ok`` or ``failed: runaway, speed_tracking``."""
    return "ok" if ok else "failed: " + ", ".join(failed)


def _bracket(value: float | None, bracket: Any, digits: int) -> str:
    """``value [failed]``: the search's resolution, shown beside its answer; ``none [failed]`` when no probe
    recovered."""
    hi = bracket[1] if bracket else None
    text = "none" if value is None else f"{value:.{digits}f}"
    return text + (f" [{hi:.{digits}f}]" if hi is not None and hi != value else "")


def recommendation_section(ctx: ReportContext) -> Section:
    """Open loop vs every feedback controller on the same scenarios and samples."""
    sec = Section("recommendation", "The quantified recommendation")
    rows = recommendation_rows(ctx)
    if not rows:
        raise SectionUnavailable("no controller was built")
    missing = [e for e in controller_entries(ctx) if not e.ok]
    sec.text("Every controller of this report on the same scenarios (16 s each, nonlinear plant, actuator "
             "limits) and the same Monte Carlo samples. Ride: speed command 0 -> 3 m/s (1 s) -> 5.5 m/s (7 s) "
             "with a 120 N push for 0.3 s at 12 s; tilt: from theta0 = 0.2 rad at rest. Largest recoverable "
             f"tilt and push (see the recovery section): {CRITERION}.")
    order = {g: i for i, g in enumerate(("none", *ACTUATOR_SETS))}
    rows = sorted(rows, key=lambda r: order[actuator_set(r)])
    sec.text("Each controller's label ends in the plant inputs it moves by feedback: [F_T] is thrust alone, the "
             "transporter as built; [beta] and [F_T+beta] move the rider-handlebar lean beta, an actuator the "
             "transporter as built does not have (PID on beta holds F_T constant); [none] holds both. Rankings "
             "below are within one set: thrust alone first, what a lean actuator adds as its own finding.",
             kind="note")
    scen, robust = [], []
    for r in rows:
        ci, oci = r.get("upright_fraction_ci"), r.get("ok_fraction_ci")
        scen.append([r["label"], r["ride_time_upright"], r["ride_distance"], r["ride_speed_error"],
                     r["tilt_time_upright"], thrust_text(r["peak_thrust"]),
                     _verdict_cell(r["ride_ok"], r["ride_failed"]), _verdict_cell(r["tilt_ok"], r["tilt_failed"]),
                     r["capability"]])
        robust.append([r["label"], None if r.get("ok_fraction") is None else f"{100 * r['ok_fraction']:.1f} %",
                       None if oci is None else f"{100 * oci[0]:.1f}-{100 * oci[1]:.1f} %",
                       None if r["upright_fraction"] is None else f"{100 * r['upright_fraction']:.1f} %",
                       None if ci is None else f"{100 * ci[0]:.1f}-{100 * ci[1]:.1f} %", r["mc_samples"],
                       _bracket(r["tilt_recovered"], r["max_theta0_bracket"], 4),
                       _bracket(r["push_recovered"], r["max_push_bracket"], 0)])
    sec.add(Table(["controller [inputs]", "ride: time upright (s)", "ride: distance (m)",
                   "ride: speed error RMS (m/s)", "tilt: time upright (s)", "peak |F_T| (N)", "ride verdict",
                   "tilt verdict", "speed command"], scen,
                  caption="Side by side on the report's scenarios: the report's open loop vs active feedback"))
    sec.add(Table(["controller [inputs]", "ok fraction", "ok 95 % interval", "upright fraction",
                   "upright 95 % interval", "MC samples", "largest recoverable tilt (rad) [first failure]",
                   "largest recoverable push (N) [first failure]"], robust,
                  caption="Side by side on the Monte Carlo samples and the recovery searches"))
    for v in _verdict(rows) + rider_verdict(ctx):  # who a person could ride: the rider section's finding
        sec.text(v, kind="note")
    for e in missing:
        sec.add(Unavailable(e.label, e.unavailable or str(e.error)))
    metrics = [{**r, "upright_fraction_ci": None, "ok_fraction_ci": None} for r in rows]
    for m, r in zip(metrics, rows, strict=True):
        if r.get("upright_fraction") is not None:
            m["upright_fraction_ci"] = r["upright_fraction_ci"]
        if r.get("ok_fraction") is not None:
            m["ok_fraction_ci"] = r["ok_fraction_ci"]
    sec.add(ctx.figure(plot_recommendation([r["label"] for r in rows], metrics, PANELS,
                                           title="The case for active feedback, side by side"),
                       "recommendation", "Every controller on the same scenarios and Monte Carlo samples "
                                         "(n/a: not computed on this build)"))
    sec.summary["controllers"] = {r["key"]: {k: v for k, v in r.items() if k not in ("key",)} for r in rows}
    sec.summary["verdict"] = _verdict(rows) + rider_verdict(ctx)
    sec.summary["not_available"] = {e.key: e.unavailable or str(e.error) for e in missing} or None
    if sec.summary["not_available"] is None:
        del sec.summary["not_available"]
    return sec


def conclusion_section(ctx: ReportContext) -> Section:
    """The report's conclusion in numbers, from the other sections of this build."""
    sections = {s.id: s for s in ctx.cache.get("sections", [])}
    sec = Section("summary", "Summary: the case for active feedback")
    rows = []
    poles = sections.get("open-loop-poles")
    if poles is not None and "unstable_pole" in poles.summary:
        lam = poles.summary["unstable_pole"]
        rows.append(["open-loop unstable pole", f"+{lam:.4f} rad/s",
                     f"errors double every {math.log(2.0) / lam:.3f} s"])
    t2 = sections.get("table2")
    if t2 is not None and "rows" in t2.summary:
        best = next((r for r in t2.summary["rows"] if r["thrust"] == REPORT_THRUST), None)
        rows.append(["Table 2 reproduced", f"{t2.summary['rows_ok']}/{t2.summary['rows_total']} rows",
                     f"largest tip-distance difference {100 * t2.summary['max_rel_x']:.2f} %"])
        if best is not None:
            rows.append([f"report's best open loop ({REPORT_THRUST:.5f} N, {REPORT_BETA:g} rad), linear model",
                         f"tips at {best['time']:.2f} s",
                         f"after {best['x']:.2f} m ({best['direction']})"])
    sens = sections.get("sensitivity")
    if sens is not None and "fitted_dt_per_efold" in sens.summary:
        per_decade = abs(sens.summary["fitted_dt_per_efold"]) * math.log(10.0)
        rows.append(["upright time per decimal of thrust", f"{per_decade:.3f} s", "each factor 10 of thrust precision"])
    rec = sections.get("recommendation")
    if rec is not None and "controllers" in rec.summary:
        for r in rec.summary["controllers"].values():
            uf = r.get("upright_fraction")
            ci = r.get("upright_fraction_ci")
            value = (f"{100 * uf:.1f} % upright" if uf is not None else "Monte Carlo not run")
            okf, okci = r.get("ok_fraction"), r.get("ok_fraction_ci")
            if okf is not None:
                value += f", {100 * okf:.1f} % ok"
            meaning = (f"upright 95 % interval {100 * ci[0]:.1f}-{100 * ci[1]:.1f} %; " if ci else "") + \
                      (f"ok 95 % interval {100 * okci[0]:.1f}-{100 * okci[1]:.1f} %; " if okci else "") + \
                      f"{recovers(r)}; " + \
                      ("ride ok" if r.get("ride_ok") else
                       f"ride failed: {failure_words(r.get('ride_failed') or [])}") + \
                      f"; {r.get('capability', '')}"
            rows.append([r["label"], value, meaning])
    sec.add(Table(["finding", "value", "meaning"], rows, caption="Computed in this build"))
    if rec is not None and rec.summary.get("verdict"):
        for v in rec.summary["verdict"]:
            sec.text(v, kind="note")
    else:
        reason = None
        if rec is not None:
            reason = rec.summary.get("not_available") or rec.summary.get("failed")
        sec.add(Unavailable("Closed-loop comparison", str(reason or "the recommendation section did not run")))
    sec.summary["findings"] = [{"finding": r[0], "value": r[1], "meaning": r[2]} for r in rows]
    return sec

