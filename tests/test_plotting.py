"""Plot functions and ``.plot()`` methods are polite: no global matplotlib state is changed,
``ax=`` draws into the caller's Axes (one Axes: the headline panel; a sequence: one panel
each), ``path=`` saves atomically, and segctrl.plotting imports nothing that imports it.

Every callable in ``segctrl.plotting.__all__`` and every class with a ``plot`` method in
segctrl must have a case below, so a new one is covered.
"""

from __future__ import annotations

import ast
import os
import types
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pytest

import segctrl
import segctrl.plotting
from segctrl.errors import ParameterError

ROOT = Path(segctrl.__file__).parent


@dataclass
class Case:
    """How to call one plot function: ``call(data, **kw)``; ``panels`` Axes; ``headline`` check."""

    call: Callable[..., Any]
    panels: int
    #: Given the one Axes the headline was drawn into, assert what it shows.
    headline: Callable[[Any], None] | None = None


@pytest.fixture(scope="module")
def data() -> dict[str, Any]:
    from engine_support import StateFeedback, dlqr_gain

    from segctrl.analysis import frequency_response, gang_of_four, loop_margins
    from segctrl.params import BatchParams, TransporterParams
    from segctrl.plant.registry import make_plant
    from segctrl.plant.slip_params import SlipParams
    from segctrl.simulate import simulate_open_loop
    from segctrl.simulate.closedloop import BatchScenario, Scenario, simulate, simulate_batch
    from segctrl.simulate.plant_openloop import simulate_open_loop_plant
    from segctrl.sweep import run_sweep

    p = TransporterParams()
    ctrl = StateFeedback(dlqr_gain())
    closed = simulate(ctrl, scenario=Scenario(t_end=1.0, theta0=0.05, noise_std=(0, 0, 0.001, 0)))
    batch = simulate_batch(ctrl, BatchParams.stack([p, p]), BatchScenario(n=2, t_end=1.0, theta0=[0.1, 0.9]),
                           keep_trajectories=True, engine="numpy")
    plant = make_plant("slip", p, SlipParams(friction_kinetic=0.05, friction_static=0.0625))
    slip, _ = simulate_open_loop_plant(plant, thrust=80.0, beta=-0.08, theta0=0.05, t_end=1.0,
                                       step=float(plant.max_step))
    sweep = run_sweep("thrust-beta", p, axes={"thrust": np.array([80.0, 86.0, 90.0]), "beta": np.array([0.05, 0.1])},
                      t_end=1.0)
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -3.0]])
    B, C, D = np.array([[0.0], [0.0], [1.0]]), np.array([[8.0, 1.0, 0.3]]), np.array([[0.0]])
    w = np.logspace(-2, 2, 200)
    run = {"label": "lqr", "t": closed.t, "states": closed.states, "inputs": closed.inputs}
    return {
        "p": p, "closed": closed, "batch": batch, "open": simulate_open_loop(p, thrust=100.0, beta=0.1),
        "slip": slip, "R": float(np.mean(plant.params.wheel_radius)), "sweep": sweep,
        "loop": (A, B, C, D), "w": w, "L": frequency_response(A, B, C, D, w), "margins": loop_margins((A, B, C, D)),
        "gang": gang_of_four((A, B, C, D), (np.array([[-10.0]]), np.array([[1.0]]), np.array([[10.0]]),
                                            np.array([[0.0]])), w),
        "runs": [run, {**run, "label": "half", "states": 0.5 * closed.states}],
    }


def _lines_y(ax: Any) -> list[np.ndarray]:
    return [np.asarray(line.get_ydata(), dtype=float) for line in ax.lines]


def _shows(y: np.ndarray) -> Callable[[Any], None]:
    def check(ax: Any) -> None:
        assert any(len(v) == len(y) and np.array_equal(v, y) for v in _lines_y(ax)), "headline trace not drawn"

    return check


