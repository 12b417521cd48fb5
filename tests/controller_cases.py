"""The controllers every contract test runs over: (id, factory) pairs.

Add a new controller type here and the whole contract
suite in tests/test_controllers_contract.py runs over it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from segctrl.params import TransporterParams

#: The shipped firmware tune (examples/refloat_transporter.xml): the refloat type's case.
EXAMPLE_TUNE = Path(__file__).resolve().parents[1] / "examples" / "refloat_transporter.xml"


def _refloat_at(hertz: int) -> Any:
    """The shipped tune at ``hertz`` (its integral per loop rescaled), in a temporary file: the contract tests
    run the plant at 5 ms, so the case's loop is 200 Hz (the shipped tune's 500 Hz needs the 1 ms step)."""
    import tempfile

    from segctrl.controllers.refloat import Refloat

    text = EXAMPLE_TUNE.read_text(encoding="utf-8")
    text = text.replace("<hertz>500</hertz>", f"<hertz>{hertz}</hertz>").replace(
        "<ki>0.002</ki>", f"<ki>{0.002 * 500 / hertz:g}</ki>")
    path = Path(tempfile.mkdtemp(prefix="segctrl-refloat-")) / f"tune_{hertz}.xml"
    path.write_text(text, encoding="utf-8")
    return Refloat(TransporterParams(), config=str(path))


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


def _statespace(source: str) -> Callable[[], Any]:
    """A controller brought in as a state-space: the LQI's matrices, or the LQR as a python-control system."""
    def make() -> Any:
        from segctrl.controllers.lq import LQR
        from segctrl.controllers.lqi import LQI
        from segctrl.controllers.statespace import StateSpaceController

        if source == "system":
            return StateSpaceController(TransporterParams(), system=LQR(TransporterParams()).to_control())
        f = LQI(TransporterParams()).linear_form()
        return StateSpaceController(TransporterParams(), Ac=f.Ac, Bc=f.Bc, Cc=f.Cc, Dc=f.Dc, u0=f.u0, Aw=f.Aw,
                                    dt=f.dt, tracks_speed=True)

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
    ("statespace", _statespace("matrices"), True),
    ("statespace_system", _statespace("system"), True),
    ("refloat", lambda: _refloat_at(200), True),
]


def run_closed_loop(ctrl: Any, *, theta0: float = 0.1, t_end: float = 30.0,
                    push: tuple[float, float, float] = (0, 0, 0),
                    speed: Callable[[float], float] | None = None, substeps: int = 5,
                    params: TransporterParams | None = None) -> dict[str, Any]:
    """Sampled-data loop on the NONLINEAR plant: controller at dt, ZOH, RK4 substeps.

    One run of the closed-loop engine through ``ctrl.step`` (the controller's own step,
    not its linear form), with the controller's own limits. The engine is checked against
    an independent integrator elsewhere (solve_ivp: ``simulate(..., method="solve_ivp")``).
    push = (force N, duration s, start time s) on the rider's COM; ``speed(t)`` is sampled
    at the controller's samples. Rows k of ``states`` / ``inputs``: the state after
    interval k, the input applied over it (after the actuator limits); after a tip the last
    state is the tip state. ``outputs`` is what ``ctrl.step`` itself returned, sample by sample
    (rows k align with ``inputs``; one row more, the command at t_end, when it did not tip):
    assert input bounds on ``outputs``, which the engine's clipping cannot hide.
    """

    from engine_support import StepOnly

    from segctrl.simulate.closedloop import Push, Scenario, simulate

    p = params or TransporterParams()
    dt = float(ctrl.dt)
    n = round(t_end / dt)
    force, duration, start = push
    pushes = (Push(float(force), float(duration), float(start)),) if force else ()
    command: Any = 0.0 if speed is None else [(k * dt, float(speed(k * dt))) for k in range(n + 1)]
    scenario = Scenario(t_end=n * dt, theta0=theta0, pushes=pushes, speed_command=command)
    recorder = StepOnly(ctrl, name=ctrl.name)
    res = simulate(recorder, p, scenario, substep=dt / substeps)
    X = res.states[1:]
    return {"t": res.t[1:], "states": X, "inputs": res.inputs[:-1], "outputs": recorder.outputs(),
            "tipped": bool(res.metrics["tipped"]), "time_upright": float(res.metrics["time_upright"]),
            "metrics": res.metrics, "measurements": res.measurements, "reference": res.reference}


def replay_form(ctrl: Any, run: dict[str, Any]) -> Any:
    """A linear controller's unsaturated demand u = Cc z + Dc w + u0 along a run of :func:`run_closed_loop`.

    The form is run by hand on the run's measurements and speed commands, its state updated
    with the input clipped to ``ctrl.limits_`` (anti-windup as in the engine): row k is what
    the controller's linear law asked for at sample k, before any limit (rows of ``outputs``).
    """
    import numpy as np

    form = ctrl.linear_form()
    y = np.asarray(run["measurements"], dtype=float)[: len(run["outputs"])]
    r = np.asarray(run["reference"], dtype=float)[: len(y)]
    upper = ctrl.limits_.upper
    z = form.z0.copy()
    out = np.empty((len(y), 2))
    for k in range(len(y)):
        w = np.concatenate((y[k], [r[k]]))
        u = form.output(z, w)
        out[k] = u
        z = form.update(z, w, u, np.clip(u, -upper, upper))
    return out


def replay_step(ctrl: Any, measurements: Any, reference: Any, lean: Any = None) -> Any:
    """The controller's own outputs on recorded measurements: reset, then ``ctrl.step`` row by row.

    For the runs only the engine's record exists of (batch runs, the CLI, the report): the
    engine clips the inputs it records, the controller's step on the same measurements shows
    what the controller asked for. Row k: ``ctrl.step(measurements[k], k dt, reference[k])``,
    after ``ctrl.set_rider_lean(lean[k])`` (zero by default), shape (len(measurements), 2).
    """
    import numpy as np

    y = np.asarray(measurements, dtype=float).reshape(-1, 4)
    r = np.broadcast_to(np.asarray(reference, dtype=float), (len(y),))
    lean_k = np.zeros(len(y)) if lean is None else np.broadcast_to(np.asarray(lean, dtype=float), (len(y),))
    ctrl.reset()
    out = np.empty((len(y), 2))
    for k in range(len(y)):
        ctrl.set_rider_lean(float(lean_k[k]))
        out[k] = ctrl.step(y[k].copy(), k * float(ctrl.dt), float(r[k]))
    return out


def assert_within_limits(u: Any, limits: Any, *, atol: float = 1e-9) -> None:
    """Every row [F_T, beta] of ``u`` within +-thrust_max (N) and +-beta_max (rad) of ``limits``."""
    import numpy as np

    u = np.asarray(u, dtype=float).reshape(-1, 2)
    assert u.size, "no controller outputs recorded"
    assert np.all(np.isfinite(u)), "non-finite controller output"
    worst = np.abs(u).max(axis=0)
    assert worst[0] <= limits.thrust_max + atol, f"controller asked for |F_T| = {worst[0]:g} N > {limits.thrust_max:g}"
    assert worst[1] <= limits.beta_max + atol, f"controller asked for |beta| = {worst[1]:g} rad > {limits.beta_max:g}"

