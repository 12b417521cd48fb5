r"""Section: where balance runs out -- the operating envelope, and the pushback that keeps a rider inside it.

On the slip plant's motor envelope (:mod:`segctrl.envelope`, what ``segctrl envelope DESIGN`` prints) for
the shipped ``designs/ride_pushback.toml`` (designs/ride.toml with ``[controller.pushback]``) on the
report's transporter:

* the envelope over speed x slope for light, median and heavy riders (:data:`GRID`: a coarse grid, one
  push level beside the reference push, no refinement; the probes at :data:`SUBSTEP_S`), with the nosedive
  speed and the speed limit per slope and mass;
* the rides of its rider wishing for 30 km/h (:func:`segctrl.envelope.pushback_study`, run 0), with and
  without the pushback, drawn against the envelope's lines on the flat;
* the Monte Carlo of :data:`MC_RUNS` riders over slopes and battery sag with and without the pushback
  (the same study's runs 1..): the fraction of nosedives with 95 % Wilson intervals.

The section always runs on the slip plant (the ideal plant has no torque-speed limit: nothing runs out).

Cost, measured (time.process_time of :func:`envelope_section` in a report of this section alone, on the
shared 2-core development machine, 2026-12-25): 4.4 s of CPU at a moderate load; 5.3-6.3 s at a load average
of 7 on the 2 cores (the envelope's probes 0.9-1.2 s, its figure 0.8-1.0 s, the rides and the Monte Carlo
2.2-2.9 s, the rides' figure 0.2 s, the rest the figures' rendering). Wiring it into the report is one line
of :func:`segctrl.report.builder._sections` (after "With a rider")::

    ("Where balance runs out: the envelope and pushback", base + "envelope:envelope_section"),
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from segctrl.controllers.registry import controller_from_design
from segctrl.design import Design, load_design
from segctrl.envelope import (
    MC_MASS_KG,
    MC_SAG,
    MC_SLOPE_PERCENT,
    PUSHBACK_RAMP,
    EnvelopeGrid,
    envelope,
    nosedive_fractions,
    pushback_study,
    ride_summary,
)
from segctrl.plant.registry import plant_spec
from segctrl.plotting.envelope import plot_envelope, plot_pushback_rides
from segctrl.report.catalog import designs_dir
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, SectionUnavailable, Table

__all__ = ["GRID", "MC_RUNS", "MEASURED_CPU_S", "REFERENCE", "SUBSTEP_S", "envelope_part", "envelope_section",
           "pushback_part"]

#: The shipped design of the section.
REFERENCE = "ride_pushback"
#: The envelope's grid: speeds (km/h), slopes (%), rider masses (kg: riders of 50, 80 and 110 kg).
GRID = EnvelopeGrid((0.0, 8.0, 16.0, 24.0), (0.0, 10.0), (51.5, 81.5, 111.5))
#: RK4 substep (s) of the envelope's probes and of the rides: the controller's sample time (one substep
#: per sample). The rides' top speeds at 10 ms agree with 1 ms and 5 ms within 0.02 km/h, the envelope's
#: speed limits and largest pushes on this grid are the same at 1, 5 and 10 ms (measured, 2026-12-25).
SUBSTEP_S = 0.01
#: Riders of the nosedive Monte Carlo.
MC_RUNS = 12
#: CPU seconds of :func:`envelope_section` at a moderate load, measured as stated in the module docstring.
MEASURED_CPU_S = 4.4


def _reference() -> Design:
    folder = designs_dir()
    if folder is None or not (folder / f"{REFERENCE}.toml").is_file():
        raise SectionUnavailable(f"the shipped design {REFERENCE}.toml is missing")
    return load_design(folder / f"{REFERENCE}.toml")


def _kmh(v: Any) -> str:
    return "beyond the grid" if v is None or not math.isfinite(float(v)) else f"{float(v):.1f}"


def envelope_part(ctx: ReportContext, sec: Section, design: Design) -> dict[str, Any]:
    """The envelope of ``design``'s balance law on :data:`GRID`: figure, table; its JSON."""
    ctrl = controller_from_design(design)
    env = ctx.cached("envelope:grid", lambda: envelope(ctrl, design.params, GRID, slip=plant_spec(design),
                                                        push_steps=1, rounds=0, substep=SUBSTEP_S))
    out = env.to_dict()
    sec.add(ctx.figure(plot_envelope(GRID.speed_kmh, GRID.slope_percent, GRID.rider_mass_kg, env.headroom_N,
                                     env.max_push_N, env.nosedive_speed_kmh, env.speed_limit_kmh,
                                     reference_push_N=env.reference_push_N, top_speed_kmh=env.extra["top_speed_kmh"],
                                     title=f"{design.name}: where balance runs out (slip plant)"),
                       "envelope", f"The safe region of {design.name} over speed and slope for riders of 50, 80 and "
                                   "110 kg (rider_mass with the 1.5 kg handlebar): the largest push recovered where "
                                   "the headroom is positive, the nosedive speed (the headroom gone) and the speed "
                                   f"limit (the {env.reference_push_N:g} N, 0.2 s push still recovered); a coarse "
                                   "grid (segctrl envelope DESIGN --speeds 0,8,16,24 --slopes 0,10 --push-steps 1 "
                                   "--rounds 0)"))
    rows = [[f"{s:g}", f"{m - 1.5:g}", _kmh(out["nosedive_speed_kmh"][i][j]), _kmh(out["speed_limit_kmh"][i][j])]
            for i, s in enumerate(GRID.slope_percent) for j, m in enumerate(GRID.rider_mass_kg)]
    sec.add(Table(["slope (%)", "rider (kg)", "nosedive speed (km/h)", "speed limit (km/h)"], rows,
                  caption="Where balance runs out on the report's transporter (motor: "
                          f"{env.extra['motor_stall_torque_Nm']:g} N m stall, no-load "
                          f"{env.extra['motor_no_load_speed_rad_s']:g} rad/s, F_max {env.extra['thrust_max_N']:g} N)"))
    return out


