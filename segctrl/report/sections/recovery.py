r"""Recovery from a tilt and a push, per controller, by the one definition of :mod:`segctrl.recovery`.

A probe recovered when the rider is upright for the whole run, the speed stays within the
transporter's top speed and is not running away, and the rider is back within a band of upright by a stated time
after the disturbance (position drift does not count): :class:`~segctrl.recovery.RecoveryCriterion`.
Each controller's boundary is found on a grid (:func:`~segctrl.recovery.find_boundary`),
which reports the largest value below which every probe recovered, the first failure, and
whether every probe above it failed too (monotone); the interval between the two is
refined only while that holds.

Cost: a linear controller runs its probes in batch calls (tilt: 0 .. the dynamic bound
in 40 steps and one step past it, push: 0 .. 2000 N in 40 steps, each refined once by a
sub-grid of 19; ``fast``: 20 steps and 9), well under a second per controller. A controller
without a linear form (the MPCs) is searched on the build's worker processes when it has
them, 6 steps and 3 bisections (10-11 runs per kind, resolution ~0.016 rad and ~42 N;
``fast``: 5 steps and 2 bisections, 8-9 runs), each round of probes in one batch call where
the engine batches it (:func:`segctrl.recovery.evaluate`; the MPCs on the ideal plant), else one
probe at a time.

The tilt grid ends one step past the dynamic bound ``atan(F_max/(a1 g))`` (+ ``beta_max``
with the lean), beyond which no admissible input can bring the rider back: see
:data:`BOUND_ARGUMENT` (shown in the section) and :mod:`segctrl.recovery`.
"""

from __future__ import annotations

from typing import Any

from segctrl.recovery import KINDS, RecoveryCriterion, controller_tilt_bound, recovery_boundary
from segctrl.report.background import Gathered
from segctrl.report.catalog import ControllerEntry, controller_entries, rebuild_controller
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, SectionUnavailable, Table, Unavailable
from segctrl.report.sections.responses import factory_for, plant_for, submit_per_key

__all__ = [
    "BOUND_ARGUMENT",
    "CRITERION",
    "CRITERION_DEFAULT",
    "PUSH_DURATION",
    "PUSH_TIME",
    "THETA_MAX",
    "T_RECOVER",
    "prefetch_recovery",
    "recovery",
    "recovery_job",
    "recovery_section",
    "tilt_probe",
]

#: The report's criterion (the library's defaults).
CRITERION_DEFAULT = RecoveryCriterion()
#: Seconds after the disturbance by which the rider must be balanced again.
T_RECOVER = CRITERION_DEFAULT.time
PUSH_DURATION = CRITERION_DEFAULT.push_duration
PUSH_TIME = CRITERION_DEFAULT.push_time
#: The criterion in words.
CRITERION = CRITERION_DEFAULT.describe()
#: Cap of the tilt bound shown (rad).
THETA_MAX = 1.5

BOUND_ARGUMENT = (
    "The tilt bound atan(F_max/(a1 g)), plus beta_max for a controller that moves the lean, is a dynamic "
    "upper bound, not only a static one. With phi = theta + beta, on level ground without a push, the pitch "
    "equation of the plant gives "
    "theta_dd = b (a1 g sin(phi) - cos(phi) (F_T + b sin(phi) theta_dot^2)) / (a1 c - b^2 cos^2(phi)), so at "
    "theta_dot = 0 theta_dd = b cos(phi) (a1 g tan(phi) - F_T) / (a1 c - b^2 cos^2(phi)). Beyond the bound, "
    "tan(phi) > F_max/(a1 g) for every |beta| <= beta_max, hence theta_dd > 0 for every admissible "
    "|F_T| <= F_max: wherever the pitch rate would turn back towards upright it accelerates away instead, so "
    "theta_dot never turns back, theta only grows and cannot come to rest below pi/2: from rest beyond the "
    "bound every controller tips. The tilt grid ends one step past it.")


def tilt_probe(controller: Any, params: Any) -> float:
    """The dynamic tilt bound of ``controller`` (rad), capped at :data:`THETA_MAX`."""
    return min(controller_tilt_bound(controller, params), THETA_MAX)


def _settings(ctx: ReportContext, linear: bool) -> dict[str, int]:
    fast = ctx.options.fast
    if linear:
        return {"steps": 20 if fast else 40, "refine_points": 9 if fast else 19, "refine_rounds": 1}
    return {"steps": 5 if fast else 6, "refine_points": 1, "refine_rounds": 2 if fast else 3}


def _one(controller: Any, params: Any, kind: str, settings: dict[str, int], plant: Any = None,
         plant_factory: Any = None) -> dict[str, Any]:
    res = recovery_boundary(controller, params, kind, CRITERION_DEFAULT, plant=plant, plant_factory=plant_factory,
                            **settings)
    return res.to_dict()


