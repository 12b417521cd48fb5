"""Section: sensing and estimation -- every loop judged on what it can measure.

Three cheap parts:

* the tilt estimate against the truth on the 0 -> 3 -> 5.5 m/s ride (the responses section's,
  16 s with its push) with a 1 deg/s gyro bias, for the accelerometer alone, the plain
  first-order filter, the complementary filter, the Kalman filter and the EKF, each feeding the
  speed-tracking LQI (``designs/lqi_speed.toml``): one run each (the linear ones in the batch
  kernel, the EKF stepped; the Kalman filter runs before the EKF, whose table row reads its run),
  drawn (:func:`tilt_figure`: estimate and truth per estimator, the estimates replayed from the
  runs' recorded sensors) and tabulated;
* margins at the plant input of the dLQR (``designs/lqr.toml``) alone and on each linear
  estimator, with the loop-transfer-recovery knob of the Kalman filter;
* Monte Carlo verdict fractions with the full state and with each estimator on the same
  samples of the report's campaign: the linear estimators (:data:`LINEAR_MC`) on all of them in
  the batch kernel, the EKF, stepped run by run on the build's workers, on the first
  :data:`STEPPED_MC_SAMPLES` (what the default report's time budget allows; the table states
  each loop's count).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.analysis import input_loop, loop_margins
from segctrl.controllers.common import plant_model
from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design, parse_design
from segctrl.estimation import with_estimator
from segctrl.estimation.analysis import output_feedback
from segctrl.estimation.replay import accelerometer_tilt, error_metrics, sampled_estimates
from segctrl.plotting import plot_tilt_estimates
from segctrl.report.catalog import designs_dir
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, SectionUnavailable, Table
from segctrl.report.sections.montecarlo import campaign_design
from segctrl.robustness import run_campaign
from segctrl.robustness.campaign import campaign_controllers
from segctrl.sensors import SensorSet
from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.named_scenarios import named_scenarios

__all__ = ["LINEAR_MC", "RIDE_GYRO_BIAS", "STEPPED_MC_SAMPLES", "prefetch_sensing", "ride_estimation",
           "sensing_section", "stepped_campaign", "tilt_figure"]

#: The gyro bias of the ride comparison (rad/s): 1 deg/s.
RIDE_GYRO_BIAS = float(np.deg2rad(1.0))
#: The linear estimators of the section's Monte Carlo (beside the full state), in the batch kernel.
LINEAR_MC = ("complementary", "kalman")
#: Monte Carlo samples of the stepped estimators (:data:`STEPPED`): what fits the default report's
#: time budget beside the MPCs. A fixed count, so that the results do not depend on the machine.
STEPPED_MC_SAMPLES = 10
RIDE_ESTIMATORS = ("first_order", "complementary", "kalman", "ekf")
#: The stepped estimators, whose ride runs on the build's worker processes when it has them.
STEPPED = ("ekf",)


def prefetch_sensing(ctx: ReportContext) -> None:
    """Submit the EKF's ride and its Monte Carlo samples (stepped, the section's slow parts) to the
    build's workers."""
    ctx.cache["sensing:stepped_ride"] = ctx.background.submit(ride_estimation, STEPPED)
    try:
        args = _stepped_campaign_args(ctx)
    except SectionUnavailable:
        return  # the section says why
    ctx.cache["sensing:stepped_mc"] = ctx.background.submit(stepped_campaign, *args)


def _stepped_campaign_args(ctx: ReportContext) -> tuple[Any, ...]:
    """The arguments of :func:`stepped_campaign` for this build (its campaign design and samples)."""
    design = campaign_design(ctx)
    if design.section("controller") is None:
        raise SectionUnavailable(f"{design.source}: the campaign design has no [controller] table")
    n = min(ctx.samples, STEPPED_MC_SAMPLES)
    if n < 1:
        raise SectionUnavailable("samples = 0: the Monte Carlo was skipped")
    store = str(ctx.out_dir / "sensing_stepped.sqlite")
    return design.text, design.source, design.name, n, ctx.seed, store


def stepped_campaign(design_text: str, source: str, name: str, samples: int, seed: int,
                     store: str) -> dict[str, Any]:
    """The campaign design's controller on each stepped estimator (:data:`STEPPED`), run by run on
    the first ``samples`` samples (the same samples as the linear estimators'): label -> summary."""
    design = parse_design(design_text, source=source, name=name)
    names = campaign_controllers(design, ["design"], list(STEPPED))
    return run_campaign(design, samples=samples, seed=seed, controllers=names, store=store).controllers