def _identification(t: np.ndarray, th: np.ndarray) -> Any:
    """An identification result holding only what its plot draws (no fit run)."""
    from segctrl.design import load_design
    from segctrl.identification.fit import IdentificationResult

    return IdentificationResult(
        design=load_design("lqg"), params=("rider_mass",), estimates={"rider_mass": 80.0},
        std_errors={"rider_mass": 0.3}, ci95={"rider_mass": [79.4, 80.6]}, identifiable={"rider_mass": True},
        reasons={}, nuisance={}, nrmse={}, residual_whiteness={}, elapsed_s=0.0, bounds={},
        channels=("theta", "two"), t=t, measured=np.column_stack([th, 2 * th]),
        predicted=np.column_stack([0.9 * th, 2 * th]), validation_start=0.8)


def cases(d: dict[str, Any]) -> dict[str, Case]:
    """One case per plot function of segctrl.plotting.__all__ and per ``.plot()`` method."""
    P = segctrl.plotting
    rows = [types.SimpleNamespace(thrust=86.07374 + e, report_x=abs(e) + 1, x=abs(e) + 1.1, report_time=3 + e,
                                  time=3.1 + e) for e in (-1.0, -0.01, 0.0001, 0.01, 1.0)]
    dF = np.array([-1.0, -0.1, 0.1, 1.0])
    A, B, C, _ = d["loop"]
    gains = np.logspace(-1, 1, 12)
    names = ["a", "b", "c"]
    metrics = [{"k1": 1.0, "k2": 0.5, "k2_ci": (0.4, 0.6)}, {"k1": 2.0, "k2": None}, {"k1": 0.3, "k2": 0.2}]
    th = d["closed"].states[:, 2]
    return {
        "plot_closed_loop": Case(lambda **kw: P.plot_closed_loop(d["closed"], **kw), 4, _shows(th)),
        "ClosedLoopResult.plot": Case(lambda **kw: d["closed"].plot(**kw), 4, _shows(th)),
        "plot_batch_theta": Case(lambda **kw: P.plot_batch_theta(d["batch"], **kw), 1,
                                 _shows(d["batch"].states[0, :, 2])),
        "plot_open_loop": Case(lambda **kw: P.plot_open_loop(d["open"], **kw), 2, _shows(d["open"].states[:, 2])),
        "OpenLoopResult.plot": Case(lambda **kw: d["open"].plot(**kw), 2, _shows(d["open"].states[:, 2])),
        "plot_slip_open_loop": Case(lambda **kw: P.plot_slip_open_loop(d["slip"], wheel_radius=d["R"], **kw), 3,
                                    _shows(d["slip"].states[:, 2])),
        "plot_sweep": Case(lambda **kw: P.plot_sweep(d["sweep"].x, d["sweep"].y, d["sweep"].plants,
                                                     x_label="thrust (N)", y_label="beta (rad)", **kw), 2),
        "SweepResult.plot": Case(lambda **kw: d["sweep"].plot(**kw), 2),
        "plot_table2": Case(lambda **kw: P.plot_table2(rows, 86.07374, **kw), 2),
        "plot_sensitivity_law": Case(lambda **kw: P.plot_sensitivity_law(
            dF, np.array([1.0, 2.0, 2.1, 1.1]), np.array([0.1, 0.2, 0.3, 0.4]), law_dF=np.logspace(-2, 0, 9),
            law_t=np.linspace(3, 1, 9), law_x=np.linspace(0, 1, 9), **kw), 2),
        "plot_pole_map": Case(lambda **kw: P.plot_pole_map([("open", np.linalg.eigvals(A)),
                                                            ("closed", np.linalg.eigvals(A - B @ C))], **kw), 1),
        "plot_bode": Case(lambda **kw: P.plot_bode(d["w"], d["L"], d["margins"].to_dict(), **kw), 2,
                          _shows(20 * np.log10(np.abs(d["L"])))),
        "plot_nyquist": Case(lambda **kw: P.plot_nyquist(d["L"], d["margins"].to_dict(), **kw), 1),
        "plot_gang_of_four": Case(lambda **kw: P.plot_gang_of_four(d["gang"].omega, d["gang"].responses,
                                                                   d["gang"].peaks, **kw), 3,
                                  _shows(np.abs(d["gang"].responses["S"]))),
        "plot_root_locus": Case(lambda **kw: P.plot_root_locus(
            gains, np.array([np.linalg.eigvals(A - k * B @ C) for k in gains]), nominal=np.linalg.eigvals(A - B @ C),
            open_loop=np.linalg.eigvals(A), **kw), 1),
        "plot_recommendation": Case(lambda **kw: P.plot_recommendation(names, metrics, [("k1", "one (s)"),
                                                                                       ("k2", "two (m)")], **kw), 2),
        "plot_upright_fraction": Case(lambda **kw: P.plot_upright_fraction(
            names, [0.9, 0.5, 0.1], [(0.85, 0.95), (0.4, 0.6), (0.05, 0.2)], samples=[10, 10, 10], **kw), 1),
        "plot_failure_vs_parameter": Case(lambda **kw: P.plot_failure_vs_parameter(
            {"a": {"centers": [50, 70, 90], "rate": [0.1, 0.2, 0.5], "lo": [0, 0.1, 0.4], "hi": [0.2, 0.3, 0.6]}},
            xlabel="mass (kg)", **kw), 1),
        "plot_responses": Case(lambda **kw: P.plot_responses(d["runs"], limits={"thrust_max": 400.0, "beta_max": 0.3},
                                                             tip_lines=True, **kw), 4, _shows(th)),
        "plot_solve_times": Case(lambda **kw: P.plot_solve_times(
            {"tilt": np.random.default_rng(0).gamma(2.0, 1.0, 50)}, **kw), 1),
        "plot_worst_case": Case(lambda **kw: P.plot_worst_case(
            d["closed"].t, [th, 0.5 * th], d["w"], [d["L"], 2 * d["L"]], ["nominal", "worst"], **kw), 3, _shows(th)),
        "plot_envelope": Case(lambda **kw: P.plot_envelope(
            [0.0, 10.0, 20.0], [-10.0, 0.0, 10.0], [51.5, 81.5, 111.5],
            np.full((3, 3, 3), 50.0) - np.arange(3)[None, None, :] * 30.0, np.full((3, 3, 3), 200.0),
            np.full((3, 3), 18.0), np.full((3, 3), 15.0), **kw), 3),
        "plot_rider_steps": Case(lambda **kw: P.plot_rider_steps(
            {"ride": {0.1: {"t": d["closed"].t, "speed": th, "lean": 0.1 * th},
                      0.25: {"t": d["closed"].t, "speed": 0.9 * th, "lean": 0.2 * th}}}, **kw), 2, _shows(th)),
        "plot_rideability_region": Case(lambda **kw: P.plot_rideability_region(
            [0.1, 0.2, 0.3], [0.2, 0.4], {"ride": np.array([[0, 0, 1], [0, 1, 2]]),
                                          "lqr": np.array([[1, 2, 2], [2, 2, 2]])}, rider=(0.15, 0.4),
            delay_range=(0.1, 0.25), **kw), 2),
        "plot_ride": Case(lambda **kw: P.plot_ride(
            d["closed"].t, 0 * th + 1.0, th, 0.1 * th, 100 * th, lean_max=0.26, thrust_max=400.0, **kw), 3),
        "plot_identification": Case(lambda **kw: P.plot_identification(
            d["closed"].t, np.column_stack([th, 2 * th]), np.column_stack([0.9 * th, 2 * th]), ["theta", "two"],
            validation_start=0.8, **kw), 2),
        "IdentificationResult.plot": Case(lambda **kw: _identification(d["closed"].t, th).plot(**kw), 2),
        "plot_tilt_estimates": Case(lambda **kw: P.plot_tilt_estimates(
            {"a": {"t": d["closed"].t, "theta": th, "theta_hat": 0.9 * th},
             "b": {"t": d["closed"].t, "theta": th, "theta_hat": th + 0.01}}, **kw), 2, _shows(np.rad2deg(th))),
    }


