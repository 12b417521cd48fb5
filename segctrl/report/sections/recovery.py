"""The largest recoverable initial tilt and push of a controller, on the nonlinear plant.

"Recovered" means: the rider never tips (|theta| < pi/2) within ``T_RECOVER`` seconds
and is settled by then (|theta| back within the engine's 0.01 rad band for good). The
tilt test starts at rest from theta0; the push test starts upright at rest and pushes
the rider's COM forward with a force held for ``PUSH_DURATION`` seconds at
``PUSH_TIME``.

Linear controllers are evaluated on a grid in one call of the batch engine, then on a
finer grid between the last recovered and the first failed value; the result is the
largest value below which *every* grid point recovered (so a non-monotone region is not
skipped over). Controllers without a linear form (the MPCs) are stepped run by run, so
they are bisected (which assumes monotone recoverability) with fewer runs, on the build's
worker processes when it has them; the tilt search probes the static bound first.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from segctrl.report.catalog import ControllerEntry
from segctrl.report.context import ReportContext

__all__ = ["PUSH_DURATION", "PUSH_TIME", "T_RECOVER", "bisect_one", "prefetch_recovery", "recovery", "tilt_probe"]

T_RECOVER = 6.0
PUSH_DURATION = 0.2
PUSH_TIME = 1.0
#: Search ranges: theta0 (rad) and push force (N).
THETA_MAX = 1.5
PUSH_MAX = 2000.0


def _recovered(metrics: dict[str, Any]) -> np.ndarray:
    tipped = np.asarray(metrics["tipped"], dtype=bool)
    settled = np.isfinite(np.asarray(metrics["settling_time"], dtype=float))
    return ~tipped & settled


def _scenario(kind: str, value: float) -> Any:
    from segctrl.simulate.closedloop import Push, Scenario
    if kind == "tilt":
        return Scenario(t_end=T_RECOVER, theta0=float(value))
    return Scenario(t_end=T_RECOVER, pushes=(Push(float(value), PUSH_DURATION, PUSH_TIME),))


def _largest(values: np.ndarray, ok: np.ndarray) -> tuple[float, int]:
    """Largest value with every grid point up to it recovered; index of the first failure."""
    bad = np.nonzero(~ok)[0]
    first_bad = int(bad[0]) if bad.size else len(values)
    return (float(values[first_bad - 1]) if first_bad > 0 else 0.0), first_bad


def _grid_search(ctx: ReportContext, e: ControllerEntry, factory: Any) -> dict[str, Any]:
    from segctrl.simulate.closedloop import simulate_batch
    n1, n2 = (21, 11) if ctx.options.fast else (61, 41)
    grids = {"tilt": np.linspace(0.0, THETA_MAX, n1), "push": np.linspace(0.0, PUSH_MAX, n1)}
    out: dict[str, Any] = {}
    for stage in (1, 2):
        scen, owners = [], []
        for kind, g in grids.items():
            scen += [_scenario(kind, v) for v in g]
            owners += [kind] * len(g)
        kw = {} if factory is None else {"plant_factory": factory}
        b = simulate_batch(e.controller, e.params, scen, **kw)
        ok = _recovered(b.metrics)
        owners_a = np.array(owners)
        new = {}
        for kind, g in grids.items():
            best, first_bad = _largest(g, ok[owners_a == kind])
            out[kind] = {"value": best, "resolution": float(g[1] - g[0]) if len(g) > 1 else 0.0,
                         "bracket": [best, float(g[first_bad]) if first_bad < len(g) else None],
                         "runs": out.get(kind, {}).get("runs", 0) + len(g)}
            if stage == 1 and first_bad < len(g):
                lo = g[first_bad - 1] if first_bad > 0 else g[0]
                new[kind] = np.linspace(lo, g[first_bad], n2)
        if not new:
            break
        grids = new
    return out


def tilt_probe(controller: Any, params: Any) -> float:
    """Where the tilt bisection probes first (rad): the static bound ``atan(F_max/(a1 g))``, plus
    ``beta_max`` when the controller drives beta, capped at :data:`THETA_MAX`.

    Beyond it no admissible constant input holds the rider's lean (the equilibrium needs
    ``F_T = a1 g tan(theta + beta)``), so that is where recoverability usually ends;
    the first run checks it and the search continues on whichever side it found.
    """
    lim = controller.limits
    a1 = params.base_mass + params.wheel_inertia / params.wheel_radius**2 + params.rider_mass
    if not np.isfinite(lim.thrust_max):
        return THETA_MAX
    bound = float(np.arctan(lim.thrust_max / (a1 * params.gravity)))
    try:
        inputs = str(controller.summary().get("inputs", "F_T"))
    except Exception:  # a controller without a summary: F_T only
        inputs = "F_T"
    if "beta" in inputs and np.isfinite(lim.beta_max):
        bound += float(lim.beta_max)
    return min(bound, THETA_MAX)


def bisect_one(controller: Any, params: Any, kind: str, iters: int, plant: Any = None) -> dict[str, Any]:
    """Bisect the largest recoverable value of one kind ("tilt" or "push") for one controller.

    The tilt search probes :func:`tilt_probe` first and bisects the side that contains the
    boundary; the push search bisects [0, :data:`PUSH_MAX`].
    """
    from segctrl.simulate.closedloop import simulate

    def ok(v: float) -> bool:
        controller.reset()
        r = simulate(controller, params, _scenario(kind, v), plant=plant)
        return bool(_recovered({k: np.atleast_1d(r.metrics[k]) for k in ("tipped", "settling_time")})[0])

    if not ok(0.0):
        return {"value": 0.0, "resolution": None, "bracket": [0.0, 0.0], "runs": 1}
    lo, hi, runs = 0.0, (THETA_MAX if kind == "tilt" else PUSH_MAX), 1
    if kind == "tilt":
        probe = tilt_probe(controller, params)
        runs += 1
        if ok(probe):
            lo = probe
        else:
            hi = probe
    if lo == hi:  # recovered at the top of the range
        return {"value": lo, "resolution": 0.0, "bracket": [lo, None], "runs": runs,
                "method": "bisection (assumes monotone recoverability)"}
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        runs += 1
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return {"value": lo, "resolution": hi - lo, "bracket": [lo, hi], "runs": runs,
            "method": "bisection (assumes monotone recoverability)"}


def bisect_job(args: tuple[str, str, str, Any], kind: str, iters: int, plant: Any = None) -> dict[str, Any]:
    """Worker-process job: rebuild the controller from its design and bisect one kind (on ``plant``)."""
    from segctrl.report.catalog import rebuild_controller

    return bisect_one(rebuild_controller(args), args[3], kind, iters, plant)


CRITERION = (f"no tip within {T_RECOVER:g} s and settled (|theta| within 0.01 rad for good); "
             f"push: forward, {PUSH_DURATION:g} s at t = {PUSH_TIME:g} s, from upright rest")
KINDS = ("tilt", "push")


def _iters(ctx: ReportContext, kind: str) -> int:
    """Halvings of a stepped controller's search: the tilt's bracket [0, probe] is about half the
    push's relative range, so one fewer gives it the same resolution (~0.025 rad; push 31 N)."""
    n = 4 if ctx.options.fast else 6
    return n - 1 if kind == "tilt" else n


