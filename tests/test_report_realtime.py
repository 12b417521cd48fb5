"""The MPC's real-time verdict in the report: solve times against the sample period, computed
from the recorded solve times; no placeholder statistics in the settings table."""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.report.catalog import ControllerEntry
from segctrl.report.context import ReportContext, ReportOptions
from segctrl.report.document import Paragraph, Section, Table


@pytest.fixture
def mpc_entry():
    from segctrl.controllers.registry import controller_from_design
    from segctrl.design import load_design, shipped_designs

    d = load_design(shipped_designs()["mpc_linear"])
    return ControllerEntry("mpc_linear", "linear MPC", d, controller_from_design(d), d.params)


def _ctx(tmp_path):
    from segctrl.design import default_design

    return ReportContext([default_design()], ReportOptions(samples=0, fast=True, svg=False), tmp_path)


def test_solve_times_part_compares_with_the_sample_period(tmp_path, mpc_entry):
    from segctrl.report.sections.responses import SCENARIO_LABELS, solve_times_part

    rng = np.random.default_rng(3)
    tilt = rng.uniform(0.1, 5.0, 400)
    ride = np.concatenate((rng.uniform(0.1, 5.0, 390), [25.0, 30.0, 45.0, 21.0, 60.0]))  # ms; 5 over 20 ms
    ctx = _ctx(tmp_path)
    ctx.cache["runs:mpc_linear"] = {"tilt": (None, tilt), "ride": (None, ride), "speed_step": (None, tilt),
                                    "push_step": (None, tilt)}
    ctx.cache["runs_summary:mpc_linear"] = {"fallbacks": 0}
    sec = Section("s", "s")
    solve_times_part(ctx, sec, mpc_entry)
    table = next(b for b in sec.blocks if isinstance(b, Table))
    assert "dt = 20 ms" in table.caption
    rows = {r[0]: r for r in table.rows}
    allt = np.concatenate((tilt, ride))
    row = rows["all nonlinear runs"]
    assert row[1] == allt.size
    assert row[2] == f"{np.median(allt):.3f}" and row[3] == f"{np.percentile(allt, 95):.3f}"
    assert row[4] == f"{allt.max():.3f}" and row[5] == "20"
    assert row[7] == f"{100 * 5 / allt.size:.2f} %"
    assert rows[SCENARIO_LABELS["tilt"]][7] == "0.00 %"
    assert sec.summary["solve_time_ms"]["steps_over_budget"] == pytest.approx(5 / allt.size)
    text = " ".join(b.text for b in sec.blocks if isinstance(b, Paragraph))
    assert "longer than the sample period" in text


def test_settings_table_has_no_placeholder_statistics(tmp_path, mpc_entry):
    from segctrl.report.sections.controllers import _part_gains

    sec = Section("s", "s")
    _part_gains(_ctx(tmp_path), sec, mpc_entry)
    table = next(b for b in sec.blocks if isinstance(b, Table))
    cells = {r[0]: r[1] for r in table.rows}
    assert "solve_time_median_ms" not in cells and "steps" not in cells
    assert all(v != "None" for v in cells.values())
    assert "horizon" in cells and "Solve times" in table.caption
    assert sec.summary["settings"]["steps"] == 0  # summary.json keeps the controller's own summary
