r"""The export's output units: the generated code's first output as thrust, wheel torque or motor current.

segctrl's controllers command the thrust :math:`F_T` (N). A drive is commanded in wheel torque
or in motor current; ``segctrl export --target c --output-units UNITS`` writes the library so
that its first output is already in those units, by the drive's conversions
(:mod:`segctrl.plant.motor`, the one implementation of each):

==================  =================  ==========  ==============================================
``--output-units``  output member      unit        conversion from the thrust
==================  =================  ==========  ==============================================
``thrust``          ``F_T``            N           none (the default: the export as it always was)
``wheel_torque``    ``wheel_torque``   N m         :math:`\tau = F_T R` (both wheels)
``motor_current``   ``motor_current``  A           :math:`I = F_T R / k_t`
==================  =================  ==========  ==============================================

with the design's wheel radius R and its ``[plant]`` ``torque_constant`` k_t (N m/A at the
wheel, both wheels; 1.2 N m/A, :data:`~segctrl.plant.motor.DEFAULT_TORQUE_CONSTANT`, when the
design gives none, with a warning). The controller is unchanged: its linear form's thrust row
(``Cc``, ``Dc``, ``u0``) and the thrust limits are multiplied by the scale s (N m or A per N)
and its anti-windup column divided by it, so that ``Aw (u_sat - u)`` is the same; the C step
then computes s times the thrust it computed before (the same operations on scaled
constants). Linear controllers only (the MPCs' C keeps the thrust).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from segctrl.controllers.input_limits import InputLimits
from segctrl.errors import ParameterError
from segctrl.export import c_linear
from segctrl.export.c_parts import U_DOCS, U_FIELDS
from segctrl.export.common import (
    ExportError,
    check_out_dir,
    encoder_step,
    export_name,
    exportable_controller,
    is_sensor_loop,
    law_warnings,
    write_export,
)
from segctrl.plant.motor import DEFAULT_TORQUE_CONSTANT, torque_to_current
from segctrl.plant.registry import plant_spec
from segctrl.validation import Choice

__all__ = ["OUTPUT_UNITS", "OutputUnits", "check_output_units", "export_c_in_units", "output_units",
           "scaled_form", "scaled_limits"]

#: The choices of ``--output-units``.
OUTPUT_UNITS: tuple[str, ...] = ("thrust", "wheel_torque", "motor_current")
UNITS_CHOICE = Choice(OUTPUT_UNITS)


@dataclass(frozen=True)
class OutputUnits:
    """The first output of the generated code: its member name, unit, scale from the thrust, and the why.

    Attributes
    ----------
    kind : {"thrust", "wheel_torque", "motor_current"}
    scale : float
        Output per newton of thrust (1; R in N m/N; R / k_t in A/N).
    conversion : str
        The stated conversion, with its numbers.
    """

    kind: str = "thrust"
    scale: float = 1.0
    conversion: str = "F_T (N), as computed"

    @property
    def field(self) -> str:
        """The output member's name."""
        return {"thrust": U_FIELDS[0], "wheel_torque": "wheel_torque", "motor_current": "motor_current"}[self.kind]

    @property
    def unit(self) -> str:
        return {"thrust": "N", "wheel_torque": "N m", "motor_current": "A"}[self.kind]

    @property
    def doc(self) -> str:
        """The member's documentation in the header and the README."""
        if self.kind == "thrust":
            return U_DOCS[0]
        return f"{self.kind.replace('_', ' ')} ({self.unit}) = {self.conversion}, after the limits"

    @property
    def setter(self) -> str:
        """The README's name of the actuator call."""
        return {"thrust": "set_thrust", "wheel_torque": "set_wheel_torque", "motor_current": "set_motor_current"}[
            self.kind]

    @property
    def macro(self) -> str:
        """The header macro of the output's limit."""
        return {"thrust": "THRUST_MAX", "wheel_torque": "WHEEL_TORQUE_MAX", "motor_current": "CURRENT_MAX"}[
            self.kind]


