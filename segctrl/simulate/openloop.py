"""The report's open-loop tipping simulator (sections 3.4 and 4.1).

Constant thrust F_T and lean beta from rest (optionally from a tilt theta0), on the
nonlinear plant or on the linearized model of section 3.4, until the report's tip
criterion ``|theta| >= pi/2``, located as an integrator event (not a sample-grid
check).

Tip direction follows the geometry: the rider's COM G sits at ``x + Lg sin(phi)``,
``phi = theta + beta``. At the tip ``|theta| = pi/2`` and ``|beta|`` is small, so
the sign of theta is the sign of phi: "forward" means G fell ahead of the axle
(theta = +pi/2), "backward" behind it (theta = -pi/2). The report's own words are
not consistent here: its Table 2 discussion calls a decreasing theta "lean
forward", while its conclusion says too little thrust tips the rider forward, too
much backward -- which matches this geometry (Table 2: F_T < F* ends at
+1.57 rad, F_T > F* at -1.57 rad).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import MAX_LEAN, MAX_THRUST, TIP_ANGLE
from segctrl.errors import ParameterError
from segctrl.limits import check_run
from segctrl.params import TransporterParams
from segctrl.plant.ideal import INPUT_NAMES, STATE_NAMES, IdealPlant
from segctrl.plotting.timeplot import plot_open_loop
from segctrl.simulate.timeseries import TimeSeriesTable

__all__ = ["TIP_ANGLE", "OpenLoopResult", "TipEvent", "check_open_loop_inputs", "simulate_open_loop"]


Model = Literal["nonlinear", "linear"]


@dataclass(frozen=True)
class TipEvent:
    """Where and when the rider tipped.

    Attributes
    ----------
    time : float
        Tip time (s).
    x : float
        Base position at the tip (m).
    theta : float
        Pitch at the tip (rad), +-pi/2.
    direction : {"forward", "backward"}
        Which side of the axle the rider's COM fell.
    """

    time: float
    x: float
    theta: float
    direction: str


@dataclass(frozen=True)
class OpenLoopResult(TimeSeriesTable):
    """Trajectory of an open-loop run.

    Attributes
    ----------
    t : ndarray of shape (k,)
        Time (s).
    states : ndarray of shape (k, 4)
        [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s).
    inputs : ndarray of shape (k, 2)
        [F_T, beta] (N, rad).
    tip : TipEvent or None
        The tip event, or None if the rider stayed up until ``t_end``.
    model : str
        "nonlinear" or "linear".
    """

    t: NDArray[np.float64]
    states: NDArray[np.float64]
    inputs: NDArray[np.float64]
    tip: TipEvent | None
    model: str
    state_names: tuple[str, ...] = STATE_NAMES
    input_names: tuple[str, ...] = INPUT_NAMES

    @property
    def tipped(self) -> bool:
        """True if the rider tipped before the end of the run."""
        return self.tip is not None

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: tipped, tip_time (s), tip_x (m), tip_theta (rad), direction."""
        tip = self.tip
        return {
            "tipped": tip is not None,
            "tip_time": None if tip is None else tip.time,
            "tip_x": None if tip is None else tip.x,
            "tip_theta": None if tip is None else tip.theta,
            "direction": None if tip is None else tip.direction,
            "t_end": float(self.t[-1]),
            "final_x": float(self.states[-1, 0]),
            "model": self.model,
        }

    def plot(self, path: str | None = None, *, ax: Any = None, title: str | None = None) -> Any:
        """x(t) and theta(t), as the report's Figure 16 (:func:`segctrl.plotting.timeplot.plot_open_loop`).

        Parameters
        ----------
        path : str, optional
            Where to save (PNG/SVG from the suffix), atomically.
        ax : Axes or sequence of 2 Axes, optional
            Panels [x (m), theta (rad)]; one Axes draws theta(t) only.
        title : str, optional
            The inputs and the tip by default.

        Returns
        -------
        Figure, or the Axes when one Axes is given
        """
        return plot_open_loop(self, ax=ax, path=path, title=title)


def _linear_rhs(p: TransporterParams, thrust: float, beta: float) -> Any:
    # Section 3.4: F_T = A x'' + B th'',  C th'' + D x'' - E (th + beta) = 0.
    A, B, C, D, E = p.a1, p.coupling, p.pitch_inertia, p.coupling, p.gravity_torque
    det = A * C - B * D

    def rhs(t: float, s: NDArray[np.float64]) -> list[float]:
        forcing = E * (s[2] + beta)
        return [s[1], (C * thrust - B * forcing) / det, s[3], (A * forcing - D * thrust) / det]

    return rhs


