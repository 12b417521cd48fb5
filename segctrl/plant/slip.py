r"""Higher-fidelity plant: wheel slip, rolling resistance and a torque-speed-limited motor.

The report's SimulationX phase (sections 3.5, 3.6, 4.2) found what the ideal
no-slip model hides: wheels that skid at low friction. This plant gives the wheel
its own degree of freedom and a tire-ground friction law.

State and inputs
----------------
``s = [x, x_dot, theta, theta_dot, wheel_angle, wheel_rate]`` (m, m/s, rad, rad/s,
rad, rad/s); the first four are the ideal plant's. ``u = [F_T, beta]`` (N, rad) as
for :class:`~segctrl.plant.ideal.IdealPlant`.

Thrust to torque
----------------
The thrust command maps to motor torque at the wheel, :math:`\tau_c = F_T R`,
limited by a DC motor's torque-speed envelope (voltage and current limits)

.. math::

    -\tau_s \min(1, 1 + \omega/\omega_0) \le \tau \le \tau_s \min(1, 1 - \omega/\omega_0),

with stall torque :math:`\tau_s` and no-load speed :math:`\omega_0`. The motor's
reaction torque acts on the base, which -- as in the report's model -- translates
without pitching (its prismatic joint takes the torque). On a rolling wheel
(:math:`R\omega = \dot x`) and with no limit this is exactly the report's thrust
F_T at the axle: the contact force is :math:`F_f = F_T - I_{O,w}\ddot x/R^2`, the
report's friction term, and eqs. (1)-(2) follow.

Equations of motion
-------------------
With :math:`m = M + M_u`, :math:`b = M_u L_G`, :math:`c = M_u L_G^2 + I_{G,u}`,
:math:`\phi = \theta + \beta`, slope :math:`\alpha` (x along the slope), push
:math:`F_p` (horizontal, at G) and the contact force :math:`F_f` (along the
ground, forward, on the wheel):

.. math::

    m\ddot x + b\cos(\phi+\alpha)\ddot\theta &= F_f + F_p\cos\alpha
        + b\sin(\phi+\alpha)\dot\theta^2 - m g\sin\alpha \\
    b\cos(\phi+\alpha)\ddot x + c\ddot\theta &= b g\sin\phi + F_p L_G\cos\phi \\
    I_{O,w}\dot\omega &= \tau - R F_f - c_{rr} N R \tanh(R\omega/v_{reg})

The normal force follows from Newton's law for the whole vehicle normal to the
ground (the base does not move normal to it, the rider's COM does):

.. math::

    N = m g\cos\alpha + F_p\sin\alpha
        - b\left(\ddot\theta\sin(\phi+\alpha) + \dot\theta^2\cos(\phi+\alpha)\right),

so it changes with the rider's motion. Friction is a regularized Coulomb law
with a Stribeck decay from static to kinetic, on the slip speed
:math:`v_s = \dot x - R\omega` (ground speed minus wheel surface speed):

.. math::

    F_f = -\mu(v_s)\,N\tanh(v_s/v_{reg}),\qquad
    \mu(v) = \mu_k + (\mu_s - \mu_k)\,e^{-(v/v_{st})^2}.

Because :math:`F_f` depends on :math:`N` and :math:`N` on :math:`\ddot\theta`,
the accelerations solve one linear 2x2 system (closed form below). When the
rider's motion would need a pulling ground (:math:`N < 0`) the wheel is
unloaded: friction and rolling resistance vanish (the plant has no vertical
degree of freedom, so it cannot bounce; the report's SimulationX bouncing is out
of scope).

Integration (stiffness)
-----------------------
On a gripping tire, the slip mode relaxes at the rate
:math:`\lambda \approx \mu N/v_{reg}\,(1/m + R^2/I_{O,w})`: about
:math:`1.4\times 10^5` 1/s at the defaults, so explicit RK4 would need steps
below 20 microseconds. :meth:`SlipPlant.step` instead takes a step of the
two-stage Rosenbrock W-method ROS2 (Verwer, Spee, Blom & Hundsdorfer, SIAM J.
Sci. Comput. 20, 1999; gamma = 1 + 1/sqrt(2)): L-stable, second order for any
approximation W of the Jacobian. W here holds the stiff velocity block only
(friction slope, rolling-resistance slope, motor torque-speed slope), so a step
costs two right-hand sides and two batched 3x3 solves. Default step
:data:`DEFAULT_STEP` = 1 ms; tests check that halving it changes nothing that
matters and that it agrees with scipy's Radau at tight tolerance.

Measurement
-----------
:meth:`SlipPlant.measure` returns what a real vehicle's sensors give: a wheel
encoder gives ``x = R * wheel_angle`` and ``x_dot = R * wheel_rate`` (it sees the
wheel, not the ground, so a skidding wheel lies about the speed), an IMU gives
theta and theta_dot.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.constants import MAX_SLOPE
from segctrl.errors import ParameterError
from segctrl.params import PARAMETER_DOCS, BatchParams, TransporterParams
from segctrl.plant.ideal import INPUT_NAMES, INPUT_UNITS
from segctrl.plant.protocol import PlantBase, take_params
from segctrl.plant.slip_params import SLIP_PARAMETER_DOCS, BatchSlipParams, SlipParams

__all__ = [
    "DEFAULT_STEP",
    "SLIP_METRIC_COLUMNS",
    "SLIP_SPEED_THRESHOLD",
    "SLIP_STATE_NAMES",
    "SLIP_STATE_UNITS",
    "SlipMonitor",
    "SlipPlant",
    "friction_coefficient",
    "motor_torque",
    "slip_rhs",
    "slip_speed",
]

SLIP_STATE_NAMES: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot", "wheel_angle", "wheel_rate")
SLIP_STATE_UNITS: tuple[str, ...] = ("m", "m/s", "rad", "rad/s", "rad", "rad/s")
#: Default fixed step of :meth:`SlipPlant.step` (s).
DEFAULT_STEP = 1e-3
#: A wheel counts as slipping (for ``slip_time``, slip events) while
#: ``|R*wheel_rate - x_dot|`` exceeds this (m/s): 4 regularization widths at the
#: default, where the friction is 99.9 % mobilized.
SLIP_SPEED_THRESHOLD = 0.02
#: Metrics the slip plant adds to every closed-loop run (see :class:`SlipMonitor`).
SLIP_METRIC_COLUMNS: tuple[str, ...] = ("max_slip_speed", "slip_time", "slip_events", "ground_x", "ground_speed")

Params = TransporterParams | BatchParams
Slip = SlipParams | BatchSlipParams
_GAMMA = 1.0 + 1.0 / np.sqrt(2.0)


def friction_coefficient(v_slip: ArrayLike, q: Slip) -> NDArray[np.float64]:
    """Signed friction coefficient F_f/N (dimensionless) at slip speed v_slip (m/s).

    ``-mu(v) tanh(v / v_reg)`` with the Stribeck decay ``mu(v)`` from static to
    kinetic; it opposes the slip and its magnitude never exceeds friction_static.
    """
    v = np.asarray(v_slip, dtype=float)
    mu = q.friction_kinetic + (q.friction_static - q.friction_kinetic) * np.exp(-(v / q.stribeck_speed) ** 2)
    return -mu * np.tanh(v / q.regularization_speed)


def motor_torque(command: ArrayLike, wheel_rate: ArrayLike, q: Slip) -> tuple[Any, Any]:
    """Motor torque (N m) after the torque-speed limits, and its slope d tau/d omega.

    Parameters
    ----------
    command : array_like
        Demanded torque F_T R (N m).
    wheel_rate : array_like
        Wheel speed omega (rad/s).
    q : SlipParams or BatchSlipParams

    Returns
    -------
    tau : ndarray
        Delivered torque (N m).
    dtau : ndarray
        Its derivative with respect to omega (N m s/rad) where the speed line is active, else 0.
    """
    cmd = np.asarray(command, dtype=float)
    w = np.asarray(wheel_rate, dtype=float)
    if isinstance(q, SlipParams) and not q.motor_limited:
        return cmd, 0.0
    ts = np.asarray(q.motor_stall_torque, dtype=float)
    finite = np.isfinite(ts)
    ts_f = np.where(finite, ts, 1e300)
    slope = ts_f / q.motor_no_load_speed
    hi_line = ts_f - slope * w          # voltage limit, driving forward
    lo_line = -ts_f - slope * w         # voltage limit, driving backward
    hi = np.minimum(ts_f, hi_line)
    lo = np.maximum(-ts_f, lo_line)
    tau = np.minimum(np.maximum(cmd, lo), hi)
    on_line = ((cmd > hi) & (hi_line < ts_f)) | ((cmd < lo) & (lo_line > -ts_f))
    dtau = np.where(on_line, -slope, 0.0)
    return tau, dtau


def slip_speed(s: ArrayLike, p: Params) -> NDArray[np.float64]:
    """Slip speed R*wheel_rate - x_dot (m/s) of state(s) s of shape (..., 6); > 0: spinning."""
    s = np.asarray(s, dtype=float)
    return p.wheel_radius * s[..., 5] - s[..., 1]


def _core(s: NDArray[np.float64], u: NDArray[np.float64], p: Params, q: Slip,
          push: ArrayLike) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """State derivative and intermediate quantities (normal force, friction, torque)."""
    xd, th, thd, om = s[..., 1], s[..., 2], s[..., 3], s[..., 5]
    thrust, beta = u[..., 0], u[..., 1]
    R = p.wheel_radius
    m = p.total_mass
    b = p.coupling
    c = p.axle_pitch_inertia
    alpha = q.slope
    phi = th + beta
    sa, ca = np.sin(alpha), np.cos(alpha)
    sp, cp = np.sin(phi + alpha), np.cos(phi + alpha)
    vs = xd - R * om
    fhat = friction_coefficient(vs, q)
    rhat = -q.rolling_resistance * R * np.tanh(R * om / q.regularization_speed)
    tau, dtau = motor_torque(thrust * R, om, q)
    n0 = m * p.gravity * ca + push * sa - b * cp * thd**2
    r1_free = push * ca + b * sp * thd**2 - m * p.gravity * sa
    r2 = b * p.gravity * np.sin(phi) + push * p.com_height * np.cos(phi)

    def accel(f: Any) -> tuple[Any, Any]:
        m12 = b * cp + f * b * sp
        det = m * c - b * cp * m12
        r1 = f * n0 + r1_free
        return (c * r1 - m12 * r2) / det, (m * r2 - b * cp * r1) / det

    xdd, thdd = accel(fhat)
    normal = n0 - b * sp * thdd
    lifted = normal < 0
    if np.any(lifted):
        xdd0, thdd0 = accel(0.0)
        xdd = np.where(lifted, xdd0, xdd)
        thdd = np.where(lifted, thdd0, thdd)
        normal = np.where(lifted, 0.0, normal)
    friction = fhat * normal
    omd = (tau - R * friction + rhat * normal) / p.wheel_inertia
    sdot = np.empty(np.broadcast(s, thdd[..., None]).shape)
    sdot[..., 0] = xd
    sdot[..., 1] = xdd
    sdot[..., 2] = thd
    sdot[..., 3] = thdd
    sdot[..., 4] = om
    sdot[..., 5] = omd
    aux = {"normal": normal, "friction": friction, "torque": tau, "dtau": dtau, "v_slip": vs,
           "fhat": fhat, "m": m, "b_cos": b * cp, "c": c}
    return sdot, aux


def slip_rhs(s: NDArray[np.float64], u: NDArray[np.float64], p: Params, q: Slip,
             push: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Fast, unchecked state derivative for arrays of shape (..., 6) and (..., 2)."""
    return _core(s, u, p, q, push)[0]


