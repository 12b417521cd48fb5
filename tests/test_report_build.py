"""Report builds: sections, summary.json, files, atomic publication, escaping of design text."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from segctrl.design import parse_design
from segctrl.report import ReportOptions, build_report
from segctrl.report.builder import SECTIONS, report_name

QUICK = [s for s in SECTIONS if s[1].split(":")[1] in ("model_section", "linearization_section",
                                                       "table2_section", "sensitivity_section",
                                                       "conclusion_section")]
OPTS = ReportOptions(samples=0, animation=False, strict=True)


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "default"
    return build_report(out_dir=out, options=OPTS, quiet=True, sections=QUICK)


def test_files_written(quick_report):
    out = quick_report.out_dir
    assert (out / "index.html").is_file() and (out / "summary.json").is_file()
    figs = sorted(p.name for p in (out / "figures").iterdir())
    assert "table2.png" in figs and "table2.svg" in figs
    assert not [p for p in out.parent.iterdir() if ".partial-" in p.name]


def test_summary_numbers_are_computed(quick_report, params):
    from segctrl.linearization import linearize

    s = json.loads((quick_report.out_dir / "summary.json").read_text())
    secs = s["sections"]
    assert secs["linearization"]["A"] == linearize(params).A.tolist()
    assert {e["entry"] for e in secs["linearization"]["errata"]} == {"A[1,2]", "B[1,1]", "B[3,1]"}
    t2 = secs["table2"]
    assert t2["rows_total"] == 13 and t2["all_ok"] is True
    best = next(r for r in t2["rows"] if r["thrust"] == 86.07374)
    assert best["x"] == pytest.approx(9.9841, rel=0.02) and best["direction"] == "backward"
    assert secs["summary"]["status"] == "partial"  # the closed-loop comparison did not run here
    sens = secs["sensitivity"]
    assert len(sens["points"]) == 18 and sens["law_max_abs_dt"] < 1e-4 and sens["law_max_abs_dx"] < 1e-3
    # each decade of thrust precision buys ln(10)/lambda of upright time (fitted on the simulator points)
    lam = float(max(abs(z) for z in np.linalg.eigvals(linearize(params).A)))
    assert abs(sens["fitted_dt_per_efold"]) == pytest.approx(1.0 / lam, rel=0.02)
    tuned = sens["tuned_thrust"]
    assert tuned["tip_x"] == pytest.approx(10.0, abs=1e-6) and tuned["direction"] == "backward"
    assert s["elapsed_s"] > 0


def test_page_lists_sections_and_gaps(quick_report):
    page = (quick_report.out_dir / "index.html").read_text()
    for title in ("The model and its parameters", "Table 2", "errata"):
        assert title in page
    assert "Not available" in page  # the summary's closed-loop row names what is missing


def test_missing_dependency_section_is_labelled(tmp_path):
    res = build_report(out_dir=tmp_path / "r", options=ReportOptions(samples=0, strict=False), quiet=True,
                       sections=[("Needs a module", "segctrl.report.sections.model:model_section"),
                                 ("Ghost", "segctrl.report.sections.no_such_module:nothing")])
    assert res.sections[0].status == "ok"
    page = res.index.read_text()
    assert "FAILED" in page or "Failed" in page  # an unimportable section module is a bug, not a gap
    assert res.failed == ["nothing"]


def test_design_text_is_escaped(tmp_path):
    evil = '<script>alert(1)</script>'
    d = parse_design(f'name = "{evil}"\ndescription = "a & b <i>"\n[transporter]\nrider_mass = 60.0\n',
                     source="evil.toml")
    res = build_report([d], out_dir=tmp_path / "e", options=OPTS, quiet=True,
                       sections=[("model", "segctrl.report.sections.model:model_section")])
    page = res.index.read_text()
    assert evil not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "a &amp; b &lt;i&gt;" in page
    assert "/" not in report_name([d]) and "<" not in report_name([d])


def test_interrupted_build_keeps_last_good_index(tmp_path, monkeypatch):
    out = tmp_path / "r"
    build_report(out_dir=out, options=OPTS, quiet=True,
                 sections=[("model", "segctrl.report.sections.model:model_section")])
    before = (out / "index.html").read_bytes()

    def interrupted(ctx):
        raise KeyboardInterrupt

    import segctrl.report.sections.model as model

    monkeypatch.setattr(model, "interrupted", interrupted, raising=False)
    with pytest.raises(KeyboardInterrupt):
        build_report(out_dir=out, options=OPTS, quiet=True,
                     sections=[("table2", "segctrl.report.sections.openloop:table2_section"),
                               ("boom", "segctrl.report.sections.model:interrupted")])
    assert (out / "index.html").read_bytes() == before
    assert not (out / "figures" / "table2.png").exists()
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


def test_sigkill_mid_build_keeps_last_good_index(tmp_path):
    out = tmp_path / "r"
    build_report(out_dir=out, options=OPTS, quiet=True,
                 sections=[("model", "segctrl.report.sections.model:model_section")])
    before = (out / "index.html").read_bytes()
    (tmp_path / "slowsec.py").write_text(textwrap.dedent("""
        import time
        from pathlib import Path
        def slow(ctx):
            Path(ctx.out_dir, "figures", "half.png").write_bytes(b"partial")
            Path(ctx.out_dir.parent, "started").write_text("1")
            time.sleep(60)
    """))
    code = ("from segctrl.report import build_report, ReportOptions;"
            f"build_report(out_dir={str(out)!r}, options=ReportOptions(samples=0), quiet=True,"
            "sections=[('model','segctrl.report.sections.model:model_section'),('slow','slowsec:slow')])")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(Path(__file__).parents[1]),
                                                       os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "started").exists():
            assert proc.poll() is None and time.monotonic() < deadline, "build did not reach the slow section"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (out / "index.html").read_bytes() == before
    assert not (out / "figures" / "half.png").exists()


def test_rebuild_removes_stale_figures(tmp_path):
    out = tmp_path / "r"
    build_report(out_dir=out, options=OPTS, quiet=True,
                 sections=[("t2", "segctrl.report.sections.openloop:table2_section")])
    assert (out / "figures" / "table2.png").exists()
    build_report(out_dir=out, options=OPTS, quiet=True,
                 sections=[("model", "segctrl.report.sections.model:model_section")])
    assert not (out / "figures" / "table2.png").exists()


def test_bad_options():
    from segctrl.errors import ParameterError

    with pytest.raises(ParameterError, match="samples"):
        ReportOptions(samples=-1)
    with pytest.raises(ParameterError, match="plant"):
        ReportOptions(plant="ice")


def test_transfer_function_table_from_the_model(tmp_path, params):
    res = build_report(out_dir=tmp_path / "r", options=OPTS, quiet=True,
                       sections=[("poles", "segctrl.report.sections.openloop:poles_section")])
    tfs = json.loads((res.out_dir / "summary.json").read_text())["sections"]["open-loop-poles"]["transfer_functions"]
    assert set(tfs) == {"F_T->theta", "F_T->x", "beta->theta", "beta->x"}
    p = params
    z = np.sqrt(p.rider_mass * p.com_height * p.gravity / (p.rider_mass * p.com_height**2 + p.rider_inertia))
    fx = tfs["F_T->x"]
    assert fx["non_minimum_phase"] is True
    assert sorted(w["re"] for w in fx["zeros"]) == pytest.approx([-z, z], rel=1e-9)
    assert all(not tfs[k]["non_minimum_phase"] for k in ("F_T->theta", "beta->theta", "beta->x"))
    page = res.index.read_text()
    assert "Open-loop transfer functions" in page and "parity interlacing" in page
