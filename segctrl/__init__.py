"""segctrl: control design for two-wheeled self-balancing human transporters.

The public API is re-exported here; heavy dependencies (matplotlib, casadi, osqp,
dask, python-control) are imported only by the functions that need them.
"""

from __future__ import annotations

from segctrl._lazy import lazy_getattr as _lazy_getattr

__version__ = "0.1.0"

from segctrl.design import Design, load_design, parse_design
from segctrl.errors import ControllerError, DesignError, ParameterError, SegctrlError
from segctrl.params import BatchParams, TransporterParams
from segctrl.plant import IdealPlant, energy, equilibrium_thrust

__all__ = [
    "BatchParams",
    "ControllerError",
    "Design",
    "DesignError",
    "IdealPlant",
    "LinearModel",
    "ParameterError",
    "SegctrlError",
    "TransporterParams",
    "__version__",
    "assert_stable",
    "controller_from_design",
    "dlqe",
    "dlqr",
    "energy",
    "equilibrium_thrust",
    "identify",
    "linearize",
    "load_design",
    "lqr",
    "parse_design",
    "reproduce_table2",
    "simulate_open_loop",
    "upright_closed_form",
]

# Lazily resolved public names: name -> module.
_LAZY: dict[str, str] = {
    "LinearModel": "segctrl.linearization",
    "linearize": "segctrl.linearization",
    "upright_closed_form": "segctrl.linearization",
    "simulate_open_loop": "segctrl.simulate.openloop",
    "reproduce_table2": "segctrl.reproduce",
    "lqr": "segctrl.controllers.lq",
    "dlqr": "segctrl.controllers.lq",
    "dlqe": "segctrl.estimation.kalman",
    "controller_from_design": "segctrl.controllers.registry",
    "assert_stable": "segctrl.analysis",
    "identify": "segctrl.identification",
}


__getattr__ = _lazy_getattr(__name__, _LAZY)
