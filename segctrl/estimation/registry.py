"""Estimator types by name, and putting an estimator in front of a controller."""

from __future__ import annotations

from typing import Any

from segctrl.errors import ControllerError, suggest
from segctrl.estimation.base import Estimator
from segctrl.estimation.loop import OutputFeedback

__all__ = ["ESTIMATOR_TYPES", "estimator_class", "with_estimator"]

#: Estimator names (the ``[estimator]`` table's ``type`` and ``--estimator``); "none" feeds back the states.
ESTIMATOR_TYPES: tuple[str, ...] = ("none", "first_order", "complementary", "kalman", "ekf")

_CLASSES = {"first_order": "segctrl.estimation.complementary:FirstOrderFilter",
            "complementary": "segctrl.estimation.complementary:ComplementaryFilter",
            "kalman": "segctrl.estimation.kalman:KalmanFilter",
            "ekf": "segctrl.estimation.ekf:ExtendedKalmanFilter"}


def estimator_class(name: str) -> type[Estimator]:
    """The class of estimator ``name`` (not "none")."""
    import importlib

    if name not in _CLASSES:
        raise ControllerError(f"estimator '{name}'{suggest(str(name), ESTIMATOR_TYPES)}: must be one of "
                              f"{', '.join(ESTIMATOR_TYPES)}")
    module, _, cls = _CLASSES[name].partition(":")
    found: type[Estimator] = getattr(importlib.import_module(module), cls)
    return found


def with_estimator(controller: Any, name: str, *, plant: Any = None, sensors: Any = None,
                   settings: dict[str, Any] | None = None) -> Any:
    """``controller`` on the estimate of estimator ``name`` from ``sensors``; itself for "none".

    Parameters
    ----------
    controller : Controller
        A state-feedback controller.
    name : str
        One of :data:`ESTIMATOR_TYPES`.
    plant : TransporterParams or LinearModel, optional
        What the estimator is designed for (the controller's design plant).
    sensors : SensorSet, optional
        The design's sensors; the default set if omitted.
    settings : dict, optional
        The estimator's keyword settings.
    """
    if name == "none":
        if settings:
            raise ControllerError(f"estimator 'none' takes no settings (got {', '.join(settings)})")
        return controller

    cls = estimator_class(name)
    kwargs = dict(settings or {})
    law = controller.without_pushback()  # the balance law's lean (a pushback wrapper has none of its own)
    beta = law.get_params().get("beta", 0.0) if "beta" in law.param_names() else 0.0
    kwargs.setdefault("beta", float(beta))
    est = cls(plant, sensors=sensors, dt=controller.dt, **kwargs)
    return OutputFeedback(controller, estimator=est)
