"""Section: Monte Carlo robustness -- every controller on the same samples.

The campaign is the first named design that has an ``[uncertainty]`` table, or else
the repository's representative campaign ``designs/robust.toml`` (riders 40-110 kg,
pushes, noise, delay). Every controller of the report runs the same samples (each
sample's random stream comes from the campaign seed and its index). Controllers
without a linear form (the MPCs) run on the build's worker processes: the linear MPC,
which the engine steps for a whole chunk of runs at once
(:mod:`segctrl.controllers.mpc_batch`), the first :data:`BATCHED_SAMPLE_BUDGET` samples (all
1,000); the nonlinear MPC, also batched (:mod:`segctrl.controllers.mpc_nonlinear_batch`) but
dearer, the first ``SAMPLE_BUDGETS["mpc_nonlinear"]`` (also all 1,000); a controller stepped
run by run the first
:data:`STEPPED_SAMPLE_BUDGET` of the same samples: what the report's time budget allows beside
the rest. ``nonlinear_samples`` (``--nonlinear-samples``) given explicitly sets the
count of both. The section says how many samples each controller ran.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from segctrl.analysis.settings import analysis_settings
from segctrl.controllers.common import plant_model
from segctrl.design import load_design, parse_design
from segctrl.errors import ControllerError
from segctrl.estimation.analysis import output_feedback
from segctrl.plant.registry import design_with_plant, plant_spec
from segctrl.plotting.robustness import plot_failure_vs_parameter, plot_upright_fraction
from segctrl.report.catalog import ControllerEntry, controller_entries, designs_dir
from segctrl.report.context import ReportContext, campaign_settings
from segctrl.report.document import Section, SectionUnavailable, Table, thrust_text
from segctrl.robustness import run_campaign
from segctrl.robustness.campaign import campaign_controllers
from segctrl.robustness.executors import ExecutorError
from segctrl.simulate.closedloop import is_batched

__all__ = ["BATCHED_SAMPLE_BUDGET", "MARGINAL", "SAMPLE_BUDGETS", "SENSOR_ESTIMATOR", "STEPPED_SAMPLE_BUDGET",
           "campaign", "campaign_design", "montecarlo_section", "prefetch_kernels", "sensor_entries",
           "sensor_estimator", "sensor_text", "start_campaign", "warm_kernels"]

#: Monte Carlo samples of a controller stepped run by run (no linear form, no batch policy: e.g.
#: the nonlinear MPC with IPOPT) when ``nonlinear_samples`` is not given: what the default
#: report's time budget (``benchmarks/report.py``) allows beside everything else. A fixed count,
#: not a time limit, so that the results do not depend on the machine or the number of workers.
STEPPED_SAMPLE_BUDGET = 20
#: Monte Carlo samples of a controller the engine steps a chunk at a time (the linear MPC: its QP
#: by the compiled active-set method) when ``nonlinear_samples`` is not given: all 1,000, as every
#: linear controller. A fixed count, like :data:`STEPPED_SAMPLE_BUDGET`.
BATCHED_SAMPLE_BUDGET = 1000
#: Monte Carlo samples of the batched controllers (by ``name``) with a budget of their own when
#: ``nonlinear_samples`` is not given, before :data:`BATCHED_SAMPLE_BUDGET` and
#: :data:`STEPPED_SAMPLE_BUDGET`: the nonlinear MPC, batched
#: (:mod:`segctrl.controllers.mpc_nonlinear_batch`), dearer per sample than the linear MPC, runs
#: the batched budget too. Kept as its own entry so that a slower controller of this kind can be
#: given a smaller fixed count (a count, not a time limit: the results do not depend on the machine).
SAMPLE_BUDGETS: dict[str, int] = {"mpc_nonlinear": BATCHED_SAMPLE_BUDGET}
#: Monte Carlo samples of a batched controller without a linear form on its sensors (the linear
#: MPCs on the Kalman filter's estimate) when ``nonlinear_samples`` is not given: on the estimate
#: the campaign's measurement delay makes them limit-cycle against their bounds, and the QP then
#: iterates at every step (about 40 ms of CPU per 10-s sample against 2 on the true state). A fixed
#: count, like :data:`STEPPED_SAMPLE_BUDGET`.
SENSOR_BATCHED_SAMPLE_BUDGET = 200
#: The estimator a state-feedback controller of the report also runs on in the Monte Carlo, on the
#: campaign design's sensors (its ``[sensors]``; the default set without one: gyro with bias,
#: accelerometer on the pitching body, 90-count encoders), unless the controller's design names
#: another in its ``[estimator]`` table: the shipped estimator (``designs/lqg.toml``).
SENSOR_ESTIMATOR = "kalman"


def _batched(controller: Any) -> bool:
    """True if the engine steps this controller for a whole chunk of runs at once (``batch_policy``)."""
    return is_batched(controller)


def campaign_design(ctx: ReportContext) -> Any:
    """The design whose [uncertainty] drives the campaign (:func:`~segctrl.report.context.campaign_settings`)."""
    named, _ = campaign_settings(ctx.designs)
    if named is not None:
        return named
    folder = designs_dir()
    if folder is None or not (folder / "robust.toml").is_file():
        raise SectionUnavailable("no design with an [uncertainty] table, and the shipped design robust.toml "
                                 "is missing")

    return load_design(folder / "robust.toml")


def _choice(e: ControllerEntry) -> Any:
    """How run_campaign names this controller: a design file path, a type name, or (key, object)."""
    if e.from_object or e.controller.sensors() is not None:  # a loop on sensors: the object itself
        return (e.key, e.controller)
    if e.design is not None and e.design.source.endswith(".toml") and Path(e.design.source).is_file():
        return e.design.source
    if e.type == "open_loop":
        return "open_loop"
    return None


def sensor_estimator(e: ControllerEntry) -> str:
    """The estimator ``e`` runs on in its loop on the sensors: its design's ``[estimator]`` type, else
    :data:`SENSOR_ESTIMATOR`."""
    spec = e.design.section("estimator") if e.design is not None else None
    return str(spec.type) if spec is not None and spec.type != "none" else SENSOR_ESTIMATOR


#: State-feedback controllers (by name) the report does not run on the sensors, with the reason.
SENSOR_LOOP_SKIPPED: dict[str, str] = {
    "mpc_nonlinear": "its runs on the estimate take minutes of CPU (its SQP wherever a bound binds), past "
                     "the report's time budget: segctrl montecarlo --controllers mpc_nonlinear --estimator "
                     "kalman runs them"}


def _sensor_entries(ctx: ReportContext, design: Any) -> list[ControllerEntry]:
    entries = [e for e in controller_entries(ctx) if e.ok and _choice(e) is not None]
    out = []
    for e in entries:
        ctrl = e.controller
        if e.type == "open_loop" or ctrl.sensors() is not None or ctrl.name in SENSOR_LOOP_SKIPPED:
            continue  # no feedback, already on its sensors, or past the budget on them
        if ctrl.linear_form() is None and not _batched(ctrl):
            continue  # stepped run by run: past the budget on the sensors
        est = sensor_estimator(e)
        try:  # the loop of ``segctrl montecarlo --estimator``: the campaign's sensors and [estimator]
            ((_, loop),) = campaign_controllers(design, [_choice(e)], [est])
        except ControllerError:  # e.g. a controller that does not feed back every estimated state
            continue
        if loop.linear_form() is None and not _batched(loop):
            continue
        out.append(ControllerEntry(f"{e.key}+{est}", f"{e.label} + {est}", e.design, loop, e.params,
                                   from_object=True, model=e.model, plant=e.plant))
    return out


def sensor_entries(ctx: ReportContext) -> list[ControllerEntry]:
    """Each state-feedback controller of the report on the sensors through its estimator
    (:func:`sensor_estimator`), keyed ``<key>+<estimator>`` (the labels of ``segctrl montecarlo
    --estimator``), built once per build; the Monte Carlo runs them on its samples beside the
    controllers on the true state: the linear ones in the batch kernel, the linear MPCs batched on
    the estimate (:class:`~segctrl.estimation.batch.EstimatedPolicy`) with the batched budget.
    Left out: :data:`SENSOR_LOOP_SKIPPED` (the nonlinear MPCs) and controllers stepped run by run."""
    def build() -> list[ControllerEntry]:
        try:
            design = _campaign_groups(ctx, sensors=False)[0]
        except SectionUnavailable:
            return []
        return _sensor_entries(ctx, design)
    return ctx.cached("montecarlo:sensor_entries", build)


#: An estimator's name in the report's sentences.
ESTIMATOR_WORDS = {"kalman": "Kalman filter", "complementary": "complementary filter",
                   "first_order": "first-order filter", "ekf": "EKF"}
#: How far past |z| = 1 a closed-loop pole still counts as on the unit circle (an integrator: a marginal
#: loop, whose margins are listed, not an unstable one).
MARGINAL = 1e-9


def _on_sensors(entries: list[ControllerEntry]) -> dict[str, Any]:
    """Per loop on the sensors: the controller it is built on, the estimator, and the output-feedback
    loop's stability (spectral radius) and margins at each driven plant input
    (:func:`segctrl.estimation.analysis.output_feedback`); an unstable loop lists no margins."""
    out: dict[str, Any] = {}
    for e in entries:
        base, _, est = e.key.rpartition("+")
        if e.controller.local_linear_form() is None:  # no linear local law to analyse
            out[e.key] = {"controller": base, "estimator": est, "stable": None, "marginal": False,
                          "spectral_radius": None, "margins": {}}
            continue
        model, _ = plant_model(e.params)
        delay = analysis_settings(e.design).delay if e.design is not None else 0.0  # the design's [analysis]
        of = output_feedback(e.controller, model, e.params, delay)
        rho = max((math.hypot(p["re"], p["im"]) for p in of["closed_loop_poles"]), default=0.0)
        margins = {name: {k: m.get(k) for k in ("gain_margin_lower_db", "gain_margin_upper_db", "phase_margin_deg",
                                                 "delay_margin_s")} | {"disk_alpha": m["disk_margin"]["alpha"]}
                   for name, m in of["margins"].items()} if rho <= 1.0 + MARGINAL else {}
        out[e.key] = {"controller": base, "estimator": est, "stable": bool(of["stable"]),
                      "marginal": bool(not of["stable"] and rho <= 1.0 + MARGINAL),
                      "spectral_radius": float(rho), "delay_s": float(delay), "margins": margins,
                      "local": e.controller.linear_form() is None}
    return out


def _campaign_groups(ctx: ReportContext, *, sensors: bool = True) -> tuple[
        Any, dict[str, Any], list[tuple[list[ControllerEntry], int]]]:
    """The campaign design, the result skeleton, and the (entries, samples) groups: linear (with the
    loops on the sensors, :func:`sensor_entries`, unless ``sensors`` is False), then the batched and
    the stepped controllers without a linear form."""
    design = campaign_design(ctx)
    n = ctx.samples
    if n < 1:
        raise SectionUnavailable("samples = 0: the Monte Carlo was skipped")
    if plant_spec(design) != ctx.plant_spec:
        # The report's plant (the first design's, or --plant); campaign workers re-parse the
        # design text, so the plant is written into it.
        design = design_with_plant(replace(design, sections={**design.sections, "plant": ctx.plant_spec}))
    entries = [e for e in controller_entries(ctx) if e.ok and _choice(e) is not None]
    if sensors:
        entries += sensor_entries(ctx)
    linear = [e for e in entries if e.controller.linear_form() is not None]
    nonlinear = [e for e in entries if e.controller.linear_form() is None]
    # a budget of its own only where the engine batches the controller (an IPOPT nonlinear MPC
    # is stepped run by run: the stepped budget)
    own = {name: [e for e in nonlinear if e.controller.name == name and _batched(e.controller)]
           for name in SAMPLE_BUDGETS}
    taken = {id(e) for group in own.values() for e in group}
    nonlinear = [e for e in nonlinear if id(e) not in taken]
    batched = [e for e in nonlinear if _batched(e.controller) and e.controller.sensors() is None]
    sensed = [e for e in nonlinear if _batched(e.controller) and e.controller.sensors() is not None]
    stepped = [e for e in nonlinear if not _batched(e.controller)]
    asked = ctx.options.nonlinear_samples
    n_b = min(n, BATCHED_SAMPLE_BUDGET if asked is None else asked)
    n_s = min(n, STEPPED_SAMPLE_BUDGET if asked is None else asked)
    groups = [(linear, n), (batched, n_b), (sensed, min(n, SENSOR_BATCHED_SAMPLE_BUDGET if asked is None else asked))]
    groups += [(group, min(n, SAMPLE_BUDGETS[name] if asked is None else asked)) for name, group in own.items()]
    groups += [(stepped, n_s)]
    counts = {e.key: count for group, count in groups for e in group}
    out: dict[str, Any] = {"design": design.name, "source": design.source, "seed": ctx.seed,
                           "samples": n, "nonlinear_samples": n_s if stepped else
                           max((c for g, c in groups[1:] if g), default=n_b),
                           "samples_run": counts,
                           "budget_limited": [e.key for group, count in groups[1:] for e in group
                                              if asked is None and count < n],
                           "controllers": {}, "labels": {}, "elapsed_s": 0.0}
    return design, out, groups


def _run_group(ctx: ReportContext, design: Any, out: dict[str, Any], group: list[ControllerEntry], count: int,
               resume: bool, executor: Any) -> None:
    """Run one group of controllers on the first ``count`` samples into the build's store."""
    names = [_choice(e) for e in group]
    res = run_campaign(design, samples=count, seed=ctx.seed, controllers=names,
                       store=ctx.out_dir / "montecarlo.sqlite", resume=resume, executor=executor)
    for e, name in zip(group, names, strict=True):
        out["controllers"][e.key] = res.controllers[_label_of(res.controllers, name, e)]
        out["labels"][e.key] = e.label
    out["elapsed_s"] += float(res.elapsed_s)
    out["t_end"] = res.settings.get("t_end")


