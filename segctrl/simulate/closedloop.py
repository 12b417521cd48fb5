r"""The closed-loop engine: any controller on the nonlinear plant, one run or a batch.

Sampled data as on the vehicle: the controller runs at its sample time ``dt`` (default
0.01 s, 100 Hz), its output is held (zero-order hold) through the limited actuator, and
the plant is integrated between samples by fixed-step RK4 at ``substep`` (default 1 ms),
or, for a single reference run, by ``solve_ivp`` (DOP853, tight tolerances) on each
interval. See :mod:`segctrl.simulate.scenario` for scenario conventions,
:mod:`segctrl.simulate.kernel` for the loop and :mod:`segctrl.simulate.metrics` for the
metrics.

Batch first: :func:`simulate_batch` runs n independent closed loops (per-run parameters,
initial states, noise seeds, delays, pushes, limits) in chunks of ``chunk_size`` runs --
memory is bounded by the chunk, not by n. For linear controllers (those with a
:meth:`~segctrl.controllers.base.Controller.linear_form`) each chunk is one call of the
vectorized kernel, numpy or, where numba is installed, the compiled kernel; there is no
Python loop over runs. Controllers without a linear form (the MPCs) go through
``controller.step`` one run at a time. :func:`simulate` is a batch of one (numpy path, no
compilation) with its trajectory.

Any :class:`~segctrl.plant.protocol.Plant` can be passed (``plant=`` for one run,
``plant_factory(params, slope)`` for a batch); it runs through the numpy kernel, or its
``kernel_form`` (the ideal plant's precomputed constants) does.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from segctrl.controllers.base import Controller, InputLimits
from segctrl.errors import ParameterError
from segctrl.limits import check_run
from segctrl.params import PARAMETER_DOCS, BatchParams, TransporterParams
from segctrl.plant.ideal import IdealPlant
from segctrl.plant.protocol import Plant
from segctrl.rider.batch import RiderBatch
from segctrl.sensors.model import SENSOR_COLUMNS
from segctrl.simulate import metrics as M
from segctrl.simulate.kernel import IdealBatchRHS, KernelSetup, LinearPolicy, StepPolicy, run_numpy
from segctrl.simulate.loop import loop_spectral_radii, loop_spectral_radius
from segctrl.simulate.pushback import engine_form, with_pushback
from segctrl.simulate.reference import run_solve_ivp
from segctrl.simulate.results import BatchResult, ClosedLoopResult, measurement_names
from segctrl.simulate.scenario import BatchScenario, Push, Scenario

__all__ = ["BatchResult", "BatchScenario", "ClosedLoopResult", "Push", "Scenario", "is_batched", "simulate",
           "simulate_batch", "single_run_setup"]

Engine = Literal["auto", "numpy", "numba"]
DEFAULT_CHUNK = 4096


def is_batched(controller: Any) -> bool:
    """Whether the engine steps ``controller`` for a whole chunk of runs at once: it has no linear
    form and its ``batch_policy()`` gives a policy (the MPCs; :func:`simulate_batch`)."""
    if engine_form(controller) is not None:
        return False
    return controller.batch_policy() is not None


# ----------------------------------------------------------------------------- helpers
def _controller_timing(controller: Any) -> tuple[Any, float, InputLimits, str]:
    if not isinstance(controller, Controller):
        raise ParameterError(f"controller = {controller!r}: expected a segctrl Controller (a subclass of "
                             "segctrl.controllers.Controller: reset, step and the optional hooks it declares)")
    form = engine_form(controller)
    dt = float(form.dt if form is not None else controller.dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ParameterError(f"controller dt = {dt!r} s: must be finite and > 0")
    limits = controller.limits_
    return form, dt, limits, str(controller.name)


def _grid(t_end: float, dt: float, substep: float) -> tuple[int, int]:
    if not (math.isfinite(substep) and substep > 0):
        raise ParameterError(f"substep = {substep!r} s: must be finite and > 0")
    n_sub = max(1, round(dt / substep))
    if abs(n_sub * substep - dt) > 1e-9 * dt:
        raise ParameterError(f"substep = {substep!r} s: the controller dt = {dt!r} s must be a whole "
                             f"multiple of it (e.g. {dt / max(1, math.ceil(dt / substep)):.6g} s)")

    check_run(t_end, substep, dt=dt)  # an hour of riding, 1e7 steps: refused before any allocation
    n_steps = max(1, math.ceil(t_end / dt - 1e-9))
    return n_steps, n_sub


def _n_params(params: Any) -> int:
    if isinstance(params, BatchParams):
        return len(params)
    return 1


def _slice_params(params: Any, sl: slice) -> Any:
    if isinstance(params, BatchParams) and len(params) > 1:
        return BatchParams(**{f: np.asarray(getattr(params, f))[sl] for f in PARAMETER_DOCS})
    if isinstance(params, BatchParams):
        return params[0]
    return params


def _as_batch_scenario(scenarios: Any) -> BatchScenario:
    if scenarios is None:
        return BatchScenario.from_scenario(Scenario())
    if isinstance(scenarios, BatchScenario):
        return scenarios
    if isinstance(scenarios, Scenario):
        return BatchScenario.from_scenario(scenarios)
    if isinstance(scenarios, Sequence) and all(isinstance(s, Scenario) for s in scenarios):
        return BatchScenario.from_scenarios(scenarios)
    raise ParameterError(f"scenarios: expected a Scenario, a BatchScenario or a list of Scenario, "
                         f"got {type(scenarios).__name__}")


def _initial_states(plant: Any, theta0: NDArray[np.float64], x_dot0: NDArray[np.float64]) -> NDArray[np.float64]:
    n = theta0.shape[0]
    ns = int(plant.n_states)
    return np.array([np.asarray(plant.initial_state(float(a), float(b)), dtype=float).reshape(ns)
                     for a, b in zip(theta0, x_dot0, strict=True)]).reshape(n, ns)


def _setup(bs: BatchScenario, s0: NDArray[np.float64], dt: float, n_sub: int, n_steps: int,
           limits: InputLimits, sensors: NDArray[np.float64] | None = None) -> KernelSetup:
    t = np.arange(n_steps + 1) * dt
    hold_start = max(0, n_steps - round(bs.runaway_hold / dt))
    rider = None if bs.riders is None else RiderBatch(bs.riders, dt / n_sub, speed_cap=bs.speed_max,
                                                       track_after=bs.tracking_settle_time)
    return KernelSetup(sensors=sensors, rider=rider,
        dt=dt, n_sub=n_sub, n_steps=n_steps, s0=s0, r_grid=bs.speed_on_grid(t), lean_grid=bs.lean_on_grid(t),
        push_force=bs.push_force, push_duration=bs.push_duration, push_time=bs.push_time,
        noise_std=bs.noise_std, noise_seed=bs.noise_seed, delay=bs.delay_steps,
        limits=bs.limits_for(limits), band=bs.settle_band, track_start=bs.track_start(dt, n_steps),
        settle_start=bs.settle_start(dt, n_steps, sensor_faults_end(sensors, bs.t_end)), hold_start=hold_start,
        dither=bs.dither_on_grid(dt, n_steps))


def sensor_faults_end(sensors: NDArray[np.float64] | None, t_end: float) -> NDArray[np.float64] | None:
    """Per run (n,): when the sensor faults of a table (:data:`segctrl.sensors.model.SENSOR_COLUMNS`) are over
    (s): a gyro bias step at its time, an encoder dropout at its end (0 without faults); None without sensors."""
    if sensors is None:
        return None
    col = {name: i for i, name in enumerate(SENSOR_COLUMNS)}
    tab = np.asarray(sensors, dtype=float)
    step_t = tab[:, col["bias_step_time"]]
    step = np.where((tab[:, col["bias_step"]] != 0.0) & (step_t < t_end), step_t, 0.0)
    d0, d1 = tab[:, col["dropout_time"]], tab[:, col["dropout_end"]]
    drop = np.where((d1 > d0) & (d0 < t_end), np.minimum(d1, t_end), 0.0)
    return np.maximum(step, drop)


def _sensor_table(controller: Any, n: int, dt: float, params: Any, slope: Any,
                  table: NDArray[np.float64] | None = None) -> NDArray[np.float64] | None:
    """The per-run sensor parameters of a controller that measures through sensors, else None.

    ``table`` (n, len(SENSOR_COLUMNS)) overrides the controller's sensor set (per-run sensors).
    """
    sensors = controller.sensors()
    if sensors is None:
        if table is not None:
            raise ParameterError("sensor_table: the controller does not measure through sensors "
                                 "(give it an estimator)")
        return None
    if table is not None:
        return np.asarray(table, dtype=float)
    return sensors.table(n, dt, params, slope)


def _numba_available() -> bool:
    import importlib.util

    return (importlib.util.find_spec("numba") is not None
            and importlib.util.find_spec("segctrl.simulate.kernel_numba") is not None)


# ----------------------------------------------------------------------------- one run
def simulate(
    controller: Controller,
    params: TransporterParams | None = None,
    scenario: Scenario | None = None,
    *,
    plant: Any = None,
    substep: float = 1e-3,
    method: Literal["rk4", "solve_ivp"] = "rk4",
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> ClosedLoopResult:
    """One closed-loop run on the nonlinear plant, with its trajectory and metrics.

    Parameters
    ----------
    controller : Controller
        Any segctrl controller; its ``dt`` is the sample time, its ``limits`` the actuator
        limits unless the scenario overrides them.
    params : TransporterParams, optional
        The transporter (report defaults if omitted); ignored when ``plant`` is given.
    scenario : Scenario, optional
        What happens during the run (10 s from upright if omitted).
    plant : object, optional
        Another plant (see the module docstring); the ideal plant with ``params`` if omitted.
    substep : float
        RK4 step (s), dividing ``dt``; default 1 ms.
    method : {"rk4", "solve_ivp"}
        Fixed-step RK4 (the engine), or solve_ivp DOP853 on each sample interval with the
        push edges as breakpoints and tip events (the reference).
    rtol, atol : float
        solve_ivp tolerances.

    Returns
    -------
    ClosedLoopResult
    """
    scenario = scenario if scenario is not None else Scenario()
    if not isinstance(scenario, Scenario):
        raise ParameterError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    if method not in ("rk4", "solve_ivp"):
        raise ParameterError(f"method = {method!r}: must be 'rk4' or 'solve_ivp'")
    form, dt, limits, name = _controller_timing(controller)
    n_steps, n_sub = _grid(scenario.t_end, dt, substep)
    p = params if params is not None else TransporterParams()
    bs = BatchScenario.from_scenario(scenario)
    model, slope = _single_plant(plant, p, scenario)
    if method == "solve_ivp":
        if scenario.rider is not None:
            raise ParameterError("method = 'solve_ivp': the rider leans at every RK4 substep (his delay read "
                                 "between substeps); a run with a rider uses method = 'rk4'")
        if controller.pushback() is not None:
            raise ParameterError("method = 'solve_ivp': the reference integrator runs the linear law without "
                                 "the pushback; a controller with pushback uses method = 'rk4'")
        if controller.sensors() is not None:
            raise ParameterError("method = 'solve_ivp': the reference integrator feeds back the states; a "
                                 "controller with an estimator runs on its sensors with method = 'rk4'")
        if scenario.thrust_dither:
            raise ParameterError(f"method = 'solve_ivp' with thrust_dither = {scenario.thrust_dither:g} N: the "
                                 "dither runs on the engine's loop; use method = 'rk4'")
        s0 = _initial_states(model, bs.theta0, bs.x_dot0)
        setup = _setup(bs, s0, dt, n_sub, n_steps, limits)
        out = run_solve_ivp(setup, model, controller, form, rtol=rtol, atol=atol)
    else:
        kplant = _kernel_plant(model, slope)
        s0 = _initial_states(model, bs.theta0, bs.x_dot0)
        setup = _setup(bs, s0, dt, n_sub, n_steps, limits, _sensor_table(controller, 1, dt, model.params, slope))
        policy = with_pushback(LinearPolicy(form), controller) if form is not None else StepPolicy(controller)
        out = run_numpy(setup, kplant, policy, record=True)
    res = _single_result(out, setup, name, method, scenario)
    res.metrics["loop_spectral_radius"] = (  # the ideal plant's linearization; another plant's loop is not evaluated
        loop_spectral_radius(controller.local_linear_form(), p, scenario.delay_steps, controller.sensors())
        if plant is None else math.nan)
    # with a rider the coupled loop follows his wish: the rider closes the speed loop, not the controller
    object.__setattr__(res, "tracks_speed", bool(controller.tracks_speed) or scenario.rider is not None)
    object.__setattr__(res, "speed_note", str(controller.speed_note))
    return res


def single_run_setup(controller: Controller, params: TransporterParams | None = None,
                     scenario: Scenario | None = None, *, substep: float = 1e-3) -> tuple[KernelSetup, Any]:
    """The kernel's setup and plant of one run on the ideal plant, as :func:`simulate` builds them (RK4).

    For code that drives :func:`segctrl.simulate.kernel.run_numpy` with its own policy on the very
    loop :func:`simulate` runs (the software-in-the-loop check of an exported controller).

    Parameters
    ----------
    controller : Controller
        Its ``dt`` (s) is the sample time, its ``limits_`` the actuator limits unless the scenario
        overrides them; a controller on an estimator brings its sensors' table.
    params : TransporterParams, optional
        The transporter (report defaults if omitted).
    scenario : Scenario, optional
        What happens during the run (10 s from upright if omitted).
    substep : float
        RK4 step (s), dividing ``dt``; default 1 ms.

    Returns
    -------
    setup : KernelSetup
        The grid, initial state, references, pushes, noise, delays, limits and sensors of the run.
    plant : object
        What the kernel integrates: the ideal plant's fast form at the scenario's slope.
    """
    scenario = scenario if scenario is not None else Scenario()
    if not isinstance(scenario, Scenario):
        raise ParameterError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    _, dt, limits, _ = _controller_timing(controller)
    n_steps, n_sub = _grid(scenario.t_end, dt, substep)
    bs = BatchScenario.from_scenario(scenario)
    model, slope = _single_plant(None, params if params is not None else TransporterParams(), scenario)
    s0 = _initial_states(model, bs.theta0, bs.x_dot0)
    sensors = _sensor_table(controller, 1, dt, model.params, slope)  # a loop on an estimator: its sensors
    return _setup(bs, s0, dt, n_sub, n_steps, limits, sensors), _kernel_plant(model, slope)


def _single_plant(plant: Any, p: TransporterParams, scenario: Scenario) -> tuple[Any, float]:
    if plant is None:
        return IdealPlant(p, slope=scenario.slope), scenario.slope
    if not isinstance(plant, Plant):
        raise ParameterError(f"plant {type(plant).__name__}: does not implement the Plant protocol "
                             "(segctrl.plant.Plant: n_states, rhs, step, measure, initial_state, monitor, "
                             "take, kernel_form, ...; inherit segctrl.plant.PlantBase for the defaults)")
    plant_slope = float(plant.slope)
    if scenario.slope != 0.0 and plant_slope != 0.0 and scenario.slope != plant_slope:
        raise ParameterError(f"scenario slope = {scenario.slope} rad conflicts with the plant's slope = "
                             f"{plant_slope} rad: set it in one place")
    if plant.kernel_form(plant_slope) is not None:  # a plant whose engine form takes the scenario's slope
        return plant, scenario.slope or plant_slope
    if scenario.slope != 0.0:
        raise ParameterError(f"scenario slope = {scenario.slope} rad: give the slope to the plant "
                             f"{type(plant).__name__} instead")
    return plant, 0.0


def _kernel_plant(model: Any, slope: Any) -> Any:
    """What the kernel integrates: the plant's fast form at ``slope``, or the plant itself."""
    form = model.kernel_form(slope)
    return model if form is None else form


