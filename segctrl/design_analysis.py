"""A design's analysis: its controller's gains, closed-loop poles, margins and the loop on sensors.

:func:`analyze_design` builds a design file's controller on the transporter's linear model
and analyses the sampled loop (plant ZOH at the controller's dt): the closed-loop poles, the
regulated loop's (the unregulated position or speed left out), the loop margins at each
driven plant input (gain dB, phase deg, disk, delay s; with the analysed pure delay of
``[analysis] delay``), and with an ``[estimator]`` the output-feedback loop on the sensors
(:func:`segctrl.estimation.analysis.output_feedback`, with the same delay). The loop that will
be built (the one on the sensors when there are sensors) is judged against the design's margin
floor (:mod:`segctrl.analysis.floor`): :attr:`DesignAnalysis.warnings`. A controller without a linear form
(the MPCs) reports what its :meth:`~segctrl.controllers.base.Controller.design_extras` measures
instead (local poles, solve times of a short run).

The result is a frozen :class:`DesignAnalysis`; :meth:`DesignAnalysis.to_json` is what
``segctrl design --json`` prints and what the studio shows.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis import closed_loop_poles, input_loop, loop_margins
from segctrl.analysis.floor import MarginFloor
from segctrl.analysis.settings import analysis_settings
from segctrl.controllers.common import driven_inputs, regulated_loop
from segctrl.controllers.registry import controller_from_design, thrust_limit_note
from segctrl.estimation.analysis import output_feedback
from segctrl.estimation.settings import loop_from_design
from segctrl.io import complex_list_json
from segctrl.limits import check_delay, delay_analysis_seconds, fmt_seconds
from segctrl.linearization import design_linear_model
from segctrl.recovery import closed_loop

__all__ = ["DelayAnalysis", "DesignAnalysis", "analyze_design"]

#: Estimated seconds of a design's margins (the analysed delay's cost) above which
#: :func:`analyze_design` announces them before the work.
ANNOUNCE_DELAY_ANALYSIS_S: float = 10.0


@dataclass(frozen=True)
class DelayAnalysis:
    """The pure delay the margins are analysed with, beside the simulations' delay.

    Attributes
    ----------
    analysis_delay_s : float
        Delay at the plant input in the analysed loop (s).
    analysis_delay_samples : float
        The same in samples of the controller's dt (fractional).
    source : str
        Where it comes from: ``"--delay"`` or ``"[analysis] delay"``.
    simulation_delay_steps : int
        The ``[scenario]`` ``delay_steps`` of the simulations (samples).
    simulation_delay_s : float
        The same in seconds.
    """

    analysis_delay_s: float
    analysis_delay_samples: float
    source: str
    simulation_delay_steps: int
    simulation_delay_s: float

    def to_json(self) -> dict[str, Any]:
        """The ``"delays"`` entry of ``segctrl design --json``."""
        return {"analysis_delay_s": self.analysis_delay_s, "analysis_delay_samples": self.analysis_delay_samples,
                "source": self.source, "simulation_delay_steps": self.simulation_delay_steps,
                "simulation_delay_s": self.simulation_delay_s}


@dataclass(frozen=True)
class DesignAnalysis:
    """What ``segctrl design`` reports of a design's controller (:func:`analyze_design`).

    Attributes
    ----------
    design, controller : str
        The design's and the controller's names.
    dt : float
        The controller's sample period (s).
    gains : dict
        The gains of the controller's summary.
    summary : dict
        The controller's summary (:meth:`~segctrl.controllers.base.Controller.summary`); for a
        controller measured in a short run (the MPCs), after that run.
    limits : dict
        ``thrust_max`` (N), ``beta_max`` (rad), ``thrust_rate_max`` (N/s), ``beta_rate_max`` (rad/s).
    delays : DelayAnalysis
        The analysed delay beside the simulations'.
    linear : bool
        True when the controller has a linear form (then the fields below are set).
    closed_loop_poles : ndarray of complex
        Poles of the sampled closed loop (z), largest modulus first.
    feedback_inputs : list of str
        The plant inputs the controller drives by feedback.
    margins : dict or None
        Margins at the first driven input (:class:`~segctrl.analysis.margins.MarginsResult`
        dict) with ``input`` and ``per_input`` (every driven input); None without feedback.
    unregulated_states : list of str
        States not fed back (their poles stay at z = 1).
    regulated_loop_poles : ndarray of complex
        Poles of the loop without the unregulated states (z), largest modulus first.
    output_feedback : dict or None
        The loop on the sensors through the estimator
        (:func:`segctrl.estimation.analysis.output_feedback`), when there is one.
    extras : dict
        For a controller without a linear form: its ``design_extras`` (local poles, solve times).
    floor : MarginFloor
        The margin floor of the design's ``[analysis]`` (default MIL-F-9490D's,
        :mod:`segctrl.analysis.floor`); :attr:`warnings` judges the loop that will be built.
    """

    design: str
    controller: str
    dt: float
    gains: Mapping[str, Any]
    summary: Mapping[str, Any]
    limits: Mapping[str, float]
    delays: DelayAnalysis
    linear: bool
    closed_loop_poles: NDArray[np.complex128] = field(default_factory=lambda: np.zeros(0, dtype=complex))
    feedback_inputs: Sequence[str] = ()
    margins: Mapping[str, Any] | None = None
    unregulated_states: Sequence[str] = ()
    regulated_loop_poles: NDArray[np.complex128] = field(default_factory=lambda: np.zeros(0, dtype=complex))
    output_feedback: Mapping[str, Any] | None = None
    extras: Mapping[str, Any] = field(default_factory=dict)
    floor: MarginFloor = field(default_factory=MarginFloor)

    @property
    def judged_loop(self) -> str | None:
        """The loop the floor judges: the output feedback on the sensors when the design has them,
        else the state feedback (None: no linear form or no feedback, nothing to judge)."""
        if self.output_feedback is not None:
            return "output feedback on the sensors"
        return "state feedback" if self.linear and self.margins is not None else None

    @property
    def warnings(self) -> list[str]:
        """Where the judged loop falls below the margin floor (:meth:`MarginFloor.judge`), one line each."""
        if self.judged_loop is None:
            return []
        if self.output_feedback is not None:
            per = self.output_feedback["margins"]
        else:
            assert self.margins is not None  # judged_loop is "state feedback" only with margins
            per = self.margins["per_input"]
        return self.floor.judge(per, self.dt, self.judged_loop)

    def with_output_feedback(self, output_feedback: Mapping[str, Any] | None) -> DesignAnalysis:
        """The same analysis with the loop on the sensors given (e.g. computed apart by the studio)."""
        return replace(self, output_feedback=output_feedback)

    @property
    def stable(self) -> bool | None:
        """True if every closed-loop pole lies inside the unit circle (None: no linear form)."""
        if not self.linear:
            return None
        return bool(np.max(np.abs(self.closed_loop_poles)) < 1.0)

    @property
    def regulated_loop_stable(self) -> bool | None:
        """True if the regulated loop's poles lie inside the unit circle (None: no linear form)."""
        if not self.linear:
            return None
        return bool(np.max(np.abs(self.regulated_loop_poles)) < 1.0)

    @property
    def note(self) -> str | None:
        """What leaving states unregulated means, or None when every state is fed back."""
        dropped = list(self.unregulated_states)
        if not dropped:
            return None
        return (f"{' and '.join(dropped)} not fed back: {len(dropped)} pole(s) stay at z = 1 "
                f"({'position' if dropped == ['x'] else 'position and speed'} not regulated); "
                "the regulated loop excludes them")

    def to_json(self) -> dict[str, Any]:
        """The JSON-ready report of ``segctrl design --json`` (complex numbers as ``{"re", "im"}``)."""
        out: dict[str, Any] = {"design": self.design, "controller": self.controller, "dt": self.dt,
                               "gains": dict(self.gains), "summary": dict(self.summary),
                               "limits": dict(self.limits), "delays": self.delays.to_json()}
        if not self.linear:
            out.update(closed_loop_poles=[], stable=None, margins=None, linear=False)
            out.update(self.extras)
            out["margin_floor"] = {**self.floor.to_dict(), "judged_loop": None}
            out["warnings"] = [*self.extras.get("warnings", ()), *self.warnings]  # a firmware tune's ignored settings
            return out
        poles = self.closed_loop_poles
        out.update(linear=True, closed_loop_poles=complex_list_json(poles),
                   closed_loop_poles_abs_max=float(np.max(np.abs(poles))), domain="z",
                   stable=self.stable, feedback_inputs=list(self.feedback_inputs), margins=self.margins,
                   unregulated_states=list(self.unregulated_states),
                   regulated_loop_poles=complex_list_json(self.regulated_loop_poles),
                   regulated_loop_stable=self.regulated_loop_stable)
        if self.note is not None:
            out["note"] = self.note
        if self.output_feedback is not None:
            out["output_feedback"] = self.output_feedback
        out["margin_floor"] = {**self.floor.to_dict(), "judged_loop": self.judged_loop}
        out["warnings"] = self.warnings
        return out


