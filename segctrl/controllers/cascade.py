r"""Cascade PID on the thrust F_T: inner pitch PD, outer speed PI (as commercial transporters do).

.. math::

    \theta_{ref} = \mathrm{PI}_o(r_{speed}, \dot x),\qquad F_T = \mathrm{PD}_i(\theta_{ref}, \theta),

both blocks of :mod:`segctrl.controllers.pid` (filtered derivative, setpoint weights,
back-calculation anti-windup: F_T saturation winds the outer integrator back). Sign
conventions: thrust pitches the rider back (B[3, 0] < 0), so the inner gains come out
negative in u = C(r - y) form -- a forward lean (theta > 0) commands forward thrust; a
forward speed needs a forward lean (in steady acceleration x_ddot = g tan(theta + beta)).

Auto-tuning (both loops) is the exact sampled-loop single-frequency method of
:func:`segctrl.controllers.pid.tune_pid`: the inner PD on the loop F_T -> theta; the
outer PI on the loop theta_ref -> x_dot with the inner loop closed. The outer crossover
must stay well below the right-half-plane zero of F_T -> x_dot (a transporter must
roll back before it can lean forward), about 2.6 rad/s for the report's transporter;
default 0.8 rad/s (45 deg) against an inner 10 rad/s (65 deg), measured on the whole loop
broken at F_T with the default rate derivative: phase margin 55 deg, gain margin -7.1 dB,
delay margin 0.12 s, disk alpha 0.76, slowest closed-loop decay 0.41 1/s.

Position is not fed back: after a push the transporter stops, displaced (the x pole
stays at z = 1).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from segctrl.constants import MAX_T_END
from segctrl.controllers.base import DiscreteLinearForm, InputLimits, LinearController
from segctrl.controllers.common import (
    as_limits,
    check_declared,
    check_dt,
    check_number,
    loop_poles,
    plant_model,
)
from segctrl.controllers.pid import PIDGains, discrete_siso_response, pid_block, tune_pid, tune_pitch_loop
from segctrl.errors import ControllerError
from segctrl.validation import Choice, Interval

__all__ = ["CascadePID"]


class CascadePID(LinearController):
    """Inner pitch PD and outer speed PI on the thrust; beta held at ``beta``.

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
        Plant to design for.
    inner_crossover, inner_phase_margin : float
        Auto-tuning targets of the pitch loop (rad/s, deg); defaults 10 rad/s, 65 deg.
    outer_crossover, outer_phase_margin : float
        Auto-tuning targets of the speed loop (rad/s, deg); defaults 0.8 rad/s, 45 deg.
    inner_kp, inner_kd : float, optional
        Manual inner gains (N/rad, N s/rad); both or neither.
    outer_kp, outer_ki : float, optional
        Manual outer gains (rad/(m/s), rad/m); both or neither.
    inner_filter : float, optional
        Inner derivative filter time constant (s); default 1 / (10 inner_crossover).
    inner_setpoint_weight, inner_derivative_weight : float
        b and c of the inner PD for theta_ref (defaults 1 and 0; c only with inner_derivative "error").
    inner_derivative : {"rate", "error"}
        The inner D term on the filtered measured pitch rate (default) or on the filtered
        derivative of the pitch error (see :class:`segctrl.controllers.pid.PIDGains`).
    outer_setpoint_weight : float
        b of the outer PI for the speed command (default 0.3: a 3 m/s step with b = 1 saturates F_T).
    tracking_time : float, optional
        Anti-windup tracking time of the outer integrator (s); default Ti of the outer PI.
    beta : float
        Rider lean offset held (rad), default 0.
    dt : float
        Sample time (s), default 0.01.
    limits : InputLimits or dict, optional
    """

    name = "pid_cascade"
    tracks_speed = True
    speed_note = "its outer loop regulates x_dot to r"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "inner_crossover": ("number", "pitch loop target crossover (rad/s)"),
        "inner_phase_margin": ("number", "pitch loop target phase margin (deg)"),
        "outer_crossover": ("number", "speed loop target crossover (rad/s)"),
        "outer_phase_margin": ("number", "speed loop target phase margin (deg)"),
        "inner_kp": ("number", "manual inner proportional gain (N/rad)"),
        "inner_kd": ("number", "manual inner derivative gain (N s/rad)"),
        "outer_kp": ("number", "manual outer proportional gain (rad per m/s)"),
        "outer_ki": ("number", "manual outer integral gain (rad/m)"),
        "inner_filter": ("number", "inner derivative filter time constant (s)"),
        "inner_setpoint_weight": ("number", "inner b"),
        "inner_derivative_weight": ("number", "inner c"),
        "inner_derivative": ("str", "rate or error"),
        "outer_setpoint_weight": ("number", "outer b"),
        "tracking_time": ("number", "outer anti-windup tracking time (s)"),
        "beta": ("number", "rider lean offset held (rad)"),
    }
    #: Range or choices of each scalar setting, declared once (segctrl.validation): the Python
    #: check, the design file's and the studio's form derive from it.
    #: Filter time constants at most the longest run (MAX_T_END, 3600 s): a longer one never acts
    #: within a run (and 1e308 s made the filter's matrices singular). An anti-windup tracking time
    #: up to 1e9 s (32 years), the "none" users write; beyond, only the gains' products near overflow.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "inner_crossover": Interval(0.0, math.inf, closed="neither", unit="rad/s"),
        "inner_phase_margin": Interval(0.0, 89.0, closed="right", unit="deg"),
        "outer_crossover": Interval(0.0, math.inf, closed="neither", unit="rad/s"),
        "outer_phase_margin": Interval(0.0, 89.0, closed="right", unit="deg"),
        "inner_kp": Interval(unit="N/rad"),
        "inner_kd": Interval(unit="N s/rad"),
        "outer_kp": Interval(unit="rad s/m"),
        "outer_ki": Interval(unit="rad/m"),
        "inner_filter": Interval(0.0, MAX_T_END, closed="right", unit="s"),
        "inner_setpoint_weight": Interval(0.0, 1.0, closed="right"),
        "inner_derivative_weight": Interval(0.0, 1.0),
        "inner_derivative": Choice(("rate", "error")),
        "outer_setpoint_weight": Interval(0.0, 1.0),
        "tracking_time": Interval(0.0, 1e9, closed="right", unit="s"),
        "beta": Interval(-math.pi / 2, math.pi / 2, closed="neither", unit="rad", low_text="-pi/2", high_text="pi/2"),
    }

    def __init__(self, plant: Any = None, *, inner_crossover: float = 10.0, inner_phase_margin: float = 65.0,
                 outer_crossover: float = 0.8, outer_phase_margin: float = 45.0, inner_kp: float | None = None,
                 inner_kd: float | None = None, outer_kp: float | None = None, outer_ki: float | None = None,
                 inner_filter: float | None = None, inner_setpoint_weight: float = 1.0,
                 inner_derivative_weight: float = 0.0, outer_setpoint_weight: float = 0.3,
                 inner_derivative: str = "rate", tracking_time: float | None = None, beta: float = 0.0,
                 dt: float = 0.01, limits: InputLimits | dict[str, float] | None = None) -> None:
        self.plant = plant
        self.inner_crossover, self.inner_phase_margin = inner_crossover, inner_phase_margin
        self.outer_crossover, self.outer_phase_margin = outer_crossover, outer_phase_margin
        self.inner_kp, self.inner_kd, self.outer_kp, self.outer_ki = inner_kp, inner_kd, outer_kp, outer_ki
        self.inner_filter, self.tracking_time = inner_filter, tracking_time
        self.inner_setpoint_weight, self.inner_derivative_weight = inner_setpoint_weight, inner_derivative_weight
        self.outer_setpoint_weight = outer_setpoint_weight
        self.dt = check_dt(dt)
        self.inner_derivative = check_declared(self, "inner_derivative", inner_derivative)
        self.limits = limits
        self.limits_ = as_limits(limits)
        self.beta = check_number("beta", check_declared(self, "beta", beta),
                                 minimum=-self.limits_.beta_max, maximum=self.limits_.beta_max)
        bi = check_declared(self, "inner_setpoint_weight", inner_setpoint_weight)
        ci = check_declared(self, "inner_derivative_weight", inner_derivative_weight)
        bo = check_declared(self, "outer_setpoint_weight", outer_setpoint_weight)
        model, _ = plant_model(plant)
        self.plant_ = model
        disc = model.discretize(self.dt)
        self.plant_d_ = disc
        nyq = 0.8 * math.pi / self.dt
        wi = check_number("inner_crossover", check_declared(self, "inner_crossover", inner_crossover),
                          minimum=0.0, strict=True, maximum=nyq)
        tf = 1.0 / (10.0 * wi) if inner_filter is None else check_declared(self, "inner_filter", inner_filter)
        tf = max(tf, 0.5 * self.dt)
        tuning: dict[str, Any] = {"method": "exact single-frequency loop shaping on the sampled loop (ZOH plant)"}
        if (inner_kp is None) != (inner_kd is None):
            raise ControllerError("inner_kp, inner_kd: give both (manual inner PD) or neither (auto-tune)")
        if inner_kp is None:
            pmi = check_declared(self, "inner_phase_margin", inner_phase_margin)
            g = tune_pitch_loop(disc, "F_T", wi, pmi, self.dt, kind="pd", derivative=self.inner_derivative, tf=tf)
            tuning["inner"] = {"crossover_rad_s": wi, "phase_margin_deg": pmi}
        else:
            g = PIDGains(check_declared(self, "inner_kp", inner_kp),
                         0.0, check_declared(self, "inner_kd", inner_kd), tf)
            tuning["inner"] = "manual"
        self.inner_ = PIDGains(g.kp, 0.0, g.kd, g.tf, bi, ci, 1.0, self.inner_derivative)
        if (outer_kp is None) != (outer_ki is None):
            raise ControllerError("outer_kp, outer_ki: give both (manual outer PI) or neither (auto-tune)")
        if outer_kp is None:
            wo = check_number("outer_crossover", check_declared(self, "outer_crossover", outer_crossover),
                              minimum=0.0, strict=True, maximum=wi / 3)
            pmo = check_declared(self, "outer_phase_margin", outer_phase_margin)
            z = complex(math.cos(wo * self.dt), math.sin(wo * self.dt))
            M, b_ref = self._inner_closed_loop()
            G = discrete_siso_response(M, b_ref, np.eye(M.shape[0])[1], z)
            go = tune_pid(G, wo, pmo, self.dt, kind="pi")
            tuning["outer"] = {"crossover_rad_s": wo, "phase_margin_deg": pmo}
        else:
            go = PIDGains(check_declared(self, "outer_kp", outer_kp),
                          check_declared(self, "outer_ki", outer_ki), 0.0, 1.0)
            go = PIDGains(go.kp, go.ki, 0.0, 1.0, 1.0, 0.0, abs(go.kp / go.ki) if go.ki else 1.0)
            tuning["outer"] = "manual"
        tt = go.tt if tracking_time is None else check_declared(self, "tracking_time", tracking_time)
        self.outer_ = PIDGains(go.kp, go.ki, 0.0, 1.0, bo, 0.0, tt)
        self.tuning_ = tuning
        self.form_ = self._form()
        self.poles_, self.regulated_poles_, self.unregulated_ = loop_poles(disc, self.form_)
        self.stable_ = bool(np.max(np.abs(self.regulated_poles_)) < 1)
        if not self.stable_ and (inner_kp is None or outer_kp is None):
            raise ControllerError(f"inner_crossover = {inner_crossover}, outer_crossover = {outer_crossover} rad/s: "
                                  "the tuned cascade does not stabilize the sampled loop (keep the inner crossover "
                                  "well above 3.5 rad/s and the outer one well below the 2.6 rad/s RHP zero)")
        self.reset()

    def _inner_closed_loop(self) -> tuple[np.ndarray, np.ndarray]:
        """Plant + inner PD (states [x, x_dot, theta, theta_dot, q]) and its theta_ref input vector."""
        blk = pid_block(self.inner_, self.dt)
        Ad, bF = self.plant_d_.A, self.plant_d_.B[:, 0]
        nz = blk["A"].shape[0]
        M = np.zeros((4 + nz, 4 + nz))
        M[:4, :4] = Ad + np.outer(bF, np.eye(4)[2]) * blk["dy"] + np.outer(bF, np.eye(4)[3]) * blk["dyd"]
        M[:4, 4:] = np.outer(bF, blk["C"])
        M[4:, 2] = blk["By"]
        M[4:, 3] = blk["Byd"]
        M[4:, 4:] = blk["A"]
        b_ref = np.concatenate((bF * blk["dr"], blk["Br"]))
        return M, b_ref

    def _form(self) -> DiscreteLinearForm:
        o = pid_block(self.outer_, self.dt)  # r = speed command (w4), y = x_dot (w1) -> theta_ref
        i = pid_block(self.inner_, self.dt)  # r = theta_ref, y = theta (w2) -> F_T
        no, ni = o["A"].shape[0], i["A"].shape[0]
        nz = no + ni
        Ac = np.zeros((nz, nz))
        Ac[:no, :no] = o["A"]
        Ac[no:, :no] = np.outer(i["Br"], o["C"])
        Ac[no:, no:] = i["A"]
        Bc = np.zeros((nz, 5))
        Bc[:no, 1], Bc[:no, 4] = o["By"], o["Br"]
        Bc[no:, 1] = i["Br"] * o["dy"]
        Bc[no:, 2] = i["By"]
        Bc[no:, 3] = i["Byd"]
        Bc[no:, 4] = i["Br"] * o["dr"]
        Cc = np.zeros((2, nz))
        Cc[0, :no] = i["dr"] * o["C"]
        Cc[0, no:] = i["C"]
        Dc = np.zeros((2, 5))
        Dc[0, 1] = i["dr"] * o["dy"]
        Dc[0, 2] = i["dy"]
        Dc[0, 3] = i["dyd"]
        Dc[0, 4] = i["dr"] * o["dr"]
        Aw = np.zeros((nz, 2))
        if no:  # F_T saturation winds the outer integrator back: dF/dxi_o = dr_i * ki_o
            Aw[0, 0] = self.dt / (self.outer_.tt * i["dr"] * self.outer_.ki)
        u0 = np.array([0.0, self.beta])
        # equilibrium at rest with lean beta: theta* = -beta, F* = 0, so theta_ref* = theta* / b_i,
        # held by the outer integrator; the derivative filter starts at its steady value
        z0 = np.zeros(nz)
        if no and self.beta != 0:
            th_ref = -self.beta / self.inner_.b
            z0[0] = th_ref / self.outer_.ki
            if ni and self.inner_.derivative == "error":
                z0[no] = self.inner_.c * th_ref + self.beta
        return DiscreteLinearForm(Ac, Bc, Cc, Dc, u0, self.dt, Aw, z0,
                                  meta={"controller": self.name, "drives": "F_T"})

    def design_poles(self) -> NDArray[np.complex128]:
        return np.asarray(self.regulated_poles_, dtype=complex)

    def summary(self) -> dict[str, Any]:
        return {"controller": self.name, "dt": self.dt, "beta": self.beta,
                "gains": {"inner_pd": self.inner_.to_dict(), "outer_pi": self.outer_.to_dict()},
                "tuning": self.tuning_, "unregulated_states": self.unregulated_}
