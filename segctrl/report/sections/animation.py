"""Section: an animation of transporter and rider, open loop beside closed loop."""

from __future__ import annotations

from segctrl.plotting.animation import animate_runs
from segctrl.report.catalog import LABELS, controller_entries
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, SectionUnavailable
from segctrl.report.sections.responses import SCENARIO_LABELS, controller_runs, run_dict

__all__ = ["ANIMATION_SCENARIO", "animation_section"]

#: The animated scenario (one of segctrl.simulate.named_scenarios.named_scenarios()).
ANIMATION_SCENARIO = "ride"
#: Feedback controller shown beside the open loop: the first of these that was built.
PREFERENCE = ("lqi", "pid_cascade", "lqr", "mpc_nonlinear", "mpc_linear", "pid_beta")


def animation_section(ctx: ReportContext) -> Section:
    """GIF of the ride scenario: the report's open loop beside a feedback controller."""
    sec = Section("animation", "Animation: open loop beside closed loop")
    if not ctx.options.animation:
        raise SectionUnavailable("skipped (--no-animation)")
    entries = {e.type: e for e in controller_entries(ctx) if e.ok}
    if "open_loop" not in entries:
        raise SectionUnavailable("the report's open loop was not built")
    fb = next((entries[k] for k in PREFERENCE if k in entries), None)
    if fb is None:
        fb = next((e for t, e in entries.items() if t != "open_loop"), None)
    if fb is None:
        raise SectionUnavailable("no feedback controller was built")
    ol = entries["open_loop"]
    runs = []
    for e in (ol, fb):
        res, _ = controller_runs(ctx, e)[ANIMATION_SCENARIO]
        runs.append(run_dict(e.label, res))
    p = ctx.params
    fps = 5 if ctx.options.fast else 8  # 8 frames per simulated second: smooth, and the report's budget
    gif = animate_runs(runs, wheel_radius=p.wheel_radius, com_height=p.com_height, fps=fps,
                       title=f"{SCENARIO_LABELS[ANIMATION_SCENARIO]}: {ol.label} vs {fb.label}")
    who = "the report's open loop" if ol.label.startswith(LABELS["open_loop"]) else ol.label
    sec.text(f"Scenario: {SCENARIO_LABELS[ANIMATION_SCENARIO]}, on the nonlinear plant. The view follows each "
             f"vehicle; ground marks are 1 m apart. Left: {who} (constant thrust and lean), "
             f"right: {fb.label}.")
    sec.add(ctx.animation(gif, "animation", f"Transporter and rider, {ol.label} (left) beside {fb.label} (right), "
                                            f"{fps} frames per simulated second"))
    sec.summary.update({"scenario": ANIMATION_SCENARIO, "controllers": [ol.key, fb.key], "gif_bytes": len(gif)})
    return sec
