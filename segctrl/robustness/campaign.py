"""A Monte Carlo campaign: the same samples for every controller, in chunks, into one store.

The driver splits the samples still missing from the store into chunks and hands each
(controller, chunk) to an executor as a small task -- the design text, the seed and the
sample indices. The worker (:func:`run_task`) redraws those samples from their own
streams (:mod:`segctrl.robustness.sampling`), designs the controller once per process on
the *nominal* transporter (robustness: a controller designed for the model, run on
perturbed plants), runs the chunk through the closed-loop engine
(:func:`segctrl.simulate.closedloop.simulate_batch`, vectorized for linear controllers
and for the linear MPC -- its batch policy steps a chunk of runs at once, see
:mod:`segctrl.controllers.mpc_batch` --, one run at a time for the others) and returns
parameters and metrics. The driver writes each chunk to the SQLite store in one
transaction as it arrives, so memory is bounded by the chunk size and an interrupted
campaign resumes exactly where it stopped.

The ``[montecarlo]`` design table::

    [montecarlo]
    samples = 10000         # default sample count (--samples overrides)
    seed = 2026             # campaign seed (--seed overrides)
    t_end = 10.0            # run length (s): at least the last push's end + settle_time + settle_hold
    chunk_size = 1000       # samples per task (memory: ~ chunk_size x few kB)
    controllers = ["design", "open_loop"]   # --controllers overrides; see resolve_controllers
    worst = 10              # worst samples kept in the summary
    bins = 10               # bins of the per-parameter failure rates
    rider = false           # a rider in every run (the [rider] table's; segctrl montecarlo --rider)

With ``rider = true`` every run has a rider in the loop (:mod:`segctrl.rider`), the design's ``[rider]``
with the sample's ``rider_delay``, ``rider_gain`` and ``rider_lag`` where ``[uncertainty]`` draws them
(:func:`design_with_rider` declares the default spread, :data:`segctrl.robustness.uncertainty.RIDER_SPREAD`).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl import __version__
from segctrl.controllers.base import Controller
from segctrl.controllers.registry import resolve_controller_name
from segctrl.controllers.settings import ControllerSpec
from segctrl.design import Design, DesignContext, check_keys, get_number, parse_design, shipped_designs
from segctrl.errors import ControllerError, DesignError, ParameterError, SegctrlError, suggest
from segctrl.estimation.registry import ESTIMATOR_TYPES, with_estimator
from segctrl.estimation.settings import design_plant, loop_from_design
from segctrl.limits import MAX_SAMPLES, MAX_T_END, check_campaign, check_count
from segctrl.params import BatchParams, TransporterParams
from segctrl.plant.registry import design_with_plant, engine_plant_factory, plant_from_design, plant_spec
from segctrl.rider.settings import parse_rider_table, rider_settings
from segctrl.rider.wish import ride_time
from segctrl.robustness.executors import SerialExecutor
from segctrl.robustness.metrics import simulate_command, summarize
from segctrl.robustness.sampling import SampleSet, column_names, draw_samples
from segctrl.robustness.store import ResultStore, StoreError, jsonable
from segctrl.robustness.uncertainty import NOISE_KEYS, SENSOR_KEYS, UncertaintySpec, rider_sampling, sampled_riders
from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.scenario import BatchScenario, Scenario, rider_scenario, speed_schedule
from segctrl.toml_text import dumps

__all__ = [
    "METRIC_COLUMNS",
    "CampaignResult",
    "ControllerChoice",
    "MonteCarloSettings",
    "campaign_controllers",
    "default_store",
    "design_with_rider",
    "estimator_entry",
    "late_pushes",
    "parse_montecarlo",
    "resolve_controllers",
    "run_campaign",
    "run_task",
    "undisturbed",
]

#: The verdict's criteria stored per run (0/1, segctrl.simulate.verdict), beside ``ok``.
VERDICT_FLAGS: tuple[str, ...] = ("overspeed", "runaway", "not_settled", "settle_unjudged", "unstable_loop")
#: Per-run metrics stored for every (controller, sample): the engine's METRIC_NAMES and the loop's
#: spectral radius, then the run's verdict (segctrl.simulate.verdict): :data:`VERDICT_FLAGS` and ``ok`` (0/1).
METRIC_COLUMNS: tuple[str, ...] = (
    "tipped", "time_upright", "tip_direction", "max_abs_theta", "settling_time", "peak_thrust",
    "peak_beta", "time_saturated", "speed_error", "control_energy", "final_x", "final_speed",
    "max_speed", "speed_tracking_rms", "settle_theta_amplitude", "settle_thrust_amplitude", "settle_window",
    "speed_growth", "loop_spectral_radius", *VERDICT_FLAGS, "ok",
)
#: The verdict columns a store must have to be resumed (a store from before them is refused: its ok
#: fractions count runs that never settle).
VERDICT_COLUMNS: tuple[str, ...] = ("max_speed", "speed_tracking_rms", "settle_theta_amplitude", *VERDICT_FLAGS, "ok")
#: Stored beside them under riders (``[montecarlo] rider = true``): the run did not follow its rider's wish
#: (the verdict's speed tracking, 0/1), the criterion a rider's campaign is about.
RIDER_FLAG = "speed_tracking"
DEFAULT_EVALUATOR = "segctrl.robustness.campaign:evaluate_chunk"
#: chunk size for controllers without a linear form (MPC): one task per few runs spreads them
NONLINEAR_CHUNK = 4
#: chunk size for controllers stepped for a whole chunk at once (``batch_policy``, the linear MPC):
#: large enough to amortize the per-sample array work, small enough to keep every worker busy (1,000
#: samples: 10 tasks)
BATCH_CHUNK = 100


@dataclass(frozen=True)
class MonteCarloSettings:
    """The ``[montecarlo]`` table (see the module docstring)."""

    samples: int = 1000
    seed: int = 0
    t_end: float = 10.0
    chunk_size: int = 1000
    controllers: tuple[str, ...] = ()
    worst: int = 10
    bins: int = 10
    rider: bool = False


def _int(table: Mapping[str, Any], key: str, ctx: DesignContext, default: int, minimum: int) -> int:
    if key not in table:
        return default
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ctx.error(key, f"{v!r} must be an integer >= {minimum}")
    return int(v)


def parse_montecarlo(table: Mapping[str, Any], ctx: DesignContext) -> MonteCarloSettings:
    """Parse the ``[montecarlo]`` design table."""
    check_keys(table, [f for f in MonteCarloSettings.__dataclass_fields__], ctx)
    ctrl = table.get("controllers", [])
    if isinstance(ctrl, str):
        ctrl = [c.strip() for c in ctrl.split(",") if c.strip()]
    if not isinstance(ctrl, list) or not all(isinstance(c, str) and c for c in ctrl):
        raise ctx.error("controllers", f"{ctrl!r} must be a list of controller names")

    samples = _int(table, "samples", ctx, 1000, 1)
    if samples > MAX_SAMPLES:
        raise ctx.error("samples", f"{samples!r} must be <= {MAX_SAMPLES:,} (segctrl.limits)")
    t_end = float(get_number(table, "t_end", ctx, 10.0, minimum=0.0, strict=True))
    if t_end > MAX_T_END:
        raise ctx.error("t_end", f"{t_end!r} s must be <= {MAX_T_END:g} s (segctrl.limits)")
    rider = table.get("rider", False)
    if not isinstance(rider, bool):
        raise ctx.error("rider", f"{rider!r} must be true or false (a rider in every run)")
    return MonteCarloSettings(
        samples=samples, seed=_int(table, "seed", ctx, 0, 0), t_end=t_end,
        chunk_size=_int(table, "chunk_size", ctx, 1000, 1), controllers=tuple(ctrl),
        worst=_int(table, "worst", ctx, 10, 0), bins=_int(table, "bins", ctx, 10, 1), rider=rider)


# ----------------------------------------------------------------------------- controllers
@dataclass(frozen=True)
class ControllerChoice:
    """A controller of the comparison: its table label and how to build it.

    Attributes
    ----------
    label : str
        Name in tables, JSON and the store ("lqr", "open_loop", ...).
    type : str
        Registered controller type (segctrl.controllers.CONTROLLER_TYPES), or the ``name``
        of a controller object.
    settings : dict
        Keyword settings (from a ``[controller]`` table), empty for the type's defaults.
    source : str or None
        Design file the settings came from (for the re-run command line).
    cls : str or None
        ``"module:Class"`` of a controller object given in Python (None for a name or a
        design file): the worker designs ``Class(**params)``.
    params : dict or None
        That object's :meth:`~segctrl.controllers.base.Controller.get_params`.
    digest : str or None
        Hash of (cls, params): the worker's cache key.
    """

    label: str
    type: str
    settings: dict[str, Any] = field(default_factory=dict)
    source: str | None = None
    cls: str | None = None
    params: dict[str, Any] | None = None
    digest: str | None = None

    @classmethod
    def of(cls, controller: Any, label: str | None = None) -> ControllerChoice:
        """The choice of a controller object (it travels to workers as its class and parameters)."""
        import pickle

        klass = type(controller)
        path = f"{klass.__module__}:{klass.__qualname__}"
        params = controller.get_params()
        digest = hashlib.sha256(pickle.dumps((path, params))).hexdigest()
        name = str(controller.name)
        return cls(label or name, name, {}, None, path, params, digest)

    def build(self, params: Any) -> Any:
        """The controller: designed for ``params`` (the nominal transporter), or the object's own design."""
        if self.cls is not None:
            module, _, name = self.cls.partition(":")
            klass = importlib.import_module(module)
            for part in name.split("."):
                klass = getattr(klass, part)
            return klass(**(self.params or {}))

        return ControllerSpec(self.type, dict(self.settings)).build(params)

    def cache_key(self) -> str:
        """Identifies the controller a worker designs (with the design text's hash)."""
        if self.digest is not None:
            return "object:" + self.digest
        return json.dumps({"label": self.label, "type": self.type, "settings": self.settings,
                           "source": self.source}, sort_keys=True, default=str)

    def task(self) -> dict[str, Any]:
        """The picklable form sent in a task (``ControllerChoice(**task)`` rebuilds it)."""
        return {f: getattr(self, f) for f in self.__dataclass_fields__}


