r"""Controllability and observability: Kalman rank, PBH, uncontrollable modes, Gramian.

Kalman rank
    The rank of :math:`[\hat B,\ \hat A\hat B,\ \dots,\ \hat A^{n-1}\hat B]` by SVD,
    where :math:`\hat A = A/\|A\|_2` and every column of :math:`\hat B` has unit norm.
    Neither scaling changes the controllable subspace, but it keeps the powers of A
    from swamping the first block (the transporter's A has entries 1..12 and its F_T
    column of B is 0.02). Default tolerance: singular values above
    ``tol = n * max(n, n m) * eps * sigma_max`` count: numpy's ``matrix_rank`` rule applied
    to the scaled matrix, times n for the rounding of the n - 1 products that form it (with
    the rule alone, an exactly rank-1 Kalman matrix of a random 4-state system kept a
    "nonzero" singular value of 9.5e-16 against a tolerance of 9.2e-16). The singular values
    are returned so the gap can be seen.
Uncontrollable modes
    From the Kalman decomposition: with U1 an orthonormal basis of the controllable
    subspace and U2 of its complement, :math:`A_{22} = U_2^T A U_2` holds the
    uncontrollable eigenvalues (with multiplicity), and a left eigenvector v of A22
    gives the state combination :math:`w = U_2 v` the inputs never reach
    (:math:`w^T A = \lambda w^T`, :math:`w^T B = 0`).
PBH test
    For each distinct eigenvalue, ``rank [lambda I - A, B]`` by SVD with tolerance
    ``pbh_tol = 1e-8 * sigma_max`` (looser than the Kalman one because repeated
    eigenvalues of a Jordan block are only accurate to about sqrt(eps)).
Stabilizability
    Every uncontrollable eigenvalue strictly stable: Re < -tol in continuous time,
    |z| < 1 - tol in discrete time. A mode on the imaginary axis is not stabilizable.
Finite-horizon Gramian
    :math:`W_c(T) = \int_0^T e^{A\tau} B B^T e^{A^T\tau} d\tau` (Van Loan's block
    exponential) or :math:`\sum_{k<N} A^k B B^T A^{kT}` in discrete time. The minimum
    input energy :math:`\int u^T u\,dt` that steers 0 to :math:`x_f` in T is
    :math:`x_f^T W_c^{-1} x_f`, so the eigenvalues of Wc give the cost of each direction.
    (The plant is unstable: the infinite-horizon Gramian does not exist.)

Observability is the same analysis of the dual pair :math:`(A^T, C^T)`; an unobservable
mode's direction is a right eigenvector of A that C does not see.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.analysis._common import (
    as_model,
    cluster_eigenvalues,
    direction_dict,
    direction_text,
    fmt_complex,
)
from segctrl.analysis.eigen import classify
from segctrl.errors import ParameterError
from segctrl.linearization import LinearModel

__all__ = [
    "ControllabilityResult",
    "ObservabilityResult",
    "controllability",
    "finite_gramian",
    "kalman_matrix",
    "observability",
    "uncontrollable_modes",
]

#: Default horizon (s) of the finite-horizon Gramian.
DEFAULT_HORIZON = 1.0


def kalman_matrix(A: ArrayLike, B: ArrayLike, *, scaled: bool = True) -> NDArray[np.float64]:
    """``[B, AB, ..., A^(n-1) B]`` of shape (n, n m); scaled as in the module docstring."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(A[:, :0] if np.size(B) == 0 else B, dtype=float).reshape(A.shape[0], -1)
    n = A.shape[0]
    if scaled:
        na = np.linalg.norm(A, 2)
        A = A / na if na > 0 else A
        nb = np.linalg.norm(B, axis=0)
        B = B / np.where(nb > 0, nb, 1.0)
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def finite_gramian(A: ArrayLike, B: ArrayLike, horizon: float, dt: float | None = None) -> NDArray[np.float64]:
    r"""Controllability Gramian over a finite horizon (s), shape (n, n).

    Continuous: :math:`\int_0^T e^{A\tau}BB^Te^{A^T\tau}d\tau` via
    :math:`\exp\left(\begin{bmatrix}-A & BB^T\\0 & A^T\end{bmatrix}h\right)`
    (Van Loan 1978) on a short interval :math:`h = T/2^k`, then k doublings
    :math:`W(2h) = W(h) + e^{Ah}W(h)e^{A^Th}`. Discrete (dt given): :math:`\sum_{k=0}^{N-1}A^kBB^T(A^k)^T` with
    ``N = round(T/dt)`` steps (at least 1).
    """
    from scipy.linalg import expm

    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n = A.shape[0]
    Q = B @ B.T
    if dt is not None:
        W = np.zeros((n, n))
        Ak = np.eye(n)
        for _ in range(max(1, round(horizon / dt))):
            W += Ak @ Q @ Ak.T
            Ak = A @ Ak
        return W
    # Van Loan on a short interval h = T / 2^k (||A|| h <= 1/2, no cancellation), then
    # doubling W(2h) = W(h) + e^{Ah} W(h) e^{A'h}: stable for stable and unstable A alike.
    na = float(np.linalg.norm(A, 2)) * horizon
    k = max(0, math.ceil(math.log2(na / 0.5))) if na > 0.5 else 0
    h = horizon / 2**k
    blk = np.zeros((2 * n, 2 * n))
    blk[:n, :n] = -A
    blk[:n, n:] = Q
    blk[n:, n:] = A.T
    E = expm(blk * h)
    Phi = E[n:, n:].T  # e^{A h}
    W = Phi @ E[:n, n:]
    for _ in range(k):
        W = W + Phi @ W @ Phi.T
        Phi = Phi @ Phi
    return 0.5 * (W + W.T)


