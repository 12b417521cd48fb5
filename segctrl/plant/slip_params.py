"""Tire, ground and motor parameters of the slip plant, as a frozen, validated value.

==========================  =========  ===========  ==============================================
field                       unit       default      meaning
==========================  =========  ===========  ==============================================
``friction_static``         --         1.0          peak (static) tire-ground friction coefficient
``friction_kinetic``        --         0.8          sliding (kinetic) friction coefficient
``rolling_resistance``      --         0.01         rolling-resistance coefficient c_rr (report 3.6)
``motor_stall_torque``      N m        50.8         motor torque limit at standstill (both wheels)
``motor_no_load_speed``     rad/s      45.0         wheel speed where the motor torque reaches 0
``slope``                   rad        0.0          ground slope, uphill positive
``regularization_speed``    m/s        0.005        slip speed over which friction builds up
``stribeck_speed``          m/s        0.05         slip speed over which mu falls from static
                                                    to kinetic
==========================  =========  ===========  ==============================================

Reasoning for the defaults
--------------------------
* Friction: rubber on dry concrete, the textbook values mu_s = 1.0, mu_k = 0.8
  (e.g. Serway & Jewett, *Physics for Scientists and Engineers*, table of
  coefficients of friction). The report's SimulationX runs used a sliding
  coefficient of 0.05 and then 0.1 -- an icy surface; set them with ``--set``.
* Rolling resistance 0.01: the report's section 3.6 value (mu_R = 0.01).
* Motor: the engine's thrust limit is F_max = 400 N (``InputLimits.thrust_max``);
  the thrust maps to wheel torque as tau = F_T R, so a stall torque of
  400 N x 0.127 m = 50.8 N m lets the motor deliver the full F_max at standstill.
  The no-load speed 45 rad/s is a wheel surface speed of 45 x 0.127 = 5.7 m/s
  (20.6 km/h); with the rolling resistance of the default 86.5 kg vehicle
  (0.01 x 848.6 N x 0.127 m = 1.08 N m) the motor's steady top speed on level
  ground is 45 x (1 - 1.08/50.8) = 44.0 rad/s = 5.59 m/s = 20.1 km/h, the
  Ninebot S Max's "about 20 km/h". The peak mechanical power of this linear
  torque-speed line is tau_s omega_0 / 4 = 0.57 kW.
* ``motor_stall_torque = inf`` (or ``motor_no_load_speed = inf``) removes that
  limit; with both infinite and very high friction the slip plant reduces to the
  report's ideal plant.
* Regularization: friction mu(v) N tanh(v / v_reg) reaches 99.99 % of mu N at a
  slip of 5 v_reg = 2.5 cm/s; a rolling tire creeps by a few percent of its
  speed, so a rolling wheel's 0-0.5 cm/s micro-slip at the default is below
  what a wheel encoder against ground truth could resolve. The plant stays
  accurate however small v_reg is, because its integrator treats the friction
  implicitly (see :mod:`segctrl.plant.slip`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from segctrl.errors import ParameterError
from segctrl.params import BatchFields, ValueFields
from segctrl.validation import Interval, check_known

__all__ = ["SLIP_CONSTRAINTS", "SLIP_PARAMETER_DOCS", "BatchSlipParams", "SlipParams"]

#: Per-field documentation: (unit, description).
SLIP_PARAMETER_DOCS: dict[str, tuple[str, str]] = {
    "friction_static": ("-", "static (peak) tire-ground friction coefficient"),
    "friction_kinetic": ("-", "kinetic (sliding) friction coefficient, <= friction_static"),
    "rolling_resistance": ("-", "rolling-resistance coefficient c_rr"),
    "motor_stall_torque": ("N*m", "motor torque limit at standstill, both wheels (inf: none)"),
    "motor_no_load_speed": ("rad/s", "wheel speed at which motor torque reaches 0 (inf: none)"),
    "slope": ("rad", "ground slope, uphill positive, |slope| < pi/4"),
    "regularization_speed": ("m/s", "slip speed over which friction builds up (tanh width)"),
    "stribeck_speed": ("m/s", "slip speed over which mu falls from static to kinetic"),
}

#: Largest friction coefficient accepted: beyond it the slip plant's mass matrix
#: with the friction-normal-force coupling can become singular for light bases.
FRICTION_MAX = 1.5

_INF = math.inf
#: The allowed range of each field (friction_kinetic is also <= friction_static).
SLIP_CONSTRAINTS: dict[str, Interval] = {
    "friction_static": Interval(0.0, FRICTION_MAX, closed="right"),
    "friction_kinetic": Interval(0.0, FRICTION_MAX, closed="right"),
    "rolling_resistance": Interval(0.0, 0.5, closed="left"),
    "motor_stall_torque": Interval(0.0, _INF, closed="neither", finite=False, unit="N*m"),
    "motor_no_load_speed": Interval(0.0, _INF, closed="neither", finite=False, unit="rad/s"),
    "slope": Interval(-math.pi / 4, math.pi / 4, closed="neither", unit="rad", low_text="-pi/4", high_text="pi/4"),
    "regularization_speed": Interval(0.0, _INF, closed="neither", unit="m/s"),
    "stribeck_speed": Interval(0.0, _INF, closed="neither", unit="m/s"),
}


@dataclass(frozen=True, slots=True)
class SlipParams(ValueFields):
    """Tire-ground contact and motor parameters of :class:`~segctrl.plant.slip.SlipPlant`.

    Parameters
    ----------
    friction_static : float
        Static friction coefficient mu_s, in (0, 1.5].
    friction_kinetic : float
        Kinetic friction coefficient mu_k, in (0, friction_static].
    rolling_resistance : float
        Rolling-resistance coefficient c_rr, in [0, 0.5).
    motor_stall_torque : float
        Motor torque at standstill, both wheels together (N m), > 0; ``inf`` for none.
    motor_no_load_speed : float
        Wheel speed at which the available motor torque falls to 0 (rad/s), > 0;
        ``inf`` for none (a pure torque limit).
    slope : float
        Ground slope (rad), uphill positive, ``|slope| < pi/4``.
    regularization_speed : float
        Width v_reg of the tanh regularization of the Coulomb law (m/s), > 0.
    stribeck_speed : float
        Speed v_st of the static-to-kinetic decay (m/s), > 0.

    Raises
    ------
    ParameterError
        Naming the field, its value and the allowed range.
    """

    _kind = "slip parameter"

    friction_static: float = 1.0
    friction_kinetic: float = 0.8
    rolling_resistance: float = 0.01
    motor_stall_torque: float = 50.8
    motor_no_load_speed: float = 45.0
    slope: float = 0.0
    regularization_speed: float = 0.005
    stribeck_speed: float = 0.05

    _constraints = SLIP_CONSTRAINTS

    def _check_relations(self) -> None:
        """The constraint between fields: sliding friction does not exceed static friction."""
        if self.friction_kinetic > self.friction_static:
            raise ParameterError(
                f"friction_kinetic = {self.friction_kinetic!r}: must be <= friction_static = "
                f"{self.friction_static!r} (sliding friction does not exceed static friction)")

    @property
    def motor_limited(self) -> bool:
        """True if the torque-speed limit is active (finite stall torque)."""
        return math.isfinite(self.motor_stall_torque)


class BatchSlipParams(BatchFields):
    """Slip parameters of a batch, each field an array of shape (n,) (or a scalar).

    Built with :meth:`stack` or :meth:`broadcast`; the slip plant's fast path
    broadcasts over it as over a scalar :class:`SlipParams`.
    """

    __slots__ = tuple(SLIP_PARAMETER_DOCS)
    _item = SlipParams

    def __init__(self, **arrays: Any) -> None:
        import numpy as np

        self._check_names(arrays)
        for name, value in arrays.items():
            object.__setattr__(self, name, np.asarray(value, dtype=float))
        # validate row by row (a few microseconds each; batches are thousands at most)
        for i in range(len(self)):
            self[i]

    @classmethod
    def broadcast(cls, base: SlipParams, **arrays: Any) -> BatchSlipParams:
        """``base`` with some fields replaced by arrays (validated)."""
        values: dict[str, Any] = base.to_dict()
        check_known(arrays, values, what="slip parameter")
        values.update(arrays)
        return cls(**values)

    def __len__(self) -> int:
        import numpy as np

        return int(max(np.size(getattr(self, n)) for n in SLIP_PARAMETER_DOCS))

    def __getitem__(self, i: int) -> SlipParams:
        import numpy as np

        return SlipParams(**{n: float(np.broadcast_to(getattr(self, n), (len(self),))[i])
                             for n in SLIP_PARAMETER_DOCS})

    @property
    def motor_limited(self) -> bool:
        """True if any run has a finite stall torque."""
        import numpy as np

        return bool(np.any(np.isfinite(self.motor_stall_torque)))

