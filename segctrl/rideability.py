r"""Rideability, measured: the coupled rider-vehicle loop, linear.

The vehicle is a design's own linear closed loop as ``segctrl design`` builds it: the design's
linear law at its dt, on its sensors and estimator when it has them (the interconnection of
:func:`segctrl.estimation.analysis.closed_loop_blocks`; the states themselves, C = I, D = 0,
otherwise). The rider (:func:`segctrl.rider.rider_dynamics`, the one realization of the
operator's lags) perceives the TRUE speed error e = v_wish - x_dot and its rate
e' = v_wish' - x_ddot and leans, a delay tau later; the lean adds to the plant's beta (and the
accelerometer feels it, as it feels any beta).

The delay, exactly, with a sampled vehicle
------------------------------------------
The rider is continuous and the vehicle's controller is sampled, so the coupled loop is a
periodic delay system. It is analysed by semi-discretization (Insperger & Stepan,
*Semi-Discretization for Time-Delay Systems*, 2011) at a fine step h = dt / N (N =
:func:`substeps`, h <= :data:`SUBSTEP_S`): the plant and the rider's lags are continuous and
discretized exactly over each h (ZOH of the controller's held command); the rider's lean is
sampled at each h, held, and delayed by the exact fractional delay of a held signal
(:func:`segctrl.analysis.loops.delayed_zoh`, whole sub-steps and the fraction). A held sample
is on average h/2 late, so the held lean is delayed by tau - h/2: the analysed delay is then tau
to O(h^2) (checked against Stepan's closed form in tests/test_rider_textbook.py). The loop is
lifted over one controller period; its monodromy matrix (:func:`coupled_matrix`) is stable iff
its spectral radius is below 1 (an unfed position's pole at z = 1, a state nothing reads, is set
aside as ``segctrl design`` does).

:func:`rider_delay_margin` is the SMALLEST rider delay at which the coupled loop loses
stability (a delayed loop can regain stability at larger delays; that does not count). Its
candidate is the classical delay margin over ALL crossovers of the loop broken at the rider's lean
(:func:`rider_loop`: the first root crossing of a loop stable without delay is at the smallest of
them); the lift then finds it exactly, bracketed stable below and unstable above, by regula falsi
on the spectral radius. Should the lift be unstable below the candidate already, the coarse lift
(h = dt) is scanned from 0 in steps of :data:`SCAN_STEP_S` for the first loss.

How the vehicle answers a held lean (:func:`steady_lean`, the feel) is its sampled loop near DC:
a steady speed (the feel is its inverse), none (it fights the rider: it regulates its position,
holds its speed, or cancels the lean) or a steady acceleration. For a rider without lags the
lean follows the felt acceleration directly (a neutral delay loop): its fast chain of roots
decays only as the lead's direct gain allows, and is judged with the dominant modes.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from segctrl.analysis.loops import delayed_zoh, zoh_matrices
from segctrl.controllers.common import driven_inputs, unread_states
from segctrl.controllers.registry import controller_from_design
from segctrl.errors import ParameterError
from segctrl.estimation.analysis import closed_loop_blocks
from segctrl.estimation.settings import loop_from_design
from segctrl.linearization import design_linear_model
from segctrl.rider.model import rider_dynamics, rider_response
from segctrl.rider.settings import MAX_RIDER_DELAY, RiderSettings, rider_settings

__all__ = [
    "CHECKED_DELAYS",
    "REASONS",
    "RIDER_DELAY_RANGE",
    "Rideability",
    "VehicleLoop",
    "coupled_matrix",
    "least_damping",
    "one_blas_thread",
    "rideability",
    "rider_delay_margin",
    "rider_loop",
    "spectral_radius",
    "speed_step",
    "steady_lean",
    "substeps",
    "vehicle_loop",
    "vehicle_stable",
    "wished_top_speed_kmh",
]

#: Longest fine step h (s) of the semi-discretization (dt = 0.01 s: N = 2 sub-steps of 5 ms).
SUBSTEP_S: float = 0.005
#: Delay step (s) of the coarse scan for the first loss of stability.
SCAN_STEP_S: float = 0.005
#: The riders' delays the coupled loop must ride with (s): measured balancing delays 0.10-0.15 s,
#: reaction time about 0.2 s, the Monte Carlo's range 0.10-0.25 s.
RIDER_DELAY_RANGE: tuple[float, float] = (0.10, 0.25)
#: Least damping ratio of the coupled loop's modes for a rider in :data:`RIDER_DELAY_RANGE`: below
#: it the ride rings (0.1: a step overshoots by 73 %, the oscillation decays by half in 1.1 cycles).
MIN_DAMPING: float = 0.1
#: Decay rate (1/s) above which a coupled mode is gone before a rider feels it (the delay's chain of
#: fast roots near the Nyquist frequency): left out of the damping judged.
DOMINANT_RATE: float = 10.0
#: Frequencies (rad/s) at which the lean -> speed response is taken as its DC value (far below the
#: vehicles' slowest modes, tenths of a rad/s), the second to tell an integrating response (10x larger).
DC_FREQUENCIES: tuple[float, float] = (1e-4, 1e-5)
#: A steady speed per lean (m/s per rad) below which a held lean gives no speed: 0.1 rad, 1 mm/s.
NO_SPEED: float = 0.01
#: Longest delay (s) searched for the loss of stability: twice the longest human delay accepted.
MARGIN_SEARCH_S: float = 2.0 * MAX_RIDER_DELAY
#: Speed-step settling band (fraction of the final speed).
SETTLING_BAND: float = 0.02
#: Longest speed-step response (s).
STEP_HORIZON_S: float = 60.0

#: Why a design is not rideable: name -> what it means.
REASONS: dict[str, str] = {
    "no_linear_law": "the controller has no linear law to analyse (it optimizes at every sample, or feeds "
                     "nothing back)",
    "vehicle_unstable": "the vehicle's own closed loop is unstable without a rider",
    "fights_rider": "the vehicle regulates against the lean: a held lean gives no steady speed",
    "wrong_way": "a forward lean gives backward speed",
    "rider_oscillation": "the coupled rider-vehicle loop is unstable or rings for a rider delay inside "
                         f"{RIDER_DELAY_RANGE[0]:g}-{RIDER_DELAY_RANGE[1]:g} s",
    "too_much_lean": "the wished top speed needs more lean than the rider holds (lean_max)",
}


@dataclass(frozen=True)
class VehicleLoop:
    r"""The vehicle side of the coupled loop: a continuous plant under a sampled controller.

    Plant :math:`\dot s = A s + B u + b_\ell\,\ell` (u held over dt, :math:`\ell` the rider's lean);
    the rider feels the speed :math:`v = c_v s` and its rate :math:`c_v \dot s`. Controller state c
    (the stored inputs the sensors read and the law's state, :func:`closed_loop_blocks`'s order):
    :math:`c_{k+1} = M [s_k; c_k] + m_\ell\,\ell(t_{k+1}^-)`, :math:`u_k = U [s_k; c_k]`.

    Attributes
    ----------
    A : ndarray (n, n)
    B : ndarray (n, m)
        Plant inputs driven by the controller (m = 0: no controller).
    lean : ndarray (n,)
        Input column of the rider's lean (rad).
    speed : ndarray (n,)
        The speed the rider feels (m/s), a row on s.
    dt : float
        The controller's period (s).
    M : ndarray (nc, n + nc)
    U : ndarray (m, n + nc)
    lean_store : ndarray (nc,)
        Where the lean acting just before a sample enters the controller's state (the stored beta
        the accelerometer reads).
    holds : str
        What the law regulates against a held lean: ``"position"`` (it reads x), ``"speed_hold"`` (it
        reads the speed, not x), ``"cancels"`` (neither: a pitch loop cancelling the lean).
    name : str
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    lean: NDArray[np.float64]
    speed: NDArray[np.float64]
    dt: float
    M: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    U: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    lean_store: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    holds: str = "cancels"
    name: str = ""

    def __post_init__(self) -> None:
        A = np.atleast_2d(np.asarray(self.A, dtype=float))
        n = A.shape[0]
        B = np.asarray(self.B, dtype=float).reshape(n, -1)
        m = B.shape[1]
        M = np.asarray(self.M, dtype=float)
        nc = M.shape[0] if M.size else 0
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "lean", np.asarray(self.lean, dtype=float).reshape(n))
        object.__setattr__(self, "speed", np.asarray(self.speed, dtype=float).reshape(n))
        object.__setattr__(self, "M", M.reshape(nc, n + nc))
        object.__setattr__(self, "U", np.asarray(self.U, dtype=float).reshape(m, n + nc))
        object.__setattr__(self, "lean_store", np.asarray(self.lean_store, dtype=float).reshape(nc))
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"dt = {self.dt!r}: must be a period > 0 s")

    @property
    def n_controller(self) -> int:
        """Number of controller states nc."""
        return int(self.M.shape[0])