def _alias(name: str, doc: str) -> Any:
    """A read-only property that reads the shared field ``name`` under the dual's own word."""
    return property(operator.attrgetter(name), doc=doc)


@dataclass(frozen=True)
class _RankResult:
    """Shared body of controllability and observability results."""

    rank: int
    n_states: int
    singular_values: list[float]
    tol: float
    pbh: list[dict[str, Any]]
    hidden_modes: list[dict[str, Any]]
    stabilizable_flag: bool
    gramian: dict[str, Any]
    state_names: tuple[str, ...]
    channels: tuple[str, ...]
    dt: float | None
    label: str
    hidden_vectors: list[NDArray[np.complex128]] = field(default_factory=list)
    hidden_subspace: list[dict[str, float]] = field(default_factory=list)
    #: Each dual's words, set by the subclass: (full rank, every hidden mode stable, hidden-mode
    #: adjective, channel key), e.g. ("controllable", "stabilizable", "uncontrollable", "inputs").
    _words: ClassVar[tuple[str, str, str, str]]

    @property
    def full_rank(self) -> bool:
        """rank == n."""
        return self.rank == self.n_states

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        full, weak, what, chan_key = self._words
        return {
            chan_key: list(self.channels),
            "rank": int(self.rank),
            "n_states": int(self.n_states),
            full: bool(self.full_rank),
            weak: bool(self.stabilizable_flag),
            f"{what}_modes": [dict(m) for m in self.hidden_modes],
            f"{what}_subspace": [dict(v) for v in self.hidden_subspace],
            "singular_values": list(self.singular_values),
            "rank_tol": self.tol,
            "pbh": [dict(p) for p in self.pbh],
            "gramian": dict(self.gramian),
        }

    def to_text(self) -> str:
        """Readable summary."""
        full, weak, what, _ = self._words
        lines = [f"{self.label} [{'+'.join(self.channels)}]: rank {self.rank}/{self.n_states} "
                 f"({'' if self.full_rank else 'not '}{full}; {'' if self.stabilizable_flag else 'not '}{weak})"]
        sv = ", ".join(f"{s:.3g}" for s in self.singular_values)
        lines.append(f"  singular values (scaled Kalman matrix): {sv}; tol {self.tol:.2g}")
        for p in self.pbh:
            lines.append(f"  PBH at {fmt_complex(complex(p['re'], p['im']))}: rank {p['rank']}/{self.n_states}"
                         f"{'' if p['full_rank'] else '  <- ' + what}")
        for m, v in zip(self.hidden_modes, self.hidden_vectors, strict=False):
            lines.append(f"  {what} mode {fmt_complex(complex(m['re'], m['im']))} ({m['kind']}): "
                         f"{direction_text(v, self.state_names)}")
        g = self.gramian
        if g:
            cond = g["condition_number"]
            lines.append(f"  Gramian over {g['horizon_s']:g} s: condition number "
                         f"{'inf' if not math.isfinite(cond) else f'{cond:.3g}'}, "
                         f"eigenvalues {', '.join(f'{e:.3g}' for e in g['eigenvalues'])}")
        return "\n".join(lines)

    __str__ = to_text


