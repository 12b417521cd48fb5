r"""Discrete PID with derivative filter, setpoint weighting and anti-windup; auto-tuning; PID on beta.

The PID law, on a setpoint r and a measurement y, sampled at dt:

.. math::

    u_k = K_p (b\,r_k - y_k) + K_i \xi_k + \frac{K_d}{T_f}\,(v_k - q_k),\qquad v_k = c\,r_k - y_k,

    \xi_{k+1} = \xi_k + dt\,(r_k - y_k) + \frac{dt}{K_i T_t}(u^{sat}_k - u_k),\qquad
    q_{k+1} = a\,q_k + (1 - a)\,v_k,\quad a = e^{-dt/T_f},

i.e. :math:`C(z) = K_p + K_i\,dt/(z-1) + (K_d/T_f)(z-1)/(z-a)` from the error: a
forward-Euler integral, a derivative filtered by a first-order lag of time constant
:math:`T_f` (ZOH-exact), setpoint weights b (proportional) and c (derivative; 0 =
derivative on the measurement only, no derivative kick), and back-calculation
anti-windup with tracking time :math:`T_t`.

Auto-tuning (:func:`tune_pid`): **exact single-frequency loop shaping on the sampled
loop**. The loop :math:`L = C(z) G_{zoh}(z)` is required to pass through
:math:`L(e^{j\omega_c dt}) = -e^{j\,PM}` -- gain 1 (crossover) at the target frequency
:math:`\omega_c` with the target phase margin PM -- where :math:`G_{zoh}` is the plant
ZOH-discretized at dt, so the sample-and-hold delay is included exactly. C is linear in
(Kp, Ki, Kd) at fixed :math:`T_f`, so with Ki tied to Kp by :math:`K_i = K_p\omega_c/n_i`
(integral corner a factor :math:`n_i` below crossover) the two real equations give Kp and
Kd directly (for a PD: Kp, Kd; for a PI: Kp, Ki). The design is then checked: the sampled
closed loop must be stable, else the target is refused (it is not reachable with this
structure). This is the frequency-response method of Åström & Hägglund (*Advanced PID
control*, 2006, sec. 7.? "specifying a point of the Nyquist curve") applied to the exact
discrete loop instead of a continuous approximation.

:class:`PIDBeta` is the report's suggestion: beta (the handlebar/rider lean) from the
pitch error, at the thrust it is given. What beta alone can do follows from the
controllability analysis: from beta, only the pitch pair (theta, theta_dot) is
controllable (the modes +-3.4988 rad/s); the double integrator of x, x_dot is not
(beta enters the linear model exactly like theta: B[:, 1] = A[:, 2]). So a PID on beta
**balances the rider, but cannot regulate speed or position**: with thrust F held, the
balanced rider leans at :math:`\tan\phi^* = F/(a_1 g)` and the transporter accelerates at
:math:`g\tan\phi^*` (about 0.98 m/s^2 at the report's 86.07374 N) for ever; at F = 0 it
rolls on at whatever speed a disturbance left it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import MAX_T_END
from segctrl.controllers.base import DiscreteLinearForm, InputLimits, LinearController
from segctrl.controllers.common import (
    INPUT_NAMES,
    as_limits,
    check_declared,
    check_dt,
    check_number,
    loop_poles,
    plant_model,
)
from segctrl.errors import ControllerError
from segctrl.validation import Choice, Flag, Interval

__all__ = ["PIDBeta", "PIDGains", "discrete_siso_response", "pid_block", "tune_pid", "tune_pitch_loop"]


@dataclass(frozen=True)
class PIDGains:
    r"""Gains of one discrete PID block.

    Attributes
    ----------
    kp : float
        Proportional gain (input unit per measurement unit).
    ki : float
        Integral gain (per s); 0 for none.
    kd : float
        Derivative gain (s); 0 for none.
    tf : float
        Derivative filter time constant T_f (s), > 0.
    b : float
        Setpoint weight of the proportional term.
    c : float
        Setpoint weight of the derivative term (0: derivative on the measurement).
    tt : float
        Anti-windup tracking time T_t (s), > 0.
    derivative : {"rate", "error"}
        "rate": the derivative term is Kd times the measured rate (the IMU's gyro,
        theta_dot), low-pass filtered, :math:`-K_d\,(1-a) z/(z-a)\,\dot y`; c is then not
        used (no setpoint derivative). "error": the classic filtered derivative of
        :math:`c\,r - y` (a measurement step gives a derivative kick, e.g. at start-up).
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    tf: float = 0.01
    b: float = 1.0
    c: float = 0.0
    tt: float = 1.0
    derivative: str = "rate"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready gains."""
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd, "tf": self.tf, "b": self.b, "c": self.c, "tt": self.tt,
                "derivative": self.derivative}


def pid_block(g: PIDGains, dt: float) -> dict[str, Any]:
    """State-space of a PID block from (setpoint r, measurement y, measured rate yd) to u.

    Returns
    -------
    dict with ``A`` (nz, nz), ``Br``, ``By``, ``Byd``, ``C``, ``aw`` (nz,) and scalars ``dr``,
    ``dy``, ``dyd``: ``z+ = A z + Br r + By y + Byd yd + aw (u_sat - u)``,
    ``u = C z + dr r + dy y + dyd yd``; states [xi if Ki != 0, q if Kd != 0].
    """
    A, Br, By, Byd, C, aw = [], [], [], [], [], []
    if g.ki != 0:
        A.append(1.0)
        Br.append(dt)
        By.append(-dt)
        Byd.append(0.0)
        C.append(g.ki)
        aw.append(dt / (g.ki * g.tt))
    a = math.exp(-dt / g.tf)
    dr, dy, dyd = g.kp * g.b, -g.kp, 0.0
    if g.kd != 0 and g.derivative == "error":
        A.append(a)
        Br.append((1 - a) * g.c)
        By.append(-(1 - a))
        Byd.append(0.0)
        C.append(-g.kd / g.tf)
        aw.append(0.0)
        dr += g.kd / g.tf * g.c
        dy -= g.kd / g.tf
    elif g.kd != 0:  # filtered measured rate: u_D = kd q+, q+ = a q - (1 - a) yd
        A.append(a)
        Br.append(0.0)
        By.append(0.0)
        Byd.append(-(1 - a))
        C.append(g.kd * a)
        aw.append(0.0)
        dyd = -g.kd * (1 - a)
    return {"A": np.diag(A) if A else np.zeros((0, 0)), "Br": np.array(Br), "By": np.array(By),
            "Byd": np.array(Byd), "C": np.array(C), "aw": np.array(aw), "dr": dr, "dy": dy, "dyd": dyd}


def discrete_siso_response(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64],
                           z: complex) -> complex:
    """G(z) = C (zI - A)^{-1} B for a SISO discrete system (B (n,), C (n,))."""
    n = A.shape[0]
    return complex(C @ np.linalg.solve(z * np.eye(n) - A, B.astype(complex)))


def tune_pid(G: complex, wc: float, pm_deg: float, dt: float, *, kind: str = "pid", tf: float | None = None,
             ni: float = 5.0, rate_ratio: complex | None = None) -> PIDGains:
    """Gains putting the sampled loop C(z) G(z) through -exp(j PM) at z = exp(j wc dt).

    Parameters
    ----------
    G : complex
        Plant (ZOH-discretized) frequency response at z = exp(j wc dt).
    wc : float
        Target gain-crossover frequency (rad/s).
    pm_deg : float
        Target phase margin (deg).
    dt : float
        Sample time (s).
    kind : {"pid", "pd", "pi"}
    tf : float, optional
        Derivative filter time constant (s); default 1 / (10 wc), at least dt / 2.
    ni : float
        For "pid": Ki = Kp wc / ni.
    rate_ratio : complex, optional
        Gd / G at the same z, Gd the response of the measured rate to the same input: the
        derivative then acts on the measured rate (``derivative = "rate"``); else on the error.

    Returns
    -------
    PIDGains
        With b = 1, c = 0 and T_t = sqrt(Ti Td) (PID), Ti (PI), 1 s (PD).
    """
    z = complex(math.cos(wc * dt), math.sin(wc * dt))
    tf = max(1.0 / (10.0 * wc), 0.5 * dt) if tf is None else tf
    a = math.exp(-dt / tf)
    target = -complex(math.cos(math.radians(pm_deg)), math.sin(math.radians(pm_deg))) / G
    I = dt / (z - 1)
    D = (z - 1) / (tf * (z - a)) if rate_ratio is None else (1 - a) * z / (z - a) * rate_ratio
    if kind == "pd":
        cols = (1.0 + 0j, D)
    elif kind == "pi":
        cols = (1.0 + 0j, I)
    else:
        cols = (1.0 + wc / ni * I, D)
    M = np.array([[cols[0].real, cols[1].real], [cols[0].imag, cols[1].imag]])
    x1, x2 = np.linalg.solve(M, [target.real, target.imag])
    if kind == "pd":
        kp, ki, kd = x1, 0.0, x2
    elif kind == "pi":
        kp, ki, kd = x1, x2, 0.0
    else:
        kp, ki, kd = x1, x1 * wc / ni, x2
    if ki != 0 and kd != 0:
        tt = math.sqrt(abs(kp / ki) * abs(kd / kp))
    elif ki != 0:
        tt = abs(kp / ki)
    else:
        tt = 1.0
    return PIDGains(float(kp), float(ki), float(kd), float(tf), 1.0, 0.0, float(tt),
                    "error" if rate_ratio is None else "rate")


def tune_pitch_loop(plant_d: Any, input_name: str, wc: float, pm_deg: float, dt: float, *, kind: str,
                    derivative: str, tf: float | None = None, ni: float = 5.0) -> PIDGains:
    """:func:`tune_pid` on the sampled loop from one plant input to the pitch theta.

    Parameters
    ----------
    plant_d : LinearModel
        The transporter ZOH-discretized at dt (inputs [F_T, beta]).
    input_name : {"F_T", "beta"}
        The input the PID block drives.
    wc, pm_deg, dt, kind, tf, ni
        As for :func:`tune_pid`.
    derivative : {"rate", "error"}
        "rate": the derivative acts on the measured pitch rate theta_dot; "error": on the error.
    """
    col = INPUT_NAMES.index(input_name)
    z = complex(math.cos(wc * dt), math.sin(wc * dt))
    G = discrete_siso_response(plant_d.A, plant_d.B[:, col], np.eye(4)[2], z)
    ratio = None
    if derivative == "rate":
        ratio = discrete_siso_response(plant_d.A, plant_d.B[:, col], np.eye(4)[3], z) / G
    return tune_pid(G, wc, pm_deg, dt, kind=kind, tf=tf, ni=ni, rate_ratio=ratio)


def equilibrium_lean(model: Any, params: Any, thrust: float) -> float:
    """Rider lean phi* (rad) that balances a constant thrust: tan phi* = F / (a1 g)."""
    if params is not None:
        return math.atan(thrust / (params.a1 * params.gravity))
    return -model.B[3, 0] * thrust / model.A[3, 2]  # linear model only: phi* = F / (a1 g)


class PIDBeta(LinearController):
    """PID on the pitch error driving the lean offset beta, at a given constant thrust.

    beta = beta_ff + PID(setpoint - theta); F_T = thrust. Balances the rider; cannot
    regulate speed (see the module docstring).

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
        Plant to design for.
    thrust : float
        Constant thrust F_T (N) held while balancing; default 0.
    kp, ki, kd : float, optional
        Manual gains (rad/rad, rad/(rad s), rad s/rad). Give kp and kd (ki optional, 0);
        omit all three to auto-tune.
    derivative_filter : float, optional
        T_f (s); default 1 / (10 crossover).
    crossover : float
        Auto-tuning target gain crossover (rad/s), default 12 rad/s (well above the
        unstable pitch pole 3.5 rad/s, well below the 314 rad/s Nyquist frequency).
    phase_margin : float
        Auto-tuning target phase margin (deg), default 50.
    integral_ratio : float
        Auto-tuning: Ki = Kp crossover / integral_ratio, default 5.
    setpoint : float
        Pitch setpoint theta_ref (rad), default 0 (upright).
    setpoint_weight : float
        b, weight of the setpoint in the proportional term, default 1.
    derivative_weight : float
        c, weight of the setpoint in the derivative term, default 0 (derivative = "error" only).
    derivative : {"rate", "error"}
        "rate" (default): Kd acts on the measured pitch rate theta_dot (the IMU gyro), low-pass
        filtered with T_f; "error": the classic filtered derivative of c r - theta (it kicks
        when the measurement jumps, e.g. on the first sample of a run started tilted).
    tracking_time : float, optional
        Anti-windup tracking time T_t (s); default sqrt(Ti Td).
    feedforward : bool
        Start from the equilibrium lean beta_ff = phi*(thrust) - setpoint (default true);
        else the integrator has to find it.
    dt : float
        Sample time (s), default 0.01.
    limits : InputLimits or dict, optional
        |beta| <= beta_max is the PID's output limit (with anti-windup).
    """

    name = "pid_beta"
    tracks_speed = False
    speed_note = "beta alone balances but cannot regulate speed: it needs a speed loop on F_T"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "thrust": ("number", "constant thrust F_T held (N)"),
        "kp": ("number", "proportional gain (rad/rad)"),
        "ki": ("number", "integral gain (1/s)"),
        "kd": ("number", "derivative gain (s)"),
        "derivative_filter": ("number", "derivative filter time constant (s)"),
        "crossover": ("number", "auto-tuning target crossover (rad/s)"),
        "phase_margin": ("number", "auto-tuning target phase margin (deg)"),
        "integral_ratio": ("number", "auto-tuning Ki = Kp crossover / integral_ratio"),
        "setpoint": ("number", "pitch setpoint (rad)"),
        "setpoint_weight": ("number", "proportional setpoint weight b"),
        "derivative_weight": ("number", "derivative setpoint weight c"),
        "derivative": ("str", "rate (filtered measured theta_dot) or error (filtered derivative of the error)"),
        "tracking_time": ("number", "anti-windup tracking time (s)"),
        "feedforward": ("bool", "start from the equilibrium lean"),
    }
    #: Range or choices of each scalar setting, declared once (segctrl.validation): the Python
    #: check, the design file's and the studio's form derive from it.
    #: Filter time constants at most the longest run (MAX_T_END, 3600 s): a longer one never acts
    #: within a run (and 1e308 s made the filter's matrices singular). An anti-windup tracking time
    #: up to 1e9 s (32 years), the "none" users write; beyond, only the gains' products near overflow.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "thrust": Interval(unit="N"),
        "kp": Interval(unit="rad/rad"),
        "ki": Interval(unit="1/s"),
        "kd": Interval(unit="s"),
        "derivative_filter": Interval(0.0, MAX_T_END, closed="right", unit="s"),
        "crossover": Interval(0.0, math.inf, closed="neither", unit="rad/s"),
        "phase_margin": Interval(0.0, 89.0, closed="right", unit="deg"),
        "integral_ratio": Interval(0.0, math.inf, closed="neither"),
        "setpoint": Interval(-0.5, 0.5, unit="rad"),
        "setpoint_weight": Interval(0.0, 1.0),
        "derivative_weight": Interval(0.0, 1.0),
        "derivative": Choice(("rate", "error")),
        "tracking_time": Interval(0.0, 1e9, closed="right", unit="s"),
        "feedforward": Flag(),
    }

    def __init__(self, plant: Any = None, *, thrust: float = 0.0, kp: float | None = None, ki: float | None = None,
                 kd: float | None = None, derivative_filter: float | None = None, crossover: float = 12.0,
                 phase_margin: float = 50.0, integral_ratio: float = 5.0, setpoint: float = 0.0,
                 setpoint_weight: float = 1.0, derivative_weight: float = 0.0, derivative: str = "rate",
                 tracking_time: float | None = None, feedforward: bool = True, dt: float = 0.01,
                 limits: InputLimits | dict[str, float] | None = None) -> None:
        self.plant, self.kp, self.ki, self.kd, self.derivative_filter = plant, kp, ki, kd, derivative_filter
        self.crossover, self.phase_margin, self.integral_ratio = crossover, phase_margin, integral_ratio
        self.setpoint_weight, self.derivative_weight = setpoint_weight, derivative_weight
        self.tracking_time, self.feedforward = tracking_time, feedforward
        self.dt = check_dt(dt)
        self.derivative = check_declared(self, "derivative", derivative)
        self.limits = limits
        self.limits_ = as_limits(limits)
        self.thrust = check_number("thrust", check_declared(self, "thrust", thrust),
                                   minimum=-self.limits_.thrust_max, maximum=self.limits_.thrust_max)
        self.setpoint = check_declared(self, "setpoint", setpoint)
        b = check_declared(self, "setpoint_weight", setpoint_weight)
        c = check_declared(self, "derivative_weight", derivative_weight)
        check_declared(self, "feedforward", feedforward)
        model, params = plant_model(plant)
        self.plant_ = model
        disc = model.discretize(self.dt)
        self.plant_d_ = disc
        if kp is None and ki is None and kd is None:
            wc = check_number("crossover", check_declared(self, "crossover", crossover),
                              minimum=0.0, strict=True, maximum=0.8 * math.pi / self.dt)
            pm = check_declared(self, "phase_margin", phase_margin)
            ni = check_declared(self, "integral_ratio", integral_ratio)
            tf = None if derivative_filter is None else check_declared(self, "derivative_filter", derivative_filter)
            g = tune_pitch_loop(disc, "beta", wc, pm, self.dt, kind="pid", derivative=self.derivative, tf=tf, ni=ni)
            self.tuning_ = {"method": "exact single-frequency loop shaping on the sampled loop (ZOH plant)",
                            "crossover_rad_s": wc, "phase_margin_deg": pm, "integral_ratio": ni}
        else:
            if kp is None or kd is None:
                raise ControllerError("kp, kd: give both for manual gains (ki optional), or none to auto-tune")
            kp = check_declared(self, "kp", kp)
            kd = check_declared(self, "kd", kd)
            ki = 0.0 if ki is None else check_declared(self, "ki", ki)
            tf = check_number("derivative_filter", 0.1 / crossover if derivative_filter is None else derivative_filter,
                              minimum=0.0, strict=True)
            tt = math.sqrt(abs(kp / ki) * abs(kd / kp)) if ki and kd and kp else 1.0
            g = PIDGains(kp, ki, kd, tf, 1.0, 0.0, tt)
            self.tuning_ = {"method": "manual gains"}
        tt = g.tt if tracking_time is None else check_declared(self, "tracking_time", tracking_time)
        self.gains_ = PIDGains(g.kp, g.ki, g.kd, g.tf, b, c, tt, self.derivative)
        phi = equilibrium_lean(model, params, self.thrust)
        self.beta_ff_ = phi - self.setpoint if feedforward else 0.0
        if abs(self.beta_ff_) >= self.limits_.beta_max:
            raise ControllerError(f"thrust = {self.thrust} N needs a lean of {self.beta_ff_:.4f} rad to balance, "
                                  f"beyond beta_max = {self.limits_.beta_max} rad")
        self.form_ = self._form()
        self.poles_, self.pitch_poles_, self.unregulated_ = loop_poles(disc, self.form_)  # x, x_dot: stay at z = 1
        self.stable_ = bool(np.max(np.abs(self.pitch_poles_)) < 1)  # balances
        if not self.stable_ and self.tuning_["method"] != "manual gains":
            raise ControllerError(f"crossover = {crossover} rad/s, phase_margin = {phase_margin} deg: the tuned PID "
                                  "does not stabilize the sampled loop; the unstable pitch pole (3.5 rad/s) needs a "
                                  "crossover well above it (try 8-20 rad/s, 30-60 deg)")
        self.reset()

    def _form(self) -> DiscreteLinearForm:
        blk = pid_block(self.gains_, self.dt)
        nz = blk["A"].shape[0]
        r = self.setpoint  # constant: its integral enters through bz
        Bc = np.zeros((nz, 5))
        Bc[:, 2] = blk["By"]
        Bc[:, 3] = blk["Byd"]
        Cc = np.zeros((2, nz))
        Cc[1] = blk["C"]
        Dc = np.zeros((2, 5))
        Dc[1, 2] = blk["dy"]
        Dc[1, 3] = blk["dyd"]
        Aw = np.zeros((nz, 2))
        Aw[:, 1] = blk["aw"]
        u0 = np.array([self.thrust, self.beta_ff_ + blk["dr"] * r])
        # a constant setpoint enters the state update as a constant (bz); q starts at its steady value
        bz = blk["Br"] * r
        z0 = np.zeros(nz)
        if self.gains_.kd != 0 and self.derivative == "error":
            z0[-1] = self.gains_.c * r
        return DiscreteLinearForm(blk["A"], Bc, Cc, Dc, u0, self.dt, Aw, z0,
                                  meta={"controller": self.name, "drives": "beta"}, bz=bz)

    def summary(self) -> dict[str, Any]:
        return {"controller": self.name, "dt": self.dt, "thrust": self.thrust, "setpoint": self.setpoint,
                "gains": self.gains_.to_dict(), "beta_feedforward": self.beta_ff_, "tuning": self.tuning_,
                "can": "balance the rider (pitch modes controllable from beta)",
                "cannot": "regulate speed or position (x, x_dot uncontrollable from beta)"}
