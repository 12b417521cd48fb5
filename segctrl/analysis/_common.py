"""Shared helpers of the analysis layer: model coercion, eigen-directions, formatting."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import ParameterError
from segctrl.linearization import LinearModel

__all__ = [
    "as_model",
    "cluster_eigenvalues",
    "continuous_equivalent",
    "direction_dict",
    "direction_text",
    "fmt_complex",
    "normalize_vector",
]

#: Imaginary parts below this (relative to the vector norm) are printed as real.
_REAL_TOL = 1e-10


def as_model(system: Any, *, dt: float | None = None) -> LinearModel:
    """Coerce a system to a :class:`~segctrl.linearization.LinearModel`.

    Parameters
    ----------
    system : LinearModel, python-control StateSpace/TransferFunction, or tuple
        ``(A, B)``, ``(A, B, C)`` or ``(A, B, C, D)`` as array_like.
    dt : float, optional
        Sample time (s) for a tuple given in discrete time.

    Raises
    ------
    ParameterError
        If the object is none of the above or the matrices do not fit.
    """
    if isinstance(system, LinearModel):
        return system
    if isinstance(system, (tuple, list)):
        if not 2 <= len(system) <= 4:
            raise ParameterError(f"a system tuple must be (A, B[, C[, D]]), got {len(system)} entries")
        mats = list(system) + [None] * (4 - len(system))
        return LinearModel(mats[0], mats[1], mats[2], mats[3], dt=dt)
    if hasattr(system, "dt") and (hasattr(system, "A") or hasattr(system, "num") or hasattr(system, "poles")):
        import control

        ss = system if hasattr(system, "A") else control.ss(system)
        sys_dt = ss.dt
        d = None if (sys_dt is None or sys_dt is True or sys_dt == 0) else float(sys_dt)
        if sys_dt is True:
            raise ParameterError("discrete system with unspecified sample time (dt=True): give dt")
        names = {}
        for attr, key in (("state_labels", "state_names"), ("input_labels", "input_names"),
                          ("output_labels", "output_names")):
            labels = getattr(ss, attr, None)
            if labels:
                names[key] = tuple(labels)
        return LinearModel(np.asarray(ss.A), np.asarray(ss.B).reshape(ss.A.shape[0], -1),
                           np.asarray(ss.C), np.asarray(ss.D), dt=d, **names)
    raise ParameterError(
        f"cannot analyse an object of type {type(system).__name__}: give a LinearModel, a "
        "python-control StateSpace/TransferFunction, or a tuple (A, B[, C[, D]])"
    )


def cluster_eigenvalues(ev: NDArray[np.complex128], *, rtol: float = 1e-6) -> list[tuple[complex, int]]:
    """Group nearly equal eigenvalues: list of (mean eigenvalue, algebraic multiplicity).

    Repeated eigenvalues of a defective matrix (a Jordan block, e.g. a double integrator)
    come out of the QR algorithm split by about ``sqrt(eps)`` times their scale; values
    within ``rtol * max(1, |lambda|)`` (and ``1e-7`` absolute) are merged.
    """
    order = np.lexsort((np.asarray(ev).imag, np.asarray(ev).real))
    out: list[list[complex]] = []
    for z in np.asarray(ev)[order]:
        for grp in out:
            if abs(z - grp[0]) <= max(rtol * max(1.0, abs(grp[0])), 1e-7):
                grp.append(complex(z))
                break
        else:
            out.append([complex(z)])
    return [(complex(np.mean(g)), len(g)) for g in out]


def continuous_equivalent(z: NDArray[np.complex128] | complex, dt: float) -> NDArray[np.complex128]:
    """Map discrete poles to s-plane equivalents, ``s = log(z) / dt`` (1/s).

    A pole at z = 0 (a pure delay) maps to ``-inf``.
    """
    z = np.asarray(z, dtype=complex)
    with np.errstate(divide="ignore"):
        log = np.log(z)
    # real and imaginary parts scaled apart: a complex division of -inf + 0j gives -inf + nan j
    out = np.empty_like(log)
    out.real = log.real / dt
    out.imag = log.imag / dt
    return out


def normalize_vector(v: NDArray[Any]) -> NDArray[Any]:
    """Unit-norm copy of v with its largest entry made real and positive."""
    v = np.asarray(v, dtype=complex).ravel()
    nrm = np.linalg.norm(v)
    if nrm == 0:
        return v
    v = v / nrm
    k = int(np.argmax(np.abs(v)))
    v = v * np.exp(-1j * np.angle(v[k]))
    if np.max(np.abs(v.imag)) <= _REAL_TOL:
        v = v.real.astype(complex)
    return v


def direction_dict(v: NDArray[Any], names: tuple[str, ...]) -> dict[str, Any]:
    """A direction in state names: ``{name: float}``, or ``{name: {"re", "im"}}`` if complex."""
    v = normalize_vector(v)
    if np.all(v.imag == 0):
        return {n: float(c.real) + 0.0 for n, c in zip(names, v, strict=True)}
    return {n: {"re": float(c.real) + 0.0, "im": float(c.imag) + 0.0} for n, c in zip(names, v, strict=True)}


def direction_text(v: NDArray[Any], names: tuple[str, ...], *, drop: float = 1e-6) -> str:
    """A direction as a readable combination, e.g. ``0.86 x_dot + 0.51 theta_dot``."""
    v = normalize_vector(v)
    terms = []
    for n, c in zip(names, v, strict=True):
        if abs(c) < drop:
            continue
        if c.imag == 0:
            coef = f"{c.real:+.4g}"
        else:
            coef = f"+({c.real:.4g}{c.imag:+.4g}j)"
        terms.append(f"{coef} {n}")
    text = " ".join(terms) if terms else "0"
    return text[1:] if text.startswith("+") else text


def fmt_complex(z: complex, digits: int = 5) -> str:
    """``+3.4988`` or ``-1.2+0.5j`` style."""
    z = complex(z)
    if z.imag == 0:
        return f"{z.real:+.{digits}g}"
    return f"{z.real:+.{digits}g}{z.imag:+.{digits}g}j"