def vehicle_loop(design: Any) -> VehicleLoop | None:
    """A design's linear closed loop, with the rider's lean as an input (None: no linear law).

    The law and the loop of ``segctrl design``: the controller's linear form on the states, or, with an
    ``[estimator]`` whose loop on the sensors is linear, that loop's form on the linearized sensors
    (:func:`segctrl.estimation.analysis.output_feedback`'s). The rider's lean adds to beta.
    """
    form = controller_from_design(design).linear_form()
    if form is None or not driven_inputs(form):
        return None
    unread = unread_states(form)
    holds = "position" if not unread else ("speed_hold" if unread == ["x"] else "cancels")
    plant = design_linear_model(design)
    C, D = np.eye(4), np.zeros((4, 2))
    if design.section("estimator") is not None:
        loop = loop_from_design(design)
        if loop.sensors() is not None and loop.linear_form() is not None:
            form = loop.local_linear_form()
            C, D, _ = loop.sensors().linear_output(plant, design.params.gravity, theta_star=-float(loop.estimator.beta))
    # the controller's rows of the sampled loop (the plant's rows, zero here, are the lift's)
    A_cl, _, U = closed_loop_blocks(np.zeros((4, 4)), np.zeros((4, 2)), 0, 0, C, D, form, np.eye(2))
    nc = A_cl.shape[0] - 4
    store = np.zeros(nc)
    store[1] = 1.0  # the stored beta u_{k-1}: the sensors read the lean with it
    return VehicleLoop(A=plant.A, B=plant.B, lean=plant.B[:, 1], speed=np.array([0.0, 1.0, 0.0, 0.0]),
                       dt=float(form.dt), M=A_cl[4:], U=U, lean_store=store, holds=holds, name=design.name)


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS on one thread within the block (threadpoolctl, when installed): the lifts' eigenvalue problems
    are a few hundred states, where a second BLAS thread fighting other processes for the cores is ten
    times slower, not faster."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - an optional speed-up
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def substeps(dt: float) -> int:
    """Sub-steps N of the fine lift: h = dt / N <= :data:`SUBSTEP_S`."""
    return max(1, math.ceil(dt / SUBSTEP_S - 1e-9))