def check_output_units(value: Any) -> str:
    """``--output-units``: one of :data:`OUTPUT_UNITS` (ParameterError naming the allowed ones)."""
    return UNITS_CHOICE.check("--output-units", value, error=ParameterError)


def output_units(kind: str, design: Any) -> tuple[OutputUnits, list[str]]:
    """The output units of ``kind`` for ``design`` (its wheel radius and torque constant), and warnings.

    Returns
    -------
    units : OutputUnits
    warnings : list of str
        ``warning:`` lines (the default torque constant used).
    """
    kind = check_output_units(kind)
    R = float(design.params.wheel_radius)
    if kind == "thrust":
        return OutputUnits(), []
    if kind == "wheel_torque":
        return OutputUnits(kind, R, f"F_T R, R = {R:g} m"), []
    drive = dict(plant_spec(design).drive)
    warnings = []
    k_t = drive.get("torque_constant")
    if k_t is None:
        k_t = DEFAULT_TORQUE_CONSTANT
        warnings.append(f"warning: --output-units motor_current: the design gives no [plant] torque_constant; "
                        f"k_t = {k_t:g} N m/A (segctrl.plant.motor.DEFAULT_TORQUE_CONSTANT) is used")
    k_t = float(k_t)
    return OutputUnits(kind, torque_to_current(R, k_t), f"F_T R / k_t, R = {R:g} m, k_t = {k_t:g} N m/A"), warnings


def scaled_form(form: Any, scale: float) -> Any:
    """The controller's form with its thrust output multiplied by ``scale`` (anti-windup kept equal)."""
    if scale == 1.0:
        return form
    Cc, Dc, u0 = np.array(form.Cc, dtype=float), np.array(form.Dc, dtype=float), np.array(form.u0, dtype=float)
    Aw = np.array(form.Aw, dtype=float)
    Cc[0] *= scale
    Dc[0] *= scale
    u0[0] *= scale
    Aw[:, 0] /= scale
    return dataclasses.replace(form, Cc=Cc, Dc=Dc, u0=u0, Aw=Aw)


def scaled_limits(limits: InputLimits, scale: float) -> InputLimits:
    """The limits with the thrust's magnitude and rate multiplied by ``scale``."""
    if scale == 1.0:
        return limits
    return dataclasses.replace(limits, thrust_max=limits.thrust_max * scale,
                               thrust_rate_max=limits.thrust_rate_max * scale)


def export_c_in_units(design: Any, out_dir: str | os.PathLike[str], units: str, *, precision: str = "double",
                      name: str | None = None, force: bool = False) -> dict[str, Any]:
    """:func:`segctrl.export.c_export.export_c` of a linear controller with its output in ``units``.

    Returns
    -------
    dict
        As export_c's, plus ``output_units`` and ``conversion``.

    Raises
    ------
    ExportError
        A controller without a linear form (the MPCs: their C keeps the thrust).
    """
    check_out_dir(out_dir)
    out, warnings = output_units(units, design)
    stem, name_warnings = export_name(name, design.name)
    ctrl = exportable_controller(design, "c")
    warnings = [*warnings, *law_warnings(ctrl)]
    form = ctrl.linear_form()
    if form is None:
        raise ExportError(f"--output-units {units}: controller {ctrl.name!r} has no linear form; its C commands the "
                          "thrust (--output-units thrust)")
    files = c_linear.generate_c(scaled_form(form, out.scale), scaled_limits(ctrl.limits_, out.scale), stem,
                                precision=precision, description=f"design '{design.name}', controller {ctrl.name}, "
                                f"output {out.field} ({out.unit}) = {out.conversion}",
                                encoder_step=encoder_step(ctrl), output=out)
    written = write_export(out_dir, files, force=force)
    return {"target": "c", "name": stem, "controller": ctrl.name, "precision": precision, "dt": float(ctrl.dt),
            "n_states": form.n_states, "measurement": "sensors" if is_sensor_loop(ctrl) else "states",
            "input_fields": list(c_linear.input_fields(form)[0]), "files": written,
            "output_units": out.kind, "output_field": out.field, "conversion": out.conversion,
            "output_scale": out.scale, "warnings": [*name_warnings, *warnings]}
