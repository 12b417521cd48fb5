"""The coupled loop's rider delay margin agrees with the nonlinear simulation.

The margin is computed by :func:`segctrl.rideability.rideability` (the linear coupled loop,
semi-discretized); the rides run on the nonlinear plant with the rider in the loop, as
``segctrl simulate ride --rider --rider-delay S --substep 0.002 --t-end 60`` runs them (the engine's
batch path, both riders in one call: a batch under riders is its runs one by one,
tests/test_rider_sim.py), with the rider's own limits (lean 0.26 rad, lean rate 1 rad/s).

The rider is quicker than the default one (a pure gain with a lead): on designs/ride.toml the default
rider's margin, about 0.97 s, lies near the 1-s bound of a human delay, where a 20 % margin above it is
no rider at all; this one's is a few tenths of a second.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from segctrl.design import load_design
from segctrl.estimation.settings import loop_from_design
from segctrl.rideability import rideability
from segctrl.rider.settings import RiderSettings
from segctrl.simulate.closedloop import simulate_batch
from segctrl.simulate.scenario import Scenario, rider_scenario

#: A quick rider (a pure gain with a lead), wishing 2 m/s (7.2 km/h) from 1 s on, held.
QUICK = RiderSettings(gain=0.1, lead=0.5, lag=0.0, neuromuscular=0.1, speed_profile=((0.0, 0.0), (1.0, 7.2)))
WISH = 2.0  # m/s
T_END = 60.0  # s
WINDOW = 10.0  # s: the speed's peak-to-peak is taken over windows of this length
FACTORS = (0.8, 1.2)


@pytest.fixture(scope="module")
def rides() -> dict:
    design = load_design("ride")
    margin = rideability(design, QUICK).rider_delay_margin_s
    assert margin is not None
    scenarios = [rider_scenario(design.section("scenario") or Scenario(), QUICK.replace(delay=f * margin),
                                t_end=T_END) for f in FACTORS]
    batch = simulate_batch(loop_from_design(design, None), design.params, scenarios, keep_trajectories=True,
                           substep=0.002)
    out: dict = {"margin": margin}
    for i, f in enumerate(FACTORS):
        run = batch.run(i)
        t, v = run.t, run.states[:, 1]
        ptp = [float(np.ptp(v[(t >= a) & (t < a + WINDOW)])) for a in np.arange(0.0, T_END, WINDOW)]
        out[f] = {"run": run, "ptp": ptp, "tipped": bool(run.metrics["tipped"]), "failed": run.summary()["failed"]}
    return out


def test_the_margin_is_a_few_tenths_of_a_second(rides) -> None:
    assert 0.3 < rides["margin"] < 0.7  # 0.468 s


def test_twenty_percent_below_the_margin_the_ride_settles(rides) -> None:
    """At 0.8x the margin the ringing decays window by window to under 2 % of the wish."""
    below = rides[0.8]
    ptp = below["ptp"]
    assert not below["tipped"]
    assert all(b < 0.6 * a for a, b in itertools.pairwise(ptp[1:]))  # decaying (by ~2.7x per 10 s)
    assert ptp[-1] < 0.02 * WISH
    assert "speed_tracking" not in below["failed"]  # he gets the speed he leans for


def test_twenty_percent_above_the_margin_the_ride_oscillates_or_tips(rides) -> None:
    """At 1.2x the margin the oscillation grows until the rider's lean saturates: a limit cycle of metres
    per second, not decaying (or the vehicle tips)."""
    above = rides[1.2]
    if above["tipped"]:
        return
    ptp = above["ptp"]
    assert ptp[-1] > 0.25 * WISH and ptp[-1] > 0.8 * ptp[-2]  # as large at the end as before it
    assert np.max(np.abs(above["run"].lean)) == pytest.approx(QUICK.lean_max)  # the lean at its limit
    assert "speed_tracking" in above["failed"]
