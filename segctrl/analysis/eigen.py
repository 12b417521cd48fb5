r"""Open-loop modes: eigenvalues, eigen-directions in state names, and their classes.

Each distinct eigenvalue :math:`\lambda` of A (repeated ones merged, see
:func:`~segctrl.analysis._common.cluster_eigenvalues`) becomes a :class:`Mode`:

* ``kind`` -- "unstable" (Re > tol), "marginal" (|Re| <= tol) or "stable"; in
  discrete time by :math:`|z|` against 1, with :math:`s = \ln z / dt` for the
  continuous-time equivalent;
* ``time_constant_s`` = 1/|Re s|, ``doubling_time_s`` = ln 2 / Re s of an unstable
  mode (``half_life_s`` of a stable one);
* ``directions``: a basis of the eigenspace null(A - lambda I) from an SVD; fewer
  directions than the multiplicity means a Jordan block (``defective``): the mode then
  grows like :math:`t^{k-1}` even on the imaginary axis, as the double integrator
  (x, x_dot) of the transporter does.

For the report's transporter: :math:`\pm 3.4988` rad/s (the pendulum saddle, doubling
time 0.198 s) and a defective double eigenvalue at 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis._common import (
    as_model,
    cluster_eigenvalues,
    continuous_equivalent,
    direction_dict,
    direction_text,
    fmt_complex,
)

__all__ = ["Mode", "ModesResult", "classify", "damping", "modes"]


def damping(poles: Any, dt: float | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Natural frequencies (rad/s) and damping ratios of poles.

    Parameters
    ----------
    poles : array_like of complex, shape (k,)
        s-plane poles, or z-plane poles if ``dt`` is given.
    dt : float, optional
        Sample time (s): the poles are discrete and mapped by :math:`s = \ln z / dt`.

    Returns
    -------
    wn : ndarray of shape (k,)
        :math:`|s|` (rad/s).
    zeta : ndarray of shape (k,)
        :math:`-\mathrm{Re}\,s / |s|`; -1 for an unstable real pole, 1 for a stable one,
        and 1 by convention for a pole at the origin (python-control returns nan there).
    """
    p = np.atleast_1d(np.asarray(poles, dtype=complex))
    s = continuous_equivalent(p, dt) if dt is not None else p
    wn = np.abs(s)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1.0), 1.0)
    zeta = np.where(np.isinf(s.real), 1.0, zeta)
    return wn.astype(float), zeta.astype(float)


def classify(value: complex, *, dt: float | None = None, tol: float = 1e-9) -> str:
    """"unstable", "marginal" or "stable" for an s-plane (or z-plane if dt) eigenvalue."""
    if dt is None:
        re = complex(value).real
        return "unstable" if re > tol else ("stable" if re < -tol else "marginal")
    r = abs(complex(value))
    return "unstable" if r > 1 + tol else ("stable" if r < 1 - tol else "marginal")


@dataclass(frozen=True)
class Mode:
    """One distinct eigenvalue of A with its eigen-directions.

    Attributes
    ----------
    eigenvalue : complex
        In the model's own domain (s, 1/s; or z for a discrete model).
    s : complex
        Continuous-time equivalent (1/s): the eigenvalue, or ln(z)/dt.
    multiplicity, geometric_multiplicity : int
        Algebraic and geometric multiplicity.
    kind : str
        "unstable", "marginal" or "stable".
    directions : list of ndarray of shape (n,)
        Orthonormal basis of the eigenspace (unit norm, largest entry real positive).
    state_names : tuple of str
    """

    eigenvalue: complex
    s: complex
    multiplicity: int
    geometric_multiplicity: int
    kind: str
    directions: list[NDArray[np.complex128]]
    state_names: tuple[str, ...]

    @property
    def defective(self) -> bool:
        """True for a Jordan block (fewer eigenvectors than the multiplicity)."""
        return self.geometric_multiplicity < self.multiplicity

    @property
    def time_constant_s(self) -> float:
        """1/|Re s| (s); inf on the imaginary axis."""
        re = abs(self.s.real)
        return math.inf if re == 0 or self.kind == "marginal" else 1.0 / re

    @property
    def doubling_time_s(self) -> float | None:
        """ln 2 / Re s (s) for an unstable mode, else None."""
        return math.log(2.0) / self.s.real if self.kind == "unstable" else None

    @property
    def half_life_s(self) -> float | None:
        """ln 2 / |Re s| (s) for a stable mode, else None."""
        return math.log(2.0) / -self.s.real if self.kind == "stable" and np.isfinite(self.s.real) else None

    @property
    def natural_frequency_rad_s(self) -> float:
        """|s| (rad/s)."""
        return float(damping([self.s])[0][0])

    @property
    def damping(self) -> float:
        """-Re s / |s| (1 at the origin by convention)."""
        return float(damping([self.s])[1][0])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "re": float(self.eigenvalue.real), "im": float(self.eigenvalue.imag),
            "s_re": float(self.s.real), "s_im": float(self.s.imag),
            "kind": self.kind,
            "multiplicity": self.multiplicity,
            "geometric_multiplicity": self.geometric_multiplicity,
            "defective": self.defective,
            "time_constant_s": self.time_constant_s,
            "doubling_time_s": self.doubling_time_s,
            "half_life_s": self.half_life_s,
            "natural_frequency_rad_s": self.natural_frequency_rad_s,
            "damping": self.damping,
            "direction": direction_dict(self.directions[0], self.state_names) if self.directions else {},
            "directions": [direction_dict(v, self.state_names) for v in self.directions],
        }

    def to_text(self) -> str:
        """One readable line."""
        mult = f" x{self.multiplicity}" if self.multiplicity > 1 else ""
        extra = ""
        if self.defective:
            extra = f", Jordan block (grows like t^{self.multiplicity - 1})"
        if self.doubling_time_s is not None:
            extra += f", doubling time {self.doubling_time_s:.4g} s"
        elif self.half_life_s is not None:
            extra += f", time constant {self.time_constant_s:.4g} s"
        dirs = "; ".join(direction_text(v, self.state_names) for v in self.directions)
        return f"{fmt_complex(self.eigenvalue)}{mult}  {self.kind}{extra}; direction: {dirs}"

    __str__ = to_text


