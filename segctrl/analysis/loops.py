r"""Loops broken at the plant input, and closed-loop poles with damping.

:func:`state_feedback_loop`
    Continuous (or discrete, with the model's dt) state feedback ``u = -K x``. Broken at
    input channel i with the other channels closed:

    .. math:: L_i(s) = K_i\,(sI - A + B_{\bar i} K_{\bar i})^{-1} B_i

    (for a single-input K this is :math:`K(sI-A)^{-1}B`), so that ``1 + L_i`` is the
    return difference and :func:`~segctrl.analysis.margins.loop_margins` applies.
:func:`input_loop`
    A sampled-data controller in its :class:`~segctrl.controllers.base.DiscreteLinearForm`
    (``z+ = Ac z + Bc w``, ``u = Cc z + Dc w + u0``, ``w = [x, x_dot, theta, theta_dot,
    speed_cmd]``, speed command 0, anti-windup inactive) around the plant ZOH-discretized
    at the controller's dt. Broken at plant input channel i (others closed), the loop
    from an injected input v to minus the controller's channel-i output is

    .. math::

        \begin{bmatrix}x\\z\end{bmatrix}^+ =
        \begin{bmatrix}A_d + B_d P D_c W & B_d P C_c\\ B_c W & A_c\end{bmatrix}
        \begin{bmatrix}x\\z\end{bmatrix} + \begin{bmatrix}B_d e_i\\0\end{bmatrix} v,\quad
        y = -e_i^T (D_c W x + C_c z),

    with ``W = [I_4; 0]`` (w from the plant state) and ``P = I - e_i e_i^T``. Closing
    ``v = y`` (negative unity feedback of L) is the real closed loop.
:func:`output_loop`
    The same sampled-data loop broken at one measurement (x, x_dot, theta, theta_dot).
:func:`closed_loop_poles`
    Poles with damping ratio and natural frequency; discrete poles mapped by
    :math:`s = \ln z / dt`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis._common import as_model, continuous_equivalent, fmt_complex
from segctrl.analysis.eigen import damping
from segctrl.analysis.margins import check_delay
from segctrl.errors import ParameterError
from segctrl.limits import check_delay as check_delay_samples
from segctrl.linearization import LinearModel

__all__ = ["PolesResult", "channel_index", "closed_loop_poles", "delayed_zoh", "form_blocks", "input_loop",
           "output_loop", "sampled_closed_loop", "state_feedback_loop", "zoh_matrices"]

#: Measurement channels of a DiscreteLinearForm (w without the speed command).
MEASUREMENTS: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot")


def _gain(model: LinearModel, K: Any) -> NDArray[np.float64]:
    K = np.atleast_2d(np.asarray(K, dtype=float))
    if K.shape != (model.n_inputs, model.n_states):
        raise ParameterError(f"K has shape {K.shape}: expected ({model.n_inputs}, {model.n_states}) "
                             "for u = -K x on this model")
    return K


def channel_index(index: Any, m: int, names: tuple[str, ...]) -> int:
    """The index of channel ``index`` (a name of ``names`` or an integer 0..m-1); ParameterError otherwise."""
    if isinstance(index, str):
        if index not in names:
            raise ParameterError(f"input_index '{index}' is not an input; valid: {', '.join(names)}")
        return names.index(index)
    if not (isinstance(index, (int, np.integer)) and 0 <= int(index) < m):
        raise ParameterError(f"input_index = {index!r}: must be 0..{m - 1} or one of {', '.join(names)}")
    return int(index)


def state_feedback_loop(model: Any, K: Any, input_index: int | str = 0) -> Any:
    """Loop transfer of ``u = -K x`` broken at plant input ``input_index`` (others closed).

    Parameters
    ----------
    model : LinearModel, python-control system or tuple (A, B[, C, D])
        The plant; only A, B (and dt) are used.
    K : array_like of shape (m, n)
        State-feedback gain.
    input_index : int or str
        The broken channel (index or input name, e.g. "F_T").

    Returns
    -------
    control.StateSpace
        SISO ``L`` (same dt as the model).
    """
    import control

    m = as_model(model)
    K = _gain(m, K)
    i = channel_index(input_index, m.n_inputs, m.input_names)
    others = [j for j in range(m.n_inputs) if j != i]
    A = m.A - m.B[:, others] @ K[others] if others else m.A
    return control.ss(A, m.B[:, [i]], K[[i]], [[0.0]], 0 if m.dt is None else m.dt)


def zoh_matrices(A: Any, B: Any, h: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(Phi, Gamma)``: the exact zero-order hold of :math:`\\dot x = Ax + Bu` over h (s), by one matrix exponential.

    The one ZOH of the package: the delayed loops (:func:`delayed_zoh`), the rider's lags, the coupled
    rider-vehicle loop and the robust analysis' exact sampled plant use it.
    """
    from scipy.linalg import expm

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * h, B * h
    E = expm(M)
    return E[:n, :n], E[:n, n:]