def _w_factors(s: NDArray[np.float64], p: Params, q: Slip, aux: dict[str, Any], hg: float) -> tuple[Any, ...]:
    r"""Entries of the symmetric W = M3 - h*gamma*D on the velocities (x_dot, theta_dot, wheel_rate).

    M3 = [[m, b cos, 0], [b cos, c, 0], [0, 0, Iw]] is the mass matrix (friction-normal
    coupling left out: W need not be exact), D = k_f g g^T + k_w e3 e3^T with g = (1, 0, -R)
    the tangent slopes of the stiff forces: friction (k_f = dF_f/dv_s) and wheel torque
    (k_w: rolling resistance and motor torque-speed line). Only dissipative parts (<= 0)
    are kept, so W stays positive definite; the Stribeck decay stays explicit.
    """
    R = p.wheel_radius
    vs = aux["v_slip"]
    vreg = q.regularization_speed
    mu = q.friction_kinetic + (q.friction_static - q.friction_kinetic) * np.exp(-(vs / q.stribeck_speed) ** 2)
    k_f = -aux["normal"] * mu * (1.0 - np.tanh(vs / vreg) ** 2) / vreg
    k_w = (-q.rolling_resistance * aux["normal"] * R**2 * (1.0 - np.tanh(R * s[..., 5] / vreg) ** 2) / vreg
           + aux["dtau"])
    a = aux["m"] - hg * k_f
    e = hg * k_f * R
    f = p.wheel_inertia - hg * (R**2 * k_f + k_w)
    return a, aux["b_cos"], aux["c"], e, f, aux["m"], p.wheel_inertia


