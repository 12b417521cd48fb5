"""``segctrl export --target c``: the design's controller as a C99 library in a folder.

Linear controllers (any :class:`~segctrl.controllers.base.DiscreteLinearForm`, a loop on a linear
estimator included) go through :func:`segctrl.export.c_linear.generate_c`, the linear MPC through
:func:`segctrl.export.c_qp.generate_mpc_qp_c` (segctrl's active-set QP, by default) or, with
``mpc_solver="osqp"``, :func:`segctrl.export.c_mpc.generate_mpc_c` (OSQP's embedded code generation), the nonlinear MPC
through :func:`segctrl.export.c_nmpc_own.generate_nmpc_own_c` (segctrl's compiled SQP, by default) or, with
``mpc_solver="casadi"``, :func:`segctrl.export.c_nmpc.generate_nmpc_c` (casadi's code generation of its SQP; not
with IPOPT).
"""

from __future__ import annotations

import os
from pathlib import PurePosixPath
from typing import Any

from segctrl.errors import ParameterError
from segctrl.export import c_linear
from segctrl.export.c_mpc import MPC_W_FIELDS, generate_mpc_c
from segctrl.export.c_nmpc import generate_nmpc_c
from segctrl.export.c_nmpc_own import NONLINEAR_MPC_SOLVERS, generate_nmpc_own_c
from segctrl.export.c_qp import MPC_SOLVERS, generate_mpc_qp_c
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

__all__ = ["NOT_EXPORTABLE", "c_files", "check_mpc_solver", "export_c"]

#: Why a controller type without a linear form has no C export (none left: the linear MPC goes through
#: OSQP's code generation, the nonlinear MPC through casadi's; their own settings may still be refused).
NOT_EXPORTABLE: dict[str, str] = {}


#: Every ``--mpc-solver``: the linear MPC's (:data:`~segctrl.export.c_qp.MPC_SOLVERS`) and the nonlinear
#: MPC's (:data:`~segctrl.export.c_nmpc_own.NONLINEAR_MPC_SOLVERS`); "active_set", segctrl's own solvers, for both.
ALL_MPC_SOLVERS = tuple(dict.fromkeys(MPC_SOLVERS + NONLINEAR_MPC_SOLVERS))


def check_mpc_solver(mpc_solver: str) -> str:
    """``mpc_solver`` if it is one of :data:`ALL_MPC_SOLVERS`, else a ParameterError."""
    if mpc_solver not in ALL_MPC_SOLVERS:
        raise ParameterError(f"mpc_solver = {mpc_solver!r}: expected one of {', '.join(ALL_MPC_SOLVERS)} "
                             f"(the linear MPC: {', '.join(MPC_SOLVERS)}; the nonlinear MPC: "
                             f"{', '.join(NONLINEAR_MPC_SOLVERS)})")
    return mpc_solver


def _mpc_solver_for(controller: Any, mpc_solver: str) -> None:
    """An ExportError where ``mpc_solver`` is not one of this MPC's generated solvers."""
    own = {"mpc_linear": MPC_SOLVERS, "mpc_nonlinear": NONLINEAR_MPC_SOLVERS}.get(controller.name)
    if own is not None and mpc_solver not in own:
        raise ExportError(f"mpc_solver = {mpc_solver!r} does not apply to the {controller.name} controller: "
                          f"expected one of {', '.join(own)}")


def c_files(controller: Any, name: str, precision: str = "double", description: str = "", *,
            mpc_solver: str = "active_set") -> dict[str, str]:
    """The generated files of a controller, or an ExportError saying which controller and why not.

    ``mpc_solver`` picks the MPCs' C: the linear MPC's (:data:`~segctrl.export.c_qp.MPC_SOLVERS`):
    segctrl's active-set QP (default) or OSQP's embedded code; the nonlinear MPC's
    (:data:`~segctrl.export.c_nmpc_own.NONLINEAR_MPC_SOLVERS`): segctrl's SQP (``"active_set"``,
    default) or casadi's generated SQP (``"casadi"``); other controllers ignore it.

    A name whose files would be the export's other files (``example_main``: the example's
    ``example_main.c``) or share their names (``osqp``: OSQP's ``osqp.h``) is refused.
    """
    if f"{name}.c" == "example_main.c":
        raise ExportError(f"the name {name!r}: the library would be {name}.c, the name of the example main loop the "
                          "export writes beside it: choose another name")
    check_mpc_solver(mpc_solver)
    _mpc_solver_for(controller, mpc_solver)
    files = _generated(controller, name, precision, description, mpc_solver)
    own = {f"{name}.c", f"{name}.h"}
    clash = sorted(f for f in files if f not in own and PurePosixPath(f).name in own)
    if clash:
        raise ExportError(f"the name {name!r}: the library's {name}.h and {name}.c would share the names of the "
                          f"generated {clash[0]} (included by file name): choose another name")
    return files


