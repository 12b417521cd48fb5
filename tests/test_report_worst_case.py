"""The report's worst case over the riders: both bounds per linear controller, the worst rider drawn."""

from __future__ import annotations

import json

import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS

pytest.importorskip("clarabel")

SECTION = [s for s in SECTIONS if s[1].endswith(":robust_section")]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "worst"
    opts = ReportOptions(samples=0, animation=False, strict=True,
                         controllers=["open_loop", "lqr", "pid_beta", "mpc_linear"])
    return build_report(out_dir=out, options=opts, quiet=True, sections=SECTION)


def test_both_bounds_and_the_worst_rider_per_linear_controller(report) -> None:
    summary = json.loads((report.out_dir / "summary.json").read_text())["sections"]["worst_case"]
    lqr = summary["controllers"]["lqr"]
    sm, dm = lqr["stability_margin"], lqr["disk_margin"]
    # the guarantee sits below the destabilizing rider, within the partition's tolerance
    assert sm["upper"] is not None and 0.95 * sm["upper"] <= sm["lower"] <= sm["upper"]
    assert sm["destabilizing"]["rider_mass"] > lqr["box"]["rider_mass"][1]
    assert 0 < dm["worst"] <= dm["nominal"]
    assert lqr["box"]["rider_mass"][0] <= dm["worst_params"]["rider_mass"] <= lqr["box"]["rider_mass"][1]
    # the MPC has no linear law: said on the page, not computed
    assert "mpc_linear" not in summary["controllers"] and "open_loop" not in summary["controllers"]
    html = (report.out_dir / "index.html").read_text()
    assert "Worst case over the riders" in html and "no linear law" in html and "an open loop" in html
    figs = {p.name for p in (report.out_dir / "figures").iterdir()}
    assert "worst_rider_lqr.png" in figs and "worst_rider_pid_beta.png" in figs