def _single_result(out: dict[str, Any], setup: KernelSetup, name: str, method: str,
                   scenario: Scenario) -> ClosedLoopResult:
    K, dt = setup.n_steps, setup.dt
    t = np.arange(K + 1) * dt
    metrics = {k: v[0] for k, v in M.finalize(out["raw"], dt, K * dt, K).items()}
    metrics.update({k: v[0] for k, v in out.get("extra", {}).items()})  # plant metrics (slip)
    states, inputs, meas = out["states"][0], out["inputs"][0], out["measurements"][0]
    ref, lean = setup.r_grid[0], setup.lean_grid
    wish = None
    if "wish" in out:  # a rider: his wish and his lean (added to the scenario's)
        wish, lean = out["wish"][0], out["rider_lean"][0]
    plant_states = out.get("plant_states")
    ps = None if plant_states is None else plant_states[0]
    keep = np.isfinite(states[:, 2])
    t, states, inputs, meas, ref, lean = t[keep], states[keep], inputs[keep], meas[keep], ref[keep], lean[keep]
    if wish is not None:
        wish = wish[keep]
    if ps is not None:
        ps = ps[keep]
    if metrics["tipped"]:
        s_tip, y_tip = out["s_final"][0], out["y_final"][0]
        t = np.append(t, metrics["time_upright"])
        states = np.vstack((states, y_tip[:4]))
        inputs = np.vstack((inputs, inputs[-1:]))
        meas = np.vstack((meas, meas[-1:]))
        ref, lean = np.append(ref, ref[-1]), np.append(lean, lean[-1])
        if wish is not None:
            wish = np.append(wish, wish[-1])
        if ps is not None:
            ps = np.vstack((ps, s_tip))
    lim = tuple(float(v) for v in setup.limits[0])
    return ClosedLoopResult(t=t, states=states, inputs=inputs, measurements=meas, reference=ref, lean=lean,
                            metrics=metrics, controller=name, limits=lim, plant_states=ps,  # type: ignore[arg-type]
                            method=method, dt=dt, scenario=scenario, wish=wish,
                            measurement_names=measurement_names(setup.sensors is not None))