def check_open_loop_inputs(thrust: Any, beta: Any) -> None:
    """Refuse a thrust or lean no transporter can have (bounds and reasons: :mod:`segctrl.constants`).

    Parameters
    ----------
    thrust : float or array
        Thrust F_T (N): |F_T| <= MAX_THRUST.
    beta : float or array
        Lean offset (rad): |beta| < MAX_LEAN (the tip angle, pi/2).
    """
    for name, value, bad, allowed in (
            ("thrust", thrust, lambda v: np.abs(v) > MAX_THRUST,
             f"|thrust| <= {MAX_THRUST:g} N (the traction of the heaviest transporter)"),
            ("beta", beta, lambda v: np.abs(v) >= MAX_LEAN,
             "|beta| < pi/2 rad (the tip angle; a lean in degrees? 10 deg = 0.1745 rad)")):
        v = np.asarray(value, dtype=float)
        if np.any(bad(v)):
            shown = float(v.ravel()[int(np.argmax(bad(v).ravel()))])
            unit = "N" if name == "thrust" else "rad"
            raise ParameterError(f"{name} = {shown!r} {unit}: must satisfy {allowed}")


def simulate_open_loop(
    params: TransporterParams | None = None,
    *,
    thrust: float,
    beta: float,
    theta0: float = 0.0,
    t_end: float = 30.0,
    model: Model = "nonlinear",
    rtol: float = 1e-11,
    atol: float = 1e-12,
    max_step: float = np.inf,
    n_points: int | None = None,
) -> OpenLoopResult:
    """Simulate the report's open loop: constant F_T and beta until the tip or t_end.

    Parameters
    ----------
    params : TransporterParams, optional
        Physical parameters (the report's defaults if omitted).
    thrust : float
        Constant thrust F_T (N).
    beta : float
        Constant lean offset beta (rad).
    theta0 : float, optional
        Initial pitch (rad); the run starts at rest otherwise.
    t_end : float, optional
        Final time (s) if the rider does not tip (default 30 s).
    model : {"nonlinear", "linear"}
        The nonlinear eqs. (1)-(2), or the linearized model of section 3.4.
    rtol, atol : float, optional
        DOP853 tolerances; tight by default so that they are not the limit of a
        reproduction.
    n_points : int, optional
        Resample the trajectory on this many evenly spaced points (the dense
        output); the solver's own steps otherwise.

    Returns
    -------
    OpenLoopResult
    """
    from scipy.integrate import solve_ivp

    p = params if params is not None else TransporterParams()
    for name, value in (("thrust", thrust), ("beta", beta), ("theta0", theta0)):
        if not np.isfinite(value):
            raise ParameterError(f"{name} = {value!r}: must be a finite number")
    if abs(theta0) >= TIP_ANGLE:
        raise ParameterError(f"theta0 = {theta0!r} rad: must satisfy |theta0| < pi/2")
    check_open_loop_inputs(thrust, beta)
    if np.isfinite(t_end) and t_end > 0:
        check_run(t_end, 1e-3)
    if not (np.isfinite(t_end) and t_end > 0):
        raise ParameterError(f"t_end = {t_end!r} s: must be finite and > 0")
    if model not in ("nonlinear", "linear"):
        raise ParameterError(f"model = {model!r}: must be 'nonlinear' or 'linear'")

    if model == "linear":
        rhs = _linear_rhs(p, float(thrust), float(beta))
    else:
        plant = IdealPlant(p)
        u = np.array([float(thrust), float(beta)])

        def rhs(t: float, s: NDArray[np.float64]) -> NDArray[np.float64]:
            return plant.rhs(s, u)

    def tip_forward(t: float, s: NDArray[np.float64]) -> float:
        return s[2] - TIP_ANGLE

    def tip_backward(t: float, s: NDArray[np.float64]) -> float:
        return s[2] + TIP_ANGLE

    for ev in (tip_forward, tip_backward):
        ev.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0.0, float(t_end)), [0.0, 0.0, float(theta0), 0.0], method="DOP853",
                    rtol=rtol, atol=atol, events=(tip_forward, tip_backward),
                    dense_output=n_points is not None, max_step=max_step)
    if sol.status < 0:  # pragma: no cover - solver failure
        raise RuntimeError(f"integration failed: {sol.message}")
    tip = None
    t_stop = float(sol.t[-1])
    for k, direction in enumerate(("forward", "backward")):
        if len(sol.t_events[k]):
            se = sol.y_events[k][0]
            tip = TipEvent(float(sol.t_events[k][0]), float(se[0]), float(se[2]), direction)
            t_stop = tip.time
    if n_points is not None:
        t = np.linspace(0.0, t_stop, int(n_points))
        y = sol.sol(t).T
    else:
        t, y = sol.t, sol.y.T
    inputs = np.tile([float(thrust), float(beta)], (len(t), 1))
    return OpenLoopResult(t=t, states=y, inputs=inputs, tip=tip, model=model)
