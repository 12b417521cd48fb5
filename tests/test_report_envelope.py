"""The report's envelope section: the envelope figure of designs/ride_pushback.toml, its two rides with and
without pushback, and the nosedive Monte Carlo with Wilson intervals (built alone, as build_report runs it)."""

from __future__ import annotations

import json

import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.sections.envelope import GRID, MC_RUNS
from segctrl.robustness.metrics import wilson_interval

SECTION = ("Where balance runs out: the envelope and pushback", "segctrl.report.sections.envelope:envelope_section")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("envelope") / "r"
    opts = ReportOptions(samples=0, controllers=("lqr",), fast=True, svg=False, strict=True, workers=0)
    build_report(out_dir=out, options=opts, quiet=True, sections=[SECTION])
    return out, json.loads((out / "summary.json").read_text())["sections"]["envelope"]


def test_the_section_draws_the_envelope_and_the_two_rides(report):
    out, sec = report
    assert sec["status"] == "ok"
    for name in ("envelope.png", "envelope_rides.png"):
        assert (out / "figures" / name).stat().st_size > 10_000
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "Where balance runs out" in page and "nosedive" in page


def test_the_envelope_on_its_grid(report):
    env = report[1]["envelope"]
    assert env["design"] == "ride_pushback" and env["grid"] == GRID.to_dict()
    nose = env["nosedive_speed_kmh"]  # [slope][mass]: flat and 10 % uphill, 50/80/110 kg riders
    assert len(nose) == 2 and all(len(row) == 3 for row in nose)
    assert nose[0][0] > nose[0][1] > nose[0][2] > nose[1][0] > nose[1][1] > nose[1][2] > 0.0
    assert 19.0 < nose[0][1] < 21.0  # the report's transporter: the motor runs out near 20 km/h on the flat


def test_the_rides_and_the_nosedive_fractions(report):
    env = report[1]["envelope"]
    rides = env["rides"]
    assert rides["with_pushback"]["ok"] and not rides["with_pushback"]["tipped"]
    assert rides["without_pushback"]["nosedive"] and not rides["without_pushback"]["ok"]
    assert rides["with_pushback"]["max_speed_kmh"] < env["speed_limit_kmh"][0][0]
    mc = env["nosedive_montecarlo"]
    assert mc["runs"] == MC_RUNS
    for key in ("with_pushback", "without_pushback"):
        f = mc[key]
        assert f["wilson95"] == pytest.approx(list(wilson_interval(f["nosedives"], MC_RUNS)))
    assert mc["with_pushback"]["nosedives"] < mc["without_pushback"]["nosedives"]
    assert env["pushback"]["angle"] == 0.06
