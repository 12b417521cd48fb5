r"""Section: with a rider -- can a person ride each controller of the report?

Every controller of the report is judged with its rider in the loop by the one analysis of
:func:`segctrl.rideability.rideability` (what ``segctrl rider DESIGN`` prints): rideable or not and
why, the rider delay margin (the smallest rider delay at which the coupled rider-vehicle loop loses
stability), the feel (the steady lean per km/h) and the coupled loop's wished speed step. The rider
is each design's ``[rider]`` table, the default rider without one. A controller with no linear law
(the MPCs, an open loop) is not judged here: ``segctrl simulate DESIGN --rider`` rides it.

The report's default controllers do not include a design that turns a lean into speed, so the
section adds the shipped ``designs/ride.toml`` as the rideable reference (and says so) when the
report does not cover it already. For the reference and for every judged design whose lean sets a
speed (:data:`MAX_MAPS` at most), it draws

* the coupled loop's speed step for riders of :data:`STEP_DELAYS` (the linear lift of
  :func:`segctrl.rideability.speed_step`, :data:`STEP_HORIZON_S` s),
* the rideability region over rider delay x rider gain (:data:`REGION_DELAYS` x :data:`REGION_GAINS`):
  each cell stable and damped, stable but ringing (least damping below
  :data:`segctrl.rideability.MIN_DAMPING`), or lost (at its delay or a smaller one: a regain at a
  larger delay does not count, as for the margin), on the coarse lift (h = dt, which puts the loss of
  stability within a millisecond of the fine one: tests/test_rideability.py),

and for the reference one ride on the nonlinear plant with its rider (its wish 0 -> 18 km/h -> stop,
:func:`segctrl.simulate.scenario.rider_scenario`'s length), at RK4 substeps of :data:`RIDE_SUBSTEP_S`
(``segctrl simulate ride --rider --substep 0.005``: the default 1 ms gave the same top speed within
1 mm/s and the same distance within 0.1 mm, at 3.6 times the CPU).

Cost, measured on the default report (time.process_time of :func:`rider_section` after the controllers
are built, on the shared 2-core development machine, 2026-12-25): 3.8-4.5 s of CPU -- the ride with its
figure 1.9 s, the nine judgements (eight controllers and the reference) about 1.2 s, the region with its
figure 0.5 s, the speed steps with theirs 0.3 s.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from segctrl.controllers.common import driven_inputs
from segctrl.design import Design, load_design
from segctrl.estimation.settings import loop_from_design
from segctrl.plotting.rider import plot_ride, plot_rideability_region, plot_rider_steps
from segctrl.report.catalog import controller_entries, designs_dir
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, SectionUnavailable, Table, Unavailable
from segctrl.rideability import (
    MARGIN_SEARCH_S,
    MIN_DAMPING,
    RIDER_DELAY_RANGE,
    Rideability,
    least_damping,
    one_blas_thread,
    rideability,
    spectral_radius,
    speed_step,
    vehicle_loop,
)
from segctrl.rider.settings import RiderSettings, rider_settings
from segctrl.simulate.closedloop import simulate
from segctrl.simulate.scenario import Scenario, rider_scenario

__all__ = ["MAX_MAPS", "REFERENCE", "REGION_DELAYS", "REGION_GAINS", "RIDE_SUBSTEP_S", "STEP_DELAYS",
           "STEP_HORIZON_S", "region", "ride", "rider_section", "rider_verdict"]

#: The shipped design the section adds as the rideable reference (designs/ride.toml).
REFERENCE = "ride"
#: Rider delays (s) of the speed-step figure.
STEP_DELAYS: tuple[float, ...] = (0.10, 0.15, 0.25)
#: Length (s) of the drawn speed steps.
STEP_HORIZON_S = 15.0
#: Rider delays (s) of the rideability region: 0.05 to 0.60 s in steps of 0.05 s.
REGION_DELAYS: tuple[float, ...] = tuple(round(0.05 * k, 2) for k in range(1, 13))
#: Rider gains (rad of lean per m/s of speed error) of the region: 0.1 to 1.6, evenly on a log scale.
REGION_GAINS: tuple[float, ...] = tuple(float(g) for g in np.geomspace(0.1, 1.6, 9))
#: RK4 substep (s) of the reference's ride.
RIDE_SUBSTEP_S = 0.005
#: Most designs drawn in the speed-step and region figures (the reference first).
MAX_MAPS = 3

#: How a vehicle answers a held lean (:func:`segctrl.rideability.steady_lean`), where it sets no speed.
_NO_FEEL = {"position": "none: it holds its position", "speed_hold": "none: it holds its own speed",
            "cancels": "none: it cancels the lean", "accelerates": "none: a held lean accelerates it",
            "unstable": "none: unstable by itself"}
#: The reasons (:data:`segctrl.rideability.REASONS`) in a few words, for the recommendation's sentence.
_SHORT = {"no_linear_law": "no linear law", "vehicle_unstable": "unstable by itself",
          "fights_rider": "fights the rider", "wrong_way": "runs the wrong way",
          "rider_oscillation": "oscillates with the rider", "too_much_lean": "needs more lean than a rider holds"}


def _reference(ctx: ReportContext) -> Design:
    folder = designs_dir()
    if folder is None or not (folder / f"{REFERENCE}.toml").is_file():
        raise SectionUnavailable(f"the shipped design {REFERENCE}.toml is missing")
    return ctx.cached("rider:reference", lambda: load_design(folder / f"{REFERENCE}.toml"))


def _judge(e: Any) -> tuple[Rideability | None, Design | None, str | None]:
    """One report controller with its rider: (rideability, the design analysed, why not analysed).

    A controller whose built law has no linear form (the MPCs) or drives nothing (an open loop) has nothing
    to analyse, as :func:`segctrl.rideability.rideability` finds for its design; it is not rebuilt for that.
    """
    form = e.controller.linear_form()
    if form is None or not driven_inputs(form):
        rider = rider_settings(e.design)
        return Rideability(e.key if e.design is None else e.design.name, rider, linear=False,
                           reasons=("no_linear_law",)), e.design, None
    if e.design is None:  # a controller object built in Python: no design file
        return None, None, "built in Python: no design file to analyse (segctrl rider analyses a design)"
    design = e.design if e.design.params == e.params else replace(e.design, params=e.params)
    return rideability(design), design, None


def _margin_text(r: Rideability) -> str:
    m = r.rider_delay_margin_s
    if not r.linear:
        return "n/a"
    if m is None:
        return f"stable for every delay up to {MARGIN_SEARCH_S:g} s"
    return "0: unstable without a delay" if m == 0.0 else f"{m:.3f} s"


def _feel_text(r: Rideability) -> str:
    if not r.linear:
        return "n/a"
    if r.lean_per_speed_deg_per_kmh is None:
        return _NO_FEEL.get(r.response, "none")
    top = r.rider.top_speed_kmh if r.rider.speed_profile is None else None
    at = f" ({abs(r.lean_at_top_speed_deg or 0.0):.1f} deg at {top:g} km/h)" if top is not None else ""
    return f"{r.lean_per_speed_deg_per_kmh:.2f} deg per km/h{at}"


def _step_text(r: Rideability) -> str:
    s = r.speed_step
    if not r.linear or s.get("rise_time_s") is None:
        return "n/a"
    settle = s.get("settling_time_s")
    return (f"rise {s['rise_time_s']:.2f} s, overshoot {100 * (s.get('overshoot') or 0.0):.0f} %, "
            + (f"settles in {settle:.2f} s" if settle is not None else "does not settle"))


def _verdict_text(r: Rideability) -> str:
    if not r.linear:
        return "not judged"
    return "yes" if r.rideable else "no"


def _why(r: Rideability) -> str:
    if not r.linear:
        return r.explain("no_linear_law") + ": segctrl simulate DESIGN --rider rides it with the rider in the loop"
    return "; ".join(r.explain(n) for n in r.reasons) or "none: rideable"


def _vehicle(ctx: ReportContext, design: Design) -> Any:
    """The design's linear closed loop with the lean as input (:func:`segctrl.rideability.vehicle_loop`), once."""
    vehicle = ctx.cached(f"rider:vehicle:{design.name}", lambda: vehicle_loop(design))
    if vehicle is None:
        raise SectionUnavailable(f"{design.name}: no linear law")
    return vehicle


