"""The studio's estimator and sensor settings, and the views of the loop on sensors.

The ``[estimator]`` table's settings (its ``type`` and that type's ``SETTINGS``) and the
``[sensors]`` fields that shape an estimator's design (gyro noise, bias and bias walk,
accelerometer noise, bias and height, encoder counts) are shown as settings with their unit
and range; they are checked where the command line checks them: the design parser
(:mod:`segctrl.estimation.settings`) and the estimator's own constructor, reached through
:func:`segctrl.estimation.settings.loop_from_design`.

The output-feedback views are those of ``segctrl design``: the ``"output_feedback"`` entry
(closed-loop poles of controller and estimator, margins at the plant input with the
estimator in the loop) is :func:`segctrl.estimation.analysis.output_feedback`, the function
``segctrl design --json`` reports; Bode and Nyquist are the frequency response of
:func:`segctrl.estimation.analysis.output_feedback_loop`, the loop those margins are
computed on.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from segctrl.analysis import bode_grid, frequency_response
from segctrl.analysis.settings import analysis_settings
from segctrl.estimation.analysis import output_feedback, output_feedback_loop
from segctrl.estimation.registry import estimator_class
from segctrl.estimation.replay import replay_estimates, trajectory_metrics
from segctrl.linearization import design_linear_model
from segctrl.sensors.model import SENSOR_TABLES, SensorSet
from segctrl.studio.blas import on_one_blas_thread
from segctrl.studio.views import poles_view
from segctrl.toml_text import value_text
from segctrl.validation import Interval

__all__ = ["SENSOR_SETTINGS", "estimator_settings", "output_feedback_views", "sensor_constraint",
           "sensor_settings", "uses_sensors"]

#: The sensor fields that shape an estimator's design, shown in the form: ``sensors.<sensor>.<field>``
#: -> what it is; the kind, unit and range come from the sensor dataclass's ``CONSTRAINTS``.
SENSOR_FIELDS: dict[str, str] = {
    "gyro.noise_density": "gyro rate noise density",
    "gyro.bias": "gyro constant bias",
    "gyro.bias_random_walk": "gyro bias random walk",
    "accelerometer.noise_density": "accelerometer noise density",
    "accelerometer.bias": "accelerometer bias on both axes",
    "accelerometer.height": "accelerometer height above the axle",
    "encoder.counts_per_rev": "wheel encoder counts per revolution",
}


def sensor_constraint(name: str) -> Any:
    """The declared constraint of the sensor field ``<sensor>.<field>`` (its dataclass's ``CONSTRAINTS``)."""
    part, _, key = name.partition(".")
    cls: Any = SENSOR_TABLES.get(part)
    return None if cls is None else cls.CONSTRAINTS.get(key)


def _sensor_setting(name: str, what: str) -> tuple[str, str]:
    c = sensor_constraint(name)
    return ("int" if c.integer else "number"), f"{what}, {c.describe()}"


#: ``sensors.<sensor>.<field>`` -> (kind, what it is with its range and unit), from the declarations.
SENSOR_SETTINGS: dict[str, tuple[str, str]] = {name: _sensor_setting(name, what)
                                               for name, what in SENSOR_FIELDS.items()}


def _text(value: Any) -> str:
    return value_text(list(value) if isinstance(value, tuple) else value)


def estimator_settings(kind: str, table: Mapping[str, Any], estimator: Any = None) -> list[tuple[str, str, str, str]]:
    """``(key, kind, doc, value text)`` of estimator type ``kind``'s settings.

    ``table`` is the design's ``[estimator]`` table (a value set there is shown as typed, ""
    otherwise); ``estimator``, the built estimator, gives the defaults named in the docs.
    """
    if kind == "none":
        return []

    defaults = estimator.get_params() if estimator is not None else {}
    out = []
    cls: Any = estimator_class(kind)
    schema: dict[str, tuple[str, str]] = cls.SETTINGS
    declared: dict[str, Any] = cls.CONSTRAINTS
    for key, (skind, what) in schema.items():
        constraint = declared.get(key)
        doc = f"{what}, {constraint.describe()}" if isinstance(constraint, Interval) else what
        if key in defaults and defaults[key] is not None:
            doc += f"; default {_text(defaults[key])}"
        out.append((key, "array" if skind == "strs" else skind, doc, _text(table[key]) if key in table else ""))
    return out


def sensor_settings(sensors: Any) -> list[tuple[str, str, str, str]]:
    """``(sensor.field, kind, doc, value text)`` of the sensor fields shown, valued from ``sensors``
    (the design's :class:`~segctrl.sensors.model.SensorSet`, or None for the default set)."""
    s = sensors if sensors is not None else SensorSet()
    out = []
    for name, (kind, doc) in SENSOR_SETTINGS.items():
        part, key = name.split(".")
        out.append((name, kind, doc, _text(getattr(getattr(s, part), key))))
    return out


def uses_sensors(loop: Any) -> bool:
    """True for a loop that measures through sensors (a controller on an estimator)."""
    return loop.sensors() is not None


@on_one_blas_thread
def output_feedback_views(design: Any, loop: Any) -> dict[str, Any] | None:
    """The output-feedback loop of a controller on its estimator, as ``segctrl design`` reports it.

    Returns
    -------
    dict or None
        None for a loop on the states. Otherwise ``estimator`` (its name), ``linear``; for a
        linear loop also ``report`` (``segctrl design --json``'s ``"output_feedback"``:
        ``closed_loop_poles`` ``{"re", "im"}`` objects in z, ``stable``, ``margins`` per driven input),
        ``poles`` (``z_re``, ``z_im``, ``s_re``, ``s_im``) and, per driven input, ``bode``
        (``omega`` rad/s, ``mag_db``, ``phase_deg``) and ``nyquist`` (``re``, ``im``) of the loop
        broken at that plant input with the estimator in the loop.
    """
    if not uses_sensors(loop):
        return None
    out: dict[str, Any] = {"estimator": loop.estimator.name, "linear": loop.linear_form() is not None,
                           "bode": {}, "nyquist": {}}
    if not out["linear"]:
        return out
    plant = design_linear_model(design)
    delay = analysis_settings(design).delay  # the analysed delay, in this loop too
    rep = output_feedback(loop, plant, design.params, delay)  # what segctrl design --json reports
    form = loop.linear_form()
    out["report"] = rep
    out["poles"] = poles_view(rep["closed_loop_poles"], form.dt)
    # the loop the margins are computed on, broken at each driven input
    beta = float(loop.estimator.beta)
    C, D, _ = loop.sensors().linear_output(plant, design.params.gravity, theta_star=-beta)
    w = bode_grid(form.dt)
    for name in rep["margins"]:
        L = output_feedback_loop(plant, C, D, form, ("F_T", "beta").index(name), delay)
        Lw = frequency_response(L.A, L.B, L.C, L.D, w, dt=form.dt)
        with np.errstate(divide="ignore", invalid="ignore"):
            out["bode"][name] = {"omega": w.tolist(), "mag_db": (20 * np.log10(np.abs(Lw))).tolist(),
                                 "phase_deg": np.degrees(np.unwrap(np.angle(Lw))).tolist()}
        out["nyquist"][name] = {"re": Lw.real.tolist(), "im": Lw.imag.tolist()}
    return out


def estimation_view(result: Any, loop: Any) -> dict[str, Any]:
    """The estimated pitch and speed of a run on sensors and the error metrics ``segctrl simulate``
    prints (:func:`segctrl.estimation.replay.estimation_metrics`).

    The estimates are replayed once from the recorded sensor vectors and applied inputs
    (:func:`segctrl.estimation.replay.replay_estimates`: exactly those the loop used); the
    metrics are :func:`segctrl.estimation.replay.trajectory_metrics` of those estimates (handed
    over as what the controller saw, so the replay is not run a second time).
    """
    rows = len(result.t)
    n = rows - 1 if result.metrics.get("tipped") else rows  # the controller's samples (a tip adds a row)
    est = np.full((rows, 4), np.nan)
    est[:n] = replay_estimates(loop.estimator, result.measurements[:n], result.inputs[:n])
    metrics = trajectory_metrics(result.states[:n], est[:n], result.inputs[:n], None)
    metrics["estimator"] = loop.estimator.name
    return {"theta_hat": est[:, 2].tolist(), "x_dot_hat": est[:, 1].tolist(), "estimation": metrics}
