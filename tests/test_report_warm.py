"""The build compiles each batched controller's kernels once, on one worker, before its campaign."""

from __future__ import annotations

from types import SimpleNamespace

import segctrl.report.sections.montecarlo as mcsec
from segctrl.design import load_design


def test_one_warm_job_per_batched_controller_with_samples(monkeypatch):
    design = load_design("designs/robust.toml")
    def ctl(**kw):  # a stepped controller: no linear form, and by default (the protocol's) no batch policy
        return SimpleNamespace(**{"linear_form": lambda: None, "batch_policy": lambda: None, **kw})

    batched = SimpleNamespace(controller=ctl(batch_policy=lambda: object()), key="mpc_linear")
    stepped = SimpleNamespace(controller=ctl(), key="ipopt")
    unbudgeted = SimpleNamespace(controller=ctl(batch_policy=lambda: object()), key="nl")
    groups = [([], 10), ([batched], 10), ([stepped], 10), ([unbudgeted], 0)]
    monkeypatch.setattr(mcsec, "_campaign_groups", lambda ctx: (design, {}, groups))
    monkeypatch.setattr(mcsec, "_choice", lambda e: e.key)
    sent = []
    ctx = SimpleNamespace(background=SimpleNamespace(submit=lambda fn, *a, **kw: sent.append((fn, a, kw))))
    mcsec.prefetch_kernels(ctx)
    assert sent == [(mcsec.warm_kernels, (design.text, design.source, design.name, "mpc_linear"),
                     {"fallback": False})]
    mcsec.prefetch_kernels(SimpleNamespace(background=None))  # no workers: nothing to warm


def test_the_warm_job_comes_first(monkeypatch):
    import segctrl.report.prefetch as prefetch_module
    from segctrl.report.prefetch import prefetch

    order = []
    monkeypatch.setattr(prefetch_module, "Background", lambda workers: SimpleNamespace(workers=workers))
    entry = SimpleNamespace(ok=True, controller=SimpleNamespace(linear_form=lambda: None), label="MPC")
    monkeypatch.setattr(prefetch_module, "controller_entries", lambda ctx: [entry])
    monkeypatch.setattr(prefetch_module, "rebuild_args", lambda e: ("t", "s", "n", None))
    monkeypatch.setattr(prefetch_module, "prefetch_kernels", lambda ctx: order.append("kernels"))
    monkeypatch.setattr(prefetch_module, "start_campaign", lambda ctx: order.append("campaign"))
    monkeypatch.setattr(prefetch_module, "prefetch_runs", lambda ctx, e: order.append("runs"))
    monkeypatch.setattr(prefetch_module, "prefetch_recovery", lambda ctx, e: order.append("recovery"))
    monkeypatch.setattr(prefetch_module, "prefetch_sensing", lambda ctx: order.append("sensing"))
    ctx = SimpleNamespace(options=SimpleNamespace(workers=2), background=None)
    prefetch(ctx, ["m:controller_sections", "m:montecarlo_section", "m:recovery_section"])
    assert order == ["kernels", "runs", "recovery", "campaign"]
    # the jobs that need no batch kernel before those that do (recovery searches, Monte Carlo chunks)
    order.clear()
    prefetch(ctx, ["m:controller_sections", "m:montecarlo_section", "m:recovery_section", "m:sensing_section"])
    assert order == ["kernels", "runs", "sensing", "recovery", "campaign"]


def test_warm_kernels_runs_a_one_sample_campaign(monkeypatch, tmp_path):
    seen = {}

    def fake(design, **kw):
        seen.update(kw, name=design.name, exists=kw["store"].parent.is_dir())

    monkeypatch.setattr(mcsec, "run_campaign", fake)  # the name the section calls
    d = load_design("designs/robust.toml")
    mcsec.warm_kernels(d.text, d.source, d.name, "designs/mpc_linear.toml")
    assert seen["samples"] == 1 and seen["controllers"] == ["designs/mpc_linear.toml"] and seen["name"] == "robust"
    assert seen["exists"] and not seen["store"].parent.exists()  # a temporary store, removed after