def _rerun_name(c: ControllerChoice, design: Design) -> str:
    """How ``--controllers`` names ``c`` again (the re-run lines): ``design``, its shipped name, or its file."""
    if c.source is not None and c.source == design.source and c.label == c.type:
        return "design"
    if c.source is None or shipped_designs().get(c.label) == Path(c.source):
        return c.label
    return c.source


def _estimator_choice(design: Design, name: str) -> ControllerChoice:
    """The choice of a label ``CONTROLLER+ESTIMATOR`` (what a campaign on estimators prints): that
    controller on that estimator and the design's sensors, as ``--controllers CONTROLLER --estimator
    ESTIMATOR`` runs it; any other name with a ``+`` is refused saying how to spell it."""
    entry = estimator_entry(design, name)
    if isinstance(entry, tuple):
        return ControllerChoice.of(entry[1], entry[0])
    base, _, est = name.rpartition("+")
    estimators = [e for e in ESTIMATOR_TYPES if e != "none"]
    why = (f"'{est}' is no estimator{suggest(est, estimators)}" if est not in ESTIMATOR_TYPES
           else "'none' is the controller alone (name it without '+none')" if base else "no controller before '+'")
    raise DesignError(f"controllers: '{name}': a label CONTROLLER+ESTIMATOR names a controller on an estimator "
                      f"({', '.join(estimators)}), and {why}; e.g. --controllers lqr+kalman, the same as "
                      "--controllers lqr --estimator kalman")


def _own_estimator(design: Design | None) -> Any:
    """The ``[estimator]`` table of ``design`` when it names an estimator (not "none"); else None."""
    spec = design.section("estimator") if design is not None else None
    return spec if spec is not None and spec.type != "none" else None


def _pushed(design: Design) -> bool:
    """Whether the design's controller carries a ``[controller.pushback]`` (built with its motor)."""
    spec = design.section("controller")
    return spec is not None and spec.pushback is not None


def _is_controller(obj: Any) -> bool:
    return isinstance(obj, Controller)