def _zoh(A: NDArray[np.float64], B: NDArray[np.float64], h: float) -> NDArray[np.float64]:
    """The ZOH input matrix over h of x' = A x + B u (:func:`segctrl.analysis.loops.zoh_matrices`)."""
    return zoh_matrices(A, B, h)[1]


@dataclass(frozen=True)
class _Lift:
    """The coupled loop over one controller period: Z+ = T Z + Ew w + Ei w'_0 (see :func:`coupled_matrix`)."""

    T: NDArray[np.float64]
    Ew: NDArray[np.float64]    # a wish held over the period
    Ei: NDArray[np.float64]    # a wish step's rate (W / h over the first sub-step), per unit W
    speed: NDArray[np.float64]  # the speed, a row on Z
    lean: NDArray[np.float64]   # the applied lean at the sample, a row on Z
    keep: NDArray[np.intp]      # the states that matter (the unfed integrators set aside)


def _lift(vehicle: VehicleLoop, rider: RiderSettings, delay: float, n_sub: int) -> _Lift:
    rd = rider_dynamics(rider)
    A, B, lean, c_v = vehicle.A, vehicle.B, vehicle.lean, vehicle.speed
    n, m = B.shape
    nr = rd.order
    h = vehicle.dt / n_sub
    sA, sB, sl = c_v @ A, c_v @ B, float(c_v @ lean)
    # continuous: xi = [s, r]; r' = Ar r + Br[:, 0] (w - v) + Br[:, 1] (w' - a), a = sA s + sB u + sl l
    nx = n + nr
    Aa = np.zeros((nx, nx))
    Aa[:n, :n] = A
    Aa[n:, :n] = -np.outer(rd.B[:, 0], c_v) - np.outer(rd.B[:, 1], sA)
    Aa[n:, n:] = rd.A
    Bu = np.vstack((B, -np.outer(rd.B[:, 1], sB))) if m else np.zeros((nx, 0))
    Bl = np.concatenate((lean, -rd.B[:, 1] * sl)).reshape(nx, 1)
    Bw = np.vstack((np.zeros((n, 2)), rd.B))
    held = max(delay - 0.5 * h, 0.0)  # a held sample is h/2 late on average
    Ad, Bd = delayed_zoh(Aa, Bl, h, held)
    q = Ad.shape[0] - nx
    d = math.floor(held / h + 1e-9)
    frac = q > d  # delayed_zoh stores one more input when the delay has a fraction of h
    nS = nx + q + 1  # one more slot: the lean acting just before the next sub-step

    def slot(t: int) -> int:  # the lean command of t sub-steps ago
        return nx + t - 1

    Adp = np.zeros((nS, nS))
    Adp[:nx + q, :nx + q] = Ad
    Bdp = np.zeros(nS)
    Bdp[:nx + q] = Bd[:, 0]
    if q:
        Adp[slot(q + 1), slot(q)] = 1.0
    else:
        Bdp[slot(1)] = 1.0
    G = _zoh(Aa, np.hstack((Bu, Bw)), h)
    Gu = np.vstack((G[:, :m], np.zeros((nS - nx, m))))
    Gw = np.vstack((G[:, m:], np.zeros((nS - nx, 2))))
    # the lean command at a sub-step: Lx Xi + Lu u + Lw [w, w']; the lean applied at the sub-step's start
    app = d + 1 if frac else d  # 0: the command itself (no delay; an algebraic loop through D of the rider)
    Dr = rd.D[0]
    Lx = np.zeros(nS)
    Lx[n:nx] = rd.C[0]
    Lx[:n] = -Dr[0] * c_v - Dr[1] * sA
    Lu = -Dr[1] * sB
    Lw = Dr.copy()
    if app >= 1:
        Lx[slot(app)] += -Dr[1] * sl
    else:
        g = 1.0 + Dr[1] * sl
        if abs(g) < 1e-12:
            raise ParameterError("the rider's lead cancels the lean's own acceleration: an ill-posed loop")
        Lx, Lu, Lw = Lx / g, Lu / g, Lw / g
    F = Adp + np.outer(Bdp, Lx)
    Fu = Gu + np.outer(Bdp, Lu)
    Fw = Gw + np.outer(Bdp, Lw)
    # one controller period
    FN = np.eye(nS)
    Su = np.zeros((nS, m))
    Sw = np.zeros(nS)
    for _ in range(n_sub):
        Su = F @ Su + Fu
        Sw = F @ Sw + Fw[:, 0]
        FN = F @ FN
    Fi = np.linalg.matrix_power(F, n_sub - 1) @ Fw[:, 1] / h
    nc = vehicle.n_controller
    Us, Uc = vehicle.U[:, :n], vehicle.U[:, n:]
    Es = np.zeros((n, nS))
    Es[:, :n] = np.eye(n)
    top = np.hstack((FN + Su @ Us @ Es, Su @ Uc))
    end = np.zeros(nS)
    end[slot(d + 1)] = 1.0  # the lean acting just before the next sample
    ls = vehicle.lean_store.reshape(nc, 1)
    bot = np.hstack((vehicle.M[:, :n] @ Es, vehicle.M[:, n:])) + ls @ (end @ top).reshape(1, -1)
    T = np.vstack((top, bot))
    Ew = np.concatenate((Sw, ls[:, 0] * (end @ Sw)))
    Ei = np.concatenate((Fi, ls[:, 0] * (end @ Fi)))
    N = T.shape[0]
    # a state nothing reads (the position of a vehicle that does not feed it back): its pole z = 1 is set aside
    eye = np.eye(N)
    scale = np.max(np.abs(T), axis=0) + 1.0
    idle = np.all(np.abs(T - eye) <= 1e-12 * scale, axis=0)
    keep = np.flatnonzero(~idle)
    speed = np.zeros(N)
    speed[:n] = c_v
    lean_row = np.zeros(N)
    lean_row[slot(d + 1)] = 1.0
    return _Lift(T, Ew, Ei, speed, lean_row, keep)