def _design(name: str) -> Any:
    folder = designs_dir()
    if folder is None or not (folder / f"{name}.toml").is_file():
        raise SectionUnavailable(f"the shipped design {name}.toml is missing")
    return load_design(folder / f"{name}.toml")


def ride_estimation(estimators: tuple[str, ...] = RIDE_ESTIMATORS) -> dict[str, dict[str, Any]]:
    """Tilt and speed estimation errors on the ride with a 1 deg/s gyro bias, per estimator (rad, m/s).

    The entry "accelerometer" is the accelerometer-only tilt atan2(-a_t, a_n) read on the Kalman
    filter's run. Each entry also has ``trace``: the run's samples ``t`` (s), the true pitch
    ``theta`` and the estimate ``theta_hat`` the loop used (rad), which the figure draws (and the
    section's summary leaves out).
    """
    d = _design("lqi_speed")
    ctrl = controller_from_design(d)
    sensors = SensorSet().with_gyro_bias(RIDE_GYRO_BIAS)
    ride = named_scenarios()["ride"]
    out: dict[str, dict[str, Any]] = {}
    for name in estimators:
        loop = with_estimator(ctrl, name, plant=d.params, sensors=sensors)
        if loop.linear_form() is not None:  # the batch kernel (compiled where numba is installed)
            res = simulate_batch(loop, d.params, ride, keep_trajectories=True)
            t, states, meas, u = res.t, res.states[0], res.measurements[0], res.inputs[0]
            tipped = bool(res.metrics["tipped"][0])
        else:  # the EKF, stepped (a tipped run's extra row at the tip dropped: samples only)
            run = simulate(loop, d.params, ride)
            tipped = bool(run.metrics["tipped"])
            n = len(run.t) - 1 if tipped else len(run.t)
            t, states, meas, u = run.t[:n], run.states[:n], run.measurements[:n], run.inputs[:n]
        keep = np.isfinite(states[:, 2])
        truth, est, label = sampled_estimates(states, meas, u, loop)
        out[name] = {**error_metrics(truth, est, label), "tipped": tipped,
                     "trace": {"t": t[keep], "theta": truth[:, 2], "theta_hat": est[:, 2]}}
        if name == "kalman":
            acc = accelerometer_tilt(meas[keep])
            err = truth[:, 2] - acc
            out["accelerometer"] = {"estimator": "accelerometer", "estimation_rms_theta": float(np.sqrt(np.mean(
                err ** 2))), "estimation_max_theta": float(np.max(np.abs(err))), "tipped": False,
                "trace": {"t": t[keep], "theta": truth[:, 2], "theta_hat": acc}}
    return out


def tilt_figure(traces: dict[str, dict[str, Any]]) -> Any:
    """The figure of the ride's tilt estimates (:func:`segctrl.plotting.plot_tilt_estimates`), titled."""
    labels = {"accelerometer": "accelerometer only", "first_order": "first-order filter",
              "complementary": "complementary filter", "kalman": "Kalman filter", "ekf": "EKF"}
    return plot_tilt_estimates({labels.get(k, k): v for k, v in traces.items()},
                               title=f"Tilt estimate vs truth, ride with a {np.rad2deg(RIDE_GYRO_BIAS):g} deg/s "
                                     "gyro bias")


def _margins() -> list[dict[str, Any]]:
    d = _design("lqr")
    ctrl = controller_from_design(d)
    model, _ = plant_model(d.params)
    rows = [{"loop": "dLQR, full state", **loop_margins(input_loop(model, ctrl.linear_form(), "F_T"),
                                                         discrete_dt=ctrl.dt).to_dict()}]
    for name, settings, label in (("kalman", {}, "dLQR + Kalman filter (LQG)"),
                                  ("kalman", {"recovery": 300.0}, "LQG, loop-transfer recovery q = 300 N"),
                                  ("complementary", {}, "dLQR + complementary filter"),
                                  ("first_order", {}, "dLQR + first-order filter")):
        loop = with_estimator(ctrl, name, plant=d.params, settings=settings)
        of = output_feedback(loop, model, d.params)
        rows.append({"loop": label, "stable": of["stable"], **of["margins"]["F_T"]})
    return rows