def region(vehicle: Any, rider: RiderSettings) -> dict[str, Any]:
    """The rideability region of a vehicle (:func:`segctrl.rideability.vehicle_loop`) with ``rider`` over
    :data:`REGION_DELAYS` x :data:`REGION_GAINS` (the rider's gain and delay replaced, his lead and lags kept).

    Returns
    -------
    dict
        ``delays`` (s), ``gains`` (rad per m/s), ``classes`` (gains x delays: 0 lost at this delay or a
        smaller one, 1 stable but ringing, 2 stable and damped; :data:`segctrl.plotting.rider.REGION_CLASSES`).
    """
    classes = np.zeros((len(REGION_GAINS), len(REGION_DELAYS)), dtype=int)
    with one_blas_thread():
        for i, gain in enumerate(REGION_GAINS):
            r = rider.replace(gain=gain)
            for j, tau in enumerate(REGION_DELAYS):
                if spectral_radius(vehicle, r, tau, 1) >= 1.0:
                    break  # lost here: larger delays count as lost (a regain does not count)
                classes[i, j] = 2 if least_damping(vehicle, r, tau, 1) >= MIN_DAMPING else 1
    return {"delays": list(REGION_DELAYS), "gains": list(REGION_GAINS), "classes": classes.tolist()}


def _steps(vehicle: Any, rider: RiderSettings) -> dict[float, dict[str, Any]]:
    with one_blas_thread():
        return {tau: speed_step(vehicle, rider.replace(delay=tau), horizon=STEP_HORIZON_S) for tau in STEP_DELAYS}


