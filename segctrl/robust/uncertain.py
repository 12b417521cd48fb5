r"""Uncertain real parameters and the rational expressions built from them, as exact LFTs.

An uncertain parameter ``p = ureal("m", nominal, low, high)`` is a real number in
``[low, high]``. It is written through a normalized variable :math:`\delta \in [-1, 1]` by
the Möbius map

.. math::

    p(\delta) = \frac{p_0 + \beta\delta}{1 + \gamma\delta}, \qquad
    \gamma = \frac{2 p_0 - h - l}{h - l}, \quad \beta = h (1 + \gamma) - p_0,

which sends :math:`\delta = -1, 0, 1` to ``low``, ``nominal``, ``high`` (for a centred
nominal :math:`\gamma = 0` and the map is linear). The box *scaled by k* about the nominal
is :math:`|\delta| \le k`: for a centred nominal it is exactly k times as wide; the map is
defined for :math:`k < 1/|\gamma|` (beyond, the parameter passes through infinity, which an
analysis sees as a loss of well-posedness).

Each parameter is one scalar upper linear fractional transformation (LFT) of
:math:`\delta`, and sums, products, quotients and integer powers of LFTs are LFTs again
(Zhou, Doyle & Glover, *Robust and Optimal Control*, ch. 10), so every rational expression
is held exactly as

.. math::

    f(\Delta) = D + C \Delta (I - A \Delta)^{-1} B, \qquad
    \Delta = \mathrm{diag}(\delta_{n_1}, \dots, \delta_{n_q}),

one channel per occurrence of a parameter: a parameter that occurs r times is an r-fold
repeated real scalar block :math:`\delta I_r`. No approximation is made: sampling the LFT
gives the expression's value to rounding.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import ParameterError
from segctrl.validation import Interval, format_number, is_number, shown

__all__ = [
    "LFT",
    "UncertainExpression",
    "UncertainParameter",
    "as_expression",
    "as_lft",
    "deltas_of",
    "hstack",
    "merge_parameters",
    "ureal",
    "vstack",
]

_FINITE = Interval(unit="")


@dataclass(frozen=True)
class UncertainParameter:
    """An uncertain real parameter in ``[low, high]`` with its nominal value.

    Attributes
    ----------
    name : str
        The parameter's name (used by ``sample`` and in results).
    nominal, low, high : float
        Nominal value and range, in the parameter's own unit; ``low < nominal < high``.
    """

    name: str
    nominal: float
    low: float
    high: float

    @property
    def gamma(self) -> float:
        """Denominator coefficient of the Möbius map (0 for a centred nominal)."""
        return (2 * self.nominal - self.high - self.low) / (self.high - self.low)

    @property
    def beta(self) -> float:
        """Numerator coefficient of the Möbius map."""
        return self.high * (1 + self.gamma) - self.nominal

    @property
    def max_scale(self) -> float:
        """Largest box scaling k for which the map is defined (inf for a centred nominal)."""
        g = abs(self.gamma)
        return math.inf if g < 1e-15 else 1.0 / g

    def value(self, delta: float) -> float:
        """The parameter at normalized ``delta`` (``-1``: low, ``0``: nominal, ``1``: high)."""
        return (self.nominal + self.beta * delta) / (1 + self.gamma * delta)

    def delta(self, value: float) -> float:
        """The normalized variable of a parameter value (inverse of :meth:`value`)."""
        return (value - self.nominal) / (self.beta - self.gamma * value)

    def interval(self, scale: float = 1.0) -> tuple[float, float]:
        """The range of the box scaled by ``scale`` about the nominal."""
        return self.value(-scale), self.value(scale)

    def as_dict(self) -> dict[str, Any]:
        """``{"name", "nominal", "low", "high"}``."""
        return {"name": self.name, "nominal": self.nominal, "low": self.low, "high": self.high}


@dataclass(frozen=True)
class LFT:
    r"""A matrix-valued upper LFT :math:`D + C\Delta(I - A\Delta)^{-1}B` of named real scalars.

    Attributes
    ----------
    a : array of shape (q, q)
    b : array of shape (q, m)
    c : array of shape (p, q)
    d : array of shape (p, m)
        The coefficient matrices; ``d`` is the value at :math:`\Delta = 0`.
    names : tuple of str, length q
        The parameter of each channel (a repeated name is a repeated block).
    """

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    d: NDArray[np.float64]
    names: tuple[str, ...]

    @staticmethod
    def constant(d: Any) -> LFT:
        """An LFT without channels: the constant matrix ``d``."""
        d = np.atleast_2d(np.asarray(d, dtype=float))
        p, m = d.shape
        return LFT(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((p, 0)), d, ())

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the value."""
        return self.d.shape  # type: ignore[return-value]

    # numpy defers to these operators (``ndarray @ LFT`` calls :meth:`__rmatmul__`)
    __array_ufunc__ = None

    def __add__(self, other: LFT | NDArray[np.float64]) -> LFT:
        other = as_lft(other)
        q1, q2 = len(self.names), len(other.names)
        a = np.block([[self.a, np.zeros((q1, q2))], [np.zeros((q2, q1)), other.a]])
        return LFT(a, np.vstack([self.b, other.b]), np.hstack([self.c, other.c]), self.d + other.d,
                   self.names + other.names)

    def __radd__(self, other: NDArray[np.float64]) -> LFT:
        return as_lft(other) + self

    def __sub__(self, other: LFT | NDArray[np.float64]) -> LFT:
        return self + as_lft(other).scaled(-1.0)

    def __rsub__(self, other: NDArray[np.float64]) -> LFT:
        return as_lft(other) + self.scaled(-1.0)

    def __neg__(self) -> LFT:
        return self.scaled(-1.0)

    def __rmatmul__(self, other: NDArray[np.float64]) -> LFT:
        return as_lft(other) @ self

    def __matmul__(self, other: LFT | NDArray[np.float64]) -> LFT:
        # y = F1 F2 u: channels of F1 first, then those of F2
        other = as_lft(other)
        q1, q2 = len(self.names), len(other.names)
        a = np.block([[self.a, self.b @ other.c], [np.zeros((q2, q1)), other.a]])
        b = np.vstack([self.b @ other.d, other.b])
        c = np.hstack([self.c, self.d @ other.c])
        return LFT(a, b, c, self.d @ other.d, self.names + other.names)

    def __getitem__(self, index: Any) -> LFT:
        """Rows and columns of the value, ``lft[rows, cols]`` (numpy indices); exact."""
        rows, cols = index if isinstance(index, tuple) else (index, slice(None))
        d = self.d[rows][:, cols] if not isinstance(rows, int) else self.d[[rows]][:, cols]
        c = self.c[rows] if not isinstance(rows, int) else self.c[[rows]]
        b = self.b[:, cols] if not isinstance(cols, int) else self.b[:, [cols]]
        d = np.atleast_2d(d) if not isinstance(cols, int) else np.asarray(d).reshape(-1, 1)
        return LFT(self.a, b, np.atleast_2d(c), d, self.names)

    @property
    def T(self) -> LFT:
        """The transposed value (channels transposed as well)."""
        return LFT(self.a.T, self.c.T, self.b.T, self.d.T, self.names)

    def scaled(self, s: float) -> LFT:
        """``s`` times the LFT."""
        return LFT(self.a, self.b, s * self.c, s * self.d, self.names)

    def inverse(self) -> LFT:
        """The inverse LFT (needs an invertible value at :math:`\\Delta = 0`)."""
        di = np.asarray(np.linalg.inv(self.d), dtype=float)
        return LFT(self.a - self.b @ di @ self.c, self.b @ di, -di @ self.c, di, self.names)

    def evaluate(self, deltas: Mapping[str, float]) -> NDArray[np.float64]:
        """The value at normalized ``deltas`` (name -> delta; every channel's name needed)."""
        q = len(self.names)
        if q == 0:
            return self.d.copy()
        dl = np.diag([float(deltas[n]) for n in self.names])
        return self.d + self.c @ dl @ np.linalg.solve(np.eye(q) - self.a @ dl, self.b)

    def reduced(self, tol: float = 1e-10, whole: frozenset[str] = frozenset()) -> LFT:
        """The same LFT with fewer channels: its structured uncontrollable and unobservable parts removed.

        The signal z (:math:`z = A\\Delta z + B u`) stays in the smallest subspace W that holds
        im B and A P_i W for every parameter's projection P_i; the block-structured
        :math:`\\oplus_i P_i W` is then invariant too, so z = T xi with T block diagonal and
        orthonormal, and :math:`(T^T A T, T^T B, C T, D)` is the same function of
        :math:`\\Delta` (T commutes with it). The dual (observability) step uses the transpose.
        Exact to the rank tolerance ``tol`` (relative to the largest singular value). The
        channels of the names in ``whole`` (full blocks, which commute with multiples of the
        identity only) are kept as they are.
        """
        lft = self
        while True:
            r = _reduce_reachable(lft, tol, whole)
            t = _reduce_reachable(LFT(r.a.T, r.c.T, r.b.T, r.d.T, r.names), tol, whole)
            out = LFT(t.a.T, t.c.T, t.b.T, t.d.T, t.names)
            if len(out.names) == len(lft.names):
                return out
            lft = out

    def grouped(self, order: tuple[str, ...]) -> LFT:
        """The same LFT with its channels permuted so that each parameter's are adjacent, in ``order``."""
        perm = [i for name in order for i, n in enumerate(self.names) if n == name]
        if len(perm) != len(self.names):
            raise ValueError("grouped: order misses a channel's parameter")
        p = np.asarray(perm, dtype=int)
        return LFT(self.a[np.ix_(p, p)], self.b[p, :], self.c[:, p], self.d,
                   tuple(self.names[i] for i in p))


