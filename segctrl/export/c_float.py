r"""The single-precision step: float arithmetic only, realized so that float rounding stays at the I/O's.

``segctrl export --precision single`` targets a processor with a single-precision FPU and no double
(a Cortex-M4F class microcontroller): every operation of the step is a float operation. A direct
transcription of the :class:`~segctrl.controllers.base.DiscreteLinearForm` loses far more than the
float I/O does on the loops on the sensors: their sums of products of gains of thousands with
states of tens cancel to an input of a few newtons, their filter states integrate (eigenvalues
near 1), and the encoder's absolute travel (50 m on the ride) is off by 2e-6 m in a float. The
closed loop then wanders ~1e-5 m from the Python one until a quantized encoder edge is read one
sample apart and the loop answers that count.

This realization (all in float):

* the encoder is an ``int32_t`` count; the loop's state is kept relative to the last reading
  (:mod:`segctrl.export.c_realize`), so it takes the exact integer difference of counts, and the
  travel per count is folded into the gains once;
* every sum of products is compensated: each product's rounding error (Dekker's TwoProduct, the
  gain split at generation, the reading split in the step) and each addition's (Knuth's TwoSum)
  are summed beside it, and each gain carries its own float residual (``k = kh + kl + kr``), so a
  row is as accurate as in twice the float precision;
* every state is a float pair ``z + zl`` (hi and lo, renormalized after each update), so the
  states that integrate do not accumulate the float rounding of their increments;
* the input is one float (the output's type): the only rounding the loop sees is that of the I/O.

The error-free transformations need IEEE float arithmetic evaluated as written: no fused
multiply-add contraction (``-ffp-contract=off``, the default under ``-std=c99``) and no
``-ffast-math``. The cost is about ten float operations per term instead of two.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from segctrl.export.c_linear import actuator_lines, c_literal, lifecycle_lines, limit_steps
from segctrl.export.c_realize import encoder_shift
from segctrl.export.common import ExportError

__all__ = ["MODES", "float_source"]

#: How rows are summed: "plain" (a direct float transcription), "dot2" (compensated, this module's).
MODES = ("plain", "dot2")


def _split(k: float) -> tuple[float, float, float, float]:
    """(float k, its upper 12 bits kh, the rest kl, the residual kr = k_double - k) as float32 values."""
    f = np.float32(k)
    t = np.float32(4097.0) * f
    kh = t - (t - f)
    kl = f - kh
    kr = np.float32(k - float(f))
    return float(f), float(kh), float(kl), float(kr)


class _Rows:
    """C statements computing rows of sums of products ``sum k_j x_j`` in a mode."""

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.lit = lambda v: c_literal(v, "single")

    def sum_lines(self, target: str, target_lo: str | None, terms: list[tuple[float, str]],
                  const: float = 0.0) -> list[str]:
        """Lines leaving the row's value in ``target`` (plain) or the pair ``target`` + ``target_lo`` (dot2)."""
        terms = [(float(k), x) for k, x in terms if k != 0.0]
        lit = self.lit
        if self.mode == "plain":
            parts = [lit(const)] if const != 0.0 else []
            for k, x in terms:
                mag = lit(abs(k))
                if not parts:
                    parts.append(f"{'-' if k < 0 else ''}{mag} * {x}")
                else:
                    parts.append(f"{'-' if k < 0 else '+'} {mag} * {x}")
            return [f"{target} = {' '.join(parts) if parts else lit(0.0)};"]
        out = [f"s = {lit(0.0)}; c = {lit(0.0)};"]
        if const != 0.0:
            fc = np.float32(const)
            out.append(f"acc_const(&s, &c, {lit(float(fc))}, {lit(float(np.float32(const - float(fc))))});")
        for k, x in terms:
            f, kh, kl, kr = _split(k)
            if "_lo[" in x:  # the low part of a state or input pair
                out.append(f"acc_lo(&s, &c, {lit(f)}, {x});")
                continue
            if f == 0.0:  # below the float range: its residual is all there is
                out.append(f"acc_small(&s, &c, {lit(kr)}, {x});")
            else:
                out.append(f"acc(&s, &c, {lit(f)}, {lit(kh)}, {lit(kl)}, {lit(kr)}, {x});")
        lo = "" if target_lo is None else f" {target_lo} = c - ({target} - s);"  # the pair, renormalized
        out.append(f"{target} = s + c;{lo}")
        return out


_HELPER_DOC = """
/* Exact transformations: each rounding error recovered (float only; evaluated as written: no -ffast-math, no FMA
 * contraction).
 * The running sum is the pair s + c: each product's and each addition's rounding error goes to c. */"""
