"""The ``[rider]`` table of a design file: a human who leans to ride.

The rider is a human-operator model after McRuer's crossover model in its precision form,

.. math:: Y_p(s) = K_p\\, e^{-\\tau s}\\, \\frac{T_L s + 1}{T_I s + 1}\\, \\frac{1}{T_N s + 1},

acting on the **speed error** (the speed the rider wants minus the speed the rider feels) and
commanding the rider's **lean** beta (rad, the rider-handlebar body's angle relative to the
platform: phi = theta + beta). Why speed: on a self-balancing transporter the vehicle balances
and the rider steers its speed by leaning (nobody sends a speed command); the lead T_L is the
rider's anticipation from the acceleration he feels (vestibular sense and the platform's push on
the feet: the derivative of the speed error), the lag T_I his smoothing, T_N the neuromuscular
lag of the body's lean. The pitch of the platform is the vehicle's to hold and is not fed back.

::

    [rider]
    delay = 0.15           # s, perception-to-action delay tau
    gain = 0.4             # rad of lean per m/s of speed error, K_p (> 0: lean forward to go faster)
    lead = 1.8             # s, T_L
    lag = 10.0             # s, T_I
    neuromuscular = 0.1    # s, T_N
    lean_max = 0.26        # rad, largest lean the rider holds (15 deg)
    lean_rate_max = 1.0    # rad/s, fastest lean
    top_speed_kmh = 15.0   # the wish: 0 -> top speed -> stop (wish = "profile")

Defaults and their sources are on :class:`RiderSettings`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from segctrl.design import check_keys, check_value
from segctrl.errors import ParameterError
from segctrl.validation import Choice, Interval

__all__ = ["FIELD_NAMES", "MAX_RIDER_DELAY", "MAX_WISH_KMH", "RIDER_CONSTRAINTS", "RIDER_KEYS", "WISH_KINDS",
           "RiderSettings", "parse_rider_table", "rider_settings"]

#: Longest rider delay (s) accepted: one second. Human balancing delays are 0.1-0.25 s (pilot
#: models 0.1-0.2 s; rolling balance board 0.10-0.15 s, Molnar & Insperger 2020; simple reaction
#: time about 0.2 s): nobody balances on a second-old perception.
MAX_RIDER_DELAY: float = 1.0
#: Fastest wished speed (km/h) accepted: 90 km/h, the top speed of the fastest electric unicycles;
#: no transporter goes faster. A wish beyond a design's ``speed_max`` is legal (with a warning):
#: that rider is who a speed limiter is for.
MAX_WISH_KMH: float = 90.0

#: What the rider wishes: a speed profile (0 -> top speed -> stop, or an explicit
#: ``speed_profile``), a target distance, or a stop from ``top_speed_kmh``.
WISH_KINDS: tuple[str, ...] = ("profile", "distance", "stop")

#: The numeric keys and their allowed ranges.
RIDER_CONSTRAINTS: dict[str, Interval] = {
    "delay": Interval(0.0, MAX_RIDER_DELAY, unit="s"),
    # > 0: a forward lean answers a wish to go faster (a gain of the other sign runs away)
    "gain": Interval(0.0, 5.0, closed="right", unit="rad/(m/s)"),
    "lead": Interval(0.0, 5.0, unit="s"),
    "lag": Interval(0.0, 20.0, unit="s"),
    "neuromuscular": Interval(0.0, 1.0, unit="s"),
    # 0.35 rad (20 deg) is more than a standing body holds on a platform
    "lean_max": Interval(0.0, 0.35, closed="right", unit="rad"),
    "lean_rate_max": Interval(0.0, 5.0, closed="right", unit="rad/s"),
    "top_speed_kmh": Interval(-MAX_WISH_KMH, MAX_WISH_KMH, unit="km/h"),
    "distance": Interval(0.0, 10_000.0, closed="right", unit="m"),
}

RIDER_KEYS: tuple[str, ...] = (*RIDER_CONSTRAINTS, "wish", "speed_profile")


@dataclass(frozen=True)
class RiderSettings:
    """A rider model's settings (the parsed ``[rider]`` table).

    Attributes
    ----------
    delay : float
        Perception-to-action delay tau (s). Default 0.15 s: pilot models use 0.1-0.2 s
        (McRuer & Jex 1967); measured balancing delays are 0.10-0.15 s on a rolling balance
        board (Molnar & Insperger 2020); simple reaction time is about 0.2 s.
    gain : float
        K_p (rad of lean per m/s of speed error), > 0. Default 0.4: with the default lead and lag the
        loop broken at the rider's lean crosses over at 1.3 rad/s (phase margin 63 deg, delay 0.15 s) on
        designs/ride.toml, at the low end of the crossovers of compensatory tracking (about 1-5 rad/s,
        McRuer & Jex 1967): speed keeping is a regulation task without a fast target to follow.
    lead, lag : float
        T_L and T_I of the precision model (s); 0 for none. Defaults 1.8 s and 10 s, the crossover
        model's adjustment to a first-order controlled element (McRuer & Jex 1967: the operator makes
        Y_p Y_c ~ omega_c e^{-tau s} / s): the lead cancels the lag of a transporter's speed answering
        a held lean (1.8 s on designs/ride.toml), the lag makes the rider nearly integrating below the
        crossover (his steady speed 93 % of the wish there, where a pure gain would leave 40 % short).
    neuromuscular : float
        T_N (s), the first-order lag of the lean. Default 0.1 s (McRuer et al. 1965's
        neuromuscular lag, 0.1 s order).
    lean_max : float
        Largest lean the rider holds (rad).
    lean_rate_max : float
        Fastest lean (rad/s).
    wish : {"profile", "distance", "stop"}
        What the rider wants (see :data:`WISH_KINDS`).
    top_speed_kmh : float
        The profile's top speed, and the speed of a stop from speed (km/h).
    speed_profile : tuple of (time_s, speed_kmh) pairs, or None
        An explicit wish profile (piecewise linear), instead of the default 0 -> top -> stop.
    distance : float
        Target distance (m) for ``wish = "distance"``.
    """

    delay: float = 0.15
    gain: float = 0.4
    lead: float = 1.8
    lag: float = 10.0
    neuromuscular: float = 0.1
    lean_max: float = 0.26
    lean_rate_max: float = 1.0
    wish: str = "profile"
    top_speed_kmh: float = 15.0
    speed_profile: tuple[tuple[float, float], ...] | None = None
    distance: float = 50.0

    def __post_init__(self) -> None:
        for key, rng in RIDER_CONSTRAINTS.items():
            object.__setattr__(self, key, rng.check(f"rider {key}", getattr(self, key)))
        Choice(WISH_KINDS).check("rider wish", self.wish)
        if self.speed_profile is not None:
            object.__setattr__(self, "speed_profile", _profile(self.speed_profile))

    def replace(self, **changes: Any) -> RiderSettings:
        """A copy with some settings replaced (the CLI's ``--rider-delay``, ``--rider-speed``)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (units in the field docs)."""
        out = asdict(self)
        if self.speed_profile is not None:
            out["speed_profile"] = [list(p) for p in self.speed_profile]
        return out


def _profile(value: Any) -> tuple[tuple[float, float], ...]:
    """A wish profile as (time_s, speed_kmh) pairs: times increasing from >= 0, speeds in range."""
    try:
        pairs = tuple((float(t), float(v)) for t, v in value)
    except (TypeError, ValueError):
        raise ParameterError(f"rider speed_profile = {value!r}: expected (time_s, speed_kmh) pairs") from None
    if not pairs:
        raise ParameterError("rider speed_profile = []: expected at least one (time_s, speed_kmh) pair")
    times = [t for t, _ in pairs]
    if any(not math.isfinite(t) or t < 0 for t in times) or any(b <= a for a, b in itertools.pairwise(times)):
        raise ParameterError(f"rider speed_profile times = {times}: must be finite, >= 0 s and increasing")
    for _, v in pairs:
        RIDER_CONSTRAINTS["top_speed_kmh"].check("rider speed_profile speed", v)
    return pairs


def parse_rider_table(table: Mapping[str, Any], ctx: Any) -> RiderSettings:
    """Parser of the ``[rider]`` table (registered in :data:`segctrl.design.SECTION_PARSERS`)."""
    check_keys(table, RIDER_KEYS, ctx)
    kw: dict[str, Any] = {key: check_value(table, key, rng, ctx) for key, rng in RIDER_CONSTRAINTS.items()
                          if key in table}
    if "wish" in table:
        if Choice(WISH_KINDS).problem(table["wish"]) is not None:
            raise ctx.error("wish", f"{table['wish']!r}: must be one of {', '.join(WISH_KINDS)}")
        kw["wish"] = table["wish"]
    if "speed_profile" in table:
        prof = table["speed_profile"]
        if not isinstance(prof, dict) or set(prof) != {"times", "speed_kmh"} or \
                not isinstance(prof["times"], list) or not isinstance(prof["speed_kmh"], list) or \
                len(prof["times"]) != len(prof["speed_kmh"]):
            raise ctx.error("speed_profile", "expected a table {times = [s...], speed_kmh = [km/h...]} "
                                             "of equal lengths")
        try:
            kw["speed_profile"] = _profile(list(zip(prof["times"], prof["speed_kmh"], strict=True)))
        except ParameterError as exc:
            raise ctx.error("speed_profile", str(exc)) from None
    return RiderSettings(**kw)


def rider_settings(design: Any) -> RiderSettings:
    """A design's ``[rider]`` settings (the defaults if it has no such table, or no design)."""
    sec = None if design is None else design.section("rider")
    return sec if isinstance(sec, RiderSettings) else RiderSettings()


#: The field names, in order (for tables of settings).
FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in fields(RiderSettings))
