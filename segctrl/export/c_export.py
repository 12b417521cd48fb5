"""``segctrl export --target c``: the design's controller as a C99 library in a folder.

Linear controllers (any :class:`~segctrl.controllers.base.DiscreteLinearForm`, a loop on a linear
estimator included) go through :func:`segctrl.export.c_linear.generate_c`, the linear MPC through
:func:`segctrl.export.c_mpc.generate_mpc_c` (OSQP's embedded code generation), the nonlinear MPC
through :func:`segctrl.export.c_nmpc.generate_nmpc_c` (casadi's code generation of its SQP; not
with IPOPT).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from segctrl.export import c_linear
from segctrl.export.c_mpc import MPC_W_FIELDS, generate_mpc_c
from segctrl.export.c_nmpc import generate_nmpc_c
from segctrl.export.common import ExportError, c_identifier, encoder_step, exportable_controller, is_sensor_loop
from segctrl.io import atomic_write_text, check_writable

__all__ = ["NOT_EXPORTABLE", "c_files", "export_c"]

#: Why a controller type without a linear form has no C export (none left: the linear MPC goes through
#: OSQP's code generation, the nonlinear MPC through casadi's; their own settings may still be refused).
NOT_EXPORTABLE: dict[str, str] = {}


def c_files(controller: Any, name: str, precision: str = "double", description: str = "") -> dict[str, str]:
    """The generated files of a controller, or an ExportError saying which controller and why not."""
    form = controller.linear_form()
    if form is None and controller.name == "mpc_linear":
        return generate_mpc_c(controller, name, precision=precision)
    if form is None and controller.name == "mpc_nonlinear":
        return generate_nmpc_c(controller, name, precision=precision)
    if form is None:
        why = NOT_EXPORTABLE.get(controller.name, "it has no discrete linear state-space")
        raise ExportError(f"controller {controller.name!r} cannot be exported to C: {why}")
    # looked up on its module when called, so a caller may swap it (the SIL compares a plain float step)
    return c_linear.generate_c(form, controller.limits, name, precision=precision, description=description,
                               encoder_step=encoder_step(controller))


def export_c(design: Any, out_dir: str | Path, *, precision: str = "double", name: str | None = None) -> dict[str, Any]:
    """Write the C library of a design's controller into ``out_dir`` (files written atomically).

    Returns
    -------
    dict
        ``target``, ``name``, ``controller``, ``precision``, ``dt`` (s), ``n_states``, ``files``.

    Raises
    ------
    FileAccessError
        ``out_dir`` cannot be written (a file, a file on its way, no permission): before any work.
    ExportError
        The controller cannot be exported (which and why).
    """
    check_writable(out_dir, "out_dir", folder=True)  # before any work
    ctrl = exportable_controller(design, "c")
    stem = c_identifier(name or design.name)
    files = c_files(ctrl, stem, precision, description=f"design '{design.name}', controller {ctrl.name}")
    out = Path(out_dir)
    written = []
    for fname, text in files.items():
        atomic_write_text(out / fname, text)
        written.append(str(out / fname))
    form = ctrl.linear_form()
    if form is not None:
        fields = list(c_linear.input_fields(form)[0])
    else:
        fields = list(MPC_W_FIELDS)
    return {"target": "c", "name": stem, "controller": ctrl.name, "precision": precision, "dt": float(ctrl.dt),
            "n_states": form.n_states if form is not None else None,
            "measurement": "sensors" if is_sensor_loop(ctrl) else "states", "input_fields": fields,
            "files": written}
