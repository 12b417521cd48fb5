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
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from segctrl.export.common import ExportError, c_identifier
from segctrl.sensors.model import SENSOR_CHANNELS

__all__ = ["INT_FIELDS", "PRECISIONS", "SENSOR_W_FIELDS", "actuator_lines", "c_literal", "generate_c", "input_fields",
           "lifecycle_lines", "limit_steps"]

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


def c_literal(value: float, precision: str = "double") -> str:
    """``value`` as a C floating literal that reads back exactly (double) or as the same float (single)."""
    v = float(value)
    if not math.isfinite(v):
        raise ExportError(f"constant {v!r}: only finite constants can be written to C")
    if precision == "single":
        text = str(np.float32(v))  # the shortest decimal that reads back as the same float
        return (text if any(c in text for c in ".e") else text + ".0") + "f"
    return repr(v)



def actuator_lines(mag: list[float], rate_step: list[float], lit: Any) -> list[str]:
    """The C step's actuator block, as the engine applies it: the rate limit from the last applied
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
    out = ["    /* 2. actuator: rate limit from the last applied input (none at the first sample), then magnitude */"]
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


def lifecycle_lines(n: str, state_resets: list[str], lit: Any, *, sensed: bool = False) -> list[str]:
    """The C library's ``NAME_reset`` and ``NAME_init``, and the opening of ``NAME_step``.

    Parameters
    ----------
    n : str
        The C identifier (the functions' prefix).
    state_resets : list of str
        The indented lines that set the controller state to its initial value.
    lit : callable
        A float's C literal in the step's precision.
    sensed : bool
        The loop reads the encoder's count: the reset also clears the last count ``n_prev``.

    Returns
    -------
    list of str
    """
    out = [f"void {n}_reset(void)", "{", *state_resets,
           f"    u_prev[0] = {lit(0.0)};", f"    u_prev[1] = {lit(0.0)};", "    have_prev = 0;"]
    if sensed:
        out.append("    n_prev = 0;")
    return [*out, "}", "", f"void {n}_init(void)", "{", f"    {n}_reset();", "}", "",
            f"void {n}_step(const {n}_input *in, {n}_output *out)", "{"]

def input_fields(form: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The ``NAME_input`` fields of a form and their documentation (with units): the four states and the
    speed command, or for a loop on an estimator (``meta["measurement"] == "sensors"``) the sensor vector
    [encoder, gyro, accel_t, accel_n] and the speed command."""
    if form.meta.get("measurement") == "sensors":
        return SENSOR_W_FIELDS, SENSOR_W_DOCS
    return W_FIELDS, W_DOCS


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


def _double_source(form: Any, limits: Any, n: str, fields: tuple[str, ...], sensed: bool,
                   encoder_step: float | None) -> list[str]:
    """The lines of the double-precision ``NAME.c`` after its ``#include``: numpy's operations in numpy's order
    (the encoder's count times the travel per count is the sensor model's reading to the bit)."""
    precision = "double"
    lit = lambda v: c_literal(v, precision)  # noqa: E731
    nz = form.n_states
    dt = float(form.dt)
    mag, rate_step = limit_steps(limits, dt)
    has_aw = bool(np.any(form.Aw != 0))
    has_bz = bool(np.any(form.bz != 0))
    lines: list[str] = []
    add = lines.append
    add("")
    if nz:
        add(f"static {n}_real z[{nz}];            /* controller state */")
    add(f"static {n}_real u_prev[2];         /* last applied input (rate limit) */")
    add("static int have_prev;              /* 0 until the first sample after reset */")
    add("")
    add(f"static {n}_real clip({n}_real v, {n}_real lo, {n}_real hi)")
    add("{")
    add("    return v < lo ? lo : (v > hi ? hi : v);")
    add("}")
    add("")
    lines += lifecycle_lines(n, [f"    z[{i}] = {lit(form.z0[i])};" for i in range(nz)], lit)
    reads = [f"(double)in->{f} * {lit(float(encoder_step))}" if f in INT_FIELDS else f"in->{f}"  # type: ignore[arg-type]
             for f in fields]
    add(f"    const {n}_real w[5] = {{{', '.join(reads)}}};")
    add(f"    {n}_real u[2], u_sat[2];")
    if nz:
        add(f"    {n}_real z_next[{nz}];")
        add("    int i;")
    add("    (void)w; /* a controller may read none of them (open loop) */")
    add("    /* 1. u = Dc w + u0 + Cc z */")
    def group(*sums: str) -> str:  # (((a) + (b)) + (c)): numpy's order, each product sum on its own
        out = sums[0]
        for s in sums[1:]:
            out = f"({out}) + ({s})"
        return out

    for i in range(2):
        parts = [_sum([(form.Dc[i, j], f"w[{j}]") for j in range(5)], precision)]
        if form.u0[i] != 0:
            parts.append(lit(form.u0[i]))
        if nz and np.any(form.Cc[i] != 0):
            parts.append(_sum([(form.Cc[i, j], f"z[{j}]") for j in range(nz)], precision))
        add(f"    u[{i}] = {group(*parts)};")
    for line in actuator_lines(mag, rate_step, lit):
        add(line)
    if nz:
        add("    /* 3. z+ = Ac z + Bc w + Aw (u_sat - u) + bz */")
        for i in range(nz):
            parts = [_sum([(form.Ac[i, j], f"z[{j}]") for j in range(nz)], precision)]
            if np.any(form.Bc[i] != 0):
                parts.append(_sum([(form.Bc[i, j], f"w[{j}]") for j in range(5)], precision))
            if has_aw and np.any(form.Aw[i] != 0):
                parts.append(_sum([(form.Aw[i, j], f"(u_sat[{j}] - u[{j}])") for j in range(2)], precision))
            if has_bz and form.bz[i] != 0:
                parts.append(lit(form.bz[i]))
            add(f"    z_next[{i}] = {group(*parts)};")
        add(f"    for (i = 0; i < {nz}; ++i) z[i] = z_next[i];")
    add("    /* 4. output */")
    add("    u_prev[0] = u_sat[0];")
    add("    u_prev[1] = u_sat[1];")
    add("    have_prev = 1;")
    add("    out->F_T = u_sat[0];")
    add("    out->beta = u_sat[1];")
    add("}")
    return lines


def generate_c(form: Any, limits: Any, name: str, *, precision: str = "double",
               description: str = "", encoder_step: float | None = None,
               float_mode: str = "dot2") -> dict[str, str]:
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

    Returns
    -------
    dict
        ``NAME.h``, ``NAME.c``, ``example_main.c``, ``README.md``.
    """
    if precision not in PRECISIONS:
        raise ExportError(f"precision = {precision!r}: expected one of {', '.join(PRECISIONS)}")
    _check(form)
    n = c_identifier(name)
    N = n.upper()
    real = "double" if precision == "double" else "float"
    lit = lambda v: c_literal(v, precision)  # noqa: E731
    nz = form.n_states
    dt = float(form.dt)
    mag, rate_step = limit_steps(limits, dt)
    has_aw = bool(np.any(form.Aw != 0))
    fields, docs = input_fields(form)
    w_list = ", ".join(fields)
    sensed = fields == SENSOR_W_FIELDS
    if sensed and not (encoder_step is not None and math.isfinite(float(encoder_step)) and float(encoder_step) > 0):
        raise ExportError(f"encoder_step = {encoder_step!r}: a loop on the sensors reads the encoder's count and "
                          "needs the wheel travel per count (m, > 0)")
    step = float(encoder_step) if encoder_step is not None else math.nan  # used only when sensed
    what = (f"Linear controller with its estimator on the sensors, {nz} state(s) "
            f"({form.meta.get('controller_states', '?')} controller, {form.meta.get('estimator_states', '?')} "
            "estimator)") if sensed else f"Discrete linear controller, {nz} state(s)"

    limit_macros = "\n".join(
        f"#define {N}_{key} {lit(v)}   /* {what} */" if math.isfinite(v) else f"/* {what}: none */"
        for key, v, what in (("THRUST_MAX", mag[0], "|F_T| limit (N)"), ("BETA_MAX", mag[1], "|beta| limit (rad)")))
    enc_macro = (f"\n#define {N}_ENCODER_STEP {lit(step)}   /* wheel travel per encoder count (m) */"
                 if sensed else "")
    stdint = "\n#include <stdint.h>\n" if sensed else ""

    def field_line(f: str, d: str) -> str:
        ctype = "int32_t" if f in INT_FIELDS else f"{n}_real"
        return f'    {ctype} {f};{" " * max(1, 14 - len(f))}/* {d} */'

    header = f"""/* {n}.h -- generated by segctrl export --target c ({precision} precision). Do not edit.
 * {description or 'segctrl controller'}
 * {what}, sample time {dt!r} s ({1.0 / dt:g} Hz).
 * Call {n}_init() once, {n}_reset() before a run, {n}_step() once per sample period.
 * C99, no dynamic memory, no dependencies beyond the C standard headers. Not reentrant:
 * the controller state is static in {n}.c (one controller per program). */
#ifndef {N}_H
#define {N}_H
{stdint}
#ifdef __cplusplus
extern "C" {{
#endif

typedef {real} {n}_real;

#define {N}_DT {lit(dt)}          /* sample time (s) */
#define {N}_N_STATES {nz}
{limit_macros}{enc_macro}

/* {'Sensor readings' if sensed else 'Measurements'} and command at this sample. */
typedef struct {{
{chr(10).join(field_line(f, d) for f, d in zip(fields, docs, strict=True))}
}} {n}_input;

/* Plant input to apply (zero-order hold) until the next sample. */
typedef struct {{
{chr(10).join(f'    {n}_real {f};{" " * (14 - len(f))}/* {d} */' for f, d in zip(U_FIELDS, U_DOCS, strict=True))}
}} {n}_output;

void {n}_init(void);
void {n}_reset(void);
void {n}_step(const {n}_input *in, {n}_output *out);

#ifdef __cplusplus
}}
#endif

#endif /* {N}_H */
"""
    lines: list[str] = []
    add = lines.append
    add(f"/* {n}.c -- generated by segctrl export --target c ({precision} precision). Do not edit. */")
    add(f'#include "{n}.h"')
    if precision == "single":
        from segctrl.export.c_float import float_source

        lines += float_source(form, limits, n, sensed=sensed, encoder_step=encoder_step, mode=float_mode)
    else:
        lines += _double_source(form, limits, n, fields, sensed, encoder_step)
    source = "\n".join(lines) + "\n"
    sample_read = ("in->encoder_counts = 0; in->gyro = (k == 0) ? 0.1 : 0.0; in->accel_t = 0; in->accel_n = 9.81; "
                   "in->speed_command = 0;") if sensed else \
        "in->x = 0; in->x_dot = 0; in->theta = (k == 0) ? 0.1 : 0.0; in->theta_dot = 0; in->speed_command = 0;"
    main = f"""/* example_main.c -- a minimal main loop around {n}_step (generated by segctrl export). */
#include <stdio.h>
#include "{n}.h"

/* Replace these two with the vehicle's sensor read-out and actuator commands. */
static void read_sensors({n}_input *in, int k)
{{
    {sample_read}
}}

static void apply_inputs(const {n}_output *out, int k)
{{
    if (k < 3) printf("k = %d: F_T = %.6f N, beta = %.6f rad\\n", k, (double)out->F_T, (double)out->beta);
}}

int main(void)
{{
    {n}_input in;
    {n}_output out;
    int k;
    {n}_init();
    for (k = 0; k < 100; ++k) {{      /* on the vehicle: once per {N}_DT seconds, from a timer */
        read_sensors(&in, k);
        {n}_step(&in, &out);
        apply_inputs(&out, k);
    }}
    return 0;
}}
"""
    rates = ", ".join(f"{u}: {'none' if not math.isfinite(r) else f'{r / dt:g} per s'}"
                      for u, r in zip(U_FIELDS, rate_step, strict=True))
    units = "m, rad/s, m/s^2, m/s^2" if sensed else "m, m/s, rad, rad/s"
    sensor_note = ("\nThe estimator runs inside the step: feed it the raw sensor readings (the gyro with its bias, the "
                   "encoder's count as a signed 32-bit integer -- a 16-bit hardware counter extended by its wrapped "
                   "differences --, the accelerometer as read), not estimated states. The estimator "
                   "is advanced with the input *after* the limits, so a saturated actuator does not corrupt the "
                   f"estimate. The count's travel is `count * {N}_ENCODER_STEP` = count * {step:.9g} m"
                   ".") if sensed else ""
    if precision == "single":
        build_note = ("\n\nSingle precision: every operation is a float operation (for an FPU without double). The "
                      "step is realized so that float rounding stays at the I/O's: each sum of products is "
                      "compensated (TwoSum, Dekker's TwoProduct: each rounding error summed beside it), each state "
                      "is a float pair (hi + lo)" + (", the state is kept relative to the last encoder count (the "
                                                     "count difference is exact; the last count, a float, is exact "
                                                     "within +-2^24 counts)" if sensed else "")
                      + ". These need IEEE float arithmetic evaluated as written: **do not** build with "
                      "`-ffast-math`, and keep fused multiply-add contraction off (`-ffp-contract=off`, the default "
                      "under `-std=c99`; on GCC for ARM in GNU mode add it explicitly).")
    else:
        build_note = ""
    enc_note = f" (the encoder's entry of w is the travel `encoder_counts * {N}_ENCODER_STEP`, m)" if sensed else ""
    readme = f"""# {n}: generated C controller

{description or 'A segctrl controller'}; generated by `segctrl export --target c --precision {precision}`.
{what}, run at a fixed **sample time of {dt:g} s ({1.0 / dt:g} Hz)**.{sensor_note}

## Files
- `{n}.h`, `{n}.c`: the library (C99; no dynamic memory; no library beyond the C standard headers).
- `example_main.c`: a minimal main loop.

Build: `cc -std=c99 -O2 -c {n}.c` and link `{n}.o` into the firmware.{build_note}

## I/O contract
`void {n}_step(const {n}_input *in, {n}_output *out)`, once per sample period, with
`{n}_real` = `{real}`:

| input field | meaning |
|---|---|
{chr(10).join(f'| `{f}` | {d} |' for f, d in zip(fields, docs, strict=True))}

| output field | meaning |
|---|---|
{chr(10).join(f'| `{f}` | {d} |' for f, d in zip(U_FIELDS, U_DOCS, strict=True))}

Angles are measured from the vertical, forward positive (the rider leaning forward has theta > 0).
Apply the outputs at once and hold them until the next sample (zero-order hold).

`{n}_init()` once at start-up; `{n}_reset()` before every run (the state goes back to its initial value
and the first sample after it has no rate limit).

## What the step applies
1. `u = Cc z + Dc w + u0`, `w = [{w_list}]`{enc_note};
2. rate limits from the last applied input ({rates}; none at the first sample after reset), then
   magnitude limits |F_T| <= {mag[0]:g} N, |beta| <= {mag[1]:g} rad;
3. the state update `z+ = Ac z + Bc w + Aw (u_sat - u) + bz` ({'with' if has_aw else 'no'} anti-windup);
4. the limited input is returned.

This is, sample for sample, what segctrl's closed-loop engine applies; `segctrl sil` compiles this code and
runs it on the nonlinear plant beside the Python controller.

## Minimal main loop
```c
#include "{n}.h"
int main(void) {{
    {n}_input in; {n}_output out;
    {n}_init();
    for (;;) {{
        wait_for_next_tick();              /* every {dt:g} s */
        read_sensors(&in);                 /* {units}; speed command m/s */
        {n}_step(&in, &out);
        set_thrust(out.F_T);               /* N */
        set_lean(out.beta);                /* rad */
    }}
}}
```
"""
    return {f"{n}.h": header, f"{n}.c": source, "example_main.c": main, "README.md": readme}
