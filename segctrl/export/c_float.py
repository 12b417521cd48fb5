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

The C text is in the templates ``templates/linear_step_single.c.tmpl`` and ``linear_float_*.c.tmpl``;
this module computes the rows that fill them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from segctrl.export.c_parts import INT_FIELDS, SENSOR_W_FIELDS, W_FIELDS, actuator_lines, block, c_literal, limit_steps
from segctrl.export.c_realize import encoder_shift
from segctrl.export.common import ExportError
from segctrl.export.template import render

__all__ = ["MODES", "float_body"]

#: How rows are summed: "plain" (a direct float transcription), "dot2" (compensated, this module's).
MODES = ("plain", "dot2")
#: The exact transformations' C functions (templates ``linear_float_NAME.c.tmpl``), in their order in ``NAME.c``.
HELPERS = ("acc", "acc_lo", "acc_small", "acc_const")
#: The lines only a loop on the sensors has: the last encoder count kept, its operands marked as used.
ENCODER_LINES = {"counter_decl": "static int32_t n_prev;             /* last encoder count (0 after reset) */\n",
           "counter_reset": "    n_prev = 0;\n", "counter_store": "    n_prev = n_now_i;\n",
           "encoder_void": "    (void)dn; (void)n_last; (void)n_now;\n"}
NO_ENCODER_LINES = dict.fromkeys(ENCODER_LINES, "")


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


Terms = list[tuple[float, str]]


def _w_terms(form: Any, sensed: bool, encoder_step: float | None) -> tuple[list[Terms], list[Terms]]:
    """The operands of w and their gains in u and in the state update (for a loop on the sensors the encoder
    goes by its count difference ``dn`` and last count ``n_last``, or by its count ``n_now``)."""
    Ac, Bc, Cc, Dc = (np.asarray(M, dtype=float) for M in (form.Ac, form.Bc, form.Cc, form.Dc))
    nz = form.n_states
    u_w: list[Terms] = [[], []]
    z_w: list[Terms] = [[] for _ in range(nz)]
    first = 0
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
    return u_w, z_w


def _declarations(nz: int, pair: bool) -> dict[str, str]:
    """The file's float type and its static state (a pair hi + lo in "dot2")."""
    types = ["typedef float real_t;"]
    state = []
    if pair:
        types.append("#define SPLITTER 4097.0f   /* 2^12 + 1: Dekker's split of a float in two 12-bit halves */")
    if nz:
        state.append(f"static real_t z[{nz}];            /* controller state{' (hi)' if pair else ''} */")
        if pair:
            state.append(f"static real_t z_lo[{nz}];         /* and its low part: the state is z + z_lo */")
    return {"types": block([*types, ""]), "state": block(state)}


def _resets(z0: Any, pair: bool) -> list[str]:
    """The reset of the state to ``z0`` (the shift starts at n_{-1} = 0: the initial state is unchanged)."""
    out = []
    for i, v in enumerate(np.asarray(z0, dtype=float)):
        hi = np.float32(v)
        out.append(f"    z[{i}] = {c_literal(float(hi), 'single')};")
        if pair:
            out.append(f"    z_lo[{i}] = {c_literal(float(np.float32(v - float(hi))), 'single')};")
    return out


def _locals(nz: int, pair: bool, has_aw: bool) -> list[str]:
    """The step's local variables beside ``u`` and ``u_sat``."""
    out = []
    if pair:
        out.append("    real_t u_lo[2], s, c;" if has_aw else "    real_t s, c;")
    if nz:
        out.append(f"    real_t z_next[{nz}];")
        if pair:
            out.append(f"    real_t z_next_lo[{nz}];")
        out.append("    int i;")
    return out