# ----------------------------------------------------------------------------- batch
def simulate_batch(
    controller: Controller,
    params: TransporterParams | BatchParams | None = None,
    scenarios: Scenario | BatchScenario | Sequence[Scenario] | None = None,
    *,
    chunk_size: int = DEFAULT_CHUNK,
    keep_trajectories: bool = False,
    plant_factory: Callable[[Any, NDArray[np.float64]], Any] | None = None,
    substep: float = 1e-3,
    engine: Engine = "auto",
    sensor_table: NDArray[np.float64] | None = None,
) -> BatchResult:
    """n independent closed loops in one call, in chunks; metrics per run.

    Parameters
    ----------
    controller : Controller
        One controller for every run (it is reset for each). A linear one runs vectorized.
    params : TransporterParams or BatchParams, optional
        One transporter for all runs, or one per run (length n).
    scenarios : Scenario, BatchScenario or list of Scenario, optional
        One scenario for all runs (broadcast to the length of ``params``), or one per run.
    chunk_size : int
        Runs per kernel call; bounds memory (default 4096).
    keep_trajectories : bool
        Keep the sampled trajectories (memory then grows with n).
    plant_factory : callable, optional
        ``plant_factory(params_chunk, slope_chunk) -> plant`` for another plant (numpy path).
    substep : float
        RK4 step (s); default 1 ms.
    engine : {"auto", "numpy", "numba"}
        "auto" uses the compiled numba kernel when numba is installed and the plant is the
        ideal one with a linear controller, numpy otherwise (and with a rider or a thrust dither,
        which the compiled kernel does not simulate). Each run's result does not depend on the
        chunk it runs in.
    sensor_table : ndarray of shape (n, len(SENSOR_COLUMNS)), optional
        Per-run sensor parameters (Monte Carlo sensor uncertainties and faults) for a controller
        that measures through sensors (an estimator); default: its sensor set for every run.

    Returns
    -------
    BatchResult
    """
    t_start = time.perf_counter()
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise ParameterError(f"chunk_size = {chunk_size!r}: must be an integer >= 1")
    if engine not in ("auto", "numpy", "numba"):
        raise ParameterError(f"engine = {engine!r}: must be 'auto', 'numpy' or 'numba'")
    params = params if params is not None else TransporterParams()
    if not isinstance(params, (TransporterParams, BatchParams)):
        raise ParameterError(f"params: expected TransporterParams or BatchParams, got {type(params).__name__}")
    bs = _as_batch_scenario(scenarios)
    n_p = _n_params(params)
    n = max(n_p, bs.n)
    if n_p not in (1, n) or bs.n not in (1, n):
        raise ParameterError(f"params have {n_p} runs but scenarios {bs.n}: give equal lengths, or one of either")
    if bs.n == 1 and n > 1:
        bs = bs.take(np.zeros(n, dtype=np.int64))
    form, dt, limits, name = _controller_timing(controller)
    n_steps, n_sub = _grid(bs.t_end, dt, substep)
    use_numba = False
    ridden = bs.riders is not None
    if ridden and engine == "numba":
        raise ParameterError("engine = 'numba': a rider leans at every substep, which the compiled kernel does "
                             "not simulate; use engine='numpy' or 'auto'")
    pushed = controller.pushback() is not None  # the pushback law runs around the policy, in numpy
    if pushed and engine == "numba":
        raise ParameterError("engine = 'numba': the compiled kernel does not run a pushback (its law wraps the "
                             "controller's policy in numpy); use engine='numpy' or 'auto'")
    dithered = bool(np.any(bs.thrust_dither != 0.0))
    if dithered and engine == "numba":
        raise ParameterError("engine = 'numba': the compiled kernel does not add a thrust dither "
                             "(thrust_dither > 0); use engine='numpy' or 'auto' (which runs it on numpy)")
    if form is not None and plant_factory is None and not ridden and not pushed and not dithered:
        if engine == "numba":
            if not _numba_available():
                raise ParameterError("engine = 'numba': numba is not installed (pip install numba)")
            use_numba = True
        elif engine == "auto":
            use_numba = _numba_available()
    elif engine == "numba":
        raise ParameterError("engine = 'numba' needs a linear controller on the ideal plant; "
                             "use engine='numpy' or 'auto'")
    batch_policy = controller.batch_policy() if form is None else None  # e.g. the linear MPC's, all runs at once
    if ridden and n > 1 and batch_policy is not None and batch_policy.measures_lean:
        batch_policy = None  # one rider lean for all runs (the MPCs'): under riders, each his own, stepped
    engine_used = "numba" if use_numba else ("numpy" if form is not None else
                                             ("batch" if batch_policy is not None else "step"))
    raw = np.empty((n, M.N_RAW))  # filled chunk by chunk: memory bounded by the chunk plus n rows
    trajs, extras = [], []
    for start in range(0, n, int(chunk_size)):
        sl = slice(start, min(n, start + int(chunk_size)))
        bsc = bs.take(sl)
        pc = _slice_params(params, sl)
        if plant_factory is not None:
            model = plant_factory(pc, bsc.slope)
            kplant: Any = _kernel_plant(model, bsc.slope)
        else:
            model = IdealPlant(pc if isinstance(pc, TransporterParams) else pc[0])
            kplant = IdealBatchRHS(pc, bsc.slope)
        s0 = _initial_states(model, bsc.theta0, bsc.x_dot0)
        table = None if sensor_table is None else np.asarray(sensor_table, dtype=float)[sl]
        setup = _setup(bsc, s0, dt, n_sub, n_steps, limits,
                       _sensor_table(controller, sl.stop - sl.start, dt, pc, bsc.slope, table))
        if use_numba:
            from segctrl.simulate.kernel_numba import run_numba  # loads numba: the batches only

            out = run_numba(setup, kplant, form, record=keep_trajectories)
        elif form is not None:
            out = run_numpy(setup, kplant, with_pushback(LinearPolicy(form), controller, sl), record=keep_trajectories)
        elif batch_policy is not None:
            out = run_numpy(setup, kplant, with_pushback(batch_policy, controller, sl), record=keep_trajectories)
        else:
            out = _run_per_run(setup, controller, keep_trajectories, pc, bsc, plant_factory)
        raw[sl] = out["raw"]
        extras.append(out.get("extra", {}))
        if keep_trajectories:
            trajs.append(out)
    result = BatchResult(metrics=M.finalize(raw, dt, n_steps * dt, n_steps), scenario=bs, params=params,
                         controller=name, engine=engine_used, dt=dt, limits=bs.limits_for(limits),
                         tracks_speed=bool(controller.tracks_speed) or ridden,
                         measurement_names=measurement_names(controller.sensors() is not None))
    for key in extras[0] if extras else ():  # plant metrics (slip): same keys in every chunk
        result.metrics[key] = np.concatenate([e[key] for e in extras])
    result.metrics["loop_spectral_radius"] = (
        loop_spectral_radii(controller.local_linear_form(), params, bs.delay_steps, n, controller.sensors())
        if plant_factory is None else np.full(n, np.nan))
    if keep_trajectories:
        t = np.arange(n_steps + 1) * dt
        result.t = t
        result.states = np.concatenate([o["states"] for o in trajs])
        result.inputs = np.concatenate([o["inputs"] for o in trajs])
        result.measurements = np.concatenate([o["measurements"] for o in trajs])
        result.reference = bs.speed_on_grid(t)
        result.lean = bs.lean_on_grid(t)
        if ridden:
            result.wish = np.concatenate([o["wish"] for o in trajs])
            result.rider_lean = np.concatenate([o["rider_lean"] for o in trajs])
    result.elapsed_s = time.perf_counter() - t_start
    return result