def _generated(controller: Any, name: str, precision: str, description: str, mpc_solver: str) -> dict[str, str]:
    form = controller.linear_form()
    if form is None and controller.name == "mpc_linear":
        if mpc_solver == "osqp":
            return generate_mpc_c(controller, name, precision=precision)
        return generate_mpc_qp_c(controller, name, precision=precision)
    if form is None and controller.name == "mpc_nonlinear":
        if mpc_solver == "casadi":
            return generate_nmpc_c(controller, name, precision=precision)
        return generate_nmpc_own_c(controller, name, precision=precision)
    if form is None:
        why = NOT_EXPORTABLE.get(controller.name, "it has no discrete linear state-space")
        raise ExportError(f"controller {controller.name!r} cannot be exported to C: {why}")
    # looked up on its module when called, so a caller may swap it (the SIL compares a plain float step)
    return c_linear.generate_c(form, controller.limits_, name, precision=precision, description=description,
                               encoder_step=encoder_step(controller))


def export_c(design: Any, out_dir: str | os.PathLike[str], *, precision: str = "double", name: str | None = None,
             force: bool = False, mpc_solver: str = "active_set") -> dict[str, Any]:
    """Write the C library of a design's controller into ``out_dir`` (files written atomically).

    Parameters
    ----------
    design : Design
        A parsed design.
    out_dir : str or Path
        Folder (created if missing; an empty path is refused).
    precision : {"double", "single"}
        C arithmetic and I/O type.
    name : str, optional
        File and symbol prefix (default: the design's name), as a C identifier: a name that is not
        one is renamed with a ``warning:`` line in ``warnings``.
    force : bool
        Replace files in ``out_dir`` that differ from the export's (:func:`write_export`; without
        it such a file is refused and nothing is written).
    mpc_solver : {"active_set", "osqp", "casadi"}
        The MPCs' C: segctrl's own solvers (``"active_set"``, default: the linear MPC's active-set QP,
        the nonlinear MPC's SQP), OSQP's embedded code (the linear MPC's reference) or casadi's
        generated SQP (the nonlinear MPC's reference); checked before any work, ignored for
        other controllers.

    Returns
    -------
    dict
        ``target``, ``name``, ``controller``, ``precision``, ``dt`` (s), ``n_states``, ``files``,
        ``warnings``.

    Raises
    ------
    ParameterError
        An empty ``out_dir`` or ``name``, or an unknown ``mpc_solver``: before any work.
    FileAccessError
        ``out_dir`` cannot be written (a file, a file on its way, no permission): before any work;
        a file there that differs from the export's, without ``force`` (nothing written).
    ExportError
        The controller cannot be exported (which and why).
    """
    check_out_dir(out_dir)  # before any work
    check_mpc_solver(mpc_solver)
    stem, warnings = export_name(name, design.name)
    ctrl = exportable_controller(design, "c")
    warnings += law_warnings(ctrl)
    files = c_files(ctrl, stem, precision, description=f"design '{design.name}', controller {ctrl.name}",
                    mpc_solver=mpc_solver)
    written = write_export(out_dir, files, force=force)
    form = ctrl.linear_form()
    if form is not None:
        fields = list(c_linear.input_fields(form)[0])
    else:
        fields = list(MPC_W_FIELDS)
    return {"target": "c", "name": stem, "controller": ctrl.name, "precision": precision, "dt": float(ctrl.dt),
            "n_states": form.n_states if form is not None else None,
            "measurement": "sensors" if is_sensor_loop(ctrl) else "states", "input_fields": fields,
            "files": written, "warnings": warnings}
