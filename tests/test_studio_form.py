"""The studio's form is generated from the settings' declarations; its legends stay off the data."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("bokeh", reason="the studio extra is not installed: pip install 'segctrl[studio]'")

from bokeh.document import Document
from bokeh.models import Checkbox, Legend, Select, Spinner, TextInput

from segctrl.controllers.common import INPUT_SETS
from segctrl.controllers.input_limits import LIMIT_CONSTRAINTS
from segctrl.params import PARAMETER_CONSTRAINTS
from segctrl.studio.app import StudioPage, setting_constraint
from segctrl.studio.model import StudioSession
from segctrl.validation import Choice, Flag, Interval


@pytest.fixture(params=["lqr", "pid_beta", "mpc_linear", "lqg"])
def page(request):
    p = StudioPage(Document(), lambda: StudioSession(request.param))
    yield p
    p.close()


def test_each_declared_setting_gets_the_control_its_declaration_implies(page):
    seen = set()
    for st in page.session.settings():
        w = page.inputs[st.name]
        c = setting_constraint(page.session, st.name)
        if isinstance(c, Flag):
            assert isinstance(w, Checkbox), st.name
        elif isinstance(c, Choice):
            assert isinstance(w, Select) and w.options == list(c.options) and w.value in c.options, st.name
        elif isinstance(c, Interval) and c.finite:
            assert isinstance(w, Spinner), st.name
            assert w.low == (c.low if math.isfinite(c.low) else None), st.name
            assert w.high == (c.high if math.isfinite(c.high) else None), st.name
            assert c.describe() in w.title and (not c.unit or c.unit in w.title), (st.name, w.title)
            assert w.mode == ("int" if c.integer else "float")
        else:
            assert isinstance(w, TextInput), st.name
        seen.add(type(w).__name__)
    assert {"Spinner", "Select", "TextInput"} <= seen


def test_the_lqr_form_shows_a_dropdown_a_checkbox_and_bounded_spinners():
    page = StudioPage(Document(), lambda: StudioSession("lqr"))
    try:
        inputs = page.inputs
        assert isinstance(inputs["controller.inputs"], Select)
        assert inputs["controller.inputs"].value == "F_T" and inputs["controller.inputs"].options == list(INPUT_SETS)
        assert isinstance(inputs["controller.discrete"], Checkbox) and inputs["controller.discrete"].active is True
        beta = inputs["controller.beta"]
        assert isinstance(beta, Spinner) and (beta.low, beta.high) == (-0.5, 0.5) and "(rad)" in beta.title
        dt = inputs["controller.dt"]
        assert (dt.low, dt.high, dt.value) == (0.0, 1.0, 0.01) and "(s)" in dt.title
        mass = inputs["transporter.rider_mass"]
        c = PARAMETER_CONSTRAINTS["rider_mass"]
        assert isinstance(mass, Spinner) and (mass.low, mass.high) == (c.low, c.high) and mass.value == 51.5
        thrust = inputs["controller.limits.thrust_max"]
        assert isinstance(thrust, Spinner) and thrust.low == 0.0 and thrust.value == 400.0 and "N" in thrust.title
        assert LIMIT_CONSTRAINTS["thrust_rate_max"].finite is False
        assert isinstance(inputs["controller.limits.thrust_rate_max"], TextInput)   # inf (none) is a value
        assert isinstance(inputs["scenario.delay_steps"], Spinner) and inputs["scenario.delay_steps"].mode == "int"
        assert isinstance(inputs["controller.max_input"], TextInput)
    finally:
        page.close()


def test_the_estimator_and_sensor_settings_get_controls_from_their_declarations():
    """The sensing settings are declared like the controllers': a dropdown, spinners with bounds, a checkbox."""
    page = StudioPage(Document(), lambda: StudioSession("lqg"))
    try:
        inputs = page.inputs
        form = inputs["estimator.form"]
        assert isinstance(form, Select) and form.options == ["current", "predictor"] and form.value == "current"
        noise = inputs["estimator.force_noise"]
        assert isinstance(noise, Spinner) and noise.low == 0.0 and noise.high == 1e6 and "(N)" in noise.title
        counts = inputs["sensors.encoder.counts_per_rev"]
        assert isinstance(counts, Spinner) and counts.mode == "int" and counts.low == 1 and counts.value == 90
        bias = inputs["sensors.gyro.bias"]
        assert isinstance(bias, Spinner) and (bias.low, bias.high) == (-1.0, 1.0)
        assert isinstance(inputs["estimator.channels"], TextInput)
    finally:
        page.close()
    page = StudioPage(Document(), lambda: StudioSession("complementary"))
    try:
        assert isinstance(page.inputs["estimator.compensate"], Checkbox)
        assert page.inputs["estimator.compensate"].active is True
    finally:
        page.close()


def test_the_controls_change_the_design_as_typed_text_would():
    session = StudioSession("lqr")
    page = StudioPage(Document(), lambda: session)
    try:
        page.pool.submit(lambda: None).result(60)
        page.inputs["controller.discrete"].active = False
        page.pool.submit(lambda: None).result(120)
        assert session.doc["controller"]["discrete"] is False
        page.inputs["controller.limits.thrust_max"].value = 300.0
        page.pool.submit(lambda: None).result(120)
        assert session.doc["controller"]["limits"]["thrust_max"] == 300.0
        page.inputs["scenario.delay_steps"].value = 2
        page.pool.submit(lambda: None).result(120)
        assert session.doc["scenario"]["delay_steps"] == 2
    finally:
        page.close()


def test_a_refused_control_value_gets_the_message_of_the_design_check():
    """The spinner's bound 0 itself is excluded: the session refuses it with the limits' one message."""
    session = StudioSession("lqr")
    error = session.set("controller.limits.thrust_max", "0.0")
    assert error is not None and error.endswith(LIMIT_CONSTRAINTS["thrust_max"].message("limits.thrust_max", 0.0))
    assert "limits" not in session.doc["controller"] or session.doc["controller"]["limits"].get("thrust_max") != 0.0


@pytest.mark.parametrize("name", ["poles", "bode_mag"])
def test_legends_stand_beside_the_plot_area_not_over_the_data(name):
    page = StudioPage(Document(), lambda: StudioSession("lqr"))
    try:
        fig = page.layout.select_one({"name": name})
        assert not [r for r in fig.center if isinstance(r, Legend)]
        legends = [r for r in fig.right if isinstance(r, Legend)]
        assert len(legends) == 1 and len(legends[0].items) >= 5
    finally:
        page.close()
