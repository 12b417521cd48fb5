"""A plant of your own: the report's transporter with viscous friction at the wheels.

The class below is what a design file names with ``[plant] type = "viscous_plant:ViscousPlant"``
(this file beside the design, in the working directory or on ``PYTHONPATH``). It declares its
one parameter, ``friction``, as a frozen dataclass with its range, so the rest of the
``[plant]`` table is read and checked like every other design table, and writes its own
equations in ``rhs``: segctrl designs the controller on their linearization, simulates them
and runs the Monte Carlo on them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from segctrl.params import ValueFields
from segctrl.plant import IdealPlant
from segctrl.validation import Interval


@dataclass(frozen=True)
class ViscousParams(ValueFields):
    """Parameters of :class:`ViscousPlant`.

    Parameters
    ----------
    friction : float
        Viscous friction coefficient c of the wheels (N s/m), in [0, 200]: a force
        -c x_dot on the base.
    """

    friction: float = 8.0

    _kind: ClassVar[str] = "viscous plant parameter"
    _constraints: ClassVar[dict[str, Interval]] = {"friction": Interval(0.0, 200.0, unit="N*s/m")}


class ViscousPlant(IdealPlant):
    """The ideal plant with a viscous friction force -c x_dot (N) on the base.

    The friction acts at the axle along the ground, where the thrust acts, so eq. (1)
    sees ``F_T - c x_dot`` instead of ``F_T``.

    Parameters
    ----------
    params : TransporterParams, optional
        The transporter (the report's defaults if omitted).
    viscous : ViscousParams, optional
        The friction (defaults if omitted).
    slope : float, optional
        Ground slope (rad).
    """

    name = "viscous"
    parameters = ViscousParams

    def __init__(self, params: Any = None, viscous: ViscousParams | None = None, *, slope: Any = None) -> None:
        super().__init__(params, slope=slope)
        self.viscous = viscous if viscous is not None else ViscousParams()

    def rhs(self, s: np.ndarray, u: np.ndarray, push: Any = 0.0) -> np.ndarray:
        """State derivative of states (n, 4), inputs (n, 2): the ideal plant's, thrust less friction."""
        u = np.array(u, dtype=float)  # a copy: the caller's input is not changed
        u[..., 0] = u[..., 0] - self.viscous.friction * s[..., 1]
        return super().rhs(s, u, push)
