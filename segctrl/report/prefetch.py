"""Start a build's slow, independent work on worker processes before the sections run.

Only the controllers without a linear form (the MPCs) need it: the batch engine runs
every linear controller in a fraction of a second, but a stepped controller's scenario
runs, recovery searches and Monte Carlo samples take most of a default build. What is
submitted depends on the sections planned: a build without the recommendation section
runs no recovery search. Anything that cannot be started here is simply computed by its
section later, in this process, which then also reports any error.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from segctrl.report.background import Background
from segctrl.report.catalog import controller_entries, rebuild_args
from segctrl.report.context import ReportContext
from segctrl.report.sections.montecarlo import prefetch_kernels, start_campaign
from segctrl.report.sections.recovery import prefetch_recovery
from segctrl.report.sections.responses import prefetch_runs
from segctrl.report.sections.robust import prefetch_robust
from segctrl.report.sections.sensing import prefetch_sensing

__all__ = ["prefetch"]


def _needs(plan: Sequence[str]) -> dict[str, bool]:
    fns = {spec.rsplit(":", 1)[-1] for spec in plan}
    rec = "recommendation_section" in fns
    return {"runs": rec or "controller_sections" in fns, "montecarlo": rec or "montecarlo_section" in fns,
            "recovery": rec or "recovery_section" in fns, "sensing": "sensing_section" in fns,
            "robust": "robust_section" in fns}


def prefetch(ctx: ReportContext, plan: Sequence[str], announce: Callable[[str], None] | None = None) -> None:
    """Create ``ctx.background`` and submit the stepped controllers' jobs, if there are any.

    Parameters
    ----------
    ctx : ReportContext
    plan : sequence of str
        The "module:function" of every section of the build.
    announce : callable, optional
        Told in one line what starts (the progress display).
    """
    if ctx.options.workers < 1:
        return

    try:
        entries = controller_entries(ctx)
        stepped = [e for e in entries if e.ok and e.controller.linear_form() is None and rebuild_args(e) is not None]
    except Exception:  # the sections will show the error
        return
    needs = _needs(plan)
    if not stepped or not any(needs.values()):
        return
    if announce is not None:
        announce(f"{', '.join(e.label for e in stepped)}: runs start on {ctx.options.workers} worker processes"
                 + ("; Monte Carlo of the linear controllers" if needs["montecarlo"] else ""))
    ctx.background = Background(ctx.options.workers)
    # Order (the pool runs jobs first come, first served): each batched controller's kernels first,
    # then the jobs that need none of them, then those that do. On a first run (empty numba cache)
    # a worker that finished compiling one controller's kernels then does not compile the other's
    # a second time while the other worker is still at it: by the time a recovery search or a
    # Monte Carlo chunk needs them, they are on disk.
    jobs = []
    if needs["montecarlo"]:
        jobs.append(lambda: prefetch_kernels(ctx))
    if needs["runs"]:  # stepped run by run: no batch kernel

        jobs += [lambda e=e: prefetch_runs(ctx, e) for e in stepped]
    if needs["sensing"]:
        jobs.append(lambda: prefetch_sensing(ctx))
    if needs["recovery"]:
        jobs += [lambda e=e: prefetch_recovery(ctx, e) for e in stepped]
    if needs["robust"]:  # the linear controllers' worst cases: computed there, drawn here
        jobs.append(lambda: prefetch_robust(ctx))
    if needs["montecarlo"]:
        jobs.append(lambda: start_campaign(ctx))
    for job in jobs:
        try:
            job()
        except Exception:  # computed (and any error reported) by its section instead
            continue
