"""``segctrl rider``: the coupled rider-vehicle loop of a design, linear: can a person ride it?"""

from __future__ import annotations

import argparse
import math
from typing import Any

from segctrl.cli.common import add_command, add_json_arg, design_from_args, emit_json

__all__ = ["register", "rider_option_type", "run"]


def rider_option_type(flag: str, key: str) -> Any:
    """argparse type of ``--rider-delay`` / ``--rider-speed``: the ``[rider]`` key's own range."""
    from segctrl.errors import SegctrlError
    from segctrl.rider.settings import RIDER_CONSTRAINTS

    def parse(text: str) -> float:
        try:
            return float(RIDER_CONSTRAINTS[key].parse(f"{flag} (rider {key})", text))
        except SegctrlError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse


def register(sub: Any) -> None:
    p = add_command(
        sub, "rider", design="required",
        help="rideability: the coupled rider-vehicle loop (delay margin, feel, speed step)",
        description="Close the design's linear loop (as segctrl design builds it, on its sensors and estimator "
                    "when it has them) with a rider who leans to ride: the human-operator model of the design's "
                    "[rider] table, perceiving the true speed error and its rate, with his delay. Reports the "
                    "smallest rider delay at which the coupled loop loses stability, the steady lean per km/h "
                    "(the feel), the coupled loop's answer to a wished speed step, and whether a person can ride "
                    "it (and why not). A controller without a linear law (the MPCs, an open loop) is ridden by "
                    "segctrl simulate DESIGN --rider.")
    p.add_argument("--rider-delay", type=rider_option_type("--rider-delay", "delay"), default=None, metavar="S",
                   help="the rider's delay (s), overriding [rider] delay")
    p.add_argument("--rider-speed", type=rider_option_type("--rider-speed", "top_speed_kmh"), default=None,
                   metavar="KMH", help="the rider's wished top speed (km/h), overriding [rider] top_speed_kmh")
    add_json_arg(p, run)


def _fmt(v: float | None, spec: str, unit: str = "") -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:{spec}}{unit}"


def _warn_beyond_speed_max(design: Any, rider: Any) -> None:
    """A wish beyond the design's top speed (``[scenario] speed_max``) is legal: that rider is who a speed
    limiter is for; said on stderr."""
    import sys

    from segctrl.rideability import wished_top_speed_kmh
    from segctrl.simulate.scenario import Scenario

    speed_max = design.section("scenario", Scenario()).speed_max
    wish = wished_top_speed_kmh(rider)
    if wish > 3.6 * speed_max + 1e-9:
        print(f"warning: the rider wishes {wish:g} km/h, beyond the design's top speed of {3.6 * speed_max:.4g} km/h "
              "([scenario] speed_max): analysed as wished (that rider is who a speed limiter is for)",
              file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from segctrl.errors import ParameterError
    from segctrl.rideability import MARGIN_SEARCH_S, rideability
    from segctrl.rider.settings import rider_settings

    design = design_from_args(args)
    rider = rider_settings(design)
    changes = {k: v for k, v in (("delay", args.rider_delay), ("top_speed_kmh", args.rider_speed)) if v is not None}
    if changes:
        rider = rider.replace(**changes)
    _warn_beyond_speed_max(design, rider)
    res = rideability(design, rider)
    if not res.linear:
        raise ParameterError(f"design {design.name}: the controller has no linear law to analyse with a rider "
                             f"(it optimizes at every sample, or feeds nothing back); ride it with segctrl simulate "
                             f"{args.design} --rider")
    rep = res.to_dict()
    if args.json:
        emit_json(rep)
        return 0
    r = res.rider
    print(f"design {res.design} with a rider (delay {r.delay:g} s, gain {r.gain:g} rad per m/s, lead {r.lead:g} s, "
          f"lag {r.lag:g} s, neuromuscular {r.neuromuscular:g} s; wish up to {r.top_speed_kmh:g} km/h): "
          + ("RIDEABLE" if res.rideable else "NOT RIDEABLE"))
    m = res.rider_delay_margin_s
    if m is None:
        print(f"  rider delay margin: the coupled loop stays stable for every rider delay up to {MARGIN_SEARCH_S:g} s")
    elif m == 0.0:
        print("  rider delay margin: none, the coupled loop is unstable even for a rider without delay")
    else:
        print(f"  rider delay margin: the coupled loop loses stability at a rider delay of {m:.3f} s")
    if res.lean_per_speed_deg_per_kmh is not None:
        print(f"  feel: {res.lean_per_speed_deg_per_kmh:.3g} deg of lean per km/h "
              f"({res.lean_at_top_speed_deg:.1f} deg held at {r.top_speed_kmh:g} km/h; lean_max "
              f"{math.degrees(r.lean_max):.1f} deg)")
    else:
        print("  feel: none, a held lean gives no steady speed")
    st = res.speed_step
    if st.get("rise_time_s") is not None or st.get("settling_time_s") is not None:
        print(f"  wished speed step: rise {_fmt(st['rise_time_s'], '.2f', ' s')}, overshoot "
              f"{_fmt(None if st['overshoot'] is None else 100 * st['overshoot'], '.0f', ' %')}, settles in "
              f"{_fmt(st['settling_time_s'], '.2f', ' s')}; steady speed {100 * (res.steady_speed_ratio or 0):.0f} % "
              "of the wish")
    if res.crossover_rad_s is not None:
        print(f"  loop at the rider's lean: crossover {res.crossover_rad_s:.3g} rad/s, phase margin "
              f"{_fmt(res.phase_margin_deg, '.0f', ' deg')}")
    print("  riders of " + ", ".join(f"{d['delay_s']:g} s: " + ("unstable" if not d["stable"] else
                                                              f"damping {_fmt(d['least_damping'], '.2f')}")
                                     for d in res.delays))
    for name in res.reasons:
        print(f"  not rideable ({name}): {res.explain(name)}")
    return 0
