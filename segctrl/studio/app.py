"""The studio's page: a Bokeh server app over :class:`~segctrl.studio.model.StudioSession`.

Bokeh serves its own JavaScript and CSS from the server (resources mode "server"), so the
page works with no internet access. Every browser tab has its own session. The page never
waits for a computation: a change is checked and recomputed on a worker thread and the
views are updated when the result arrives (a newer change makes an older result stale);
the quick Monte Carlo runs on a second worker once the user pauses; the report is a child
process whose progress the page polls.

Notebook: :func:`segctrl.studio.jupyter.notebook` shows the same app in a Jupyter output cell (Bokeh
starts a server in the kernel, on the loopback interface).
"""

from __future__ import annotations

import html
import math
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from segctrl.controllers.common import COMMON_CONSTRAINTS
from segctrl.controllers.input_limits import LIMIT_CONSTRAINTS
from segctrl.controllers.mpc_settings import MPCSettings
from segctrl.controllers.registry import CONTROLLER_TYPES, controller_class
from segctrl.errors import SegctrlError
from segctrl.estimation.registry import ESTIMATOR_TYPES, estimator_class
from segctrl.params import PARAMETER_CONSTRAINTS
from segctrl.sensors.model import SensorSet
from segctrl.simulate.scenario import SCENARIO_CONSTRAINTS
from segctrl.studio.jobs import ReportJob
from segctrl.studio.model import (
    RESPONSE_SCENARIOS,
    Setting,
    StudioSession,
    compare,
    linear_views,
    quick_montecarlo,
    recompute,
    responses,
)
from segctrl.studio.sensing import sensor_constraint, uses_sensors
from segctrl.validation import Choice, Flag, Interval, is_number

__all__ = ["StudioPage", "current_value", "limit_range", "setting_constraint", "setting_widget", "studio_app"]

#: Pause after the last change before the quick Monte Carlo starts (ms).
MC_PAUSE_MS = 700
INPUT_COLORS = {"F_T": "#1f77b4", "beta": "#d62728"}
#: The columns of a response's data source (``theta_hat``: the estimate, NaN on the states).
RUN_COLUMNS = ("t", "theta", "beta", "F_T", "x_dot", "reference", "theta_hat")
#: Margin of the response plots' y-range beyond the data and the actuator limits (fraction of the span).
RANGE_PAD = 0.05


def _fmt(v: Any, spec: str = ".4g", unit: str = "") -> str:
    """A number as ``segctrl design`` prints it (4 significant digits), inf as inf, None as -."""
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
    if isinstance(v, (int, float)):
        return f"{v:{spec}}{unit}"
    return html.escape(str(v))


def css_class(name: str) -> str:
    """The CSS class of a widget's host element: ``studio-`` and its name, dots and colons as dashes
    (Bokeh draws each widget in a shadow root under that host)."""
    return "studio-" + name.replace(".", "-").replace(":", "-")


def _warnings_html(warnings: list[str]) -> str:
    """``segctrl design``'s margin-floor warnings (DesignAnalysis.warnings), one line each."""
    return "".join(f"<div class='margin-warning'>warning: {html.escape(w)}</div>" for w in warnings)


