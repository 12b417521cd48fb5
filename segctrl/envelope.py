r"""Where balance runs out: the operating envelope over speed, slope and rider mass.

A balancing controller keeps the rider upright by driving the base back under him; it needs
thrust beyond what steady riding takes. The motor's torque-speed envelope (the slip plant's,
:func:`segctrl.plant.slip.motor_torque`) gives less thrust the faster it turns, so at some
speed, uphill or with a heavy rider, nothing is left: the nosedive.

The thrust balance needs in steady riding
-----------------------------------------
Steady riding at speed :math:`v` on a slope :math:`\alpha` (uphill positive) on the slip plant:
the rider upright (:math:`\phi = 0`, the pitch equation at rest), no acceleration, the wheel
rolling (:math:`R\omega = v`). The plant's own equations then ask the motor for the thrust

.. math::

    F_{need} = m g \left(\sin\alpha + c_{rr}\cos\alpha\,\tanh(v/v_{reg})\right),

with :math:`m` the plant's mass (``total_mass``, as in its equations of motion), the rolling
resistance :math:`c_{rr}` and its regularization width :math:`v_{reg}`. Downhill it is
negative: the motor brakes.

The thrust the motor can give
-----------------------------
Forward, at wheel speed :math:`\omega = v/R`, the motor gives at most
:math:`\tau_s\min(1, 1 - \omega/\omega_0')` (current limit :math:`\tau_s`, the stall torque;
voltage limit, back-EMF against the battery: the no-load speed), and the controller at most
its ``thrust_max``:

.. math::

    F_{avail}(v) = \min\left(F_{max},\ \frac{\tau_s}{R}\min\left(1, 1 - \frac{v}{R\,\omega_0'}\right)\right),
    \qquad \omega_0' = \omega_0\,(1 - s),

where the battery sag :math:`s` (a fraction of the battery voltage lost under load) lowers the
no-load speed in proportion (back-EMF is proportional to speed), and leaves the current limit
alone. The **headroom** is :math:`F_{avail} - F_{need}` (N): the thrust left to push the base
forward, back under a rider who falls forward. The **nosedive speed** is where it is gone:

.. math::

    v_{nd} = R\,\omega_0'\left(1 - \frac{F_{need} R}{\tau_s}\right)
    \quad (F_{need} \le \min(F_{max}, \tau_s/R)),

0 where the headroom is gone standing still, None (JSON null) where it is beyond the grid's
last speed. It falls with the rider's mass on the flat and uphill (more thrust needed) and
rises with it downhill (gravity helps the motor hold the base back), and it falls as the road
climbs.

The largest push recovered at speed
-----------------------------------
At each grid point the push search of :mod:`segctrl.recovery` runs at speed: the probe starts
at the speed with the speed command held there, on the slope, on the slip plant with the
sagged motor, and is judged by :meth:`segctrl.recovery.RecoveryCriterion.judge` (the one
recovery criterion; here the push comes at ``push_time`` = 2 s, after the start-up transient,
and the speed bound is the probe's speed plus the criterion's top speed). The probe starts with
the controller reset (its integrators empty) and the slope present from t = 0, so the onset of the
slope at speed -- riding onto a hill -- is part of it: a downhill ride at speed first needs forward
thrust to tip the rider back before it can brake, and where the motor has too little of it left the
probe fails before the push (max_push_N null). The probes of every
grid point run together (one batch of the engine per refinement round), and
:func:`segctrl.recovery.find_boundary` reads each point's boundary off them.
**speed limit**: per slope and mass, the largest speed up to which the reference push (150 N
for 0.2 s: one standard deviation of the push forces of ``designs/robust.toml``) is recovered
at every grid speed, refined by bisection between that grid speed and the next.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import MAX_PUSH_FORCE, MAX_SLOPE, MAX_SPEED, SPEED_MAX
from segctrl.design import parse_design
from segctrl.errors import ParameterError
from segctrl.estimation.settings import loop_from_design
from segctrl.params import BatchParams, TransporterParams
from segctrl.plant.registry import PlantSpec, plant_factory, plant_spec
from segctrl.plant.slip import SlipPlant, motor_torque
from segctrl.plant.slip_params import BatchSlipParams, SlipParams
from segctrl.recovery import Probe, RecoveryCriterion, find_boundary
from segctrl.rider.settings import RIDER_CONSTRAINTS, rider_settings
from segctrl.rider.wish import START_HOLD
from segctrl.robustness.campaign import base_scenario, batch_inputs, design_with_rider
from segctrl.robustness.metrics import wilson_interval
from segctrl.robustness.sampling import SampleSet, draw_samples
from segctrl.robustness.uncertainty import RIDER_KEYS, UncertaintySpec
from segctrl.simulate.closedloop import simulate_batch
from segctrl.toml_text import dumps
from segctrl.validation import Interval

__all__ = ["DEFAULT_MASSES_KG", "DEFAULT_SLOPES_PERCENT", "DEFAULT_SPEEDS_KMH", "PUSHBACK_WISH_KMH", "REFERENCE_PUSH",
           "Envelope", "EnvelopeGrid", "available_thrust", "envelope", "needed_thrust", "nosedive_fractions",
           "nosedive_speed", "pushback_study", "refuse", "ride_summary"]

#: Default speeds (km/h): standstill to 28 km/h, beyond the class's 20 km/h top speed.
DEFAULT_SPEEDS_KMH: tuple[float, ...] = (0.0, 4.0, 8.0, 12.0, 16.0, 20.0, 24.0, 28.0)
#: Default slopes (percent, rise over run): 10 % downhill, level, 10 % uphill.
DEFAULT_SLOPES_PERCENT: tuple[float, ...] = (-10.0, 0.0, 10.0)
#: Default rider masses (kg, the plant's ``rider_mass``: rider plus the 1.5 kg handlebar) for a
#: design without a rider-mass range: riders of 50, 80 and 110 kg.
DEFAULT_MASSES_KG: tuple[float, ...] = (51.5, 81.5, 111.5)
#: The reference push (N) of the speed limit, held :attr:`RecoveryCriterion.push_duration` = 0.2 s.
REFERENCE_PUSH: float = 150.0
#: Default push grid of the search at speed (N): 0 .. 600 N in 100 N steps, the reference push
#: added; two bisection rounds refine each point's bracket to 25 N.
DEFAULT_PUSH_MAX, DEFAULT_PUSH_STEPS, DEFAULT_ROUNDS = 600.0, 6, 2
#: The push comes after the start-up transient of a ride on a slope (s).
PUSH_TIME_AT_SPEED: float = 2.0

SPEED_KMH = Interval(0.0, MAX_SPEED * 3.6, closed="both", unit="km/h")
SLOPE_PERCENT = Interval(-100.0 * math.tan(MAX_SLOPE), 100.0 * math.tan(MAX_SLOPE), closed="neither", unit="%",
                         low_text="-100 (-pi/4)", high_text="100 (pi/4)")
MASS_KG = Interval(0.1, 500.0, closed="both", unit="kg")
SAG = Interval(0.0, 1.0, closed="left", unit="(fraction of the battery voltage)")
PUSH_N = Interval(0.0, MAX_PUSH_FORCE, closed="right", unit="N")


def _axis(name: str, values: Sequence[float], constraint: Interval) -> tuple[float, ...]:
    vals = tuple(float(constraint.check(name, v)) for v in values)
    if not vals:
        raise ParameterError(f"{name} = []: must give at least one value")
    if any(b <= a for a, b in itertools.pairwise(vals)):
        raise ParameterError(f"{name} = {list(vals)!r}: must be strictly increasing")
    return vals


@dataclass(frozen=True)
class EnvelopeGrid:
    """The grid: speeds (km/h, >= 0, increasing), slopes (percent, uphill positive, within
    ``MAX_SLOPE`` = 100 %), rider masses (kg, the plant's ``rider_mass``)."""

    speed_kmh: tuple[float, ...] = DEFAULT_SPEEDS_KMH
    slope_percent: tuple[float, ...] = DEFAULT_SLOPES_PERCENT
    rider_mass_kg: tuple[float, ...] = DEFAULT_MASSES_KG

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed_kmh", _axis("speed_kmh", self.speed_kmh, SPEED_KMH))
        object.__setattr__(self, "slope_percent", _axis("slope_percent", self.slope_percent, SLOPE_PERCENT))
        object.__setattr__(self, "rider_mass_kg", _axis("rider_mass_kg", self.rider_mass_kg, MASS_KG))

    def to_dict(self) -> dict[str, list[float]]:
        """JSON-ready form."""
        return {"speed_kmh": list(self.speed_kmh), "slope_percent": list(self.slope_percent),
                "rider_mass_kg": list(self.rider_mass_kg)}


def _slope_rad(percent: float) -> float:
    return math.atan(percent / 100.0)


def needed_thrust(params: TransporterParams, slip: SlipParams, speed: Any, slope: float) -> Any:
    """Thrust (N) steady riding at ``speed`` (m/s) on ``slope`` (rad) asks of the motor (module docstring)."""
    m, g = params.total_mass, params.gravity
    v = np.asarray(speed, dtype=float)
    return m * g * (math.sin(slope) + slip.rolling_resistance * math.cos(slope)
                    * np.tanh(v / slip.regularization_speed))


def available_thrust(params: TransporterParams, slip: SlipParams, speed: Any, thrust_max: float,
                     sag: float = 0.0) -> Any:
    """Forward thrust (N) the motor and the controller's limit give at ``speed`` (m/s), with battery ``sag``."""
    R = params.wheel_radius
    v = np.asarray(speed, dtype=float)
    sagged = slip.replace(motor_no_load_speed=slip.motor_no_load_speed * (1.0 - sag))
    # the slip plant's own torque-speed limits (segctrl.plant.slip.motor_torque) on an unbounded demand
    tau, _ = motor_torque(np.full(v.shape, np.inf), v / R, sagged)
    return np.minimum(float(thrust_max), np.asarray(tau, dtype=float) / R)


def nosedive_speed(params: TransporterParams, slip: SlipParams, slope: float, thrust_max: float,
                   sag: float = 0.0) -> float:
    """Speed (m/s) where the headroom is gone (0: gone standing still; inf: never)."""
    R = params.wheel_radius
    ts = slip.motor_stall_torque
    need = float(needed_thrust(params, slip, 1.0, slope))  # the rolling term is saturated at riding speed
    if need >= min(float(thrust_max), ts / R):
        return 0.0
    if not math.isfinite(ts) or not math.isfinite(slip.motor_no_load_speed):
        return math.inf
    return R * slip.motor_no_load_speed * (1.0 - sag) * (1.0 - need * R / ts)


@dataclass(frozen=True)
class Envelope:
    """The outcome of :func:`envelope`; arrays indexed [slope][mass][speed] (headroom, max push)
    or [slope][mass] (nosedive speed, speed limit), in the grid's order."""

    grid: EnvelopeGrid
    headroom_N: NDArray[np.float64]
    needed_N: NDArray[np.float64]
    available_N: NDArray[np.float64]
    max_push_N: NDArray[np.float64]
    nosedive_speed_kmh: NDArray[np.float64]
    speed_limit_kmh: NDArray[np.float64]
    reference_push_N: float = REFERENCE_PUSH
    sag: float = 0.0
    runs: int = 0
    seconds: float = 0.0
    criterion: RecoveryCriterion | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: NaN (no push recovered, or beyond the grid) becomes null."""
        def arr(a: NDArray[np.float64]) -> Any:
            return [[_nan_none(v) for v in row] if np.ndim(row) == 1 else arr(row) for row in a]

        return {"grid": self.grid.to_dict(), "indexed": "[slope][mass][speed]; per slope and mass: [slope][mass]",
                "headroom_N": arr(self.headroom_N), "needed_thrust_N": arr(self.needed_N),
                "available_thrust_N": arr(self.available_N), "max_push_N": arr(self.max_push_N),
                "nosedive_speed_kmh": arr(self.nosedive_speed_kmh), "speed_limit_kmh": arr(self.speed_limit_kmh),
                "reference_push_N": self.reference_push_N, "battery_sag": self.sag, "runs": self.runs,
                "seconds": round(self.seconds, 2),
                "criterion": None if self.criterion is None else self.criterion.to_dict("push"), **self.extra}


def _nan_none(v: Any) -> Any:
    f = float(v)
    return None if math.isnan(f) or math.isinf(f) else f


def refuse(controller: Any) -> None:
    """ParameterError for a controller that cannot ride at speed (with the reason)."""
    if not controller.tracks_speed:
        raise ParameterError(f"controller = {controller.name!r}: cannot ride at speed ({controller.speed_note}); "
                             "the envelope needs a design that follows a speed command (e.g. lqi_speed, "
                             "pid_cascade)" + ("; --no-push (push=False) gives its thrust balance alone"
                                               if controller.ridden else ""))


@dataclass
class _Cell:
    """One grid point of the push search: its probes so far, by value."""

    speed: float   # m/s
    slope: float   # rad
    mass: int      # index into the batch's params
    crit: RecoveryCriterion
    probes: dict[float, Probe] = field(default_factory=dict)

    def boundary(self) -> Any:
        values = sorted(self.probes)
        return find_boundary(lambda vs: [self.probes[v] for v in vs], values, refine_points=0, kind="push",
                             criterion=self.crit)


def _run(controller: Any, params: list[TransporterParams], factory: Any,
         jobs: list[tuple[_Cell, float]], substep: float = 1e-3) -> int:
    """Run every (cell, push) probe in one batch of the engine and judge each by its cell's criterion."""
    if not jobs:
        return 0
    batch = BatchParams.stack([params[c.mass] for c, _ in jobs])
    scenarios = [c.crit.scenario("push", v, speed=c.speed, slope=c.slope) for c, v in jobs]
    b = simulate_batch(controller, batch, scenarios, keep_trajectories=True, plant_factory=factory, substep=substep)
    assert b.t is not None and b.states is not None
    tipped = np.asarray(b.metrics["tipped"], dtype=bool)
    for i, (cell, v) in enumerate(jobs):
        ok, failed = cell.crit.judge("push", b.t, b.states[i:i + 1], tipped[i:i + 1])
        cell.probes[v] = Probe(v, bool(ok[0]), bool(tipped[i]), tuple(failed[0]))
    return len(jobs)


def envelope(controller: Any, params: TransporterParams | None = None, grid: EnvelopeGrid | None = None, *,
             slip: SlipParams | PlantSpec | None = None, sag: float = 0.0, push_max: float = DEFAULT_PUSH_MAX,
             push_steps: int = DEFAULT_PUSH_STEPS, rounds: int = DEFAULT_ROUNDS,
             reference_push: float = REFERENCE_PUSH, push: bool = True, substep: float = 1e-3) -> Envelope:
    """The envelope of a speed-following controller on the slip plant (see the module docstring).

    Parameters
    ----------
    controller : Controller
        Must follow a speed command (``tracks_speed``); else ParameterError with the reason. A
        controller that carries a pushback is judged without it (its balance law: the pushback is
        what keeps a rider inside this envelope).
    params : TransporterParams, optional
        The transporter (its ``rider_mass`` is replaced by the grid's masses).
    grid : EnvelopeGrid, optional
    slip : SlipParams or PlantSpec, optional
        The slip plant's parameters (the motor envelope); defaults if omitted.
    sag : float
        Battery sag, in [0, 1): the fraction of the battery voltage lost; scales the no-load speed.
    push_max : float
        Largest push probed (N); ``push_steps`` steps from 0, then ``rounds`` bisections.
    reference_push : float
        The push (N, 0.2 s) of the speed limit.
    push : bool
        False: the thrust balance only (headroom, nosedive speed); no closed-loop run.
    substep : float
        The engine's RK4 substep (s) of the probes; default 1 ms (the report's section: coarser).
    """
    import time

    t0 = time.perf_counter()
    controller = controller.without_pushback()  # where its balance runs out: the law without a pushback on top
    if push or not controller.ridden:  # a ridden one (a firmware tune): its thrust balance needs no ride
        refuse(controller)
    p = params if params is not None else TransporterParams()
    g = grid if grid is not None else EnvelopeGrid()
    sag = float(SAG.check("battery_sag", sag))
    push_max = float(PUSH_N.check("push_max", push_max))
    reference_push = float(PUSH_N.check("reference_push", reference_push))
    if isinstance(push_steps, bool) or not isinstance(push_steps, int) or push_steps < 1:
        raise ParameterError(f"push_steps = {push_steps!r}: must be an integer >= 1")
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 0:
        raise ParameterError(f"rounds = {rounds!r}: must be an integer >= 0")
    spec = slip if isinstance(slip, PlantSpec) else PlantSpec("slip", {} if slip is None else slip.to_dict())
    base_q = spec.params_for("slip")
    q = base_q.replace(motor_no_load_speed=base_q.motor_no_load_speed * (1.0 - sag))
    factory = plant_factory("slip", spec.with_values(motor_no_load_speed=q.motor_no_load_speed))
    thrust_max = float(controller.limits_.thrust_max)
    speeds = np.asarray(g.speed_kmh) / 3.6
    masses = [p.replace(rider_mass=m) for m in g.rider_mass_kg]
    ns, nm, nv = len(g.slope_percent), len(masses), speeds.size
    need = np.empty((ns, nm, nv))
    avail = np.empty((ns, nm, nv))
    nose = np.empty((ns, nm))
    for i, sp in enumerate(g.slope_percent):
        a = _slope_rad(sp)
        for j, pm in enumerate(masses):
            need[i, j] = needed_thrust(pm, q, speeds, a)
            avail[i, j] = available_thrust(pm, q, speeds, thrust_max)
            v = nosedive_speed(pm, q, a, thrust_max)
            nose[i, j] = 3.6 * v if v <= speeds[-1] else np.nan
    headroom = avail - need
    max_push = np.full((ns, nm, nv), np.nan)
    limit = np.full((ns, nm), np.nan)
    runs = 0
    base = RecoveryCriterion(push_time=PUSH_TIME_AT_SPEED)
    if push:
        values = sorted({*np.linspace(0.0, push_max, push_steps + 1).tolist(), reference_push})
        cells = {(i, j, k): _Cell(float(speeds[k]), _slope_rad(sp), j,
                                  replace(base, speed_max=float(speeds[k]) + base.speed_max))
                 for i, sp in enumerate(g.slope_percent) for j in range(nm) for k in range(nv)}
        runs += _run(controller, masses, factory, [(c, v) for c in cells.values() for v in values], substep)
        for _ in range(rounds):  # bisection of every monotone bracket, all cells in one batch
            jobs = []
            for c in cells.values():
                b = c.boundary()
                if b.monotone and b.max_recovered is not None and b.first_failure is not None:
                    jobs.append((c, 0.5 * (b.max_recovered + b.first_failure)))
            runs += _run(controller, masses, factory, jobs, substep)
        for (i, j, k), c in cells.items():
            b = c.boundary()
            max_push[i, j, k] = np.nan if b.max_recovered is None else b.max_recovered
        # the speed limit: the last grid speed up to which the reference push recovered, then bisected
        brackets: dict[tuple[int, int], tuple[float, float]] = {}
        for i in range(ns):
            for j in range(nm):
                ok = [cells[i, j, k].probes[reference_push].recovered for k in range(nv)]
                n_ok = next((k for k, o in enumerate(ok) if not o), nv)
                if n_ok == 0:
                    limit[i, j] = 0.0
                elif n_ok < nv:
                    brackets[i, j] = (float(speeds[n_ok - 1]), float(speeds[n_ok]))
        for _ in range(rounds + 1):
            jobs, keys = [], []
            for (i, j), (lo, hi) in brackets.items():
                c = _Cell(0.5 * (lo + hi), _slope_rad(g.slope_percent[i]), j,
                          replace(base, speed_max=0.5 * (lo + hi) + base.speed_max))
                jobs.append((c, reference_push))
                keys.append((i, j))
            runs += _run(controller, masses, factory, jobs, substep)
            for (c, _), key in zip(jobs, keys, strict=True):
                lo, hi = brackets[key]
                brackets[key] = (c.speed, hi) if c.probes[reference_push].recovered else (lo, c.speed)
        for (i, j), (lo, _) in brackets.items():
            limit[i, j] = 3.6 * lo
    return Envelope(grid=g, headroom_N=headroom, needed_N=need, available_N=avail, max_push_N=max_push,
                    nosedive_speed_kmh=nose, speed_limit_kmh=limit, reference_push_N=reference_push, sag=sag,
                    runs=runs, seconds=time.perf_counter() - t0, criterion=base if push else None,
                    extra={"thrust_max_N": thrust_max, "motor_stall_torque_Nm": q.motor_stall_torque,
                           "motor_no_load_speed_rad_s": q.motor_no_load_speed,
                           "top_speed_kmh": SPEED_MAX * 3.6})


# ----------------------------------------------------------------------------- pushback: rides and nosedives
#: The rider of the pushback rides: he wishes for 30 km/h, beyond the report's transporter's motor
#: (its headroom is gone near 20 km/h on the flat), after 2 s standing ramping at 1 m/s^2 (the comfort
#: limit of a standing passenger, twice the default ride's :data:`segctrl.rider.wish.RIDE_ACCEL`: a
#: short ride), then held.
PUSHBACK_WISH_KMH: float = 30.0
PUSHBACK_RAMP: float = 1.0
#: The rides last the wish, the verdict's settling (5 s) and its hold (1 s), and a little more (s).
PUSHBACK_RIDE_S: float = 17.0
#: The sampling of the nosedive Monte Carlo: slopes (percent), battery sag (fraction), rider masses (kg,
#: the plant's rider_mass, unless the design's [uncertainty] gives its own) -- uniform over each range.
MC_SLOPE_PERCENT: tuple[float, float] = (-5.0, 10.0)
MC_SAG: tuple[float, float] = (0.0, 0.2)
MC_MASS_KG: tuple[float, float] = (51.5, 111.5)
RUNS_OR_NONE = Interval(0, 100_000, integer=True, unit="runs")
#: The wish of the rides: above 0, within the rider's own range of wished speeds.
WISH_KMH = Interval(0.0, RIDER_CONSTRAINTS["top_speed_kmh"].high, closed="right", unit="km/h")
SUBSTEP = Interval(1e-4, 0.01, closed="both", unit="s")


def _ride_text(design: Any, wish_kmh: float, ramp: float) -> dict[str, Any]:
    """The design's TOML document with the rider's wish replaced by the short ride to ``wish_kmh``."""


    doc = tomllib.loads(design.text)
    rider = dict(doc.get("rider", {}))
    rider.pop("top_speed_kmh", None)
    rider["speed_profile"] = {"times": [0.0, START_HOLD, START_HOLD + wish_kmh / 3.6 / ramp],
                              "speed_kmh": [0.0, 0.0, wish_kmh]}
    doc["rider"] = rider
    return doc


def _slip_factory(spec: PlantSpec, no_load: NDArray[np.float64] | float) -> Any:
    """``factory(params, slope)`` of the slip plant with one loaded no-load speed per run (the batch's)."""

    base = spec.params_for("slip")

    def factory(params: Any, slope: Any = None) -> Any:
        n = len(params) if isinstance(params, BatchParams) else 1
        w0 = np.broadcast_to(np.asarray(no_load, dtype=float), (n,)) if np.ndim(no_load) == 0 else \
            np.asarray(no_load, dtype=float)
        if w0.size != n:
            raise ParameterError(f"nosedive runs: {w0.size} batteries for a chunk of {n} runs (run them in one chunk)")
        sl = np.broadcast_to(np.asarray(base.slope if slope is None else slope, dtype=float), (n,))
        return SlipPlant(params, BatchSlipParams.broadcast(base, motor_no_load_speed=w0, slope=np.array(sl)))

    return factory


def pushback_study(design: Any, runs: int = 0, *, seed: int = 0, wish_kmh: float = PUSHBACK_WISH_KMH,
                   substep: float = 5e-3, t_end: float = PUSHBACK_RIDE_S) -> dict[str, Any]:
    r"""The design's rider wishing for ``wish_kmh``, with and without the design's pushback, on the slip plant.

    Run 0 is **the ride**: the design's ``[rider]`` (its delay, gain and lag) with a short wish (2 s
    standing, then :data:`PUSHBACK_RAMP` up to ``wish_kmh``, held), the design's transporter, on the
    flat, the battery not sagged. Runs 1..``runs`` are **the Monte Carlo**: riders of the campaign's
    spread (:func:`segctrl.robustness.campaign.design_with_rider`: delay, gain and lag sampled) with the
    same wish, a rider mass (the design's ``[uncertainty]`` rider_mass, else uniform over
    :data:`MC_MASS_KG`), a slope (uniform over :data:`MC_SLOPE_PERCENT`) and a battery sag (uniform over
    :data:`MC_SAG`: the motor's no-load speed and the pushback's duty both on the sagged battery). The
    samples are the campaign's (:func:`segctrl.robustness.sampling.draw_samples` with ``seed``), the sag
    drawn from its own stream of ``seed``; both controllers run on the same samples, all runs of each in
    one batch of the engine (RK4 at ``substep``). Without pushback is the same controller unwrapped.

    Returns
    -------
    dict
        ``"with_pushback"``, ``"without_pushback"`` (None for a design without pushback): each the
        :class:`~segctrl.simulate.results.BatchResult` of the runs (trajectories kept); ``"wish_kmh"``,
        ``"runs"``, ``"seed"``, ``"sag"`` (n,), ``"sampled"`` (the ranges and the rider keys drawn).
    """

    runs = int(RUNS_OR_NONE.check("montecarlo runs", runs))
    wish_kmh = float(WISH_KMH.check("wish_kmh", wish_kmh))
    substep = float(SUBSTEP.check("substep", substep))
    doc = _ride_text(design, wish_kmh, PUSHBACK_RAMP)
    unc = dict(doc.get("uncertainty", {}))
    unc.setdefault("rider_mass", {"dist": "uniform", "low": MC_MASS_KG[0], "high": MC_MASS_KG[1]})
    unc["slope"] = {"dist": "uniform", "low": _slope_rad(MC_SLOPE_PERCENT[0]), "high": _slope_rad(MC_SLOPE_PERCENT[1])}
    doc["uncertainty"] = unc
    d = design_with_rider(parse_design(dumps(doc), source=design.source, name=design.name))
    spec = d.section("uncertainty") or UncertaintySpec()
    drawn = draw_samples(spec, d.params, int(seed), np.arange(runs, dtype=np.int64))
    nominal = draw_samples(UncertaintySpec(), d.params, int(seed), np.arange(1, dtype=np.int64))
    rider = rider_settings(d)
    cols: dict[str, NDArray[Any]] = {}
    for key, col in drawn.columns.items():
        first = nominal.columns[key][:1] if key in nominal.columns else \
            [0.0] if key == "slope" else [float(getattr(rider, RIDER_KEYS[key]))]
        cols[key] = np.concatenate([np.asarray(first, dtype=col.dtype), col])
    samples = SampleSet(indices=np.arange(runs + 1, dtype=np.int64), columns=cols)
    params, bs = batch_inputs(samples, spec, base_scenario(d, t_end))
    sag = np.concatenate([[0.0], np.random.default_rng([int(seed), 0x5A6]).uniform(MC_SAG[0], MC_SAG[1], runs)])
    pspec = plant_spec(d)
    no_load = pspec.params_for("slip").motor_no_load_speed * (1.0 - sag)
    factory = _slip_factory(pspec, no_load)
    ctrl = loop_from_design(d)  # the loop that will be built: on its sensors and estimator when it has them
    refuse(ctrl)
    carried = ctrl.pushback()
    pairs = [("with_pushback", ctrl.with_no_load_speed(no_load)), ("without_pushback", ctrl.without_pushback())] \
        if carried is not None else [("without_pushback", ctrl)]
    out: dict[str, Any] = {"wish_kmh": wish_kmh, "runs": runs, "seed": int(seed), "sag": sag, "substep_s": substep,
                           "sampled": {"slope_percent": list(MC_SLOPE_PERCENT), "battery_sag": list(MC_SAG),
                                       "rider_mass_kg": [float(np.min(cols["rider_mass"][1:])),
                                                         float(np.max(cols["rider_mass"][1:]))] if runs else None,
                                       "riders": sorted(k for k in spec.dists if k in RIDER_KEYS)},
                           "with_pushback": None, "without_pushback": None}
    for key, c in pairs:
        out[key] = simulate_batch(c, params, bs, plant_factory=factory, substep=substep, chunk_size=runs + 1,
                                  keep_trajectories=True)
    return out


def ride_summary(result: Any, run: int = 0) -> dict[str, Any]:
    """JSON-ready summary of run ``run`` of a :func:`pushback_study` batch: verdict, top speed, nosedive."""
    v = result.verdict()
    tipped = bool(result.metrics["tipped"][run])
    return {"ok": bool(v["ok"][run]), "max_speed_kmh": round(3.6 * float(result.metrics["max_speed"][run]), 3),
            "nosedive": tipped and int(result.metrics["tip_direction"][run]) > 0, "tipped": tipped,
            "tip_direction": int(result.metrics["tip_direction"][run]),
            "time_upright_s": round(float(result.metrics["time_upright"][run]), 3)}


def nosedive_fractions(study: dict[str, Any]) -> dict[str, Any]:
    """The Monte Carlo of a :func:`pushback_study` (runs 1..): nosedives with Wilson intervals, JSON-ready.

    A **nosedive** is a run that tipped forward (``tip_direction`` = +1: the base could not get back
    under the rider). Per ``"with_pushback"`` / ``"without_pushback"`` (None when not run):
    ``"nosedives"``, ``"fraction"``, ``"wilson95"`` ([lo, hi], the 95 % Wilson score interval of
    :func:`segctrl.robustness.metrics.wilson_interval`), ``"tipped_backward"``, ``"ok"`` (runs ok by the
    verdict) and ``"max_speed_kmh"`` (the largest speed of the runs that stayed upright, None if none).
    """

    n = int(study["runs"])
    out: dict[str, Any] = {"runs": n, "seed": study["seed"], "wish_kmh": study["wish_kmh"],
                           "sampled": study["sampled"], "nosedive": "tipped forward (tip_direction = +1)",
                           "with_pushback": None, "without_pushback": None}
    for key in ("with_pushback", "without_pushback"):
        b = study[key]
        if b is None or n == 0:
            continue
        tipped = np.asarray(b.metrics["tipped"], dtype=float)[1:] > 0.5
        way = np.asarray(b.metrics["tip_direction"])[1:]
        k = int(np.sum(tipped & (way > 0)))
        lo, hi = wilson_interval(k, n)
        up = ~tipped
        vmax = 3.6 * np.asarray(b.metrics["max_speed"], dtype=float)[1:]
        out[key] = {"nosedives": k, "fraction": k / n, "wilson95": [lo, hi],
                    "tipped_backward": int(np.sum(tipped & (way < 0))), "ok": int(np.sum(b.verdict()["ok"][1:])),
                    "max_speed_kmh": float(np.max(vmax[up])) if up.any() else None}
    return out