#: Not plot functions in the ax= sense: they return something else (GIF bytes), or are the style.
NOT_PLOTS = {"animate_runs", "STYLE", "styled"}
CASES = sorted([
    "plot_closed_loop", "ClosedLoopResult.plot", "plot_batch_theta", "plot_open_loop", "OpenLoopResult.plot",
    "plot_slip_open_loop", "plot_sweep", "SweepResult.plot", "plot_table2", "plot_sensitivity_law", "plot_pole_map",
    "plot_bode", "plot_nyquist", "plot_root_locus", "plot_recommendation", "plot_upright_fraction",
    "plot_failure_vs_parameter", "plot_responses", "plot_solve_times", "plot_gang_of_four", "plot_tilt_estimates",
    "plot_worst_case", "plot_envelope", "plot_rider_steps", "plot_rideability_region", "plot_ride",
    "plot_identification", "IdentificationResult.plot"])
#: The single-panel ones (they return their Axes).
SINGLE = ["plot_batch_theta", "plot_pole_map", "plot_nyquist", "plot_root_locus", "plot_upright_fraction",
          "plot_failure_vs_parameter", "plot_solve_times"]


def _plot_methods() -> set[str]:
    """``Class.plot`` for every class in segctrl's sources that defines a plot method."""
    out = set()
    for f in ROOT.rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ClassDef) and any(isinstance(b, ast.FunctionDef) and b.name == "plot"
                                                      for b in node.body):
                out.add(f"{node.name}.plot")
    return out


