r"""The realization the generated C runs for a loop on the encoder: states relative to the last reading.

A loop on the sensors reads the encoder as wheel travel ``e_k = q n_k`` (``n_k`` the count, ``q``
the travel per count, m). Its :class:`~segctrl.controllers.base.DiscreteLinearForm` multiplies
``e_k`` (tens of metres on a ride) by gains of thousands of N/m whose products cancel against states
that hold the same absolute travel: in float (24 bits) the travel itself is off by up to 2e-6 m at
50 m, and the cancellation leaves that error times the gain in the input.

The change of state ``z' = z - v e_{k-1}`` with ``(Ac - I) v = -b`` (``b`` the encoder's column of
``Bc``) makes the state update depend on the encoder only through the difference of counts:

.. math::

    u_k = C_c z'_k + d\,q\,(n_k - n_{k-1}) + p\,q\,n_{k-1} + \dots, \qquad
    z'_{k+1} = A_c z'_k + (b - v)\,q\,(n_k - n_{k-1}) + \dots

with ``d`` the encoder's column of ``Dc`` and ``p = C_c v + d`` what is left of the absolute travel:
zero for a loop that does not feed back the position (the complementary filter's speed loop: its
input is unchanged when every reading moves by a constant), the position gain of one that does (the
LQG's LQR). Both are exact identities (the same input sequence for every count sequence); with
``n_{-1} = 0`` the initial state is unchanged. The count difference is an exact integer, and the
travel per count is folded into the gains once (``d q``, ``(b - v) q``, ``p q``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["EncoderShift", "encoder_shift"]


@dataclass(frozen=True)
class EncoderShift:
    """The state shift of a loop on the encoder (see the module docstring).

    Attributes
    ----------
    v : ndarray of shape (nz,)
        ``z = z' + v e_{k-1}`` (per metre of travel).
    b_diff : ndarray of shape (nz,)
        The state update's gain on the count difference, per metre (``b - v``).
    d_diff : ndarray of shape (2,)
        The input's gain on the count difference, per metre (the encoder's column of Dc).
    p_abs : ndarray of shape (2,)
        The input's gain on the last reading's absolute travel (N/m, rad/m): zero when the loop is
        invariant to a constant offset of the encoder.
    invariant : bool
        Whether ``p_abs`` is zero (the loop does not feed back the absolute position).
    """

    v: NDArray[np.float64]
    b_diff: NDArray[np.float64]
    d_diff: NDArray[np.float64]
    p_abs: NDArray[np.float64]
    invariant: bool


def encoder_shift(Ac: NDArray[np.float64], Cc: NDArray[np.float64], b: NDArray[np.float64],
                  d: NDArray[np.float64], *, rtol: float = 1e-10) -> EncoderShift | None:
    """The shift ``v`` for the encoder column ``b`` of Bc and ``d`` of Dc, or None when none exists.

    None when ``(Ac - I) v = -b`` has no solution (the encoder's travel itself is integrated: a
    unit eigenvalue of Ac whose mode the encoder drives). Where ``Ac - I`` is singular, the shift that
    also makes ``C_c v + d`` vanish is chosen when there is one (the loop is then offset invariant).
    """
    Ac, Cc = np.asarray(Ac, dtype=float), np.asarray(Cc, dtype=float)
    b, d = np.asarray(b, dtype=float).reshape(-1), np.asarray(d, dtype=float).reshape(2)
    nz = Ac.shape[0]
    if nz == 0:
        return None
    M = Ac - np.eye(nz)
    scale_b = max(float(np.max(np.abs(b))), 1e-300)
    scale_d = max(float(np.max(np.abs(d))), float(np.max(np.abs(Cc))) if Cc.size else 0.0, 1e-300)
    # first: a shift making both the update and the input offset invariant
    v, *_ = np.linalg.lstsq(np.vstack((M, Cc)), -np.concatenate((b, d)), rcond=None)
    res_b = float(np.max(np.abs(M @ v + b)))
    res_d = float(np.max(np.abs(Cc @ v + d)))
    vscale = max(1.0, float(np.max(np.abs(v))))
    invariant = res_b <= rtol * scale_b * vscale and res_d <= rtol * scale_d * vscale
    if not invariant:
        v, *_ = np.linalg.lstsq(M, -b, rcond=None)
        vscale = max(1.0, float(np.max(np.abs(v))))
        if float(np.max(np.abs(M @ v + b))) > rtol * scale_b * vscale:
            return None
    # lstsq's rounding where the shift is exactly zero
    vz = np.asarray(np.where(np.abs(v) <= 1e-12 * vscale, 0.0, v), dtype=np.float64)
    b_diff = b - vz
    b_diff = np.where(np.abs(b_diff) <= 1e-12 * max(scale_b, vscale), 0.0, b_diff)
    p_abs = np.zeros(2) if invariant else Cc @ vz + d
    return EncoderShift(v=vz, b_diff=b_diff, d_diff=d.copy(), p_abs=p_abs, invariant=bool(invariant))
