"""The report's "worst case over the riders": guaranteed and achieved margins of each linear loop.

For every controller with a linear law, its own sampled loop (:func:`segctrl.robust.design_loop.design_loop`:
its dt, its sensors and estimator, its declared delay) over the rider mass of the report's
uncertainty box (the other parameters at the design's values), as ``segctrl robust DESIGN
--params rider_mass`` computes it: the robust stability margin with both bounds
(:func:`segctrl.robust.robstab`; the guarantee by partition of the box,
:mod:`segctrl.robust.partition`) and the worst disk margin at the plant input found by the search
(:func:`segctrl.robust.wcdiskmargin` without its guaranteed bound, which takes 25-65 s per sampled
loop: ``segctrl robust`` computes it). The worst rider's tilt recovery and Bode are drawn beside the
nominal's, and the Monte Carlo's failures are set against the certificate.
"""

from __future__ import annotations

import functools
import time
from typing import Any

from segctrl.analysis.margins import bode_grid, frequency_response
from segctrl.plotting.worstcase import plot_worst_case
from segctrl.report.catalog import ControllerEntry, controller_entries
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, SectionUnavailable, Table, Unavailable
from segctrl.robust import robstab, wcdiskmargin
from segctrl.robust.box import uncertain_box
from segctrl.robust.design_loop import design_loop

__all__ = ["PARAMETER", "prefetch_robust", "robust_entry", "robust_of_design", "robust_section"]

#: The parameter the section varies: the riders' mass, the spread a vehicle meets most.
PARAMETER = "rider_mass"

#: Why a Monte Carlo failure can happen inside a box certified stable.
NOT_COVERED = ("the certificate is of the linear sampled loop over the rider mass alone; the campaign also "
               "draws the initial tilt and pushes (the nonlinear range of the plant), the actuator limits "
               "(saturation), the measurement delay and noise and the other parameters' spread")


def robust_entry(e: ControllerEntry) -> dict[str, Any]:
    """Both stability bounds, the worst disk margin and the worst rider of one controller (JSON-ready;
    the key ``"_figure"`` holds the arrays of the worst-rider figure).

    Raises
    ------
    SectionUnavailable
        For a controller without a linear law or a design file.
    """
    _check_entry(e)
    return robust_of_design(e.design)


def _check_entry(e: ControllerEntry) -> None:
    if e.design is None:
        raise SectionUnavailable("built in Python without a design file: the uncertain loop is built from a design")
    if not e.controller.actuators():
        raise SectionUnavailable("an open loop: no feedback to keep the rider up over the box (it always tips)")
    if e.controller.linear_form() is None:
        raise SectionUnavailable("no linear law (its constraints make it nonlinear): see the Monte Carlo")


def robust_of_design(design: Any) -> dict[str, Any]:
    """:func:`robust_entry`'s result for a design (module level: a worker process computes it from the
    design alone, the same numbers as this process would)."""
    t0 = time.perf_counter()
    box = uncertain_box(design).restricted([PARAMETER])
    dl = design_loop(design, box.box)
    rs = robstab(dl.closed, max_scale=dl.closed.certified_scale)
    inp = next(iter(dl.input_loops), None)
    if inp is None:
        raise SectionUnavailable("no plant input driven by feedback")
    wd = wcdiskmargin(dl.input_loops[inp], certify=False)
    lo, hi = box.box[PARAMETER]
    seconds = time.perf_counter() - t0
    nominal = float(getattr(design.params, PARAMETER))
    disk: dict[str, Any] = {**wd.as_dict(), "input": inp}
    out: dict[str, Any] = {"box": {PARAMETER: [lo, hi]}, "nominal": nominal,
                           "stability_margin": rs.as_dict(), "disk_margin": disk,
                           "notes": [*box.notes, *dl.notes], "seconds": seconds}
    try:  # a figure that cannot be drawn fails its own part only (:func:`_figure`), not the numbers
        out["_figure"] = _figure_data(dl, inp, nominal, disk["worst_params"])
    except Exception as exc:
        out["_figure"] = exc
    return out


def _figure_data(dl: Any, inp: str, nominal: float, worst: dict[str, float]) -> dict[str, Any]:
    """The worst-rider figure's arrays: the tilt responses and loop responses, nominal and worst rider."""
    cases: list[tuple[dict[str, float], str]] = [({}, f"nominal rider ({nominal:.4g} kg)"),
                                                 (worst, f"worst disk margin ({worst[PARAMETER]:.4g} kg)")]
    w = bode_grid(dl.dt)
    thetas, loops = [], []
    t: Any = None
    for values, _ in cases:
        t, th = dl.tilt_response(values)
        a, b, c, d = dl.input_loops[inp].matrices(values)
        thetas.append(th)
        loops.append(frequency_response(a, b, c, d, w, dt=dl.dt).ravel())
    return {"t": t, "thetas": thetas, "w": w, "loops": loops, "labels": [lab for _, lab in cases], "input": inp}


def prefetch_robust(ctx: ReportContext) -> None:
    """Submit each linear controller's worst case (:func:`robust_of_design`) to the build's workers:
    the section then only draws (its computation is a tenth of the build's own CPU)."""
    if ctx.background is None:
        return
    for e in controller_entries(ctx):
        if not e.ok:
            continue
        try:
            _check_entry(e)
        except SectionUnavailable:
            continue  # the section says why
        ctx.cache[f"robust:{e.key}"] = ctx.background.submit(robust_of_design, e.design)