def prefetch_recovery(ctx: ReportContext, e: ControllerEntry) -> None:
    """Submit a stepped controller's two searches to the build's workers (the plant travels with them)."""
    from segctrl.report.background import Gathered
    from segctrl.report.sections.responses import submit_per_key

    parts = submit_per_key(ctx, e, bisect_job, KINDS, lambda k: (_iters(ctx, k),))
    if parts is None:
        return
    ctx.cache[f"recovery:{e.key}"] = Gathered(parts, lambda d: {**d, "criterion": CRITERION})


def recovery(ctx: ReportContext, e: ControllerEntry) -> dict[str, Any]:
    """``{"tilt": {...}, "push": {...}}`` for one controller, computed once per build.

    Each entry has ``value`` (rad or N), ``resolution``, ``bracket`` [recovered, failed]
    and ``runs`` (closed-loop runs spent).
    """
    from segctrl.report.sections.responses import factory_for, plant_for

    def go() -> dict[str, Any]:
        if e.controller.linear_form() is not None:
            res = _grid_search(ctx, e, factory_for(ctx))
        else:
            plant = plant_for(ctx, e.params)
            res = {k: bisect_one(e.controller, e.params, k, _iters(ctx, k), plant) for k in KINDS}
        res["criterion"] = CRITERION
        return res
    return ctx.cached(f"recovery:{e.key}", go)
