"""segctrl rider: the coupled rider-vehicle loop, linear (segctrl.rideability)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cli_support import run_main

from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design
from segctrl.linearization import design_linear_model
from segctrl.rideability import (
    REASONS,
    VehicleLoop,
    rideability,
    rider_delay_margin,
    rider_loop,
    spectral_radius,
    steady_lean,
    vehicle_loop,
)
from segctrl.rider.settings import RiderSettings

#: A quicker rider than the default (a pure gain with a lead): the ride design's coupled loop then loses
#: stability near half a second, at 3.8 rad/s, fast enough for a short simulation to tell.
QUICK = {"gain": 0.1, "lead": 0.5, "lag": 0.0, "neuromuscular": 0.1}


@pytest.fixture(scope="module")
def ride():
    return load_design("ride")


@pytest.fixture(scope="module")
def ride_vehicle(ride):
    return vehicle_loop(ride)


def simulate(design, rider: RiderSettings, tau: float, t_end: float = 30.0, sub: int = 10) -> tuple:
    """An independent linear time simulation of the coupled loop with the EXACT delay.

    The continuous plant integrated by RK4 at h = dt / sub; the design's controller form at dt, its command
    held; the rider's neuromuscular lag T_N l' = K (e + T_L e') - l written out (not segctrl's realization),
    perceiving the true speed and acceleration; its lean delayed by tau exactly (its history at every h,
    interpolated). Starts at 0.5 m/s with the rider wishing 0.
    """
    plant = design_linear_model(design)
    A, B = plant.A, plant.B
    form = controller_from_design(design).linear_form()
    K, TL, TN = rider.gain, rider.lead, rider.neuromuscular
    h = form.dt / sub
    n = round(t_end / h)
    hist = np.zeros(n + 2)
    s, lean, z, u = np.array([0.0, 0.5, 0.0, 0.0]), 0.0, np.zeros(form.n_states), np.zeros(2)

    def delayed(tq: float) -> float:
        if tq <= 0.0:
            return 0.0
        k = tq / h
        i = int(k)
        return hist[i] + (k - i) * (hist[i + 1] - hist[i])

    def rhs(t: float, s: np.ndarray, lean: float) -> tuple:
        ds = A @ s + B[:, 0] * u[0] + B[:, 1] * (u[1] + delayed(t - tau))
        return ds, (K * (-s[1] - TL * ds[1]) - lean) / TN

    v = np.zeros(n)
    for k in range(n):
        if k % sub == 0:
            w = np.concatenate((s, [0.0]))
            u = form.Cc @ z + form.Dc @ w
            z = form.Ac @ z + form.Bc @ w
        t = k * h
        hist[k] = hist[k + 1] = lean
        k1 = rhs(t, s, lean)
        k2 = rhs(t + h / 2, s + h / 2 * k1[0], lean + h / 2 * k1[1])
        k3 = rhs(t + h / 2, s + h / 2 * k2[0], lean + h / 2 * k2[1])
        k4 = rhs(t + h, s + h * k3[0], lean + h * k3[1])
        s = s + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        lean = lean + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        v[k] = s[1]
    return np.arange(n) * h, v


def test_the_delay_margin_agrees_with_a_time_simulation(ride, ride_vehicle) -> None:
    """20 % below the margin the ride settles, 20 % above it oscillates and grows (exact delay, RK4)."""
    rider = RiderSettings(**QUICK)
    margin = rider_delay_margin(ride_vehicle, rider)
    assert 0.3 < margin < 0.7
    growth = {}
    for factor in (0.8, 1.2):
        t, v = simulate(ride, rider, factor * margin)
        growth[factor] = np.max(np.abs(v[t > 25.0])) / np.max(np.abs(v[(t > 5.0) & (t < 10.0)]))
    assert growth[0.8] < 0.3 and growth[1.2] > 2.0


@pytest.mark.parametrize("name", ["lqg", "complementary"])
def test_on_sensors_the_margin_agrees_with_the_frequency_domain(name: str) -> None:
    """Through an estimator: the lifted loop's margin is the loop broken at the rider's lean, PM / crossover
    (the lean held at dt, the hold's dt/2 restored; no lift, no delayed ZOH), within 10 ms."""
    vehicle = vehicle_loop(load_design(name))
    rider = RiderSettings()
    loop = rider_loop(vehicle, rider.replace(delay=0.0))
    expected = math.radians(loop["phase_margin_deg"]) / loop["crossover_rad_s"]
    assert rider_delay_margin(vehicle, rider) == pytest.approx(expected, abs=0.01)


def test_the_semi_discretization_has_converged(ride_vehicle) -> None:
    """h = dt (coarse) and h = dt / 4 put the loss of stability at the same delay within a millisecond."""
    rider = RiderSettings(**QUICK)
    margin = rider_delay_margin(ride_vehicle, rider)
    assert spectral_radius(ride_vehicle, rider, margin - 1e-3, 4) < 1.0 < spectral_radius(ride_vehicle, rider,
                                                                                         margin + 1e-3, 4)
    assert spectral_radius(ride_vehicle, rider, margin - 1e-3, 1) < 1.0 < spectral_radius(ride_vehicle, rider,
                                                                                         margin + 1e-3, 1)


def test_the_smallest_loss_counts_not_a_later_regain() -> None:
    """A rod under a delayed PD: stable at 0, lost at the margin; the margin is the first loss."""
    rod = VehicleLoop(A=[[0.0, 1.0], [4.0, 0.0]], B=np.zeros((2, 0)), lean=[0.0, 1.0], speed=[1.0, 0.0], dt=0.01)
    rider = RiderSettings(gain=4.2, lead=2.83 / 4.2, lag=0.0, neuromuscular=0.0)
    m = rider_delay_margin(rod, rider)
    for tau in np.linspace(0.0, m - 0.01, 6):
        assert spectral_radius(rod, rider, float(tau)) < 1.0
    assert spectral_radius(rod, rider, m + 0.01) > 1.0


def test_the_feel_and_its_sign(ride_vehicle) -> None:
    """A forward lean gives forward speed v = beta / outer_kp; mirrored, the lean runs the wrong way."""
    gain, how = steady_lean(ride_vehicle)
    assert how == "speed" and gain == pytest.approx(1 / 0.03, rel=1e-6)
    mirrored = VehicleLoop(A=ride_vehicle.A, B=ride_vehicle.B, lean=-ride_vehicle.lean, speed=ride_vehicle.speed,
                           dt=ride_vehicle.dt, M=ride_vehicle.M, U=ride_vehicle.U,
                           lean_store=-ride_vehicle.lean_store, holds=ride_vehicle.holds)
    assert steady_lean(mirrored)[0] == pytest.approx(-1 / 0.03, rel=1e-6)


@pytest.mark.parametrize(("name", "how"), [("lqi_speed", "speed_hold"), ("pid_beta", "cancels")])
def test_vehicles_that_hold_against_the_lean_fight_the_rider(name: str, how: str) -> None:
    res = rideability(load_design(name))
    assert res.response == how and "fights_rider" in res.reasons and not res.rideable


def test_a_wish_beyond_the_lean_is_too_much_lean(ride) -> None:
    """60 km/h on the ride design needs 28.6 deg of lean, beyond the rider's 15 deg."""
    res = rideability(ride, RiderSettings(top_speed_kmh=60.0))
    assert res.reasons == ("too_much_lean",)
    assert res.lean_at_top_speed_deg == pytest.approx(60 * math.degrees(0.03) / 3.6)
    assert "28.6 deg" in res.explain("too_much_lean")


def test_a_stable_but_ringing_ride_is_rider_oscillation(ride) -> None:
    """The quick rider keeps the ride design stable up to 0.47 s, but at 0.25 s it rings (damping < 0.1)."""
    res = rideability(ride, RiderSettings(**QUICK))
    assert res.rider_delay_margin_s > 0.4 and all(d["stable"] for d in res.delays)
    assert res.reasons == ("rider_oscillation",) and "rings" in res.explain("rider_oscillation")


def test_the_lqg_oscillates_with_its_rider() -> None:
    """The accelerometer feels the lean: the LQG on its sensors and the rider couple, lost inside 0.10-0.25 s."""
    res = rideability(load_design("lqg"))
    assert "rider_oscillation" in res.reasons
    assert 0.1 < res.rider_delay_margin_s < 0.25
    lost = [d["delay_s"] for d in res.delays if not d["stable"]]
    assert lost and min(lost) > res.rider_delay_margin_s


def test_cli_json(capsys) -> None:
    r = run_main(capsys, "rider", "ride", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["rider"]["delay"] == 0.15 and rep["rider"]["top_speed_kmh"] == 18.0
    assert rep["rideable"] is True and rep["reasons"] == []
    assert rep["lean_per_speed_deg_per_kmh"] > 0
    assert set(rep["speed_step"]) == {"rise_time_s", "overshoot", "settling_time_s"}
    assert all(v is not None for v in rep["speed_step"].values())
    assert rep["rider_delay_margin_s"] is None or rep["rider_delay_margin_s"] > 0.5


def test_cli_options_and_text(capsys) -> None:
    r = run_main(capsys, "rider", "lqr", "--rider-delay", "0.2", "--rider-speed", "12")
    assert r.returncode == 0, r.stderr
    assert "delay 0.2 s" in r.stdout and "NOT RIDEABLE" in r.stdout
    assert "fights the rider" in r.stdout and "regulates its position" in r.stdout
    rep = json.loads(run_main(capsys, "rider", "lqr", "--json", "--rider-speed", "12").stdout)
    assert rep["rider"]["top_speed_kmh"] == 12.0 and "lean_per_speed_deg_per_kmh" not in rep
    assert rep["reasons"] == ["fights_rider"] and rep["explanations"]["fights_rider"]
    assert set(rep["reasons"]) <= set(REASONS)


def test_cli_a_wish_beyond_the_top_speed_is_legal_with_a_warning(capsys) -> None:
    r = run_main(capsys, "rider", "ride", "--rider-speed", "30", "--json")
    assert r.returncode == 0 and "warning:" in r.stderr and "30 km/h" in r.stderr and "speed_max" in r.stderr
    assert json.loads(r.stdout)["rider"]["top_speed_kmh"] == 30.0


def test_cli_no_linear_law(capsys) -> None:
    r = run_main(capsys, "rider", "mpc_linear")
    assert r.returncode == 2 and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1
    assert "no linear law" in r.stderr and "segctrl simulate mpc_linear --rider" in r.stderr


@pytest.mark.parametrize(("args", "words"), [
    (("--rider-delay", "-0.1"), ["--rider-delay", "-0.1", "[0, 1]"]),
    (("--rider-delay", "2"), ["--rider-delay", "2", "[0, 1]"]),
    (("--rider-speed", "120"), ["--rider-speed", "120", "[-90, 90]"]),
    (("--rider-speed", "fast"), ["--rider-speed", "fast"]),
])
def test_cli_bad_input_before_the_work(capsys, monkeypatch, args: tuple, words: list) -> None:
    import segctrl.rideability

    def boom(*_a, **_k):
        raise AssertionError("analysed before the options were checked")

    monkeypatch.setattr(segctrl.rideability, "rideability", boom)
    r = run_main(capsys, "rider", "ride", *args)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert all(w in r.stderr for w in words), r.stderr


def test_to_dict_of_a_design_without_a_linear_law() -> None:
    res = rideability(load_design("open_loop"))
    assert not res.linear and not res.rideable and res.reasons == ("no_linear_law",)
    assert res.to_dict()["reasons"] == ["no_linear_law"]