def coupled_matrix(vehicle: VehicleLoop, rider: RiderSettings, delay: float | None = None,
                   n_sub: int | None = None) -> NDArray[np.float64]:
    """The monodromy matrix of the coupled loop over one controller period (the idle states set aside).

    Parameters
    ----------
    vehicle : VehicleLoop
    rider : RiderSettings
    delay : float, optional
        The rider's delay (s); default ``rider.delay``.
    n_sub : int, optional
        Sub-steps per period; default :func:`substeps`.
    """
    tau = rider.delay if delay is None else float(delay)
    lift = _lift(vehicle, rider, tau, substeps(vehicle.dt) if n_sub is None else int(n_sub))
    return lift.T[np.ix_(lift.keep, lift.keep)]


def spectral_radius(vehicle: VehicleLoop, rider: RiderSettings, delay: float | None = None,
                    n_sub: int | None = None) -> float:
    """Largest |z| of the coupled loop (< 1: stable) at the rider's delay ``delay`` (s)."""
    T = coupled_matrix(vehicle, rider, delay, n_sub)
    with one_blas_thread():
        z = _relevant(np.linalg.eigvals(T)) if T.size else np.zeros(0)
    return float(np.max(np.abs(z))) if z.size else 0.0


def _relevant(z: NDArray[Any]) -> NDArray[Any]:
    """The poles without the structural ones at z = 1 (an unfed position, its estimate): they stay for every
    delay and gain, as the position's pole in ``segctrl design``'s regulated loop."""
    return z[np.abs(z - 1.0) > 1e-7]


def rider_delay_margin(vehicle: VehicleLoop, rider: RiderSettings, tau_max: float = MARGIN_SEARCH_S,
                       tol: float = 1e-4) -> float | None:
    """The smallest rider delay (s) at which the coupled loop loses stability (:func:`_margin`)."""
    with one_blas_thread():
        return _margin(vehicle, rider, tau_max, tol)


