"""What the double and the single-precision C steps share: the I/O fields, literals, the limits, ``NAME.c``.

Both steps are written into the one skeleton ``templates/linear.c.tmpl`` (state, ``clip``,
``NAME_reset``, ``NAME_init`` and ``NAME_step`` around the step's body); this module fills it.
:mod:`segctrl.export.c_float` (the float step) and :mod:`segctrl.export.c_linear` (the double
step, the header, the README) import from here, never from each other.

Template fields that hold lines (a "block") end with a newline or are empty, so a block that is
not there leaves no blank line.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from segctrl.export.common import ExportError
from segctrl.export.template import render
from segctrl.sensors.model import SENSOR_CHANNELS

__all__ = ["INT_FIELDS", "PRECISIONS", "SENSOR_W_DOCS", "SENSOR_W_FIELDS", "U_DOCS", "U_FIELDS", "W_DOCS",
           "W_FIELDS", "actuator_lines", "block", "c_array", "c_literal", "c_source", "input_fields", "limit_steps",
           "phrase"]

PRECISIONS = ("double", "single")
W_FIELDS = ("x", "x_dot", "theta", "theta_dot", "speed_command")
W_DOCS = ("position (m)", "forward speed (m/s)", "pitch, forward positive (rad)", "pitch rate (rad/s)",
          "speed command (m/s)")
#: The input of a loop on the sensors (a linear controller joined with its linear estimator).
#: The encoder comes as its count (``int32_t``); the step's travel per count turns it into the sensor
#: model's wheel travel (m).
SENSOR_W_FIELDS = ("encoder_counts", *(name for name, _ in SENSOR_CHANNELS[1:]), "speed_command")
SENSOR_W_DOCS = ("encoder count, signed 32 bit: wheel travel R * wheel angle = count * ENCODER_STEP (m)",
                 "pitch rate from the gyro, as read: bias included (rad/s)",
                 "accelerometer, specific force along the body's forward axis (m/s^2)",
                 "accelerometer, specific force along the body axis (m/s^2)", "speed command (m/s)")
#: The input fields that are integers (``int32_t``), not reals.
INT_FIELDS = ("encoder_counts",)
U_FIELDS = ("F_T", "beta")
U_DOCS = ("thrust F_T (N), after the limits", "lean offset beta (rad), after the limits")

#: A float's C literal in the step's precision.
Literal = Callable[[float], str]


def c_literal(value: float, precision: str = "double") -> str:
    """``value`` as a C floating literal that reads back exactly (double) or as the same float (single)."""
    v = float(value)
    if not math.isfinite(v):
        raise ExportError(f"constant {v!r}: only finite constants can be written to C")
    if precision == "single":
        text = str(np.float32(v))  # the shortest decimal that reads back as the same float
        return (text if any(c in text for c in ".e") else text + ".0") + "f"
    return repr(v)


def c_array(name: str, values: Any, ctype: str = "double") -> str:
    """A ``static const`` C array ``name`` of ``values`` (flattened), six per line, for a template's data block.

    Parameters
    ----------
    name : str
        The C name of the array.
    values : array_like
        Its values; an empty one gives a comment (C has no empty arrays).
    ctype : {"double", "int"}
        Element type: doubles as literals that read back exactly, or integers.

    Returns
    -------
    str
        ``static const <ctype> <name>[<size>] = {...};``.

    Raises
    ------
    ExportError
        A non-finite double (C has no literal for it).
    """
    flat = np.asarray(values).ravel()
    if flat.size == 0:
        return f"/* {name}: empty */"
    if ctype == "double":
        items = [c_literal(v) for v in flat.astype(float)]
    else:
        items = [str(int(v)) for v in flat]
    body = ",\n    ".join(", ".join(items[i:i + 6]) for i in range(0, len(items), 6))
    return f"static const {ctype} {name}[{flat.size}] = {{\n    {body}\n}};"


def block(lines: Iterable[str]) -> str:
    """Lines as a template block: each ends with a newline; no lines, no text."""
    return "".join(f"{line}\n" for line in lines)


def phrase(name: str, /, **fields: str) -> str:
    """A one-line template filled as a phrase inside another line (its file's final newline dropped)."""
    return render(name, **fields).removesuffix("\n")


def actuator_lines(mag: list[float], rate_step: list[float], lit: Literal) -> list[str]:
    """The C step's actuator statements, as the engine applies them: the rate limit from the last applied
    input (none at the first sample), then the magnitude limit, from ``u`` into ``u_sat``.

    Parameters
    ----------
    mag : list of float
        |F_T| (N) and |beta| (rad) limits; inf for none.
    rate_step : list of float
        The largest change per sample (N, rad): rate limit times dt; inf for none.
    lit : callable
        A float's C literal in the step's precision.

    Returns
    -------
    list of str
        Indented C lines.
    """
    out = []
    for i in range(2):
        src = f"u[{i}]"
        if math.isfinite(rate_step[i]):
            step = lit(rate_step[i])
            out.append(f"    u_sat[{i}] = have_prev ? clip({src}, u_prev[{i}] - {step}, u_prev[{i}] + {step}) : {src};")
            src = f"u_sat[{i}]"
        if math.isfinite(mag[i]):
            out.append(f"    u_sat[{i}] = clip({src}, -{lit(mag[i])}, {lit(mag[i])});")
        elif src != f"u_sat[{i}]":
            out.append(f"    u_sat[{i}] = {src};")
    return out


def limit_steps(limits: Any, dt: float) -> tuple[list[float], list[float]]:
    """The input limits as the C step applies them: magnitudes and the largest change per sample.

    Parameters
    ----------
    limits : InputLimits-like
        ``thrust_max`` (N), ``beta_max`` (rad), ``thrust_rate_max`` (N/s), ``beta_rate_max``
        (rad/s); inf for none.
    dt : float
        Sample time (s).

    Returns
    -------
    mag, rate_step : list of float
        [|F_T| (N), |beta| (rad)] and, as the engine, rate times dt [N, rad].
    """
    mag = [float(limits.thrust_max), float(limits.beta_max)]
    rate_step = [float(limits.thrust_rate_max) * dt, float(limits.beta_rate_max) * dt]
    return mag, rate_step


def input_fields(form: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The ``NAME_input`` fields of a form and their documentation (with units): the four states and the
    speed command, or for a loop on an estimator (``meta["measurement"] == "sensors"``) the sensor vector
    [encoder, gyro, accel_t, accel_n] and the speed command."""
    if form.meta.get("measurement") == "sensors":
        return SENSOR_W_FIELDS, SENSOR_W_DOCS
    return W_FIELDS, W_DOCS


def c_source(n: str, precision: str, body: dict[str, str]) -> str:
    """``NAME.c``: the skeleton ``linear.c.tmpl`` around a step's ``body``.

    Parameters
    ----------
    n : str
        The C prefix.
    precision : {"double", "single"}
        For the banner.
    body : dict of str
        The step's fields of the skeleton: ``real`` (its C type), ``zero`` (0 as its literal), and the
        blocks ``types``, ``state``, ``counter_decl``, ``helpers``, ``resets``, ``counter_reset``,
        ``step``, ``counter_store``.
    """
    return render("linear.c.tmpl", n=n, precision=precision, **body)