def ride(design: Design) -> dict[str, Any]:
    """One ride of ``design`` with its rider on the nonlinear plant (``simulate --rider``'s run, at
    :data:`RIDE_SUBSTEP_S` substeps): the run's summary and its traces (``t``, ``wish``, ``speed``,
    ``lean``, ``thrust``)."""
    rider = rider_settings(design)
    scenario = rider_scenario(design.section("scenario") or Scenario(), rider)
    res = simulate(loop_from_design(design, None), design.params, scenario, substep=RIDE_SUBSTEP_S)
    summary = res.summary()
    keep = {k: summary.get(k) for k in ("ok", "failed", "tipped", "max_speed", "speed_tracking_rms", "final_x",
                                        "peak_thrust", "settled", "t_end")}
    wish = res.wish if res.wish is not None else np.zeros_like(res.t)
    keep.update(rider=rider.to_dict(), substep_s=RIDE_SUBSTEP_S, speed_cap_m_s=scenario.speed_max,
                max_lean_rad=float(np.max(np.abs(res.lean))), lean_max_rad=rider.lean_max,
                thrust_max_n=float(res.limits[0]))
    traces = {"t": res.t, "wish": wish, "speed": res.states[:, 1], "lean": res.lean, "thrust": res.inputs[:, 0]}
    return {"summary": keep, "traces": traces}