def resolve_controllers(design: Design, names: Sequence[Any]) -> list[ControllerChoice]:
    """Turn ``--controllers`` names (and controller objects) into :class:`ControllerChoice` objects.

    A name means what it means in every command
    (:func:`~segctrl.controllers.registry.resolve_controller_name`): ``design`` (the design's
    own ``[controller]`` table, labelled by its type), a shipped design's name (``pid_beta``:
    designs/pid_beta.toml, labelled by that name), a path to another design file (labelled by
    its name), or ``type:KIND``, a bare registered controller type with its class defaults
    (labelled ``type:KIND``). An
    entry may also be a :class:`~segctrl.controllers.base.Controller` built in Python
    (labelled by its ``name``) or a ``(label, controller)`` pair; it runs as designed.
    """
    out: list[ControllerChoice] = []
    for name in names or ["design"]:
        if _is_controller(name):
            out.append(ControllerChoice.of(name))
        elif isinstance(name, tuple) and len(name) == 2 and isinstance(name[0], str) and _is_controller(name[1]):
            out.append(ControllerChoice.of(name[1], name[0]))
        elif not isinstance(name, str):
            raise DesignError(f"controllers: {name!r} is neither a name, a design file, a Controller nor a "
                              "(label, Controller) pair")
        elif "+" in name and not (name.endswith(".toml") or Path(name).is_file()):
            out.append(_estimator_choice(design, name))
        else:  # one meaning of a name in every command (segctrl.controllers.registry)
            ref = resolve_controller_name(name, design)
            if ref.design is not None and (_own_estimator(ref.design) is not None or _pushed(ref.design)):
                # that loop (or the controller with its pushback), as simulate runs it
                out.append(ControllerChoice.of(loop_from_design(replace(ref.design, params=design.params)),
                                               ref.label))
            else:
                out.append(ControllerChoice(ref.label, ref.type, ref.settings, ref.source))
    labels = [c.label for c in out]
    if len(set(labels)) != len(labels):
        raise DesignError(f"controllers: duplicate controller in {labels}")
    return out


# ----------------------------------------------------------------------------- worker side
_CACHE: dict[str, Any] = {}


def _cached(key: str, make: Callable[[], Any]) -> Any:
    if key not in _CACHE:
        if len(_CACHE) > 32:
            _CACHE.clear()
        _CACHE[key] = make()
    return _CACHE[key]


def base_scenario(design: Design, t_end: float) -> Any:
    """The design's ``[scenario]`` (if the engine parsed one) with the campaign's t_end, and with
    ``[montecarlo] rider = true`` the design's rider in it (:func:`segctrl.simulate.scenario.rider_scenario`)."""
    sc = design.section("scenario")
    sc = sc if isinstance(sc, Scenario) else Scenario()
    settings = design.section("montecarlo") or MonteCarloSettings()
    if settings.rider:
        return rider_scenario(sc, rider_settings(design), t_end=t_end)
    return sc.replace(t_end=t_end)


def design_with_rider(design: Design, *, delay: float | None = None, top_speed_kmh: float | None = None) -> Design:
    """The design re-parsed from text that rides: ``[montecarlo] rider = true``, and the riders sampled.

    Campaign workers re-parse the design *text*, so the rider goes into it: ``[montecarlo] rider = true``
    (and ``t_end`` at least the ride's length, :func:`segctrl.rider.wish.ride_time`: the wish, then its
    tracking and settling judged), ``[rider]`` with ``delay`` / ``top_speed_kmh`` when given
    (``--rider-delay`` / ``--rider-speed``: a given delay is then not sampled), and in ``[uncertainty]``
    the default spread of riders (:func:`segctrl.robustness.uncertainty.rider_sampling`) for each rider
    key it does not declare itself.
    """
    doc = tomllib.loads(design.text)
    table = dict(doc.get("rider", {}))
    ctx = DesignContext(design.source, "rider")
    held = parse_rider_table(table, ctx)  # a value the rider already has is not written (one text per campaign)
    if delay is not None and float(delay) != held.delay:
        table["delay"] = float(delay)
    if top_speed_kmh is not None and float(top_speed_kmh) != held.top_speed_kmh:
        table["top_speed_kmh"] = float(top_speed_kmh)
    rider = parse_rider_table(table, ctx)  # checked before it is written
    if table or "rider" in doc:
        doc["rider"] = table
    unc = dict(doc.get("uncertainty", {}))
    for key, spec in rider_sampling(rider).items():
        if key == "rider_delay" and delay is not None:
            unc.pop(key, None)
        elif key not in unc:
            unc[key] = spec
    doc["uncertainty"] = unc
    mc = dict(doc.get("montecarlo", {}))
    mc["rider"] = True
    sc = design.section("scenario")
    sc = sc if isinstance(sc, Scenario) else Scenario()
    ride = ride_time(rider, sc.settle_time, sc.settle_hold, sc.tracking_settle_time)
    if float(mc.get("t_end", 0.0)) < ride:  # a run cut before the ride is judged would judge nothing of it
        mc["t_end"] = ride
    doc["montecarlo"] = mc
    return parse_design(dumps(doc), source=design.source, name=design.name)


