"""``segctrl envelope``: JSON keys, the refusal of a position-holding design, bad input (exit 2), the figure."""

from __future__ import annotations

import json

import pytest

from tests.cli_support import run_main


def test_json_keys_thrust_balance(capsys):
    r = run_main(capsys, "envelope", "lqi_speed", "--no-push", "--speeds", "0,10,20,30", "--slopes", "0,10",
                 "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert {"grid", "headroom_N", "max_push_N", "nosedive_speed_kmh", "speed_limit_kmh"} <= d.keys()
    assert d["grid"] == {"speed_kmh": [0.0, 10.0, 20.0, 30.0], "slope_percent": [0.0, 10.0],
                         "rider_mass_kg": [51.5, 81.5, 111.5]}
    assert len(d["headroom_N"]) == 2 and len(d["headroom_N"][0]) == 3 and len(d["headroom_N"][0][0]) == 4
    assert len(d["nosedive_speed_kmh"]) == 2 and len(d["nosedive_speed_kmh"][0]) == 3
    assert 19 < d["nosedive_speed_kmh"][0][0] < 21


def test_design_mass_range(capsys):
    r = run_main(capsys, "envelope", "robust", "--no-push", "--json")
    if r.returncode == 2:  # robust.toml holds position: refused with the reason
        assert "cannot ride at speed" in r.stderr
    else:
        assert json.loads(r.stdout)["grid"]["rider_mass_kg"] == [41.5, 76.5, 111.5]


def test_text_and_plot(capsys, tmp_path):
    png = tmp_path / "env.png"  # the push search itself: tests/test_envelope.py
    r = run_main(capsys, "envelope", "pid_cascade", "--speeds", "0,16,24", "--slopes", "0,10", "--no-push",
                 "--plot", str(png))
    assert r.returncode == 0, r.stderr
    assert "nosedive" in r.stdout and "speed limit" in r.stdout
    assert png.stat().st_size > 1000


@pytest.mark.parametrize(("argv", "needle"), [
    (["lqr", "--no-push"], "cannot ride at speed"),
    (["lqi_speed", "--no-push", "--slopes", "150"], "slope_percent"),
    (["lqi_speed", "--no-push", "--speeds", "-5,3"], "speed_kmh"),
    (["lqi_speed", "--no-push", "--speeds", ","], "--speeds"),
    (["lqi_speed", "--no-push", "--sag", "1.5"], "battery_sag"),
    (["lqi_speed", "--no-push", "--plant", "ideal"], "--plant"),
])
def test_bad_input_one_line_exit_2(capsys, argv, needle):
    r = run_main(capsys, "envelope", *argv)
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
