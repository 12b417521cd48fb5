r"""C99 code for any linear controller: a :class:`~segctrl.controllers.base.DiscreteLinearForm` and its limits.

The generated library is what the closed-loop engine (:mod:`segctrl.simulate.kernel`) runs,
sample for sample, in the same order:

1. ``u = Dc w + u0 + Cc z`` with ``w = [x, x_dot, theta, theta_dot, speed_command]``;
2. the actuator: ``u_r = clip(u, u_prev - rate dt, u_prev + rate dt)`` from the last applied
   input (no rate limit at the first sample after reset), then ``u_sat = clip(u_r, -max, max)``;
3. the state update with back-calculation anti-windup:
   ``z+ = Ac z + Bc w + Aw (u_sat - u) + bz``;
4. ``u_sat`` is the output (and the next ``u_prev``).

Files: ``NAME.h`` (I/O structs, ``NAME_init``, ``NAME_reset``, ``NAME_step``, the sample
time), ``NAME.c`` (static state, no dynamic memory, no library beyond the C standard's
headers -- and not even libm), ``example_main.c`` (a minimal main loop) and ``README.md``
(the I/O contract). The matrices are unrolled into straight-line code without the zero
terms (an exact simplification: adding ``0 * w`` changes no finite sum), with every
constant written as the shortest decimal that reads back as the same double (or float with
``precision = "single"``, where the whole step then runs in float).

The C text is in the template files ``templates/linear*.tmpl`` (:mod:`segctrl.export.template`);
this module computes what fills them: the rows of the step, the I/O members, the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from segctrl.export.c_float import float_body
from segctrl.export.c_parts import (
    INT_FIELDS,
    PRECISIONS,
    SENSOR_W_FIELDS,
    U_DOCS,
    U_FIELDS,
    W_DOCS,
    W_FIELDS,
    actuator_lines,
    block,
    c_literal,
    c_source,
    input_fields,
    limit_steps,
    phrase,
)
from segctrl.export.common import ExportError, c_identifier
from segctrl.export.template import render

__all__ = ["INT_FIELDS", "PRECISIONS", "SENSOR_W_FIELDS", "U_DOCS", "U_FIELDS", "W_DOCS", "W_FIELDS",
           "actuator_lines", "c_literal", "generate_c", "input_fields", "limit_steps"]

#: The example's readings at sample k, by input field (a 0.1 rad tilt, or gyro rate, at the first sample).
SAMPLE_READINGS = {"x": "0", "x_dot": "0", "theta": "(k == 0) ? 0.1 : 0.0", "theta_dot": "0", "speed_command": "0",
                   "encoder_counts": "0", "gyro": "(k == 0) ? 0.1 : 0.0", "accel_t": "0", "accel_n": "9.81"}


def _sum(terms: list[tuple[float, str]], precision: str, lead: str | None = None) -> str:
    """``lead + c1 * a1 + c2 * a2 ...`` skipping zero coefficients; ``0`` if nothing is left."""
    parts: list[str] = [] if lead is None else [lead]
    for coef, arg in terms:
        if coef == 0.0:
            continue
        mag = c_literal(abs(coef), precision)
        sign = "-" if coef < 0 else "+"
        if not parts:
            parts.append(f"{'-' if coef < 0 else ''}{mag} * {arg}")
        else:
            parts.append(f"{sign} {mag} * {arg}")
    if not parts:
        return c_literal(0.0, precision)
    return " ".join(parts)


def _check(form: Any) -> None:
    for name in ("Ac", "Bc", "Cc", "Dc", "u0", "Aw", "z0", "bz"):
        M = np.asarray(getattr(form, name), dtype=float)
        if not np.all(np.isfinite(M)):
            raise ExportError(f"controller form: {name} has non-finite entries; it cannot be written to C")


def _group(*sums: str) -> str:
    """``((a) + (b)) + (c)``: numpy's order of a row's sums, each product sum on its own."""
    out = sums[0]
    for s in sums[1:]:
        out = f"({out}) + ({s})"
    return out


def _u_rows(form: Any, lit: Any) -> list[str]:
    """``u = Dc w + u0 + Cc z``, in numpy's order."""
    nz = form.n_states
    out = []
    for i in range(2):
        parts = [_sum([(form.Dc[i, j], f"w[{j}]") for j in range(5)], "double")]
        if form.u0[i] != 0:
            parts.append(lit(form.u0[i]))
        if nz and np.any(form.Cc[i] != 0):
            parts.append(_sum([(form.Cc[i, j], f"z[{j}]") for j in range(nz)], "double"))
        out.append(f"    u[{i}] = {_group(*parts)};")
    return out


