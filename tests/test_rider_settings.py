"""The ``[rider]`` table: defaults, parsing and bad input naming the key, the value and the range."""

from __future__ import annotations

import pytest

from segctrl.design import parse_design
from segctrl.errors import DesignError, ParameterError
from segctrl.rider import RiderSettings, rider_settings


def test_defaults_and_parsed_values() -> None:
    d = parse_design("[rider]\ndelay = 0.2\nspeed_profile = {times = [0, 5, 10], speed_kmh = [0, 10, 0]}\n")
    r = rider_settings(d)
    assert r.delay == 0.2 and r.gain == RiderSettings().gain
    assert r.speed_profile == ((0.0, 0.0), (5.0, 10.0), (10.0, 0.0))
    assert rider_settings(parse_design("")) == RiderSettings()
    assert r.to_dict()["speed_profile"] == [[0.0, 0.0], [5.0, 10.0], [10.0, 0.0]]


@pytest.mark.parametrize(("line", "words"), [
    ("delay = -0.1", ["delay", "-0.1", "[0, 1] s"]),
    ("delay = 2.0", ["delay", "2.0", "[0, 1] s"]),
    ("gain = -0.05", ["gain", "-0.05", "(0, 5]"]),
    ("lean_max = 0.8", ["lean_max", "0.8", "(0, 0.35] rad"]),
    ("top_speed_kmh = 200", ["top_speed_kmh", "200", "[-90, 90] km/h"]),
    ('wish = "fly"', ["wish", "fly", "profile, distance, stop"]),
    ("gian = 1", ["gian", "unknown key", "gain"]),
    ("speed_profile = {times = [0, 0], speed_kmh = [0, 1]}", ["speed_profile", "increasing"]),
])
def test_bad_rider_table(line: str, words: list[str]) -> None:
    with pytest.raises(DesignError) as err:
        parse_design(f"[rider]\n{line}\n", source="ride.toml")
    msg = str(err.value)
    assert msg.startswith("ride.toml: [rider]")
    for w in words:
        assert w in msg


def test_python_api_checks_too() -> None:
    with pytest.raises(ParameterError, match=r"rider delay = 1\.5 s"):
        RiderSettings(delay=1.5)
    assert RiderSettings().replace(delay=0.25).delay == 0.25


@pytest.mark.parametrize(("lag", "nm"), [(0.0, 0.0), (0.0, 0.1), (0.4, 0.0), (0.4, 0.1)])
def test_realization_matches_the_transfer_function(lag: float, nm: float) -> None:
    """The state-space lags with e' = s e reproduce K_p (T_L s + 1) / ((T_I s + 1)(T_N s + 1))."""
    import numpy as np

    from segctrl.rider.model import rider_dynamics, rider_response

    r = RiderSettings(gain=0.07, lead=0.6, lag=lag, neuromuscular=nm, delay=0.2)
    dyn = rider_dynamics(r)
    w = np.array([0.1, 1.0, 7.0])
    for wk, want in zip(w, rider_response(r, w, delay=False), strict=True):
        s = 1j * wk
        g = dyn.C @ np.linalg.solve(s * np.eye(dyn.order) - dyn.A, dyn.B) + dyn.D if dyn.order else dyn.D
        got = g[0, 0] + g[0, 1] * s  # the rate input is s times the error
        assert abs(got - want) < 1e-12 * abs(want)
    assert np.allclose(rider_response(r, w) / rider_response(r, w, delay=False), np.exp(-1j * w * 0.2))