def as_lft(value: LFT | Any) -> LFT:
    """An LFT as it is, a number or an array as a constant LFT."""
    return value if isinstance(value, LFT) else LFT.constant(value)


def _blockdiag(*ms: NDArray[np.float64]) -> NDArray[np.float64]:
    rows = sum(m.shape[0] for m in ms)
    cols = sum(m.shape[1] for m in ms)
    out = np.zeros((rows, cols))
    i = j = 0
    for m in ms:
        out[i:i + m.shape[0], j:j + m.shape[1]] = m
        i, j = i + m.shape[0], j + m.shape[1]
    return out


def hstack(items: Any) -> LFT:
    """``[F1, F2, ...]`` of LFTs and arrays side by side (same rows), as one LFT."""
    ls = [as_lft(x) for x in items]
    return LFT(_blockdiag(*(x.a for x in ls)), _blockdiag(*(x.b for x in ls)), np.hstack([x.c for x in ls]),
               np.hstack([x.d for x in ls]), sum((x.names for x in ls), ()))


def vstack(items: Any) -> LFT:
    """``[F1; F2; ...]`` of LFTs and arrays stacked (same columns), as one LFT."""
    ls = [as_lft(x) for x in items]
    return LFT(_blockdiag(*(x.a for x in ls)), np.vstack([x.b for x in ls]), _blockdiag(*(x.c for x in ls)),
               np.vstack([x.d for x in ls]), sum((x.names for x in ls), ()))