class ControllabilityResult(_RankResult):
    """Controllability of (A, B) for one input set (see the module docstring).

    Attributes
    ----------
    rank : int
        Kalman rank.
    controllable, stabilizable : bool
    uncontrollable_modes : list of dict
        ``{"re", "im", "kind", "direction"}``; direction in state names: the state
        combination the inputs cannot move.
    pbh : list of dict
        Per distinct eigenvalue: ``{"re", "im", "multiplicity", "rank", "full_rank", "sigma_min"}``.
    gramian : dict
        ``{"horizon_s", "eigenvalues", "condition_number", "hardest_direction",
        "min_energy_unit_step"}``.
    """

    _words = ("controllable", "stabilizable", "uncontrollable", "inputs")
    controllable = _alias("full_rank", "Kalman rank == n.")
    stabilizable = _alias("stabilizable_flag", "All uncontrollable modes strictly stable.")
    uncontrollable_modes = _alias("hidden_modes", "See the class docstring.")
    inputs = _alias("channels", "The input names analysed.")


class ObservabilityResult(_RankResult):
    """Observability of (A, C) for one sensor set: the dual of :class:`ControllabilityResult`.

    Attributes
    ----------
    rank : int
    observable, detectable : bool
    unobservable_modes : list of dict
        ``{"re", "im", "kind", "direction"}``; direction: the state motion the sensors
        do not see (a right eigenvector of A in the null space of C).
    """

    _words = ("observable", "detectable", "unobservable", "outputs")
    observable = _alias("full_rank", "Observability rank == n.")
    detectable = _alias("stabilizable_flag", "All unobservable modes strictly stable.")
    unobservable_modes = _alias("hidden_modes", "See the class docstring.")
    outputs = _alias("channels", "The output names analysed.")


