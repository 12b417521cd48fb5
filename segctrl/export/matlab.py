r"""MATLAB export: a .mat file with the plant, the controller's state-space, gains, limits, parameters; a .m script.

The .mat file (``scipy.io.savemat``, MATLAB 5 format) holds, for a design ``NAME``:

=======================  ==========================================================================
``plant_A, plant_B``     continuous linear model at the upright point (states x, x_dot, theta,
                         theta_dot in m, m/s, rad, rad/s; inputs F_T in N, beta in rad)
``plant_C, plant_D``     all four states measured
``plant_Ad, plant_Bd``   the same model ZOH-discretized at dt
``Ac, Bc, Cc, Dc, dt``   the controller: z+ = Ac z + Bc w, u = Cc z + Dc w (+ u0), w = [y; r], dt in s
``u0, Aw, bz, z0``       input offset [F_T, beta], anti-windup gain on u_sat - u, constant state
                         term, initial state
``closed_loop_poles``    the sampled closed loop's poles (z), as ``segctrl design`` reports them
``measurement``          "states", or "sensors" for a loop on an estimator: then w = [encoder (m),
                         gyro (rad/s), accel_t, accel_n (m/s^2); r] and ``sensor_C``, ``sensor_D``
                         give the linearized sensors y_k = C s_k + D u_{k-1}
``state_names`` ...      signal names (``state_names``, ``input_names``, ``controller_inputs``)
``gains``                the controller's gains (a struct, as ``segctrl design --json`` lists them)
``limits``               struct thrust_max (N), beta_max (rad), thrust_rate_max (N/s), beta_rate_max (rad/s)
``parameters``           struct of the transporter's parameters (SI units)
=======================  ==========================================================================

``NAME_closed_loop.m`` loads it, builds ``ss`` objects of the plant and the controller,
closes the loop (positive feedback of the measurement: u = K [y; r]), prints its poles beside
the stored ones and plots the response from a 0.1 rad tilt (Control System Toolbox).
"""

from __future__ import annotations

import io
import math
import os
from typing import Any

import numpy as np

from segctrl.controllers.base import CONTROLLER_INPUTS
from segctrl.controllers.common import sampled_closed_loop_matrix
from segctrl.estimation.analysis import output_feedback_matrix
from segctrl.export.common import (
    c_identifier,
    check_out_dir,
    export_name,
    exportable_controller,
    is_sensor_loop,
    law_warnings,
    linear_form_for_export,
    write_export,
)
from segctrl.linearization import upright_closed_form
from segctrl.sensors.model import SENSOR_CHANNELS

__all__ = ["MAT_HEADER", "export_matlab", "mat_bytes", "matlab_data"]


def _matlab_value(value: Any) -> Any:
    """A value savemat writes: dicts as structs, None as [], lists as arrays (ragged ones as cells)."""
    if isinstance(value, dict):
        return {c_identifier(k): _matlab_value(v) for k, v in value.items()}
    if value is None:
        return np.zeros((0, 0))
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, (list, tuple)):
        if all(isinstance(v, str) for v in value):
            return np.array(list(value), dtype=object)
        try:
            return np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            return np.array([_matlab_value(v) for v in value], dtype=object)
    return value


def matlab_data(design: Any, ctrl: Any = None) -> dict[str, Any]:
    """The variables of the .mat file for a parsed design (see the module docstring); ``ctrl``: its
    :func:`~segctrl.export.common.exportable_controller` when the caller has built it."""
    ctrl = exportable_controller(design, "matlab") if ctrl is None else ctrl
    form = linear_form_for_export(ctrl, "matlab")
    plant = upright_closed_form(design.params)
    disc = plant.discretize(form.dt)
    sensed = is_sensor_loop(ctrl)
    extra: dict[str, Any] = {"measurement": "sensors" if sensed else "states"}
    if sensed:  # the loop on the sensors: y_k = C s_k + D u_{k-1}, the estimator inside the controller

        beta = float(ctrl.estimator.beta)
        C, D, _ = ctrl.sensors().linear_output(plant, design.params.gravity, theta_star=-beta)
        poles = np.linalg.eigvals(output_feedback_matrix(plant, C, D, form))
        names = [name for name, _ in SENSOR_CHANNELS]
        extra.update(sensor_C=C, sensor_D=D, sensor_names=np.array(names, dtype=object),
                     sensor_units=np.array([unit for _, unit in SENSOR_CHANNELS], dtype=object),
                     estimator=str(ctrl.estimator.name))
        w_names = [*names, CONTROLLER_INPUTS[-1]]
    else:
        poles = np.linalg.eigvals(sampled_closed_loop_matrix(disc, form))
        w_names = list(CONTROLLER_INPUTS)
    lim = ctrl.limits_
    return {**extra,
        "design": str(design.name), "controller": str(ctrl.name),
        "plant_A": plant.A, "plant_B": plant.B, "plant_C": plant.C, "plant_D": plant.D,
        "plant_Ad": disc.A, "plant_Bd": disc.B,
        "Ac": form.Ac, "Bc": form.Bc, "Cc": form.Cc, "Dc": form.Dc, "dt": float(form.dt),
        "u0": form.u0, "Aw": form.Aw, "bz": form.bz, "z0": form.z0,
        "closed_loop_poles": poles.astype(complex),
        "state_names": np.array(list(plant.state_names), dtype=object),
        "input_names": np.array(list(plant.input_names), dtype=object),
        "controller_inputs": np.array(w_names, dtype=object),
        "gains": _matlab_value(ctrl.summary().get("gains", {})),
        "limits": {"thrust_max": lim.thrust_max, "beta_max": lim.beta_max, "thrust_rate_max": lim.thrust_rate_max,
                   "beta_rate_max": lim.beta_rate_max},
        "parameters": {k: float(v) for k, v in design.params.to_dict().items()},
    }