def delayed_zoh(A: Any, B: Any, dt: float, delay: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Exact ZOH discretization of :math:`\dot x = Ax + Bu(t - \tau)` with the delay in states.

    With :math:`\tau = d\,dt + \tau'` (:math:`0 \le \tau' < dt`), the plant sees the held
    input :math:`u_{k-d}` for the last :math:`dt - \tau'` of each period and
    :math:`u_{k-d-1}` before (Astrom & Wittenmark, Computer-Controlled Systems, sec. 2.3):

    .. math:: x_{k+1} = \Phi x_k + \Gamma_0 u_{k-d} + \Gamma_1 u_{k-d-1},\quad
              \Gamma_0 = \int_0^{dt-\tau'} e^{As}ds\,B,\quad
              \Gamma_1 = e^{A(dt-\tau')}\int_0^{\tau'} e^{As}ds\,B.

    The past inputs :math:`u_{k-1}, \dots, u_{k-q}` (q = d, or d + 1 with a fractional
    part) are extra states after x, newest first.

    Returns
    -------
    Ad, Bd : ndarray
        Shapes (n + q m, n + q m) and (n + q m, m); input u_k.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape

    def zoh(h: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return zoh_matrices(A, B, h)

    check_delay_samples("delay", delay, dt)  # a bounded number of stored inputs, before any allocation
    d = math.floor(delay / dt + 1e-9)
    frac = delay - d * dt
    if frac < 1e-9 * dt:
        frac = 0.0
    Phi, _ = zoh(dt)
    Phi_a, G0 = zoh(dt - frac)
    _, Gf = zoh(frac) if frac > 0 else (None, np.zeros((n, m)))
    G1 = Phi_a @ Gf
    q = d + (1 if frac > 0 else 0)
    N = n + q * m
    Ad = np.zeros((N, N))
    Bd = np.zeros((N, m))
    Ad[:n, :n] = Phi

    def slot(j: int) -> slice:  # the stored input u_{k-j}, j = 1..q
        return slice(n + (j - 1) * m, n + j * m)

    if d == 0:
        Bd[:n] += G0
    else:
        Ad[:n, slot(d)] += G0
    if frac > 0:
        Ad[:n, slot(d + 1)] += G1
    if q:
        Bd[slot(1)] = np.eye(m)
        for j in range(2, q + 1):
            Ad[slot(j), slot(j - 1)] = np.eye(m)
    return Ad, Bd


def form_blocks(plant: LinearModel, form: Any, delay: float = 0.0) -> tuple[NDArray[np.float64], ...]:
    """``(Ad, Bd, W)`` of the sampled loop: the plant ZOH at the form's dt (with ``delay`` s at its
    input: the delayed ZOH, its extra states after the four of the plant) and ``W``, which maps the
    plant state to the form's input w = [s; r] (speed command r = 0)."""
    if plant.n_states != 4 or plant.n_inputs != 2:
        raise ParameterError(f"input_loop needs the transporter plant (4 states x 2 inputs), got "
                             f"{plant.n_states} x {plant.n_inputs}")
    if plant.dt is not None and abs(plant.dt - form.dt) > 1e-12:
        raise ParameterError(f"plant dt = {plant.dt} s differs from the controller's dt = {form.dt} s")
    if form.meta.get("measurement") == "sensors":
        raise ParameterError("this form measures the sensor vector (an estimator's loop), not the states: analyse "
                             "it with segctrl.estimation.analysis (output_feedback_loop, output_feedback_matrix)")
    if delay:
        if plant.dt is not None:
            raise ParameterError("a delay at the plant input needs the continuous plant (it is discretized "
                                 "here with the delay); got a discrete one")
        Ad, Bd = delayed_zoh(plant.A, plant.B, form.dt, delay)
        W = np.hstack((np.vstack((np.eye(4), np.zeros((1, 4)))), np.zeros((5, Ad.shape[0] - 4))))
        return Ad, Bd, W
    d = plant if plant.dt is not None else plant.discretize(form.dt)
    W = np.vstack((np.eye(4), np.zeros((1, 4))))
    return d.A, d.B, W


def sampled_closed_loop(plant: LinearModel, form: Any) -> Any:
    """The discrete closed loop [x; z] of plant (ZOH at form.dt) and controller form."""
    import control

    Ad, Bd, W = form_blocks(plant, form)
    nz = form.n_states
    top = np.hstack((Ad + Bd @ form.Dc @ W, Bd @ form.Cc))
    bot = np.hstack((form.Bc @ W, form.Ac)) if nz else np.zeros((0, 4))
    Acl = np.vstack((top, bot))
    Br = np.vstack((Bd @ form.Dc[:, 4:5], form.Bc[:, 4:5]))  # speed command input
    return control.ss(Acl, Br, np.hstack((np.eye(4), np.zeros((4, nz)))), np.zeros((4, 1)), form.dt)


def input_loop(plant_lin: LinearModel, form: Any, input_index: int | str | None = None, *,
               delay: float = 0.0) -> Any:
    """Discrete loop of a sampled-data controller broken at plant input ``input_index``.

    Parameters
    ----------
    plant_lin : LinearModel
        Continuous (ZOH-discretized here at ``form.dt``) or already discrete at form.dt;
        states [x, x_dot, theta, theta_dot], inputs [F_T, beta].
    form : DiscreteLinearForm
        The controller (segctrl.controllers.base).
    input_index : int, str or None
        Broken channel; None picks the first channel the controller drives (a nonzero
        row of Cc or Dc), e.g. beta for a PID on beta.
    delay : float
        A pure delay (s) at the plant input (both channels), any length: the plant is
        discretized exactly with it (:func:`delayed_zoh`, whole samples and the fractional
        part); the past inputs become states after the plant's. Needs the continuous plant.

    Returns
    -------
    control.StateSpace
        SISO discrete L (dt = form.dt), see the module docstring.
    """
    import control

    Ad, Bd, W = form_blocks(plant_lin, form, check_delay(delay, None))
    if input_index is None:
        active = [j for j in range(2) if np.any(form.Cc[j]) or np.any(form.Dc[j, :4])]
        if not active:
            raise ParameterError("the controller form has no feedback on either input: no loop to break")
        i = active[0]
    else:
        i = channel_index(input_index, 2, plant_lin.input_names)
    P = np.eye(2)
    P[i, i] = 0.0
    e = np.zeros((2, 1))
    e[i, 0] = 1.0
    nz = form.n_states
    top = np.hstack((Ad + Bd @ P @ form.Dc @ W, Bd @ P @ form.Cc))
    bot = np.hstack((form.Bc @ W, form.Ac))
    A = np.vstack((top, bot)) if nz else top
    B = np.vstack((Bd @ e, np.zeros((nz, 1))))
    C = -np.hstack((e.T @ form.Dc @ W, e.T @ form.Cc))
    return control.ss(A, B, C, [[0.0]], form.dt)


def output_loop(plant_lin: LinearModel, form: Any, output_index: int | str = "theta") -> Any:
    r"""Discrete loop of a sampled-data controller broken at measurement ``output_index``.

    The controller's input channel j (x, x_dot, theta or theta_dot) is fed by an injected
    signal v instead of the plant; the other measurements stay connected and the speed
    command is 0. With ``W_j`` the plant's measurement j and ``P = I - e_j e_j^T`` on w,

    .. math::

        \begin{bmatrix}x\\z\end{bmatrix}^+ =
        \begin{bmatrix}A_d + B_d D_c P W & B_d C_c\\ B_c P W & A_c\end{bmatrix}
        \begin{bmatrix}x\\z\end{bmatrix} +
        \begin{bmatrix}B_d D_c e_j\\ B_c e_j\end{bmatrix} v,\quad y = -W_j x,

    so that negative unity feedback of L (v = W_j x) is the real closed loop. Meaningful
    where the controller uses that measurement (e.g. theta for a PID on beta); for a
    single-input, single-measurement controller it has the same frequency response as
    :func:`input_loop` (``KP = PK`` for scalars).
    """
    import control

    Ad, Bd, W = form_blocks(plant_lin, form)
    if isinstance(output_index, str):
        if output_index not in MEASUREMENTS:
            raise ParameterError(f"output_index '{output_index}' is not a measurement; valid: "
                                 f"{', '.join(MEASUREMENTS)}")
        j = MEASUREMENTS.index(output_index)
    elif isinstance(output_index, (int, np.integer)) and 0 <= int(output_index) < 4:
        j = int(output_index)
    else:
        raise ParameterError(f"output_index = {output_index!r}: must be 0..3 or one of {', '.join(MEASUREMENTS)}")
    P = np.eye(5)
    P[j, j] = 0.0
    e = np.zeros((5, 1))
    e[j, 0] = 1.0
    nz = form.n_states
    top = np.hstack((Ad + Bd @ form.Dc @ P @ W, Bd @ form.Cc))
    bot = np.hstack((form.Bc @ P @ W, form.Ac))
    A = np.vstack((top, bot)) if nz else top
    B = np.vstack((Bd @ form.Dc @ e, form.Bc @ e))
    C = -np.hstack((W[j:j + 1], np.zeros((1, nz))))
    return control.ss(A, B, C, [[0.0]], form.dt)


@dataclass(frozen=True)
class PolesResult:
    """Closed-loop (or any) poles with damping ratio and natural frequency.

    Attributes
    ----------
    poles : ndarray of complex, shape (k,)
        In the system's domain (z for a discrete system).
    dt : float or None
    s : ndarray of complex
        s-plane equivalents (ln z / dt for discrete).
    natural_frequency_rad_s, damping : ndarray of shape (k,)
    """

    poles: NDArray[np.complex128]
    dt: float | None

    @property
    def discrete(self) -> bool:
        """True for z-plane poles."""
        return self.dt is not None

    @property
    def s(self) -> NDArray[np.complex128]:
        """s-plane equivalents (1/s)."""
        return self.poles if self.dt is None else continuous_equivalent(self.poles, self.dt)

    @property
    def natural_frequency_rad_s(self) -> NDArray[np.float64]:
        """|s| (rad/s)."""
        return damping(self.poles, self.dt)[0]

    @property
    def damping(self) -> NDArray[np.float64]:
        """-Re s / |s|."""
        return damping(self.poles, self.dt)[1]

    @property
    def stable(self) -> bool:
        """All poles in the open left half plane / strictly inside the unit circle."""
        return bool(np.all(np.abs(self.poles) < 1) if self.discrete else np.all(self.poles.real < 0))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        wn, zeta = damping(self.poles, self.dt)
        return {"dt": self.dt, "stable": self.stable, "poles": [
            {"re": float(p.real), "im": float(p.imag), "s_re": float(s.real), "s_im": float(s.imag),
             "natural_frequency_rad_s": float(w), "damping": float(z), **({"abs": float(abs(p))} if self.dt else {})}
            for p, s, w, z in zip(self.poles, self.s, wn, zeta, strict=True)]}

    def to_text(self) -> str:
        """One line per pole."""
        wn, zeta = damping(self.poles, self.dt)
        head = f"Closed-loop poles ({f'z, dt = {self.dt:g} s' if self.dt else 's'}; " \
               f"{'stable' if self.stable else 'UNSTABLE'}):"
        rows = [f"  {fmt_complex(p)}  " + (f"|z| {abs(p):.5g}  " if self.dt else "")
                + f"wn {w:.4g} rad/s  zeta {z:.3g}" for p, w, z in zip(self.poles, wn, zeta, strict=True)]
        return "\n".join([head, *rows])

    __str__ = to_text


def _sorted(p: NDArray[np.complex128]) -> NDArray[np.complex128]:
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, p.real))]


def closed_loop_poles(system: Any, K: Any = None, *, dt: float | None = None, loop: bool = False) -> PolesResult:
    """Closed-loop poles with damping and natural frequencies.

    Parameters
    ----------
    system : LinearModel / tuple (A, B[, ...]) / python-control LTI / array of poles
        * with ``K`` an array (m, n): the poles of ``A - B K`` (state feedback u = -K x);
        * with ``K`` a DiscreteLinearForm: the sampled-data loop (plant ZOH at form.dt);
        * with ``loop=True``: a SISO loop transfer L, closed as ``feedback(L, 1)``;
        * otherwise (``K`` None): its own poles (the system is already closed).
    K : array_like, DiscreteLinearForm or None
    dt : float, optional
        Sample time (s) for a plain array of discrete poles.
    loop : bool
        Treat ``system`` as a SISO loop transfer and close it with negative unity feedback.

    Returns
    -------
    PolesResult
    """
    if K is not None and hasattr(K, "Ac") and hasattr(K, "Dc"):
        cl = sampled_closed_loop(as_model(system), K)
        return PolesResult(_sorted(np.linalg.eigvals(cl.A)), float(K.dt))
    if isinstance(system, np.ndarray) or (isinstance(system, list) and system
                                          and np.isscalar(system[0])):
        return PolesResult(_sorted(np.asarray(system, dtype=complex)), dt)
    m = as_model(system, dt=dt)
    if K is not None:
        Kg = _gain(m, K)
        return PolesResult(_sorted(np.linalg.eigvals(m.A - m.B @ Kg)), m.dt)
    if loop:
        if m.n_inputs != 1 or m.n_outputs != 1:
            raise ParameterError("loop=True needs a SISO loop transfer")
        d = float(m.D[0, 0])
        if abs(1 + d) < 1e-14:
            raise ParameterError("1 + D = 0: the unity-feedback loop is ill-posed")
        return PolesResult(_sorted(np.linalg.eigvals(m.A - m.B @ m.C / (1 + d))), m.dt)
    return PolesResult(_sorted(np.linalg.eigvals(m.A)), m.dt)