def _reduce_reachable(lft: LFT, tol: float, whole: frozenset[str] = frozenset()) -> LFT:
    """Project an LFT onto its structured reachable subspace (see :meth:`LFT.reduced`)."""
    q = len(lft.names)
    if q == 0:
        return lft
    names = list(dict.fromkeys(lft.names))
    idx = {n: np.array([i for i, m in enumerate(lft.names) if m == n]) for n in names}
    scale = max(np.linalg.norm(lft.a, 2) if q else 0.0, np.linalg.norm(lft.b, 2) if lft.b.size else 0.0, 1e-300)
    kept = [i for i, m in enumerate(lft.names) if m in whole]
    w = np.hstack([lft.b, scale * np.eye(q)[:, kept]])
    while True:
        bases = []
        for n in names:
            blk = np.zeros_like(w)
            blk[idx[n]] = w[idx[n]]
            bases.append(blk)
        grown = np.hstack([w] + [lft.a @ b for b in bases])
        u, sv, _ = np.linalg.svd(grown, full_matrices=False) if grown.size else (np.zeros((q, 0)), np.zeros(0), None)
        rank = int(np.sum(sv > tol * max(scale, sv[0] if sv.size else 0.0)))
        new = u[:, :rank]
        if new.shape[1] == (np.linalg.matrix_rank(w, tol * scale) if w.size else 0):
            break
        w = new
    # the block-structured sum of the projections
    cols, new_names = [], []
    for n in names:
        if n in whole:
            for i in idx[n]:
                col = np.zeros(q)
                col[i] = 1.0
                cols.append(col)
                new_names.append(n)
            continue
        sub = w[idx[n]]
        if sub.size == 0:
            continue
        u, sv, _ = np.linalg.svd(sub, full_matrices=False)
        r = int(np.sum(sv > tol * max(scale, 1e-300)))
        for k in range(r):
            col = np.zeros(q)
            col[idx[n]] = u[:, k]
            cols.append(col)
            new_names.append(n)
    t = np.column_stack(cols) if cols else np.zeros((q, 0))
    return LFT(t.T @ lft.a @ t, t.T @ lft.b, lft.c @ t, lft.d, tuple(new_names))