_HELPERS = {
    "acc": r"""static void acc(real_t *s, real_t *c, real_t k, real_t kh, real_t kl, real_t kr, real_t x)
{
    /* s + c += (k + kr) * x, with k = kh + kl split at generation (Dekker's TwoProduct) */
    const real_t p = k * x;
    const real_t t = SPLITTER * x;
    const real_t xh = t - (t - x);
    const real_t xl = x - xh;
    const real_t ep = ((kh * xh - p) + kh * xl + kl * xh) + kl * xl;
    const real_t sum = *s + p;          /* Knuth's TwoSum */
    const real_t bb = sum - *s;
    *c += ((*s - (sum - bb)) + (p - bb)) + (ep + kr * x);
    *s = sum;
}""",
    "acc_lo": r"""static void acc_lo(real_t *s, real_t *c, real_t k, real_t x)
{
    *c += k * x;    /* a low part's term: a float's rounding below the sum's, summed with the errors */
    (void)s;
}""",
    "acc_small": r"""static void acc_small(real_t *s, real_t *c, real_t kr, real_t x)
{
    *c += kr * x;   /* a gain below the float range: its residual is all there is */
    (void)s;
}""",
    "acc_const": r"""static void acc_const(real_t *s, real_t *c, real_t k, real_t kr)
{
    const real_t sum = *s + k;          /* s + c += k + kr */
    const real_t bb = sum - *s;
    *c += ((*s - (sum - bb)) + (k - bb)) + kr;
    *s = sum;
}""",
}