def _margins_table(per_input: dict[str, Any]) -> str:
    """A table of margins per plant input (the MarginsResult dicts), formatted as ``segctrl design`` prints."""
    rows = ["<tr><th>at</th><th>GM (dB)</th><th>down</th><th>up</th><th>PM (deg)</th><th>disk alpha</th>"
            "<th>disk GM (+-dB)</th><th>disk PM (+-deg)</th><th>delay (s)</th></tr>"]
    for name, mm in per_input.items():
        d = mm["disk_margin"]
        cells = [_fmt(mm["gain_margin_db"]), _fmt(mm["gain_margin_lower_db"], "+.4g"),
                 _fmt(mm["gain_margin_upper_db"], "+.4g"), _fmt(mm["phase_margin_deg"]), _fmt(d["alpha"]),
                 _fmt(d["gain_margin_db"]), _fmt(d["phase_margin_deg"]), _fmt(mm["delay_margin_s"])]
        rows.append(f"<tr class='margins-{name}'><td>{name}</td>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return "<table border='1' style='border-collapse:collapse'>" + "".join(rows) + "</table>"


def limit_range(values: Sequence[float], limit: float, pad: float = RANGE_PAD) -> tuple[float, float]:
    """A y-range (start, end) holding the finite ``values`` and, when finite, the actuator limit
    lines at +-``limit``, with ``pad`` of the span beyond both ends."""
    finite = [float(v) for v in values if math.isfinite(v)]
    lo = min(finite, default=0.0)
    hi = max(finite, default=0.0)
    if math.isfinite(limit):
        lo, hi = min(lo, -abs(limit)), max(hi, abs(limit))
    span = hi - lo if hi > lo else max(1.0, abs(hi))
    return lo - pad * span, hi + pad * span


def outside_legend(fig: Any, items: Sequence[tuple[str, Any]]) -> Any:
    """A legend of ``(label, renderer)`` items beside the plot area (right), never over the data.

    Clicking an item hides its curve.
    """
    from bokeh.models import Legend, LegendItem

    legend = Legend(items=[LegendItem(label=label, renderers=[r]) for label, r in items], location="top_left",
                    click_policy="hide", name="legend")
    fig.add_layout(legend, "right")
    return legend


def setting_constraint(session: StudioSession, name: str) -> Any:
    """The declared constraint of a form setting (``table.key``), or None (arrays, free text).

    The same declarations the Python and design-file checks use: a controller type's
    ``CONSTRAINTS`` (and the common ``dt``), :data:`~segctrl.controllers.base.LIMIT_CONSTRAINTS`,
    the transporter's :data:`~segctrl.params.PARAMETER_CONSTRAINTS`, the scenario's
    :data:`~segctrl.simulate.scenario.SCENARIO_CONSTRAINTS`, the estimator type's ``CONSTRAINTS``
    and the sensor dataclasses' ``CONSTRAINTS``.
    """
    table, _, key = name.partition(".")
    if table == "controller":
        if key.startswith("limits."):
            return LIMIT_CONSTRAINTS.get(key.removeprefix("limits."))
        return {**COMMON_CONSTRAINTS, **controller_class(session.controller_type).CONSTRAINTS}.get(key)
    if table == "transporter":
        return PARAMETER_CONSTRAINTS.get(key)
    if table == "scenario":
        return SCENARIO_CONSTRAINTS.get(key)
    if table == "estimator" and session.estimator_type != "none":
        return estimator_class(session.estimator_type).CONSTRAINTS.get(key)
    if table == "sensors":
        return sensor_constraint(key)
    return None


def current_value(session: StudioSession, name: str) -> Any:
    """The value the current design runs with (its default when the file leaves it out), or None."""
    table, _, key = name.partition(".")
    if table == "estimator" and uses_sensors(session.loop):
        return session.loop.estimator.get_params().get(key)
    if table == "sensors":
        part, _, field = key.partition(".")
        sensors = session.design.section("sensors") or SensorSet()
        return getattr(getattr(sensors, part), field, None)
    if table != "controller":
        return None
    ctrl = session.controller
    if key.startswith("limits."):
        return getattr(ctrl.limits, key.removeprefix("limits."), None)
    value = ctrl.get_params().get(key)
    settings = vars(ctrl).get("settings")
    if value is None and isinstance(settings, MPCSettings):
        value = getattr(settings, key, None)
    return value


def _number_text(value: Any, integer: bool) -> str:
    if value is None or (isinstance(value, str) and not value.strip()):
        return ""
    v = float(value)
    return str(int(v)) if integer and v.is_integer() else repr(v)


def _label(key: str, unit: str = "") -> str:
    return f"{key} ({unit})" if unit and unit != "-" else key


def setting_widget(st: Setting, constraint: Any, current: Any = None) -> tuple[Any, str, Callable[[Any], str]]:
    """The form control of one setting, from its declared constraint.

    A bounded or unbounded number (an :class:`~segctrl.validation.Interval`) gets a spinner
    with its finite bounds, unit and range in the title; a choice a dropdown; a boolean a
    checkbox; anything else (arrays, poles, paths, a limit that may be ``inf``) a text box of
    design-file text.

    Returns
    -------
    widget : bokeh widget
    attr : str
        Its property that holds the value (``"value"`` or ``"active"``).
    to_text : callable
        Converts that property's value to design-file text ("" for the default).
    """
    from bokeh.models import Checkbox, Select, Spinner, TextInput

    key = st.name.split(".", 1)[1]
    css = [css_class(st.name)]
    given = _parse_text(st.value)
    if isinstance(constraint, Flag):
        active = given if isinstance(given, bool) else bool(current)
        w = Checkbox(label=key, active=active, name=st.name, css_classes=css, width=330)
        return w, "active", lambda v: "true" if v else "false"
    if isinstance(constraint, Choice):
        value = given if isinstance(given, str) and given in constraint.options else \
            (current if current in constraint.options else constraint.options[0])
        w = Select(title=key, value=value, options=list(constraint.options), name=st.name, description=st.doc,
                   css_classes=css, width=330)
        return w, "value", lambda v: "" if v is None else str(v)
    if isinstance(constraint, Interval) and constraint.finite:
        value = given if is_number(given) and math.isfinite(float(given)) else None
        if value is None and is_number(current) and math.isfinite(float(current)):
            value = current
        bounds = {k: v for k, v in (("low", constraint.low), ("high", constraint.high)) if math.isfinite(v)}
        span = constraint.high - constraint.low
        step = 1 if constraint.integer else (span / 100 if math.isfinite(span) and span > 0 else
                                             10.0 ** math.floor(math.log10(abs(float(value)))) / 10
                                             if value else 0.01)
        w = Spinner(title=f"{_label(key, constraint.unit)} {constraint.describe()}", value=value, step=step,
                    mode="int" if constraint.integer else "float", placeholder="default", name=st.name,
                    description=st.doc, css_classes=css, width=330, **bounds)
        return w, "value", partial(_number_text, integer=constraint.integer)
    unit = constraint.unit if isinstance(constraint, Interval) else ""
    w = TextInput(title=_label(key, unit), value=st.value, name=st.name, description=st.doc,
                  placeholder="default", width=330, css_classes=css)
    return w, "value", lambda v: "" if v is None else str(v)


def _parse_text(text: str) -> Any:
    """A setting's design-file text as a value (None if empty, the text itself if not TOML)."""
    import tomllib

    if not text.strip():
        return None
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _finite(values: Sequence[float]) -> list[float]:
    return [float(v) if math.isfinite(v) else float("nan") for v in values]


class StudioPage:
    """One browser tab: its session, widgets, figures and worker threads.

    Parameters
    ----------
    doc : bokeh.document.Document
    make_session : callable
        ``() -> StudioSession`` for this tab.
    report_args : sequence of str
        Extra ``segctrl report`` options of the Report button.
    """

    def __init__(self, doc: Any, make_session: Callable[[], StudioSession], report_args: Sequence[str] = ()) -> None:
        self.doc = doc
        self.session = make_session()
        self.report_args = list(report_args)
        self.generation = 0
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="segctrl-studio")
        self.mc_pool = ThreadPoolExecutor(1, thread_name_prefix="segctrl-studio-mc")
        self.mc_timer: Any = None
        self.report_job: Any = None
        self.baseline_views: dict[str, Any] | None = None
        self.baseline_responses: dict[str, Any] | None = None
        self.views: dict[str, Any] | None = None
        self.mc_result: dict[str, Any] | None = None
        self.baseline_mc: dict[str, Any] | None = None
        self.resp: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._build()
        doc.add_root(self.layout)
        doc.title = "segctrl studio"
        doc.on_session_destroyed(lambda _ctx: self.close())
        self._recompute()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        from bokeh.layouts import column, row
        from bokeh.models import Button, Checkbox, ColumnDataSource, Div, Select, TabPanel, Tabs, TextInput

        s = self.session
        self.status = Div(text="", name="status", css_classes=[css_class("status")], width=900)
        self.type_select = Select(title="controller type", value=s.controller_type, options=list(CONTROLLER_TYPES),
                                  name="controller.type", width=300)
        self.type_select.on_change("value", lambda _a, _o, new: self._submit_type(new))
        self.type_error = Div(text="", name="error:controller.type", styles={"color": "#b00020"})

        self.estimator_select = Select(title="estimator on the sensors (none: the states fed back)",
                                       value=s.estimator_type, options=list(ESTIMATOR_TYPES), name="estimator.type",
                                       width=300, css_classes=[css_class("estimator.type")])
        self.estimator_select.on_change("value", lambda _a, _o, new: self._submit_estimator(new))
        self.estimator_error = Div(text="", name="error:estimator.type", styles={"color": "#b00020"},
                                   css_classes=[css_class("error:estimator.type")])
        self.settings_box = column(name="settings")
        self.inputs: dict[str, Any] = {}
        self.errors: dict[str, Any] = {}
        self._fill_settings()
        self.save_path = TextInput(title="save as (TOML, inside the start folder)", name="save.path",
                                   css_classes=[css_class("save.path")],
                                   value=f"{s.design.name}-studio.toml", width=300)
        self.save_confirm = Checkbox(label="confirm a path outside the start folder", name="save.confirm")
        self.save_button = Button(label="Save", button_type="primary", name="save", width=90,
                                  css_classes=[css_class("save")])
        self.save_button.on_click(self._save)
        self.report_button = Button(label="Report", name="report", width=90, css_classes=[css_class("report")])
        self.report_button.on_click(self._report)
        self.baseline_button = Button(label="Set as baseline", name="baseline", width=120)
        self.baseline_button.on_click(self._set_baseline)
        self.save_status = Div(text="", name="save.status", css_classes=[css_class("save.status")], width=320)
        self.report_status = Div(text="", name="report.status", css_classes=[css_class("report.status")], width=320)

        self.gains = Div(text="", name="gains", css_classes=[css_class("gains")], width=560)
        self.margins = Div(text="", name="margins", css_classes=[css_class("margins")], width=560)
        self.of_margins = Div(text="", name="output_feedback", css_classes=[css_class("output_feedback")], width=560)
        self.mc = Div(text="Monte Carlo: waiting for a pause", name="montecarlo", css_classes=[css_class("montecarlo")],
                      width=560)
        self.comparison = Div(text="", name="comparison", css_classes=[css_class("comparison")], width=560)
        self.toml_view = Div(text="", name="toml", css_classes=[css_class("toml")], width=560)

        self.src: dict[str, Any] = {name: ColumnDataSource(data=dict(s_re=[], s_im=[], z_re=[], z_im=[]), name=name)
                                    for name in ("poles_source", "regulated_source", "baseline_poles_source",
                                                 "of_poles_source")}
        self.src["open_loop_source"] = ColumnDataSource(data=dict(re=[], im=[]), name="open_loop_source")
        for inp in INPUT_COLORS:
            for kind in ("bode", "baseline_bode", "of_bode"):
                self.src[f"{kind}_{inp}"] = ColumnDataSource(data=dict(omega=[], mag_db=[], phase_deg=[], re=[],
                                                                       im=[]), name=f"{kind}_{inp}")
        for name in RESPONSE_SCENARIOS:
            for kind in ("run", "baseline_run"):
                self.src[f"{kind}_{name}"] = ColumnDataSource(data={k: [] for k in RUN_COLUMNS}, name=f"{kind}_{name}")
        self.src["limits"] = ColumnDataSource(data=dict(thrust_max=[400.0], beta_max=[0.35]), name="limits")
        self.verdicts = {name: Div(text="", name=f"verdict:{name}", width=280) for name in RESPONSE_SCENARIOS}

        linear_tab = column(row(self._pole_figure(), self._nyquist_figure()), row(*self._bode_figures()),
                            row(self.margins, self.gains), self.of_margins)
        resp_rows = [row(Div(text=f"<b>{html.escape(label)}</b>", width=200), self.verdicts[name])
                     for name, label in RESPONSE_SCENARIOS.items()]
        resp_tab = column(*[column(resp_rows[i], row(*self._response_figures(name)))
                            for i, name in enumerate(RESPONSE_SCENARIOS)])
        tabs = Tabs(tabs=[TabPanel(child=linear_tab, title="poles, margins, Bode, Nyquist"),
                          TabPanel(child=resp_tab, title="nonlinear responses"),
                          TabPanel(child=column(self.mc, self.comparison, self.toml_view),
                                   title="Monte Carlo, baseline, TOML")])
        controls = column(Div(text="<h2>segctrl studio</h2>"), self.type_select, self.type_error,
                          self.estimator_select, self.estimator_error, self.settings_box,
                          self.save_path, self.save_confirm, row(self.save_button, self.report_button,
                                                                 self.baseline_button),
                          self.save_status, self.report_status, width=360)
        self.layout = column(self.status, row(controls, tabs))

    def _fill_settings(self) -> None:
        from bokeh.models import Div

        widgets = []
        self.inputs, self.errors = {}, {}
        for st in self.session.settings():
            constraint = setting_constraint(self.session, st.name)
            w, attr, to_text = setting_widget(st, constraint, current_value(self.session, st.name))
            w.on_change(attr, partial(self._on_widget, st.name, to_text))
            err = Div(text="", name=f"error:{st.name}", styles={"color": "#b00020"}, width=330,
                      css_classes=[css_class(f"error:{st.name}")])
            unit = Div(text=f"<small>{html.escape(st.doc)}</small>", width=330)
            self.inputs[st.name], self.errors[st.name] = w, err
            widgets += [w, unit, err]
        self.settings_box.children = widgets

    def _on_widget(self, name: str, to_text: Callable[[Any], str], attr: str, old: Any, new: Any) -> None:
        """A form control changed: its value as design-file text, then as a typed change."""
        self._on_value(name, attr, to_text(old), to_text(new))

    def _figure(self, title: str, x: str, y: str, **kw: Any) -> Any:
        from bokeh.plotting import figure

        return figure(title=title, x_axis_label=x, y_axis_label=y, width=kw.pop("width", 420),
                      height=kw.pop("height", 300), tools="pan,wheel_zoom,box_zoom,reset,hover", **kw)

    def _pole_figure(self) -> Any:
        f = self._figure("closed-loop poles, s = ln(z)/dt (rad/s)", "Re s (rad/s)", "Im s (rad/s)", name="poles",
                         width=560)
        items = [
            ("open loop", f.scatter("re", "im", source=self.src["open_loop_source"], marker="x", size=10,
                                    color="black")),
            ("baseline", f.scatter("s_re", "s_im", source=self.src["baseline_poles_source"], size=7,
                                   color="#aaaaaa")),
            ("closed loop", f.scatter("s_re", "s_im", source=self.src["poles_source"], size=9, fill_color=None,
                                      line_color="#1f77b4", line_width=2)),
            ("regulated loop", f.scatter("s_re", "s_im", source=self.src["regulated_source"], size=5,
                                         color="#1f77b4")),
            ("with the estimator", f.scatter("s_re", "s_im", source=self.src["of_poles_source"], marker="triangle",
                                             size=8, fill_color=None, line_color="#ff7f0e", line_width=2)),
        ]
        outside_legend(f, items)
        return f

    def _bode_figures(self) -> list[Any]:
        mag = self._figure("Bode: loop broken at the plant input", "omega (rad/s)", "|L| (dB)", x_axis_type="log",
                           name="bode_mag", width=560)
        ph = self._figure("", "omega (rad/s)", "phase (deg)", x_axis_type="log", x_range=mag.x_range,
                          name="bode_phase")
        items = []
        for inp, color in INPUT_COLORS.items():
            for kind, dash in (("bode", "solid"), ("baseline_bode", "dashed"), ("of_bode", "dotted")):
                label = {"bode": inp, "baseline_bode": f"{inp} baseline", "of_bode": f"{inp} with the estimator"}[kind]
                items.append((label, mag.line("omega", "mag_db", source=self.src[f"{kind}_{inp}"], color=color,
                                              line_dash=dash)))
                ph.line("omega", "phase_deg", source=self.src[f"{kind}_{inp}"], color=color, line_dash=dash)
        outside_legend(mag, items)
        return [mag, ph]

    def _nyquist_figure(self) -> Any:
        f = self._figure("Nyquist", "Re L", "Im L", name="nyquist", x_range=(-4, 2), y_range=(-3, 3))
        for inp, color in INPUT_COLORS.items():
            for kind, dash in (("bode", "solid"), ("baseline_bode", "dashed"), ("of_bode", "dotted")):
                f.line("re", "im", source=self.src[f"{kind}_{inp}"], color=color, line_dash=dash)
        f.scatter([-1.0], [0.0], marker="cross", size=14, color="black")
        return f

    def _response_figures(self, name: str) -> list[Any]:
        from bokeh.models import Range1d, Span

        pitch = self._figure("pitch theta (estimate dotted), lean beta (rad); |beta| limit dashed", "t (s)", "rad",
                             width=330, height=220, y_range=Range1d(-0.4, 0.4, name=f"range:pitch:{name}"),
                             name=f"pitch:{name}")
        thrust = self._figure("thrust F_T (N), limits dashed", "t (s)", "N", width=330, height=220,
                              x_range=pitch.x_range, y_range=Range1d(-420.0, 420.0, name=f"range:thrust:{name}"),
                              name=f"thrust:{name}")
        speed = self._figure("speed x_dot and command (m/s)", "t (s)", "m/s", width=330, height=220,
                             x_range=pitch.x_range)
        for kind, alpha in (("baseline_run", 0.35), ("run", 1.0)):
            src = self.src[f"{kind}_{name}"]
            pitch.line("t", "theta", source=src, color="#1f77b4", alpha=alpha)
            pitch.line("t", "beta", source=src, color="#d62728", alpha=alpha)
            pitch.line("t", "theta_hat", source=src, color="#1f77b4", alpha=alpha, line_dash="dotted")
            thrust.line("t", "F_T", source=src, color="#2ca02c", alpha=alpha)
            speed.line("t", "x_dot", source=src, color="#9467bd", alpha=alpha)
        speed.line("t", "reference", source=self.src[f"run_{name}"], color="black", line_dash="dotted")
        self.limit_spans = getattr(self, "limit_spans", [])
        self.limited_figures = getattr(self, "limited_figures", [])
        for fig, key, columns in ((thrust, "thrust_max", ("F_T",)), (pitch, "beta_max", ("theta", "beta",
                                                                                          "theta_hat"))):
            for sign in (1.0, -1.0):
                span = Span(location=sign * 1.0, dimension="width", line_dash="dashed", line_color="#777777",
                            name=f"limit:{key}:{'+' if sign > 0 else '-'}")
                fig.add_layout(span)
                self.limit_spans.append((span, key, sign))
            self.limited_figures.append((fig, key, name, columns))
        return [pitch, thrust, speed]

    # ------------------------------------------------------------------ events (IOLoop thread)
    def _post(self, gen: int | None, fn: Callable[..., None], *args: Any) -> None:
        """Run ``fn(*args)`` on the page's thread, unless a newer change made it stale."""
        def go() -> None:
            if gen is None or gen == self.generation:
                fn(*args)
        self.doc.add_next_tick_callback(go)

    def _on_value(self, name: str, _attr: str, _old: str, new: str) -> None:
        self.generation += 1
        gen = self.generation
        self._set_status("checking and recomputing ...")
        self.pool.submit(self._apply, gen, lambda: self.session.set(name, new), name)

    def _submit_type(self, kind: str) -> None:
        if kind == self.session.controller_type:
            return
        self.generation += 1
        gen = self.generation
        self._set_status(f"switching to {kind} ...")
        self.pool.submit(self._apply, gen, lambda: self.session.switch_type(kind), "controller.type")

    def _submit_estimator(self, kind: str) -> None:
        if kind == self.session.estimator_type:
            return
        self.generation += 1
        gen = self.generation
        self._set_status(f"estimator {kind} ...")
        self.pool.submit(self._apply, gen, lambda: self.session.switch_estimator(kind), "estimator.type")

    def _apply(self, gen: int, change: Callable[[], str | None], name: str) -> None:
        """Worker thread: apply a change, then recompute (stale results are dropped)."""
        try:
            with self._lock:
                error = change()
        except Exception as exc:  # a bug, shown rather than lost in a thread
            error = f"internal error: {type(exc).__name__}: {exc}"
        self._post(None, self._show_error, name, error)
        if error is None:
            self._compute(gen)
        else:
            self._post(gen, self._set_status, "change refused; the previous design stays")

    def _recompute(self) -> None:
        self.generation += 1
        gen = self.generation
        self._set_status("computing ...")
        self.pool.submit(self._compute, gen)

    def _compute(self, gen: int) -> None:
        """Worker thread: views, then responses, then (after a pause) the Monte Carlo."""
        try:
            s = self.session
            design, ctrl, loop = s.design, s.controller, s.loop
            if self.baseline_views is None or self._baseline_is_stale():
                self._baseline_design = s.baseline
                self.baseline_views = linear_views(s.baseline)
                self.baseline_responses = None
            if gen != self.generation:
                return
            if not loop.is_linear:
                self._post(gen, self._set_status, "no linear form: poles and solve times, then the responses "
                                                  "run by run ...")

            def prog(done: int, total: int) -> None:
                self._post(gen, self._set_status, f"responses: {done}/{total} runs")
                if gen != self.generation:
                    raise _Stale
            _, resp = recompute(design, ctrl, loop, on_views=lambda v: self._post(gen, self._show_views, v),
                                on_output_feedback=lambda of: self._post(gen, self._show_output_feedback, of),
                                progress=prog)
            if self.baseline_responses is None:
                self.baseline_responses = responses(s.baseline)
            self._post(gen, self._show_responses, resp)
            self._post(gen, self._set_status, "up to date")
            self._post(gen, self._schedule_mc, gen)
        except _Stale:
            return
        except Exception as exc:
            self._post(gen, self._set_status, f"internal error: {type(exc).__name__}: {html.escape(str(exc))}")

    def _baseline_is_stale(self) -> bool:
        return getattr(self, "_baseline_design", None) is not self.session.baseline

    def _schedule_mc(self, gen: int) -> None:
        if self.mc_timer is not None:
            try:
                self.doc.remove_timeout_callback(self.mc_timer)
            except ValueError:
                pass
        self.mc_result = None
        self.mc.text = "Monte Carlo: starts when you pause ..."
        self.mc_timer = self.doc.add_timeout_callback(lambda: self._start_mc(gen), MC_PAUSE_MS)

    def _start_mc(self, gen: int) -> None:
        self.mc_timer = None
        if gen != self.generation:
            return
        design, loop = self.session.design, self.session.loop

        def prog(done: int, total: int) -> None:
            self._post(gen, self._set_mc, f"Monte Carlo: {done}/{total} samples ...")
            if gen != self.generation:
                raise _Stale

        baseline = self.session.baseline

        def run() -> None:
            try:
                res = quick_montecarlo(design, loop, progress=prog)
                if self.baseline_mc is None or self.baseline_mc.get("_design") is not baseline:
                    self.baseline_mc = {**quick_montecarlo(baseline), "_design": baseline}
            except _Stale:
                return
            except Exception as exc:
                self._post(gen, self._set_mc, f"Monte Carlo failed: {type(exc).__name__}: {html.escape(str(exc))}")
                return
            self._post(gen, self._show_mc, res)
        self.mc_pool.submit(run)

    # ------------------------------------------------------------------ display (IOLoop thread)
    def _set_status(self, text: str) -> None:
        self.status.text = f"<b>{html.escape(self.session.design.name)}</b> ({self.session.controller_type}): {text}"

    def _set_mc(self, text: str) -> None:
        self.mc.text = text

    def _show_error(self, name: str, error: str | None) -> None:
        switches = {"controller.type": (self.type_error, self.type_select, "controller_type"),
                    "estimator.type": (self.estimator_error, self.estimator_select, "estimator_type")}
        target = switches[name][0] if name in switches else self.errors.get(name)
        if error is None:
            if name in switches:
                self._fill_settings()
            if target is not None:
                target.text = ""
            self.toml_view.text = f"<pre>{html.escape(self.session.toml())}</pre>"
            return
        if target is not None:
            target.text = html.escape(error)
        if name in switches:
            _, select, attr = switches[name]
            select.value = getattr(self.session, attr)

    def _show_views(self, views: dict[str, Any]) -> None:
        self.views = views
        self.mc_result = None  # the Monte Carlo shown was of the previous design
        rep = views["report"]
        self.src["poles_source"].data = {k: _finite(v) for k, v in views["poles"].items()}
        self.src["regulated_source"].data = {k: _finite(v) for k, v in views["regulated_poles"].items()}
        self.src["open_loop_source"].data = dict(views["open_loop_poles"])
        if self.baseline_views is not None:
            self.src["baseline_poles_source"].data = {k: _finite(v) for k, v in
                                                      self.baseline_views["poles"].items()}
        for inp in INPUT_COLORS:
            for kind, v in (("bode", views), ("baseline_bode", self.baseline_views or {})):
                b, n = v.get("bode", {}).get(inp), v.get("nyquist", {}).get(inp)
                data = (dict(omega=b["omega"], mag_db=_finite(b["mag_db"]), phase_deg=_finite(b["phase_deg"]),
                             re=_finite(n["re"]), im=_finite(n["im"]))
                        if b else dict(omega=[], mag_db=[], phase_deg=[], re=[], im=[]))
                self.src[f"{kind}_{inp}"].data = data
        self.margins.text = self._margins_html(rep)
        self.gains.text = self._gains_html(rep)
        self.toml_view.text = f"<pre>{html.escape(self.session.toml())}</pre>"
        self._show_comparison()

    def _margins_html(self, rep: dict[str, Any]) -> str:
        if not rep.get("linear"):
            extra = (f"; local poles max |z| = {_fmt(rep.get('closed_loop_poles_abs_max'))}, solve time median "
                     f"{_fmt(rep.get('solve_time_median_ms'))} ms" if "solve_time_median_ms" in rep else "")
            return f"<b>margins</b>: {rep['controller']} has no linear form{extra}"
        verdict = "stable" if rep["stable"] else (
            "marginal: unregulated states at z = 1" if rep["regulated_loop_stable"] else "UNSTABLE")
        head = (f"<b>closed loop</b> ({verdict}): max |z| = <span class='absz'>"
                f"{_fmt(rep['closed_loop_poles_abs_max'], '.5f')}</span>")
        if rep.get("note"):
            head += f"<br><small>{html.escape(rep['note'])}; regulated loop: filled markers</small>"
        m = rep.get("margins")
        if m is None:
            return head + "<br>margins: none (no feedback)"
        # a loop on the states is the loop that will be built: its warnings here (on sensors: below)
        shown = rep["warnings"] if self.session.estimator_type == "none" else []
        return head + _margins_table(m["per_input"]) + _warnings_html(shown)

    def _show_output_feedback(self, of: dict[str, Any] | None) -> None:
        """The loop on the sensors: its poles, margins and Bode/Nyquist (as ``segctrl design``'s
        ``"output_feedback"``), or nothing for a loop on the states."""
        empty: dict[str, list[float]] = dict(omega=[], mag_db=[], phase_deg=[], re=[], im=[])
        self.src["of_poles_source"].data = ({k: _finite(v) for k, v in of["poles"].items()} if of and "poles" in of
                                            else dict(s_re=[], s_im=[], z_re=[], z_im=[]))
        for inp in INPUT_COLORS:
            b, n = (of or {}).get("bode", {}).get(inp), (of or {}).get("nyquist", {}).get(inp)
            self.src[f"of_bode_{inp}"].data = (dict(omega=b["omega"], mag_db=_finite(b["mag_db"]),
                                                    phase_deg=_finite(b["phase_deg"]), re=_finite(n["re"]),
                                                    im=_finite(n["im"])) if b else empty)
        if of is None:
            self.of_margins.text = ("<b>output feedback</b>: none, the states are fed back (choose an estimator "
                                    "to close the loop on the sensors)")
            return
        est = html.escape(of["estimator"])
        if "report" not in of:
            self.of_margins.text = (f"<b>output feedback on the sensors</b> (estimator {est}): no linear form, "
                                    "no poles or margins; the responses run on the sensors")
            return
        rep = of["report"]
        zmax = max((abs(complex(p["re"], p["im"])) for p in rep["closed_loop_poles"]), default=float("nan"))
        self.of_margins.text = (
            f"<b>output feedback on the sensors</b> (estimator {est}; "
            f"{'stable' if rep['stable'] else 'UNSTABLE'}, max |z| = <span class='of-absz'>{_fmt(zmax, '.5f')}</span>"
            f", {len(rep['closed_loop_poles'])} poles of controller and estimator: triangles; dotted in Bode and "
            "Nyquist): margins at the plant input with the estimator in the loop"
            + _margins_table(rep["margins"]) + _warnings_html(of.get("warnings", [])))

    def _gains_html(self, rep: dict[str, Any]) -> str:
        lines = []
        for key, val in rep.get("gains", {}).items():
            if key in ("states", "inputs"):
                continue
            lines.append(f"{key} = {np.array2string(np.asarray(val), precision=5, suppress_small=True)}")
        return f"<b>gains</b> (dt = {rep['dt']:g} s)<pre>{html.escape(chr(10).join(lines))}</pre>"

    def _show_responses(self, resp: dict[str, Any]) -> None:
        self.resp = resp
        for name in RESPONSE_SCENARIOS:
            for kind, r in (("run", resp), ("baseline_run", self.baseline_responses)):
                run = (r or {}).get("runs", {}).get(name)
                if run is None:
                    self.src[f"{kind}_{name}"].data = {k: [] for k in RUN_COLUMNS}
                    continue
                data = {k: _finite(run[k]) for k in RUN_COLUMNS if k in run}
                data.setdefault("theta_hat", [float("nan")] * len(data["t"]))   # on the states: no estimate
                self.src[f"{kind}_{name}"].data = data
            run = resp["runs"][name]
            v = run["verdict"]
            text = "ok" if v["ok"] else "failed: " + ", ".join(v["failed"])
            color = "#006400" if v["ok"] else "#b00020"
            est = run.get("estimation")
            extra = (f"<br><small>estimator {html.escape(est['estimator'])}: pitch error RMS "
                     f"{_fmt(est['estimation_rms_theta'])} rad, max {_fmt(est['estimation_max_theta'])} rad</small>"
                     if est else "")
            self.verdicts[name].text = f"<b style='color:{color}'>verdict: {html.escape(text)}</b>{extra}"
        lim = resp["limits"]
        self.src["limits"].data = dict(thrust_max=[lim["thrust_max"]], beta_max=[lim["beta_max"]])
        for span, key, sign in self.limit_spans:
            finite = math.isfinite(float(lim[key]))
            span.visible = finite
            span.location = sign * float(lim[key]) if finite else 0.0
        for fig, key, name, columns in self.limited_figures:
            values = [v for src in (f"run_{name}", f"baseline_run_{name}") for c in columns
                      for v in self.src[src].data.get(c, [])]
            fig.y_range.start, fig.y_range.end = limit_range(values, float(lim[key]))
        self._show_comparison()

    def _show_mc(self, res: dict[str, Any]) -> None:
        self.mc_result = res
        self._show_comparison()
        lo, hi = res["ok_interval"]
        ulo, uhi = res["upright_interval"]
        self.mc.text = (f"<b>quick Monte Carlo</b> ({res['samples']} samples of {html.escape(res['uncertainty'])}'s "
                        f"uncertainty, seed {res['seed']}, {res['t_end']:g} s runs):<br>"
                        f"verdict ok <span class='ok-fraction'>{100 * res['ok_fraction']:.1f} %</span> "
                        f"(95 % interval {100 * lo:.1f}-{100 * hi:.1f} %); "
                        f"upright {100 * res['upright_fraction']:.1f} % "
                        f"({100 * ulo:.1f}-{100 * uhi:.1f} %); failed: "
                        + ", ".join(f"{name} {count}" for name, count in res["failed"].items())
                        + (f"; {res['settle_unjudged']} too short to judge settling" if res["settle_unjudged"]
                           else ""))

    def _show_comparison(self) -> None:
        if self.views is None or self.baseline_views is None:
            return
        rows = compare(self.views, self.baseline_views, self.resp, self.baseline_responses)
        if self.mc_result is not None and self.baseline_mc is not None:
            rows.append(("Monte Carlo ok fraction", self.mc_result["ok_fraction"], self.baseline_mc["ok_fraction"]))
        body = "".join(f"<tr><td>{html.escape(k)}</td><td>{_fmt(a)}</td><td>{_fmt(b)}</td></tr>" for k, a, b in rows)
        self.comparison.text = (f"<b>comparison with the baseline</b> ({html.escape(self.session.baseline.name)}; "
                                "grey and dashed in the plots)<table border='1' style='border-collapse:collapse'>"
                                f"<tr><th></th><th>current</th><th>baseline</th></tr>{body}</table>")

    # ------------------------------------------------------------------ buttons
    def _save(self) -> None:
        try:
            with self._lock:
                path = self.session.save(self.save_path.value, confirm=bool(self.save_confirm.active))
        except SegctrlError as exc:
            self.save_status.text = f"<span style='color:#b00020'>{html.escape(str(exc))}</span>"
            return
        self.save_status.text = (f"saved <code class='saved-path'>{html.escape(str(path))}</code>: "
                                 f"<code>segctrl design {html.escape(str(path))}</code> reproduces these gains")

    def _report(self) -> None:
        if self.report_job is not None and self.report_job.running:
            self.report_status.text = html.escape(self.report_job.status())
            return
        s = self.session
        folder = s.start_dir / "reports"
        name = f"studio-{s.design.name}"
        with self._lock:
            design_file = s.save(folder / f"{name}.toml")
        self.report_job = ReportJob(design_file, folder / name, self.report_args)
        self.report_status.text = html.escape(self.report_job.status())
        self._report_poll = self.doc.add_periodic_callback(self._poll_report, 500)

    def _poll_report(self) -> None:
        job = self.report_job
        if job is None:
            return
        text = html.escape(job.status())
        if not job.running:
            self.doc.remove_periodic_callback(self._report_poll)
            if job.returncode == 0:
                rel = job.index.relative_to(self.session.start_dir / "reports").as_posix()
                text += f" (<a href='/reports/{html.escape(rel)}' target='_blank'>open</a>)"
        self.report_status.text = text

    def _set_baseline(self) -> None:
        with self._lock:
            self.session.set_baseline()
        self.baseline_views = None
        self._recompute()

    def close(self) -> None:
        """Stop this tab's workers and its report build."""
        self.generation += 1
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.mc_pool.shutdown(wait=False, cancel_futures=True)
        if self.report_job is not None:
            self.report_job.cancel()