def merge_parameters(a: Mapping[str, UncertainParameter],
                     b: Mapping[str, UncertainParameter]) -> dict[str, UncertainParameter]:
    """The parameters of both (a name defined twice must have the same range, else ParameterError)."""
    out = dict(a)
    for name, par in b.items():
        if name in out and out[name] != par:
            o = out[name]
            raise ParameterError(
                f"uncertain parameter {name!r}: defined twice with different ranges "
                f"(nominal {format_number(o.nominal)} in [{format_number(o.low)}, {format_number(o.high)}] and "
                f"nominal {format_number(par.nominal)} in [{format_number(par.low)}, {format_number(par.high)}]); "
                "allowed: one definition per name")
        out[name] = par
    return out


class UncertainExpression:
    """A rational expression of uncertain real parameters, held as an exact scalar LFT.

    Made by :func:`ureal` and arithmetic (``+ - * /``, integer ``**``) with numbers and other
    expressions. ``nominal`` is its value at every parameter's nominal; :meth:`sample`
    evaluates it at given parameter values.
    """

    __array_priority__ = 1000  # numpy scalars defer to our operators

    def __init__(self, lft: LFT, parameters: Mapping[str, UncertainParameter]) -> None:
        self.lft = lft
        self.parameters: dict[str, UncertainParameter] = dict(parameters)

    # -- values --------------------------------------------------------------------------------
    @property
    def nominal(self) -> float:
        """The value at the nominal parameters."""
        return float(self.lft.d[0, 0])

    def sample(self, values: Mapping[str, float] | None = None) -> float:
        """The value at the given parameter values (name -> value; unnamed ones at nominal).

        Raises
        ------
        ParameterError
            For a name that is not a parameter of the expression, or a value that is not a number.
        """
        return float(self.lft.evaluate(deltas_of(self.parameters, values))[0, 0])

    def __repr__(self) -> str:
        names = ", ".join(self.parameters) or "none"
        q = len(self.lft.names)
        return f"UncertainExpression(nominal={self.nominal:g}, parameters: {names}, channels={q})"

    # -- arithmetic ----------------------------------------------------------------------------
    def __add__(self, other: Any) -> UncertainExpression:
        return _combine(self, other, "+")

    def __radd__(self, other: Any) -> UncertainExpression:
        return _combine(other, self, "+")

    def __neg__(self) -> UncertainExpression:
        return UncertainExpression(self.lft.scaled(-1.0), self.parameters)

    def __pos__(self) -> UncertainExpression:
        return self

    def __sub__(self, other: Any) -> UncertainExpression:
        return _combine(self, -as_expression(other), "+")

    def __rsub__(self, other: Any) -> UncertainExpression:
        return _combine(other, -self, "+")

    def __mul__(self, other: Any) -> UncertainExpression:
        if is_number(other):
            return UncertainExpression(self.lft.scaled(float(other)), self.parameters)
        return _combine(self, other, "*")

    def __rmul__(self, other: Any) -> UncertainExpression:
        if is_number(other):
            return UncertainExpression(self.lft.scaled(float(other)), self.parameters)
        return _combine(other, self, "*")

    def reciprocal(self) -> UncertainExpression:
        """``1 / self`` (its nominal must not be 0)."""
        if abs(self.nominal) < 1e-300:
            raise ParameterError(f"division by an uncertain expression: its nominal = {shown(self.nominal)}; "
                                 "allowed: a nonzero nominal")
        return UncertainExpression(self.lft.inverse(), self.parameters)

    def __truediv__(self, other: Any) -> UncertainExpression:
        if is_number(other):
            if float(other) == 0:
                raise ParameterError("divisor = 0: allowed: a nonzero number")
            return self * (1.0 / float(other))
        return _combine(self, as_expression(other).reciprocal(), "*")

    def __rtruediv__(self, other: Any) -> UncertainExpression:
        return _combine(other, self.reciprocal(), "*")

    def __pow__(self, n: Any) -> UncertainExpression:
        if not isinstance(n, numbers.Integral) or isinstance(n, bool):
            raise ParameterError(f"exponent = {shown(n)}: allowed: an integer (the expression stays rational)")
        n = int(n)
        if n == 0:
            return as_expression(1.0)
        base = self if n > 0 else self.reciprocal()
        out = base
        for _ in range(abs(n) - 1):
            out = _combine(out, base, "*")
        return out