def _montecarlo(ctx: ReportContext) -> dict[str, Any]:
    design = campaign_design(ctx)
    n = ctx.samples
    if n < 1:
        raise SectionUnavailable("samples = 0: the Monte Carlo was skipped")
    if design.section("controller") is None:
        raise SectionUnavailable(f"{design.source}: the campaign design has no [controller] table")
    names = campaign_controllers(design, ["design"], ["none", *LINEAR_MC])
    res = run_campaign(design, samples=n, seed=ctx.seed, controllers=names,
                       store=ctx.out_dir / "sensing.sqlite")
    controllers = dict(res.controllers)
    controllers.update(ctx.cached("sensing:stepped_mc", lambda: stepped_campaign(*_stepped_campaign_args(ctx))))
    return {"design": design.name, "samples": n, "controllers": controllers}


def sensing_section(ctx: ReportContext) -> Section:
    """Tilt estimation on the ride, margins with and without the estimator, Monte Carlo per estimator."""
    sec = Section("sensing", "Sensing and estimation")
    note = ctx.ideal_plant_note("This study runs the shipped designs lqr.toml and lqi_speed.toml on")
    if note:
        sec.text(note, kind="note")
    sec.text("Here the controllers see what a transporter measures: a MEMS gyro (pitch rate, with bias, bias "
             "random walk and noise), a two-axis accelerometer on the pitching body (gravity plus the mounting "
             "point's own acceleration) and 90-count hub-motor hall encoders (speed by differencing), through an "
             "estimator, instead of the true state plus noise.")
    ride = ride_estimation(tuple(e for e in RIDE_ESTIMATORS if e not in STEPPED))
    ride.update(ctx.cached("sensing:stepped_ride", lambda: ride_estimation(STEPPED)))
    ride = {k: dict(v) for k, v in ride.items()}  # (the cached entries keep their traces)
    traces = {k: ride[k].pop("trace") for k in ("accelerometer", *RIDE_ESTIMATORS)}
    sec.add(ctx.figure(tilt_figure(traces), "sensing_tilt",
                       "Tilt estimate against the truth on the ride 0 -> 3 -> 5.5 m/s with a 120 N push and a "
                       "1 deg/s gyro bias, LQI on each estimate (the accelerometer alone read on the Kalman "
                       "filter's run): the estimate each loop fed back, replayed from its recorded sensors"))
    rows = []
    for key in ("accelerometer", *RIDE_ESTIMATORS):
        m = ride[key]
        rows.append([key, np.rad2deg(m["estimation_rms_theta"]), np.rad2deg(m["estimation_max_theta"]),
                     m.get("estimation_rms_speed", float("nan")), "tipped" if m["tipped"] else "upright"])
    sec.add(Table(["estimator", "tilt error RMS (deg)", "tilt error max (deg)", "speed error RMS (m/s)", "run"],
                  rows, caption="Ride 0 -> 3 -> 5.5 m/s with a 120 N push, gyro bias 1 deg/s, LQI on the estimate "
                                "(accelerometer: atan2(-a_t, a_n) read on the Kalman filter's run)"))
    sec.summary["ride"] = ride
    margins = _margins()
    sec.add(Table(["loop", "closed loop stable", "gain down (dB)", "gain up (dB)", "phase (deg)", "delay (s)",
                   "disk alpha", "Ms"],
                  [[m["loop"], m["closed_loop_stable"], m["gain_margin_lower_db"], m["gain_margin_upper_db"],
                    m["phase_margin_deg"], m["delay_margin_s"], m["disk_margin"]["alpha"], m["Ms"]] for m in margins],
                  caption="Margins at the plant input F_T, the estimator in the loop (LQR's guaranteed margins "
                          "do not survive it, Doyle 1978; the margins of an unstable loop mean nothing). "
                          "Loop-transfer recovery (fictitious F_T noise q^2 along the whole input path: the state "
                          "and the accelerometer, which reads the held input) gives the LQR's margins back; "
                          "fictitious noise on the state alone would not, as the accelerometer's input term "
                          "carries a perturbation at the plant input straight into the measurement."))
    sec.summary["margins"] = margins
    sec.part("Monte Carlo per estimator", lambda: _mc_part(ctx, sec))
    return sec


def _mc_part(ctx: ReportContext, sec: Section) -> None:
    mc = _montecarlo(ctx)
    rows = [[label, s["upright_fraction"], s.get("ok_fraction", float("nan")), s["samples"]]
            for label, s in mc["controllers"].items()]
    sec.add(Table(["loop", "upright fraction", "ok fraction", "samples"], rows,
                  caption=f"Monte Carlo verdict on the same samples of {mc['design']}: full state vs each estimator "
                          f"(the linear ones on {mc['samples']} samples in the batch kernel; the EKF, stepped run by "
                          f"run, on the first {min(mc['samples'], STEPPED_MC_SAMPLES)}, what the report's time "
                          "budget allows)"))
    sec.summary["montecarlo"] = mc