def pushback_part(ctx: ReportContext, sec: Section, design: Design, env: dict[str, Any]) -> dict[str, Any]:
    """The rides with and without the pushback and the nosedive Monte Carlo: figure, tables; their JSON."""
    study = ctx.cached("envelope:pushback", lambda: pushback_study(design, MC_RUNS, substep=SUBSTEP_S))
    rides = {k: ride_summary(study[k]) for k in ("with_pushback", "without_pushback")}
    j = int(np.argmin(np.abs(np.asarray(GRID.rider_mass_kg) - float(design.params.rider_mass))))
    i = GRID.slope_percent.index(0.0)
    limit, nose = env["speed_limit_kmh"][i][j], env["nosedive_speed_kmh"][i][j]
    b_with, b_without = study["with_pushback"], study["without_pushback"]
    assert b_with.t is not None and b_with.states is not None and b_without.states is not None
    sec.add(ctx.figure(plot_pushback_rides([b_with.t, b_without.t], [b_with.states[0, :, 1], b_without.states[0, :, 1]],
                                           [b_with.states[0, :, 2], b_without.states[0, :, 2]],
                                           ["with pushback", "without pushback"], wish=b_without.wish[0]
                                           if b_without.wish is not None else None, t_wish=b_without.t,
                                           speed_limit_kmh=limit, nosedive_speed_kmh=nose,
                                           title=f"A rider who wishes for {study['wish_kmh']:g} km/h"),
                       "envelope_rides",
                       f"{design.name}'s rider (the design's [rider], {design.params.rider_mass:g} kg) wishes for "
                       f"{study['wish_kmh']:g} km/h (after 2 s standing, {PUSHBACK_RAMP:g} m/s^2 up, held) on the "
                       "flat, on the slip plant: with the pushback the platform tilts back (its pitch goes nose "
                       "up) and the rider slows; without it he rides on to the motor's limit and nosedives"))
    sec.add(Table(["ride", "verdict", "max speed (km/h)", "upright for (s)"],
                  [[label, "ok" if r["ok"] else ("nosedive" if r["nosedive"] else "failed"), r["max_speed_kmh"],
                    r["time_upright_s"]] for label, r in (("with pushback", rides["with_pushback"]),
                                                          ("without pushback", rides["without_pushback"]))],
                  caption=f"The two rides; the envelope's speed limit on the flat for this rider: {_kmh(limit)} km/h"))
    mc = nosedive_fractions(study)
    rows = []
    for key, label in (("with_pushback", "with pushback"), ("without_pushback", "without pushback")):
        f = mc[key]
        rows.append([label, f"{f['nosedives']} / {mc['runs']}", f"{100 * f['fraction']:.1f} %",
                     f"{100 * f['wilson95'][0]:.1f}-{100 * f['wilson95'][1]:.1f} %", f["tipped_backward"], f["ok"]])
    sec.add(Table(["", "nosedives", "fraction", "95 % Wilson interval", "tipped backward", "ok"], rows,
                  caption=f"{mc['runs']} riders (delay, gain, lag sampled as segctrl montecarlo --rider does; mass "
                          f"{MC_MASS_KG[0] - 1.5:g}-{MC_MASS_KG[1] - 1.5:g} kg) wishing for {study['wish_kmh']:g} "
                          f"km/h on slopes {MC_SLOPE_PERCENT[0]:g} to {MC_SLOPE_PERCENT[1]:g} % with battery sag "
                          f"{MC_SAG[0]:g}-{MC_SAG[1]:g}, the same samples with and without the pushback "
                          "(segctrl envelope DESIGN --montecarlo N)"))
    return {"rides": rides, "nosedive_montecarlo": mc}