def _run_nonlinear(ctx: ReportContext, design: Any, out: dict[str, Any], group: list[ControllerEntry],
                   count: int, resume: bool) -> dict[str, Any]:
    """The stepped controllers: on the build's worker processes, or in this process (``workers = 0``,
    or when a worker died: the chunks already stored are kept, the rest runs here)."""
    if group and count >= 1:
        if ctx.background is not None:
            try:
                _run_group(ctx, design, out, group, count, resume, ctx.background.executor())
                return out
            except ExecutorError:
                if ctx.background.closed:  # the build is being stopped
                    raise
                resume = True
        _run_group(ctx, design, out, group, count, resume, None)
    return out


def _campaign(ctx: ReportContext, *, defer: bool = False) -> Any:
    """The linear controllers' campaign now (compiled kernel, this thread), then the batched and the
    stepped ones'; with ``defer`` the second part is returned as a function (for the background thread)."""
    design, out, ((linear, n), *others) = _campaign_groups(ctx)
    if linear:
        _run_group(ctx, design, out, linear, n, False, None)
    out["on_sensors"] = _on_sensors(sensor_entries(ctx))

    def rest() -> dict[str, Any]:
        resume = bool(linear)
        for group, count in others:
            if group and count >= 1:
                _run_nonlinear(ctx, design, out, group, count, resume)
                resume = True
        return out
    return rest if defer else rest()