def _margin(vehicle: VehicleLoop, rider: RiderSettings, tau_max: float, tol: float) -> float | None:
    """The smallest rider delay (s) at which the coupled loop loses stability.

    0.0 when it is unstable without a delay; None when it stays stable up to ``tau_max``.

    The candidate is the classical delay margin over ALL crossovers of the loop broken at the rider's
    lean (:func:`rider_loop`'s L without its delay: min over the crossovers of the phase to -180 deg
    over the frequency), the first root crossing of a loop stable at tau = 0; it is then found on the
    fine lift (:func:`spectral_radius`) by regula falsi to ``tol`` s, inside a bracket checked stable below
    and unstable above. Should the bracket's lower end be unstable already (an instability the
    frequency picture did not see), the coarse lift (h = dt) is scanned below it in steps of
    :data:`SCAN_STEP_S`.
    """
    def excess(tau: float, n_sub: int | None = None) -> float:  # spectral radius - 1: >= 0 unstable
        return spectral_radius(vehicle, rider, tau, n_sub) - 1.0

    if excess(0.0) >= 0.0:
        return 0.0
    cands = _delay_candidates(vehicle, rider)
    first = min(cands, default=math.inf)
    if first > tau_max:
        if excess(tau_max) < 0.0:
            return None
        first = tau_max
    pad = max(3.0 * vehicle.dt, 0.1 * first)
    lo, hi = max(first - pad, 0.0), first + pad
    f_lo = excess(lo) if lo > 0.0 else excess(0.0)
    if f_lo >= 0.0:  # not what the frequency picture says: scan below it on the coarse lift
        grid = np.arange(SCAN_STEP_S, lo + 0.5 * SCAN_STEP_S, SCAN_STEP_S)
        lo, hi = 0.0, lo
        for tau in grid:
            if excess(float(tau), 1) >= 0.0:
                hi = float(tau)
                break
            lo = float(tau)
        lo = max(lo - SCAN_STEP_S, 0.0)
        while lo > 0.0 and excess(lo) >= 0.0:
            lo = max(lo - SCAN_STEP_S, 0.0)
        f_lo = excess(lo)
    f_hi = excess(hi)
    while f_hi < 0.0:
        lo, f_lo, hi = hi, f_hi, hi + pad
        if lo > tau_max:
            return None
        f_hi = excess(hi)
    # regula falsi (Illinois) on the spectral radius, which is continuous in the delay, kept bracketing
    side = 0
    while hi - lo > tol:
        mid = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        mid = min(max(mid, lo + 0.25 * tol), hi - 0.25 * tol)
        f_mid = excess(mid)
        if f_mid >= 0.0:
            hi, f_hi = mid, f_mid
            if side == 1:
                f_lo *= 0.5
            side = 1
        else:
            lo, f_lo = mid, f_mid
            if side == -1:
                f_hi *= 0.5
            side = -1
        if abs(f_mid) < 1e-12:
            return mid
    return 0.5 * (lo + hi)


def _delay_candidates(vehicle: VehicleLoop, rider: RiderSettings) -> list[float]:
    """The delays (s) at which the loop broken at the rider's lean passes through -1, one per crossover."""
    L0, w = _rider_frequency(vehicle, rider, delay=False)
    mag = np.abs(L0(w)) - 1.0
    out = []
    for i in np.flatnonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0):
        wc = float(brentq(lambda om: float(np.abs(L0(np.array([om]))[0])) - 1.0, w[i], w[i + 1]))
        phase = float(np.angle(L0(np.array([wc]))[0]))
        out.append(((phase + math.pi) % (2.0 * math.pi)) / wc)
    return out


def least_damping(vehicle: VehicleLoop, rider: RiderSettings, delay: float | None = None,
                  n_sub: int | None = None) -> float:
    """The least damping ratio of the coupled loop's dominant oscillatory modes (1.0 if none oscillates).

    Dominant: decaying slower than :data:`DOMINANT_RATE` (s = ln z / dt), what the rider feels; the
    delay's chain of fast roots near the Nyquist frequency (lightly damped but gone within a few
    hundredths of a second) is left out.
    """
    T = coupled_matrix(vehicle, rider, delay, n_sub)
    z = _relevant(np.linalg.eigvals(T)) if T.size else np.zeros(0, dtype=complex)
    z = z[np.abs(z) > 1e-12]
    s = np.log(z) / vehicle.dt
    s = s[(s.real > -DOMINANT_RATE) & (np.abs(s.imag) > 1e-6)]
    return float(np.min(-s.real / np.abs(s))) if s.size else 1.0


def _vehicle_alone(vehicle: VehicleLoop) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The vehicle's sampled loop without a rider, a held lean as input: ``(T, b, c)`` (speed output)."""
    n, m = vehicle.B.shape
    nc = vehicle.n_controller
    Phi, G = zoh_matrices(vehicle.A, np.column_stack((vehicle.B, vehicle.lean)), vehicle.dt)
    Gam, Gl = G[:, :m], G[:, m]
    T = np.vstack((np.hstack((Phi, np.zeros((n, nc)))) + Gam @ vehicle.U, vehicle.M))
    b = np.concatenate((Gl, vehicle.lean_store))
    c = np.concatenate((vehicle.speed, np.zeros(nc)))
    return T, b, c


def vehicle_stable(vehicle: VehicleLoop) -> bool:
    """The vehicle's own loop is stable (its structural poles at z = 1, an unfed position, set aside)."""
    T, _, _ = _vehicle_alone(vehicle)
    z = _relevant(np.linalg.eigvals(T))
    return bool(not z.size or np.max(np.abs(z)) < 1.0)


