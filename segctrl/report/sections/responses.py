"""Parts of a controller section that run the closed-loop engine on the nonlinear plant.

The scenarios are the named ones of :mod:`segctrl.simulate.named_scenarios`, the same for
every controller, each 16 s long: two small-signal steps (speed command, push) and two large
nonlinear runs drawn with the actuator limits (0.2 rad tilt, the 0 -> 3 -> 5.5 m/s ride).

A linear controller runs all four in one call of the batch engine; a nonlinear one
(the MPCs) runs them one by one, so that its per-step solve times are recorded (on the
build's worker processes when it has them), and so does every controller on a plant other
than the ideal one (single runs keep the plant's own states, such as the slip plant's wheel).
The plant is the report's (:attr:`~segctrl.report.context.ReportContext.plant_type`): the
first design's ``[plant]``, ``--plant`` overriding its type.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.controllers.mpc_common import solve_time_budget
from segctrl.plant.registry import PLANTS, make_plant, plant_factory, plant_spec
from segctrl.plant.slip import SlipPlant
from segctrl.plotting.responses import plot_responses, plot_solve_times
from segctrl.report.background import Gathered
from segctrl.report.catalog import ControllerEntry, rebuild_args, rebuild_controller
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, SectionUnavailable, Table
from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.named_scenarios import SCENARIO_LABELS, T_END, named_scenarios
from segctrl.simulate.scenario import BatchScenario, Scenario
from segctrl.simulate.verdict import VerdictCriteria, verdict

__all__ = [
    "METRIC_COLUMNS",
    "T_END",
    "controller_runs",
    "factory_for",
    "plant_for",
    "plant_label",
    "prefetch_runs",
    "responses_part",
    "run_dict",
    "run_verdict",
    "slip_params_of",
    "solve_times_part",
    "stepped_run",
]

#: The step-response figures show the first seconds only.
STEP_WINDOW = 6.0

#: (metric key, column label) of the per-scenario tables.
METRIC_COLUMNS = (
    ("tipped", "tipped"), ("time_upright", "time upright (s)"), ("max_abs_theta", "max |theta| (rad)"),
    ("settling_time", "settling (s)"), ("peak_thrust", "peak |F_T| (N)"), ("peak_beta", "peak |beta| (rad)"),
    ("time_saturated", "saturated (fraction)"), ("speed_error", "speed error RMS (m/s)"), ("final_x", "final x (m)"),
)


def slip_params_of(ctx: ReportContext) -> Any:
    """The slip plant's parameters of the report's design (its ``[plant]`` table)."""
    return plant_spec(ctx.design).params_for("slip")


def plant_for(ctx: ReportContext, params: Any) -> Any:
    """The plant of single runs: None (the engine's ideal plant) or the report's plant at ``params``.

    The report's plant is the first design's (its ``[plant]`` table), ``--plant`` overriding
    its type (:attr:`~segctrl.report.context.ReportContext.plant_type`).
    """
    if ctx.default_plant:
        return None
    return make_plant(ctx.plant_type, params, ctx.plant_spec)


def factory_for(ctx: ReportContext) -> Any:
    """The batch engine's ``plant_factory``: None (ideal, compiled kernel) or the report's plant's."""
    if ctx.default_plant:
        return None
    return plant_factory(ctx.plant_type, ctx.plant_spec)


def plant_states_wanted(ctx: ReportContext) -> bool:
    """True when a section reads the plant's own states of single runs (the slip plant's wheel)."""
    return issubclass(ctx.plant_class, SlipPlant)


def plant_label(ctx: ReportContext) -> str:
    """The report's plant as named in captions: its registered name, or the class's ``name``."""
    kind = ctx.plant_type
    return kind if kind in PLANTS else f"{ctx.plant_class.name} ({kind})"  # type: ignore[attr-defined]


def run_dict(label: str, res: Any) -> dict[str, Any]:
    """What the plotting functions take from a ClosedLoopResult."""
    return {"label": label, "t": res.t, "states": res.states, "inputs": res.inputs,
            "tipped": bool(res.metrics.get("tipped", False))}


def stepped_run(controller: Any, params: Any, name: str, plant: Any = None) -> tuple[Any, np.ndarray, dict]:
    """One report scenario, stepped: (ClosedLoopResult, solve times ms, controller summary after it)."""
    controller.reset()
    res = simulate(controller, params, named_scenarios()[name], plant=plant)
    times = np.asarray(controller.solve_times(), dtype=float) * 1e3
    return res, times, controller.summary()


def stepped_run_job(args: tuple[str, str, str, Any], name: str, plant: Any = None) -> tuple[Any, np.ndarray, dict]:
    """Worker-process job: rebuild the controller from its design and run one scenario (on ``plant``)."""
    return stepped_run(rebuild_controller(args), args[3], name, plant)


def _runs_of(parts: dict[str, tuple[Any, np.ndarray, dict]]) -> dict[str, tuple[Any, np.ndarray]]:
    return {name: (res, times) for name, (res, times, _) in parts.items()}


def _last_summary(parts: dict[str, tuple[Any, np.ndarray, dict]]) -> dict[str, Any]:
    return parts[list(parts)[-1]][2]


def submit_per_key(ctx: ReportContext, e: ControllerEntry, job: Any, keys: Any,
                   extra: Any = None) -> dict[str, Any] | None:
    """Submit ``job(args, key, *extra(key), plant)`` per key to the build's workers.

    ``args`` rebuild the stepped controller in the worker and the plant of single runs
    travels with the job. Returns the pending results by key, or None when there are no
    workers or the controller cannot be rebuilt there (then the sections compute in
    this process).
    """
    args = rebuild_args(e)
    if ctx.background is None or args is None:
        return None
    plant = plant_for(ctx, e.params)
    return {k: ctx.background.submit(job, args, k, *(extra(k) if extra else ()), plant) for k in keys}


def prefetch_runs(ctx: ReportContext, e: ControllerEntry) -> None:
    """Submit a stepped controller's scenario runs to the build's workers (the plant travels with them)."""
    parts = submit_per_key(ctx, e, stepped_run_job, named_scenarios())
    if parts is None:
        return
    ctx.cache[f"runs:{e.key}"] = Gathered(parts, _runs_of)
    ctx.cache[f"runs_summary:{e.key}"] = Gathered(parts, _last_summary)


def controller_runs(ctx: ReportContext, e: ControllerEntry) -> dict[str, tuple[Any, np.ndarray]]:
    """Every report scenario for one controller: name -> (ClosedLoopResult, solve times ms)."""
    def go() -> dict[str, tuple[Any, np.ndarray]]:
        scen = named_scenarios()
        plant = plant_for(ctx, e.params)
        linear = e.controller.linear_form() is not None
        if linear and (plant is None or not plant_states_wanted(ctx)):
            b = simulate_batch(e.controller, e.params, list(scen.values()), keep_trajectories=True,
                               plant_factory=factory_for(ctx))
            return {name: (b.run(i), np.zeros(0)) for i, name in enumerate(scen)}
        # One by one: nonlinear controllers record solve times; single runs keep the slip
        # plant's own states (wheel rate), which batch results do not.
        parts = {name: stepped_run(e.controller, e.params, name, plant) for name in scen}
        ctx.cache[f"runs_summary:{e.key}"] = _last_summary(parts)
        return _runs_of(parts)
    return ctx.cached(f"runs:{e.key}", go)


def _run(ctx: ReportContext, e: ControllerEntry, name: str) -> Any:
    return controller_runs(ctx, e)[name]


def _window(run: dict[str, Any], t_max: float) -> dict[str, Any]:
    keep = np.asarray(run["t"]) <= t_max + 1e-9
    return {**run, "t": np.asarray(run["t"])[keep], "states": np.asarray(run["states"])[keep],
            "inputs": np.asarray(run["inputs"])[keep]}


def run_verdict(run: Any, controller: Any) -> dict[str, Any]:
    """A report run's verdict (:func:`segctrl.simulate.verdict.verdict`) with the controller's capability."""
    scenario = run.scenario if run.scenario is not None else Scenario()
    commanded = bool(BatchScenario.from_scenario(scenario).commanded[0])
    return verdict(run.metrics, VerdictCriteria.of(scenario), commanded=commanded,
                   tracks_speed=bool(controller.tracks_speed), controller=str(controller.name),
                   note=str(controller.speed_note))


def _metric_row(name: str, m: dict[str, Any]) -> list[Any]:
    """A table row; thrusts with the report's five decimals (a constant F_T of 86.07374 N stays legible)."""
    def cell(k: str) -> Any:
        v = m.get(k)
        return f"{float(v):.5f}" if k == "peak_thrust" and v is not None and np.isfinite(v) else v
    return [SCENARIO_LABELS[name]] + [cell(k) for k, _ in METRIC_COLUMNS]


def responses_part(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    """Small-signal steps and large nonlinear runs with limits, on the nonlinear plant."""
    lim = e.controller.limits_
    limits = {"thrust_max": lim.thrust_max, "beta_max": lim.beta_max}
    rows = []
    out = {}
    for group, names, title, caption in (
        ("steps", ("speed_step", "push_step"), "small-signal step responses",
         "step responses on the nonlinear plant: speed command 1 m/s, push 30 N"),
        ("nonlinear", ("tilt", "ride"), "nonlinear responses, actuator limits dashed",
         "nonlinear closed-loop responses (0.2 rad tilt; 0-3-5.5 m/s ride with a 120 N push), limits dashed"),
    ):
        runs = []
        window = STEP_WINDOW if group == "steps" else T_END
        for name in names:
            res, _ = _run(ctx, e, name)
            runs.append(_window(run_dict(SCENARIO_LABELS[name], res), window))
            v = run_verdict(res, e.controller)
            rows.append([*_metric_row(name, res.metrics), "ok" if v["ok"] else "failed: " + ", ".join(v["failed"])])
            out[name] = {**{k: res.metrics.get(k) for k, _ in METRIC_COLUMNS}, "ok": v["ok"], "failed": v["failed"]}
        res, _ = _run(ctx, e, next(n for n in names if n in ("speed_step", "ride")))
        keep = res.t <= window + 1e-9
        cmd = (res.t[keep], res.reference[keep])
        sec.add(ctx.figure(plot_responses(runs, limits=limits, speed_command=cmd, tip_lines=group == "nonlinear",
                                          title=f"{e.label}: {title}"),
                           f"{group}_{e.key}", f"{e.label}: {caption}"))
    sec.add(Table(["scenario", *[c for _, c in METRIC_COLUMNS], "verdict"], rows,
                  caption=f"{e.label}: metrics per scenario over {T_END:g} s "
                          f"({plant_label(ctx)} nonlinear plant, RK4 1 ms, "
                          "controller at its dt; settling: |theta| stays within 0.01 rad; verdict: upright, no "
                          "overspeed beyond the top speed + 15 % (failed: overspeed when the speed comes back, "
                          "runaway when it does not), where a speed command is given tracking it, pitch and thrust "
                          "settled 5 s after the last disturbance (not judged on a run that ends sooner: the ride), "
                          "and a stable linear loop)"))
    sec.summary["scenarios"] = out


def solve_times_part(ctx: ReportContext, sec: Section, e: ControllerEntry) -> None:
    """Histogram of the MPC's per-step solve times over the report's scenarios."""
    times = {}
    for name in ("tilt", "ride"):
        _, t_ms = _run(ctx, e, name)
        if t_ms.size:
            times[SCENARIO_LABELS[name]] = t_ms
    if not times:
        raise SectionUnavailable(f"{e.label} records no solve times (solve_times_)")

    dt = float(e.controller.dt)
    sec.add(ctx.figure(plot_solve_times(times, budget_ms=1e3 * dt, title=f"{e.label}: solve time per step"),
                       f"solve_times_{e.key}", f"{e.label}: per-step solve times (ms) on the nonlinear runs, "
                                               "median dashed, p95 dotted, against the sample period dt "
                                               "(this machine, during the report build)"))
    allt = np.concatenate(list(times.values()))
    rows = []
    for label, t_ms in [*times.items(), ("all nonlinear runs", allt)]:
        b = solve_time_budget(np.asarray(t_ms) / 1e3, dt)
        rows.append([label, b["solve_steps"], f"{b['solve_time_median_ms']:.3f}", f"{b['solve_time_p95_ms']:.3f}",
                     f"{b['solve_time_max_ms']:.3f}", f"{b['solve_time_budget_ms']:g}",
                     f"{100 * b['solve_time_max_ms'] / b['solve_time_budget_ms']:.1f} %",
                     f"{100 * b['steps_over_budget']:.2f} %"])
    total = solve_time_budget(allt / 1e3, dt)
    sec.add(Table(["run", "steps", "median (ms)", "p95 (ms)", "max (ms)", "dt (ms)", "max / dt", "steps over dt"],
                  rows, caption=f"{e.label}: real-time check, per-step solve time against the sample period "
                                f"dt = {1e3 * dt:g} ms (wall clock on this machine, during the report build)"))
    verdict = ("every step solved within the sample period" if total["steps_over_budget"] == 0 else
               f"{100 * total['steps_over_budget']:.2f} % of the steps took longer than the sample period")
    sec.text(f"Real time: {verdict} (max {total['solve_time_max_ms']:.3f} ms, "
             f"{100 * total['solve_time_max_ms'] / total['solve_time_budget_ms']:.1f} % of dt = "
             f"{total['solve_time_budget_ms']:g} ms; median {total['solve_time_median_ms']:.3f} ms, "
             f"p95 {total['solve_time_p95_ms']:.3f} ms). Measured on this machine, not the vehicle's computer.")
    summ = ctx.cached(f"runs_summary:{e.key}", e.controller.summary)
    sec.summary["solve_time_ms"] = {"median": float(np.median(allt)), "p95": float(np.percentile(allt, 95)),
                                    "max": float(np.max(allt)), "steps": int(allt.size),
                                    "fallbacks_last_run": summ.get("fallbacks"),
                                    "budget": total["solve_time_budget_ms"],
                                    "steps_over_budget": total["steps_over_budget"]}
