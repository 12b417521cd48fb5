r"""The sampled plant of an uncertain continuous one: a truncated series with a covered remainder.

The zero-order hold of :math:`\dot x = A(\delta)x + B(\delta)u` over h seconds is
:math:`[\Phi\ \Gamma] = [I\ 0]\,e^{\mathcal{M} h}`, :math:`\mathcal{M} = [[A, B], [0, 0]]`, which is
not rational in the parameters. The guarantee is carried by the exact decomposition

.. math::

    e^{\mathcal{M} h} = S_N(\delta) + E(\delta), \qquad
    S_N = \sum_{k=0}^{N} \frac{(\mathcal{M} h)^k}{k!}
        = I + \mathcal{M}h\Big(I + \frac{\mathcal{M}h}{2}\Big(\cdots\Big(I + \frac{\mathcal{M}h}{N}\Big)\Big)\Big),

:math:`S_N` an exact LFT in the parameters (Horner: N copies of :math:`\mathcal{M}`'s channels),
and the remainder bounded. In the coordinates of a diagonal similarity T (each input scaled
so that its column of the nominal B is as large as A: units of N against rad),
:math:`\tilde E = T^{-1}ET = \sum_{k>N}(\tilde{\mathcal{M}}h)^k/k!`, so

.. math::

    \|\tilde E(\delta)\| \le \varepsilon = \sum_{k > N} \frac{\rho_2^{\lfloor k/2\rfloor}\rho^{k \bmod 2}}{k!},
    \qquad \rho \ge h\|\tilde{\mathcal{M}}(\delta)\|, \quad \rho_2 \ge h^2\|\tilde{\mathcal{M}}(\delta)^2\|

for every point of the box scaled by s (:math:`\|X^k\| \le \|X^2\|^{\lfloor k/2\rfloor}\|X\|^{k \bmod 2}`;
the transporter's :math:`\mathcal{M}^2` is far smaller than :math:`\|\mathcal{M}\|^2`). Both norm
bounds are certified (:func:`lft_norm_bound`: the box partitioned, each part bounded exactly,
:mod:`segctrl.robust.partition`). The remainder of the closed loop it makes (:math:`\|E_\Phi\| \le \varepsilon`,
:math:`\|E_\Gamma\| \le \varepsilon \max_j 1/t_{u_j}`, times the controller's gain where the input is
a function of the state) is then absorbed in the certificate's slack
(:attr:`segctrl.robust.mu.FrequencyLoop.perturbation`): the certificate is proved for every loop
within that distance, the sampled one among them. The bounds are fixed for the largest box the
analysis will claim (``scale``): a certificate for a smaller box holds a fortiori.

The worst values found by the searches are evaluated on the exact sampled loop (scipy's
``expm``), never on the series.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis.loops import zoh_matrices
from segctrl.robust.partition import lft_sup_norm
from segctrl.robust.uncertain import LFT, hstack, vstack

__all__ = ["SERIES_TOL", "SampledPlant", "lft_norm_bound", "zoh_series"]

#: Largest remainder bound accepted when choosing the series' order (relative, balanced units):
#: small enough to cost nothing in the bound, the order stays 3-6 at the shipped rates.
SERIES_TOL = 1e-9

_MAX_ORDER = 12


@dataclass(frozen=True)
class SampledPlant:
    """The ZOH of an uncertain continuous plant: the series as LFTs and its remainder's bounds.

    Attributes
    ----------
    phi : LFT
        The series of :math:`\\Phi(\\delta)` (n, n).
    gamma : LFT
        The series of :math:`\\Gamma(\\delta)` (n, m).
    order : int
        The series' order N.
    eps_phi : float
        Bounds :math:`\\|\\Phi - \\Phi_N\\|` (2-norm) over the box scaled by ``scale``.
    eps_gamma : tuple of float
        Per input j, bounds :math:`\\|(\\Gamma - \\Gamma_N) e_j\\|` (the model's units, per unit of
        that input) over the same box.
    scale : float
        The largest box scaling the bounds cover.
    """

    phi: LFT
    gamma: LFT
    order: int
    eps_phi: float
    eps_gamma: tuple[float, ...]
    scale: float


def lft_norm_bound(lft: LFT, scale: float) -> float:
    """A guaranteed upper bound of :math:`\\|F(\\Delta)\\|_2` over the box scaled by ``scale`` (inf if none).

    The box partitioned, each sub-box bounded by its centre's norm plus the exact variation bound
    of :func:`segctrl.robust.partition.variation` (:func:`~segctrl.robust.partition.lft_sup_norm`),
    to 5 % of the largest value found.
    """
    order = tuple(dict.fromkeys(lft.names))
    return lft_sup_norm(lft, order, scale)


def _tail(rho: float, rho2: float, order: int) -> float:
    """The tail :math:`\\sum_{k > N} \\|X^k\\| / k!`, with
    :math:`\\|X^k\\| \\le \\rho_2^{\\lfloor k/2 \\rfloor}\\rho^{k \\bmod 2}`."""
    if not (math.isfinite(rho) and math.isfinite(rho2)):
        return math.inf
    rho2 = min(rho2, rho * rho)
    total = 0.0
    for k in range(order + 1, order + 400):
        term = rho2 ** (k // 2) * rho ** (k % 2) / math.factorial(k) if k < 170 else 0.0
        total += term
        if term < 1e-300 or (k > order + 4 and term < 1e-18 * total):
            break
    return total


def zoh_series(a: LFT, b: LFT, h: float, scale: float, order: int | None = None) -> SampledPlant | None:
    """The ZOH over ``h`` s of ``x' = A x + B u`` (LFTs): the series, and its remainder's bound up to ``scale``.

    Parameters
    ----------
    a, b : LFT
        A (n, n) and B (n, m), functions of the same parameters.
    h : float
        The hold (s).
    scale : float
        The largest box scaling the remainder must cover.
    order : int, optional
        The series' order N; default: the smallest with the remainder at most :data:`SERIES_TOL`.

    Returns
    -------
    SampledPlant or None
        None when the box scaled by ``scale`` has no finite norm bound (the parameters reach a
        pole of the model's LFT): no guarantee that far.
    """
    n, m = b.shape
    mc = vstack([hstack([a, b]), np.zeros((m, n + m))]).scaled(h)
    # units: each input scaled so that its column of the nominal B is as large as A (N against rad)
    na = float(np.linalg.norm(mc.d[:n, :n], 2)) or 1.0
    cols = np.linalg.norm(mc.d[:n, n:], axis=0)
    t = np.concatenate([np.ones(n), np.where(cols > 0, na / np.where(cols > 0, cols, 1.0), 1.0)])
    mt = LFT(mc.a, mc.b * t[None, :], mc.c / t[:, None], mc.d * (1 / t)[:, None] * t[None, :], mc.names)
    rho = lft_norm_bound(mt.reduced(), scale)
    if not math.isfinite(rho):
        return None
    rho2 = lft_norm_bound((mt @ mt).reduced(), scale)
    if order is None:
        order = next((k for k in range(1, _MAX_ORDER + 1) if _tail(rho, rho2, k) <= SERIES_TOL), _MAX_ORDER)
    eps = _tail(rho, rho2, order)
    eye = np.eye(n + m)
    series = LFT.constant(eye) + mc.scaled(1.0 / order)
    for k in range(order - 1, 0, -1):
        series = (LFT.constant(eye) + (mc.scaled(1.0 / k) @ series)).reduced()
    # E = T E~ T^-1 with ||E~|| <= eps: ||E_Phi|| <= eps (T_x = I), ||E_Gamma e_j|| <= eps / t_j
    return SampledPlant(series[:n, :n], series[:n, n:], order, eps, tuple(float(eps / tj) for tj in t[n:]),
                        float(scale))


def exact_zoh(a: NDArray[np.float64], b: NDArray[np.float64], h: float) -> tuple[NDArray[np.float64], ...]:
    """``(Phi, Gamma)`` of the exact ZOH, for checks (:func:`segctrl.analysis.loops.zoh_matrices`)."""
    return zoh_matrices(a, b, h)
