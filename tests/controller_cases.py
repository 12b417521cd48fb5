"""The controllers every contract test runs over: (id, factory) pairs.

Add a new controller type here (the MPC issue appends its own) and the whole contract
suite in tests/test_controllers_contract.py runs over it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from segctrl.params import TransporterParams


def _lqr(**kw: Any) -> Callable[[], Any]:
    def make() -> Any:
        from segctrl.controllers.lq import LQR

        return LQR(TransporterParams(), **kw)

    return make


def _make(kind: str, **kw: Any) -> Callable[[], Any]:
    def make() -> Any:
        from segctrl.controllers.registry import controller_class

        return controller_class(kind)(TransporterParams(), **kw)

    return make


def _open_loop() -> Any:
    from segctrl.controllers.open_loop import OpenLoop

    return OpenLoop()


def _mpc(kind: str, **kw: Any) -> Callable[[], Any]:
    def make() -> Any:
        if kind == "linear":
            from segctrl.controllers.mpc_linear import LinearMPC

            return LinearMPC(TransporterParams(), **kw)
        from segctrl.controllers.mpc_nonlinear import NonlinearMPC

        return NonlinearMPC(TransporterParams(), **kw)

    return make


#: (id, zero-argument factory, is_feedback): feedback controllers must balance.
CASES: list[tuple[str, Callable[[], Any], bool]] = [
    ("lqr", _lqr(), True),
    ("lqr_continuous", _lqr(discrete=False), True),
    ("lqr_both_inputs", _lqr(inputs="F_T+beta"), True),
    ("lqi", _make("lqi"), True),
    ("lqi_both_inputs", _make("lqi", inputs="F_T+beta"), True),
    ("pole_placement", _make("pole_placement"), True),
    ("pid_beta", _make("pid_beta"), True),
    ("pid_beta_report_thrust", _make("pid_beta", thrust=86.07374, setpoint=0.02, derivative_weight=0.5), True),
    ("pid_cascade", _make("pid_cascade"), True),
    ("pid_cascade_lean", _make("pid_cascade", beta=0.05), True),
    ("open_loop", _open_loop, False),
    ("mpc_linear", _mpc("linear"), True),
    ("mpc_nonlinear", _mpc("nonlinear"), True),
]


def run_closed_loop(ctrl: Any, *, theta0: float = 0.1, t_end: float = 30.0,
                    push: tuple[float, float, float] = (0, 0, 0),
                    speed: Callable[[float], float] | None = None, substeps: int = 5,
                    params: TransporterParams | None = None) -> dict[str, Any]:
    """Sampled-data loop on the NONLINEAR plant: controller at dt, ZOH, RK4 substeps.

    A plain reference loop over ``ctrl.step`` (independent of the closed-loop engine).
    push = (force N, duration s, start time s) on the rider's COM.
    """
    import numpy as np

    from segctrl.plant.ideal import ideal_rhs

    p = params or TransporterParams()
    s = np.array([0.0, 0.0, theta0, 0.0])
    ctrl.reset()
    n = round(t_end / ctrl.dt)
    h = ctrl.dt / substeps
    force, duration, start = push
    xs, us = [], []
    for k in range(n):
        t = k * ctrl.dt
        r = 0.0 if speed is None else speed(t)
        u = np.asarray(ctrl.step(s, t, r), dtype=float)
        u = np.clip(u, -ctrl.limits.upper, ctrl.limits.upper)
        for j in range(substeps):
            tt = t + j * h
            f = force if start <= tt + 0.5 * h < start + duration else 0.0
            k1 = ideal_rhs(s, u, p, f)
            k2 = ideal_rhs(s + 0.5 * h * k1, u, p, f)
            k3 = ideal_rhs(s + 0.5 * h * k2, u, p, f)
            k4 = ideal_rhs(s + h * k3, u, p, f)
            s = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(s)
        us.append(u)
        if abs(s[2]) >= np.pi / 2:
            break
    X = np.array(xs)
    return {"t": ctrl.dt * (1 + np.arange(len(X))), "states": X, "inputs": np.array(us),
            "tipped": bool(abs(X[-1, 2]) >= np.pi / 2), "time_upright": len(X) * ctrl.dt}
