r"""A drive described as builders know it: the motor terms of a ``[plant]`` table.

A hub-motor vehicle is specified by its wheel torque, torque constant, phase-current limit,
battery voltage and no-load speed, not by a thrust. Any of the keys below may be given in a
design's ``[plant]`` table (beside the slip plant's own); :func:`motor_envelope` turns them
into the slip plant's motor envelope, with these conversions (SI units; both wheels together):

* current limit: :math:`\tau_I = k_t\,I_{max}` (N m) from ``torque_constant`` :math:`k_t`
  (N m/A at the wheel) and ``phase_current_max`` :math:`I_{max}` (A);
* stall torque: ``motor_stall_torque`` :math:`= \min(\tau_{wheel}, \tau_I)`, the smaller of
  ``wheel_torque_max`` and the current limit (whichever is given);
* no-load speed at the loaded battery: the back-EMF constant equals the torque constant in SI
  units (:math:`k_e = k_t`, V s/rad), so :math:`\omega_0 = V (1 - s)/k_t` (rad/s) from
  ``battery_voltage`` :math:`V` (V) and ``battery_sag`` :math:`s` (fraction of V lost under
  load); a ``no_load_speed`` (rad/s, at the wheel, at the unloaded battery) given instead is
  scaled by the same :math:`1 - s`;
* thrust limit: :math:`F_{max} = \tau_s / R` (N) at the wheel radius R (:func:`thrust_limit`).

Example: a hoverboard-based scooter, 2 x 15 N m hub motors on 0.0825 m wheels:
``wheel_torque_max = 30.0`` gives a stall torque of 30 N m and F_max = 30 / 0.0825 = 363.6 N.

A controller that commands motor current (a firmware tune: :mod:`segctrl.controllers.refloat`)
and the export's output units (:mod:`segctrl.export.units`) use the same two conversions,
:func:`current_to_torque` (:math:`\tau = k_t I`) and :func:`torque_to_thrust`
(:math:`F = \tau / R`), with the design's ``torque_constant`` or, when it gives none,
:data:`DEFAULT_TORQUE_CONSTANT`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from segctrl.errors import ParameterError
from segctrl.validation import Interval

__all__ = ["DEFAULT_TORQUE_CONSTANT", "MOTOR_TERMS", "current_to_torque", "motor_envelope", "thrust_limit",
           "torque_to_current", "torque_to_thrust"]

_INF = math.inf
#: Torque constant k_t (N m/A at the wheel, both wheels together) of a design that gives none.
#: Source: the slip plant's default motor (:mod:`segctrl.plant.slip_params`: no-load speed
#: 45 rad/s, stall torque 50.8 N m) on a 15-cell Li-ion pack, 15 x 3.6 V = 54 V nominal; the
#: back-EMF constant equals the torque constant in SI units, so k_t = V / omega_0 =
#: 54 / 45 = 1.2 N m/A, and the default stall torque is a phase current of 50.8 / 1.2 = 42.3 A.
DEFAULT_TORQUE_CONSTANT: float = 1.2
#: The motor terms a ``[plant]`` table may give, each with its allowed range and unit.
MOTOR_TERMS: dict[str, Interval] = {
    "wheel_torque_max": Interval(0.0, _INF, closed="neither", unit="N*m"),
    "torque_constant": Interval(0.0, _INF, closed="neither", unit="N*m/A"),
    "phase_current_max": Interval(0.0, _INF, closed="neither", unit="A"),
    "battery_voltage": Interval(0.0, _INF, closed="neither", unit="V"),
    "battery_sag": Interval(0.0, 1.0, closed="left", unit="(fraction of the battery voltage)"),
    "no_load_speed": Interval(0.0, _INF, closed="neither", unit="rad/s"),
}


def motor_envelope(terms: Mapping[str, float]) -> dict[str, float]:
    """The slip plant's ``motor_stall_torque`` (N m) and ``motor_no_load_speed`` (rad/s) from motor terms.

    Only the quantities the terms determine are returned (a torque needs ``wheel_torque_max`` or
    ``torque_constant`` with ``phase_current_max``; a speed needs ``battery_voltage`` with
    ``torque_constant``, or ``no_load_speed``).

    Raises
    ------
    ParameterError
        For a value out of range, or a term that needs its partner (``phase_current_max``
        without ``torque_constant``, ``battery_voltage`` without it), naming both.
    """
    t = {k: float(MOTOR_TERMS[k].check(k, v)) for k, v in terms.items()}
    out: dict[str, float] = {}
    limits = []
    if "wheel_torque_max" in t:
        limits.append(t["wheel_torque_max"])
    for needs in ("phase_current_max", "battery_voltage"):
        if needs in t and "torque_constant" not in t:
            raise ParameterError(f"{needs} = {t[needs]!r}: needs torque_constant (N*m/A) beside it")
    if "phase_current_max" in t:
        limits.append(t["torque_constant"] * t["phase_current_max"])
    if limits:
        out["motor_stall_torque"] = min(limits)
    keep = 1.0 - t.get("battery_sag", 0.0)
    if "battery_voltage" in t and "no_load_speed" in t:
        raise ParameterError(f"no_load_speed = {t['no_load_speed']!r} and battery_voltage = "
                             f"{t['battery_voltage']!r}: give one (the voltage sets the no-load speed)")
    if "battery_voltage" in t:
        out["motor_no_load_speed"] = t["battery_voltage"] * keep / t["torque_constant"]
    elif "no_load_speed" in t:
        out["motor_no_load_speed"] = t["no_load_speed"] * keep
    return out


def thrust_limit(stall_torque: float, wheel_radius: float) -> float:
    """Thrust limit F_max = stall torque / wheel radius (N, from N m and m)."""
    return torque_to_thrust(stall_torque, wheel_radius)


def current_to_torque(current: float, torque_constant: float = DEFAULT_TORQUE_CONSTANT) -> float:
    """Wheel torque tau = k_t I (N m, both wheels) from the phase current I (A) and k_t (N m/A)."""
    return float(torque_constant) * float(current)


def torque_to_current(torque: float, torque_constant: float = DEFAULT_TORQUE_CONSTANT) -> float:
    """Phase current I = tau / k_t (A) from the wheel torque tau (N m) and k_t (N m/A)."""
    return float(torque) / float(torque_constant)


def torque_to_thrust(torque: float, wheel_radius: float) -> float:
    """Thrust F = tau / R (N) from the wheel torque tau (N m) at the wheel radius R (m)."""
    return float(torque) / float(wheel_radius)