def rider_section(ctx: ReportContext) -> Section:
    """Rideable or not and why, the rider delay margin, the feel, the speed step; figures; one ride."""
    sec = Section("rider", "With a rider")
    entries = controller_entries(ctx)
    if not any(e.ok for e in entries):
        raise SectionUnavailable("no controller was built")
    note = ctx.ideal_plant_note("The rider's analysis (the linear coupled loop) and the ride study")
    if note:
        sec.text(note, kind="note")
    if ctx.options.estimator not in (None, "none"):
        sec.text(f"--estimator {ctx.options.estimator} is not applied here: each design is analysed on its own "
                 "[estimator] table, as segctrl rider DESIGN analyses it.", kind="note")
    lo, hi = RIDER_DELAY_RANGE
    d = RiderSettings()
    sec.text("Nobody sends a speed command to a transporter: the rider leans forward to go and back to stop, and "
             "perceives his speed error and its rate a delay later (a human-operator model after McRuer's "
             "crossover model, Yp = K e^(-tau s) (T_L s + 1)/(T_I s + 1)/(T_N s + 1), leaning the rider-handlebar "
             "body: the lean adds to beta). Each controller is judged with its design's rider ([rider], else the "
             f"default rider: delay {d.delay:g} s, gain {d.gain:g} rad per m/s, lead {d.lead:g} s, lag {d.lag:g} s, "
             f"neuromuscular lag {d.neuromuscular:g} s, lean up to {math.degrees(d.lean_max):.0f} deg) on the "
             "linear coupled loop, as segctrl rider DESIGN: rideable when a held lean gives a steady forward speed "
             "(the vehicle does not fight the rider), the wished top speed needs no more lean than the rider "
             f"holds, and the coupled loop is stable and damped (damping >= {MIN_DAMPING:g}) for every rider delay "
             f"{lo:g}-{hi:g} s. The rider delay margin is the smallest rider delay at which the coupled loop loses "
             "stability; the feel is the steady lean a rider holds per km/h.")
    judged: list[tuple[str, str, Rideability, Design | None]] = []
    for e in entries:
        if not e.ok:
            sec.add(Unavailable(e.label, e.unavailable or str(e.error)))
            continue
        res, design, why_not = _judge(e)
        if res is None:
            sec.add(Unavailable(e.label, str(why_not)))
            continue
        judged.append((e.key, e.label, res, design))
    covered = any(d is not None and d.name == REFERENCE for _, _, _, d in judged)
    added = False
    if not covered:
        try:
            reference = _reference(ctx)
        except SectionUnavailable as exc:
            sec.add(Unavailable(f"The rideable reference {REFERENCE}.toml", str(exc)))
            sec.summary.setdefault("not_available", {})["reference"] = str(exc)
        else:
            judged.append((REFERENCE, f"{REFERENCE}.toml (the rideable reference, added by this section)",
                           rideability(reference), reference))
            added = True
    rows = [[label, _verdict_text(r), _why(r), _margin_text(r), _feel_text(r), _step_text(r),
             f"{r.rider.delay:g} s, {r.rider.gain:g} rad per m/s"] for _, label, r, _ in judged]
    sec.add(Table(["controller", "rideable", "why", "rider delay margin", "feel (steady lean)",
                   "wished speed step (coupled loop)", "rider (delay, gain)"], rows,
                  caption="Each controller with its rider, the linear coupled loop (segctrl rider DESIGN)"))
    if added:
        sec.text(f"The report's controllers do not include {REFERENCE}.toml, the shipped design a person can ride "
                 "(pitch PD and a speed P on F_T: a held lean sets the speed), so this section adds it as the "
                 "rideable reference; it is not part of the other sections.", kind="note")
    sec.summary["controllers"] = {key: {"label": label, **r.to_dict()} for key, label, r, _ in judged}
    sec.summary["rideable"] = [key for key, _, r, _ in judged if r.rideable and not (added and key == REFERENCE)]
    sec.summary["not_judged"] = [key for key, _, r, _ in judged if not r.linear]
    ref = next(((r, d) for _, _, r, d in judged if d is not None and d.name == REFERENCE), None)
    sec.summary["reference"] = {"design": REFERENCE, "added": added,
                                "rideable": None if ref is None else ref[0].rideable}
    drawn = [(label, r, d) for _, label, r, d in sorted(judged, key=lambda j: j[0] != REFERENCE)
             if d is not None and r.linear and r.response == "speed"][:MAX_MAPS]
    sec.part("The coupled loop's speed step", lambda: _step_part(ctx, sec, drawn))
    sec.part("The rideability region", lambda: _region_part(ctx, sec, drawn))
    sec.part("A ride with the rider", lambda: _ride_part(ctx, sec, None if ref is None else ref[1]))
    return sec


def _name(label: str, r: Rideability) -> str:
    return label.split(" (the rideable reference")[0] if r.design == REFERENCE else label


def _step_part(ctx: ReportContext, sec: Section, drawn: list[tuple[str, Rideability, Design]]) -> None:
    if not drawn:
        raise SectionUnavailable("no design of this report turns a held lean into speed")
    steps = {_name(label, r): _steps(_vehicle(ctx, d), r.rider) for label, r, d in drawn}
    sec.add(ctx.figure(plot_rider_steps(steps, title="The coupled loop's answer to a wished speed step of 1 m/s"),
                       "rider_speed_step",
                       "The coupled rider-vehicle loop (linear, the rider's delay exact) for a wished speed step of "
                       f"1 m/s, riders of {', '.join(f'{d:g}' for d in STEP_DELAYS)} s delay (each design's rider "
                       "otherwise): the speed and the rider's lean"))
    sec.summary["speed_steps"] = {name: {f"{tau:g}": {k: s[k] for k in ("rise_time_s", "overshoot",
                                                                        "settling_time_s")}
                                         for tau, s in by.items()} for name, by in steps.items()}


def _region_part(ctx: ReportContext, sec: Section, drawn: list[tuple[str, Rideability, Design]]) -> None:
    if not drawn:
        raise SectionUnavailable("no design of this report turns a held lean into speed")
    maps = {_name(label, r): region(_vehicle(ctx, d), r.rider) for label, r, d in drawn}
    first = drawn[0][1].rider
    sec.add(ctx.figure(plot_rideability_region(REGION_DELAYS, REGION_GAINS,
                                               {n: m["classes"] for n, m in maps.items()},
                                               rider=(first.delay, first.gain), delay_range=RIDER_DELAY_RANGE,
                                               title="Where the coupled loop rides: rider delay x rider gain"),
                       "rider_region",
                       f"Rideability region over rider delay ({REGION_DELAYS[0]:g}-{REGION_DELAYS[-1]:g} s) x rider "
                       f"gain ({REGION_GAINS[0]:g}-{REGION_GAINS[-1]:g} rad per m/s, log scale), the rider's lead "
                       "and lags as his design's: stable and damped (damping of the dominant modes >= "
                       f"{MIN_DAMPING:g}), stable but ringing, or lost at that delay or a smaller one (the coupled "
                       "loop lifted over one period at h = dt). The marker is the design's rider; only where a "
                       "held lean sets a speed (the feel does not depend on the rider)."))
    sec.summary["region"] = maps