def _largest_first(poles: Any) -> NDArray[np.complex128]:
    """Poles by decreasing modulus, ties by increasing imaginary part."""
    poles = np.asarray(poles, dtype=complex)
    return poles[np.lexsort((poles.imag, -np.abs(poles)))]


def _margins(plant: Any, form: Any, names: list[str], delay: float = 0.0) -> dict[str, Any] | None:
    """Margins per driven input (loop broken there, others closed, ``delay`` s at the plant input)."""
    if not names:
        return None
    per = {name: loop_margins(input_loop(plant, form, name, **({"delay": delay} if delay else {})),
                              discrete_dt=form.dt, delay_in_loop=delay).judged_dict() for name in names}
    first = per[names[0]]
    return {**first, "input": names[0], "per_input": per}


def _delays(design: Any, delay: float | None, dt: float) -> DelayAnalysis:
    """The analysed delay (s; ``delay``, else ``[analysis] delay``) beside the simulations' delay_steps."""
    scenario = design.section("scenario")
    steps = 0 if scenario is None else int(scenario.delay_steps)  # a Scenario, or no [scenario] table
    analysed = float(delay) if delay is not None else analysis_settings(design).delay
    source = "--delay" if delay is not None else "[analysis] delay"
    # before the loop is built: at most MAX_DELAY_STEPS samples of dt
    check_delay(source if delay is not None else f"{design.source}: {source}", analysed, dt)
    return DelayAnalysis(analysis_delay_s=analysed, analysis_delay_samples=analysed / dt,
                         source=source,
                         simulation_delay_steps=steps, simulation_delay_s=steps * dt)