def recovery_job(args: tuple[str, str, str, Any], kind: str, settings: dict[str, int],
                 plant: Any = None) -> dict[str, Any]:
    """Worker-process job: rebuild the controller from its design and find one kind's boundary."""
    return _one(rebuild_controller(args), args[3], kind, settings, plant)


def prefetch_recovery(ctx: ReportContext, e: ControllerEntry) -> None:
    """Submit a stepped controller's two searches to the build's workers (the plant travels with them)."""
    parts = submit_per_key(ctx, e, recovery_job, KINDS, lambda k: (_settings(ctx, False),))
    if parts is None:
        return
    ctx.cache[f"recovery:{e.key}"] = Gathered(parts, lambda d: {**d, "criterion": CRITERION})


def recovery(ctx: ReportContext, e: ControllerEntry) -> dict[str, Any]:
    """``{"tilt": {...}, "push": {...}, "criterion": str}`` for one controller, computed once per build.

    Each kind holds :meth:`segctrl.recovery.RecoveryBoundary.to_dict`: ``max_recovered``,
    ``first_failure``, ``monotone``, ``probes``, ``bound`` (tilt), ``runs``, and
    ``value`` / ``bracket`` (the same boundary, 0 for "nothing recovered") for older readers.
    """
    def go() -> dict[str, Any]:
        linear = e.controller.linear_form() is not None
        st = _settings(ctx, linear)
        if linear:
            res = {k: _one(e.controller, e.params, k, st, plant_factory=factory_for(ctx)) for k in KINDS}
        else:
            plant = plant_for(ctx, e.params)
            res = {k: _one(e.controller, e.params, k, st, plant=plant) for k in KINDS}
        res["criterion"] = CRITERION
        return res
    return ctx.cached(f"recovery:{e.key}", go)


def _fmt(v: Any, digits: int) -> str:
    return "none" if v is None else f"{v:.{digits}f}"


def _row(label: str, rec: dict[str, Any]) -> list[Any]:
    t, p = rec["tilt"], rec["push"]
    mono = "yes" if t["monotone"] and p["monotone"] else "no: " + "; ".join(
        f"{k} recovers again above its first failure" for k in KINDS if not rec[k]["monotone"])
    return [label, _fmt(t["bound"], 4), _fmt(t["max_recovered"], 4), _fmt(t["first_failure"], 4),
            _fmt(p["max_recovered"], 1), _fmt(p["first_failure"], 1), mono, t["runs"] + p["runs"]]


def _why(rec: dict[str, Any], kind: str) -> str:
    ff = rec[kind]["first_failure"]
    probe = next((q for q in rec[kind]["probes"] if q["value"] == ff), None)
    if probe is None:
        return ""
    words = {"tipped": "tips", "speed": f"exceeds {CRITERION_DEFAULT.speed_max:.2f} m/s",
             "runaway": f"keeps accelerating (|x_dot| growing faster than {CRITERION_DEFAULT.accel_max:g} m/s^2)",
             "band": "is not back in the band in time"}
    return ", ".join(words.get(f, f) for f in probe.get("failed", []))


def recovery_section(ctx: ReportContext) -> Section:
    """Largest recovered tilt and push, and the first failure, for every built controller."""
    sec = Section("recovery", "Recovery from a tilt and a push")
    entries = [e for e in controller_entries(ctx) if e.ok]
    if not entries:
        raise SectionUnavailable("no controller was built")
    sec.text(f"Recovered means: {CRITERION}. Each boundary is found on a grid of probes, nonlinear plant, "
             "actuator limits applied: 'largest recovered' is the largest probe below which every probe "
             "recovered, 'first failure' the smallest probe that did not; the interval between them is refined "
             "only while no probe above a failure recovers (monotone).")
    sec.text(BOUND_ARGUMENT, kind="note")
    rows, summary, why = [], {}, []
    for e in entries:
        rec = recovery(ctx, e)
        rows.append(_row(e.label, rec))
        summary[e.key] = rec
        for k in KINDS:
            w = _why(rec, k)
            if w:
                unit = "rad" if k == "tilt" else "N"
                why.append(f"{e.label}, {k} {rec[k]['first_failure']:.4g} {unit}: {w}")
    sec.add(Table(["controller", "tilt bound (rad)", "largest recovered tilt (rad)", "first failed tilt (rad)",
                   f"largest recovered push (N, {PUSH_DURATION:g} s)", "first failed push (N)", "monotone",
                   "runs"], rows, caption="Recovery boundaries (grid of probes, refined while monotone)"))
    if why:
        sec.text("The first failures: " + "; ".join(why) + ".", kind="note")
    for e in controller_entries(ctx):
        if not e.ok:
            sec.add(Unavailable(e.label, e.unavailable or str(e.error)))
    sec.summary["criterion"] = CRITERION_DEFAULT.to_dict()
    sec.summary["bound_argument"] = BOUND_ARGUMENT
    sec.summary["controllers"] = summary
    return sec
