"""Open-loop sections of the report: thrusts at the report's precision, and every open-loop
number named by the model it comes from (the linear model of section 3.4 or the nonlinear plant)."""

from __future__ import annotations

import math

import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS
from segctrl.report.document import Paragraph, Table

KEEP = ("model_section", "table2_section", "sensitivity_section")


@pytest.fixture(scope="module")
def sections(tmp_path_factory):
    out = tmp_path_factory.mktemp("ol") / "r"
    opts = ReportOptions(samples=0, controllers=("open_loop",), fast=True, svg=False, strict=True, animation=False)
    res = build_report(out_dir=out, options=opts, quiet=True, sections=[s for s in SECTIONS if s[1].endswith(KEEP)])
    return {s.id: s for s in res.sections}


def _tables(sec):
    return [b for b in sec.blocks if isinstance(b, Table)]


def _text(sec):
    return " ".join(b.text for b in sec.blocks if isinstance(b, Paragraph))


def test_table2_thrusts_keep_the_fifth_decimal(sections):
    from segctrl.reproduce import reproduce_table2

    table = next(t for t in _tables(sections["table2"]) if t.caption.startswith("Table 2"))
    shown = [row[0] for row in table.rows]
    assert shown == [f"{r.thrust:.5f}" for r in reproduce_table2()]
    assert {"86.07375", "86.07374", "86.07373"} <= set(shown)
    assert "linear model" in table.caption


def test_both_balance_thrusts_are_shown(sections, params):
    beta = 0.1
    lin, non = params.a1 * params.gravity * beta, params.a1 * params.gravity * math.tan(beta)
    derived = _tables(sections["model"])[-1]
    cells = [" ".join(map(str, r)) for r in derived.rows]
    assert any(f"{lin:.5f}" in c and "linear model" in c for c in cells)
    assert any(f"{non:.5f}" in c and "tan(beta)" in c and "nonlinear plant" in c for c in cells)
    assert f"{non:.3f}" == "86.361"


def test_open_loop_numbers_name_their_model_and_the_tuned_thrusts_hit_the_target(sections, params):
    from segctrl.simulate.openloop import simulate_open_loop

    sec = sections["sensitivity"]
    d = sec.summary["models"]
    assert d["linear"]["balance_thrust"] == pytest.approx(params.a1 * params.gravity * 0.1, rel=1e-14)
    assert d["nonlinear"]["balance_thrust"] == pytest.approx(params.a1 * params.gravity * math.tan(0.1), rel=1e-14)
    for model in ("linear", "nonlinear"):
        run = simulate_open_loop(params, thrust=d[model]["tuned_thrust"], beta=0.1, model=model)
        assert run.tip.x == pytest.approx(-10.0, abs=1e-3) or run.tip.x == pytest.approx(10.0, abs=1e-3)
        ref = simulate_open_loop(params, thrust=86.07374, beta=0.1, model=model)
        assert d[model]["tip_x"] == ref.tip.x and d[model]["direction"] == ref.tip.direction
    assert d["linear"]["direction"] != d["nonlinear"]["direction"]  # the reason the numbers must be named
    table = next(t for t in _tables(sec) if "both models" in t.caption)
    assert table.columns[1].startswith("linear model") and table.columns[2] == "nonlinear plant"
    flat = " ".join(" ".join(map(str, r)) for r in table.rows)
    for model in ("linear", "nonlinear"):
        assert f"{d[model]['balance_thrust']:.5f}" in flat and f"{d[model]['tuned_thrust']:.5f}" in flat
        assert f"{abs(d[model]['tip_x']):.2f} m" in flat
    text = _text(sec)
    assert "linear model" in text and "nonlinear plant" in text


def test_thrust_settings_rows_and_plot_titles_keep_five_decimals():
    from segctrl.plotting.timeplot import plot_open_loop
    from segctrl.report.sections.controllers import gains_rows
    from segctrl.simulate.openloop import simulate_open_loop

    rows = dict(gains_rows({"thrust": 86.07374, "beta": 0.1, "limits": {"thrust_max": 400.0}}))
    assert rows["thrust"] == "86.07374" and rows["limits.thrust_max"] == "400"
    fig = plot_open_loop(simulate_open_loop(None, thrust=86.07375, beta=0.1, model="linear", n_points=50))
    assert "F_T = 86.07375 N" in fig._suptitle.get_text() and "linear" in fig._suptitle.get_text()


def test_readme_open_loop_text_names_the_model_of_each_number(params):
    """The README's open-loop numbers are the ones the code computes, each beside its model."""
    from pathlib import Path

    from segctrl.analysis import tune_thrust
    from segctrl.plant.ideal import equilibrium_thrust
    from segctrl.simulate.openloop import simulate_open_loop

    text = " ".join((Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8").split())
    start = text.index("**Which model an open-loop number comes from.**")
    para = text[start:text.index("Bad input", start)]
    assert f"{float(equilibrium_thrust(0.1, params, linear=True)):.5f} N" in para
    assert f"{float(equilibrium_thrust(0.1, params, linear=False)):.5f} N" in para
    non = simulate_open_loop(params, thrust=86.07374, beta=0.1).tip
    lin = simulate_open_loop(params, thrust=86.07374, beta=0.1, model="linear").tip
    assert f"**{non.direction}** after {non.x:.2f} m at {non.time:.2f} s" in para
    assert f"**{lin.direction}** after {abs(lin.x):.2f} m at {lin.time:.2f} s" in para
    for model in ("linear", "nonlinear"):
        assert f"{tune_thrust(params, 10.0, 0.1, model).thrust:.5f} N" in para