def steady_lean(vehicle: VehicleLoop) -> tuple[float | None, str]:
    """The vehicle's steady speed per held lean (m/s per rad), or None, and how it answers a lean.

    The sampled loop's lean -> speed response near DC (holding is exact there), at
    :data:`DC_FREQUENCIES`: a response that grows as 1/w integrates (a held lean accelerates), one
    below :data:`NO_SPEED` gives no steady speed.

    Returns
    -------
    gain : float or None
        dv/dl at rest; None when a held lean gives no steady speed.
    how : str
        ``"speed"``: the lean sets a speed (gain given); ``"position"``: the vehicle regulates its
        position against the lean; ``"speed_hold"``: it holds its speed to its command; ``"cancels"``:
        it cancels the lean with its own action; ``"accelerates"``: a held lean gives a steady
        acceleration, no steady speed.
    """
    T, b, c = _vehicle_alone(vehicle)
    eye = np.eye(T.shape[0])
    G = [complex(c @ np.linalg.solve(np.exp(1j * w * vehicle.dt) * eye - T, b)) for w in DC_FREQUENCIES]
    if abs(G[1]) > 5.0 * abs(G[0]):
        return None, "accelerates"
    if abs(G[1]) >= NO_SPEED:
        return float(G[1].real), "speed"
    return None, vehicle.holds


def _rider_frequency(vehicle: VehicleLoop, rider: RiderSettings, delay: bool = True) -> tuple[Any, NDArray[np.float64]]:
    """L(w) of the loop broken at the rider's lean, and the frequency grid (rad/s) to search it on.

    The vehicle's lean -> speed response is its sampled loop with the lean held at dt, advanced by dt/2
    (the hold's mean lag): the continuous lean's response well below the Nyquist frequency.
    """
    T, b, c = _vehicle_alone(vehicle)
    eye = np.eye(T.shape[0])

    def L(om: NDArray[np.float64]) -> NDArray[np.complex128]:
        om = np.atleast_1d(np.asarray(om, dtype=float))
        z = np.exp(1j * om * vehicle.dt)
        G = np.array([c @ np.linalg.solve(zi * eye - T, b) for zi in z]) * np.exp(0.5j * om * vehicle.dt)
        return rider_response(rider, om, delay=delay) * G

    return L, np.logspace(-3, math.log10(0.5 * math.pi / vehicle.dt), 1500)


def rider_loop(vehicle: VehicleLoop, rider: RiderSettings) -> dict[str, float | None]:
    """Crossover (rad/s) and phase margin (deg) of the loop broken at the rider's lean.

    L = Y_p(j w) G(j w): the rider's response (delay included, :func:`segctrl.rider.rider_response`)
    times the vehicle's lean -> speed response (:func:`_rider_frequency`). The first crossing of
    |L| = 1 from above, searched up to half the Nyquist frequency; None when |L| never crosses 1 downwards.
    """
    L, w = _rider_frequency(vehicle, rider)
    mag = np.abs(L(w))
    above = mag >= 1.0
    idx = np.flatnonzero(above[:-1] & ~above[1:])
    if not idx.size:
        return {"crossover_rad_s": None, "phase_margin_deg": None}
    i = int(idx[0])
    wc = float(brentq(lambda om: float(np.abs(L(np.array([om]))[0])) - 1.0, w[i], w[i + 1]))
    pm = 180.0 + math.degrees(float(np.angle(L(np.array([wc]))[0])))
    return {"crossover_rad_s": wc, "phase_margin_deg": (pm + 180.0) % 360.0 - 180.0}


def _step_metrics(t: NDArray[Any], y: NDArray[Any]) -> dict[str, float | None]:
    """Rise time (10-90 %), overshoot (fraction of the final value) and settling time (2 %) of a step."""
    final = float(y[-1])
    if not np.all(np.isfinite(y)) or abs(final) < 1e-12:
        return {"rise_time_s": None, "overshoot": None, "settling_time_s": None}
    r = y / final
    i10 = int(np.argmax(r >= 0.1))
    i90 = int(np.argmax(r >= 0.9))
    rise = float(t[i90] - t[i10]) if r[i90] >= 0.9 else None
    out = np.abs(r - 1.0) > SETTLING_BAND
    settle = float(t[np.flatnonzero(out)[-1] + 1]) if out.any() and np.flatnonzero(out)[-1] + 1 < t.size else \
        (0.0 if not out.any() else None)
    return {"rise_time_s": rise, "overshoot": max(float(np.max(r)) - 1.0, 0.0), "settling_time_s": settle}