def batch_inputs(samples: SampleSet, spec: UncertaintySpec, base: Any) -> tuple[Any, Any]:
    """BatchParams and BatchScenario of a chunk of samples on top of the base scenario."""
    cols, n = samples.columns, len(samples)
    params = BatchParams(**{k: cols[k] for k in ("base_mass", "rider_mass", "wheel_inertia", "rider_inertia",
                                                  "wheel_radius", "gravity", "com_height")})
    fixed = list(base.pushes)
    pf = [np.full(n, p.force) for p in fixed] + [cols[f"push{j}_force"] for j in range(spec.pushes)]
    pd = [np.full(n, p.duration) for p in fixed] + [cols[f"push{j}_duration"] for j in range(spec.pushes)]
    pt = [np.full(n, p.time) for p in fixed] + [cols[f"push{j}_time"] for j in range(spec.pushes)]

    def stack(a: list[NDArray]) -> NDArray | None:
        return np.stack(a, axis=1) if a else None

    noise = np.tile(np.asarray(base.noise_std, dtype=float), (n, 1))
    for c, key in enumerate(NOISE_KEYS):
        if key in cols:
            noise[:, c] = cols[key]
    times, values = speed_schedule(base.speed_command)
    speed = np.tile(values, (n, 1))
    if "speed_command" in cols:
        times, speed = np.array([0.0]), cols["speed_command"][:, None]
    kw: dict[str, Any] = {}
    for key in ("thrust_max", "beta_max", "thrust_rate_max", "beta_rate_max"):
        if key in cols:
            kw[key] = cols[key]
        elif base.limits is not None:  # an InputLimits, or a dict of overrides (NaN: the controller's)
            lim = base.limits
            v = float(lim.get(key, math.nan)) if isinstance(lim, dict) else float(getattr(lim, key))
            if not math.isnan(v):
                kw[key] = np.full(n, v)
    bs = BatchScenario(
        n=n, t_end=base.t_end, theta0=cols.get("theta0", base.theta0), x_dot0=cols.get("x_dot0", base.x_dot0),
        slope=cols.get("slope", base.slope), push_force=stack(pf), push_duration=stack(pd), push_time=stack(pt),
        noise_std=noise, noise_seed=cols["noise_seed"], delay_steps=cols.get("delay_steps", base.delay_steps),
        speed_times=times, speed_values=speed, rider_lean=base.rider_lean, settle_band=base.settle_band, **kw,
        **base.verdict_settings(), riders=None if base.rider is None else sampled_riders(base.rider, cols, n))
    return params, bs


def evaluate_chunk(controller: Any, design: Design, samples: SampleSet, spec: UncertaintySpec,
                   t_end: float) -> dict[str, NDArray]:
    """Run one chunk through the closed-loop engine; metric arrays of shape (n,)."""
    params, bs = batch_inputs(samples, spec, base_scenario(design, t_end))
    res = simulate_batch(controller, params, bs, chunk_size=max(1, len(samples)),
                         **batch_engine_inputs(controller, design, samples, params, bs))
    verdict = res.verdict()
    out = {**res.metrics, **{k: verdict[k].astype(np.int64) for k in (*VERDICT_FLAGS, "ok")},
           RIDER_FLAG: verdict["tracking_failed"].astype(np.int64)}
    return {k: np.asarray(out[k]) for k in metric_columns(design)}


def batch_engine_inputs(controller: Any, design: Design, samples: SampleSet, params: Any,
                        bs: Any) -> dict[str, Any]:
    """The keywords of :func:`~segctrl.simulate.closedloop.simulate_batch` for a chunk of samples.

    The factory of the design's plant unless it is the engine's own (the ideal plant, compiled
    kernel), and for a loop on sensors (an estimator) the per-run sensor table with the samples'
    sensor values and faults.
    """
    factory = engine_plant_factory(design)  # the design's plant, with its own metrics
    kw: dict[str, Any] = {} if factory is None else {"plant_factory": factory}
    sensors = controller.sensors()
    if sensors is not None:  # a loop on sensors: the sampled sensor values and faults, per run
        kw["sensor_table"] = sensors.table(len(samples), controller.dt, params, bs.slope, samples.columns)
    return kw


def metric_columns(design: Design) -> tuple[str, ...]:
    """Stored metrics: :data:`METRIC_COLUMNS`, plus the metrics the design's plant adds (``metric_columns``), and
    under riders :data:`RIDER_FLAG` (whether the run failed to follow its rider's wish, 0/1)."""
    settings = design.section("montecarlo") or MonteCarloSettings()
    rider = (RIDER_FLAG,) if settings.rider else ()
    return METRIC_COLUMNS + tuple(plant_spec(design).plant_class.metric_columns) + rider  # type: ignore[attr-defined]


