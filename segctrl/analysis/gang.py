r"""The gang of four of a feedback loop, its peaks, and the noise-to-input gain.

For a plant P and a controller C in negative feedback (``u = -C (y + n)``, the plant
driven by ``u + d``), the four closed-loop transfers (Astrom & Murray, Feedback Systems,
sec. 11.1) are

.. math::

    S = \frac{1}{1 + PC},\quad T = \frac{PC}{1 + PC},\quad
    PS = \frac{P}{1 + PC}\ (d \to y),\quad CS = \frac{C}{1 + PC}\ (n \to -u).

S and T are the input sensitivities here (L = CP broken at the plant input, as in
:func:`segctrl.analysis.loops.input_loop`): S is the transfer from a load disturbance d to
the plant input u + d, T = 1 - S. PS tells how a load disturbance moves the output, CS
how measurement noise moves the actuator: its peak (the H-infinity norm, over the grid
refined by a bounded search) and its RMS gain are the **noise-to-input gain**, how hard a
design drives the motors from sensor noise (in input units per measurement unit, e.g. N
per rad of noise on theta; the RMS gain of a discrete loop: the RMS of u for unit-variance
white noise on the measurement every sample, :math:`\sqrt{\sum_k h_k^2}` from the
discrete Lyapunov equation on the channel's minimal realization; inf if that is not stable).

:func:`gang_of_four` takes SISO P and C; :func:`loop_gang_of_four` the transporter's
sampled loop (plant ZOH at the controller's dt and a
:class:`~segctrl.controllers.base.DiscreteLinearForm`), with d at one plant input, n and y
at one measurement, the other channels closed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis._common import as_model
from segctrl.analysis.loops import MEASUREMENTS, channel_index, form_blocks
from segctrl.analysis.margins import check_delay, frequency_response, margin_grid, refine_peak, s_features
from segctrl.analysis.reduction import reduce_loop
from segctrl.errors import ParameterError

__all__ = ["GANG", "GangOfFourResult", "gang_of_four", "loop_gang_of_four"]

#: The four transfers, in their usual order.
GANG = ("S", "T", "PS", "CS")


@dataclass(frozen=True)
class GangOfFourResult:
    """S, T, PS and CS on a frequency grid, with their peaks (module docstring).

    Attributes
    ----------
    omega : ndarray
        Frequencies (rad/s), increasing.
    responses : dict
        ``{"S", "T", "PS", "CS"}`` -> complex ndarray on omega.
    peaks : dict
        Per transfer ``{"peak", "omega"}``: max |.| over omega (refined) and where (rad/s).
    noise_to_input : dict
        ``{"peak", "omega", "rms"}`` of CS (input units per measurement unit).
    dt : float or None
    channels : dict
        ``{"input", "output"}`` names.
    """

    omega: NDArray[np.float64]
    responses: dict[str, NDArray[np.complex128]]
    peaks: dict[str, dict[str, float]]
    noise_to_input: dict[str, float]
    dt: float | None
    channels: dict[str, str] = field(default_factory=dict)

    @property
    def Ms(self) -> float:
        """Peak |S|."""
        return self.peaks["S"]["peak"]

    @property
    def Mt(self) -> float:
        """Peak |T|."""
        return self.peaks["T"]["peak"]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready peaks and noise gain (not the curves)."""
        return {"peaks": {k: dict(v) for k, v in self.peaks.items()}, "noise_to_input": dict(self.noise_to_input),
                "dt": self.dt, "channels": dict(self.channels)}

    def to_text(self) -> str:
        """One line per transfer."""
        ch = self.channels
        head = (f"Gang of four ({ch.get('input', 'u')} / {ch.get('output', 'y')}; "
                f"{f'discrete, dt = {self.dt:g} s' if self.dt else 'continuous'}):")
        rows = [f"  max |{k}| = {v['peak']:.4g} at {v['omega']:.4g} rad/s" for k, v in self.peaks.items()]
        n = self.noise_to_input
        rows.append(f"  noise-to-input gain: peak {n['peak']:.4g} at {n['omega']:.4g} rad/s, RMS {n['rms']:.4g}")
        return "\n".join([head, *rows])

    __str__ = to_text


def _siso_ss(sys: Any, what: str) -> tuple[NDArray[np.float64], ...]:
    m = as_model(sys)
    if m.n_inputs != 1 or m.n_outputs != 1:
        raise ParameterError(f"{what}: a SISO system is needed, got {m.n_outputs} outputs x {m.n_inputs} inputs")
    return m.A, m.B, m.C, m.D, m.dt  # type: ignore[return-value]