def warm_kernels(design_text: str, source: str, name: str, choice: Any) -> None:
    """Compile (or load from numba's disk cache) a batched controller's kernels in this worker.

    A one-sample campaign of ``choice`` in a temporary store: the build's campaign workers
    then load the kernels from the cache instead of each compiling them at once.
    """
    import tempfile

    design = parse_design(design_text, source=source, name=name)
    with tempfile.TemporaryDirectory() as tmp:
        run_campaign(design, samples=1, controllers=[choice], store=Path(tmp) / "warm.sqlite")


def prefetch_kernels(ctx: ReportContext) -> None:
    """Submit one :func:`warm_kernels` job per batched controller of the campaign, first of
    the build's background jobs: on a fresh install the workers compile different
    controllers' kernels side by side instead of every worker compiling every one."""
    if ctx.background is None:
        return
    try:
        design, _, (_, *others) = _campaign_groups(ctx)
    except SectionUnavailable:
        return
    for group, count in others:
        for e in group:
            if count >= 1 and _batched(e.controller):
                ctx.background.submit(warm_kernels, design.text, design.source, design.name, _choice(e),
                                      fallback=False)


def start_campaign(ctx: ReportContext) -> None:
    """Run the linear controllers' campaign now and the stepped ones' in the background on the
    build's workers; :func:`campaign` then waits for them."""
    if "montecarlo" in ctx.cache or ctx.background is None:
        return
    try:
        _, _, (_, *others) = _campaign_groups(ctx)
    except SectionUnavailable:
        return  # the section says why when it runs
    if any(group and count >= 1 for group, count in others):
        ctx.cache["montecarlo"] = ctx.background.thread(_campaign(ctx, defer=True))


