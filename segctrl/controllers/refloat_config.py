r"""A Refloat firmware tune as the VESC package saves it: the ``<RefloatConfig>`` XML file.

The Refloat package for VESC (the successor of the Float package; github.com/lukash/refloat)
stores its settings as one XML element per setting under a ``<RefloatConfig>`` root
(``<FloatConfig>`` for the Float package, whose tunes are compatible)::

    <RefloatConfig>
        <kp>20</kp>
        <ki>0.005</ki>
        ...
    </RefloatConfig>

:func:`read_tune` reads such a file into a :class:`RefloatTune`. Names, units and allowed
ranges are the package's own (its ``settings.xml``, release 1.2, the last with a ``hertz``
loop rate and a balance law in motor current):

=========================  =========  ==========  ==========================================
element                    unit       range       meaning
=========================  =========  ==========  ==========================================
``kp``                     A/deg      0 .. 40     Angle P: current per degree of pitch error
``ki``                     A/deg      0 .. 0.5    Angle I: current added per loop per degree
``kp2``                    A/(deg/s)  0 .. 3      Rate P: current per deg/s of pitch rate
``ki_limit``               A          0 .. 500    I term limit (0: none)
``hertz``                  Hz         50 .. 4000  the balance loop's rate
``booster_angle``          deg        0 .. 15     booster start angle (accelerating)
``booster_ramp``           deg        1 .. 10     booster ramp-up width
``booster_current``        A          0 .. 100    booster current (0: off)
``brkbooster_angle``       deg        0 .. 15     the same, braking
``brkbooster_ramp``        deg        1 .. 10
``brkbooster_current``     A          0 .. 100
``tiltback_duty``          --         0 .. 1      duty cycle that starts the pushback
``tiltback_duty_angle``    deg        0 .. 30     pushback angle (duty and speed pushback)
``tiltback_duty_speed``    deg/s      0 .. 30     rate of the pushback
``tiltback_speed``         km/h       0 .. 100    speed that starts the pushback (0: off)
``tiltback_return_speed``  deg/s      0 .. 10     rate of the return to level
=========================  =========  ==========  ==========================================

Every other setting of the package (:data:`KNOWN_SETTINGS`: ATR, torque tilt, turn tilt,
brake tilt, the Mahony filter, the braking scales ``kp_brake`` / ``kp2_brake``, voltage and
temperature pushback, start-up, faults, lights, haptics, BMS) is read, not modelled, and listed
in :attr:`RefloatTune.ignored`; an element the package does not have is refused.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from segctrl.errors import ParameterError
from segctrl.validation import Interval

__all__ = ["KNOWN_SETTINGS", "MODELLED", "NO_BALANCE_EFFECT", "ROOTS", "RefloatTune", "read_tune"]

#: The root elements accepted: Refloat's, and the Float package's (Refloat reads Float 1.3 tunes).
ROOTS: tuple[str, ...] = ("RefloatConfig", "FloatConfig")

#: The modelled settings: allowed range and unit (the package's settings.xml, release 1.2).
MODELLED: dict[str, Interval] = {
    "kp": Interval(0.0, 40.0, unit="A/deg"),
    "ki": Interval(0.0, 0.5, unit="A/deg per loop"),
    "kp2": Interval(0.0, 3.0, unit="A/(deg/s)"),
    "ki_limit": Interval(0.0, 500.0, unit="A"),
    "hertz": Interval(50.0, 4000.0, unit="Hz"),
    "booster_angle": Interval(0.0, 15.0, unit="deg"),
    "booster_ramp": Interval(1.0, 10.0, unit="deg"),
    "booster_current": Interval(0.0, 100.0, unit="A"),
    "brkbooster_angle": Interval(0.0, 15.0, unit="deg"),
    "brkbooster_ramp": Interval(1.0, 10.0, unit="deg"),
    "brkbooster_current": Interval(0.0, 100.0, unit="A"),
    "tiltback_duty": Interval(0.0, 1.0, unit="(duty cycle, 1 = 100 %)"),
    "tiltback_duty_angle": Interval(0.0, 30.0, unit="deg"),
    "tiltback_duty_speed": Interval(0.0, 30.0, unit="deg/s"),
    "tiltback_speed": Interval(0.0, 100.0, unit="km/h"),
    "tiltback_return_speed": Interval(0.0, 10.0, unit="deg/s"),
}

#: Every other setting of the package (releases 1.2 and 1.3), read but not modelled.
_NOT_MODELLED = """
mahony_kp mahony_kp_roll kp_brake kp2_brake fault_pitch fault_roll fault_adc1 fault_adc2 is_footbeep_enabled
fault_delay_pitch fault_delay_roll fault_delay_switch_half fault_delay_switch_full fault_adc_half_erpm
fault_is_dual_switch fault_moving_fault_disabled enable_quickstop fault_darkride_enabled fault_reversestop_enabled
is_dutybeep_enabled tiltback_hv_angle tiltback_hv_speed tiltback_hv tiltback_lv_angle tiltback_lv_speed tiltback_lv
persistent_fatal_error tiltback_constant tiltback_constant_erpm tiltback_variable tiltback_variable_max
tiltback_variable_erpm noseangling_speed inputtilt_remote_type inputtilt_angle_limit inputtilt_speed
inputtilt_invert_throttle inputtilt_deadband remote_throttle_current_max remote_throttle_grace_period
startup_pitch_tolerance startup_roll_tolerance startup_speed startup_click_current startup_simplestart_enabled
startup_pushstart_enabled startup_dirtylandings_enabled parking_brake_mode brake_current torquetilt_start_current
torquetilt_angle_limit torquetilt_on_speed torquetilt_off_speed torquetilt_strength torquetilt_strength_regen
turntilt_strength turntilt_angle_limit turntilt_start_angle turntilt_start_erpm turntilt_speed turntilt_erpm_boost
turntilt_erpm_boost_end turntilt_yaw_aggregate atr_strength_up atr_strength_down atr_threshold_up
atr_threshold_down atr_speed_boost atr_angle_limit atr_on_speed atr_off_speed atr_response_boost
atr_transition_boost atr_filter atr_amps_accel_ratio atr_amps_decel_ratio braketilt_strength braketilt_lingering
atr.filter.off_speed_limit atr.filter.off_speed_time_constant atr.filter.on_speed_limit
atr.filter.on_speed_time_constant atr.filter.time_constant atr.transition_boost
torque_tilt.filter.off_speed_limit torque_tilt.filter.off_speed_time_constant torque_tilt.filter.on_speed_limit
torque_tilt.filter.on_speed_time_constant torque_tilt.filter.time_constant turn_tilt.filter.time_constant
remote.filter.time_constant remote.max_move_speed hardware.swap_footpad_adcs
is_beeper_enabled disabled meta.is_default
"""
#: Prefixes of settings that do not act on the balance law (lights, haptics, the battery monitor,
#: hardware wiring, metadata): read, not modelled, counted rather than listed in the warning.
NO_BALANCE_EFFECT: tuple[str, ...] = ("leds.", "hardware.leds.", "haptic.", "bms.", "meta.")

#: Every setting name of the package (modelled or not).
KNOWN_SETTINGS: frozenset[str] = frozenset((*MODELLED, *_NOT_MODELLED.split()))


def _known(name: str) -> bool:
    return name in KNOWN_SETTINGS or name.startswith(NO_BALANCE_EFFECT)


@dataclass(frozen=True)
class RefloatTune:
    """The modelled settings of a Refloat tune (units and ranges in the module docstring).

    Defaults are the package's (release 1.2). ``ignored`` lists the settings the file gave that
    are not modelled and act on balance; ``ignored_other`` counts those that do not (lights,
    haptics, BMS, hardware, metadata).
    """

    kp: float = 20.0
    ki: float = 0.005
    kp2: float = 0.6
    ki_limit: float = 30.0
    hertz: float = 832.0
    booster_angle: float = 8.0
    booster_ramp: float = 4.0
    booster_current: float = 0.0
    brkbooster_angle: float = 8.0
    brkbooster_ramp: float = 4.0
    brkbooster_current: float = 0.0
    tiltback_duty: float = 0.8
    tiltback_duty_angle: float = 5.0
    tiltback_duty_speed: float = 3.0
    tiltback_speed: float = 0.0
    tiltback_return_speed: float = 1.0
    ignored: tuple[str, ...] = ()
    ignored_other: int = 0
    source: str = "Refloat's defaults"

    def __post_init__(self) -> None:
        for name, constraint in MODELLED.items():
            object.__setattr__(self, name, float(constraint.check(f"{self.source}: <{name}>", getattr(self, name))))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the modelled settings, the ignored ones, the source."""
        out: dict[str, Any] = {name: getattr(self, name) for name in MODELLED}
        out.update(ignored=list(self.ignored), ignored_other=self.ignored_other, source=self.source)
        return out

    def warning(self) -> str | None:
        """One line naming the ignored settings, or None when the file gave none."""
        if not self.ignored and not self.ignored_other:
            return None
        parts = []
        if self.ignored:
            parts.append(", ".join(self.ignored))
        if self.ignored_other:
            parts.append(f"{self.ignored_other} setting(s) of lights, haptics, BMS, hardware or metadata")
        return (f"{self.source}: not modelled (ignored): {'; '.join(parts)}; modelled: the PID on pitch (kp, ki, "
                "ki_limit), the pitch-rate term (kp2), the booster, duty and speed pushback, at the loop rate hertz")


