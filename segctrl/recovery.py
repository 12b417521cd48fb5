r"""Recovery from a tilt or a push: one definition, and the boundary found on a grid.

What "recovered" means
----------------------
A probe is one closed-loop run on the nonlinear plant with the actuator limits applied
(:func:`segctrl.simulate.simulate_batch` for a linear controller, and on the ideal plant for
one the engine steps a chunk of runs at a time, such as the MPCs: all probes in one call;
:func:`segctrl.simulate.simulate` per probe for any other stepped controller). It
starts at rest and upright except for the disturbance:

* ``"tilt"``: an initial pitch theta0 (rad), the disturbance ends at t = 0;
* ``"push"``: a forward horizontal force (N) on the rider's COM, held for
  :attr:`RecoveryCriterion.push_duration` s from :attr:`RecoveryCriterion.push_time` s.

The probe **recovered** (:meth:`RecoveryCriterion.judge`) when

1. the rider is upright for the whole run (|theta| < pi/2 at every RK4 substep), and
2. the speed stays bounded: |x_dot| <= :attr:`RecoveryCriterion.speed_max` at every sample
   (the transporter's top speed), and is not running away at the end: over the last
   ``hold`` s, |x_dot| grows by at most ``accel_max`` * ``hold`` (a controller that balances
   the rider while the vehicle keeps accelerating, such as PID on beta at a constant
   thrust, would reach any speed bound given a longer run), and
3. by :attr:`RecoveryCriterion.time` s after the disturbance ends the rider is balanced
   again -- |theta| <= ``theta_band`` and |theta_dot| <= ``rate_band`` -- and stays so at
   every sample through the end of the run, ``hold`` s later.

Where the base ends up does not matter: the slow position loop of an LQR may take much
longer to bring x back than the rider takes to be balanced, and that is not a failure
to recover. (The report used to ask for |theta| within 0.01 rad for good within 6 s,
which measured the position loop's settling; for the LQR of ``designs/lqr.toml`` that
criterion passed up to 0.3175 rad, failed from 0.32 to 0.393 rad, passed again at
0.3935-0.394 rad, while the rider only tips from 0.395 rad.)

The boundary
------------
:func:`find_boundary` evaluates a grid of probe values and reports

* ``max_recovered``: the largest probed value such that *every* probe up to it recovered
  (None when even the smallest probe failed);
* ``first_failure``: the smallest probed value that did not recover (None if none failed);
* ``monotone``: whether every probe above the first failure failed too. When it holds,
  the interval between the two may be refined (a sub-grid, or bisection: one point per
  round); refinement stops as soon as a new probe breaks monotonicity, and a
  non-monotone result is reported as it is, with every probe.

The dynamic tilt bound
----------------------
:func:`tilt_bound` is :math:`\theta_{max} = \arctan(F_{max}/(a_1 g))` (plus
:math:`\beta_{max}` when the controller drives the lean beta). It is a true *dynamic*
upper bound on any recoverable tilt from rest, not only a static one. From the pitch
equation of the plant (no slope, no push; :func:`segctrl.plant.equations.ideal_accel`),
with :math:`\phi = \theta + \beta` and :math:`D = a_1 c - b^2\cos^2\phi > 0`,

.. math::

    \ddot\theta = \frac{b\,(a_1 g \sin\phi - \cos\phi\,(F_T + b \sin\phi\,\dot\theta^2))}{D},
    \qquad \dot\theta = 0:\quad
    \ddot\theta = \frac{b\cos\phi}{D}\,(a_1 g \tan\phi - F_T).

If :math:`\theta > \theta_{max}` then :math:`\phi > \arctan(F_{max}/(a_1 g))` for every
admissible :math:`|\beta| \le \beta_{max}`, so :math:`a_1 g\tan\phi > F_{max} \ge F_T` and
:math:`\ddot\theta > 0` for every admissible input (mirrored for negative tilts). A
state with :math:`\theta > \theta_{max}`, :math:`\dot\theta \ge 0` therefore cannot
return: at :math:`\dot\theta = 0` the pitch accelerates away from upright, so
:math:`\dot\theta` never turns negative, theta only grows, and it cannot come to rest
below pi/2 (there :math:`\ddot\theta` would be positive). From rest beyond the bound,
every controller tips. The tilt grid therefore ends one step past the bound, where the
search must see a failure.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.balance import BALANCED_THETA_BAND, controller_tilt_bound, drives_beta, tilt_bound
from segctrl.constants import MAX_PUSH_FORCE, SPEED_MAX, TIP_ANGLE
from segctrl.controllers.base import Controller, InputLimits
from segctrl.errors import ControllerError, ParameterError
from segctrl.limits import check_batch
from segctrl.params import TransporterParams
from segctrl.simulate.closedloop import is_batched, simulate, simulate_batch
from segctrl.simulate.scenario import Push, Scenario

__all__ = ["KINDS", "PUSH_MAX", "SPEED_MAX", "Probe", "RecoveryBoundary", "RecoveryCriterion", "RecoveryResult",
           "closed_loop", "controller_tilt_bound", "drives_beta", "evaluate", "find_boundary", "is_recovered",
           "max_recoverable_theta0", "probe_grid", "recovery_boundary", "tilt_bound"]

#: Probe kinds: an initial tilt (rad) or a push (N).
KINDS: tuple[str, ...] = ("tilt", "push")
#: Default largest push probed (N, for the default 0.2 s).
PUSH_MAX: float = 2000.0
#: Units of a probe value, by kind.
UNITS: dict[str, str] = {"tilt": "rad", "push": "N"}


def _positive(name: str, value: Any, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(float(value)) or float(value) <= 0:
        raise ParameterError(f"{name} = {value!r} {unit}: must be a finite number > 0")
    return float(value)


def _kind(kind: Any) -> str:
    if kind not in KINDS:
        raise ParameterError(f"kind = {kind!r}: must be one of {', '.join(KINDS)}")
    return str(kind)


@dataclass(frozen=True)
class RecoveryCriterion:
    """What counts as recovered (see the module docstring), with the push of the push test.

    Attributes
    ----------
    time : float
        Seconds after the disturbance ends by which the rider must be balanced again
        (default 4 s: the pitch loops of the shipped controllers settle within about
        2 s; twice that leaves room for a saturated start, while the position loop, which
        may take far longer, is not asked to settle).
    theta_band : float
        |theta| (rad) allowed from then on (default 0.05 rad, about 3 degrees: a rider
        standing that close to upright is balanced, and well inside the region where the
        linear model holds).
    rate_band : float
        |theta_dot| (rad/s) allowed from then on (default 0.2 rad/s: a slow sway, not a
        fall in progress; at that rate the band is crossed in a quarter of a second).
    speed_max : float
        Bound on |x_dot| (m/s) over the whole run (default :data:`SPEED_MAX`, the
        transporter's top speed, 20 km/h): a controller that "recovers" by running away
        has not recovered.
    hold : float
        Seconds the balanced state must last after ``time`` (default 1 s); the run ends
        then, at (end of disturbance) + ``time`` + ``hold``.
    accel_max : float
        Largest growth rate of |x_dot| (m/s^2) allowed over the hold (default 0.2 m/s^2: at
        that rate the top speed is half a minute away; the position loops of the shipped
        controllers only ever slow the base down there, while a constant-thrust runaway
        grows at F_T / a1, about 1 m/s^2).
    push_duration : float
        Duration of the push of the push test (s); default 0.2 s.
    push_time : float
        Start of the push (s); default 1 s (the rider upright at rest before it).
    """

    time: float = 4.0
    theta_band: float = BALANCED_THETA_BAND
    rate_band: float = 0.2
    speed_max: float = SPEED_MAX
    hold: float = 1.0
    accel_max: float = 0.2
    push_duration: float = 0.2
    push_time: float = 1.0

    def __post_init__(self) -> None:
        for name, unit in (("time", "s"), ("theta_band", "rad"), ("rate_band", "rad/s"), ("speed_max", "m/s"),
                           ("hold", "s"), ("accel_max", "m/s^2"), ("push_duration", "s")):
            object.__setattr__(self, name, _positive(name, getattr(self, name), unit))
        if self.theta_band >= TIP_ANGLE:
            raise ParameterError(f"theta_band = {self.theta_band!r} rad: must be < pi/2")
        pt = self.push_time
        if isinstance(pt, bool) or not isinstance(pt, (int, float, np.floating, np.integer)) \
                or not math.isfinite(float(pt)) or float(pt) < 0:
            raise ParameterError(f"push_time = {pt!r} s: must be a finite number >= 0")
        object.__setattr__(self, "push_time", float(pt))

    def disturbance_end(self, kind: str) -> float:
        """When the disturbance of ``kind`` is over (s): 0 for a tilt, the push's end for a push."""
        return 0.0 if _kind(kind) == "tilt" else self.push_time + self.push_duration

    def t_end(self, kind: str) -> float:
        """Length of a probe's run (s): disturbance end + ``time`` + ``hold``."""
        return self.disturbance_end(kind) + self.time + self.hold

    def scenario(self, kind: str, value: float, *, speed: float = 0.0, slope: float = 0.0) -> Any:
        """The engine's :class:`~segctrl.simulate.Scenario` of one probe (tilt rad or push N).

        ``speed`` (m/s) runs the probe at speed: the run starts at that speed with the speed
        command held at it (a steady ride instead of rest); ``slope`` (rad, uphill positive)
        is the ground's. Both 0 by default: the probe from rest on level ground.
        """
        ride = {"x_dot0": float(speed), "speed_command": float(speed), "slope": float(slope)}
        if _kind(kind) == "tilt":
            return Scenario(t_end=self.t_end(kind), theta0=float(value), **ride)
        return Scenario(t_end=self.t_end(kind), pushes=(Push(float(value), self.push_duration, self.push_time),),
                        **ride)

    def judge(self, kind: str, t: NDArray[np.float64], states: NDArray[np.float64],
              tipped: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], list[list[str]]]:
        """Which runs recovered, and the names of the conditions each one failed.

        Parameters
        ----------
        kind : {"tilt", "push"}
        t : array of shape (K + 1,)
            Sample times (s).
        states : array of shape (n, K + 1, 4)
            True states [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s) at the samples;
            NaN after a tip.
        tipped : array of shape (n,)
            Whether each run tipped (checked by the engine at every substep).

        Returns
        -------
        recovered : bool array of shape (n,)
        failed : list of n lists of str
            ["tipped"] for a run that tipped; else a subset of ("speed", "runaway", "band"):
            the speed bound, the speed growth over the hold or the band was broken; empty
            when recovered.
        """
        t = np.asarray(t, dtype=float)
        s = np.asarray(states, dtype=float)
        tip = np.asarray(tipped, dtype=bool).reshape(-1)
        if s.ndim != 3 or s.shape[1] != t.size or s.shape[2] < 4 or s.shape[0] != tip.size:
            raise ParameterError(f"states: expected shape (n, {t.size}, 4) with n = {tip.size}, got {s.shape}")
        with np.errstate(invalid="ignore"):
            speed_ok = ~np.any(np.abs(s[:, :, 1]) > self.speed_max, axis=1)
            hold = t >= t[-1] - self.hold - 1e-9
            v_hold = np.abs(s[:, hold, 1])
            growth = (v_hold[:, -1] - v_hold[:, 0]) / max(float(t[-1] - t[hold][0]), 1e-12)
            steady_ok = ~(growth > self.accel_max)
            window = t >= self.disturbance_end(kind) + self.time - 1e-9
            w = s[:, window]
            band_ok = np.all((np.abs(w[:, :, 2]) <= self.theta_band) & (np.abs(w[:, :, 3]) <= self.rate_band),
                             axis=1) & bool(window.any())
        band_ok &= ~tip
        failed = [["tipped"] if tip[i] else
                  [name for name, bad in (("speed", not speed_ok[i]), ("runaway", not steady_ok[i]),
                                          ("band", not band_ok[i])) if bad]
                  for i in range(tip.size)]
        return ~tip & speed_ok & steady_ok & band_ok, failed

    def to_dict(self, kind: str | None = None) -> dict[str, Any]:
        """JSON-ready form; a tilt's omits the push fields."""
        d = asdict(self)
        d["t_end"] = self.t_end(kind or "push")
        if kind == "tilt":
            del d["push_duration"], d["push_time"]
            d["t_end"] = self.t_end("tilt")
        if kind is not None:
            d["words"] = self.describe(kind)
        return d

    def describe(self, kind: str | None = None) -> str:
        """The criterion in words."""
        text = (f"upright for the whole run, |x_dot| <= {self.speed_max:.2f} m/s throughout and not growing by "
                f"more than {self.accel_max:g} m/s^2 over the last {self.hold:g} s, and "
                f"{self.time:g} s after the disturbance back within |theta| <= {self.theta_band:g} rad and "
                f"|theta_dot| <= {self.rate_band:g} rad/s for the remaining {self.hold:g} s (position drift does "
                "not count)")
        if kind in (None, "tilt"):
            text += "; tilt: from theta0 at rest"
        if kind in (None, "push"):
            text += (f"; push: forward on the rider's COM for {self.push_duration:g} s at t = {self.push_time:g} s, "
                     "from upright rest")
        return text


