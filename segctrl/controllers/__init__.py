"""Controllers: one protocol (design, reset, step, linear form) for all of them.

Classes are imported lazily (``from segctrl.controllers import LQR`` works), so that
importing the package stays light.
"""

from __future__ import annotations

from segctrl._lazy import lazy_getattr as _lazy_getattr
from segctrl.controllers.base import Controller, DiscreteLinearForm, InputLimits, LinearController

__all__ = [
    "CONTROLLER_TYPES",
    "LQI",
    "LQR",
    "CascadePID",
    "Controller",
    "DiscreteLinearForm",
    "InputLimits",
    "LinearController",
    "LinearMPC",
    "NonlinearMPC",
    "OpenLoop",
    "PIDBeta",
    "PolePlacement",
    "StateSpaceController",
    "controller_from_design",
    "dlqr",
    "lqr",
]

_LAZY: dict[str, str] = {
    "LQR": "segctrl.controllers.lq",
    "lqr": "segctrl.controllers.lq",
    "dlqr": "segctrl.controllers.lq",
    "OpenLoop": "segctrl.controllers.open_loop",
    "LQI": "segctrl.controllers.lqi",
    "PolePlacement": "segctrl.controllers.placement",
    "PIDBeta": "segctrl.controllers.pid",
    "CascadePID": "segctrl.controllers.cascade",
    "LinearMPC": "segctrl.controllers.mpc_linear",
    "NonlinearMPC": "segctrl.controllers.mpc_nonlinear",
    "StateSpaceController": "segctrl.controllers.statespace",
    "CONTROLLER_TYPES": "segctrl.controllers.registry",
    "controller_from_design": "segctrl.controllers.registry",
}


__getattr__ = _lazy_getattr(__name__, _LAZY)
