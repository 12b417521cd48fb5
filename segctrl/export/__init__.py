"""From design to device: a design's controller as MATLAB data, python-control systems and C code.

- :func:`segctrl.export.matlab.export_matlab`: a .mat file (plant, controller state-space,
  gains, limits, parameters) and a .m script rebuilding them as ``ss`` objects;
- :func:`segctrl.export.c_linear.generate_c`: a self-contained C99 library for every linear
  controller (anything with a :class:`~segctrl.controllers.base.DiscreteLinearForm`);
  :func:`segctrl.export.c_qp.generate_mpc_qp_c`: the linear MPC on segctrl's own active-set QP (the
  default), :func:`segctrl.export.c_mpc.generate_mpc_c`: around OSQP's embedded solver;
  :func:`segctrl.export.c_nmpc_own.generate_nmpc_own_c`: the nonlinear MPC on segctrl's own SQP (the
  default), :func:`segctrl.export.c_nmpc.generate_nmpc_c`: around casadi's generated SQP;
- :mod:`segctrl.export.build`: compiling it with the system C compiler and loading it (ctypes);
- :mod:`segctrl.export.sil`: software in the loop, the compiled controller on the nonlinear plant.

The python-control side is :meth:`segctrl.linearization.LinearModel.to_control` and
:meth:`segctrl.controllers.base.Controller.to_control`.
"""

from __future__ import annotations

from segctrl._lazy import lazy_getattr as _lazy_getattr

_LAZY = {
    "CompiledController": "segctrl.export.build",
    "ExportError": "segctrl.export.common",
    "export_c": "segctrl.export.c_export",
    "export_matlab": "segctrl.export.matlab",
    "generate_c": "segctrl.export.c_linear",
    "generate_mpc_c": "segctrl.export.c_mpc",
    "generate_mpc_qp_c": "segctrl.export.c_qp",
    "generate_nmpc_c": "segctrl.export.c_nmpc",
    "generate_nmpc_own_c": "segctrl.export.c_nmpc_own",
    "run_sil": "segctrl.export.sil",
}
__all__ = sorted(_LAZY)
__getattr__ = _lazy_getattr(__name__, _LAZY)