def test_every_plot_function_and_method_has_a_case(data):
    functions = {n for n in segctrl.plotting.__all__ if n not in NOT_PLOTS}
    expected = functions | _plot_methods()
    assert set(cases(data)) == expected
    assert set(CASES) == expected
    assert set(SINGLE) == {n for n, c in cases(data).items() if c.panels == 1}


def test_signatures_follow_the_convention():
    import inspect

    for name in sorted(set(segctrl.plotting.__all__) - NOT_PLOTS):
        sig = inspect.signature(getattr(segctrl.plotting, name))
        for kw in ("ax", "path", "title"):
            assert kw in sig.parameters, (name, kw)
            assert sig.parameters[kw].kind is inspect.Parameter.KEYWORD_ONLY, (name, kw)
            assert sig.parameters[kw].default is None, (name, kw)
        assert "Returns" in (inspect.getdoc(getattr(segctrl.plotting, name)) or ""), name


@pytest.fixture
def user_state():
    """A user's matplotlib session: a non-Agg backend preference and their own rc settings."""
    import matplotlib.pyplot as plt

    saved = dict(matplotlib.rcParams)
    matplotlib.rcParams["backend"] = "pdf"
    matplotlib.rcParams["font.size"] = 13.0
    matplotlib.rcParams["lines.linewidth"] = 3.0
    matplotlib.rcParams["axes.grid"] = False
    yield plt
    plt.close("all")
    matplotlib.rcParams.update(saved)


@pytest.fixture
def count_figures(monkeypatch):
    """Counts matplotlib Figures created from here on."""
    from matplotlib.figure import Figure

    made = []
    init = Figure.__init__

    def counting(self, *args, **kwargs):
        made.append(self)
        init(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "__init__", counting)
    return made


@pytest.mark.parametrize("name", CASES)
def test_no_global_state_changed(name, data, user_state, tmp_path):
    plt = user_state
    before, fignums = dict(matplotlib.rcParams), plt.get_fignums()
    out = cases(data)[name].call(path=str(tmp_path / "f.png"), title="t")
    assert dict(matplotlib.rcParams) == before
    assert matplotlib.get_backend() == "pdf"
    assert plt.get_fignums() == fignums  # nothing registered with pyplot
    fig = getattr(out, "figure", out)
    # the style was applied while drawing, not left behind
    assert any(t.get_fontsize() == 9 for a in fig.axes for t in a.get_yticklabels())


def test_animation_changes_no_global_state(data, user_state):
    plt = user_state
    before = dict(matplotlib.rcParams)
    gif = segctrl.plotting.animate_runs(data["runs"], wheel_radius=data["p"].wheel_radius,
                                        com_height=data["p"].com_height, fps=5, t_end=0.4)
    assert gif[:6] in (b"GIF87a", b"GIF89a")
    assert dict(matplotlib.rcParams) == before and matplotlib.get_backend() == "pdf" and plt.get_fignums() == []


@pytest.mark.parametrize("name", CASES)
def test_own_figure_when_ax_is_none(name, data, count_figures):
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    case = cases(data)[name]
    out = case.call()
    assert len(count_figures) == 1
    if case.panels == 1:
        assert isinstance(out, Axes) and out.figure is count_figures[0]
    else:
        assert isinstance(out, Figure) and out is count_figures[0]
        assert len([a for a in out.axes if a.get_visible() and a.get_label() != "<colorbar>"]) == case.panels


