"""Section (only on the slip plant): the slip plant and the wheel slip of every closed loop.

Absent on the ideal plant; on any other plant (a user's, say) it says it does not apply.
"""

from __future__ import annotations

import numpy as np

from segctrl.plant.slip import SLIP_SPEED_THRESHOLD as threshold
from segctrl.plant.slip_params import SLIP_PARAMETER_DOCS as docs
from segctrl.report.catalog import controller_entries
from segctrl.report.context import ReportContext
from segctrl.report.document import Section, SectionUnavailable, Table
from segctrl.report.sections.responses import SCENARIO_LABELS, controller_runs, plant_states_wanted, slip_params_of

__all__ = ["slip_section"]


def slip_section(ctx: ReportContext) -> list[Section]:
    """Slip parameters and max |R wheel_rate - x_dot| / slip time per controller and scenario."""
    if ctx.default_plant:
        return []
    if not plant_states_wanted(ctx):
        raise SectionUnavailable(f"the wheel slip is the slip plant's; the closed loops of this report run on the "
                                 f"{ctx.plant_type} plant")
    sec = Section("slip", "The slip plant: wheel slip in the closed loops")
    q = ctx.plant_spec.params if ctx.plant_spec.params is not None else slip_params_of(ctx)
    values = q.to_dict()
    sec.add(Table(["parameter", "value", "unit", "meaning"],
                  [[k, values.get(k), unit, meaning] for k, (unit, meaning) in docs.items()],
                  caption="Tire, ground and motor parameters of the slip plant (the first design's [plant] table)",
                  fmt="{:.6g}"))
    R = float(ctx.params.wheel_radius)
    rows, out = [], {}
    for e in controller_entries(ctx):
        if not e.ok:
            continue
        for name, (res, _) in controller_runs(ctx, e).items():
            ps = res.plant_states
            if ps is None or ps.shape[1] < 6:
                continue
            # plant_states: [x, x_dot, theta, theta_dot, wheel_angle, wheel_rate] with the true
            # ground speed x_dot; res.states is what the wheel encoders see (R * wheel_rate).
            keep = np.isfinite(ps[:, 5])
            slip = np.abs(R * ps[keep, 5] - ps[keep, 1])
            dt = np.diff(res.t[keep], append=res.t[keep][-1])
            slip_time = float(np.sum(dt[slip > threshold]))
            rows.append([e.label, SCENARIO_LABELS[name], float(np.max(slip)), slip_time, bool(res.metrics["tipped"])])
            out.setdefault(e.key, {})[name] = {"max_slip_speed": float(np.max(slip)), "slip_time": slip_time}
    sec.text(f"Slip speed |R wheel_rate - x_dot| (m/s); slip time: time with slip speed above {threshold:g} m/s. "
             "The controllers were designed on the slip plant's design model (the ideal, no-slip closed form) and "
             "are judged here on the slip plant.")
    sec.add(Table(["controller", "scenario", "max slip speed (m/s)", "slip time (s)", "tipped"], rows,
                  caption="Wheel slip per controller and scenario on the slip plant"))
    sec.summary["slip"] = out
    sec.summary["slip_params"] = values
    return [sec]