def float_source(form: Any, limits: Any, n: str, *, sensed: bool, encoder_step: float | None,
                 mode: str = "dot2") -> list[str]:
    """The lines of ``NAME.c`` after its ``#include`` (state, reset, init, step), all in float.

    Parameters
    ----------
    form : DiscreteLinearForm
    limits : InputLimits
    n : str
        The C prefix.
    sensed : bool
        A loop on the sensors: w[0] is the encoder's ``int32_t`` count ``in->encoder_counts``.
    encoder_step : float, optional
        Wheel travel per count (m); required with ``sensed``.
    mode : {"plain", "dot2"}
        "dot2": the compensated realization of the module docstring; "plain": a direct float
        transcription (for comparison).
    """
    if mode not in MODES:
        raise ExportError(f"mode = {mode!r}: expected one of {', '.join(MODES)}")
    if sensed and not (encoder_step is not None and math.isfinite(encoder_step) and encoder_step > 0):
        raise ExportError(f"encoder_step = {encoder_step!r}: a loop on the sensors needs the wheel travel per "
                          "count (m, > 0)")
    lit = lambda v: c_literal(v, "single")  # noqa: E731
    rows = _Rows(mode)
    pair = mode == "dot2"
    nz = form.n_states
    dt = float(form.dt)
    mag, rate_step = limit_steps(limits, dt)
    Ac, Bc, Cc, Dc = (np.asarray(M, dtype=float) for M in (form.Ac, form.Bc, form.Cc, form.Dc))
    Aw, bz, u0, z0 = (np.asarray(M, dtype=float) for M in (form.Aw, form.bz, form.u0, form.z0))
    has_aw = bool(np.any(Aw != 0))
    # the operands of w and their gains in u and in the state update
    u_w: list[list[tuple[float, str]]] = [[], []]
    z_w: list[list[tuple[float, str]]] = [[] for _ in range(nz)]
    first = 0
    shift = None
    if sensed:
        q = float(encoder_step)  # type: ignore[arg-type]
        shift = encoder_shift(Ac, Cc, Bc[:, 0], Dc[:, 0])
        if shift is not None:  # relative to the last reading: the count difference, the last count
            for i in range(2):
                u_w[i] += [(shift.d_diff[i] * q, "dn"), (shift.p_abs[i] * q, "n_last")]
            for i in range(nz):
                z_w[i].append((shift.b_diff[i] * q, "dn"))
        else:  # the travel is integrated itself: the count as a float (exact below 2^24), the gain per count
            for i in range(2):
                u_w[i].append((Dc[i, 0] * q, "n_now"))
            for i in range(nz):
                z_w[i].append((Bc[i, 0] * q, "n_now"))
        first = 1
    for j in range(first, 5):
        for i in range(2):
            u_w[i].append((Dc[i, j], f"w[{j}]"))
        for i in range(nz):
            z_w[i].append((Bc[i, j], f"w[{j}]"))
    z0_eff = z0  # the shift starts at n_{-1} = 0: the initial state is unchanged

    out: list[str] = []
    add = out.append
    add("")
    add("typedef float real_t;")
    if pair:
        add("#define SPLITTER 4097.0f   /* 2^12 + 1: Dekker's split of a float in two 12-bit halves */")
    add("")
    if nz:
        add(f"static real_t z[{nz}];            /* controller state{' (hi)' if pair else ''} */")
        if pair:
            add(f"static real_t z_lo[{nz}];         /* and its low part: the state is z + z_lo */")
    add("static real_t u_prev[2];         /* last applied input (rate limit) */")
    add("static int have_prev;              /* 0 until the first sample after reset */")
    if sensed:
        add("static int32_t n_prev;             /* last encoder count (0 after reset) */")
    add("")
    add("static real_t clip(real_t v, real_t lo, real_t hi)")
    add("{")
    add("    return v < lo ? lo : (v > hi ? hi : v);")
    add("}")
    helpers_at = len(out)
    add("")
    resets: list[str] = []
    for i in range(nz):
        hi = np.float32(z0_eff[i])
        resets.append(f"    z[{i}] = {lit(float(hi))};")
        if pair:
            resets.append(f"    z_lo[{i}] = {lit(float(np.float32(z0_eff[i] - float(hi))))};")
    out += lifecycle_lines(n, resets, lit, sensed=sensed)
    if sensed:
        add("    /* the encoder: the exact difference of counts, the last count (floats exact below 2^24 counts) */")
        add("    const int32_t n_now_i = in->encoder_counts;")
        add("    const real_t dn = (real_t)(n_now_i - n_prev);")
        add("    const real_t n_last = (real_t)n_prev;")
        add("    const real_t n_now = (real_t)n_now_i;")
        add("    const real_t w[5] = {0.0f, in->gyro, in->accel_t, in->accel_n, in->speed_command};")
    else:
        add("    const real_t w[5] = {in->x, in->x_dot, in->theta, in->theta_dot, in->speed_command};")
    add("    real_t u[2], u_sat[2];")
    if pair:
        add("    real_t u_lo[2], s, c;" if has_aw else "    real_t s, c;")
    if nz:
        add(f"    real_t z_next[{nz}];")
        if pair:
            add(f"    real_t z_next_lo[{nz}];")
        add("    int i;")
    add("    (void)w;")
    if sensed:
        add("    (void)dn; (void)n_last; (void)n_now;")
    add("    /* 1. u = Dc w + u0 + Cc z */")
    for i in range(2):
        terms = list(u_w[i]) + [(Cc[i, j], f"z[{j}]") for j in range(nz)]
        if pair:
            terms += [(Cc[i, j], f"z_lo[{j}]") for j in range(nz)]
        for line in rows.sum_lines(f"u[{i}]", f"u_lo[{i}]" if has_aw else None, terms, float(u0[i])):
            add(f"    {line}")
    for line in actuator_lines(mag, rate_step, lit):
        add(line)
    if nz:
        add("    /* 3. z+ = Ac z + Bc w + Aw (u_sat - u) + bz */")
        if has_aw:
            # the limits' cut of the output, as the engine's u_sat - u: zero where no limit acts (the
            # output's own float rounding is not a limit), else measured from the pair u + u_lo
            lo = " - u_lo[{j}]" if pair else ""
            add("    {")
            add("        const real_t aw[2] = {" + ", ".join(
                f"u_sat[{j}] != u[{j}] ? (u_sat[{j}] - u[{j}]){lo.format(j=j)} : {lit(0.0)}" for j in range(2)) + "};")
        ind = "        " if has_aw else "    "
        for i in range(nz):
            terms = [(Ac[i, j], f"z[{j}]") for j in range(nz)]
            if pair:
                terms += [(Ac[i, j], f"z_lo[{j}]") for j in range(nz)]
            terms += z_w[i]
            if has_aw:
                terms += [(Aw[i, j], f"aw[{j}]") for j in range(2)]
            for line in rows.sum_lines(f"z_next[{i}]", f"z_next_lo[{i}]", terms, float(bz[i])):
                add(f"{ind}{line}")
        if has_aw:
            add("    }")
        add(f"    for (i = 0; i < {nz}; ++i) z[i] = z_next[i];")
        if pair:
            add(f"    for (i = 0; i < {nz}; ++i) z_lo[i] = z_next_lo[i];")
    add("    /* 4. output */")
    if sensed:
        add("    n_prev = n_now_i;")
    add("    u_prev[0] = u_sat[0];")
    add("    u_prev[1] = u_sat[1];")
    add("    have_prev = 1;")
    add("    out->F_T = u_sat[0];")
    add("    out->beta = u_sat[1];")
    add("}")
    body = "\n".join(out[helpers_at:])
    used = [name for name in _HELPERS if f" {name}(&s" in body]
    if used:
        out[helpers_at:helpers_at] = [*_HELPER_DOC.splitlines(), *"\n\n".join(_HELPERS[k] for k in used).splitlines()]
    return out