_SENSOR_LOOP = """% the loop on the sensors: y_k = sensor_C s_k + sensor_D u_{k-1} (the accelerometer feels the input
% held over the last interval), so the sampled plant carries the last input as two more states
ns = size(Pd.A, 1); nu = size(Pd.B, 2);
Pa = ss([Pd.A, zeros(ns, nu); zeros(nu, ns + nu)], [Pd.B; eye(nu)], [S.sensor_C, S.sensor_D], ...
        zeros(size(S.sensor_C, 1), nu), S.dt, 'InputName', inputs, 'OutputName', cellstr(S.sensor_names));
% u = K [y; r] (+ u0): the controller with its estimator, on the sensor readings; r stays an input
CL = feedback(Pa, K(:, 1:4), +1);
x0 = [0; 0; 0.1; 0; zeros(nu, 1); zeros(size(S.Ac, 1), 1)];
"""
_STATE_LOOP = """% u = K [y; r] (+ u0): positive feedback of the measured states, the speed command r stays an input
CL = feedback(Pd, K(:, 1:4), +1);
x0 = [0; 0; 0.1; 0; zeros(size(S.Ac, 1), 1)];
"""


def _script(name: str, mat: str, sensed: bool = False) -> str:
    return f"""% {name}_closed_loop.m -- written by segctrl export --target matlab
% Rebuilds the plant and the controller of design '{name}' as ss objects and closes the loop.
% Needs the Control System Toolbox. Units: m, m/s, rad, rad/s; F_T in N, beta in rad; dt in s.
S = load('{mat}');
states = cellstr(S.state_names); inputs = cellstr(S.input_names); w = cellstr(S.controller_inputs);
P  = ss(S.plant_A, S.plant_B, S.plant_C, S.plant_D, 'StateName', states, 'InputName', inputs, ...
        'OutputName', states);
Pd = c2d(P, S.dt, 'zoh');                     % equals ss(S.plant_Ad, S.plant_Bd, ..., S.dt)
K  = ss(S.Ac, S.Bc, S.Cc, S.Dc, S.dt, 'InputName', w, 'OutputName', inputs);
{_SENSOR_LOOP if sensed else _STATE_LOOP}p  = pole(CL);
fprintf('closed-loop poles (z), max |z| = %.6f\\n', max(abs(p)));
disp([sort(p), sort(S.closed_loop_poles(:))]);
fprintf('limits: |F_T| <= %g N, |beta| <= %g rad\\n', S.limits.thrust_max, S.limits.beta_max);
initial(CL, x0, 5); title('{name}: linear closed loop from theta = 0.1 rad (no limits)');
"""


#: The .mat header's text (116 bytes): savemat's, without its time of creation, so that the same
#: export writes the same bytes (and an export again over its own files is no change).
MAT_HEADER = f"MATLAB 5.0 MAT-file Platform: {os.name}, Created by: segctrl export".encode("ascii").ljust(116, b" ")


def mat_bytes(data: dict[str, Any]) -> bytes:
    """``data`` as a MATLAB 5 .mat file (``scipy.io.savemat``), the header's text :data:`MAT_HEADER`."""
    from scipy.io import savemat

    buf = io.BytesIO()
    savemat(buf, data, oned_as="column")
    raw = buf.getvalue()
    return MAT_HEADER + raw[len(MAT_HEADER):]


def export_matlab(design: Any, out_dir: str | os.PathLike[str], *, name: str | None = None,
                  force: bool = False) -> dict[str, Any]:
    """Write ``NAME.mat`` and ``NAME_closed_loop.m`` into ``out_dir`` (atomically).

    Parameters
    ----------
    design : Design
        A parsed design with a linear controller.
    out_dir : str or Path
        Folder (created if missing; an empty path is refused).
    name : str, optional
        File stem; default the design's name as an identifier (a name that is not one is renamed
        with a ``warning:`` line in ``warnings``).
    force : bool
        Replace files in ``out_dir`` that differ from the export's (without it such a file is
        refused and nothing is written).

    Returns
    -------
    dict
        ``files`` (paths written), ``name``, ``controller``, ``n_states``, ``dt``, ``warnings``.

    Raises
    ------
    ParameterError
        An empty ``out_dir`` or ``name``: before any work.
    ExportError
        The controller has no discrete state-space (the MPCs).
    FileAccessError
        The folder cannot be written; a file there that differs from the export's, without ``force``.
    """
    check_out_dir(out_dir)  # before any work
    stem, warnings = export_name(name, design.name)
    ctrl = exportable_controller(design, "matlab")
    warnings += law_warnings(ctrl)
    data = matlab_data(design, ctrl)
    mat, script = f"{stem}.mat", f"{stem}_closed_loop.m"
    files = write_export(out_dir, {mat: mat_bytes(data),
                                   script: _script(stem, mat, data["measurement"] == "sensors")}, force=force)
    dt = float(data["dt"])
    return {"target": "matlab", "name": stem, "controller": data["controller"], "files": files,
            "n_states": int(data["Ac"].shape[0]), "dt": dt,
            "sample_rate_hz": 1.0 / dt if math.isfinite(dt) and dt > 0 else None, "warnings": warnings}