@dataclass(frozen=True)
class ModesResult:
    """All modes of a linear model (see the module docstring).

    Attributes
    ----------
    modes : list of Mode
        Sorted by real part (of s), then imaginary part.
    dt : float or None
        Sample time of a discrete model (s).
    state_names : tuple of str
    """

    modes: list[Mode]
    dt: float | None
    state_names: tuple[str, ...]
    tol: float = 1e-9
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def eigenvalues(self) -> NDArray[np.complex128]:
        """All eigenvalues with multiplicity (model domain)."""
        return np.array([m.eigenvalue for m in self.modes for _ in range(m.multiplicity)], dtype=complex)

    @property
    def stable(self) -> bool:
        """True if every mode is strictly stable."""
        return all(m.kind == "stable" for m in self.modes)

    @property
    def unstable(self) -> list[Mode]:
        """The unstable modes, plus marginal ones that are defective (they grow too)."""
        return [m for m in self.modes if m.kind == "unstable" or (m.kind == "marginal" and m.defective)]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: ``{"dt", "stable", "modes": [...]}``."""
        return {"dt": self.dt, "stable": self.stable, "classification_tol": self.tol,
                "modes": [m.to_dict() for m in self.modes]}

    def to_text(self) -> str:
        """Readable table, one line per distinct eigenvalue."""
        unit = "z" if self.dt is not None else "rad/s"
        head = f"Modes ({unit}{f', dt = {self.dt:g} s' if self.dt else ''}):"
        return "\n".join([head] + ["  " + m.to_text() for m in self.modes])

    __str__ = to_text


def modes(model: Any, *, tol: float | None = None) -> ModesResult:
    """Eigenvalues of A with eigen-directions in state names, classified.

    Parameters
    ----------
    model : LinearModel, python-control system or tuple (A, B[, C[, D]])
        Any linear model; discrete if it has a sample time.
    tol : float, optional
        Classification tolerance: |Re s| <= tol (continuous) or ||z| - 1| <= tol
        (discrete) counts as marginal. Default ``1e-9 * max(1, ||A||_2)`` continuous,
        ``1e-9`` discrete.

    Returns
    -------
    ModesResult
    """
    m = as_model(model)
    A = m.A
    n = A.shape[0]
    scale = max(1.0, float(np.linalg.norm(A, 2))) if n else 1.0
    if tol is None:
        tol = 1e-9 * (scale if m.dt is None else 1.0)
    out: list[Mode] = []
    for lam, k in cluster_eigenvalues(np.linalg.eigvals(A)) if n else []:
        if abs(lam.imag) <= 1e-12 * max(1.0, abs(lam)):
            lam = complex(lam.real, 0.0)
        if abs(lam.real) <= 1e-13 * scale:
            lam = complex(0.0, lam.imag)
        _, sv, vh = np.linalg.svd(A - lam * np.eye(n))
        null_tol = 1e-7 * scale
        g = max(1, int(np.sum(sv <= null_tol)))
        dirs = [vh[-i - 1].conj() for i in range(g)]
        s = lam if m.dt is None else complex(continuous_equivalent(lam, m.dt))
        out.append(Mode(lam, s, k, min(g, k), classify(lam, dt=m.dt, tol=tol), dirs[:k], m.state_names))
    out.sort(key=lambda md: (md.s.real, md.s.imag))
    return ModesResult(out, m.dt, m.state_names, tol)
