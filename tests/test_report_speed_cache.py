"""What keeps the default report within its time budget, checked as behaviour (never timed here).

- the build runs with BLAS on one thread in its own process (the workers have one each) and gives the
  thread count back afterwards;
- a figure is laid out and rendered as PNG at one dpi (one Agg renderer measures its text once);
- the open loop's linear tune is computed once per build and shared by the sections that show it;
- a build records where its time went: CPU per section, worker CPU per kind of job, the time spent
  waiting for the workers.
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from segctrl.report import ReportOptions, build_report
from segctrl.report.document import Section

MODEL = [("The model and its parameters", "segctrl.report.sections.model:model_section")]


def _blas_threads() -> list[int]:
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import scipy.linalg  # noqa: F401  (scipy's own BLAS loaded, so that it is listed)

    return [int(i["num_threads"]) for i in threadpoolctl.threadpool_info() if i.get("user_api") == "blas"]


def test_build_runs_blas_on_one_thread_and_restores_it(tmp_path, monkeypatch):
    import segctrl.report.sections.model as model

    before = _blas_threads()
    seen: list[list[int]] = []

    def section(ctx):
        seen.append(_blas_threads())
        return Section("model", "The model and its parameters")

    monkeypatch.setattr(model, "model_section", section)
    build_report(out_dir=tmp_path / "r", options=ReportOptions(samples=0, workers=0, strict=True), quiet=True,
                 sections=MODEL)
    assert seen and seen[0] and set(seen[0]) == {1}
    assert _blas_threads() == before


def test_build_records_cpu_per_section_and_worker_waits(tmp_path):
    res = build_report(out_dir=tmp_path / "r", options=ReportOptions(samples=0, workers=0, strict=True),
                       quiet=True, sections=MODEL)
    s = res.summary
    assert set(s["section_cpu_s"]) == set(s["section_timings_s"]) == {"The model and its parameters"}
    assert all(v >= 0 for v in s["section_cpu_s"].values())
    assert s["background_wait_s"] == 0.0 and s["background_jobs_cpu_s"] == {}


def _double(x: int) -> int:
    return 2 * x


def test_worker_jobs_report_their_cpu_and_plain_results():
    from segctrl.report.background import Background, timed_job

    value, cpu = timed_job(_double, 21)
    assert value == 42 and cpu >= 0.0
    bg = Background(1)
    try:
        job = bg.submit(_double, 21)
        assert job.resolve() == 42  # the result, not (result, cpu)
        assert job.resolve() == 42
        assert set(bg.job_cpu_s) == {"_double"} and bg.job_cpu_s["_double"] >= 0.0
        assert bg.waited_s >= 0.0
    finally:
        bg.close()


def test_figure_is_laid_out_at_the_png_dpi():
    from PIL import Image

    from segctrl.plotting.freq import plot_bode
    from segctrl.plotting.style import STYLE, render

    assert STYLE["figure.dpi"] == STYLE["savefig.dpi"]
    w = np.logspace(-2, 2, 200)
    ax = plot_bode(w, 10.0 / (1j * w * (1j * w + 1.0)), None, title="bode")
    fig = ax if hasattr(ax, "savefig") else ax.figure
    assert fig.dpi == STYLE["savefig.dpi"]
    png = render(fig, "png")
    width, height = Image.open(io.BytesIO(png)).size
    assert (width, height) == tuple(round(v * STYLE["savefig.dpi"]) for v in fig.get_size_inches())
    assert render(fig, "png") == png  # the same bytes drawn again
    assert render(fig, "svg").startswith(b"<?xml")


def test_open_loop_models_share_the_linear_tune(monkeypatch):
    from types import SimpleNamespace

    import segctrl.report.sections.openloop as openloop
    from segctrl.params import TransporterParams

    calls: list[str] = []

    def tune(params, distance, beta, model):  # a stand-in: the tune itself is tested elsewhere
        calls.append(model)
        return SimpleNamespace(to_dict=lambda: {"thrust": 86.0 + len(model), "tip_time": 3.0})

    monkeypatch.setattr(openloop, "tune_thrust", tune)
    p = TransporterParams()
    given = tune(p, openloop.TASK_DISTANCE, openloop.TASK_BETA, "linear")
    calls.clear()
    shared = openloop.open_loop_on_both_models(p, tuned=given)
    assert calls == ["nonlinear"]  # the linear one given is not computed again
    alone = openloop.open_loop_on_both_models(p)
    assert calls == ["nonlinear", "linear", "nonlinear"]
    assert shared == alone


def test_worst_cases_go_to_the_workers_once_per_linear_design(monkeypatch):
    from types import SimpleNamespace

    import segctrl.report.sections.robust as robust

    def entry(key, design, actuators=("F_T",), linear=True, ok=True):
        ctrl = SimpleNamespace(actuators=lambda: actuators, linear_form=lambda: object() if linear else None)
        return SimpleNamespace(key=key, ok=ok, design=design, controller=ctrl)

    entries = [entry("open_loop", "d0", actuators=()), entry("lqr", "d1"), entry("mpc", "d2", linear=False),
               entry("obj", None), entry("lqi", "d3"), entry("bad", "d4", ok=False)]
    monkeypatch.setattr(robust, "controller_entries", lambda ctx: entries)
    sent = []
    ctx = SimpleNamespace(cache={}, background=SimpleNamespace(submit=lambda fn, *a: sent.append((fn, a)) or a[0]))
    robust.prefetch_robust(ctx)
    assert sent == [(robust.robust_of_design, ("d1",)), (robust.robust_of_design, ("d3",))]
    assert ctx.cache == {"robust:lqr": "d1", "robust:lqi": "d3"}
    robust.prefetch_robust(SimpleNamespace(cache={}, background=None))  # no workers: computed by the section