def campaign(ctx: ReportContext) -> dict[str, Any]:
    """Run the report's campaign once per build: label -> summary, plus the settings.

    Linear controllers run every sample in the compiled batch kernel; those without a linear
    form (the MPCs) the first ``samples_run[key]`` of the same samples, on worker processes.
    """
    return ctx.cached("montecarlo", lambda: _campaign(ctx))


def _fewer_text(mc: dict[str, Any]) -> str:
    """Which controllers ran fewer samples than the others, and why."""
    parts = []
    for key, count in mc.get("samples_run", {}).items():
        if count >= mc["samples"] or key not in mc["controllers"]:
            continue
        label = mc["labels"].get(key, key)
        why = ("what the report's time budget allows"
               if key in mc.get("budget_limited", ()) else "--nonlinear-samples")
        parts.append(f"{label} the first {count} of the same samples ({why})")
    return ("; " + "; ".join(parts)) if parts else ""


def _label_of(summaries: dict[str, Any], name: Any, e: ControllerEntry) -> str:
    if not isinstance(name, str):  # a (key, object) pair: run under its key
        return name[0]
    for cand in (Path(name).stem if name.endswith(".toml") else name, e.design.name if e.design else None, e.type):
        if cand in summaries:
            return cand
    raise KeyError(f"campaign returned no result for {name} (labels: {', '.join(summaries)})")