def _u_rows(form: Any, rows: _Rows, u_w: list[Terms], has_aw: bool) -> list[str]:
    """``u = Dc w + u0 + Cc z`` (the state as its pair in "dot2"; ``u_lo`` kept for the anti-windup)."""
    nz = form.n_states
    Cc, u0 = np.asarray(form.Cc, dtype=float), np.asarray(form.u0, dtype=float)
    out = []
    for i in range(2):
        terms = list(u_w[i]) + [(Cc[i, j], f"z[{j}]") for j in range(nz)]
        if rows.mode == "dot2":
            terms += [(Cc[i, j], f"z_lo[{j}]") for j in range(nz)]
        out += [f"    {line}" for line in rows.sum_lines(f"u[{i}]", f"u_lo[{i}]" if has_aw else None, terms,
                                                         float(u0[i]))]
    return out


def _update(form: Any, rows: _Rows, z_w: list[Terms], has_aw: bool) -> str:
    """The state update block ``z+ = Ac z + Bc w + Aw (u_sat - u) + bz`` (none without a state)."""
    nz = form.n_states
    if not nz:
        return ""
    Ac, Aw, bz = (np.asarray(M, dtype=float) for M in (form.Ac, form.Aw, form.bz))
    pair = rows.mode == "dot2"
    ind = "        " if has_aw else "    "
    lines = []
    for i in range(nz):
        terms = [(Ac[i, j], f"z[{j}]") for j in range(nz)]
        if pair:
            terms += [(Ac[i, j], f"z_lo[{j}]") for j in range(nz)]
        terms += z_w[i]
        if has_aw:
            terms += [(Aw[i, j], f"aw[{j}]") for j in range(2)]
        lines += [f"{ind}{line}" for line in rows.sum_lines(f"z_next[{i}]", f"z_next_lo[{i}]", terms, float(bz[i]))]
    state_rows = block(lines)
    if has_aw:
        # the limits' cut of the output, as the engine's u_sat - u: zero where no limit acts (the
        # output's own float rounding is not a limit), else measured from the pair u + u_lo
        lo = {f"lo_{j}": f" - u_lo[{j}]" if pair else "" for j in range(2)}
        state_rows = render("linear_float_windup.c.tmpl", zero=rows.lit(0.0), rows=state_rows, **lo)
    return render("linear_update_pair.c.tmpl" if pair else "linear_update.c.tmpl", rows=state_rows, nz=str(nz))


def _helpers(step: str) -> str:
    """The exact transformations the step calls, with their comment (none in "plain")."""
    used = [name for name in HELPERS if f" {name}(&s" in step]
    if not used:
        return ""
    return render("linear_float_helpers.c.tmpl") + "\n".join(render(f"linear_float_{name}.c.tmpl") for name in used)


def float_body(form: Any, limits: Any, *, sensed: bool, encoder_step: float | None,
               mode: str = "dot2") -> dict[str, str]:
    """The fields of ``NAME.c``'s skeleton (:func:`segctrl.export.c_parts.c_source`) for the float step.

    Parameters
    ----------
    form : DiscreteLinearForm
    limits : InputLimits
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
    rows = _Rows(mode)
    lit = rows.lit
    pair = mode == "dot2"
    nz = form.n_states
    mag, rate_step = limit_steps(limits, float(form.dt))
    has_aw = bool(np.any(np.asarray(form.Aw, dtype=float) != 0))
    u_w, z_w = _w_terms(form, sensed, encoder_step)
    counter = ENCODER_LINES if sensed else NO_ENCODER_LINES
    # the encoder's entry of w is not read: its count goes by dn, n_last or n_now
    reads = [lit(0.0) if f in INT_FIELDS else f"in->{f}" for f in (SENSOR_W_FIELDS if sensed else W_FIELDS)]
    step = render("linear_step_single.c.tmpl", encoder=render("linear_float_encoder.c.tmpl") if sensed else "",
                  reads=", ".join(reads), locals=block(_locals(nz, pair, has_aw)),
                  encoder_void=counter["encoder_void"], u_rows=block(_u_rows(form, rows, u_w, has_aw)),
                  actuator=block(actuator_lines(mag, rate_step, lit)), update=_update(form, rows, z_w, has_aw))
    return {"real": "real_t", "zero": lit(0.0), **_declarations(nz, pair), "helpers": _helpers(step),
            "resets": block(_resets(form.z0, pair)), "step": step,
            **{k: counter[k] for k in ("counter_decl", "counter_reset", "counter_store")}}