def _combine(x: Any, y: Any, op: str) -> UncertainExpression:
    """``x + y`` or ``x * y`` of numbers or expressions, parameters merged."""
    a, b = as_expression(x), as_expression(y)
    params = merge_parameters(a.parameters, b.parameters)
    return UncertainExpression(a.lft + b.lft if op == "+" else a.lft @ b.lft, params)


def as_expression(value: Any) -> UncertainExpression:
    """A number or an expression as an :class:`UncertainExpression`.

    Raises
    ------
    ParameterError
        For anything else (names the value and what is allowed).
    """
    if isinstance(value, UncertainExpression):
        return value
    if is_number(value):
        v = float(value)
        if not math.isfinite(v):
            raise ParameterError(f"matrix entry = {shown(value)}: allowed: a finite number or an uncertain expression")
        return UncertainExpression(LFT.constant(v), {})
    raise ParameterError(f"entry = {shown(value)}: allowed: a number or an uncertain expression (ureal)")


def deltas_of(parameters: Mapping[str, UncertainParameter],
              values: Mapping[str, float] | None) -> dict[str, float]:
    """The normalized variable of every parameter from physical ``values`` (missing: nominal, delta 0).

    Raises
    ------
    ParameterError
        For a name not in ``parameters`` or a value that is not a finite number.
    """
    values = dict(values or {})
    for name, v in values.items():
        if name not in parameters:
            allowed = ", ".join(sorted(parameters)) or "none (the expression has no uncertain parameter)"
            raise ParameterError(f"sample: parameter {name!r} = {shown(v)}: unknown; allowed: {allowed}")
        _FINITE.check(f"sample: parameter {name!r}", v)
    out = {}
    for name, par in parameters.items():
        if name in values:
            v = float(values[name])
            den = par.beta - par.gamma * v
            if abs(den) < 1e-300:
                raise ParameterError(f"sample: parameter {name!r} = {shown(v)}: beyond the range's Möbius map; "
                                     f"allowed: a value other than {format_number(par.beta / par.gamma)}")
            out[name] = (v - par.nominal) / den
        else:
            out[name] = 0.0
    return out


def ureal(name: str, nominal: float, low: float, high: float) -> UncertainExpression:
    """An uncertain real parameter in ``[low, high]``, nominally ``nominal``.

    Parameters
    ----------
    name : str
        Its name (a Python identifier-like string, unique within a system).
    nominal : float
        Nominal value, strictly inside ``(low, high)``, in the parameter's unit.
    low, high : float
        The range, ``low < high``, in the same unit.

    Returns
    -------
    UncertainExpression
        The parameter itself (one LFT channel); combine it with ``+ - * / **``.

    Raises
    ------
    ParameterError
        Naming the field, its value and what is allowed: a non-string or empty name, a
        non-finite number, ``low >= high``, or a nominal outside ``(low, high)``.
    """
    if not isinstance(name, str) or not name.strip():
        raise ParameterError(f"ureal name = {shown(name)}: allowed: a non-empty string")
    lo = _FINITE.check(f"ureal {name!r} low", low)
    hi = _FINITE.check(f"ureal {name!r} high", high)
    nom = _FINITE.check(f"ureal {name!r} nominal", nominal)
    if not lo < hi:
        raise ParameterError(f"ureal {name!r} low = {shown(low)}: must be < high = {shown(high)}")
    Interval(lo, hi, closed="neither").check(f"ureal {name!r} nominal", nom)
    par = UncertainParameter(name, nom, lo, hi)
    g = par.gamma
    lft = LFT(np.array([[-g]]), np.array([[1.0]]), np.array([[par.beta - g * nom]]), np.array([[nom]]), (name,))
    return UncertainExpression(lft, {name: par})