def _result(ctx: ReportContext, e: ControllerEntry) -> dict[str, Any]:
    """The worst case of ``e``: the workers' (:func:`prefetch_robust`) or computed here."""
    _check_entry(e)
    return dict(ctx.cached(f"robust:{e.key}", lambda: robust_of_design(e.design)))


def _fmt(v: Any, digits: int = 4) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


def _figure(ctx: ReportContext, sec: Section, e: ControllerEntry, res: dict[str, Any]) -> None:
    f = res["_figure"]
    if isinstance(f, BaseException):
        raise f
    sec.add(ctx.figure(plot_worst_case(f["t"], f["thetas"], f["w"], f["loops"], f["labels"], input_name=f["input"],
                                       title=f"{e.label}: the worst rider beside the nominal"),
                       f"worst_rider_{e.key}", f"{e.label}: pitch after a 0.1 rad tilt (linear sampled loop) "
                                              f"and the loop broken at {f['input']}, nominal and worst rider"))


def _failures_text(mc: dict[str, Any], key: str, res: dict[str, Any]) -> str | None:
    s = mc.get("controllers", {}).get(key)
    if not s or not s.get("failed"):
        return None
    failed = {k: v for k, v in s["failed"].items() if v}
    if not failed:
        return "no Monte Carlo failure"
    lower = res["stability_margin"]["lower"]
    which = ", ".join(f"{k} {v}" for k, v in failed.items())
    linear = failed.get("unstable_loop", 0)
    tail = (f"; {linear} with an unstable linear loop: from the parameters and delay the certificate does not vary"
            if linear else "; none has an unstable linear loop: nonlinear range and saturation")
    return (f"Monte Carlo failures ({which}) against a loop certified stable up to {lower:.3g}x the rider-mass box: "
            f"{NOT_COVERED}{tail}")


def robust_section(ctx: ReportContext) -> Section:
    """Guaranteed and achieved stability margins, and the worst rider, of every linear controller."""
    sec = Section("worst_case", "Worst case over the riders")
    entries = [e for e in controller_entries(ctx) if e.ok]
    if not entries:
        raise SectionUnavailable("no controller was built")
    sec.text("Each linear controller's own sampled loop (its dt, sensors and estimator, declared delay) over the "
             "rider mass of the report's uncertainty box, the other parameters at the design's values. "
             "'Stable up to' is guaranteed: every rider mass in the box scaled by it keeps the linear loop stable "
             "(proved by partitioning the box, segctrl.robust.partition); 'destabilized at' is achieved: that "
             "rider is unstable when sampled. The worst disk margin is the smallest found by the search; its "
             "guaranteed bound is left to `segctrl robust DESIGN --params rider_mass` (a bound over the box and "
             "every frequency, 25-65 s per sampled loop: more than this report's budget for all of them).")
    rows, summary = [], {}
    mc: dict[str, Any] = ctx.cache.get("montecarlo") or {}
    for e in entries:
        res = sec.part(e.label, functools.partial(_result, ctx, e))
        if res is None:
            continue
        sm, dm = res["stability_margin"], res["disk_margin"]
        lo, hi = res["box"][PARAMETER]
        destab = sm["destabilizing"][PARAMETER] if sm["destabilizing"] else None
        rows.append([e.label, f"{lo:.4g}-{hi:.4g}", _fmt(sm["lower"]), _fmt(sm["upper"]), _fmt(destab),
                     _fmt(sm["gap"], 3), _fmt(dm["nominal"]), _fmt(dm["worst"]),
                     _fmt(dm["worst_params"][PARAMETER]), f"{res['seconds']:.2f}"])
        sec.part(f"{e.label}: worst rider figure", functools.partial(_figure, ctx, sec, e, res))
        text = _failures_text(mc, e.key, res) if mc else None
        if text:
            sec.text(f"{e.label}: {text}.", kind="note")
        if sm["lower"] == 0:
            sec.text(f"{e.label}: no guarantee was reached: the partition's proof does not close on this loop "
                     "(through an estimator, controller and estimator poles close together make its "
                     "eigenvectors too ill-conditioned); the destabilizing rider and the worst disk margin are "
                     "still exact.", kind="note")
        summary[e.key] = {k: v for k, v in res.items() if not k.startswith("_")}
    for e in controller_entries(ctx):
        if not e.ok:
            sec.add(Unavailable(e.label, e.unavailable or str(e.error)))
    if rows:
        sec.add(Table(["controller", "rider mass box (kg)", "stable up to (x box, guaranteed)",
                       "destabilized at (x box)", "destabilizing rider (kg)", "gap", "disk margin nominal",
                       "worst disk margin found", "at rider (kg)", "time (s)"], rows,
                      caption="Worst case over the riders: both stability bounds and the worst disk margin"))
        lowest = min(summary.items(), key=lambda kv: kv[1]["disk_margin"]["worst"])
        worst_rider = lowest[1]["disk_margin"]["worst_params"][PARAMETER]
        sec.text(f"Smallest worst-case disk margin: {ctx_label(entries, lowest[0])} "
                 f"({lowest[1]['disk_margin']['worst']:.3g} at {worst_rider:.4g} kg).")
    sec.summary["parameter"] = PARAMETER
    sec.summary["controllers"] = summary
    return sec


def ctx_label(entries: list[ControllerEntry], key: str) -> str:
    """The label of the entry with ``key``."""
    return next((e.label for e in entries if e.key == key), key)

