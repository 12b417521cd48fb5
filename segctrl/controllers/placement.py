r"""Pole placement: state feedback u = u* - K (y - y*) putting the sampled closed loop at given poles.

The poles are given in the s-plane (rad/s, default) and mapped to :math:`z = e^{s\,dt}`,
or directly in the z-plane; K is computed on the ZOH-discretized model with scipy's
``place_poles`` (exact for a single input; the robust Kautsky-Nichols-Van Dooren / Tits-Yang
method for two), so the *sampled* loop has exactly these poles. A single input needs
distinct poles; complex poles come in conjugate pairs. The same input-set check as
:class:`~segctrl.controllers.lq.LQR` applies (beta alone cannot move the x, x_dot modes).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from segctrl.controllers.base import InputLimits, LinearController
from segctrl.controllers.common import (
    INPUT_SETS,
    STATE_NAMES,
    as_limits,
    check_declared,
    check_dt,
    check_number,
    plant_model,
)
from segctrl.controllers.lq import driven_model, state_feedback_form
from segctrl.errors import ControllerError
from segctrl.validation import Choice, Interval

__all__ = ["DEFAULT_POLES", "PolePlacement"]

#: Default continuous-time poles (rad/s): near the dLQR's, a little faster on the position pair.
DEFAULT_POLES: tuple[complex, ...] = (-1.0 + 0.5j, -1.0 - 0.5j, -4.5 + 1.0j, -4.5 - 1.0j)


def _as_poles(poles: ArrayLike) -> np.ndarray:
    try:
        p = np.asarray(poles, dtype=complex).reshape(-1)
    except (TypeError, ValueError):
        raise ControllerError(f"poles = {poles!r}: expected 4 numbers (complex allowed)") from None
    if p.size != 4:
        raise ControllerError(f"poles has {p.size} entries: expected 4 (one per state)")
    if not np.all(np.isfinite(p)):
        raise ControllerError("poles has non-finite entries")
    if not np.allclose(np.sort_complex(p), np.sort_complex(p.conj()), atol=1e-9):
        raise ControllerError(f"poles = {p.tolist()}: complex poles must come in conjugate pairs")
    return p


class PolePlacement(LinearController):
    """State feedback placing the sampled closed loop's poles.

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
        Plant to design for.
    poles : array_like of 4 complex
        Desired poles: rad/s (domain "s", mapped by z = exp(s dt)) or z-plane (domain "z").
        Default :data:`DEFAULT_POLES`.
    domain : {"s", "z"}
    inputs : {"F_T", "F_T+beta"}
        Inputs driven ("beta" is refused).
    beta : float
        Rider lean offset held (rad); equilibrium theta* = -beta.
    dt : float
        Sample time (s), default 0.01.
    limits : InputLimits or dict, optional
    """

    name = "pole_placement"
    tracks_speed = False
    speed_note = "state feedback regulating position x to 0"
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "poles": ("poles", "desired poles: numbers or [re, im] pairs (rad/s, or z with domain = 'z')"),
        "domain": ("str", "s (rad/s, mapped z = exp(s dt)) or z"),
        "inputs": ("str", "input set: F_T or F_T+beta"),
        "beta": ("number", "rider lean offset held (rad)"),
    }
    #: Range or choices of each scalar setting, declared once (segctrl.validation): the Python
    #: check, the design file's and the studio's form derive from it.
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "domain": Choice(("s", "z")),
        "inputs": Choice(INPUT_SETS),
        "beta": Interval(-math.pi / 2, math.pi / 2, closed="neither", unit="rad", low_text="-pi/2", high_text="pi/2"),
    }

    def __init__(self, plant: Any = None, *, poles: ArrayLike = DEFAULT_POLES, domain: str = "s",
                 inputs: str = "F_T", beta: float = 0.0, dt: float = 0.01,
                 limits: InputLimits | dict[str, float] | None = None) -> None:
        from scipy.signal import place_poles

        self.plant, self.poles = plant, poles
        self.inputs = check_declared(self, "inputs", inputs)
        self.domain = check_declared(self, "domain", domain)
        self.dt = check_dt(dt)
        self.limits = limits
        self.limits_ = as_limits(limits)
        self.beta = check_number("beta", check_declared(self, "beta", beta),
                                 minimum=-self.limits_.beta_max, maximum=self.limits_.beta_max)
        p = _as_poles(poles)
        z = np.exp(p * self.dt) if self.domain == "s" else p
        if np.max(np.abs(z)) >= 1:
            bad = p[np.abs(z) >= 1]
            why = "Re >= 0" if self.domain == "s" else "|z| >= 1"
            raise ControllerError(f"poles {bad.tolist()}: not stable ({why})")
        self.requested_ = p
        model, _ = plant_model(plant)
        self.idx_, _ = driven_model(model, self.inputs, what="pole placement")
        disc = model.discretize(self.dt)
        self.plant_d_ = disc
        sel = disc.select_inputs(self.inputs)
        if len(self.idx_) == 1 and len(np.unique(np.round(z, 10))) < 4:
            raise ControllerError(f"poles = {p.tolist()}: a single input (F_T) can only place distinct poles")
        try:
            res = place_poles(sel.A, sel.B, z)
        except ValueError as exc:
            raise ControllerError(f"poles = {p.tolist()}: cannot be placed ({exc})") from None
        self.K_ = np.real_if_close(res.gain_matrix).real
        self.poles_ = np.linalg.eigvals(sel.A - sel.B @ self.K_)
        if not np.allclose(np.sort_complex(self.poles_), np.sort_complex(z), atol=1e-6):
            raise ControllerError(f"poles = {p.tolist()}: placement inaccurate (got {self.poles_.tolist()}); the "
                                  "problem is ill-conditioned, spread the poles")
        self.form_ = state_feedback_form(self.K_, self.idx_, self.dt, beta0=self.beta,
                                         meta={"controller": self.name, "inputs": self.inputs})
        self.reset()

    def design_poles(self) -> NDArray[np.complex128]:
        return np.asarray(self.poles_, dtype=complex)

    def summary(self) -> dict[str, Any]:
        return {"controller": self.name, "dt": self.dt, "inputs": self.inputs, "domain": self.domain,
                "requested_poles": [{"re": float(v.real), "im": float(v.imag)} for v in self.requested_],
                "gains": {"K": self.K_.tolist(), "states": list(STATE_NAMES), "inputs": self.inputs.split("+")},
                "beta": self.beta}