@pytest.mark.parametrize("name", CASES)
def test_one_axes_draws_the_headline_into_it(name, data, user_state, count_figures):
    plt = user_state
    _fig, (ax, other) = plt.subplots(1, 2)
    nums = plt.get_fignums()
    n = len(count_figures)
    case = cases(data)[name]
    out = case.call(ax=ax, title="mine")
    assert out is ax
    assert len(count_figures) == n and plt.get_fignums() == nums
    assert ax.lines or ax.collections or ax.patches
    assert not (other.lines or other.collections or other.patches)
    assert "mine" in ax.get_title()
    if case.headline is not None:
        case.headline(ax)


@pytest.mark.parametrize("name", [n for n in CASES if n.endswith(".plot") or n in ("plot_bode", "plot_responses",
                                                                                      "plot_recommendation")])
def test_a_sequence_of_axes_gets_one_panel_each(name, data, count_figures):
    from segctrl.plotting.style import new_figure

    case = cases(data)[name]
    fig, axes = new_figure(1, case.panels, figsize=(4.0 * case.panels, 3.0), squeeze=False)
    n = len(count_figures)
    out = case.call(ax=list(axes[0]))
    assert out is fig and len(count_figures) == n
    for a in axes[0]:
        assert a.lines or a.collections or a.patches or a.texts, a.get_ylabel()


def test_an_array_of_axes_from_subplots_is_read_row_by_row(data, user_state):
    plt = user_state
    fig, axes = plt.subplots(2, 2)
    assert segctrl.plotting.plot_responses(data["runs"], ax=axes) is fig
    assert axes[0, 1].get_ylabel() == "pitch theta (rad)" and axes[1, 0].get_ylabel() == "thrust F_T (N)"
    assert plt.get_fignums() == [fig.number]


@pytest.mark.parametrize("name", SINGLE)
def test_single_panel_functions_take_one_axes_in_a_list(name, data):
    from segctrl.plotting.style import new_figure

    _fig, ax = new_figure(figsize=(4.0, 3.0))
    assert cases(data)[name].call(ax=[ax]) is ax


def test_wrong_ax_names_the_parameter(data):
    from segctrl.plotting.style import new_figure

    _fig, axes = new_figure(1, 3, figsize=(6.0, 2.0))
    with pytest.raises(ParameterError, match=r"ax = a list of 3 items: .*sequence of 4 Axes"):
        data["closed"].plot(ax=list(axes))
    with pytest.raises(ParameterError, match=r"ax = 'left': must be a matplotlib Axes"):
        segctrl.plotting.plot_nyquist(data["L"], ax="left")


@pytest.mark.parametrize("name, suffix, magic", [(n, ".png", b"\x89PNG") for n in CASES]
                         + [(n, ".svg", b"<?xml") for n in ("plot_closed_loop", "plot_bode", "SweepResult.plot")])
def test_path_saves_the_figure(name, suffix, magic, data, tmp_path):
    f = tmp_path / f"fig{suffix}"
    cases(data)[name].call(path=str(f))
    assert f.read_bytes().startswith(magic) and f.stat().st_size > 1000
    assert os.listdir(tmp_path) == [f.name]


def test_svg_is_reproducible(data, tmp_path):
    a, b = tmp_path / "a.svg", tmp_path / "b.svg"
    data["closed"].plot(str(a))
    data["closed"].plot(str(b))
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("name", CASES)
def test_save_is_atomic(name, data, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    f = tmp_path / "fig.png"
    f.write_bytes(b"previous figure")

    def broken(self, fname, **kwargs):
        Path(fname).write_bytes(b"half a")
        raise OSError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError, match="disk full"):
        cases(data)[name].call(path=str(f))
    assert f.read_bytes() == b"previous figure"
    assert os.listdir(tmp_path) == ["fig.png"]


def _savefig(fig: Any, fmt: str) -> bytes:
    """The reference: a plain ``savefig`` in the style, with matplotlib's layout pass before the draw."""
    import io

    from segctrl.plotting.style import styled

    buf = io.BytesIO()
    with styled():
        fig.savefig(buf, format=fmt, metadata={"Date": None} if fmt == "svg" else None)
    return buf.getvalue()