def _update(form: Any, lit: Any) -> str:
    """The state update block ``z+ = Ac z + Bc w + Aw (u_sat - u) + bz`` (none without a state)."""
    nz = form.n_states
    if not nz:
        return ""
    has_aw, has_bz = bool(np.any(form.Aw != 0)), bool(np.any(form.bz != 0))
    rows = []
    for i in range(nz):
        parts = [_sum([(form.Ac[i, j], f"z[{j}]") for j in range(nz)], "double")]
        if np.any(form.Bc[i] != 0):
            parts.append(_sum([(form.Bc[i, j], f"w[{j}]") for j in range(5)], "double"))
        if has_aw and np.any(form.Aw[i] != 0):
            parts.append(_sum([(form.Aw[i, j], f"(u_sat[{j}] - u[{j}])") for j in range(2)], "double"))
        if has_bz and form.bz[i] != 0:
            parts.append(lit(form.bz[i]))
        rows.append(f"    z_next[{i}] = {_group(*parts)};")
    return render("linear_update.c.tmpl", rows=block(rows), nz=str(nz))


def _double_body(form: Any, limits: Any, n: str, fields: tuple[str, ...], encoder_step: float | None) -> dict[str, str]:
    """The fields of ``NAME.c``'s skeleton for the double step: numpy's operations in numpy's order (the
    encoder's count times the travel per count is the sensor model's reading to the bit)."""
    lit = lambda v: c_literal(v, "double")  # noqa: E731
    nz = form.n_states
    mag, rate_step = limit_steps(limits, float(form.dt))
    reads = [f"(double)in->{f} * {lit(float(encoder_step))}" if f in INT_FIELDS else f"in->{f}"  # type: ignore[arg-type]
             for f in fields]
    local = [f"    {n}_real z_next[{nz}];", "    int i;"] if nz else []
    step = render("linear_step_double.c.tmpl", n=n, reads=", ".join(reads), locals=block(local),
                  u_rows=block(_u_rows(form, lit)), actuator=block(actuator_lines(mag, rate_step, lit)),
                  update=_update(form, lit))
    state = [f"static {n}_real z[{nz}];            /* controller state */"] if nz else []
    return {"real": f"{n}_real", "zero": lit(0.0), "types": "", "state": block(state), "counter_decl": "",
            "helpers": "", "resets": block(f"    z[{i}] = {lit(form.z0[i])};" for i in range(nz)),
            "counter_reset": "", "step": step, "counter_store": ""}


@dataclass(frozen=True)
class _Library:
    """What the header, the example and the README of one export say."""

    n: str
    precision: str
    description: str
    form: Any
    mag: list[float]
    rate_step: list[float]
    fields: tuple[str, ...]
    docs: tuple[str, ...]
    encoder_step: float
    output: Any = None  # segctrl.export.units.OutputUnits of the first output; None: the thrust F_T (N)

    @property
    def out0(self) -> tuple[str, str, str, str, str]:
        """The first output's member, documentation, unit, actuator call and limit macro."""
        o = self.output
        if o is None:
            return U_FIELDS[0], U_DOCS[0], "N", "set_thrust", "THRUST_MAX"
        return o.field, o.doc, o.unit, o.setter, o.macro

    @property
    def N(self) -> str:
        """The macros' prefix."""
        return self.n.upper()

    @property
    def sensed(self) -> bool:
        return self.fields == SENSOR_W_FIELDS

    @property
    def real(self) -> str:
        return "double" if self.precision == "double" else "float"

    @property
    def dt(self) -> float:
        return float(self.form.dt)

    def lit(self, v: float) -> str:
        return c_literal(v, self.precision)

    @property
    def what(self) -> str:
        nz, meta = self.form.n_states, self.form.meta
        if self.sensed:
            return (f"Linear controller with its estimator on the sensors, {nz} state(s) "
                    f"({meta.get('controller_states', '?')} controller, {meta.get('estimator_states', '?')} estimator)")
        return f"Discrete linear controller, {nz} state(s)"


def _macros(lib: _Library) -> list[str]:
    """The header's limits (and the encoder's travel per count) as macros."""
    out = [f"#define {lib.N}_{key} {lib.lit(v)}   /* {what} */" if math.isfinite(v) else f"/* {what}: none */"
           for key, v, what in ((lib.out0[4], lib.mag[0], f"|{lib.out0[0]}| limit ({lib.out0[2]})"),
                                ("BETA_MAX", lib.mag[1], "|beta| limit (rad)"))]
    if lib.sensed:
        step = lib.lit(lib.encoder_step)
        out.append(f"#define {lib.N}_ENCODER_STEP {step}   /* wheel travel per encoder count (m) */")
    return out


def _member(ctype: str, field: str, doc: str) -> str:
    """A struct member with its documentation, the comments aligned."""
    return f'    {ctype} {field};{" " * max(1, 14 - len(field))}/* {doc} */'


def _header(lib: _Library) -> str:
    n = lib.n
    inputs = [_member("int32_t" if f in INT_FIELDS else f"{n}_real", f, d)
              for f, d in zip(lib.fields, lib.docs, strict=True)]
    outputs = [_member(f"{n}_real", f, d) for f, d in zip((lib.out0[0], U_FIELDS[1]), (lib.out0[1], U_DOCS[1]),
                                                          strict=True)]
    return render("linear.h.tmpl", n=n, N=lib.N, precision=lib.precision,
                  description=lib.description or "segctrl controller", what=lib.what, dt=repr(lib.dt),
                  hz=f"{1.0 / lib.dt:g}", includes="#include <stdint.h>\n\n" if lib.sensed else "", real=lib.real,
                  dt_literal=lib.lit(lib.dt), nz=str(lib.form.n_states), macros=block(_macros(lib)),
                  input_kind="Sensor readings" if lib.sensed else "Measurements", input_members=block(inputs),
                  output_members=block(outputs))