def _value(name: str, text: str | None, source: str) -> float:
    raw = (text or "").strip()
    try:
        value = float(raw)
    except ValueError:
        raise ParameterError(f"{source}: <{name}> = {raw!r}: expected a number; allowed: "
                             f"{MODELLED[name].describe() if name in MODELLED else 'a number'}") from None
    if not math.isfinite(value):
        raise ParameterError(f"{source}: <{name}> = {raw!r}: must be finite")
    return value


def read_tune(path: str | Path) -> RefloatTune:
    """The modelled settings of a Refloat (or Float) XML tune file.

    Raises
    ------
    ParameterError
        A file that cannot be read or is not XML, a root other than :data:`ROOTS`, an element
        the package does not have, a value that is not a number or out of its range (each
        naming the element, its value and the allowed range).
    """
    p = Path(path)
    source = str(p)
    try:
        root = ET.parse(p).getroot()
    except OSError as exc:
        raise ParameterError(f"config = {source!r}: cannot read the firmware file ({exc.strerror or exc})") from None
    except ET.ParseError as exc:
        raise ParameterError(f"config = {source!r}: not an XML file ({exc}); expected a <RefloatConfig> tune "
                             "saved by the Refloat package") from None
    if root.tag not in ROOTS:
        raise ParameterError(f"config = {source!r}: root element <{root.tag}>; expected one of "
                             f"{', '.join(f'<{r}>' for r in ROOTS)}")
    values: dict[str, float] = {}
    ignored: list[str] = []
    other = 0
    for el in root:
        name = str(el.tag)
        if name in values or name in ignored:
            raise ParameterError(f"{source}: <{name}> given twice")
        if name in MODELLED:
            values[name] = _value(name, el.text, source)
        elif _known(name):
            if name.startswith(NO_BALANCE_EFFECT):
                other += 1
            else:
                ignored.append(name)
        else:
            close = [k for k in sorted(MODELLED) if k.startswith(name[:3])][:3]
            hint = f" (did you mean {', '.join(f'<{k}>' for k in close)}?)" if close else ""
            raise ParameterError(f"{source}: unknown element <{name}>{hint}: not a Refloat setting; modelled: "
                                 f"{', '.join(MODELLED)}")
    return RefloatTune(**values, ignored=tuple(ignored), ignored_other=other, source=source)

