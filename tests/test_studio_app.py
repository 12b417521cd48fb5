"""The studio's page object without a browser: the page thread never waits for a computation."""

from __future__ import annotations

import html
import threading

import pytest

pytest.importorskip("bokeh", reason="the studio extra is not installed: pip install 'segctrl[studio]'")

from bokeh.document import Document

from segctrl.studio.app import StudioPage, css_class
from segctrl.studio.model import StudioSession


def test_a_change_returns_at_once_while_the_worker_computes():
    release, started, finished = threading.Event(), threading.Event(), threading.Event()
    session = StudioSession("lqr")
    real_set = session.set

    def slow_set(name, text):
        started.set()
        release.wait(10)
        try:
            return real_set(name, text)
        finally:
            finished.set()

    session.set = slow_set
    page = StudioPage(Document(), lambda: session)
    try:
        page._on_value("controller.max_input", "value", "[100.0]", "[50.0]")   # the widget's callback
        assert started.wait(30)              # the change is being applied on the worker thread ...
        assert not finished.is_set()         # ... and the callback has returned before it finished
        assert "recomputing" in page.status.text
        release.set()
        page.pool.submit(lambda: None).result(60)       # the worker finishes the change
        assert session.doc["controller"]["max_input"] == [50.0]
    finally:
        release.set()
        page.close()


def test_every_setting_has_a_control_with_its_unit_and_an_error_slot():
    page = StudioPage(Document(), lambda: StudioSession("pid_beta"))
    try:
        names = [s.name for s in page.session.settings()]
        assert list(page.inputs) == names and list(page.errors) == names
        w = page.inputs["transporter.rider_mass"]
        assert w.value == 51.5 and "kg" in w.description and "kg" in w.title and css_class(w.name) in w.css_classes
    finally:
        page.close()


def _limit_spans(fig):
    return {r.name: r.location for r in fig.center if (r.name or "").startswith("limit:") and r.visible}


@pytest.mark.parametrize(("design", "changes"), [("lqr", {}), ("lqr", {"controller.limits.thrust_max": "150.0"}),
                                                 ("pid_beta", {})])
def test_the_actuator_limits_are_drawn_inside_every_response_plot(design, changes):
    """Whatever the data's range (the LQR's push needs far less than 400 N; the PID on beta uses
    no thrust at all), each response plot's y-range holds both limit lines and the data."""
    from segctrl.studio.model import responses

    session = StudioSession(design)
    assert session.set_many(changes) is None
    page = StudioPage(Document(), lambda: session)
    try:
        page.pool.submit(lambda: None).result(60)
        resp = responses(session.design, session.loop)
        page._show_responses(resp)
        lim = resp["limits"]
        assert len(page.limited_figures) == 2 * len(resp["runs"])
        for fig, key, name, columns in page.limited_figures:
            spans = _limit_spans(fig)
            assert sorted(spans.values()) == [-lim[key], lim[key]], (name, key, spans)
            lo, hi = fig.y_range.start, fig.y_range.end
            assert lo < -lim[key] and lim[key] < hi, (name, key, lo, hi)
            data = [v for src in (f"run_{name}", f"baseline_run_{name}") for c in columns
                    for v in page.src[src].data[c] if v == v]          # the run and its baseline, NaN dropped
            assert data and lo <= min(data) and max(data) <= hi
    finally:
        page.close()


def test_limit_range_holds_data_and_limits():
    from segctrl.studio.app import limit_range

    assert limit_range([0.0, 10.0], 400.0, pad=0.0) == (-400.0, 400.0)
    assert limit_range([-900.0, 10.0], 400.0, pad=0.0) == (-900.0, 400.0)
    assert limit_range([1.0, 2.0], float("inf"), pad=0.0) == (1.0, 2.0)
    assert limit_range([float("nan")], 0.35, pad=0.1) == pytest.approx((-0.35 - 0.07, 0.35 + 0.07))


def test_the_estimator_switch_shows_its_settings_and_the_loop_on_sensors(capsys):
    import json

    from segctrl.cli import main
    from segctrl.estimation.registry import ESTIMATOR_TYPES
    from segctrl.studio.model import recompute

    session = StudioSession("lqr")
    page = StudioPage(Document(), lambda: session)
    try:
        assert page.estimator_select.options == list(ESTIMATOR_TYPES) and page.estimator_select.value == "none"
        page.pool.submit(lambda: None).result(60)
        page._show_output_feedback(None)
        assert "states are fed back" in page.of_margins.text
        page._submit_estimator("kalman")
        page.pool.submit(lambda: None).result(120)
        assert session.estimator_type == "kalman"
        page._show_error("estimator.type", None)           # what the page thread runs next
        assert {"estimator.force_noise", "sensors.gyro.bias"} <= set(page.inputs)
        assert "rad/s" in page.inputs["sensors.gyro.bias"].description
        views, resp = recompute(session.design, session.controller, session.loop)
        page._show_output_feedback(views["output_feedback"])
        page._show_responses(resp)
        assert main(["design", "lqr", "--estimator", "kalman", "--json"]) == 0
        rep = json.loads(capsys.readouterr().out)
        of = rep["output_feedback"]
        assert rep["warnings"]  # below the margin floor: the page shows segctrl design's words
        for w in rep["warnings"]:
            assert f"warning: {html.escape(w)}" in page.of_margins.text
        m = of["margins"]["F_T"]
        for cell in (f"{m['gain_margin_lower_db']:+.4g}", f"{m['phase_margin_deg']:.4g}",
                     f"{m['disk_margin']['alpha']:.4g}", f"{m['delay_margin_s']:.4g}"):
            assert f"<td>{cell}</td>" in page.of_margins.text
        assert len(page.src["of_poles_source"].data["z_re"]) == len(of["closed_loop_poles"])
        assert "pitch error RMS" in page.verdicts["tilt"].text
        hat = page.src["run_tilt"].data["theta_hat"]
        assert len(hat) == len(page.src["run_tilt"].data["t"]) and all(v == v for v in hat[:10])
        # a bad estimator type is refused next to the switch; the design stays
        page._submit_estimator("kalmann")
        page.pool.submit(lambda: None).result(60)
        assert session.estimator_type == "kalman"
    finally:
        page.close()