def _pixels(png: bytes) -> np.ndarray:
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)))


#: Figure shapes the user's ``figure.autolayout`` is checked on: a single axes with a legend outside,
#: panels sharing an axis, a grid of panels, an inset, a table. What render() does with a layout engine
#: does not depend on what is drawn, only on the figure's shape; every case runs without autolayout.
AUTOLAYOUT_CASES = ("ClosedLoopResult.plot", "plot_bode", "plot_gang_of_four", "plot_pole_map", "plot_table2")


@pytest.mark.parametrize(("name", "autolayout"), [*((n, False) for n in CASES),
                                                  *((n, True) for n in AUTOLAYOUT_CASES)])
def test_render_draws_each_format_once_and_matches_savefig(name, autolayout, data, monkeypatch):
    from matplotlib.figure import Figure

    from segctrl.plotting.style import render

    monkeypatch.setitem(matplotlib.rcParams, "figure.autolayout", autolayout)  # a user's rc setting

    ref = getattr(cases(data)[name].call(), "figure", None)
    out = cases(data)[name].call()  # the same plot on a figure of its own
    fig = getattr(out, "figure", out)
    png_ref, svg_ref = _savefig(ref, "png"), _savefig(ref, "svg")
    engine = fig.get_layout_engine()
    draws = []
    draw = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, renderer: draws.append(1) or draw(self, renderer))
    png, svg = render(out, "png"), render(out, "svg")
    assert len(draws) == 2  # one draw per format, no layout pass before it
    assert fig.get_layout_engine() is engine  # the figure's layout engine is given back
    a, b = _pixels(png), _pixels(png_ref)
    assert a.shape == b.shape and np.array_equal(a, b)
    assert svg == svg_ref


@pytest.mark.parametrize("layout", ["constrained", "tight"])
def test_render_keeps_a_layout_engine_that_has_work_to_do(layout):
    from segctrl.plotting.style import new_figure, render, styled

    def figure() -> Any:
        with styled():
            fig, axes = new_figure(1, 2, figsize=(5.0, 2.5))
            fig.set_layout_engine(layout)
            for ax in axes:
                ax.plot([0, 1], [0, 1e5], label="a long legend label")
                ax.set_ylabel("a label that needs room (units)")
                ax.legend()
        return fig

    ours, ref = figure(), figure()
    a, b = _pixels(render(ours, "png")), _pixels(_savefig(ref, "png"))
    assert a.shape == b.shape and np.array_equal(a, b)
    assert render(ours, "svg") == _savefig(ref, "svg")


def test_user_axes_keep_their_layout_and_path_saves_their_figure(data, tmp_path):
    from segctrl.plotting.style import new_figure

    _fig, ax = new_figure(figsize=(4.0, 3.0))
    pos = ax.get_position().bounds
    data["open"].plot(str(tmp_path / "o.png"), ax=ax)
    assert ax.get_position().bounds == pos  # no tight_layout on the caller's figure
    assert (tmp_path / "o.png").stat().st_size > 1000


def test_sweep_metric_is_checked(data):
    with pytest.raises(ParameterError, match=r"metric = 'distanse': must be one of distance, tip_time"):
        data["sweep"].plot(metric="distanse")


def test_slip_plot_needs_the_wheel_radius(data):
    with pytest.raises(ParameterError, match="wheel_radius = None"):
        segctrl.plotting.plot_slip_open_loop(data["slip"])


def _imports(path: Path) -> list[str]:
    mods = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            mods += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            mods.append(node.module)
    return mods


def test_plotting_imports_nothing_that_imports_it():
    """No import cycle: plotting (even lazily, inside functions) imports no sweep, report, cli
    or simulate module, and never pyplot."""
    forbidden = ("segctrl.sweep", "segctrl.report", "segctrl.cli", "segctrl.simulate", "matplotlib.pyplot")
    bad = [(f.name, m) for f in sorted((ROOT / "plotting").glob("*.py")) for m in _imports(f)
           if m.startswith(forbidden)]
    assert bad == []