def _rms_gain(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64], d: float,
              dt: float | None) -> float:
    """H2 gain of one channel: discrete RMS per unit-variance white input; continuous H2 norm."""
    from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov

    r = reduce_loop(A, B, C)
    a, b, c = r.A, r.B, r.C
    if dt is None and d != 0:
        return math.inf
    if a.size == 0:
        return abs(d)
    ev = np.linalg.eigvals(a)
    if (np.max(np.abs(ev)) >= 1) if dt is not None else (np.max(ev.real) >= 0):
        return math.inf
    if dt is not None:
        P = solve_discrete_lyapunov(a, b @ b.T)
        return float(math.sqrt(max(float((c @ P @ c.T)[0, 0]) + d * d, 0.0)))
    P = solve_continuous_lyapunov(a, -b @ b.T)
    return float(math.sqrt(max(float((c @ P @ c.T)[0, 0]), 0.0)))


def _with_dc(grid: NDArray[np.float64]) -> NDArray[np.float64]:
    """The grid with a point six decades below its start: the omega -> 0 limit of each peak
    (an integrator makes omega = 0 itself singular; there |T| -> 1, the sup of a type-1 loop)."""
    return np.concatenate(([grid[0] * 1e-6], grid))


def _result(omega: NDArray[np.float64], all_at: Any, dt: float | None, rms: float,
            channels: dict[str, str], refine: NDArray[np.float64] | None = None) -> GangOfFourResult:
    """Curves on omega; peaks on ``refine`` (default omega) refined by a bounded search."""
    resp = all_at(omega)
    on_ref = resp if refine is None else all_at(refine)
    w_ref = omega if refine is None else refine
    peaks: dict[str, dict[str, float]] = {}
    for k in GANG:
        vals = np.abs(on_ref[k])
        vals = np.where(np.isfinite(vals), vals, 0.0)
        pk, wpk = refine_peak(lambda x, k=k: float(np.nan_to_num(abs(all_at(np.array([x]))[k][0]))), w_ref, vals)
        peaks[k] = {"peak": pk, "omega": wpk}
    noise = {"peak": peaks["CS"]["peak"], "omega": peaks["CS"]["omega"], "rms": rms}
    return GangOfFourResult(omega, resp, peaks, noise, dt, channels)


def gang_of_four(P: Any, C: Any, omega: Any = None) -> GangOfFourResult:
    """The gang of four of SISO P and C (both continuous, or both discrete with the same dt).

    Parameters
    ----------
    P, C : python-control LTI, LinearModel or tuple (A, B, C, D)
        Plant and controller, negative feedback ``u = -C y``.
    omega : array_like, optional
        Frequencies (rad/s) of the returned curves; the peaks are searched on the margin
        grid of the loop (all decades of its poles and zeros) either way.

    Returns
    -------
    GangOfFourResult
    """
    Ap, Bp, Cp, Dp, dtp = _siso_ss(P, "P")
    Ak, Bk, Ck, Dk, dtk = _siso_ss(C, "C")
    if (dtp is None) != (dtk is None) or (dtp is not None and abs(dtp - dtk) > 1e-12):
        raise ParameterError(f"P and C must share their time base: P dt = {dtp}, C dt = {dtk}")
    dt = dtp

    def Pw(w: NDArray[np.float64]) -> NDArray[np.complex128]:
        return frequency_response(Ap, Bp, Cp, Dp, w, dt)

    def Cw(w: NDArray[np.float64]) -> NDArray[np.complex128]:
        return frequency_response(Ak, Bk, Ck, Dk, w, dt)

    def all_at(w: NDArray[np.float64]) -> dict[str, NDArray[np.complex128]]:
        p, c = Pw(w), Cw(w)
        with np.errstate(all="ignore"):
            s = 1.0 / (1.0 + p * c)
        return {"S": s, "T": p * c * s, "PS": p * s, "CS": c * s}

    # closed loop of the series C P for the RMS of n -> u (u = -C (P u + n))
    import control

    sysP = control.ss(Ap, Bp, Cp, Dp, 0 if dt is None else dt)
    sysC = control.ss(Ak, Bk, Ck, Dk, 0 if dt is None else dt)
    cs = control.feedback(sysC, sysP)
    rms = _rms_gain(np.asarray(cs.A), np.asarray(cs.B), np.asarray(cs.C), float(np.asarray(cs.D)[0, 0]), dt)
    feats = np.concatenate([s_features(np.linalg.eigvals(a), dt) for a in (Ap, Ak) if a.size] or [np.zeros(0)])
    grid = margin_grid(feats, np.zeros(0, dtype=complex), dt)[1:]
    w = grid if omega is None else np.asarray(omega, dtype=float)
    return _result(w, all_at, dt, rms, {"input": "u", "output": "y"}, refine=_with_dc(grid))