def _limit_threads(threads: int | None) -> None:
    if threads is None:
        return
    import sys

    if "numba" in sys.modules or importlib.util.find_spec("numba") is not None:
        try:
            import numba

            numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
        except (ImportError, ValueError):  # pragma: no cover - numba optional
            pass


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Evaluate one (controller, chunk) task; runs on any worker (picklable in and out).

    Parameters
    ----------
    task : dict
        ``design_text``, ``design_source``, ``controller`` (a :class:`ControllerChoice` as a
        dict), ``seed``, ``t_end``, ``indices`` (int array), ``evaluator`` ("module:function"),
        ``threads`` (int or None).

    Returns
    -------
    dict
        ``controller`` (label), ``indices``, ``columns`` and ``metrics`` (arrays of shape
        (n,)), ``elapsed_s``.
    """
    t0 = time.perf_counter()
    _limit_threads(task.get("threads"))
    text, source = task["design_text"], task["design_source"]
    dkey = hashlib.sha256(text.encode()).hexdigest()
    design = _cached("design:" + dkey, lambda: parse_design(text, source=source))
    spec = design.section("uncertainty") or UncertaintySpec()
    choice = ControllerChoice(**task["controller"])
    ckey = f"ctrl:{dkey}:{choice.cache_key()}"
    controller = _cached(ckey, lambda: choice.build(design_plant(design)))
    samples = draw_samples(spec, design.params, int(task["seed"]), np.asarray(task["indices"], dtype=np.int64))
    module, _, func = task.get("evaluator", DEFAULT_EVALUATOR).partition(":")
    evaluate = getattr(importlib.import_module(module), func)
    metrics = evaluate(controller, design, samples, spec, float(task["t_end"]))
    return {"controller": choice.label, "indices": samples.indices, "columns": samples.columns,
            "metrics": metrics, "elapsed_s": time.perf_counter() - t0}


def campaign_controllers(design: Any, controllers: list[Any] | None, estimators: list[str]) -> list[Any]:
    """The ``controllers`` of a Monte Carlo campaign, each on every estimator in ``estimators``.

    "none" keeps a controller as named (its results are those of the campaign without
    estimators; a design with its own ``[estimator]`` runs on it); any other estimator adds
    ``(label + "+" + estimator, loop)`` -- the state-feedback controller on that estimator -- so
    the summaries come per estimator, on the same samples (common random numbers). The
    estimator's settings are the named design's ``[estimator]`` table when it is of that type,
    else the campaign design's, else the estimator's defaults; its sensors the campaign design's
    ``[sensors]``, else the named design's, else the default set.
    """
    names = controllers or ["design"]
    out: list[Any] = []
    for est in estimators:
        if est not in ESTIMATOR_TYPES:
            raise ControllerError(f"estimator '{est}'{suggest(str(est), ESTIMATOR_TYPES)}: must be one of "
                                  f"{', '.join(ESTIMATOR_TYPES)}")
    for name in names:
        if isinstance(name, str) and "+" not in name:
            ref = resolve_controller_name(name, design)
            label, own = ref.label, ref.design
            controller = ControllerSpec(ref.type, dict(ref.settings)).build(design.params)
        else:
            (choice,) = resolve_controllers(design, [name])
            label, own, controller = choice.label, None, choice.build(design.params)
        for est in estimators:
            if est == "none":
                out.append(name)
                continue
            spec = next((t for t in (_own_estimator(own), design.section("estimator"))
                         if t is not None and t.type == est), None)
            sensors = design.section("sensors") or (own.section("sensors") if own is not None else None)
            loop = with_estimator(controller, est, plant=design.params, sensors=sensors,
                                  settings=spec.settings if spec is not None else {})
            out.append((f"{label}+{est}", loop))
    return out


def estimator_entry(design: Design, name: Any) -> Any:
    """A ``--controllers`` entry, with a label ``CONTROLLER+ESTIMATOR`` turned into its (label, loop) pair.

    The pair is the one :func:`campaign_controllers` makes for a
    campaign on estimators (the controller on that estimator and the design's sensors); any other
    entry is returned as it is.
    """
    if not isinstance(name, str) or "+" not in name:
        return name
    base, _, est = name.rpartition("+")
    if not base or est not in ESTIMATOR_TYPES or est == "none":
        return name
    return campaign_controllers(design, [base], [est])[0]


def rerun_sample(design: Design, index: int, controller: str | None = None, *, seed: int | None = None,
                 method: str = "rk4", samples: int | None = None) -> tuple[Any, dict[str, Any], ControllerChoice]:
    """Re-run sample ``index`` of a campaign alone, with its trajectory.

    ``samples`` is the campaign's size (default ``[montecarlo] samples``): an index at or beyond
    it is no sample of the campaign and is refused.

    The sample is redrawn from (seed, index) -- no store needed -- and run through the
    engine's single-run :func:`segctrl.simulate.closedloop.simulate`, the controller
    designed on the nominal transporter as in the campaign. ``controller`` may be a label
    ``CONTROLLER+ESTIMATOR`` of a campaign on estimators (``--estimator``, e.g. ``lqr+kalman``):
    such a loop on sensors runs as one run of the campaign's batch engine, with the sample's
    sensor values and faults, so that its metrics equal the stored ones bit for bit.

    Returns
    -------
    result : ClosedLoopResult
    sample : dict
        The sample's parameters.
    choice : ControllerChoice
    """
    settings = design.section("montecarlo") or MonteCarloSettings()
    spec = design.section("uncertainty") or UncertaintySpec()
    seed = int(settings.seed if seed is None else seed)
    if index < 0:
        raise SegctrlError(f"index = {index}: a sample index must be >= 0")
    size = int(settings.samples if samples is None else samples)
    if index >= size:
        raise SegctrlError(f"index = {index}: the campaign has {size} samples, indices 0..{size - 1} (a larger "
                           "campaign: give its sample count, --samples, or its --store)")
    names = [controller] if controller else list(settings.controllers or ["design"])[:1]
    choice = resolve_controllers(design, [estimator_entry(design, names[0])])[0]
    ctrl = choice.build(design_plant(design))
    samples = draw_samples(spec, design.params, seed, np.array([index]))
    params, bs = batch_inputs(samples, spec, base_scenario(design, settings.t_end))
    if ctrl.sensors() is not None:  # a loop on sensors: as the campaign ran it (a batch of one)

        if method != "rk4":
            raise SegctrlError(f"method = {method!r}: a loop on sensors re-runs with the engine's 'rk4'")
        batch = simulate_batch(ctrl, params, bs, chunk_size=1, keep_trajectories=True,
                               **batch_engine_inputs(ctrl, design, samples, params, bs))
        return batch.run(0), samples.row(0), choice
    factory = engine_plant_factory(design)  # the design's plant (the scenario's slope, if any, overriding its own)
    model = None if factory is None else factory(params[0], np.array([bs.scenario(0).slope]))
    sc = bs.scenario(0) if model is None else bs.scenario(0).replace(slope=0.0)
    res = simulate(ctrl, params[0], sc, method=method, plant=model)  # type: ignore[arg-type]
    return res, samples.row(0), choice


# ----------------------------------------------------------------------------- driver side
@dataclass
class CampaignResult:
    """What a campaign did, and its summary per controller (see segctrl.robustness.metrics).

    ``stored`` is True when the store already held this campaign complete (same design, seed,
    run length, samples and controllers) and the result was read, not recomputed (``ran`` 0);
    ``warnings`` are "warning: ..." lines about inputs that are legal but probably not meant.
    """

    store: Path
    samples: int
    seed: int
    elapsed_s: float
    ran: int
    resumed: bool
    executor: dict[str, Any]
    controllers: dict[str, dict[str, Any]]
    settings: dict[str, Any]
    stored: bool = False
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["store"] = str(self.store)
        return d


def describe_controller(controller: Any) -> dict[str, Any]:
    """What the store records of a controller: its class and parameters (JSON-ready)."""
    klass = type(controller)
    return {"class": f"{klass.__module__}:{klass.__qualname__}", "params": jsonable(controller.get_params())}


def fingerprint(design: Design, seed: int, t_end: float, evaluator: str) -> dict[str, Any]:
    """What a resumed campaign must share with the stored one."""
    return {"design_sha256": hashlib.sha256(design.text.encode()).hexdigest(), "seed": int(seed),
            "t_end": float(t_end), "evaluator": evaluator}


def default_store(design: Design, seed: int, n: int, fp: Mapping[str, Any],
                  described: Mapping[str, Any]) -> Path:
    """The store of a campaign whose caller named none: ``<design>-seed<S>-n<N>-<hash>.mc.sqlite``.

    The hash (8 hex digits) covers what defines the campaign -- the design's text, seed, run
    length, evaluator (``fp``, :func:`fingerprint`), the sample count and every controller's
    label, class and parameters (``described``) -- so two different campaigns on one design
    never meet in one default store, and the same command finds its own store again (complete:
    its result; interrupted: ``resume``).
    """
    key = json.dumps({"fingerprint": dict(fp), "samples": int(n), "controllers": dict(described)},
                     sort_keys=True, default=str)
    digest = hashlib.sha256(key.encode()).hexdigest()[:8]
    return Path(f"{design.name}-seed{int(seed)}-n{int(n)}-{digest}.mc.sqlite")


def undisturbed(spec: UncertaintySpec, base: Any) -> bool:
    """True when every sample of a campaign starts at rest and upright and nothing disturbs it.

    That is: no initial tilt, the initial speed equal to a speed command that never changes, no
    push of non-zero force, no slope, no rider lean and no sensor value or fault drawn -- in the
    base scenario (``[scenario]``) and in ``spec`` (``[uncertainty]``). Noise, delay, limits and
    the transporter's parameters do not move a run off its equilibrium, so the verdict of such a
    campaign only says whether each loop holds still.
    """
    def one(key: str, nominal: float) -> float | None:  # the value of ``key`` in every sample, or None
        d = spec.dists.get(key)
        if d is None:
            return float(nominal)
        return float(d.args["value"]) if d.is_fixed else None

    times, values = speed_schedule(base.speed_command)
    command: float | None = float(values[0])
    if np.any(values != values[0]) or (times[0] > 0 and values[0] != 0):
        command = None  # a step of the speed command (0 before its first step)
    if "speed_command" in spec.dists:  # a sampled command replaces the schedule
        command = one("speed_command", 0.0)
    speed = one("x_dot0", base.x_dot0)
    pushed = any(p.force != 0 and p.duration > 0 for p in base.pushes) or (
        spec.pushes > 0 and one("push_force", 1.0) != 0)
    return (one("theta0", base.theta0) == 0 and command is not None and speed == command and not pushed
            and one("slope", base.slope) == 0 and base.rider_lean is None and base.rider is None
            and not any(k in spec.dists for k in SENSOR_KEYS))


def late_pushes(spec: UncertaintySpec, base: Any) -> list[str]:
    """``warning:`` lines for pushes that start at or after the runs' end (``base.t_end``): they never happen.

    A ``[scenario]`` push is named by its start; a drawn ``push_time`` by the share of its
    distribution at or past the end (from its inverse CDF; under 0.1 % is not worth a word).
    """
    t_end = float(base.t_end)
    out = [f"warning: [scenario] push at {p.time:g} s starts at or after the runs' end (t_end = {t_end:g} s) and "
           "never happens: start it earlier or lengthen [montecarlo] t_end" for p in base.pushes if p.time >= t_end]
    d = spec.dists.get("push_time")
    if spec.pushes and d is not None:
        u_lo, u_hi = 0.0, 1.0  # the largest u whose push time is before t_end (the inverse CDF increases)
        if float(d.transform(np.array([0.0]))[0]) >= t_end:
            u_hi = 0.0
        else:
            for _ in range(40):
                mid = 0.5 * (u_lo + u_hi)
                u_lo, u_hi = (mid, u_hi) if float(d.transform(np.array([mid]))[0]) < t_end else (u_lo, mid)
        share = 1.0 - u_hi
        if share > 1e-3:
            out.append(f"warning: [uncertainty] push_time: {share:.1%} of the pushes start at or after the runs' "
                       f"end (t_end = {t_end:g} s) and never happen: those samples are not pushed; keep push_time "
                       "below t_end or lengthen [montecarlo] t_end")
    return out


def stored_result(path: Path, resume: bool, design: Design, fp: dict[str, Any], n: int,
                  choices: Sequence[ControllerChoice], described: Mapping[str, Any]) -> Any:
    """The open store at ``path`` when it holds this very campaign complete, else None.

    Without ``resume`` an existing store is refused with a
    :class:`~segctrl.robustness.store.StoreError` saying what differs and what to do: another
    campaign (design, seed, run length, evaluator, a controller's settings) needs another store;
    more samples, a new controller or an unfinished campaign need ``--resume``. With ``resume``
    only the complete identical campaign is returned here (the rest resumes as before).
    """
    if not path.exists():
        return None
    store = ResultStore.open(path)
    try:
        stored = json.loads(store.meta.get("fingerprint", "{}"))
        other = [f"{k} (stored {stored.get(k)!r}, now {fp[k]!r})" for k in fp if stored.get(k) != fp[k]]
        extend = []
        n_stored = int(store.meta.get("samples", 0))
        if n_stored != n:
            extend.append(f"samples (stored {n_stored}, now {n})")
        recorded = store.controllers_run()
        for c in choices:
            if c.label not in recorded:
                extend.append(f"controller '{c.label}' (not in the store)")
            elif json.dumps(recorded[c.label], sort_keys=True) != json.dumps(described[c.label], sort_keys=True):
                other.append(f"controller '{c.label}' (stored with other settings)")
        complete = not other and not extend and all(m in store.metrics for m in VERDICT_COLUMNS) \
            and all(bool(store.done_mask(c.label, n).all()) for c in choices)
    except BaseException:
        store.close()
        raise
    if complete:
        return store
    store.close()
    if resume:
        return None
    if other:
        raise StoreError(f"store '{path}' already exists and holds another campaign: {', '.join(other)}; "
                         "choose another --store (--resume continues only the same campaign)")
    why = f"differs in {', '.join(extend)}" if extend else "is not complete"
    raise StoreError(f"store '{path}' already exists and its campaign {why}: pass --resume to continue or "
                     "extend that campaign, or choose another --store")


def _open_store(path: Path, resume: bool, design: Design, fp: dict[str, Any], spec: UncertaintySpec) -> Any:
    if resume and path.exists():
        store = ResultStore.open(path)
        stored = json.loads(store.meta.get("fingerprint", "{}"))
        diff = [k for k in fp if stored.get(k) != fp[k]]
        if diff:
            store.close()
            what = ", ".join(f"{k} (stored {stored.get(k)!r}, now {fp[k]!r})" for k in diff)
            raise StoreError(f"resume = True: store '{path}' belongs to another campaign: {what}")
        lacking = [m for m in VERDICT_COLUMNS if m not in store.metrics]
        if lacking:
            store.close()
            raise StoreError(f"resume = True: store '{path}' was made before the run verdict was stored (it lacks "
                             f"{', '.join(lacking)}); start a new store to get ok fractions")
        return store
    return ResultStore.create(path, meta={
        "design_text": design.text, "design_source": design.source, "design_name": design.name,
        "seed": str(fp["seed"]), "segctrl_version": __version__, "fingerprint": json.dumps(fp),
        "settings": json.dumps({"t_end": fp["t_end"], "uncertainty": spec.to_dict()}, default=str)},
        columns=column_names(spec), metrics=metric_columns(design))


def rider_options(design: Design, spec: UncertaintySpec) -> list[str]:
    """The options that give ``segctrl montecarlo DESIGN`` this campaign's riders (``--rider``, and the
    delay and top speed of its rider where they are not sampled); none for a campaign without riders."""
    settings = design.section("montecarlo") or MonteCarloSettings()
    if not settings.rider:
        return []
    rider = rider_settings(design)
    delay = [] if "rider_delay" in spec.dists else ["--rider-delay", repr(rider.delay)]
    return ["--rider", *delay, "--rider-speed", repr(rider.top_speed_kmh)]


def _add_simulate_commands(summary: dict[str, Any], choice: ControllerChoice, design: Design,
                           spec: UncertaintySpec, t_end: float) -> None:
    """Give each worst sample the ``segctrl simulate`` line re-running it alone (None for a controller
    that is a type's defaults: no design file holds it; None for a sampled rider's gain or lag, which
    no option of ``simulate`` sets: ``rerun`` re-runs it)."""
    cols = column_names(spec)
    base = base_scenario(design, t_end)
    ridden = rider_options(design, spec)
    for row in summary["worst"]:
        if choice.source is None or (ridden and any(k in spec.dists for k in ("rider_gain", "rider_lag"))):
            row["simulate"] = None
            continue
        if ridden:
            one = SampleSet(indices=np.array([row["idx"]]), columns={k: np.array([row[k]]) for k in cols})
            params, bs = batch_inputs(one, spec, base)
            p = TransporterParams(**{k: float(getattr(params, k)[0]) for k in TransporterParams.names()})
            sc = bs.scenario(0)
            line = simulate_command(choice.source, p, sc.replace(rider=None))
            row["simulate"] = line.removesuffix(" --json") + " " + " ".join(
                ["--rider", "--rider-delay", repr(sc.rider.delay), "--rider-speed", repr(sc.rider.top_speed_kmh),
                 "--json"])
            continue
        one = SampleSet(indices=np.array([row["idx"]]), columns={k: np.array([row[k]]) for k in cols})
        params, bs = batch_inputs(one, spec, base)
        p = TransporterParams(**{k: float(getattr(params, k)[0]) for k in TransporterParams.names()})
        row["simulate"] = simulate_command(choice.source, p, bs.scenario(0))


def run_campaign(
    design: Design,
    *,
    samples: int | None = None,
    seed: int | None = None,
    controllers: Sequence[Any] | None = None,
    executor: Any = None,
    store: str | Path | None = None,
    resume: bool = False,
    chunk_size: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    evaluator: str = DEFAULT_EVALUATOR,
    plant: str | None = None,
    announce: Callable[[str], None] | None = None,
) -> CampaignResult:
    """Run (or resume) a campaign and summarize it.

    Parameters
    ----------
    design : Design
        With ``[uncertainty]`` (else every sample is the nominal transporter, with its own
        noise seed) and optionally ``[montecarlo]`` and ``[controller]``.
    samples, seed, chunk_size : int, optional
        Override ``[montecarlo]``. With ``resume`` and an existing ``store``, ``samples``
        defaults to the stored campaign's count (the largest it ran), not ``[montecarlo]``'s.
    controllers : list of str, Controller or (label, Controller), optional
        Names, design files or controller objects built in Python (see
        :func:`resolve_controllers`); default ``[montecarlo] controllers`` or "design". An
        object travels to the workers as its class and ``get_params()`` and is designed
        there once per process, so every executor gives the results of this process.
    executor : Executor, optional
        Default :class:`~segctrl.robustness.executors.SerialExecutor`.
    store : path, optional
        The SQLite file; default :func:`default_store` in the current directory, a name of its
        own for each campaign (design, seed, run length, samples, controllers), announced.
    resume : bool
        Continue the campaign in ``store`` (which must match design, seed and t_end);
        more samples or controllers than before are allowed and simply added.
    progress : callable(done, total), optional
        Called after each chunk is stored.
    evaluator : str
        "module:function" evaluating a chunk (the engine; tests may substitute).
    plant : str, optional
        Override the design's ``[plant]`` type: a registered name or ``"package.module:Class"``
        (written into the design text, which the workers re-parse); a plant's own metrics
        (``metric_columns``) go into the store and its ``campaign_summary`` into the summary.
    announce : callable(str), optional
        Called, before any run, with a line for each choice made that the caller did not name:
        the default store's path, a resume's sample count taken from the store.

    Returns
    -------
    CampaignResult
    """
    if plant is not None:
        design = design_with_plant(design, plant)

    changed = design.text_differences()
    if changed:
        raise ParameterError(
            f"design '{design.name}': {', '.join(changed)} differ from the design's text, which the campaign's "
            "workers and its store use; write the change into the text (segctrl.design.parse_design) or use "
            "run_campaign's own options (plant=...)")
    settings = design.section("montecarlo") or MonteCarloSettings()
    spec = design.section("uncertainty") or UncertaintySpec()
    n = int(samples if samples is not None else settings.samples)
    seed = int(seed if seed is not None else settings.seed)
    cs = int(chunk_size if chunk_size is not None else settings.chunk_size)
    say = announce or (lambda line: None)
    if resume and samples is None and store is not None and Path(store).is_file():
        with ResultStore.open(store) as held:  # a resume continues the stored campaign, all of it
            n_held = int(held.meta.get("samples", 0) or 0)
        if n_held and n_held != n:
            say(f"segctrl: --resume without --samples: continuing the {n_held:,} samples of store '{store}' "
                f"(not [montecarlo] samples = {n:,}; --samples N extends or summarizes N)")
            n = n_held
    if n < 1:
        raise SegctrlError(f"samples = {n}: must be >= 1")
    if seed < 0:
        raise SegctrlError(f"seed = {seed}: must be >= 0")
    if cs < 1:
        raise SegctrlError(f"chunk_size = {cs}: must be >= 1")

    check_count("samples", n, MAX_SAMPLES, "samples")  # before any controller is designed
    choices = resolve_controllers(design, list(controllers or settings.controllers))
    linear, described, dts, chunk = {}, {}, [], {}
    on_sensors = False
    for c in choices:  # design each once here: bad settings fail before any work starts
        built = c.build(design_plant(design))
        on_sensors = on_sensors or built.sensors() is not None
        linear[c.label] = bool(built.is_linear)
        described[c.label] = describe_controller(built)
        dts.append(float(built.dt))
        batched = not linear[c.label] and built.batch_policy() is not None
        chunk[c.label] = min(cs, cs if linear[c.label] else BATCH_CHUNK if batched else NONLINEAR_CHUNK)
    ex = executor if executor is not None else SerialExecutor()
    n_stepped = sum(1 for v in linear.values() if not v)
    check_campaign(n, settings.t_end, dt=min(dts), linear=len(choices) - n_stepped, stepped=n_stepped,
                   param_columns=len(column_names(spec)), metric_columns=len(metric_columns(design)),
                   workers=int(ex.workers or 1))  # memory and hours: before any store exists
    fp = fingerprint(design, seed, settings.t_end, evaluator)
    path = Path(store) if store is not None else default_store(design, seed, n, fp, described)
    if store is None:
        say(f"segctrl: store '{path}' (the default for this campaign: the same command finds it again; "
            "--store PATH names it)")
    warnings: list[str] = []
    if not on_sensors and undisturbed(spec, base_scenario(design, settings.t_end)):
        warnings.append("warning: every sample starts at rest and upright and nothing disturbs it (no initial "
                        "tilt or speed, push, speed-command change, slope or rider lean in [scenario] or "
                        "[uncertainty]): the upright and ok fractions say only that each loop holds still (any "
                        "stable loop: 100 %), not how it recovers; make theta0, x_dot0, speed_command or pushes "
                        "uncertain")
    warnings.extend(late_pushes(spec, base_scenario(design, settings.t_end)))
    stored = stored_result(path, resume, design, fp, n, choices, described)
    if stored is not None:  # the same campaign, complete: its result, nothing recomputed
        db = stored
        resume = True
    elif resume and not path.exists():
        legacy = Path(f"{design.name}-seed{seed}.mc.sqlite")  # the default name before each campaign had its own
        older = (f" (the store '{legacy}' here has an earlier version's default name: --store {legacy} "
                 "--resume continues it)" if store is None and legacy.is_file() else "")
        warnings.append(f"warning: --resume: store '{path}' does not exist; starting a new campaign there{older}")
    t0 = time.perf_counter()
    if stored is None:
        db = _open_store(path, resume, design, fp, spec)
    resumed = resume and stored is None and db.count() > 0
    try:
        if stored is None:  # the stored result is read, never rewritten
            db.record_controllers(described)  # a resume must run the same controllers under the same labels
            n_held = int(db.meta.get("samples", 0) or 0)
            if n_held > n:
                warnings.append(f"warning: samples = {n:,}: the summary covers the first {n:,} of the {n_held:,} "
                                f"samples in store '{path}' (a resume without --samples continues all of them)")
            db.set_meta("samples", str(max(n, n_held)))
        todo = {c.label: int((~db.done_mask(c.label, n)).sum()) for c in choices}
        total = sum(todo.values())

        def tasks() -> Iterator[dict[str, Any]]:
            for c in choices:
                for idx in db.missing(c.label, n, chunk[c.label]):
                    yield {"design_text": design.text, "design_source": design.source,
                           "controller": c.task(), "seed": seed, "t_end": settings.t_end,
                           "indices": idx, "evaluator": evaluator, "threads": ex.task_threads}

        done = 0
        if progress:
            progress(0, total)
        for res in ex.imap_unordered(run_task, tasks()):
            db.write_chunk(res["controller"], res["indices"], res["columns"], res["metrics"])
            done += len(res["indices"])
            if progress:
                progress(done, total)
        elapsed = time.perf_counter() - t0
        summaries = {c.label: summarize(db, c.label, n, spec, worst=settings.worst, bins=settings.bins,
                                        campaign_path=design.source,
                                        controller_arg=_rerun_name(c, design), seed=seed,
                                        options=rider_options(design, spec))
                     for c in choices}
        for c in choices:
            _add_simulate_commands(summaries[c.label], c, design, spec, settings.t_end)
            unjudged = summaries[c.label].get("settle_unjudged")
            if unjudged:
                warnings.append(f"warning: {unjudged} of {n} runs of '{c.label}' end too soon after their last "
                                f"disturbance to judge settling (t_end = {settings.t_end:g} s); they count as ok "
                                "and are counted apart (settle_unjudged): lengthen [montecarlo] t_end")
        plant_model = plant_from_design(design)  # the plant's own summary blocks (none for most)
        for c in choices:
            summaries[c.label].update(plant_model.campaign_summary(
                lambda name, label=c.label: db.metric(label, name, n)))
    finally:
        db.close()
    return CampaignResult(store=path, samples=n, seed=seed, elapsed_s=elapsed, ran=done, resumed=resumed,
                          executor=ex.describe(), controllers=summaries,
                          settings={"t_end": settings.t_end, "chunk_size": cs,
                                    "uncertain": spec.uncertain_keys, "pushes": spec.pushes},
                          stored=stored is not None, warnings=warnings)