def test_plotting_sources_never_switch_backend_or_set_rcparams():
    bad = []
    for f in sorted((ROOT / "plotting").glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("use", "rcParams", "rc", "switch_backend"):
                bad.append((f.name, node.lineno, node.attr))
    assert bad == []


def test_no_frequency_response_in_plotting():
    import segctrl.plotting.freq as freq

    assert not hasattr(freq, "frequency_response")
    import segctrl.analysis

    assert "frequency_response" in segctrl.analysis.__all__


def test_a_fresh_session_keeps_its_backend_and_never_loads_pyplot(tmp_path):
    """In a new interpreter with a backend chosen by the user (MPLBACKEND=svg), a result's
    .plot() and the animation neither switch it nor import matplotlib.pyplot."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(f"""
        import sys, numpy as np, matplotlib
        from segctrl.params import TransporterParams
        from segctrl.simulate import simulate_open_loop
        import segctrl.plotting as P
        p = TransporterParams()
        r = simulate_open_loop(p, thrust=100.0, beta=0.1)
        r.plot({str(tmp_path / "o.png")!r})
        run = {{"label": "a", "t": r.t, "states": r.states, "inputs": np.tile(r.inputs[0], (len(r.t), 1))}}
        P.animate_runs([run], wheel_radius=p.wheel_radius, com_height=p.com_height, fps=2, t_end=0.5)
        print("matplotlib.pyplot" in sys.modules, matplotlib.get_backend())
    """)
    env = {**os.environ, "MPLBACKEND": "svg"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["False", "svg"], out.stderr
    assert (tmp_path / "o.png").stat().st_size > 1000


def test_bode_marks_both_the_lower_and_the_upper_gain_margin():
    """Both gain margins (the upper one is the sampled loop's limit) appear as labels, with the
    values of the margins, at their phase crossovers."""
    import re

    from segctrl.analysis import frequency_response, input_loop, loop_margins
    from segctrl.controllers.lq import LQR
    from segctrl.linearization import linearize
    from segctrl.plotting.freq import plot_bode

    c = LQR()
    L = input_loop(linearize(), c.linear_form(), "F_T")
    m = loop_margins(L, discrete_dt=c.dt).to_dict()
    w = np.logspace(-2, np.log10(0.999 * np.pi / c.dt), 300)
    fig = plot_bode(w, frequency_response(L.A, L.B, L.C, L.D, w, dt=c.dt), m, dt=c.dt)
    texts = [t.get_text() for a in fig.axes for t in a.texts]
    found = {}
    for t in texts:
        hit = re.match(r"GM (down|up) ([-+][0-9.]+) dB", t)
        if hit:
            found[hit.group(1)] = float(hit.group(2))
    assert found.get("down") == pytest.approx(m["gain_margin_lower_db"], abs=0.05)
    assert found.get("up") == pytest.approx(m["gain_margin_upper_db"], abs=0.05)
    lines = {round(float(ln.get_xdata()[0]), 6) for ln in fig.axes[0].lines if len(ln.get_xdata()) == 2}
    for c_ in m["crossovers"]["phase"]:
        assert round(float(c_["omega"]), 6) in lines


def test_the_bode_title_with_every_margin_fits_the_figure():
    """The margin lines of a report's Bode figure (a loop with both gain margins, a delay and a disk
    margin) stay inside the figure they title."""
    from segctrl.analysis import frequency_response, input_loop, loop_margins
    from segctrl.controllers.lqi import LQI
    from segctrl.linearization import linearize
    from segctrl.plotting.freq import plot_bode

    c = LQI()
    L = input_loop(linearize(), c.linear_form(), "F_T")
    m = loop_margins(L, discrete_dt=c.dt).to_dict()
    w = np.logspace(-2, np.log10(0.999 * np.pi / c.dt), 300)
    fig = plot_bode(w, frequency_response(L.A, L.B, L.C, L.D, w, dt=c.dt), m, dt=c.dt,
                    title="LQI (speed): loop broken at F_T")
    fig.canvas.draw()
    box = fig._suptitle.get_window_extent()
    assert "disk" in fig.get_suptitle() and "Ms" in fig.get_suptitle()
    # with a margin: on one line it took 638 of 640 pixels and the PNG (120 dpi) cut its first letter
    assert box.width <= 0.95 * fig.bbox.width