def analyze_design(design: Any, delay: float | None = None, controller: Any = None,
                   estimator: str | None = None, announce: Callable[[str], None] | None = None) -> DesignAnalysis:
    """The analysis ``segctrl design`` reports for a parsed design.

    Parameters
    ----------
    design : Design
        A parsed design (:func:`segctrl.design.load_design`).
    delay : float, optional
        Pure delay at the plant input (s) added to the analysed loop (margins only), overriding
        the design's ``[analysis] delay``; the result shows it beside the simulations'
        ``delay_steps``.
    controller : Controller, optional
        The design's controller if already built (e.g. by the studio); built from the design
        otherwise.
    estimator : str, optional
        Estimator type overriding the design's ``[estimator]``: the result then holds
        ``output_feedback``, the loop on the sensors through it.
    announce : callable, optional
        Told, before the work, a line saying how long the margins will take when the analysed
        delay makes them take more than :data:`ANNOUNCE_DELAY_ANALYSIS_S`
        (:func:`segctrl.limits.delay_analysis_seconds`).

    Returns
    -------
    DesignAnalysis
    """
    ctrl = controller if controller is not None else controller_from_design(design)
    summary = ctrl.summary()
    limits = {"thrust_max": ctrl.limits_.thrust_max, "beta_max": ctrl.limits_.beta_max,
              "thrust_rate_max": ctrl.limits_.thrust_rate_max, "beta_rate_max": ctrl.limits_.beta_rate_max}
    note = thrust_limit_note(design)  # the motor terms of [plant] set thrust_max: say so
    if note is not None:
        limits["thrust_max_from"] = note
    head = {"design": design.name, "controller": ctrl.name, "dt": ctrl.dt, "gains": summary.get("gains", {}),
            "limits": limits, "delays": _delays(design, delay, ctrl.dt), "floor": analysis_settings(design).floor}
    samples = math.ceil(head["delays"].analysis_delay_samples - 1e-9)
    if announce is not None and delay_analysis_seconds(samples) > ANNOUNCE_DELAY_ANALYSIS_S:
        announce(f"analysing the loop with {samples} samples of delay ({head['delays'].analysis_delay_s:g} s at "
                 f"dt = {ctrl.dt:g} s): about {fmt_seconds(delay_analysis_seconds(samples))} of compute (the "
                 "margins' cost grows with the cube of the delay's samples)")
    form = ctrl.linear_form()
    if form is None:
        # e.g. the MPCs: local poles, solve times of a short run (run by the engine, handed down)
        extras = dict(ctrl.design_extras(closed_loop=closed_loop))
        # the summary of that same run, so that the output never contradicts itself
        run_summary = extras.pop("summary", None)
        return DesignAnalysis(**head, summary=run_summary if run_summary is not None else summary,
                              linear=False, extras=extras)
    plant = design_linear_model(design)  # the closed form of eqs. 3-4, or a user plant's linearization
    poles = _largest_first(np.asarray(closed_loop_poles(plant, form).poles))
    names = driven_inputs(form)
    margins = _margins(plant, form, names, head["delays"].analysis_delay_s)
    reg, dropped = regulated_loop(plant.discretize(form.dt), form)
    of = None
    if estimator is not None or design.section("estimator") is not None:
        loop = loop_from_design(design, estimator)
        if loop.sensors() is not None and loop.linear_form() is not None:
            of = output_feedback(loop, plant, design.params, head["delays"].analysis_delay_s)
    return DesignAnalysis(**head, summary=summary, linear=True, closed_loop_poles=poles, feedback_inputs=names,
                          margins=margins, unregulated_states=list(dropped),
                          regulated_loop_poles=_largest_first(np.linalg.eigvals(reg)), output_feedback=of)