def _analyse(A: NDArray[np.float64], B: NDArray[np.float64], *, tol: float | None, dt: float | None,
             horizon: float | None, state_names: tuple[str, ...]) -> dict[str, Any]:
    if horizon is not None and not (np.isfinite(horizon) and horizon > 0):
        raise ParameterError(f"horizon = {horizon!r} s: must be finite and > 0")
    n, m = B.shape
    if m == 0:
        raise ParameterError("no inputs/outputs selected: at least one channel is needed")
    W = kalman_matrix(A, B)
    U, sv, _ = np.linalg.svd(W)
    if tol is None:
        tol = n * max(W.shape) * np.finfo(float).eps * (sv[0] if sv.size else 0.0)
    rank = int(np.sum(sv > tol))
    stab_tol = 1e-9 * max(1.0, float(np.linalg.norm(A, 2))) if dt is None else 1e-9
    hidden: list[dict[str, Any]] = []
    vectors: list[NDArray[np.complex128]] = []
    if rank < n:
        U2 = U[:, rank:]
        A22 = U2.T @ A @ U2
        scale = max(1.0, float(np.linalg.norm(A, 2)))
        for lam, k in cluster_eigenvalues(np.linalg.eigvals(A22)):
            if abs(lam.imag) <= 1e-12 * max(1.0, abs(lam)):
                lam = complex(lam.real, 0.0)
            if abs(lam.real) <= 1e-12 * scale:
                lam = complex(0.0, lam.imag)
            # left eigenvectors of A22 (a Jordan block has fewer than k of them)
            _, s_, vh = np.linalg.svd(A22.T - lam * np.eye(n - rank))
            g = max(1, int(np.sum(s_ <= 1e-7 * scale)))
            for i in range(k):
                vec = U2 @ vh[-1 - min(i, g - 1)].conj()
                vectors.append(vec)
                hidden.append({"re": lam.real, "im": lam.imag, "kind": classify(lam, dt=dt, tol=stab_tol),
                               "multiplicity": k, "jordan_block": g < k,
                               "direction": direction_dict(vec, state_names)})
        subspace = [direction_dict(U2[:, j], state_names) for j in range(n - rank)]
    else:
        subspace = []
    stabilizable = all(h["kind"] == "stable" for h in hidden)
    pbh = []
    for lam, k in cluster_eigenvalues(np.linalg.eigvals(A)):
        M = np.hstack((lam * np.eye(n) - A, B.astype(complex)))
        s = np.linalg.svd(M, compute_uv=False)
        r = int(np.sum(s > 1e-8 * s[0])) if s.size and s[0] > 0 else 0
        pbh.append({"re": lam.real, "im": lam.imag, "multiplicity": k, "rank": r, "full_rank": r == n,
                    "sigma_min": float(s[-1]) if s.size >= n else 0.0})
    gram: dict[str, Any] = {}
    if horizon is not None:
        Wg = finite_gramian(A, B, horizon, dt)
        ev, evec = np.linalg.eigh(Wg)
        cond = float(ev[-1] / ev[0]) if ev[0] > ev[-1] * 1e-15 else math.inf
        gram = {
            "horizon_s": float(horizon),
            "eigenvalues": [float(e) for e in ev],
            "condition_number": cond,
            "hardest_direction": direction_dict(evec[:, 0], state_names),
            "easiest_direction": direction_dict(evec[:, -1], state_names),
            # minimum input energy (int u'u dt) to reach a unit step along each eigen-direction
            "min_energy_unit_step": [float(1.0 / e) if e > ev[-1] * 1e-15 else math.inf for e in ev],
        }
    return {"rank": rank, "n_states": n, "singular_values": [float(s) for s in sv], "tol": float(tol),
            "pbh": pbh, "hidden_modes": hidden, "stabilizable_flag": stabilizable, "gramian": gram,
            "hidden_vectors": vectors, "hidden_subspace": subspace}


