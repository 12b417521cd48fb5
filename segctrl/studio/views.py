"""Pieces of the studio's views shared by the loop on the states and the loop on sensors."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from segctrl.analysis import continuous_equivalent

__all__ = ["poles_view"]


def poles_view(poles: Sequence[dict[str, Any]], dt: float) -> dict[str, list[float]]:
    """A pole figure's data: ``z_re``, ``z_im`` of discrete poles (``{"re", "im"}`` objects) and
    ``s_re``, ``s_im`` (rad/s) of their s = log(z)/dt (:func:`segctrl.analysis.continuous_equivalent`).

    A pole at z = 0 has no finite s: its s is NaN, which the figure does not draw.
    """
    z = np.array([complex(p["re"], p["im"]) for p in poles], dtype=complex)
    s = continuous_equivalent(z, dt) if z.size else np.zeros(0, dtype=complex)
    s = np.where(np.isfinite(s), s, complex(np.nan, np.nan))
    return {"z_re": z.real.tolist(), "z_im": z.imag.tolist(), "s_re": s.real.tolist(), "s_im": s.imag.tolist()}