def _solve_w(W: tuple[Any, ...], fvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """k with (I - h gamma J) k = f, J = [[0, 0], [0, M3^-1 D]] on the velocity states (closed form)."""
    a, bc, c, e, f, m, iw = W
    f1, f2, f3 = fvec[..., 1], fvec[..., 3], fvec[..., 5]
    r1 = m * f1 + bc * f2          # M3 @ f on the velocities
    r2 = bc * f1 + c * f2
    r3 = iw * f3
    k1 = (r1 - bc * r2 / c - e * r3 / f) / (a - bc * bc / c - e * e / f)
    k = fvec.copy()
    k[..., 1] = k1
    k[..., 3] = (r2 - bc * k1) / c
    k[..., 5] = (r3 - e * k1) / f
    return k


def _ros2_once(s: NDArray[np.float64], u: NDArray[np.float64], p: Params, q: Slip,
               push: ArrayLike, h: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """One ROS2 step, and the runs whose step crossed the friction law's knee (unreliable)."""
    f0, aux = _core(s, u, p, q, push)
    W = _w_factors(s, p, q, aux, h * _GAMMA)
    k1 = _solve_w(W, f0)
    s1 = s + h * k1
    f1 = _core(s1, u, p, q, push)[0]
    k2 = _solve_w(W, f1 - 2.0 * k1)
    s_new = s + h * (1.5 * k1 + 0.5 * k2)
    # The tangent W is exact where the step stays on one side of the tanh knee. A step that
    # starts in the saturated (sliding) part, where the tangent slope is ~0, and whose stage
    # or end lands on the other side of zero slip has jumped through the stiff region
    # explicitly: such runs are redone with smaller steps (a slip burst otherwise).
    R = p.wheel_radius
    z0 = (s[..., 1] - R * s[..., 5]) / q.regularization_speed
    z1 = (s1[..., 1] - R * s1[..., 5]) / q.regularization_speed
    z2 = (s_new[..., 1] - R * s_new[..., 5]) / q.regularization_speed
    bad = (((z0 * z1 < 0) & (np.maximum(np.abs(z0), np.abs(z1)) > 1.0))
           | ((z0 * z2 < 0) & (np.maximum(np.abs(z0), np.abs(z2)) > 1.0)))
    return s_new, np.asarray(bad)


def _rows(value: Any, idx: NDArray[np.int64], n: int) -> Any:
    """Rows idx of a per-run array of shape (n,) (scalars pass through)."""
    arr = np.asarray(value)
    return arr[idx] if arr.ndim and arr.shape[0] == n else value


def _subset(obj: Any, names: Any, idx: NDArray[np.int64], n: int) -> Any:
    if isinstance(obj, (TransporterParams, SlipParams)):
        return obj
    out = type(obj).__new__(type(obj))
    for name in names:  # already validated: slice without re-checking
        object.__setattr__(out, name, _rows(getattr(obj, name), idx, n))
    return out


#: Refinement of a step that crossed the knee: REFINE substeps, at most MAX_DEPTH levels.
REFINE, MAX_DEPTH = 8, 3


def ros2_step(s: NDArray[np.float64], u: NDArray[np.float64], p: Params, q: Slip,
              push: ArrayLike, h: float, _depth: int = 0) -> NDArray[np.float64]:
    """One ROS2 step of length h (s) from state(s) s of shape (..., 6).

    Runs whose step jumped across the friction knee are redone with ``REFINE`` substeps
    (recursively, at most ``MAX_DEPTH`` levels): stick-slip transitions get small steps,
    everything else the full step.
    """
    s_new, bad = _ros2_once(s, u, p, q, push, h)
    if _depth >= MAX_DEPTH or not np.any(bad):
        return s_new
    if s.ndim == 1:
        sub = s
        for _ in range(REFINE):
            sub = ros2_step(sub, u, p, q, push, h / REFINE, _depth + 1)
        return sub
    n = s.shape[0]
    idx = np.flatnonzero(bad)
    ps, qs = _subset(p, PARAMETER_DOCS, idx, n), _subset(q, SLIP_PARAMETER_DOCS, idx, n)
    us, fs = np.asarray(u)[idx] if np.ndim(u) == 2 else u, _rows(push, idx, n)
    sub = s[idx]
    for _ in range(REFINE):
        sub = ros2_step(sub, us, ps, qs, fs, h / REFINE, _depth + 1)
    s_new[idx] = sub
    return s_new


class SlipPlant(PlantBase):
    """Wheel-slip plant with the checked/fast entry pair of :class:`IdealPlant`.

    Parameters
    ----------
    params : TransporterParams or BatchParams, optional
        Physical parameters; the report's defaults if omitted.
    slip : SlipParams or BatchSlipParams, optional
        Tire, ground and motor parameters; :class:`SlipParams` defaults if omitted.
    slope : float, optional
        Ground slope (rad); overrides ``slip.slope`` if given.
    """

    name = "slip"
    #: the wheel encoder reads R * wheel angle, which is not the base's position while the wheel skids
    measures_truth = False
    state_names = SLIP_STATE_NAMES
    state_units = SLIP_STATE_UNITS
    input_names = INPUT_NAMES
    input_units = INPUT_UNITS
    n_states = 6
    #: Largest fixed step (s) at which :meth:`step` is accurate (see the tests).
    max_step = DEFAULT_STEP
    #: solve_ivp method for reference runs: implicit, because the friction law is stiff.
    ivp_method = "Radau"
    #: The tire, ground and motor parameters of the ``[plant]`` table.
    parameters: ClassVar[type | None] = SlipParams
    per_run_slope: ClassVar[bool] = True
    metric_columns: ClassVar[tuple[str, ...]] = SLIP_METRIC_COLUMNS

    def __init__(self, params: Params | None = None, slip: Slip | None = None, *,
                 slope: float | None = None) -> None:
        self.params = params if params is not None else TransporterParams()
        q = slip if slip is not None else SlipParams()
        if slope is not None:
            arr = np.asarray(slope, dtype=float)
            if not np.all(np.isfinite(arr) & (np.abs(arr) < MAX_SLOPE)):
                raise ParameterError(f"slope = {slope!r} rad: must be finite with |slope| < pi/4")
            if arr.ndim == 0 and isinstance(q, SlipParams):
                q = q.replace(slope=float(arr))
            else:
                base = q if isinstance(q, SlipParams) else q[0]
                values = {n: getattr(q, n) for n in SlipParams.names()}
                values["slope"] = arr
                q = BatchSlipParams(**values) if not isinstance(q, SlipParams) else \
                    BatchSlipParams.broadcast(base, slope=arr)
        self.slip = q

    @property
    def slope(self) -> Any:
        """Ground slope (rad)."""
        return self.slip.slope

    def __repr__(self) -> str:
        return f"SlipPlant({self.params!r}, {self.slip!r})"

    # ------------------------------------------------------------------ dynamics
    def dynamics(self, t: float, s: ArrayLike, u: ArrayLike, push: ArrayLike = 0.0) -> NDArray[np.float64]:
        """State derivative for one state (6,) or a batch (n, 6); checked shapes.

        Parameters
        ----------
        t : float
            Time (s); unused (time-invariant), kept for solver signatures.
        s : array_like of shape (6,) or (n, 6)
            [x, x_dot, theta, theta_dot, wheel_angle, wheel_rate] (m, m/s, rad, rad/s, rad, rad/s).
        u : array_like of shape (2,) or (n, 2)
            [F_T, beta] (N, rad).
        push : array_like, optional
            Horizontal force on the rider's COM (N), scalar or shape (n,).
        """
        s, u = self._checked(s, u)
        return slip_rhs(s, u, self.params, self.slip, push)

    def rhs(self, s: NDArray[np.float64], u: NDArray[np.float64], push: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Fast, unchecked state derivative of states (..., 6), inputs (..., 2) (see :func:`slip_rhs`)."""
        return slip_rhs(s, u, self.params, self.slip, push)

    def step(self, s: NDArray[np.float64], u: NDArray[np.float64], push: ArrayLike, h: float) -> NDArray[np.float64]:
        """Advance state(s) of shape (..., 6) by one fixed step h (s), inputs held (ROS2)."""
        return ros2_step(s, u, self.params, self.slip, push, h)

    def forces(self, s: ArrayLike, u: ArrayLike, push: ArrayLike = 0.0) -> dict[str, NDArray[np.float64]]:
        """Normal force N, contact force F_f, motor torque (N, N, N m) and slip speed (m/s)."""
        s, u = self._checked(s, u)
        aux = _core(s, u, self.params, self.slip, push)[1]
        return {"normal": aux["normal"], "friction": aux["friction"], "torque": aux["torque"],
                "slip_speed": -aux["v_slip"]}

    # ------------------------------------------------------------------ sensors
    def measure(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Encoder + IMU view [R wheel_angle, R wheel_rate, theta, theta_dot] of state(s) (..., 6)."""
        R = np.asarray(self.params.wheel_radius, dtype=float)
        return np.stack((R * s[..., 4], R * s[..., 5], s[..., 2], s[..., 3]), axis=-1)

    def canonical(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """True [x, x_dot, theta, theta_dot] (ground truth, not what sensors see)."""
        return s[..., :4]

    def slip_speed(self, s: ArrayLike) -> NDArray[np.float64]:
        """Slip speed R*wheel_rate - x_dot (m/s)."""
        return slip_speed(s, self.params)

    def monitor(self, n: int) -> SlipMonitor:
        """A :class:`SlipMonitor` for n runs (the engine calls it once per batch chunk)."""
        return SlipMonitor(self, n)

    def take(self, idx: NDArray[np.int64]) -> SlipPlant:
        """The plant restricted to runs ``idx``: per-run transporter and slip parameters sliced."""
        p = take_params(self.params, idx) if isinstance(self.params, BatchParams) else self.params
        q = self.slip
        if isinstance(q, BatchSlipParams):
            n = len(q)
            q = BatchSlipParams.__new__(BatchSlipParams)
            for name in SLIP_PARAMETER_DOCS:  # already validated: slice without re-checking
                value = getattr(self.slip, name)
                object.__setattr__(q, name, np.broadcast_to(value, (n,))[idx] if np.ndim(value) else value)
        return SlipPlant(p, q)

    def initial_state(self, theta0: float = 0.0, x_dot0: float = 0.0) -> NDArray[np.float64]:
        """At rest except for tilt theta0 (rad) and speed x_dot0 (m/s), the wheel rolling."""
        return np.array([0.0, x_dot0, theta0, 0.0, 0.0, x_dot0 / float(np.mean(self.params.wheel_radius))])

    # ------------------------------------------------------------------ design, campaigns, CLI
    def design_params(self) -> Any:
        """The transporter parameters: controllers are designed on the report's ideal (no-slip) model."""
        return self.params

    def campaign_summary(self, metric: Callable[[str], NDArray[Any]]) -> dict[str, Any]:
        """``{"slip": ...}``: slip statistics of a campaign's runs (``metric(name)``: one stored metric).

        ``runs_with_slip`` / ``slip_fraction``: runs whose wheels slipped at least once;
        ``upright_with_slip``: runs that slipped yet stayed up; ``mean_slip_time`` (s),
        ``slip_time_p95`` (s), ``max_slip_speed_p95`` (m/s), ``slip_events_total``.
        """
        st = np.asarray(metric("slip_time"), dtype=float)
        ms = np.asarray(metric("max_slip_speed"), dtype=float)
        ev = np.asarray(metric("slip_events"), dtype=float)
        tipped = np.asarray(metric("tipped")).astype(bool)
        slipped = st > 0
        n = int(st.size)
        nan = float("nan")
        return {"slip": {
            "runs_with_slip": int(slipped.sum()), "slip_fraction": float(slipped.mean()) if n else nan,
            "upright_with_slip": int((slipped & ~tipped).sum()),
            "mean_slip_time": float(st.mean()) if n else nan,
            "slip_time_p95": float(np.percentile(st, 95)) if n else nan,
            "max_slip_speed_p95": float(np.percentile(ms, 95)) if n else nan,
            "slip_events_total": int(ev.sum())}}

    def metrics_text(self, metrics: dict[str, Any]) -> list[str]:
        """The open loop's wheel-slip line (from the run's ``slip_*`` metrics)."""
        if metrics["slip_time"] > 0:
            return [f"wheels slipped for {metrics['slip_time']:.3f} s from t = {metrics['slip_onset_time']:.3f} s "
                    f"(theta = {metrics['slip_onset_theta']:+.3f} rad); max slip speed "
                    f"{metrics['max_slip_speed']:.3f} m/s"]
        return [f"wheels rolled without slipping (max slip speed {metrics['max_slip_speed']:.4f} m/s)"]


class SlipMonitor:
    """Slip metrics of n runs, accumulated step by step (no trajectory needed).

    The one place the slip metrics are computed, for the closed loop and the open loop alike
    (the engine feeds it after every substep):

    * ``max_slip_speed`` (m/s): max of ``|R*wheel_rate - x_dot|``;
    * ``slip_time`` (s): time with it above :data:`SLIP_SPEED_THRESHOLD`. A step counts with
      the time the run spent in it: the full step, or, for the step in which the rider
      tipped, the part up to the interpolated tip (so ``slip_time`` never exceeds the time
      upright);
    * ``slip_events``: number of separate slip intervals;
    * ``ground_x`` (m) and ``ground_speed`` (m/s): the true base position and speed at the
      end (or the tip) -- the engine's ``final_x``/``final_speed`` are what the wheel encoder
      says;
    * with ``result(onset=True)`` also ``slip_onset_time`` (s) and ``slip_onset_theta`` (rad):
      when the wheels first slipped (the end of that step) and the pitch then; NaN if never.

    Only runs marked alive (upright) are updated.
    """

    def __init__(self, plant: SlipPlant, n: int) -> None:
        self.plant = plant
        self.max_slip = np.zeros(n)
        self.slip_time = np.zeros(n)
        self.events = np.zeros(n, dtype=np.int64)
        self._was = np.zeros(n, dtype=bool)
        self.ground = np.zeros((n, 2))
        self.onset_time = np.full(n, np.nan)
        self.onset_theta = np.full(n, np.nan)

    def update(self, s: NDArray[np.float64], alive: NDArray[np.bool_], h: Any, t: Any) -> None:
        """Account one step ending at states s (n, 6) at time(s) t (s).

        ``h`` (s, scalar or (n,)): how long each run was in the step (less than the step
        for a run that tipped inside it).
        """
        v = np.abs(self.plant.slip_speed(s))
        v = np.where(np.isfinite(v), v, 0.0)
        self.max_slip = np.where(alive, np.maximum(self.max_slip, v), self.max_slip)
        slipping = alive & (v > SLIP_SPEED_THRESHOLD)
        self.slip_time += np.where(slipping, h, 0.0)
        self.events += slipping & ~self._was
        first = slipping & np.isnan(self.onset_time)
        if first.any():
            self.onset_time[first] = np.broadcast_to(t, first.shape)[first]
            self.onset_theta[first] = s[first, 2]
        self._was = np.where(alive, slipping, self._was)
        self.ground = np.where(alive[:, None], s[:, :2], self.ground)

    def result(self, *, onset: bool = False) -> dict[str, NDArray[Any]]:
        """``{"max_slip_speed", "slip_time", "slip_events", "ground_x", "ground_speed"}``, shape (n,).

        With ``onset``, also ``slip_onset_time`` and ``slip_onset_theta``.
        """
        out = {"max_slip_speed": self.max_slip.copy(), "slip_time": self.slip_time.copy(),
               "slip_events": self.events.copy(), "ground_x": self.ground[:, 0].copy(),
               "ground_speed": self.ground[:, 1].copy()}
        if onset:
            out.update(slip_onset_time=self.onset_time.copy(), slip_onset_theta=self.onset_theta.copy())
        return out