def uncontrollable_modes(A: ArrayLike, B: ArrayLike, *, discrete: bool = False,
                         tol: float | None = None) -> list[dict[str, Any]]:
    """The eigenvalues of (A, B) the inputs cannot move: the routine behind :func:`controllability`.

    The controllers' input-set check uses it too, so a design refuses exactly the modes
    the analysis reports (module docstring: the Kalman decomposition of the scaled Kalman
    matrix).

    Parameters
    ----------
    A : array_like of shape (n, n)
    B : array_like of shape (n, m)
    discrete : bool
        z-plane stability (|z| < 1) instead of s-plane (Re < 0).
    tol : float, optional
        Rank tolerance on the singular values of the scaled Kalman matrix; default
        ``n * max(n, n m) * eps * sigma_max`` (see the module docstring). The stability
        tolerance is ``1e-9 * max(1, ||A||_2)`` (continuous) or ``1e-9`` (discrete): a mode
        on the imaginary axis (unit circle) is not stable.

    Returns
    -------
    list of dict
        One per distinct eigenvalue: ``{"eigenvalue": complex, "multiplicity": int,
        "stable": bool, "kind": str, "direction": ndarray (n,)}``, the direction a left
        eigenvector w (w^H A = lambda w^H, w^H B = 0) scaled so that its largest entry is 1.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    names = tuple(f"x{i}" for i in range(A.shape[0]))
    body = _analyse(A, B, tol=tol, dt=1.0 if discrete else None, horizon=None, state_names=names)
    out: list[dict[str, Any]] = []
    seen: set[complex] = set()
    for mode, vec in zip(body["hidden_modes"], body["hidden_vectors"], strict=True):
        lam = complex(mode["re"], mode["im"])
        if lam in seen:
            continue
        seen.add(lam)
        w = np.asarray(vec, dtype=complex)
        w = w / w[np.argmax(np.abs(w))]
        out.append({"eigenvalue": lam, "multiplicity": int(mode["multiplicity"]), "stable": mode["kind"] == "stable",
                    "kind": mode["kind"], "direction": np.real_if_close(w, tol=1e6)})
    return out


def _resolve_inputs(model: LinearModel, inputs: Any) -> LinearModel:
    if inputs is None:
        return model
    if isinstance(inputs, (str, list, tuple)) and all(isinstance(i, str) for i in
                                                     (inputs if not isinstance(inputs, str) else [inputs])):
        return model.select_inputs(inputs)
    B = np.asarray(inputs, dtype=float)
    if B.ndim == 1 and B.size == model.n_states:
        B = B.reshape(-1, 1)
    if B.ndim != 2 or B.shape[0] != model.n_states:
        raise ParameterError(f"inputs: a B matrix must have {model.n_states} rows, got shape {B.shape}")
    return LinearModel(model.A, B, state_names=model.state_names, dt=model.dt)


def controllability(model: Any, inputs: Any = None, *, tol: float | None = None,
                    horizon: float | None = DEFAULT_HORIZON) -> ControllabilityResult:
    """Controllability of a linear model for one input set.

    Parameters
    ----------
    model : LinearModel, python-control system or tuple (A, B[, C[, D]])
    inputs : str, list of str, array_like of shape (n, m), or None
        Input names joined by "+" (``"F_T"``, ``"beta"``, ``"F_T+beta"``), a B matrix,
        or None for all inputs of the model.
    tol : float, optional
        Rank tolerance on the singular values of the scaled Kalman matrix (module
        docstring); default ``n * max(n, n m) * eps * sigma_max``.
    horizon : float or None
        Horizon T (s) of the finite-horizon Gramian (default 1 s); None skips it.

    Returns
    -------
    ControllabilityResult
    """
    m = _resolve_inputs(as_model(model), inputs)
    body = _analyse(m.A, m.B, tol=tol, dt=m.dt, horizon=horizon, state_names=m.state_names)
    return ControllabilityResult(state_names=m.state_names, channels=m.input_names, dt=m.dt,
                                 label="Controllability", **body)


def _resolve_outputs(model: LinearModel, outputs: Any) -> tuple[NDArray[np.float64], tuple[str, ...]]:
    if outputs is None:
        return model.C, model.output_names
    if isinstance(outputs, str) or (isinstance(outputs, (list, tuple)) and outputs
                                    and all(isinstance(o, str) for o in outputs)):
        sel = model.with_outputs(outputs)
        return sel.C, sel.output_names
    C = np.atleast_2d(np.asarray(outputs, dtype=float))
    if C.shape[1] != model.n_states:
        raise ParameterError(f"outputs: a C matrix must have {model.n_states} columns, got shape {C.shape}")
    return C, tuple(f"y{i}" for i in range(C.shape[0]))


def observability(model: Any, outputs: Any = None, *, tol: float | None = None,
                  horizon: float | None = DEFAULT_HORIZON) -> ObservabilityResult:
    """Observability of a linear model for one sensor set (dual of :func:`controllability`).

    Parameters
    ----------
    model : LinearModel, python-control system or tuple (A, B[, C[, D]])
    outputs : str, list of str, array_like of shape (p, n), or None
        Measured states joined by "+" (``"theta+theta_dot"``, ``"x"``, ...), a C matrix,
        or None for the model's own C.
    tol, horizon
        As for :func:`controllability` (the Gramian is the observability one).

    Returns
    -------
    ObservabilityResult
    """
    m = as_model(model)
    C, names = _resolve_outputs(m, outputs)
    body = _analyse(m.A.T, C.T, tol=tol, dt=m.dt, horizon=horizon, state_names=m.state_names)
    return ObservabilityResult(state_names=m.state_names, channels=names, dt=m.dt,
                               label="Observability", **body)