def speed_step(vehicle: VehicleLoop, rider: RiderSettings, wish: float = 1.0,
               horizon: float = STEP_HORIZON_S) -> dict[str, Any]:
    """The coupled loop's response to a wished speed step of ``wish`` m/s at t = 0.

    The wish steps over the first fine sub-step (its rate W / h there: the rider's lead sees it).
    Sampled at the controller's period up to ``horizon`` s.

    Returns
    -------
    dict
        ``t`` (s), ``speed`` (m/s), ``lean`` (rad) arrays, and the step's ``rise_time_s``,
        ``overshoot`` and ``settling_time_s`` (None when it does not settle within the horizon).
    """
    n_sub = substeps(vehicle.dt)
    lift = _lift(vehicle, rider, rider.delay, n_sub)
    steps = round(horizon / vehicle.dt)
    Z = np.zeros(lift.T.shape[0])
    v = np.zeros(steps + 1)
    lean = np.zeros(steps + 1)
    Z = lift.T @ Z + wish * (lift.Ew + lift.Ei)
    for k in range(1, steps + 1):
        v[k] = lift.speed @ Z
        lean[k] = lift.lean @ Z
        Z = lift.T @ Z + wish * lift.Ew
        if not np.isfinite(v[k]) or abs(v[k]) > 1e6 * max(abs(wish), 1.0):
            v[k:], lean[k:] = np.nan, np.nan
            break
    t = np.arange(steps + 1) * vehicle.dt
    return {"t": t, "speed": v, "lean": lean, **_step_metrics(t, v / wish)}


#: The riders' delays (s) the coupled loop is checked at, inside :data:`RIDER_DELAY_RANGE`.
CHECKED_DELAYS: tuple[float, ...] = (0.10, 0.15, 0.20, 0.25)
#: m/s per km/h.
KMH: float = 1.0 / 3.6


def wished_top_speed_kmh(rider: RiderSettings) -> float:
    """The fastest speed the rider wishes (km/h): the profile's largest |speed|, else ``top_speed_kmh``."""
    if rider.speed_profile is not None:
        return max(abs(v) for _, v in rider.speed_profile)
    return abs(rider.top_speed_kmh)