def _run_per_run(setup: KernelSetup, controller: Any, record: bool, params: Any, bs: BatchScenario,
                 plant_factory: Any) -> dict[str, Any]:
    """Controllers without a linear form: one run at a time through ``controller.step``."""
    outs = []
    for i in range(setup.n):
        sl = slice(i, i + 1)
        p_i = _slice_params(params, sl)
        if plant_factory is not None:
            model = plant_factory(p_i, bs.slope[sl])
            kplant: Any = _kernel_plant(model, bs.slope[sl])
        else:
            kplant = IdealBatchRHS(p_i, bs.slope[sl])
        sub = KernelSetup(
            dt=setup.dt, n_sub=setup.n_sub, n_steps=setup.n_steps, s0=setup.s0[sl],
            r_grid=setup.r_grid[sl], lean_grid=setup.lean_grid, push_force=setup.push_force[sl],
            push_duration=setup.push_duration[sl], push_time=setup.push_time[sl],
            noise_std=setup.noise_std[sl], noise_seed=setup.noise_seed[sl],
            delay=setup.delay[sl], limits=setup.limits[sl], band=setup.band,
            track_start=setup.track_start_or_never()[sl], settle_start=setup.settle_start_or_never()[sl],
            hold_start=setup.hold_start, dither=None if setup.dither is None else setup.dither[sl],
            sensors=None if setup.sensors is None else setup.sensors[sl],
            rider=None if setup.rider is None else setup.rider.take(sl))
        outs.append(run_numpy(sub, kplant, StepPolicy(controller), record=record))
    merged = {key: np.concatenate([o[key] for o in outs]) for key in ("raw", "s_final", "y_final")}
    merged["extra"] = {key: np.concatenate([o["extra"][key] for o in outs]) for key in outs[0].get("extra", {})}
    if record:
        for key in ("states", "inputs", "measurements", *(("wish", "rider_lean") if setup.rider is not None else ())):
            merged[key] = np.concatenate([o[key] for o in outs])
    return merged
