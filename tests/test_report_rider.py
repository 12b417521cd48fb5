"""The report's "With a rider" section: each controller judged with its rider, the rideable reference
added, its figures, its ride, and the recommendation's sentence on who a person could ride."""

from __future__ import annotations

import html
import json

import numpy as np
import pytest

import segctrl.report.sections.rider as rider_module
from segctrl.design import load_design
from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS
from segctrl.rideability import rider_delay_margin, vehicle_loop
from segctrl.rider.settings import RiderSettings

RIDER = [s for s in SECTIONS if s[1].endswith(":rider_section")]
KEEP = ("rider_section", "recommendation_section")
FIGURES = ("rider_speed_step.png", "rider_region.png", "rider_ride.png")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("rider") / "r"
    opts = ReportOptions(samples=0, controllers=("lqr",), fast=True, svg=False, strict=True, workers=0)
    build_report(out_dir=out, options=opts, quiet=True, sections=[s for s in SECTIONS if s[1].endswith(KEEP)])
    return out, json.loads((out / "summary.json").read_text())


def test_the_section_is_registered_after_the_recovery():
    titles = [t for t, _ in SECTIONS]
    assert RIDER and RIDER[0][0] == "With a rider"
    assert titles.index("With a rider") == titles.index("Recovery from a tilt and a push") + 1


def test_each_controller_is_judged_and_the_rideable_reference_is_added(report):
    out, s = report
    sec = s["sections"]["rider"]
    assert sec["status"] == "ok"
    lqr, ride = sec["controllers"]["lqr"], sec["controllers"]["ride"]
    assert not lqr["rideable"] and lqr["reasons"] == ["fights_rider"]
    assert ride["rideable"] and ride["reasons"] == [] and ride["rider_delay_margin_s"] > 0.25
    assert ride["lean_per_speed_deg_per_kmh"] == pytest.approx(np.degrees(0.03) / 3.6, rel=1e-6)
    assert sec["reference"] == {"design": "ride", "added": True, "rideable": True}
    assert sec["rideable"] == []  # of the report's own controllers: the LQR fights the rider
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "With a rider" in page and "ride.toml (the rideable reference, added by this section)" in page
    assert "fights the rider" in page and "regulates its position" in page


def test_the_picture_files_exist(report):
    out, s = report
    for name in FIGURES:
        data = (out / "figures" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
    steps = s["sections"]["rider"]["speed_steps"]["ride.toml"]
    assert list(steps) == ["0.1", "0.15", "0.25"]
    assert steps["0.1"]["overshoot"] < steps["0.25"]["overshoot"]  # a slower rider rings more


def test_the_region_agrees_with_the_margin(report):
    """Each gain's row is lost from the first delay past that gain's rider delay margin on, never before."""
    region = report[1]["sections"]["rider"]["region"]["ride.toml"]
    delays, gains, classes = np.array(region["delays"]), np.array(region["gains"]), np.array(region["classes"])
    vehicle = vehicle_loop(load_design("ride"))
    base = RiderSettings(top_speed_kmh=18.0)
    for i in (4, 6, 8):  # gains 0.4 (the rider's), 0.8, 1.6 rad per m/s
        m = rider_delay_margin(vehicle, base.replace(gain=float(gains[i])))
        lost = classes[i] == 0
        assert not lost[delays < (m if m is not None else np.inf) - 0.005].any()
        assert lost[delays > (m if m is not None else np.inf) + 0.005].all()
    assert classes[4][list(delays).index(0.15)] == 2  # the rider himself: stable and damped


def test_the_ride_of_the_reference(report):
    ride = report[1]["sections"]["rider"]["ride"]
    assert ride["design"] == "ride" and ride["ok"] and not ride["tipped"]
    assert 15.0 < 3.6 * ride["max_speed"] < 18.0  # toward his 18 km/h
    assert ride["max_lean_rad"] < ride["lean_max_rad"]


def test_the_recommendation_says_who_a_person_could_ride(report):
    out, s = report
    verdict = s["sections"]["recommendation"]["verdict"]
    said = [v for v in verdict if v.startswith("With a rider in the loop")]
    assert len(said) == 1
    assert "none of this report's controllers" in said[0] and "LQR [F_T] (fights the rider)" in said[0]
    assert "ride.toml is rideable" in said[0]
    assert html.escape(said[0]) in (out / "index.html").read_text(encoding="utf-8")


def test_a_report_of_the_ride_design_names_it_rideable_and_adds_no_reference(tmp_path, monkeypatch):
    def short_ride(design):  # the ride itself is checked above; here only whose it is
        t = np.linspace(0.0, 1.0, 11)
        return {"summary": {"ok": True, "failed": [], "tipped": False, "max_speed": 1.0, "speed_tracking_rms": 0.1,
                            "final_x": 0.5, "peak_thrust": 10.0, "settled": True, "t_end": 1.0,
                            "rider": RiderSettings().to_dict(), "substep_s": 0.005, "speed_cap_m_s": 5.5,
                            "max_lean_rad": 0.01, "lean_max_rad": 0.26, "thrust_max_n": 400.0},
                "traces": {"t": t, "wish": t, "speed": t, "lean": 0.01 * t, "thrust": t}, "design": design.name}

    monkeypatch.setattr(rider_module, "ride", short_ride)
    opts = ReportOptions(samples=0, fast=True, svg=False, strict=True, workers=0)
    build_report([load_design("ride")], out_dir=tmp_path / "r", options=opts, quiet=True, sections=RIDER)
    sec = json.loads((tmp_path / "r" / "summary.json").read_text())["sections"]["rider"]
    assert sec["reference"]["added"] is False and sec["rideable"] == ["ride"]
    assert set(sec["controllers"]) == {"open_loop", "ride"}
    assert not sec["controllers"]["open_loop"]["linear"]
    assert sec["ride"]["design"] == "ride"


def test_without_the_shipped_reference_the_rest_still_renders(tmp_path, monkeypatch):
    monkeypatch.setattr(rider_module, "designs_dir", lambda: tmp_path)  # a folder without ride.toml
    opts = ReportOptions(samples=0, controllers=("lqr",), fast=True, svg=False, strict=True, workers=0)
    build_report(out_dir=tmp_path / "r", options=opts, quiet=True, sections=RIDER)
    sec = json.loads((tmp_path / "r" / "summary.json").read_text())["sections"]["rider"]
    assert sec["status"] == "partial" and "ride.toml is missing" in sec["not_available"]["reference"]
    assert set(sec["controllers"]) == {"lqr"}
    assert "turns a held lean into speed" in sec["not_available"]["The coupled loop's speed step"]


def test_the_plot_functions_follow_the_ax_convention(tmp_path):
    from segctrl.plotting.rider import plot_ride, plot_rideability_region, plot_rider_steps
    from segctrl.plotting.style import new_figure

    t = np.linspace(0.0, 2.0, 21)
    _, ax = new_figure(figsize=(3, 2))
    assert plot_rider_steps({"a": {0.1: {"t": t, "speed": t, "lean": t}}}, ax=ax) is ax
    assert plot_rideability_region([0.1, 0.2], [0.2, 0.4], {"a": [[2, 1], [1, 0]]}, ax=ax) is ax
    assert plot_ride(t, t, t, t, t, ax=ax) is ax
    path = tmp_path / "ride.png"
    plot_ride(t, t, t, 0.01 * t, t, lean_max=0.26, thrust_max=400.0, path=str(path))
    assert path.read_bytes()[:4] == b"\x89PNG"