@dataclass(frozen=True)
class Rideability:
    """What ``segctrl rider`` reports of a design with its rider (:func:`rideability`).

    Attributes
    ----------
    design : str
    rider : RiderSettings
    linear : bool
        False: the controller has no linear law (the MPCs, an open loop); nothing else is measured.
    rider_delay_margin_s : float or None
        The smallest rider delay (s) at which the coupled loop loses stability; None when it stays
        stable up to :data:`MARGIN_SEARCH_S` (or no linear law).
    lean_per_speed_deg_per_kmh : float or None
        The steady lean (deg) per km/h of steady speed, positive when a forward lean gives forward
        speed; None when the vehicle does not turn lean into speed.
    response : str
        How the vehicle answers a held lean (:func:`steady_lean`'s ``how``).
    speed_step : dict
        ``rise_time_s`` (10-90 %), ``overshoot`` (fraction), ``settling_time_s`` (2 %) of the coupled loop
        for a wished speed step, with the rider's delay; None where it does not settle or no speed comes.
    steady_speed_ratio : float or None
        The steady speed per wished speed (the rider's steady error is 1 - it).
    crossover_rad_s, phase_margin_deg : float or None
        Of the loop broken at the rider's lean (:func:`rider_loop`).
    delays : list of dict
        For each of :data:`CHECKED_DELAYS`: ``delay_s``, ``stable``, ``least_damping`` (of the dominant
        oscillatory modes, :func:`least_damping`; None when unstable).
    lean_at_top_speed_deg : float or None
        The steady lean (deg) the wished top speed needs.
    reasons : tuple of str
        Names of :data:`REASONS` that make the design not rideable (empty: rideable).
    """

    design: str
    rider: RiderSettings
    linear: bool
    rider_delay_margin_s: float | None = None
    lean_per_speed_deg_per_kmh: float | None = None
    response: str = ""
    speed_step: dict[str, float | None] = field(default_factory=dict)
    steady_speed_ratio: float | None = None
    crossover_rad_s: float | None = None
    phase_margin_deg: float | None = None
    delays: tuple[dict[str, Any], ...] = ()
    lean_at_top_speed_deg: float | None = None
    reasons: tuple[str, ...] = ()
    substeps: int = 0

    @property
    def rideable(self) -> bool:
        """A linear law with no reason against it."""
        return self.linear and not self.reasons

    def explain(self, name: str) -> str:
        """The sentence of a reason, with this design's numbers."""
        if name == "fights_rider":
            what = {"position": "it regulates its position back against the lean",
                    "speed_hold": "it holds its speed to its own command (integral action on the speed error)",
                    }.get(self.response, "it cancels the lean with its own action")
            return f"the vehicle fights the rider: {what}, so a held lean gives no steady speed"
        if name == "rider_oscillation":
            m = self.rider_delay_margin_s
            bad = [d for d in self.delays if not d["stable"] or d["least_damping"] < MIN_DAMPING]
            worst = ", ".join(f"{d['delay_s']:g} s (" + ("unstable" if not d["stable"] else
                                                          f"damping {d['least_damping']:.2f}") + ")" for d in bad)
            return (f"the coupled loop loses stability at a rider delay of {m:.3f} s" if m is not None
                    and m <= RIDER_DELAY_RANGE[1] else "the coupled loop rings") + \
                (f"; riders of {worst}" if worst else "") + \
                f" (riders' delays are {RIDER_DELAY_RANGE[0]:g}-{RIDER_DELAY_RANGE[1]:g} s)"
        if name == "too_much_lean":
            return (f"the wished top speed of {wished_top_speed_kmh(self.rider):g} km/h needs a steady lean of "
                    f"{abs(self.lean_at_top_speed_deg or 0.0):.1f} deg, beyond the rider's lean_max of "
                    f"{math.degrees(self.rider.lean_max):.1f} deg")
        return REASONS[name]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``segctrl rider --json``)."""
        out: dict[str, Any] = {"design": self.design, "rider": self.rider.to_dict(), "linear": self.linear}
        if not self.linear:
            out.update(rideable=False, reasons=list(self.reasons),
                       explanations={r: self.explain(r) for r in self.reasons})
            return out
        out["rider_delay_margin_s"] = self.rider_delay_margin_s
        out["margin_searched_to_s"] = MARGIN_SEARCH_S
        if self.lean_per_speed_deg_per_kmh is not None:
            out["lean_per_speed_deg_per_kmh"] = self.lean_per_speed_deg_per_kmh
        out.update(response=self.response, speed_step=dict(self.speed_step), steady_speed_ratio=self.steady_speed_ratio,
                   crossover_rad_s=self.crossover_rad_s, phase_margin_deg=self.phase_margin_deg,
                   delays=[dict(d) for d in self.delays], lean_at_top_speed_deg=self.lean_at_top_speed_deg,
                   rideable=self.rideable, reasons=list(self.reasons),
                   explanations={r: self.explain(r) for r in self.reasons},
                   method={"delay": "semi-discretization: plant and rider lags exact over h = dt / N, the lean held "
                                    "over h and delayed exactly by tau - h/2 (delayed ZOH), lifted over dt",
                           "substeps": self.substeps})
        return out


def rideability(design: Any, rider: RiderSettings | None = None) -> Rideability:
    """The coupled rider-vehicle loop of a design, judged (see the module docstring).

    Parameters
    ----------
    design : Design
        A parsed design (:func:`segctrl.design.load_design`).
    rider : RiderSettings, optional
        The rider; default the design's ``[rider]`` table (its defaults without one).

    Returns
    -------
    Rideability
    """
    rider = rider_settings(design) if rider is None else rider
    with one_blas_thread():
        return _rideability(design, rider)


def _rideability(design: Any, rider: RiderSettings) -> Rideability:
    vehicle = vehicle_loop(design)
    if vehicle is None:
        return Rideability(design.name, rider, linear=False, reasons=("no_linear_law",))
    if not vehicle_stable(vehicle):
        return Rideability(design.name, rider, linear=True, response="unstable", reasons=("vehicle_unstable",))
    gain, how = steady_lean(vehicle)
    reasons: list[str] = []
    per_kmh = lean_top = None
    if gain is None:
        if how != "accelerates":
            reasons.append("fights_rider")
    else:
        per_kmh = math.degrees(1.0 / gain) * KMH  # deg of lean per km/h of speed
        lean_top = per_kmh * wished_top_speed_kmh(rider)
        if gain < 0:
            reasons.append("wrong_way")
        if abs(lean_top) > math.degrees(rider.lean_max):
            reasons.append("too_much_lean")
    margin = rider_delay_margin(vehicle, rider)
    checks = []
    for tau in CHECKED_DELAYS:
        stable = spectral_radius(vehicle, rider, tau) < 1.0
        checks.append({"delay_s": tau, "stable": stable,
                       "least_damping": least_damping(vehicle, rider, tau) if stable else None})
    if (margin is not None and margin <= RIDER_DELAY_RANGE[1]) or \
            any(not c["stable"] or (c["least_damping"] is not None and c["least_damping"] < MIN_DAMPING)
                for c in checks):
        reasons.append("rider_oscillation")
    step: dict[str, float | None] = {"rise_time_s": None, "overshoot": None, "settling_time_s": None}
    ratio = None
    if how == "speed" and spectral_radius(vehicle, rider) < 1.0:  # a step only where the lean sets a speed
        res = speed_step(vehicle, rider)
        ratio = float(res["speed"][-1]) if np.isfinite(res["speed"][-1]) else None
        if ratio is not None and abs(ratio) > 1e-3:
            step = {k: res[k] for k in step}
    loop = rider_loop(vehicle, rider)
    return Rideability(design.name, rider, linear=True, rider_delay_margin_s=margin,
                       lean_per_speed_deg_per_kmh=per_kmh, response=how, speed_step=step,
                       steady_speed_ratio=ratio, crossover_rad_s=loop["crossover_rad_s"],
                       phase_margin_deg=loop["phase_margin_deg"], delays=tuple(checks),
                       lean_at_top_speed_deg=lean_top, reasons=tuple(reasons), substeps=substeps(vehicle.dt))