class _Stale(Exception):
    """A newer change made a running Monte Carlo pointless."""


def studio_app(design: Any = None, *, start_dir: str | os.PathLike[str] | None = None, baseline: Any = None,
               report_args: Sequence[str] = ()) -> Callable[[Any], None]:
    """The studio as a Bokeh app function ``(doc) -> None`` (one session per document).

    Parameters
    ----------
    design, baseline : Design, str, path or None
        See :class:`~segctrl.studio.model.StudioSession`.
    start_dir : path, optional
        Where saves and reports go (default: the current directory).
    report_args : sequence of str
        Extra ``segctrl report`` options for the Report button.

    Returns
    -------
    callable
        For ``bokeh.io.show`` in a notebook (:func:`segctrl.studio.jupyter.notebook`) or a Bokeh
        ``FunctionHandler``; ``app.pages`` lists its pages, ``app.close_all()`` closes them.
    """
    start = Path(start_dir if start_dir is not None else os.getcwd()).resolve()
    StudioSession(design, start_dir=start, baseline=baseline)  # fail now on a bad design, not per tab

    def make() -> StudioSession:
        return StudioSession(design, start_dir=start, baseline=baseline)

    pages: list[StudioPage] = []

    def app(doc: Any) -> None:
        pages.append(StudioPage(doc, make, report_args))

    def close_all() -> None:
        for page in pages:
            page.close()
    app.close_all = close_all  # type: ignore[attr-defined]
    app.pages = pages  # type: ignore[attr-defined]
    return app