def envelope_section(ctx: ReportContext) -> Section:
    """The envelope of designs/ride_pushback.toml, its two rides and the nosedive Monte Carlo."""
    sec = Section("envelope", "Where balance runs out: the envelope and pushback")
    design = replace(_reference(), params=ctx.params)  # the shipped law on the report's transporter
    carried = controller_from_design(design).pushback()
    settings = carried[0] if carried is not None else None
    sec.text("A balancing controller keeps its rider upright by driving the base back under him, and needs thrust "
             "beyond what steady riding takes. The motor gives less the faster it turns (back-EMF against the "
             "battery voltage), so at speed, uphill, with a heavy rider or a sagging battery nothing is left: the "
             "nosedive. The envelope is computed on the slip plant's motor (segctrl envelope), whatever plant the "
             "rest of the report uses, for the shipped law of designs/ride_pushback.toml on the report's transporter "
             "(its first design's parameters).")
    if settings is not None:
        sec.text(f"Pushback ({design.name}): when the duty cycle (back-EMF plus the current's resistive drop, "
                 f"against the battery voltage) reaches {settings.duty:g}, the platform tilts back "
                 f"{settings.angle:g} rad ({math.degrees(settings.angle):.1f} deg) at {settings.rate:g} rad/s; it "
                 f"releases below {settings.duty_release:g}. The rider feels the tilt under his feet and stops "
                 "asking for more speed: while tilted he wishes at most the speed he has, and keeps that limit.")
    env = envelope_part(ctx, sec, design)
    got = pushback_part(ctx, sec, design, env)
    sec.summary["envelope"] = {"design": design.name, "grid": env["grid"],
                               "nosedive_speed_kmh": env["nosedive_speed_kmh"],
                               "speed_limit_kmh": env["speed_limit_kmh"], "substep_s": SUBSTEP_S,
                               "pushback": None if settings is None else settings.to_dict(), **got}
    return sec
