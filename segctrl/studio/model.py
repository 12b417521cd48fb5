"""The design studio's core: a design being edited, and everything its views show.

Framework-free (no web code): :class:`StudioSession` holds the current *valid* design as
the TOML document a design file would hold. A change to one setting is written into a
copy of that document, which goes through the design files' own parser and the
controller's and the estimator's own checks (:func:`segctrl.design.parse_design`,
:func:`segctrl.estimation.settings.loop_from_design`): a bad value is refused with
the message the command line prints for the same file, and the previous design stays.

The views are computed by the functions the command line and the report use, never a
second implementation:

- gains, closed-loop poles (the regulated loop marked) and margins: ``segctrl design``'s
  analysis (:func:`segctrl.design_analysis.analyze_design`);
- Bode and Nyquist: :func:`segctrl.analysis.frequency_response` of the loop broken at the
  plant input (:func:`segctrl.analysis.input_loop`), on the report's frequency grid
  (:func:`segctrl.analysis.bode_grid`);
- with an ``[estimator]``, the loop on the sensors as ``segctrl design`` reports it under
  ``"output_feedback"`` (poles of controller and estimator, margins at the plant input with
  the estimator in the loop; :mod:`segctrl.studio.sensing`), and the responses run on the
  sensors through the estimator;
- the nonlinear responses: the report's scenarios (0.2 rad tilt, 30 N push, the
  0 -> 3 -> 5.5 m/s ride; :func:`segctrl.simulate.named_scenarios.named_scenarios`) on the batch
  engine (:func:`segctrl.simulate.closedloop.simulate_batch`; the MPCs are stepped run by
  run), each with its verdict (:mod:`segctrl.simulate.verdict`);
- a quick Monte Carlo: the campaign's own sampling and chunk evaluation
  (:func:`segctrl.robustness.sampling.draw_samples`,
  :func:`segctrl.robustness.campaign.evaluate_chunk`) with the Wilson interval of
  :mod:`segctrl.robustness.metrics`, on the design's ``[uncertainty]`` or, without one, that
  of the shipped campaign ``robust`` (as the report does).
"""

from __future__ import annotations

import copy
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from segctrl.analysis import bode_grid, frequency_response, input_loop
from segctrl.controllers.input_limits import LIMIT_CONSTRAINTS
from segctrl.controllers.registry import CONTROLLER_TYPES, controller_class
from segctrl.controllers.settings import COMMON_SETTINGS, LIMIT_KEYS
from segctrl.design import Design, design_catalog, load_design, parse_design
from segctrl.design_analysis import analyze_design
from segctrl.errors import SegctrlError
from segctrl.estimation.settings import loop_from_design
from segctrl.io import atomic_write_text
from segctrl.linearization import design_linear_model
from segctrl.params import PARAMETER_CONSTRAINTS, PARAMETER_DOCS
from segctrl.robustness.campaign import MonteCarloSettings, evaluate_chunk
from segctrl.robustness.metrics import FAILED_FLAGS, wilson_interval
from segctrl.robustness.sampling import draw_samples
from segctrl.robustness.uncertainty import UncertaintySpec
from segctrl.simulate.closedloop import simulate, simulate_batch
from segctrl.simulate.named_scenarios import named_scenarios
from segctrl.simulate.scenario import Scenario
from segctrl.studio.blas import on_one_blas_thread
from segctrl.studio.sensing import estimation_view, estimator_settings, output_feedback_views, sensor_settings
from segctrl.studio.views import poles_view
from segctrl.toml_text import dumps, value_text

__all__ = ["DEFAULT_DESIGN", "MC_NONLINEAR_SAMPLES", "MC_SAMPLES", "RESPONSE_SCENARIOS", "SaveError", "Setting",
           "StudioSession", "compare", "linear_views", "quick_montecarlo", "recompute", "responses",
           "state_feedback_views"]