@dataclass(frozen=True)
class Probe:
    """One evaluated probe: ``value`` (rad for a tilt, N for a push), whether it recovered,
    whether it tipped, and the conditions it failed ("tipped", "speed", "runaway", "band")."""

    value: float
    recovered: bool
    tipped: bool
    failed: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"value": self.value, "recovered": self.recovered, "tipped": self.tipped, "failed": list(self.failed)}


@dataclass(frozen=True)
class RecoveryBoundary:
    """The outcome of :func:`find_boundary` (see the module docstring).

    Attributes
    ----------
    kind : str
        "tilt" or "push" (or any label for a synthetic predicate).
    max_recovered : float or None
        Largest probed value with every probe up to it recovered.
    first_failure : float or None
        Smallest probed value that did not recover.
    monotone : bool
        No probe above ``first_failure`` recovered.
    probes : tuple of Probe
        Every probe, sorted by value.
    method : str
        How the probes were chosen, in words.
    criterion : RecoveryCriterion or None
    bound : float or None
        The dynamic tilt bound (rad) of the controller, for a tilt.
    """

    kind: str
    max_recovered: float | None
    first_failure: float | None
    monotone: bool
    probes: tuple[Probe, ...]
    method: str
    criterion: RecoveryCriterion | None = None
    bound: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def runs(self) -> int:
        """Closed-loop runs spent (one per probe)."""
        return len(self.probes)

    @property
    def resolution(self) -> float | None:
        """first_failure - max_recovered, when both exist."""
        if self.max_recovered is None or self.first_failure is None:
            return None
        return self.first_failure - self.max_recovered

    @property
    def non_monotone(self) -> list[float]:
        """Values above the first failure that recovered."""
        ff = self.first_failure
        return [p.value for p in self.probes if ff is not None and p.value > ff and p.recovered]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; ``value`` and ``bracket`` repeat the boundary for older readers."""
        return {"kind": self.kind, "max_recovered": self.max_recovered, "first_failure": self.first_failure,
                "monotone": self.monotone, "unit": UNITS.get(self.kind, ""),
                "criterion": None if self.criterion is None else self.criterion.to_dict(self.kind),
                "bound": self.bound, "method": self.method, "runs": self.runs, "resolution": self.resolution,
                "value": 0.0 if self.max_recovered is None else self.max_recovered,
                "bracket": [0.0 if self.max_recovered is None else self.max_recovered, self.first_failure],
                "probes": [p.to_dict() for p in self.probes], **self.extra}

    def __repr__(self) -> str:
        return (f"RecoveryBoundary(kind={self.kind!r}, max_recovered={self.max_recovered!r}, "
                f"first_failure={self.first_failure!r}, monotone={self.monotone}, probes={len(self.probes)})")


Evaluator = Callable[[Sequence[float]], Sequence[Probe]]


def _summarize(probes: Sequence[Probe]) -> tuple[float | None, float | None, bool]:
    ps = sorted(probes, key=lambda p: p.value)
    first = next((i for i, p in enumerate(ps) if not p.recovered), None)
    if first is None:
        return (ps[-1].value if ps else None), None, True
    best = ps[first - 1].value if first > 0 else None
    monotone = not any(p.recovered for p in ps[first + 1:])
    return best, ps[first].value, monotone


def find_boundary(evaluate_values: Evaluator, grid: Sequence[float], *, refine_points: int = 0,
                  refine_rounds: int = 0, kind: str = "value", criterion: RecoveryCriterion | None = None,
                  bound: float | None = None, method: str | None = None) -> RecoveryBoundary:
    """The recovery boundary of a predicate on a grid, refined while it is monotone.

    Parameters
    ----------
    evaluate_values : callable
        ``evaluate_values(values) -> probes``: one :class:`Probe` per value, in order (a
        batch at once, so a linear controller runs them in one engine call).
    grid : sequence of float
        The values probed first (any order; duplicates are dropped).
    refine_points : int
        Values per refinement round, equally spaced strictly inside (max_recovered,
        first_failure); 1 is bisection.
    refine_rounds : int
        Refinement rounds. A round runs only while every probe so far is monotone (no
        probe above a failure recovered) and both ends exist.
    kind, criterion, bound, method
        Carried into the result.

    Returns
    -------
    RecoveryBoundary
    """
    values = sorted({float(v) for v in grid})
    if not values:
        raise ParameterError("grid: needs at least one value")
    if refine_points < 0 or refine_rounds < 0:
        raise ParameterError(f"refine_points = {refine_points!r}, refine_rounds = {refine_rounds!r}: must be >= 0")
    probes = list(_checked(evaluate_values, values))
    for _ in range(refine_rounds if refine_points > 0 else 0):
        best, first, monotone = _summarize(probes)
        if not monotone or best is None or first is None:
            break
        new = list(np.linspace(best, first, refine_points + 2)[1:-1])
        new = [v for v in new if best < v < first]
        if not new:
            break
        probes += _checked(evaluate_values, new)
    probes.sort(key=lambda p: p.value)
    best, first, monotone = _summarize(probes)
    if method is None:
        method = f"grid of {len(values)} values"
        if refine_points and len(probes) > len(values):
            method += (", then bisection" if refine_points == 1 else f", then sub-grids of {refine_points}") + \
                      " between the last recovered and the first failed value while monotone"
    return RecoveryBoundary(kind=kind, max_recovered=best, first_failure=first, monotone=monotone,
                            probes=tuple(probes), method=method, criterion=criterion, bound=bound)


def _checked(evaluate_values: Evaluator, values: list[float]) -> list[Probe]:
    out = list(evaluate_values(values))
    if len(out) != len(values):
        raise ParameterError(f"evaluate_values returned {len(out)} probes for {len(values)} values")
    return out


def probe_grid(kind: str, controller: Any, params: Any, *, steps: int = 40, push_max: float = PUSH_MAX) -> list[float]:
    """The default grid of ``kind``: 0 .. the dynamic bound in ``steps`` steps and one step past it
    (tilt, rad; capped below pi/2), or 0 .. ``push_max`` N in ``steps`` steps (push)."""
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ParameterError(f"steps = {steps!r}: must be an integer >= 1")
    if _kind(kind) == "push":
        top = _positive("push_max", push_max, "N")
        if top > MAX_PUSH_FORCE:  # before the grid: its largest push is the largest a scenario takes
            raise ParameterError(f"push_max = {push_max!r} N: must be in (0, {MAX_PUSH_FORCE:g}] N (the weight of the "
                                 "heaviest transporter and rider, segctrl.constants.MAX_PUSH_FORCE)")
        return [float(v) for v in np.linspace(0.0, top, steps + 1)]
    bound = controller_tilt_bound(controller, params)
    top = min(bound * (steps + 1) / steps, TIP_ANGLE - 1e-3)
    vals = list(np.linspace(0.0, bound if bound < top else top, steps + 1))
    if bound < top:
        vals.append(top)
    return [float(v) for v in vals]


def evaluate(controller: Any, params: Any, kind: str, values: Sequence[float],
             criterion: RecoveryCriterion | None = None, *, plant: Any = None,
             plant_factory: Any = None, speed: float = 0.0, slope: float = 0.0) -> list[Probe]:
    """Judge one probe per value (rad for a tilt, N for a push) by the one definition.

    A controller with a linear form runs every probe in one :func:`simulate_batch` call
    (``plant_factory`` for another plant); so does, on the ideal plant (``plant`` None), one
    the engine steps a chunk of runs at a time (``batch_policy``: the MPCs), at a small part
    of the cost of stepping it run by run; any other controller runs one :func:`simulate`
    per probe (on ``plant``), reset before each. ``speed`` (m/s) and ``slope`` (rad) run every
    probe at speed on a slope (:meth:`RecoveryCriterion.scenario`).
    """
    crit = criterion if criterion is not None else RecoveryCriterion()
    kind = _kind(kind)
    values = [float(v) for v in values]
    if not values:
        return []
    if controller.linear_form() is not None or (plant is None and is_batched(controller)):
        kw = {} if plant_factory is None else {"plant_factory": plant_factory}
        b = simulate_batch(controller, params, [crit.scenario(kind, v, speed=speed, slope=slope) for v in values],
                           keep_trajectories=True,
                           **kw)
        assert b.t is not None and b.states is not None
        ok, failed = crit.judge(kind, b.t, b.states, b.metrics["tipped"])
        tipped = np.asarray(b.metrics["tipped"], dtype=bool)
        return [Probe(v, bool(o), bool(tp), tuple(f)) for v, o, tp, f in zip(values, ok, tipped, failed, strict=True)]
    out = []
    for v in values:
        controller.reset()
        r = simulate(controller, params, crit.scenario(kind, v, speed=speed, slope=slope), plant=plant)
        t = np.arange(round(crit.t_end(kind) / float(controller.dt)) + 1) * float(controller.dt)
        states = np.full((1, t.size, 4), np.nan)
        n = min(t.size, len(r.t))
        keep = np.isclose(r.t[:n], t[:n])  # after a tip the last entry is the tip state
        states[0, :n][keep] = np.asarray(r.states)[:n, :4][keep]
        tp = bool(r.metrics["tipped"])
        ok, failed = crit.judge(kind, t, states, np.array([tp]))
        out.append(Probe(v, bool(ok[0]), tp, tuple(failed[0])))
    return out


def recovery_boundary(controller: Any, params: Any = None, kind: str = "tilt",
                      criterion: RecoveryCriterion | None = None, *, steps: int | None = None,
                      refine_points: int | None = None, refine_rounds: int | None = None,
                      push_max: float = PUSH_MAX, grid: Sequence[float] | None = None, plant: Any = None,
                      plant_factory: Any = None, speed: float = 0.0, slope: float = 0.0) -> RecoveryBoundary:
    """The largest recovered tilt (rad) or push (N) of one controller, and the first failure.

    Defaults by controller: a linear one probes a grid of 40 steps and refines once on a
    sub-grid of 19 values (61 runs in two batch calls, well under a second); a stepped one
    (an MPC, about 0.3-1 s per run) probes 8 steps (10 tilt values, 9 push values) and
    bisects 3 times, 12-13 runs per kind. See :func:`find_boundary` for the result.

    Parameters
    ----------
    controller : Controller
    params : TransporterParams, optional
        The plant's parameters (the report's transporter by default).
    kind : {"tilt", "push"}
    criterion : RecoveryCriterion, optional
    steps : int, optional
        Grid steps from 0 to the bound (tilt) or to ``push_max`` (push).
    refine_points, refine_rounds : int, optional
        See :func:`find_boundary`.
    push_max : float
        Largest push probed (N).
    grid : sequence of float, optional
        Probe these values instead of the default grid.
    plant, plant_factory : optional
        Another plant for the stepped (``plant``) or the batch (``plant_factory``) path.
    speed, slope : float
        Probe at this steady speed (m/s, held by the speed command) on this slope (rad):
        the search of ``segctrl envelope``. Default 0: from rest on level ground.
    """
    p = params if params is not None else TransporterParams()
    crit = criterion if criterion is not None else RecoveryCriterion()
    kind = _kind(kind)
    linear = controller.linear_form() is not None
    steps = steps if steps is not None else (40 if linear else 8)
    rp = refine_points if refine_points is not None else (19 if linear else 1)
    rr = refine_rounds if refine_rounds is not None else (1 if linear else 3)

    size = len(grid) if grid is not None else int(steps) + 2
    check_batch("grid" if grid is not None else "steps", size if grid is not None else steps,
                size + int(rp) * int(rr), crit.t_end(kind), 1e-3,  # before any probe runs
                t_field="run length (disturbance end + time + hold)")
    values = list(grid) if grid is not None else probe_grid(kind, controller, p, steps=steps, push_max=push_max)
    bound = controller_tilt_bound(controller, p) if kind == "tilt" else None
    return find_boundary(lambda v: evaluate(controller, p, kind, v, crit, plant=plant, plant_factory=plant_factory,
                                            speed=speed, slope=slope),
                         values, refine_points=rp, refine_rounds=rr, kind=kind, criterion=crit, bound=bound)


# ----------------------------------------------------------------------------- one controller, stepped
# The closed loop of a stepped controller (an MPC) as arrays, and its largest recoverable tilt:
# used to compare LQR, linear MPC and nonlinear MPC at the same thrust limit F_max, and by
# ``segctrl design`` to characterize an MPC on one short run (its ``design_extras``).
Trajectory = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], bool]


def _run_once(controller: Controller, params: TransporterParams, theta0: float, t_end: float, *,
         substep: float, limits: InputLimits | None, push: tuple[float, float, float] | None,
         speed_command: float) -> Any:
    """The closed loop as one run of the engine (:func:`segctrl.simulate.simulate`)."""
    dt = float(controller.dt)
    nsub = max(1, round(dt / substep))
    pushes = () if push is None else (Push(float(push[0]), float(push[1]), float(push[2])),)
    scenario = Scenario(t_end=t_end, theta0=float(theta0), speed_command=float(speed_command), pushes=pushes,
                        limits=limits)
    return simulate(controller, params, scenario, substep=dt / nsub)


def closed_loop(controller: Controller, params: TransporterParams, theta0: float, t_end: float, *,
                substep: float = 1e-3, limits: InputLimits | None = None,
                push: tuple[float, float, float] | None = None, speed_command: float = 0.0) -> Trajectory:
    """One sampled-data closed loop on the nonlinear plant, run by the engine.

    The engine's loop (:func:`segctrl.simulate.simulate`): the controller stepped every
    ``controller.dt`` seconds, its output held through the limited actuator, RK4 substeps,
    a tip located inside the substep where |theta| crosses pi/2.

    Parameters
    ----------
    controller : Controller
        Stepped every ``controller.dt`` seconds; reset first.
    params : TransporterParams
    theta0 : float
        Initial pitch (rad), from rest.
    t_end : float
        Duration (s).
    substep : float
        RK4 step (s); the sample time is split into round(dt / substep) steps.
    limits : InputLimits, optional
        Actuator limits applied to the controller's output (its own ``limits`` by default).
    push : (force N, duration s, time s), optional
        A horizontal push on the rider's COM.
    speed_command : float
        Constant speed command (m/s).

    Returns
    -------
    t : ndarray (m + 1,)
        Sample times (s); after a tip the last entry is the tip time.
    states : ndarray (m + 1, 4)
        States at those times (the interpolated tip state last, after a tip).
    inputs : ndarray (m, 2)
        The inputs applied over each interval.
    tipped : bool
    """
    res = _run_once(controller, params, theta0, t_end, substep=substep, limits=limits, push=push,
               speed_command=speed_command)
    return res.t, res.states, res.inputs[:-1], bool(res.metrics["tipped"])


def _criterion(criterion: Any) -> Any:
    """The given :class:`RecoveryCriterion`, or the default one."""
    return criterion if criterion is not None else RecoveryCriterion()


def is_recovered(controller: Controller, params: TransporterParams, theta0: float, *,
                 criterion: Any = None) -> bool:
    """True if the controller recovers from the tilt theta0 (rad) at rest, by the one definition.

    Parameters
    ----------
    controller : Controller
        Any controller of the protocol; run by the engine (1 ms RK4 steps).
    params : TransporterParams
        The plant.
    theta0 : float
        Initial pitch (rad), from rest.
    criterion : RecoveryCriterion, optional
        What counts as recovered (:class:`RecoveryCriterion`; the default one
        if omitted): its ``time`` (s), ``theta_band`` (rad) and ``rate_band`` (rad/s).
    """
    return evaluate(controller, params, "tilt", [float(theta0)], _criterion(criterion))[0].recovered


@dataclass(frozen=True)
class RecoveryResult:
    """Outcome of :func:`max_recoverable_theta0`.

    Attributes
    ----------
    controller : str
    theta0_max : float
        Largest tilt (rad) with every probe up to it recovered (0 if none did).
    tolerance : float
        first failure - theta0_max (rad); 0 when no probe failed.
    thrust_max : float
        F_max the controller ran with (N).
    evaluations : int
        Closed loops run.
    first_failure : float or None
        Smallest probed tilt that did not recover (rad).
    monotone : bool
        No probe above the first failure recovered.
    """

    controller: str
    theta0_max: float
    tolerance: float
    thrust_max: float
    evaluations: int
    first_failure: float | None = None
    monotone: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"controller": self.controller, "theta0_max": self.theta0_max, "tolerance": self.tolerance,
                "thrust_max": self.thrust_max, "evaluations": self.evaluations,
                "first_failure": self.first_failure, "monotone": self.monotone}


def max_recoverable_theta0(controller: Controller, params: TransporterParams | None = None, *,
                           lo: float = 0.0, hi: float = 1.5, tolerance: float = 2e-3, criterion: Any = None,
                           steps: int = 8) -> RecoveryResult:
    """Largest initial tilt (rad) from which ``controller`` recovers, on a grid refined by bisection.

    A thin wrapper of :func:`find_boundary`: ``steps`` + 1 tilts from
    ``lo`` to ``hi``, then bisection between the last recovered and the first failed
    tilt while every probe is monotone, until the bracket is narrower than
    ``tolerance``.

    Parameters
    ----------
    controller : Controller
        Any controller of the protocol; its ``limits`` (F_max, beta_max) are applied.
    params : TransporterParams, optional
        The plant (the report's transporter by default).
    lo, hi : float
        Grid range (rad), 0 <= lo < hi < pi/2.
    tolerance : float
        Refine until the bracket is narrower (rad).
    criterion : RecoveryCriterion, optional
        What counts as recovered (the default one if omitted; its ``time`` is the run's length).
    steps : int
        Grid steps.

    Raises
    ------
    ControllerError
        If the range or the tolerance is invalid.
    """
    p = params if params is not None else TransporterParams()
    if not (0.0 <= lo < hi < TIP_ANGLE):
        raise ControllerError(f"bracket lo = {lo!r}, hi = {hi!r} rad: need 0 <= lo < hi < pi/2")
    if not tolerance > 0:
        raise ControllerError(f"tolerance = {tolerance!r} rad: must be > 0")
    crit = _criterion(criterion)
    rounds = max(0, math.ceil(math.log2((hi - lo) / steps / tolerance)))
    res = find_boundary(lambda v: evaluate(controller, p, "tilt", v, crit), np.linspace(lo, hi, steps + 1),
                        refine_points=1, refine_rounds=rounds, kind="tilt", criterion=crit,
                        bound=controller_tilt_bound(controller, p))
    best = res.max_recovered if res.max_recovered is not None else 0.0
    return RecoveryResult(controller=controller.name, theta0_max=best, tolerance=res.resolution or 0.0,
                          thrust_max=float(controller.limits_.thrust_max), evaluations=res.runs,
                          first_failure=res.first_failure, monotone=res.monotone)
