"""Stepan's critical delay of a delayed PD on the inverted rod, through segctrl rider's delay-margin code.

The linearized rod theta'' = a theta - u(t - tau) under the PD u = kp theta + kd theta' is stabilizable
by some gains iff tau < tau_c = sqrt(2 / a) (Stepan, Retarded Dynamical Systems, 1989; Insperger &
Stepan 2011): the stable region of (kp, kd) shrinks to the point (a, sqrt(2 a)) as tau -> tau_c. The
rider model reduced to a delayed PD -- lags zero, gain K_p = kp, lead T_L = kd / kp -- perceives the
"speed" theta and its rate theta' (e = -theta: the wish is upright) and leans u; the rod is a
:class:`~segctrl.rideability.VehicleLoop` without a controller. The same
:func:`~segctrl.rideability.rider_delay_margin` and :func:`~segctrl.rideability.spectral_radius` that
``segctrl rider`` uses must reproduce the closed form, approach tau_c with gains near the collapse
point, and find no stabilizing gains just past it.

Also: designs/lqr.toml is found to fight the rider, designs/ride.toml to be rideable.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from segctrl.design import load_design
from segctrl.rideability import RIDER_DELAY_RANGE, VehicleLoop, rideability, rider_delay_margin, spectral_radius
from segctrl.rider.settings import RiderSettings

A_ROD = 4.0  # 1/s^2: theta'' = a theta (a rod of 3.7 m, a = 3 g / (2 L)); gains below the rider's gain limit
TAU_C = math.sqrt(2.0 / A_ROD)  # 0.707 s
ROD = VehicleLoop(A=[[0.0, 1.0], [A_ROD, 0.0]], B=np.zeros((2, 0)), lean=[0.0, 1.0], speed=[1.0, 0.0], dt=0.01)


def pd_rider(kp: float, kd: float, delay: float = 0.1) -> RiderSettings:
    """The rider model as a delayed PD: lags zero, the lead as the D term."""
    return RiderSettings(gain=kp, lead=kd / kp, lag=0.0, neuromuscular=0.0, delay=delay)


def closed_form_margin(kp: float, kd: float) -> float:
    """The smallest delay putting a root of s^2 - a + (kp + kd s) e^{-s tau} on the imaginary axis (kp > a)."""
    taus = []
    for w2 in np.roots([1.0, 2.0 * A_ROD - kd * kd, A_ROD * A_ROD - kp * kp]):
        if abs(w2.imag) < 1e-12 and w2.real > 0:
            w = math.sqrt(w2.real)
            taus.append((math.atan2(kd * w, kp) % (2.0 * math.pi)) / w)
    return min(taus)


@pytest.mark.parametrize(("kp", "kd"), [(4.2, 2.83), (4.8, 2.2), (4.04, 2.795)])
def test_the_delay_margin_is_the_closed_form(kp: float, kd: float) -> None:
    """The semi-discretized margin (h = 5 ms, the held lean's h/2 accounted) is the exact one within 0.5 ms."""
    assert rider_delay_margin(ROD, pd_rider(kp, kd), tol=1e-5) == pytest.approx(closed_form_margin(kp, kd), abs=5e-4)


def test_the_best_margin_over_gains_approaches_sqrt_2_over_a() -> None:
    """Gains nearer the collapse point (kp -> a, kd -> sqrt(2 a)) give margins approaching tau_c, never past it."""
    margins = [rider_delay_margin(ROD, pd_rider(A_ROD * (1 + eps), kd), tol=1e-4)
               for eps, kd in ((0.03, 2.793), (0.003, 2.806))]  # the best kd for each kp (closed form)
    assert margins[0] < margins[1] < TAU_C
    assert margins[1] > 0.94 * TAU_C  # the closed form: 0.951 tau_c at eps = 0.003


def test_some_gains_stabilize_below_tau_c_and_none_just_past() -> None:
    below = 0.9 * TAU_C
    assert spectral_radius(ROD, pd_rider(A_ROD * 1.01, 2.795), below) < 1.0
    past = 1.02 * TAU_C
    grid = [(A_ROD * (1 + e), kd) for e in (1e-3, 0.02, 0.2) for kd in (2.0, 2.6, 2.83, 3.3)]
    assert all(spectral_radius(ROD, pd_rider(kp, kd), past) >= 1.0 for kp, kd in grid)


def test_a_gain_below_a_does_not_balance() -> None:
    """kp < a: the rod falls whatever the delay (margin 0)."""
    assert rider_delay_margin(ROD, pd_rider(0.9 * A_ROD, 2.0)) == 0.0


@pytest.fixture(scope="module")
def ride_and_lqr() -> tuple:
    return rideability(load_design("ride")), rideability(load_design("lqr"))


def test_the_position_holding_lqr_fights_the_rider(ride_and_lqr: tuple) -> None:
    _, lqr = ride_and_lqr
    assert not lqr.rideable and "fights_rider" in lqr.reasons and lqr.response == "position"
    assert lqr.lean_per_speed_deg_per_kmh is None
    assert "lean_per_speed_deg_per_kmh" not in lqr.to_dict()


def test_the_ride_design_is_rideable_with_margin(ride_and_lqr: tuple) -> None:
    ride, _ = ride_and_lqr
    assert ride.rideable and ride.reasons == ()
    assert ride.rider_delay_margin_s is None or ride.rider_delay_margin_s > 2 * RIDER_DELAY_RANGE[1]
    assert all(d["stable"] and d["least_damping"] > 0.3 for d in ride.delays)
    # the feel: 1 / outer_kp (0.03 rad per m/s) in deg per km/h; 15-20 km/h within a held lean
    assert ride.lean_per_speed_deg_per_kmh == pytest.approx(math.degrees(0.03) / 3.6, rel=1e-6)
    assert 20.0 * ride.lean_per_speed_deg_per_kmh < math.degrees(ride.rider.lean_max)