#: The design the studio starts from without one: the shipped LQR.
DEFAULT_DESIGN = "lqr"
#: Samples of the quick Monte Carlo.
MC_SAMPLES = 300
#: ... for a controller without a linear form (the MPCs, stepped run by run), as the report's default.
MC_NONLINEAR_SAMPLES = 20
#: The report's scenarios the studio shows: name -> label.
RESPONSE_SCENARIOS = {
    "tilt": "tilt recovery from 0.2 rad",
    "push_step": "push 30 N for 0.2 s",
    "ride": "ride 0 -> 3 -> 5.5 m/s, 120 N push at 12 s",
}
#: The design tables whose settings the studio edits.
SETTING_TABLES = ("controller", "transporter", "scenario", "estimator", "sensors")
#: Transporter fields shown as settings (rider mass and height first).
TRANSPORTER_KEYS = ("rider_mass", "com_height", "rider_inertia", "base_mass", "wheel_radius", "wheel_inertia",
                    "gravity")
#: Scenario fields shown as settings: sensor noise and measurement delay.
SCENARIO_KEYS = ("noise_std", "delay_steps", "noise_seed")
SCENARIO_DOCS = {
    "noise_std": "sensor noise std of x (m), x_dot (m/s), theta (rad), theta_dot (rad/s): 4 numbers >= 0",
    "delay_steps": "measurement delay (controller samples), integer >= 0",
    "noise_seed": "seed of the sensor noise, integer >= 0",
}
LIMIT_DOCS = {
    "thrust_max": f"|F_T| limit (N), {LIMIT_CONSTRAINTS['thrust_max'].describe()}",
    "beta_max": f"|beta| limit (rad), {LIMIT_CONSTRAINTS['beta_max'].describe()}",
    "thrust_rate_max": f"|dF_T/dt| limit (N/s), {LIMIT_CONSTRAINTS['thrust_rate_max'].describe()} (inf: none)",
    "beta_rate_max": f"|dbeta/dt| limit (rad/s), {LIMIT_CONSTRAINTS['beta_rate_max'].describe()} (inf: none)",
}


def _loop_of(design: Any) -> tuple[Any, Any]:
    """``(loop, controller)``: the design's controller on its ``[estimator]``
    (:func:`segctrl.estimation.settings.loop_from_design`; the controller itself without one)
    and the state-feedback controller inside it."""
    loop = loop_from_design(design)
    return loop, loop.controller if loop.sensors() is not None else loop


def _without_estimator(design: Any) -> Any:
    """The design with its controller on the states (no ``[estimator]``)."""
    if design.section("estimator") is None:
        return design
    return replace(design, sections={k: v for k, v in design.sections.items() if k != "estimator"})


class SaveError(SegctrlError):
    """A save outside the studio's folder that the user did not confirm, or an unwritable path."""


@dataclass(frozen=True)
class Setting:
    """One editable setting of the design, as the page shows it.

    Attributes
    ----------
    name : str
        ``table.key`` (``controller.max_input``, ``controller.limits.thrust_max``,
        ``transporter.rider_mass``, ``scenario.noise_std``, ``estimator.force_noise``,
        ``sensors.gyro.bias``).
    kind : str
        The design file's kind: "number", "int", "bool", "str", "array", "poles".
    doc : str
        What it is, its unit and its allowed range.
    value : str
        Its value as TOML text ("" when the design leaves it at the default).
    """

    name: str
    kind: str
    doc: str
    value: str


def _table_of(doc: Mapping[str, Any], path: list[str]) -> Mapping[str, Any]:
    t: Any = doc
    for p in path:
        t = t.get(p, {}) if isinstance(t, Mapping) else {}
    return t if isinstance(t, Mapping) else {}


