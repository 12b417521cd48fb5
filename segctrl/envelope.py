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
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import MAX_PUSH_FORCE, MAX_SLOPE, MAX_SPEED, SPEED_MAX
from segctrl.errors import ParameterError
from segctrl.params import BatchParams, TransporterParams
from segctrl.plant.registry import PlantSpec, plant_factory
from segctrl.plant.slip import motor_torque
from segctrl.plant.slip_params import SlipParams
from segctrl.recovery import Probe, RecoveryCriterion, find_boundary
from segctrl.simulate.closedloop import simulate_batch
from segctrl.validation import Interval

__all__ = ["DEFAULT_MASSES_KG", "DEFAULT_SLOPES_PERCENT", "DEFAULT_SPEEDS_KMH", "REFERENCE_PUSH", "Envelope",
           "EnvelopeGrid", "available_thrust", "envelope", "needed_thrust", "nosedive_speed"]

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


def _refuse(controller: Any) -> None:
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
         jobs: list[tuple[_Cell, float]]) -> int:
    """Run every (cell, push) probe in one batch of the engine and judge each by its cell's criterion."""
    if not jobs:
        return 0
    batch = BatchParams.stack([params[c.mass] for c, _ in jobs])
    scenarios = [c.crit.scenario("push", v, speed=c.speed, slope=c.slope) for c, v in jobs]
    b = simulate_batch(controller, batch, scenarios, keep_trajectories=True, plant_factory=factory)
    assert b.t is not None and b.states is not None
    tipped = np.asarray(b.metrics["tipped"], dtype=bool)
    for i, (cell, v) in enumerate(jobs):
        ok, failed = cell.crit.judge("push", b.t, b.states[i:i + 1], tipped[i:i + 1])
        cell.probes[v] = Probe(v, bool(ok[0]), bool(tipped[i]), tuple(failed[0]))
    return len(jobs)


def envelope(controller: Any, params: TransporterParams | None = None, grid: EnvelopeGrid | None = None, *,
             slip: SlipParams | PlantSpec | None = None, sag: float = 0.0, push_max: float = DEFAULT_PUSH_MAX,
             push_steps: int = DEFAULT_PUSH_STEPS, rounds: int = DEFAULT_ROUNDS,
             reference_push: float = REFERENCE_PUSH, push: bool = True) -> Envelope:
    """The envelope of a speed-following controller on the slip plant (see the module docstring).

    Parameters
    ----------
    controller : Controller
        Must follow a speed command (``tracks_speed``); else ParameterError with the reason.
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
    """
    import time

    t0 = time.perf_counter()
    if push or not controller.ridden:  # a ridden one (a firmware tune): its thrust balance needs no ride
        _refuse(controller)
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
        runs += _run(controller, masses, factory, [(c, v) for c in cells.values() for v in values])
        for _ in range(rounds):  # bisection of every monotone bracket, all cells in one batch
            jobs = []
            for c in cells.values():
                b = c.boundary()
                if b.monotone and b.max_recovered is not None and b.first_failure is not None:
                    jobs.append((c, 0.5 * (b.max_recovered + b.first_failure)))
            runs += _run(controller, masses, factory, jobs)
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
            runs += _run(controller, masses, factory, jobs)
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