def loop_gang_of_four(plant_lin: Any, form: Any, input_index: int | str | None = None, output: int | str = "theta",
                      omega: Any = None, *, delay: float = 0.0) -> GangOfFourResult:
    r"""The gang of four of the transporter's sampled loop at one plant input and one measurement.

    The closed loop of :func:`segctrl.analysis.loops.sampled_closed_loop` (plant ZOH at
    ``form.dt``, with ``delay`` s at the plant input as in
    :func:`~segctrl.analysis.loops.input_loop`) with a load disturbance d added to plant
    input ``input_index``, noise n added to the measurement ``output`` the controller
    sees, y that measurement (true value) and u the controller's output on that input:
    S = d -> u + d, T = -(d -> u), PS = d -> y, CS = -(n -> u). The other inputs and
    measurements stay connected.

    Parameters
    ----------
    plant_lin : LinearModel
        Continuous plant (states x, x_dot, theta, theta_dot; inputs F_T, beta).
    form : DiscreteLinearForm
    input_index : int, str or None
        Plant input (None: the first one the controller drives).
    output : int or str
        Measurement: x, x_dot, theta or theta_dot.
    omega : array_like, optional
        Frequencies (rad/s) of the curves (default: the margin grid up to pi/dt).
    delay : float
        Pure delay (s) at the plant input (analysis only).

    Returns
    -------
    GangOfFourResult
    """

    Ad, Bd, W = form_blocks(plant_lin, form, check_delay(delay, None))
    if input_index is None:
        active = [j for j in range(2) if np.any(form.Cc[j]) or np.any(form.Dc[j, :4])]
        if not active:
            raise ParameterError("the controller form has no feedback on either input: no loop")
        i = active[0]
    else:
        i = channel_index(input_index, 2, plant_lin.input_names)
    if isinstance(output, str):
        if output not in MEASUREMENTS:
            raise ParameterError(f"output '{output}' is not a measurement; valid: {', '.join(MEASUREMENTS)}")
        j = MEASUREMENTS.index(output)
    elif isinstance(output, (int, np.integer)) and 0 <= int(output) < 4:
        j = int(output)
    else:
        raise ParameterError(f"output = {output!r}: must be 0..3 or one of {', '.join(MEASUREMENTS)}")
    nz = form.n_states
    nx = Ad.shape[0]
    top = np.hstack((Ad + Bd @ form.Dc @ W, Bd @ form.Cc))
    A = np.vstack((top, np.hstack((form.Bc @ W, form.Ac)))) if nz else top
    ei = np.zeros((2, 1))
    ei[i, 0] = 1.0
    ej = np.zeros((5, 1))
    ej[j, 0] = 1.0
    B_d = np.vstack((Bd @ ei, np.zeros((nz, 1))))
    B_n = np.vstack((Bd @ form.Dc @ ej, form.Bc @ ej))
    C_u = np.hstack((ei.T @ form.Dc @ W, ei.T @ form.Cc))
    C_y = np.hstack((W[j:j + 1], np.zeros((1, nz))))
    D_un = float((ei.T @ form.Dc @ ej)[0, 0])
    dt = float(form.dt)

    Bb = np.hstack((B_d, B_n))
    Cb = np.vstack((C_u, C_y))
    n = A.shape[0]

    def at(w: Any) -> NDArray[np.complex128]:
        """[[d -> u, n -> u], [d -> y, n -> y]] at e^(j w dt), one solve per point for all four."""
        zz = np.exp(1j * np.atleast_1d(np.asarray(w, dtype=float)) * dt)
        with np.errstate(all="ignore"):
            X = np.linalg.solve(zz[:, None, None] * np.eye(n) - A, np.broadcast_to(Bb.astype(complex),
                                                                                 (zz.size, n, 2)))
        Y = Cb @ X
        Y[:, 0, 1] += D_un
        return Y

    def all_at(w: Any) -> dict[str, NDArray[np.complex128]]:
        Y = at(w)
        return {"S": 1.0 + Y[:, 0, 0], "T": -Y[:, 0, 0], "PS": Y[:, 1, 0], "CS": -Y[:, 0, 1]}

    grid = margin_grid(s_features(np.linalg.eigvals(A), dt), np.zeros(0, dtype=complex), dt)[1:]
    w = grid if omega is None else np.asarray(omega, dtype=float)
    rms = _rms_gain(A, B_n, C_u, D_un, dt)
    names = {"input": plant_lin.input_names[i], "output": MEASUREMENTS[j], "states": f"{nx} plant + {nz} controller"}
    return _result(w, all_at, dt, rms, names, refine=_with_dc(grid))