def _parse_value(text: str, kind: str) -> Any:
    """A value typed into a control: a TOML value (``100``, ``[1, 1, 0.1, 0.5]``, ``true``);
    for a "str" setting, bare text is the string itself."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if kind == "str":
            return text
        raise SegctrlError(f"{text!r} is not a value (a number, [a, list] or true/false)") from None


def controller_schema(kind: str) -> dict[str, tuple[str, str]]:
    """``key -> (kind, description)`` of a controller type's settings (the design files' schema)."""
    from dataclasses import fields

    cls = controller_class(kind)
    schema = dict(cls.SETTINGS)
    settings_class = cls.settings_class
    if not schema and settings_class is not None:  # the MPCs: the fields of their settings dataclass
        defaults = settings_class()
        for f in fields(settings_class):
            v = getattr(defaults, f.name)
            kind = ("bool" if isinstance(v, bool) else "str" if isinstance(v, str) else
                    "number" if isinstance(v, (int, float)) else "array")
            schema[f.name] = (kind, f"{settings_class.__name__}.{f.name}")
    return {k: v for k, v in {**COMMON_SETTINGS, **schema}.items() if k != "limits"}


class StudioSession:
    """A design being edited: the last valid design, its controller and its settings.

    Parameters
    ----------
    design : Design, str, path or None
        A parsed design, a design file or the name of a shipped design; None: the shipped
        LQR (:data:`DEFAULT_DESIGN`).
    start_dir : path, optional
        The folder the studio was started in: saves go inside it unless confirmed
        (default: the current directory).
    baseline : Design, str, path or None
        The design to compare with; default the design the session started from.

    Raises
    ------
    SegctrlError
        A design that does not load, has no ``[controller]`` table or whose controller
        refuses its settings (the command line's message).
    """

    def __init__(self, design: Any = None, *, start_dir: str | os.PathLike[str] | None = None,
                 baseline: Any = None) -> None:
        d = design if isinstance(design, Design) else load_design(design if design is not None else DEFAULT_DESIGN)
        self.start_dir = Path(start_dir if start_dir is not None else os.getcwd()).resolve()
        self.source = d.source
        self._set_design(d, copy.deepcopy(d.raw))
        if baseline is None:
            self.baseline = self.design
        else:
            self.baseline = baseline if isinstance(baseline, Design) else load_design(baseline)

    # ------------------------------------------------------------------ state
    def _set_design(self, design: Any, doc: dict[str, Any]) -> None:
        self.loop, self.controller = _loop_of(design)
        self.design, self.doc = design, doc

    @on_one_blas_thread
    def _try(self, doc: dict[str, Any]) -> str | None:
        """Adopt ``doc`` if it parses and its controller (on its estimator) builds; else the error message."""
        try:
            text = dumps(doc)
            design = parse_design(text, source=self.source, name=self.design.name)
            loop, controller = _loop_of(design)
        except (SegctrlError, TypeError, ValueError) as exc:
            return str(exc)
        self.design, self.doc, self.controller, self.loop = design, doc, controller, loop
        return None

    @property
    def controller_type(self) -> str:
        """The ``[controller] type`` of the current design."""
        return str(self.doc["controller"]["type"])

    @property
    def estimator_type(self) -> str:
        """The ``[estimator] type`` of the current design ("none" without the table)."""
        return str(self.doc.get("estimator", {}).get("type", "none"))

    @property
    def is_linear(self) -> bool:
        """True if the controller, on its estimator, has a linear form (poles, margins, batch engine)."""
        return bool(self.loop.is_linear)

    def toml(self) -> str:
        """The current design as design-file text (what Save writes)."""
        return dumps(self.doc)

    def settings(self) -> list[Setting]:
        """Every editable setting of the current design, controller first."""
        out: list[Setting] = []
        ctrl = _table_of(self.doc, ["controller"])
        schema = controller_schema(self.controller_type)
        for key in [*schema, *(k for k in ctrl if k not in schema and k not in ("type", "limits"))]:
            kind, doc = schema.get(key, ("array", ""))
            out.append(Setting(f"controller.{key}", kind, doc, value_text(ctrl[key]) if key in ctrl else ""))
        limits = _table_of(self.doc, ["controller", "limits"])
        for key in LIMIT_KEYS:
            out.append(Setting(f"controller.limits.{key}", "number", LIMIT_DOCS[key],
                               value_text(limits[key]) if key in limits else ""))
        trans = _table_of(self.doc, ["transporter"])
        for key in TRANSPORTER_KEYS:
            symbol, unit, meaning = PARAMETER_DOCS[key]
            doc = f"{meaning} {symbol} ({unit}), {PARAMETER_CONSTRAINTS[key].describe()}"
            out.append(Setting(f"transporter.{key}", "number", doc,
                               value_text(trans[key]) if key in trans else value_text(getattr(self.design.params,
                                                                                               key))))
        scen = _table_of(self.doc, ["scenario"])
        for key in SCENARIO_KEYS:
            out.append(Setting(f"scenario.{key}", "int" if key != "noise_std" else "array", SCENARIO_DOCS[key],
                               value_text(scen[key]) if key in scen else ""))
        if self.estimator_type != "none":  # the estimator's settings and the sensors it is designed on

            est = self.loop.estimator
            for key, kind, doc, value in estimator_settings(self.estimator_type, _table_of(self.doc, ["estimator"]),
                                                            est):
                out.append(Setting(f"estimator.{key}", kind, doc, value))
            for key, kind, doc, value in sensor_settings(self.design.section("sensors")):
                out.append(Setting(f"sensors.{key}", kind, doc, value))
        return out

    def set(self, name: str, text: str) -> str | None:
        """Change one setting to the value typed as ``text`` ("" restores its default).

        Returns
        -------
        str or None
            None when the new design is valid (and now current); otherwise the one-line
            message the command line prints for the same design file, and the design stays
            as it was.
        """
        return self.set_many({name: text})

    def set_many(self, changes: Mapping[str, str]) -> str | None:
        """Change several settings at once (one design check); see :meth:`set`."""
        kinds = {s.name: s.kind for s in self.settings()}
        doc = copy.deepcopy(self.doc)
        for name, text in changes.items():
            *path, key = name.split(".")
            if not path or path[0] not in SETTING_TABLES:
                return (f"{name}: not a setting of the studio ("
                        + ", ".join(f"{t}.*" for t in SETTING_TABLES) + ")")
            table: dict[str, Any] = doc
            for p in path:
                table = table.setdefault(p, {})
            if not str(text).strip():
                table.pop(key, None)
                continue
            try:
                table[key] = _parse_value(str(text).strip(), kinds.get(name, "array"))
            except SegctrlError as exc:
                return f"{name}: {exc}"
        return self._try(doc)

    def switch_type(self, kind: str) -> str | None:
        """Switch the controller type: the ``[controller]`` table of the shipped design of that
        type replaces the current one (the transporter and scenario stay)."""
        names = [d["name"] for d in design_catalog() if d["controller"] == kind]
        if not names:
            return f"controller type {kind!r}: no shipped design of that type; types: {', '.join(CONTROLLER_TYPES)}"
        shipped = load_design(names[0])
        doc = copy.deepcopy(self.doc)
        doc["controller"] = copy.deepcopy(shipped.raw["controller"])
        return self._try(doc)

    def switch_estimator(self, kind: str) -> str | None:
        """Put the controller on estimator ``kind`` (one of ``ESTIMATOR_TYPES``) with that
        estimator's default settings; "none" removes the ``[estimator]`` table (the states fed
        back). The ``[sensors]`` table stays."""
        doc = copy.deepcopy(self.doc)
        if kind == "none":
            doc.pop("estimator", None)
        else:
            doc["estimator"] = {"type": kind}
        return self._try(doc)

    def set_baseline(self, design: Any = None) -> None:
        """Compare with ``design`` (a Design, file or shipped name); None: the current design."""
        self.baseline = self.design if design is None else (design if isinstance(design, Design)
                                                            else load_design(design))

    # ------------------------------------------------------------------ save
    def save(self, path: str | os.PathLike[str], *, confirm: bool = False) -> Path:
        """Write the current design as TOML, atomically.

        Parameters
        ----------
        path : path
            Relative paths are inside the start folder.
        confirm : bool
            Allow a path outside the start folder (the user confirmed it).

        Raises
        ------
        SaveError
            A path outside the start folder without ``confirm``, not ending in ``.toml``,
            or a file that cannot be written.
        """
        target = Path(path)
        if not target.is_absolute():
            target = self.start_dir / target
        target = Path(os.path.abspath(target))
        if target.suffix != ".toml":
            raise SaveError(f"save path '{target}': must end in .toml")
        inside = target.resolve().is_relative_to(self.start_dir)
        if not inside and not confirm:
            raise SaveError(f"save path '{target}' is outside the folder the studio was started in "
                            f"({self.start_dir}); confirm to write it there")
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(target, self.toml())
        except OSError as exc:
            raise SaveError(f"save path '{target}' cannot be written: {exc}") from None
        return target


# ---------------------------------------------------------------------- views
@on_one_blas_thread
def linear_views(design: Any, controller: Any = None, loop: Any = None) -> dict[str, Any]:
    """Gains, poles, margins, Bode and Nyquist data of a design's controller, on its estimator.

    :func:`state_feedback_views`, and for a design with an ``[estimator]`` the loop on the
    sensors (:func:`segctrl.studio.sensing.output_feedback_views`): ``output_feedback`` holds
    those views and ``report["output_feedback"]`` what ``segctrl design --json`` reports
    there, so ``report`` is that command's report of the design.

    Parameters
    ----------
    controller : Controller, optional
        The design's state-feedback controller, if already built.
    loop : Controller, optional
        The controller on the design's estimator (:func:`segctrl.estimation.settings.loop_from_design`).
    """
    views = state_feedback_views(design, controller)
    if loop is None and design.section("estimator") is not None:
        loop, _ = _loop_of(design)
    of = None
    if loop is not None:
        of = output_feedback_views(design, loop)
    return _with_output_feedback(views, of)


def _with_output_feedback(views: dict[str, Any], of: dict[str, Any] | None) -> dict[str, Any]:
    """A new dict: ``views`` (not changed: it may be on its way to the page) with the loop on sensors.

    ``report`` becomes the design's analysis with that loop (``segctrl design --json``: its
    ``"warnings"`` judge the loop on the sensors, :attr:`~segctrl.design_analysis.DesignAnalysis.warnings`),
    and ``output_feedback["warnings"]`` the same list.
    """
    analysis = views["analysis"].with_output_feedback(None if of is None else of.get("report"))
    rep = analysis.to_json()
    if of is not None:
        of = {**of, "warnings": rep["warnings"]}
    return {**views, "analysis": analysis, "report": rep, "output_feedback": of}


@on_one_blas_thread
def state_feedback_views(design: Any, controller: Any = None) -> dict[str, Any]:
    """Gains, poles, margins, Bode and Nyquist data of a design's controller on the states.

    The gains, poles (all, and those of the regulated loop) and margins are
    ``segctrl design``'s (:func:`segctrl.design_analysis.analyze_design`), so the studio shows
    exactly what that command prints; ``bode`` / ``nyquist`` hold, per driven input, the
    frequency response of the loop broken there. An ``[estimator]`` is left out (see
    :func:`linear_views`).

    Returns
    -------
    dict
        ``report`` (the design report), ``poles`` / ``regulated_poles`` (``z_re``, ``z_im``,
        ``s_re``, ``s_im``), ``open_loop_poles`` (``re``, ``im``, rad/s), ``bode``
        (input -> ``omega`` rad/s, ``mag_db``, ``phase_deg``) and ``nyquist`` (input ->
        ``re``, ``im``); the last four empty for a controller without a linear form.
    """
    analysis = analyze_design(_without_estimator(design), controller=controller)
    rep = analysis.to_json()
    plant = design_linear_model(design)
    ol = plant.poles()
    out: dict[str, Any] = {"report": rep, "analysis": analysis,
                           "open_loop_poles": {"re": ol.real.tolist(), "im": ol.imag.tolist()},
                           "poles": poles_view(rep.get("closed_loop_poles", []), rep["dt"]),
                           "regulated_poles": poles_view(rep.get("regulated_loop_poles", []), rep["dt"]),
                           "bode": {}, "nyquist": {}}
    if not rep.get("linear") or not rep.get("feedback_inputs"):
        return out
    form = (controller if controller is not None else _loop_of(design)[1]).linear_form()
    w = bode_grid(form.dt)
    delay = rep["delays"]["analysis_delay_s"]  # the analysed loop's, as its margins
    for name in rep["feedback_inputs"]:
        L = input_loop(plant, form, name, **({"delay": delay} if delay else {}))
        Lw = frequency_response(L.A, L.B, L.C, L.D, w, dt=form.dt)
        with np.errstate(divide="ignore", invalid="ignore"):
            out["bode"][name] = {"omega": w.tolist(), "mag_db": (20 * np.log10(np.abs(Lw))).tolist(),
                                 "phase_deg": np.degrees(np.unwrap(np.angle(Lw))).tolist()}
        out["nyquist"][name] = {"re": Lw.real.tolist(), "im": Lw.imag.tolist()}
    return out


def _response_scenarios(design: Any) -> dict[str, Any]:
    """The report's scenarios shown, with the design's sensor noise and delay."""
    sc = design.section("scenario")
    extra = {}
    if isinstance(sc, Scenario):
        extra = {"noise_std": sc.noise_std, "noise_seed": sc.noise_seed, "delay_steps": sc.delay_steps}
    allsc = named_scenarios()
    return {name: allsc[name].replace(**extra) if extra else allsc[name] for name in RESPONSE_SCENARIOS}


def _run_view(res: Any, loop: Any) -> dict[str, Any]:
    v = res.verdict()
    out = {"t": res.t.tolist(), "x_dot": res.states[:, 1].tolist(), "theta": res.states[:, 2].tolist(),
           "F_T": res.inputs[:, 0].tolist(), "beta": res.inputs[:, 1].tolist(),
           "reference": res.reference.tolist(), "verdict": v,
           "metrics": {k: res.metrics.get(k) for k in ("tipped", "time_upright", "max_abs_theta", "settling_time",
                                                       "peak_thrust", "peak_beta", "time_saturated")}}
    if loop.sensors() is not None:  # a run on sensors: what the estimator made of them
        out.update(estimation_view(res, loop))
    return out


@on_one_blas_thread
def responses(design: Any, controller: Any = None,
              progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """The three nonlinear responses (tilt, push, ride) with their verdicts and the limits.

    ``controller`` is what runs: a controller on the states, or one on an estimator that
    measures through the sensors (default: the design's controller on its ``[estimator]``).
    A linear one runs them in one call of the batch engine; one without a linear form (the
    MPCs, the EKF) is stepped run by run, calling ``progress(done, 3)`` after each.

    Returns
    -------
    dict
        ``runs``: name -> ``t``, ``x_dot``, ``theta``, ``F_T``, ``beta``, ``reference``,
        ``verdict`` (:func:`segctrl.simulate.verdict.verdict`), ``metrics``, and on sensors
        ``theta_hat``, ``x_dot_hat`` (the estimates) and ``estimation`` (their error metrics);
        ``limits`` (``thrust_max`` N, ``beta_max`` rad); ``labels``.
    """
    ctrl = controller if controller is not None else _loop_of(design)[0]
    scen = _response_scenarios(design)
    runs: dict[str, Any] = {}
    if ctrl.is_linear:
        b = simulate_batch(ctrl, design.params, list(scen.values()), keep_trajectories=True)
        runs = {name: _run_view(b.run(i), ctrl) for i, name in enumerate(scen)}
    else:
        for i, (name, sc) in enumerate(scen.items()):
            ctrl.reset()
            runs[name] = _run_view(simulate(ctrl, design.params, sc), ctrl)
            if progress:
                progress(i + 1, len(scen))
    lim = ctrl.limits_
    return {"runs": runs, "limits": {"thrust_max": lim.thrust_max, "beta_max": lim.beta_max},
            "labels": dict(RESPONSE_SCENARIOS)}


@on_one_blas_thread
def recompute(design: Any, controller: Any = None, loop: Any = None, *,
              on_views: Callable[[dict[str, Any]], None] | None = None,
              on_output_feedback: Callable[[dict[str, Any] | None], None] | None = None,
              progress: Callable[[int, int], None] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """:func:`linear_views` and :func:`responses` of a design, the two side by side.

    For a linear loop the responses run on a second thread while the views are computed
    (the engine's compiled kernel releases the GIL, so two cores share the work); stepped
    runs (an MPC, the EKF) follow the views. ``on_views(views)`` is called as soon as the
    state-feedback views are ready (:func:`state_feedback_views`), then
    ``on_output_feedback(of)`` with the loop on the sensors
    (:func:`segctrl.studio.sensing.output_feedback_views`, None without an estimator).

    Parameters
    ----------
    controller, loop : Controller, optional
        The design's state-feedback controller and that controller on its estimator (see
        :class:`StudioSession`); built from the design if omitted.

    Returns
    -------
    views, responses : dict
        As :func:`linear_views` and :func:`responses` (of the loop).
    """
    from concurrent.futures import ThreadPoolExecutor


    if loop is None:
        loop = controller if controller is not None and design.section("estimator") is None else _loop_of(design)[0]
    if controller is None:
        controller = loop.controller if loop.sensors() is not None else loop

    def views_then_output_feedback() -> dict[str, Any]:
        views = state_feedback_views(design, controller)
        if on_views:
            on_views(views)
        full = _with_output_feedback(views, output_feedback_views(design, loop))
        if on_output_feedback:
            on_output_feedback(full["output_feedback"])
        return full

    if not loop.is_linear:
        views = views_then_output_feedback()
        return views, responses(design, loop, progress)
    # the batch engine resets and steps its own copy of the form; the controller object is only read
    with ThreadPoolExecutor(1, thread_name_prefix="segctrl-studio-runs") as pool:
        runs = pool.submit(responses, design, loop)
        views = views_then_output_feedback()
        return views, runs.result()


def campaign_of(design: Any) -> Any:
    """The design with an ``[uncertainty]`` (its own, else the shipped campaign ``robust``'s)."""
    if design.section("uncertainty") is not None:
        return design

    robust = load_design("robust")
    sections = {**design.sections, "uncertainty": robust.section("uncertainty")}
    if design.section("montecarlo") is None:
        sections["montecarlo"] = robust.section("montecarlo")
    return replace(design, sections=sections)


@on_one_blas_thread
def quick_montecarlo(design: Any, controller: Any = None, *, samples: int | None = None, seed: int | None = None,
                     chunk: int = 100, progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """A quick Monte Carlo of the design's uncertainty: verdict fraction and its interval.

    ``controller`` is what runs (default: the design's controller on its ``[estimator]``,
    as ``segctrl montecarlo --estimator TYPE`` runs it, the sensors sampled per run). The
    samples are the campaign's (``segctrl montecarlo`` with the same seed draws the
    same ones): :data:`MC_SAMPLES` by default, :data:`MC_NONLINEAR_SAMPLES` for a controller
    without a linear form, stepped run by run (slow), which reports ``progress(done, samples)``
    after each sample.

    Returns
    -------
    dict
        ``samples``, ``seed``, ``ok`` / ``upright`` (counts), ``ok_fraction``,
        ``ok_interval`` and ``upright_fraction``, ``upright_interval`` (Wilson 95 %),
        ``uncertainty`` (the design whose table was used), ``failed`` (criterion -> count: tipped and
        the verdict's overspeed, runaway, not_settled, unstable_loop) and ``settle_unjudged`` (upright
        runs too short to judge settling), as the campaign's summary counts them.
    """
    camp = campaign_of(design)
    ctrl = controller if controller is not None else _loop_of(design)[0]
    settings = camp.section("montecarlo") or MonteCarloSettings()
    spec = camp.section("uncertainty") or UncertaintySpec()
    seed = int(settings.seed if seed is None else seed)
    if samples is None:
        samples = MC_SAMPLES if ctrl.is_linear else MC_NONLINEAR_SAMPLES
    step = chunk if ctrl.is_linear else 1
    parts: list[dict[str, np.ndarray]] = []
    for start in range(0, samples, step):
        idx = np.arange(start, min(samples, start + step), dtype=np.int64)
        parts.append(evaluate_chunk(ctrl, camp, draw_samples(spec, camp.params, seed, idx), spec, settings.t_end))
        if progress:
            progress(int(idx[-1]) + 1, samples)
    ok = np.concatenate([p["ok"] for p in parts]).astype(bool)
    tipped = np.concatenate([p["tipped"] for p in parts]).astype(bool)
    failed = {"tipped": int(tipped.sum()),
              **{k: int(np.concatenate([p[k] for p in parts]).astype(bool).sum()) for k in FAILED_FLAGS}}
    unjudged = int(np.concatenate([p["settle_unjudged"] for p in parts]).astype(bool).sum())
    n = int(ok.size)
    return {"samples": n, "seed": seed, "t_end": float(settings.t_end), "ok": int(ok.sum()),
            "upright": int((~tipped).sum()), "ok_fraction": float(ok.mean()),
            "ok_interval": list(wilson_interval(int(ok.sum()), n)),
            "upright_fraction": float((~tipped).mean()),
            "upright_interval": list(wilson_interval(int((~tipped).sum()), n)),
            "failed": failed, "settle_unjudged": unjudged,
            "uncertainty": camp.source if camp is design or design.section("uncertainty") is not None
            else "robust (shipped campaign)"}


def _headline(views: Mapping[str, Any], resp: Mapping[str, Any] | None) -> dict[str, Any]:
    rep = views["report"]
    m = rep.get("margins") or {}
    out: dict[str, Any] = {"controller": rep["controller"], "max |z|": rep.get("closed_loop_poles_abs_max"),
                           "gain margin (dB)": m.get("gain_margin_db"), "phase margin (deg)": m.get("phase_margin_deg"),
                           "disk margin alpha": (m.get("disk_margin") or {}).get("alpha"),
                           "delay margin (s)": m.get("delay_margin_s")}
    out["estimator"] = (views.get("output_feedback") or {}).get("estimator", "none")
    of = rep.get("output_feedback")
    if of is not None:
        first: dict[str, Any] = next(iter(of["margins"].values()), {})
        out["with the estimator: max |z|"] = max((abs(complex(p["re"], p["im"])) for p in of["closed_loop_poles"]),
                                                 default=None)
        out["with the estimator: phase margin (deg)"] = first.get("phase_margin_deg")
        out["with the estimator: disk margin alpha"] = (first.get("disk_margin") or {}).get("alpha")
    if resp is not None:
        for name, run in resp["runs"].items():
            v = run["verdict"]
            out[f"{name} verdict"] = "ok" if v["ok"] else "failed: " + ", ".join(v["failed"])
    return out


def compare(current: Mapping[str, Any], baseline: Mapping[str, Any],
            current_responses: Mapping[str, Any] | None = None,
            baseline_responses: Mapping[str, Any] | None = None) -> list[tuple[str, Any, Any]]:
    """Rows (quantity, current, baseline) of the side-by-side comparison of two designs'
    :func:`linear_views` (and :func:`responses`)."""
    a, b = _headline(current, current_responses), _headline(baseline, baseline_responses)
    return [(k, a.get(k), b.get(k)) for k in dict.fromkeys([*a, *b])]