def _pct(summary: dict[str, Any], metric: str, q: str) -> Any:
    return (summary.get("percentiles", {}).get(metric) or {}).get(q)


def montecarlo_section(ctx: ReportContext) -> Section:
    """Upright fraction with its Wilson interval per controller, failure vs rider mass, worst cases."""
    sec = Section("montecarlo", "Monte Carlo robustness")
    mc = campaign(ctx)
    design = campaign_design(ctx)
    sec.text(f"Campaign '{design.name}' ({design.source}), seed {mc['seed']}, {mc['samples']} samples per "
             f"controller of {mc.get('t_end', 10.0):g} s each" + _fewer_text(mc)
             + f". Wall time {mc.get('elapsed_s', 0.0):.1f} s.")
    unc = design.raw.get("uncertainty", {})
    if unc:
        sec.add(Table(["uncertain quantity", "distribution"], [[k, _spec_text(v)] for k, v in unc.items()],
                      caption="Uncertainty of the campaign (as written in the design file)"))
    names, frac, ci, counts, rows = [], [], [], [], []
    for key, s in mc["controllers"].items():
        label = mc["labels"][key]
        names.append(label)
        frac.append(s["upright_fraction"])
        ci.append(s["ci95"])
        counts.append(s["samples"])
        ok_ci = s.get("ok_ci95") or [None, None]
        rows.append([label, s["samples"], s["upright"], s["upright_fraction"], s["ci95"][0], s["ci95"][1],
                     _pct(s, "max_abs_theta", "p50"), _pct(s, "max_abs_theta", "p95"),
                     thrust_text(_pct(s, "peak_thrust", "p95")), _pct(s, "time_upright", "p50"),
                     s.get("ok_fraction"), ok_ci[0], ok_ci[1]])
    sec.add(Table(["controller", "samples", "upright", "upright fraction", "95% lo", "95% hi",
                   "max |theta| p50 (rad)", "max |theta| p95 (rad)", "peak |F_T| p95 (N)", "time upright p50 (s)",
                   "ok fraction", "ok 95% lo", "ok 95% hi"],
                  rows, caption="Upright fraction, and the fraction of runs whose whole verdict is ok (upright, no "
                                "overspeed or runaway beyond the top speed, tracking a speed command where one is "
                                "given, pitch and thrust settled after the last disturbance, a stable loop), each "
                                "with its Wilson 95 % interval, on the same samples"))
    _sensors_table(sec, mc)
    sec.add(ctx.figure(plot_upright_fraction(names, frac, ci, samples=counts,
                                             title="Upright fraction per controller"),
                       "mc_upright", "Upright fraction per controller with its 95 % Wilson interval"))
    why = [f"{mc['labels'][key]}: " + ", ".join(f"{name} {count}" for name, count in s["failed"].items() if count)
           + (f"; settling not judged in {s['settle_unjudged']} (the run ended too soon after its last "
              "disturbance; counted ok)" if s.get("settle_unjudged") else "")
           for key, s in mc["controllers"].items() if s.get("failed") and (any(s["failed"].values())
                                                                            or s.get("settle_unjudged"))]
    if why:
        sec.text("Runs failing each criterion besides tipping (overspeed: past the top speed + 15 % and back; "
                 "runaway: the speed does not come back; not_settled: pitch or thrust still outside its band 5 s "
                 "after the last disturbance; unstable_loop: a linearized closed-loop pole outside the unit "
                 "circle): " + "; ".join(why) + ".", kind="note")
    curves = {}
    for key, s in mc["controllers"].items():
        bins = (s.get("failure_by_parameter") or {}).get("rider_mass")
        if bins:
            good = [b for b in bins if b.get("n")]
            curves[mc["labels"][key]] = {
                "centers": [0.5 * (b["lo"] + b["hi"]) for b in good], "rate": [b["rate"] for b in good],
                "lo": [b["ci95"][0] for b in good], "hi": [b["ci95"][1] for b in good]}
    if curves:
        sec.add(ctx.figure(plot_failure_vs_parameter(curves, xlabel="rider mass Mu incl. handlebar (kg)",
                                                     title="Failure rate vs rider mass"),
                           "mc_failure_vs_mass", "Failure (tip) rate per rider-mass bin, band: 95 % interval"))
    else:
        sec.text("The campaign does not vary the rider mass: no failure-vs-mass curve.", kind="note")
    worst_rows = []
    for key, s in mc["controllers"].items():
        for r in (s.get("worst") or [])[:3]:
            worst_rows.append([mc["labels"][key], r.get("idx"), r.get("rider_mass"), r.get("theta0"),
                               r.get("push_force"), r.get("tipped"), r.get("time_upright"), r.get("max_abs_theta"),
                               r.get("rerun")])
    if worst_rows:
        sec.add(Table(["controller", "sample", "rider mass (kg)", "theta0 (rad)", "push (N)", "tipped",
                       "time upright (s)", "max |theta| (rad)", "re-run alone"], worst_rows,
                      caption="Worst samples per controller (tipped first, then shortest time upright)"))
    sec.summary.update({k: v for k, v in mc.items() if k != "controllers"})
    sec.summary["controllers"] = {
        k: {"upright_fraction": s["upright_fraction"], "ci95": s["ci95"], "samples": s["samples"],
            "upright": s["upright"], "ok_fraction": s.get("ok_fraction"), "ok_ci95": s.get("ok_ci95")}
        for k, s in mc["controllers"].items()}
    return sec