def _example_main(lib: _Library) -> str:
    sample_read = " ".join(f"in->{f} = {SAMPLE_READINGS[f]};" for f in lib.fields)
    return render("linear_example_main.c.tmpl", n=lib.n, N=lib.N, sample_read=sample_read, out0=lib.out0[0],
                  out0_unit=lib.out0[2])


def _table(fields: tuple[str, ...], docs: tuple[str, ...]) -> list[str]:
    return [f"| `{f}` | {d} |" for f, d in zip(fields, docs, strict=True)]


def _readme(lib: _Library) -> str:
    dt, N = lib.dt, lib.N
    rates = ", ".join(f"{u}: {'none' if not math.isfinite(r) else f'{r / dt:g} per s'}"
                      for u, r in zip((lib.out0[0], U_FIELDS[1]), lib.rate_step, strict=True))
    relative = phrase("linear_README_relative.md.tmpl") if lib.sensed else ""
    return render(
        "linear_README.md.tmpl", n=lib.n, description=lib.description or "A segctrl controller",
        precision=lib.precision, what=lib.what, dt=f"{dt:g}", hz=f"{1.0 / dt:g}",
        sensor_note=render("linear_README_sensors.md.tmpl", N=N, step=f"{lib.encoder_step:.9g}") if lib.sensed else "",
        build_note=render("linear_README_single.md.tmpl", relative=relative) if lib.precision == "single" else "",
        real=lib.real, input_rows=block(_table(lib.fields, lib.docs)),
        output_rows=block(_table((lib.out0[0], U_FIELDS[1]), (lib.out0[1], U_DOCS[1]))),
        w_list=", ".join(lib.fields), encoder_note=phrase("linear_README_encoder.md.tmpl", N=N) if lib.sensed else "",
        rates=rates, thrust_max=f"{lib.mag[0]:g}", beta_max=f"{lib.mag[1]:g}", out0=lib.out0[0],
        out0_unit=lib.out0[2], out0_setter=lib.out0[3],
        windup="with" if bool(np.any(lib.form.Aw != 0)) else "no",
        units="m, rad/s, m/s^2, m/s^2" if lib.sensed else "m, m/s, rad, rad/s")


def generate_c(form: Any, limits: Any, name: str, *, precision: str = "double",
               description: str = "", encoder_step: float | None = None,
               float_mode: str = "dot2", output: Any = None) -> dict[str, str]:
    """The C library of a linear controller: ``{file name: text}``.

    Parameters
    ----------
    form : DiscreteLinearForm
        The controller (any linear one, of any state dimension).
    limits : InputLimits
        Magnitude and rate limits the step applies (as the engine's actuator does).
    name : str
        Prefix of every exported symbol and of the file names (made a C identifier).
    precision : {"double", "single"}
        Arithmetic and I/O type (``double`` or ``float``).
    description : str
        One line for the header comment.
    encoder_step : float, optional
        Wheel travel per encoder count (m): required for a loop on the sensors, whose input is the
        count (``encoder_counts``).
    float_mode : {"dot2", "plain"}
        Single precision only: the compensated float realization of :mod:`segctrl.export.c_float`
        (the default), or a direct float transcription (for comparison).
    output : OutputUnits, optional
        The first output's name and unit (:mod:`segctrl.export.units`; ``form`` and ``limits``
        already scaled to it); None: the thrust F_T (N).

    Returns
    -------
    dict
        ``NAME.h``, ``NAME.c``, ``example_main.c``, ``README.md``.
    """
    if precision not in PRECISIONS:
        raise ExportError(f"precision = {precision!r}: expected one of {', '.join(PRECISIONS)}")
    _check(form)
    n = c_identifier(name)
    fields, docs = input_fields(form)
    sensed = fields == SENSOR_W_FIELDS
    if sensed and not (encoder_step is not None and math.isfinite(float(encoder_step)) and float(encoder_step) > 0):
        raise ExportError(f"encoder_step = {encoder_step!r}: a loop on the sensors reads the encoder's count and "
                          "needs the wheel travel per count (m, > 0)")
    mag, rate_step = limit_steps(limits, float(form.dt))
    lib = _Library(n, precision, description, form, mag, rate_step, fields, docs,
                   float(encoder_step) if encoder_step is not None else math.nan, output)  # step: only when sensed
    if precision == "single":
        body = float_body(form, limits, sensed=sensed, encoder_step=encoder_step, mode=float_mode)
    else:
        body = _double_body(form, limits, n, fields, encoder_step)
    return {f"{n}.h": _header(lib), f"{n}.c": c_source(n, precision, {**body, "out0": lib.out0[0]}),
            "example_main.c": _example_main(lib),
            "README.md": _readme(lib)}
