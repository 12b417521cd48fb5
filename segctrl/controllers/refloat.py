r"""A real firmware tune in the loop: the Refloat balance law, run at its own loop rate.

``[controller] type = "refloat"`` with ``config = "PATH.xml"`` (relative to the design file)
reads a tune saved by the Refloat package for VESC (:mod:`segctrl.controllers.refloat_config`)
and runs the package's balance law (release 1.2, the last with a ``hertz`` setting and the law
in motor current) every ``1 / hertz`` seconds.

The law, per loop (pitch :math:`p` in degrees, nose up positive, as the firmware's; in segctrl's
frame :math:`p = -\theta`, so nose down is the rider falling forward)
------------------------------------------------------------------------------------------

* setpoint :math:`s` (deg): 0, or the pushback angle ``tiltback_duty_angle`` (nose up in the
  direction of travel) while the duty cycle exceeds ``tiltback_duty`` or the speed exceeds
  ``tiltback_speed`` (km/h, 0: off); it moves toward its target at ``tiltback_duty_speed``
  (deg/s) and back at ``tiltback_return_speed`` (deg/s);
* error :math:`e = s - p`; integral :math:`i \leftarrow i + k_i e`, clamped to
  :math:`\pm` ``ki_limit`` (A; 0: none); rate term :math:`-k_{p2}\,\dot p`;
* booster: beyond ``booster_angle`` of :math:`|e|` (``brkbooster_*`` while braking, i.e. the
  current opposing the motion) a current ramping to ``booster_current`` over ``booster_ramp``
  degrees, smoothed by :math:`b \leftarrow 0.99 b + 0.01 b_{new}` each loop;
* current :math:`I_{new} = k_p e + i + k_{p2}(-\dot p) + b`, clamped to the motor's current limit,
  then smoothed: :math:`I \leftarrow 0.8 I + 0.2 I_{new}` each loop (the firmware's filter).

The motor turns the current into thrust through the drive's conversions
(:mod:`segctrl.plant.motor`, the one implementation of each): wheel torque
:math:`\tau = k_t I` (``torque_constant``, N m/A at the wheel, both wheels; the ``[plant]``
table's, else :data:`~segctrl.plant.motor.DEFAULT_TORQUE_CONSTANT` = 1.2 N m/A, its source
stated there), thrust :math:`F_T = \tau / R`; the slip plant then limits the torque by its
torque-speed line. The duty cycle the pushback watches is that line's own fraction of the
battery voltage: :math:`d = |\omega| / \omega_0 + |\tau| / \tau_s` (back-EMF plus the resistive
drop, which is what makes the torque available fall to zero at :math:`\omega_0`), 1 where the
motor has nothing left. The current limit is the VESC motor configuration's (not in the tune):
the ``[plant]`` table's ``phase_current_max``, else the controller's ``thrust_max`` R / k_t.

Modelled and ignored
--------------------
Modelled: ``kp``, ``ki``, ``kp2``, ``ki_limit``, ``hertz``, the booster (``booster_*``,
``brkbooster_*``; its stiffening above 3000 ERPM is not), duty and speed pushback
(``tiltback_duty``, ``tiltback_duty_angle``, ``tiltback_duty_speed``, ``tiltback_speed``,
``tiltback_return_speed``). Ignored, and named in a warning when the file gives them: ATR, torque
tilt, turn tilt, brake tilt, constant and variable tiltback, the braking scales ``kp_brake`` /
``kp2_brake``, the Mahony filter (segctrl's pitch is measured, not fused), voltage and temperature
pushback, start-up and soft-start, faults, remote tilt; lights, haptics and BMS settings are
counted. Balance pitch and true pitch are one angle here.

What it does not do: follow a speed command. The firmware holds the board's pitch; the rider
leans to ride (the rider model, a ``[rider]`` table). :attr:`tracks_speed` is False, and
``segctrl envelope`` gives its thrust balance (headroom, nosedive speed) with ``--no-push``.

Its linear local law (:meth:`Refloat.local_linear_form`; near upright, nothing saturated, no
pushback or booster) is the PI on pitch plus the rate term and the 0.8/0.2 filter, at the loop
rate: ``segctrl design`` reports that loop's margins (:meth:`Refloat.design_extras`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis import input_loop, loop_margins
from segctrl.controllers.base import Controller, DiscreteLinearForm, InputLimits
from segctrl.controllers.common import as_limits, check_declared, check_dt, loop_poles, plant_model
from segctrl.controllers.refloat_batch import OUTPUT_KEEP, RefloatPolicy
from segctrl.controllers.refloat_config import RefloatTune, read_tune
from segctrl.controllers.settings import parse_settings
from segctrl.errors import ControllerError, ParameterError
from segctrl.params import TransporterParams
from segctrl.plant.motor import DEFAULT_TORQUE_CONSTANT, current_to_torque, torque_to_current, torque_to_thrust
from segctrl.plant.slip_params import SlipParams
from segctrl.validation import Interval

__all__ = ["PLANT_STEP", "Refloat", "check_loop_rate"]

#: The plant's integration step (s) of the closed-loop engine (``substep``, 1 ms): a loop period
#: must be a whole multiple of it.
PLANT_STEP: float = 1e-3
_DEG = 180.0 / math.pi


def check_loop_rate(hertz: float, source: str = "config", step: float = PLANT_STEP) -> float:
    """The loop period 1 / hertz (s), refused when it is not a whole multiple of the plant step.

    Raises
    ------
    ParameterError
        Naming the ``<hertz>`` element, its value and the rates that work.
    """
    dt = 1.0 / float(hertz)
    n = round(dt / step)
    if n < 1 or abs(n * step - dt) > 1e-9 * dt:
        ok = ", ".join(f"{1.0 / (k * step):g}" for k in (1, 2, 4, 5, 8, 10, 20))
        raise ParameterError(f"{source}: <hertz> = {hertz:g} Hz: its loop period {1e3 * dt:.4g} ms is not a whole "
                             f"multiple of the plant's {1e3 * step:g} ms integration step; allowed: a rate whose "
                             f"period is (e.g. {ok} Hz)")
    return dt


class Refloat(Controller):
    """The Refloat firmware's balance law on the thrust, from a saved tune (module docstring).

    Parameters
    ----------
    plant : TransporterParams, LinearModel or None
        Plant to design for (its wheel radius converts torque to thrust; the linear model gives
        the local loop's margins).
    config : str, optional
        Path of the Refloat XML tune (absolute, or as given; a design file's is resolved beside
        it); None: the package's defaults at 1000 Hz (its default 832 Hz is not a multiple of the
        1 ms plant step).
    torque_constant : float, optional
        Motor torque constant k_t (N m/A at the wheel, both wheels); default the design's
        ``[plant]`` value, else 1.2 N m/A (:data:`segctrl.plant.motor.DEFAULT_TORQUE_CONSTANT`).
    current_max : float, optional
        Motor current limit (A; the VESC motor configuration's); default the ``[plant]``
        ``phase_current_max``, else ``thrust_max`` R / k_t.
    motor_stall_torque : float, optional
        Stall torque tau_s (N m) of the duty-cycle estimate; default the design's slip plant's.
    motor_no_load_speed : float, optional
        No-load wheel speed omega_0 (rad/s) of the duty-cycle estimate; default the slip plant's.
    dt : float, optional
        Must be 1 / hertz if given (the tune sets the loop rate).
    limits : InputLimits or dict, optional
        Actuator limits; the thrust limit the engine applies.
    """

    name = "refloat"
    tracks_speed = False
    ridden = True
    speed_note = ("the firmware holds the board's pitch and follows no speed command: the rider leans to ride "
                  "(a [rider] table)")
    SETTINGS: ClassVar[dict[str, tuple[str, str]]] = {
        "config": ("str", "the Refloat XML tune (path relative to the design file)"),
        "torque_constant": ("number", "motor torque constant (N m/A at the wheel; default the [plant] table's, "
                                      "else 1.2)"),
        "current_max": ("number", "motor current limit (A; default [plant] phase_current_max, else "
                                  "thrust_max R / k_t)"),
        "motor_stall_torque": ("number", "stall torque of the duty-cycle estimate (N m; default the slip plant's)"),
        "motor_no_load_speed": ("number", "no-load speed of the duty-cycle estimate (rad/s; default the slip "
                                          "plant's)"),
    }
    CONSTRAINTS: ClassVar[dict[str, Any]] = {
        "torque_constant": Interval(0.0, math.inf, closed="neither", unit="N*m/A"),
        "current_max": Interval(0.0, math.inf, closed="neither", unit="A"),
        "motor_stall_torque": Interval(0.0, math.inf, closed="neither", finite=False, unit="N*m"),
        "motor_no_load_speed": Interval(0.0, math.inf, closed="neither", finite=False, unit="rad/s"),
    }

    def __init__(self, plant: Any = None, *, config: str | None = None, torque_constant: float | None = None,
                 current_max: float | None = None, motor_stall_torque: float | None = None,
                 motor_no_load_speed: float | None = None, dt: float | None = None,
                 limits: InputLimits | dict[str, float] | None = None) -> None:
        self.plant, self.config = plant, config
        self.torque_constant, self.current_max = torque_constant, current_max
        self.motor_stall_torque, self.motor_no_load_speed = motor_stall_torque, motor_no_load_speed
        self.limits = limits
        self.limits_ = as_limits(limits)
        try:
            tune = RefloatTune(hertz=1000.0, source="Refloat's defaults") if config is None else read_tune(config)
            loop_dt = check_loop_rate(tune.hertz, tune.source)
        except ParameterError as exc:
            raise ControllerError(str(exc)) from None
        if dt is not None and abs(check_dt(dt) - loop_dt) > 1e-12:
            raise ControllerError(f"dt = {dt!r} s: the tune's loop rate sets it (<hertz> = {tune.hertz:g} Hz: "
                                  f"dt = {loop_dt:g} s); leave dt out")
        self.dt = loop_dt
        self.tune_ = tune
        model, params = plant_model(plant)
        self.plant_ = model
        p = params if isinstance(params, TransporterParams) else TransporterParams()
        self.wheel_radius_ = float(p.wheel_radius)
        slip = SlipParams()
        self.k_t_ = float(check_declared(self, "torque_constant", torque_constant)
                          if torque_constant is not None else DEFAULT_TORQUE_CONSTANT)
        self.tau_s_ = float(check_declared(self, "motor_stall_torque", motor_stall_torque)
                            if motor_stall_torque is not None else slip.motor_stall_torque)
        self.omega_0_ = float(check_declared(self, "motor_no_load_speed", motor_no_load_speed)
                              if motor_no_load_speed is not None else slip.motor_no_load_speed)
        thrust_current = torque_to_current(self.limits_.thrust_max * self.wheel_radius_, self.k_t_)
        self.current_max_ = (float(check_declared(self, "current_max", current_max))
                             if current_max is not None else thrust_current)
        self.thrust_per_amp_ = torque_to_thrust(current_to_torque(1.0, self.k_t_), self.wheel_radius_)  # N/A
        self.local_form_ = self._local_form()
        disc = model.discretize(self.dt)
        self.poles_, self.pitch_poles_, self.unregulated_ = loop_poles(disc, self.local_form_)
        self.stable_ = bool(np.max(np.abs(self.pitch_poles_)) < 1)
        self.reset()

    # ------------------------------------------------------------------ design file
    @classmethod
    def settings_from_table(cls, table: dict[str, Any], ctx: Any) -> dict[str, Any]:
        """The table's settings, ``config`` resolved beside the design file and read (errors name the element)."""
        out = parse_settings(cls.SETTINGS, table, ctx, cls.CONSTRAINTS)
        if "config" in out:
            path = Path(out["config"])
            if not path.is_absolute() and ctx.source and not ctx.source.startswith("<"):
                path = Path(ctx.source).resolve().parent / path
            out["config"] = str(path)
            tune = read_tune(path)  # checked here: one line naming the element, before any work
            check_loop_rate(tune.hertz, tune.source)
        return out

    # ------------------------------------------------------------------ the law
    def reset(self) -> None:
        self._policy = RefloatPolicy(self)  # the one implementation of the law (n runs; here one)

    def duty(self, speed: float, current: float) -> float:
        """The duty cycle of the torque-speed line: |omega| / omega_0 + |tau| / tau_s (speed m/s, current A)."""
        return float(self._policy.duty(np.array([float(speed)]), np.array([float(current)]))[0])

    def step(self, y: NDArray[np.float64], t: float, r: float = 0.0) -> NDArray[np.float64]:
        w = np.concatenate((np.asarray(y, dtype=float).reshape(4), [float(r)]))[None, :]
        return self._policy.command(w, t)[0]

    def batch_policy(self) -> RefloatPolicy:
        """The law on a chunk of runs at once (:class:`~segctrl.controllers.refloat_batch.RefloatPolicy`)."""
        return RefloatPolicy(self)

    # ------------------------------------------------------------------ protocol
    def actuators(self) -> tuple[str, ...]:
        return ("F_T",)

    def _local_form(self) -> DiscreteLinearForm:
        """The law near upright (nothing clamped, no pushback, no booster) as a DiscreteLinearForm.

        States [i_{k-1} (A), I_{k-1} (A)] (the integral only when ki > 0); input theta, theta_dot:
        with e = c theta, c = 180/pi, ``i_k = i_{k-1} + ki e``, ``I_k = 0.8 I_{k-1} + 0.2 (kp e + i_k +
        kp2 c theta_dot)``, F_T = g I_k, g = k_t / R.
        """
        t, c, g, a = self.tune_, _DEG, self.thrust_per_amp_, 1.0 - OUTPUT_KEEP
        k_th, k_rate = a * (t.kp + t.ki) * c, a * t.kp2 * c
        if t.ki > 0:
            Ac = np.array([[1.0, 0.0], [a, OUTPUT_KEEP]])
            Bc = np.zeros((2, 5))
            Bc[0, 2], Bc[1, 2], Bc[1, 3] = t.ki * c, k_th, k_rate
            Cc = np.array([[a * g, OUTPUT_KEEP * g], [0.0, 0.0]])
        else:
            Ac = np.array([[OUTPUT_KEEP]])
            Bc = np.zeros((1, 5))
            Bc[0, 2], Bc[0, 3] = k_th, k_rate
            Cc = np.array([[OUTPUT_KEEP * g], [0.0]])
        Dc = np.zeros((2, 5))
        Dc[0, 2], Dc[0, 3] = k_th * g, k_rate * g
        return DiscreteLinearForm(Ac, Bc, Cc, Dc, np.zeros(2), self.dt,
                                  meta={"controller": self.name, "drives": "F_T", "law": "local (near upright)"})

    def local_linear_form(self) -> DiscreteLinearForm:
        return self.local_form_

    def design_extras(self, *, closed_loop: Any = None) -> dict[str, Any]:
        """The local loop's poles and margins (at the loop rate), the tune, the conversions, the warning."""
        m = loop_margins(input_loop(self.plant_, self.local_form_, "F_T"), discrete_dt=self.dt).judged_dict()
        warning = self.tune_.warning()
        return {"local_law": "the PI on pitch, the rate term and the output filter at the loop rate, near upright",
                "local_margins": m, "local_pitch_poles": [{"re": float(z.real), "im": float(z.imag)}
                                                          for z in self.pitch_poles_],
                "local_stable": self.stable_, "tune": self.tune_.to_dict(), "conversions": self.conversions(),
                "warnings": [] if warning is None else [warning]}

    def conversions(self) -> dict[str, Any]:
        """The stated conversions from current to thrust, and the current limit."""
        return {"torque_constant_Nm_per_A": self.k_t_, "wheel_radius_m": self.wheel_radius_,
                "thrust_per_amp_N": self.thrust_per_amp_, "current_max_A": self.current_max_,
                "thrust_at_current_max_N": self.thrust_per_amp_ * self.current_max_,
                "formula": "tau = k_t I (N m), F_T = tau / R (N)",
                "duty": "|omega| / omega_0 + |tau| / tau_s", "motor_stall_torque_Nm": self.tau_s_,
                "motor_no_load_speed_rad_s": self.omega_0_}

    def summary(self) -> dict[str, Any]:
        t = self.tune_
        return {"controller": self.name, "dt": self.dt,
                "gains": {"kp_A_per_deg": t.kp, "ki_A_per_deg_per_loop": t.ki, "kp2_A_per_deg_s": t.kp2,
                          "ki_limit_A": t.ki_limit, "hertz": t.hertz},
                "tune": t.source, "ignored": list(t.ignored), "conversions": self.conversions(),
                "can": "balance the rider on the thrust, with the firmware's pushback",
                "cannot": "follow a speed command (the rider leans to ride)"}