def sensor_text(mc: dict[str, Any], key: str) -> str | None:
    """How the controller ``key`` fares on its sensors, in words (None: no loop on the sensors of it)."""
    for sk, info in (mc.get("on_sensors") or {}).items():
        if info["controller"] != key or sk not in mc["controllers"]:
            continue
        s, full = mc["controllers"][sk], mc["controllers"].get(key, {})
        what = "ok" if s.get("ok_fraction") is not None else "upright"
        frac = s.get("ok_fraction") if what == "ok" else s["upright_fraction"]
        ref = full.get("ok_fraction") if what == "ok" else full.get("upright_fraction")
        est = ESTIMATOR_WORDS.get(info["estimator"], info["estimator"])
        text = (f"on its sensors through the {est}, {100 * frac:.1f} % {what} of the same "
                f"{s['samples']} samples" + (f" (against {100 * ref:.1f} % on the true state)" if ref is not None
                                            else ""))
        if info["stable"] is None:
            return text
        loop = ("local linear loop (near upright with its constraints inactive)" if info.get("local")
                else "linear loop")
        if info.get("marginal"):
            text += f", its {loop} on the sensors marginal (a pole on the unit circle)"
        elif not info["stable"]:
            return text + (f", and its {loop} on the sensors is unstable (spectral radius "
                           f"{info['spectral_radius']:.4g})")
        m = next(iter(info["margins"].values()), None)
        if m is None or m.get("phase_margin_deg") is None:
            return text
        where = f" of its {loop}" if info.get("local") else ""
        return text + (f", margins{where} on the sensors {m['gain_margin_lower_db']:.2f}/"
                       f"+{m['gain_margin_upper_db']:.2f} "
                       f"dB, {m['phase_margin_deg']:.1f} deg, delay {1000 * m['delay_margin_s']:.0f} ms")
    return None