def _ride_part(ctx: ReportContext, sec: Section, design: Design | None) -> None:
    if design is None:
        raise SectionUnavailable(f"{REFERENCE}.toml is not among the designs judged")
    got = ctx.cached("rider:ride", lambda: ride(design))
    s, tr = got["summary"], got["traces"]
    r = s["rider"]
    sec.add(ctx.figure(plot_ride(tr["t"], tr["wish"], tr["speed"], tr["lean"], tr["thrust"],
                                 lean_max=s["lean_max_rad"], thrust_max=s["thrust_max_n"],
                                 speed_cap=s["speed_cap_m_s"],
                                 title=f"{design.name} with its rider, who wishes {_wish_words(r)}"),
                       "rider_ride",
                       f"{design.name} on the nonlinear plant with its rider in the loop (delay {r['delay']:g} s, "
                       f"gain {r['gain']:g} rad per m/s): his wished speed and the speed, his lean, the thrust "
                       f"(segctrl simulate {design.name} --rider, RK4 at {RIDE_SUBSTEP_S * 1e3:g} ms substeps; "
                       "this design only: one ride fits the report's time budget)"))
    rms = s["speed_tracking_rms"]
    sec.add(Table(["design", "verdict", "max speed (km/h)", "tracking RMS (m/s)", "max lean (deg)",
                   "peak |F_T| (N)", "distance (m)"],
                  [[design.name, "ok" if s["ok"] else "failed: " + ", ".join(s["failed"]), 3.6 * s["max_speed"],
                    "n/a" if rms is None else rms, math.degrees(s["max_lean_rad"]), s["peak_thrust"],
                    s["final_x"]]],
                  caption="The ride's verdict: upright, speed within the top speed, tracking the rider's wish "
                          "(capped at the top speed) on its plateaus, settled after it"))
    sec.summary["ride"] = {"design": design.name, **s}


def _wish_words(r: dict[str, Any]) -> str:
    """A rider's wish (:meth:`RiderSettings.to_dict`) in words."""
    if r["wish"] == "distance":
        return f"to ride {r['distance']:g} m and stop"
    if r["wish"] == "stop":
        return f"to stop from {r['top_speed_kmh']:g} km/h"
    if r.get("speed_profile"):
        return "his speed profile"
    return f"0 -> {r['top_speed_kmh']:g} km/h -> stop"


def rider_verdict(ctx: ReportContext) -> list[str]:
    """The sentence of the recommendation on who a person could ride, read from this build's rider section
    (empty when it did not run or has no result)."""
    sec = next((s for s in ctx.cache.get("sections", []) if s.id == "rider"), None)
    if sec is None or "controllers" not in sec.summary:
        return []
    ctrls = sec.summary["controllers"]
    ref = sec.summary.get("reference", {})
    own = {k: c for k, c in ctrls.items() if not (ref.get("added") and k == REFERENCE)}
    yes = [c["label"] for k, c in own.items() if k in sec.summary["rideable"]]
    no = [f"{c['label']} ({', '.join(_SHORT.get(n, n) for n in c['reasons'])})" for k, c in own.items()
          if c["linear"] and not c["rideable"]]
    unjudged = [c["label"] for k, c in own.items() if not c["linear"]]
    who = ", ".join(yes) if yes else "none of this report's controllers"
    text = ("With a rider in the loop (the section \"With a rider\": each design's rider, the linear coupled loop), "
            f"a person could ride {who}")
    if no:
        text += f"; not {', '.join(no)}"
    if unjudged:
        text += f"; not judged there (no linear law: segctrl simulate DESIGN --rider rides them): {', '.join(unjudged)}"
    if ref.get("added") and REFERENCE in ctrls:
        c = ctrls[REFERENCE]
        m = c.get("rider_delay_margin_s")
        text += (f"; the section's reference {REFERENCE}.toml is " + ("rideable" if c["rideable"] else "not rideable")
                 + (f" (rider delay margin {m:.2f} s" if m is not None else " (stable for every rider delay")
                 + (f", {c['lean_per_speed_deg_per_kmh']:.2f} deg of lean per km/h)"
                    if c.get("lean_per_speed_deg_per_kmh") is not None else ")"))
    return [text + "."]
