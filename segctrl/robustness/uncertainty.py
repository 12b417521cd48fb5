r"""Uncertainty specifications: what varies from one Monte Carlo sample to the next.

The ``[uncertainty]`` table of a design file gives, per key, either a fixed number or a
distribution as an inline table::

    [uncertainty]
    rider_mass   = { dist = "uniform", low = 41.5, high = 111.5 }     # kg (Mu, incl. handlebar)
    rider_height = { dist = "normal", mean = 1.72, std = 0.09 }       # m -> com_height, rider_inertia
    base_mass    = { dist = "normal", mean = 35.0, std = 1.5 }        # kg, truncated to > 0
    wheel_inertia = { dist = "lognormal", median = 0.02, sigma = 0.15 }
    theta0       = { dist = "uniform", low = -0.1, high = 0.1 }       # rad
    noise_theta  = 0.002                                              # rad, fixed (also noise_x,
                                                                      # noise_x_dot, noise_theta_dot)
    delay_steps  = { dist = "integers", low = 0, high = 2 }           # inclusive
    pushes       = 1                                                  # pushes per run (fixed)
    push_force   = { dist = "normal", mean = 0.0, std = 80.0 }        # N, on the rider's COM
    push_duration = { dist = "uniform", low = 0.05, high = 0.3 }      # s
    push_time    = { dist = "uniform", low = 1.0, high = 6.0 }        # s

Distributions (all optionally truncated with ``low``/``high`` except ``uniform``):

``uniform``
    ``low`` < ``high``.
``normal``
    ``mean``, ``std`` > 0; truncated to [low, high] intersected with the key's
    valid range (inverse-CDF sampling, so truncation keeps the stream aligned); the
    valid range may cut off at most 1 % that ``low``/``high`` did not ask to cut.
``lognormal``
    ``median`` > 0 (or ``mu`` = ln median) and ``sigma`` > 0; truncated like the normal.
``integers``
    inclusive ``low`` <= ``high`` (integer keys only: ``delay_steps``).

A uniform or integer spec that leaves the key's valid range (e.g. a uniform rider mass
reaching 0 kg) is rejected naming the key; so is a normal or log-normal whose valid part
holds less than 1e-6 of its probability. Each key draws from its own
fixed slot of the sample's uniform stream (:mod:`segctrl.robustness.sampling`), so making
one more key uncertain leaves every other key's values unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.design import DesignContext, check_keys, get_number
from segctrl.errors import suggest
from segctrl.params import PARAMETER_CONSTRAINTS
from segctrl.rider.settings import RIDER_CONSTRAINTS, RiderSettings
from segctrl.robustness.anthropometry import Anthropometry
from segctrl.validation import Interval, shown

__all__ = ["DISTRIBUTIONS", "KEYS", "MAX_PUSHES", "RIDER_KEYS", "RIDER_SPREAD", "Dist", "KeyInfo", "UncertaintySpec",
           "parse_uncertainty", "rider_sampling", "sampled_riders"]

MAX_PUSHES = 8
HALF_PI = math.pi / 2


@dataclass(frozen=True)
class KeyInfo:
    """What an uncertain key means and which values it may take (its :class:`Interval`)."""

    slot: int
    range: Interval
    doc: str = ""

    @property
    def unit(self) -> str:
        return self.range.unit

    @property
    def low(self) -> float:
        return self.range.low

    @property
    def high(self) -> float:
        return self.range.high

    @property
    def low_open(self) -> bool:
        return self.range.low_open

    @property
    def high_open(self) -> bool:
        return self.range.high_open

    @property
    def integer(self) -> bool:
        return self.range.integer

    def contains(self, lo: float, hi: float) -> bool:
        """True if the closed interval [lo, hi] lies in the valid range."""
        return self.range.contains_range(lo, hi)

    def describe(self) -> str:
        """The valid range as text, e.g. ``(0, inf) kg``."""
        return self.range.interval_text()


_INF = math.inf


def _open(unit: str, low: float = 0.0, high: float = _INF, low_text: str = "", high_text: str = "") -> Interval:
    return Interval(low, high, closed="neither", unit=unit, low_text=low_text, high_text=high_text)


def _from_zero(unit: str) -> Interval:
    return Interval(0.0, _INF, closed="left", unit=unit)


#: Every key [uncertainty] accepts. Slots are fixed forever (append only): they pin each key's
#: random stream, so results stay reproducible across versions and designs.
KEYS: dict[str, KeyInfo] = {
    # the transporter's fields keep the range TransporterParams declares
    "base_mass": KeyInfo(0, PARAMETER_CONSTRAINTS["base_mass"], doc="wheel-base mass M"),
    "rider_mass": KeyInfo(1, PARAMETER_CONSTRAINTS["rider_mass"], doc="rider + handlebar mass Mu"),
    "wheel_inertia": KeyInfo(2, PARAMETER_CONSTRAINTS["wheel_inertia"], doc="wheel inertia about the axle"),
    "rider_inertia": KeyInfo(3, PARAMETER_CONSTRAINTS["rider_inertia"], doc="rider inertia about its COM"),
    "wheel_radius": KeyInfo(4, PARAMETER_CONSTRAINTS["wheel_radius"], doc="wheel radius R"),
    "gravity": KeyInfo(5, PARAMETER_CONSTRAINTS["gravity"], doc="gravity g"),
    "com_height": KeyInfo(6, PARAMETER_CONSTRAINTS["com_height"], doc="axle-to-COM distance L_G"),
    "rider_height": KeyInfo(7, Interval(*Anthropometry.HEIGHT_RANGE, unit="m"),
                            doc="rider stature (derives com_height and rider_inertia)"),
    "theta0": KeyInfo(8, _open("rad", -HALF_PI, HALF_PI, "-pi/2", "pi/2"), doc="initial pitch"),
    "x_dot0": KeyInfo(9, Interval(unit="m/s"), doc="initial forward speed"),
    "speed_command": KeyInfo(10, Interval(unit="m/s"), doc="commanded speed"),
    "slope": KeyInfo(11, _open("rad", -math.pi / 4, math.pi / 4, "-pi/4", "pi/4"), doc="road slope, uphill positive"),
    "noise_theta": KeyInfo(12, _from_zero("rad"), doc="pitch measurement noise std"),
    "delay_steps": KeyInfo(13, Interval(0, 100, integer=True, unit="samples"), doc="measurement delay"),
    "thrust_max": KeyInfo(14, _open("N"), doc="actuator thrust limit |F_T|"),
    "beta_max": KeyInfo(15, _open("rad", 0.0, HALF_PI, high_text="pi/2"), doc="lean limit |beta|"),
    "push_force": KeyInfo(16, Interval(unit="N"), doc="push force on the rider's COM"),
    "push_duration": KeyInfo(17, _from_zero("s"), doc="push duration"),
    "push_time": KeyInfo(18, _from_zero("s"), doc="push start time"),
    "noise_theta_dot": KeyInfo(19, _from_zero("rad/s"), doc="pitch-rate measurement noise std"),
    "noise_x": KeyInfo(20, _from_zero("m"), doc="position measurement noise std"),
    "noise_x_dot": KeyInfo(21, _from_zero("m/s"), doc="speed measurement noise std"),
    # the sensors (a loop with an estimator): slots from SENSOR_SLOT0 = 43 on, drawn after the noise seed
    "gyro_bias": KeyInfo(43, Interval(-1.0, 1.0, unit="rad/s"), doc="gyro constant bias"),
    "gyro_noise_density": KeyInfo(44, _open("rad/s/sqrt(Hz)"), doc="gyro rate noise density"),
    "accel_noise_density": KeyInfo(45, _open("m/s^2/sqrt(Hz)"), doc="accelerometer noise density"),
    "encoder_counts": KeyInfo(46, Interval(1, 100000, integer=True, unit="counts/rev"),
                              doc="wheel encoder counts per revolution"),
    "imu_tilt": KeyInfo(47, Interval(-0.5, 0.5, unit="rad"), doc="IMU mounting tilt"),
    "gyro_bias_step": KeyInfo(48, Interval(-1.0, 1.0, unit="rad/s"), doc="fault: gyro bias step"),
    "gyro_bias_step_time": KeyInfo(49, _from_zero("s"), doc="fault: time of the gyro bias step"),
    "encoder_dropout_time": KeyInfo(50, _from_zero("s"), doc="fault: start of an encoder dropout"),
    "encoder_dropout_length": KeyInfo(51, _from_zero("s"), doc="fault: length of the encoder dropout"),
    "accel_full_scale": KeyInfo(52, _open("m/s^2"), doc="accelerometer full scale (saturation, e.g. in a push)"),
    # the rider in the loop ([montecarlo] rider = true): slots from RIDER_SLOT0 = 59 on, a third block drawn
    # after the sensors' (the ranges are the [rider] table's own)
    "rider_delay": KeyInfo(59, RIDER_CONSTRAINTS["delay"], doc="the rider's perception-to-action delay tau"),
    "rider_gain": KeyInfo(60, RIDER_CONSTRAINTS["gain"], doc="the rider's gain K_p (lean per speed error)"),
    "rider_lag": KeyInfo(61, RIDER_CONSTRAINTS["lag"], doc="the rider's lag T_I"),
}
#: How many random pushes a run may have.
PUSH_COUNT = Interval(0, MAX_PUSHES, integer=True)
NOISE_KEYS = ("noise_x", "noise_x_dot", "noise_theta", "noise_theta_dot")
#: push_* keys use slots PUSH_SLOT0 + 3*j + (0, 1, 2) for push j >= 1 (push 0 uses 16..18).
PUSH_SLOT0 = 22
N_SLOTS = PUSH_SLOT0 + 3 * (MAX_PUSHES - 1)
#: The sensor keys draw from a second block of uniforms, taken after the noise seed (so the first
#: block and the noise seeds of every existing campaign stay as they were).
SENSOR_SLOT0 = N_SLOTS
N_SENSOR_SLOTS = 16
#: The rider keys draw from a third block, after the sensors' (every earlier stream stays as it was).
RIDER_SLOT0 = SENSOR_SLOT0 + N_SENSOR_SLOTS
N_RIDER_SLOTS = 8
SENSOR_KEYS = tuple(k for k, info in KEYS.items() if SENSOR_SLOT0 <= info.slot < RIDER_SLOT0)
#: The rider's sampled keys, and the RiderSettings field each one sets.
RIDER_KEYS: dict[str, str] = {"rider_delay": "delay", "rider_gain": "gain", "rider_lag": "lag"}
TRANSPORTER_KEYS = ("base_mass", "rider_mass", "wheel_inertia", "rider_inertia", "wheel_radius",
                    "gravity", "com_height")
PUSH_KEYS = ("push_force", "push_duration", "push_time")

DISTRIBUTIONS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # name: (required keys, optional keys) besides "dist"
    "uniform": (("low", "high"), ()),
    "normal": (("mean", "std"), ("low", "high")),
    "lognormal": (("sigma",), ("median", "mu", "low", "high")),
    "integers": (("low", "high"), ()),
}


@dataclass(frozen=True)
class Dist:
    """One key's distribution; ``kind`` is "fixed" or a :data:`DISTRIBUTIONS` name."""

    kind: str
    args: dict[str, float] = field(default_factory=dict)

    @property
    def is_fixed(self) -> bool:
        return self.kind == "fixed"

    def transform(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Map uniforms u in [0, 1) of shape (n,) to samples of shape (n,) (inverse CDF)."""
        from scipy.special import ndtr, ndtri

        a = self.args
        if self.kind == "fixed":
            return np.full(u.shape, a["value"])
        if self.kind == "uniform":
            return a["low"] + (a["high"] - a["low"]) * u
        if self.kind == "integers":
            lo, hi = int(a["low"]), int(a["high"])
            return np.minimum(lo + np.floor(u * (hi - lo + 1)), hi)
        if self.kind == "normal":
            lo, hi = ndtr((a["low"] - a["mean"]) / a["std"]), ndtr((a["high"] - a["mean"]) / a["std"])
            x = a["mean"] + a["std"] * ndtri(lo + (hi - lo) * u)
            return np.clip(x, a["low"], a["high"])
        if self.kind == "lognormal":
            lo = ndtr((math.log(a["low"]) - a["mu"]) / a["sigma"]) if a["low"] > 0 else 0.0
            hi = ndtr((math.log(a["high"]) - a["mu"]) / a["sigma"]) if math.isfinite(a["high"]) else 1.0
            # u = 0 exactly maps to the lower bound, not to ndtri(0) = -inf
            x = np.exp(a["mu"] + a["sigma"] * ndtri(np.maximum(lo + (hi - lo) * u, 1e-300)))
            return np.clip(x, a["low"], a["high"])
        raise AssertionError(self.kind)  # unreachable: parse_dist validated kind

    def bounds(self) -> tuple[float, float]:
        """Smallest and largest value the distribution can produce."""
        a = self.args
        if self.kind == "fixed":
            return a["value"], a["value"]
        return a["low"], a["high"]

    def to_dict(self) -> dict[str, Any]:
        return {"dist": self.kind, **self.args}


@dataclass(frozen=True)
class UncertaintySpec:
    """The parsed ``[uncertainty]`` table.

    Attributes
    ----------
    dists : dict of str to Dist
        Per key (see :data:`KEYS`); keys not given keep the design's nominal value.
    pushes : int
        Number of random pushes per run (0..8); each draws push_force/duration/time.
    anthropometry : Anthropometry or None
        Set when ``rider_height`` is given: com_height and rider_inertia are derived.
    """

    dists: dict[str, Dist] = field(default_factory=dict)
    pushes: int = 0
    anthropometry: Anthropometry | None = None

    @property
    def uncertain_keys(self) -> list[str]:
        """Keys with a non-fixed distribution, in slot order."""
        return [k for k in KEYS if k in self.dists and not self.dists[k].is_fixed]

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {k: d.to_dict() for k, d in self.dists.items()}
        out["pushes"] = self.pushes
        if self.anthropometry is not None:
            out["anthropometry"] = dict(vars(self.anthropometry))
        return out


def _num(spec: Mapping[str, Any], name: str, key: str, ctx: DesignContext) -> float:
    value = spec[name]
    reason = Interval(finite=False).problem(value)
    if reason is not None:
        raise ctx.error(key, f"'{name}' = {shown(value)}: {reason}")
    return float(value)


def parse_dist(key: str, spec: Any, ctx: DesignContext) -> Dist:
    """Parse and validate one key's spec (a number or an inline table)."""
    info = KEYS[key]
    if isinstance(spec, bool) or not isinstance(spec, (int, float, dict)):
        raise ctx.error(key, f"expected a number or a table like {{ dist = \"uniform\", low = .., high = .. }}, "
                             f"got {spec!r}")
    if not isinstance(spec, dict):
        value = float(spec)
        if not math.isfinite(value) or not info.contains(value, value):
            raise ctx.error(key, f"fixed value {value!r} is outside the valid range {info.describe()}")
        if info.integer and value != int(value):
            raise ctx.error(key, f"fixed value {value!r} must be an integer")
        return Dist("fixed", {"value": value})
    kind = spec.get("dist")
    if not isinstance(kind, str) or kind not in DISTRIBUTIONS:
        hint = suggest(kind, DISTRIBUTIONS) if isinstance(kind, str) else ""
        raise ctx.error(key, f"unknown distribution {kind!r}{hint}; valid: {', '.join(DISTRIBUTIONS)}")
    required, optional = DISTRIBUTIONS[kind]
    check_keys({k: v for k, v in spec.items() if k != "dist"}, list(required + optional),
               DesignContext(ctx.source, f"{ctx.table}.{key}"))
    for name in required:
        if name not in spec:
            raise ctx.error(key, f"distribution '{kind}' needs '{name}' (required: {', '.join(required)})")
    a = {name: _num(spec, name, key, ctx) for name in spec if name != "dist"}
    if info.integer and kind != "integers":
        raise ctx.error(key, f"is an integer ({info.unit}); use a fixed integer or dist = \"integers\"")
    if kind == "integers":
        if not info.integer:
            raise ctx.error(key, "dist = \"integers\" is only for integer keys (delay_steps)")
        if a["low"] != int(a["low"]) or a["high"] != int(a["high"]):
            raise ctx.error(key, f"integers: low {a['low']!r} and high {a['high']!r} must be integers")
        if a["low"] > a["high"]:
            raise ctx.error(key, f"lower bound low = {a['low']!r} > upper bound high = {a['high']!r}")
    elif kind == "uniform":
        if a["low"] >= a["high"]:
            raise ctx.error(key, f"lower bound low = {a['low']!r} must be < upper bound high = {a['high']!r}"
                                 + (" (use a fixed number for a constant)" if a["low"] == a["high"] else ""))
    elif kind == "normal":
        if not a["std"] > 0:
            raise ctx.error(key, f"std = {a['std']!r} must be > 0 (a negative or zero standard deviation is "
                                 f"not a distribution; use a fixed number for a constant)")
        if "low" in a and "high" in a and a["low"] >= a["high"]:
            raise ctx.error(key, f"lower bound low = {a['low']!r} must be < upper bound high = {a['high']!r}")
        _check_explicit_bounds(key, a, info, ctx)
        # the tails beyond the valid range are cut off (truncated normal); an open bound is never drawn
        lo = a.get("low", np.nextafter(info.low, _INF) if info.low_open and math.isfinite(info.low) else info.low)
        hi = a.get("high", np.nextafter(info.high, -_INF) if info.high_open and math.isfinite(info.high)
                   else info.high)
        from scipy.special import ndtr

        def ncdf(x: float) -> float:
            return float(ndtr((x - a["mean"]) / a["std"]))

        mass = ncdf(hi) - ncdf(lo)
        if mass < 1e-6:
            raise ctx.error(key, f"normal(mean={a['mean']:g}, std={a['std']:g}) puts almost no probability "
                                 f"({mass:.2g}) inside [{lo:g}, {hi:g}] (valid range {info.describe()})")
        _check_implicit_cut(key, f"normal(mean={a['mean']:g}, std={a['std']:g})", mass,
                            ncdf(a.get("high", _INF)) - ncdf(a.get("low", -_INF)), info, ctx)
        a["low"], a["high"] = float(lo), float(hi)
    elif kind == "lognormal":
        if not a["sigma"] > 0:
            raise ctx.error(key, f"sigma = {a['sigma']!r} must be > 0")
        if ("median" in a) == ("mu" in a):
            raise ctx.error(key, "lognormal needs exactly one of 'median' (> 0) or 'mu' (= ln median)")
        if "median" in a:
            if not a["median"] > 0:
                raise ctx.error(key, f"median = {a['median']!r} must be > 0")
            a["mu"] = math.log(a.pop("median"))
        if "low" in a and "high" in a and a["low"] >= a["high"]:
            raise ctx.error(key, f"lower bound low = {a['low']!r} must be < upper bound high = {a['high']!r}")
        _check_explicit_bounds(key, a, info, ctx)
        # as for the normal: the tails beyond the valid range are cut off (a log-normal is > 0 anyway)
        lo = a.get("low", np.nextafter(info.low, _INF) if info.low_open and math.isfinite(info.low) else info.low)
        hi = a.get("high", np.nextafter(info.high, -_INF) if info.high_open and math.isfinite(info.high)
                   else info.high)
        lo = max(float(lo), 0.0)
        from scipy.special import ndtr

        def cdf(x: float) -> float:
            return 0.0 if x <= 0 else float(ndtr((math.log(x) - a["mu"]) / a["sigma"]))

        mass = cdf(hi) - cdf(lo)
        what = f"lognormal(median={math.exp(a['mu']):g}, sigma={a['sigma']:g})"
        if mass < 1e-6:
            raise ctx.error(key, f"{what} puts almost no probability ({mass:.2g}) inside [{lo:g}, {hi:g}] "
                                 f"(valid range {info.describe()})")
        _check_implicit_cut(key, what, mass, cdf(a.get("high", _INF)) - cdf(a.get("low", 0.0)), info, ctx)
        a["low"], a["high"] = float(lo), float(hi)
    if kind in ("uniform", "integers") and not info.contains(a["low"], a["high"]):
        raise ctx.error(key, f"{kind}[{a['low']:g}, {a['high']:g}] puts '{key}' outside its valid range "
                             f"{info.describe()}")
    return Dist(kind, a)


#: The largest share of a distribution's probability the key's valid range may cut off without
#: the user truncating it explicitly (1 %): more is a spec that does not mean what it says.
IMPLICIT_CUT_MAX = 0.01


def _check_implicit_cut(key: str, what: str, kept: float, asked: float, info: KeyInfo,
                        ctx: DesignContext) -> None:
    """Refuse a spec whose valid range silently cuts off more than :data:`IMPLICIT_CUT_MAX` of it.

    ``asked`` is the probability inside the user's own bounds (1 without any), ``kept`` inside
    those and the key's valid range.
    """
    cut = 1.0 - kept / asked if asked > 0 else 1.0
    if cut > IMPLICIT_CUT_MAX:
        raise ctx.error(key, f"{what} puts {cut:.1%} of its probability outside the valid range "
                             f"{info.describe()}; give 'low'/'high' to truncate it explicitly, or change it")


def _check_explicit_bounds(key: str, a: dict[str, float], info: KeyInfo, ctx: DesignContext) -> None:
    """Reject truncation bounds given outside the key's valid range."""
    for name in ("low", "high"):
        if name in a and not info.contains(a[name], a[name]):
            raise ctx.error(key, f"{name} = {a[name]!r} is outside the valid range {info.describe()}")


ANTHRO_KEYS = ("platform_height", "handlebar_mass", "handlebar_com_height", "handlebar_inertia")


def parse_uncertainty(table: Mapping[str, Any], ctx: DesignContext) -> UncertaintySpec:
    """Parse the ``[uncertainty]`` design table (see the module docstring).

    Raises
    ------
    DesignError
        Unknown keys or distributions, bad parameters (negative std, low > high), or a
        distribution putting a key outside its valid range; the message names the key.
    """
    valid = [*KEYS, "pushes", "anthropometry"]
    check_keys(table, valid, ctx)
    dists = {key: parse_dist(key, spec, ctx) for key, spec in table.items() if key in KEYS}
    pushes = table.get("pushes", 1 if any(k in dists for k in PUSH_KEYS) else 0)
    reason = PUSH_COUNT.problem(pushes)
    if reason is not None:
        raise ctx.error("pushes", f"{shown(pushes)} {reason}")
    if pushes and not all(k in dists for k in PUSH_KEYS):
        missing = [k for k in PUSH_KEYS if k not in dists]
        raise ctx.error("pushes", f"{pushes} push(es) per run need {', '.join(missing)} as well")
    anthro = None
    if "rider_height" in dists:
        for k in ("com_height", "rider_inertia"):
            if k in dists:
                raise ctx.error(k, "is derived from rider_mass and rider_height by the anthropometric rule; "
                                   "give one or the other, not both")
        sub = table.get("anthropometry", {})
        if not isinstance(sub, dict):
            raise ctx.error("anthropometry", "must be a table of " + ", ".join(ANTHRO_KEYS))
        actx = DesignContext(ctx.source, f"{ctx.table}.anthropometry")
        check_keys(sub, list(ANTHRO_KEYS), actx)

        vals = {k: get_number(sub, k, actx, minimum=0.0) for k in sub}
        anthro = Anthropometry(**vals)
        mass = dists.get("rider_mass")
        if mass is not None and mass.bounds()[0] <= anthro.handlebar_mass:
            raise ctx.error("rider_mass", f"must exceed the handlebar mass {anthro.handlebar_mass:g} kg "
                                          "(rider_mass is Mu: rider plus handlebar)")
    elif "anthropometry" in table:
        raise ctx.error("anthropometry", "needs 'rider_height' (the rule derives com_height and rider_inertia "
                                         "from rider_mass and rider_height)")
    return UncertaintySpec(dists=dists, pushes=int(pushes), anthropometry=anthro)


#: The riders a campaign with ``[montecarlo] rider = true`` samples when its ``[uncertainty]`` does not
#: say otherwise, around the design's rider (:func:`rider_sampling`):
#:
#: ``rider_delay`` uniform 0.10-0.25 s
#:     Measured human balancing delays (0.10-0.15 s on a rolling balance board, Molnar & Insperger
#:     2020) up to a slow rider's simple reaction time (about 0.2 s, and beyond: 0.25 s).
#: ``rider_gain`` uniform from half to twice the rider's gain
#:     Riders differ in how hard they lean for a speed error; a factor of two either side of the
#:     nominal operator is the spread of operator gains (crossover frequencies) across subjects in
#:     the manual-control literature (McRuer & Jex 1967): a judgement of its order, not a fitted
#:     distribution. Capped at the [rider] table's largest gain.
#: ``rider_lag`` uniform from half to twice the rider's lag (0-0.5 s without one)
#:     From none (the crossover model's pure gain before a rate-like element: lean -> acceleration)
#:     to the smoothing lag of a relaxed rider, of the order of the precision model's lag terms.
RIDER_SPREAD: dict[str, str] = {
    "rider_delay": "uniform 0.10-0.25 s (balancing delays, Molnar & Insperger 2020, to a reaction time)",
    "rider_gain": "uniform from half to twice the rider's gain (the spread of operator gains across subjects)",
    "rider_lag": "uniform from half to twice the rider's lag (0 to 0.5 s for a rider without one: none to a "
                 "relaxed rider's smoothing)",
}


def rider_sampling(rider: RiderSettings) -> dict[str, dict[str, Any]]:
    """The ``[uncertainty]`` specs of the riders sampled around ``rider`` (:data:`RIDER_SPREAD`)."""
    g_hi = min(2.0 * rider.gain, RIDER_CONSTRAINTS["gain"].high)
    lag_lo, lag_hi = (0.5 * rider.lag, min(2.0 * rider.lag, RIDER_CONSTRAINTS["lag"].high)) if rider.lag > 0 \
        else (0.0, 0.5)
    return {"rider_delay": {"dist": "uniform", "low": 0.10, "high": 0.25},
            "rider_gain": {"dist": "uniform", "low": 0.5 * rider.gain, "high": g_hi},
            "rider_lag": {"dist": "uniform", "low": lag_lo, "high": lag_hi}}


def sampled_riders(rider: RiderSettings, columns: Mapping[str, NDArray[Any]], n: int) -> tuple[RiderSettings, ...]:
    """The n riders of a chunk: ``rider`` with each sample's drawn keys (:data:`RIDER_KEYS`) in their fields."""
    drawn = {field_: np.asarray(columns[key], dtype=float) for key, field_ in RIDER_KEYS.items() if key in columns}
    if not drawn:
        return (rider,) * n
    return tuple(rider.replace(**{f: float(v[i]) for f, v in drawn.items()}) for i in range(n))