def _sensors_table(sec: Section, mc: dict[str, Any]) -> None:
    """The table of each state-feedback controller on the true state and on its sensors."""
    rows = []
    for sk, info in (mc.get("on_sensors") or {}).items():
        s, full = mc["controllers"].get(sk), mc["controllers"].get(info["controller"])
        if s is None or full is None:
            continue
        name, m = next(iter(dict(info["margins"]).items()), (None, {}))
        m = dict(m)
        stable = ("no linear form" if info["stable"] is None else "yes" if info["stable"] else
                  "marginal: a pole at |z| = 1" if info.get("marginal") else
                  f"no: UNSTABLE, spectral radius {info['spectral_radius']:.4g}")
        rows.append([mc["labels"].get(sk, sk), s["samples"], full.get("ok_fraction"), s.get("ok_fraction"),
                     full["upright_fraction"], s["upright_fraction"], stable,
                     name, m.get("gain_margin_lower_db"), m.get("gain_margin_upper_db"), m.get("phase_margin_deg"),
                     m.get("delay_margin_s"), m.get("disk_alpha")])
    if not rows:
        return
    sec.add(Table(["loop on the sensors", "samples", "ok (true state)", "ok (sensors)", "upright (true state)",
                   "upright (sensors)", "linear loop stable", "broken at", "GM down (dB)", "GM up (dB)", "PM (deg)",
                   "delay margin (s)", "disk alpha"], rows,
                  caption="Each linear state-feedback controller on the true state plus noise (the table above) and "
                          "on what the transporter measures (gyro with bias, accelerometer on the pitching body, "
                          "90-count encoders) through its estimator, on the same samples (the loops of segctrl "
                          "montecarlo --estimator, labelled CONTROLLER+ESTIMATOR); margins of the loop on the sensors "
                          "at the plant input, none for an unstable loop or one without a linear form (the MPCs)"))


def _spec_text(v: Any) -> str:
    if isinstance(v, dict):
        return ", ".join(f"{k} = {x}" for k, x in v.items())
    if isinstance(v, float) and math.isfinite(v):
        return f"fixed {v:g}"
    return f"fixed {v}"
