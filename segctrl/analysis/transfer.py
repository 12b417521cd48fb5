r"""SISO transfer functions of a linear model: poles, zeros, non-minimum phase, DC gain.

For each (input, output) pair the zeros are the finite generalized eigenvalues of the
Rosenbrock pencil :math:`\left(\begin{bmatrix}A&b\\c&d\end{bmatrix},
\begin{bmatrix}I&0\\0&0\end{bmatrix}\right)`; zeros equal to a pole (within 1e-6
relative) cancel (a mode the input does not reach or the output does not see) and are
listed as ``cancelled``. The transfer function is rebuilt from what is left and the first
non-zero Markov parameter.

A right-half-plane zero z (non-minimum phase) limits any feedback loop closed on that
channel alone: an inverse (wrong-way) initial response, a crossover below about z/2,
and with a real unstable pole p a peak sensitivity of at least
:math:`|p + z| / |p - z|` for every stabilizing controller (Skogestad & Postlethwaite,
Multivariable Feedback Control, sec. 5.9). If p > z the loop also needs an unstable
controller (parity interlacing property; Youla et al. 1974).

For the transporter: F_T -> x has zeros :math:`\pm\sqrt{M_uL_Gg/(M_uL_G^2+I_{G,u})}` =
+-2.658 rad/s (defaults), below the unstable pole 3.499 rad/s: a position loop on the
wheel encoder alone has Ms >= 7.3; F_T -> theta and beta -> theta have no finite zeros,
and beta -> x = :math:`-(M_u^2L_G^2g/\Delta)/(s^2-\lambda^2)` has lost the double
integrator (beta cannot move the base's mean motion, see controllability).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis._common import as_model, fmt_complex
from segctrl.errors import ParameterError

__all__ = ["TRANSPORTER_CHANNELS", "TransferResult", "invariant_zeros", "transfer_function", "transporter_transfers"]

#: The four channels the analysis reports for the transporter: (input, output).
TRANSPORTER_CHANNELS: tuple[tuple[str, str], ...] = (("F_T", "theta"), ("F_T", "x"), ("beta", "theta"),
                                                     ("beta", "x"))


def invariant_zeros(A: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64],
                     d: float) -> NDArray[np.complex128]:
    """Invariant zeros of the SISO realization (A, b, c, d): the finite generalized eigenvalues of
    the Rosenbrock pencil [[A, b], [c, d]] - s [[I, 0], [0, 0]] (moduli above 1e12 dropped)."""
    from scipy.linalg import eig

    n = A.shape[0]
    M = np.block([[A, b.reshape(n, 1)], [c.reshape(1, n), np.array([[d]])]])
    N = np.zeros((n + 1, n + 1))
    N[:n, :n] = np.eye(n)
    w = eig(M, N, right=False)
    w = w[np.isfinite(w)]
    return w[np.abs(w) < 1e12]


def _cancel(poles: NDArray[np.complex128], zeros: NDArray[np.complex128], scale: float
            ) -> tuple[list[complex], list[complex], list[complex]]:
    ps, zs, gone = list(poles), [], []
    for z in zeros:
        k = next((i for i, p in enumerate(ps) if abs(p - z) <= 1e-6 * max(1.0, abs(p), scale)), None)
        if k is None:
            zs.append(complex(z))
        else:
            gone.append(complex(ps.pop(k)))
    return ps, zs, gone


def _clean(v: complex, scale: float) -> complex:
    re = 0.0 if abs(v.real) <= 1e-9 * max(1.0, scale) else v.real
    im = 0.0 if abs(v.imag) <= 1e-9 * max(1.0, scale) else v.imag
    return complex(re, im)


@dataclass(frozen=True)
class TransferResult:
    """One SISO channel (see the module docstring).

    Attributes
    ----------
    input, output : str
    poles, zeros, cancelled : list of complex
        Poles and zeros after cancellation; the cancelled pole-zero pairs (hidden modes).
    gain : float
        Leading coefficient k of ``k prod(s - z) / prod(s - p)``.
    dc_gain : float
        G(0) (inf with a pole at 0; for an unstable G only meaningful in a stabilizing loop).
    rhp_zeros : list of complex
        Zeros with Re > 0 (non-minimum phase).
    limits : list of str
        What the RHP zeros imply (module docstring).
    dt : float or None
    """

    input: str
    output: str
    poles: list[complex]
    zeros: list[complex]
    cancelled: list[complex]
    gain: float
    dc_gain: float
    rhp_zeros: list[complex]
    limits: list[str]
    dt: float | None = None

    @property
    def minimum_phase(self) -> bool:
        """No zeros in the right half plane (outside the unit circle, discrete)."""
        return not self.rhp_zeros

    def to_control(self) -> Any:
        """The python-control TransferFunction ``k prod(s - z) / prod(s - p)``."""
        import control

        num = self.gain * np.real_if_close(np.poly(self.zeros)) if self.zeros else np.array([self.gain])
        den = np.real_if_close(np.poly(self.poles)) if self.poles else np.array([1.0])
        return control.tf(np.real(num), np.real(den), 0 if self.dt is None else self.dt)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        def cl(v: list[complex]) -> list[dict[str, float]]:
            return [{"re": z.real, "im": z.imag} for z in v]

        return {"input": self.input, "output": self.output, "poles": cl(self.poles), "zeros": cl(self.zeros),
                "cancelled": cl(self.cancelled), "gain": self.gain, "dc_gain": self.dc_gain,
                "non_minimum_phase": not self.minimum_phase, "rhp_zeros": cl(self.rhp_zeros),
                "limits": list(self.limits), "tf": self.tf_text()}

    def tf_text(self) -> str:
        """``k (s - z1)(s - z2) / ((s - p1)...)`` as text."""
        def fac(v: list[complex]) -> str:
            if not v:
                return ""
            return " ".join("s" if z == 0 else f"(s {'-' if z.real >= 0 else '+'} {abs(z.real):.5g})"
                            if z.imag == 0 else f"(s - ({fmt_complex(z)}))" for z in v)
        num = f"{self.gain:.6g} {fac(self.zeros)}".rstrip()
        return f"{num} / [{fac(self.poles) or '1'}]"

    def to_text(self) -> str:
        """Readable summary."""
        z = ", ".join(fmt_complex(v) for v in self.zeros) or "none"
        p = ", ".join(fmt_complex(v) for v in self.poles) or "none"
        c = ", ".join(fmt_complex(v) for v in self.cancelled)
        dc = "inf" if math.isinf(self.dc_gain) else f"{self.dc_gain:.6g}"
        lines = [f"{self.input} -> {self.output}: G(s) = {self.tf_text()}",
                 f"  poles {p}; zeros {z}{'' if self.minimum_phase else '  (NON-MINIMUM PHASE)'}; DC gain {dc}"
                 + (f"; cancelled {c}" if c else "")]
        lines += [f"  - {lim}" for lim in self.limits]
        return "\n".join(lines)

    __str__ = to_text


def transfer_function(model: Any, input: str | int, output: str | int) -> TransferResult:
    """The SISO channel ``input -> output`` of a linear model.

    Parameters
    ----------
    model : LinearModel, python-control system or tuple (A, B[, C[, D]])
    input : str or int
        Input name (e.g. "F_T") or index.
    output : str or int
        An output name, or a state name (e.g. "theta", measured directly), or an index
        into the outputs.
    """
    m = as_model(model)
    j = m.input_names.index(input) if isinstance(input, str) and input in m.input_names else input
    if not isinstance(j, (int, np.integer)) or not 0 <= int(j) < m.n_inputs:
        raise ParameterError(f"input {input!r}: valid {', '.join(m.input_names)}")
    if isinstance(output, str) and output in m.output_names:
        c, d = m.C[m.output_names.index(output)], float(m.D[m.output_names.index(output), int(j)])
    elif isinstance(output, str) and output in m.state_names:
        c, d = np.eye(m.n_states)[m.state_names.index(output)], 0.0
    elif isinstance(output, (int, np.integer)) and 0 <= int(output) < m.n_outputs:
        c, d = m.C[int(output)], float(m.D[int(output), int(j)])
    else:
        raise ParameterError(f"output {output!r}: valid {', '.join(dict.fromkeys(m.output_names + m.state_names))}")
    b = m.B[:, int(j)]
    A = m.A
    scale = max(1.0, float(np.linalg.norm(A, 2)))
    poles = np.linalg.eigvals(A)
    zeros = invariant_zeros(A, b, c, d)
    ps, zs, gone = _cancel(poles, zeros, scale)
    ps = sorted((_clean(p, scale) for p in ps), key=lambda v: (v.real, v.imag))
    zs = sorted((_clean(z, scale) for z in zs), key=lambda v: (v.real, v.imag))
    gone = sorted((_clean(g, scale) for g in gone), key=lambda v: (v.real, v.imag))
    # leading coefficient: the first non-zero Markov parameter d, cb, cAb, ...
    gain, vec = d, b.copy()
    if abs(d) <= 1e-14:
        gain = 0.0
        for _ in range(len(ps) - len(zs)):
            gain = float(c @ vec)
            vec = A @ vec
        if len(ps) == len(zs):
            gain = d
    name_in = m.input_names[int(j)]
    name_out = output if isinstance(output, str) else m.output_names[int(output)]
    if m.dt is None:
        if any(abs(p) == 0 for p in ps):
            dc = math.inf
        else:
            val = gain * np.prod([-z for z in zs]) / np.prod([-p for p in ps]) if ps else gain
            dc = float(np.real(val))
        rhp = [z for z in zs if z.real > 1e-9 * scale]
    else:
        dc = math.inf if any(abs(p - 1) < 1e-12 for p in ps) else float(np.real(
            gain * np.prod([1 - z for z in zs]) / np.prod([1 - p for p in ps])))
        rhp = [z for z in zs if abs(z) > 1 + 1e-9]
    limits: list[str] = []
    unstable = [p for p in ps if (p.real > 1e-9 * scale if m.dt is None else abs(p) > 1 + 1e-9)]
    for z in rhp:
        limits.append(f"RHP zero at {fmt_complex(z)}: inverse response ({name_out} first moves the wrong way); "
                      f"a loop on {name_in} -> {name_out} alone cannot cross over above about "
                      f"{abs(z) / 2:.3g} rad/s")
        for p in unstable:
            if m.dt is None and z.imag == 0 and p.imag == 0:
                ms = abs(p.real + z.real) / abs(p.real - z.real) if p.real != z.real else math.inf
                limits.append(f"with the unstable pole {fmt_complex(p)} (which needs a crossover above about "
                              f"{2 * abs(p):.3g} rad/s): every stabilizing controller on this channel alone has "
                              f"Ms >= |p+z|/|p-z| = {ms:.3g}"
                              + ("; and p > z: it must itself be unstable (parity interlacing)"
                                 if p.real > z.real else ""))
    return TransferResult(name_in, str(name_out), ps, zs, gone, float(gain), dc, rhp, limits, m.dt)


def transporter_transfers(model: Any) -> dict[str, TransferResult]:
    """The four channels of :data:`TRANSPORTER_CHANNELS`, keyed ``"F_T->theta"`` etc."""
    return {f"{i}->{o}": transfer_function(model, i, o) for i, o in TRANSPORTER_CHANNELS}
