r"""Uncertain state-space systems: matrices whose entries are numbers or uncertain expressions.

``uss(A, B, C, D, dt=None)`` holds the system matrix as one LFT

.. math::

    \begin{bmatrix} A & B \\ C & D \end{bmatrix}(\Delta) = M_0 + L\,\Delta\,(I - K\Delta)^{-1} R,

built exactly from its entries' LFTs (:mod:`segctrl.robust.uncertain`), reduced exactly
(:meth:`~segctrl.robust.uncertain.LFT.reduced`: entries sharing a denominator share its channels),
with the channels of each parameter adjacent (one repeated real scalar block per parameter, in the order of
:attr:`UncertainSystem.names`). :meth:`~UncertainSystem.sample` and
:meth:`~UncertainSystem.nominal` give python-control ``StateSpace`` systems.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import ParameterError
from segctrl.robust.uncertain import (
    LFT,
    UncertainExpression,
    UncertainParameter,
    as_expression,
    deltas_of,
    merge_parameters,
)
from segctrl.validation import Interval, shown

__all__ = ["UncertainSystem", "uss"]


def _matrix(name: str, value: Any) -> list[list[UncertainExpression]]:
    if isinstance(value, UncertainExpression) or np.isscalar(value):
        value = [[value]]
    try:
        rows = [list(r) for r in value]
    except TypeError:
        raise ParameterError(f"uss {name} = {shown(value)}: allowed: a 2-D array of numbers and "
                             "uncertain expressions") from None
    if rows and any(len(r) != len(rows[0]) for r in rows):
        raise ParameterError(f"uss {name}: rows of lengths {[len(r) for r in rows]}: allowed: equal lengths")
    return [[as_expression(e) for e in r] for r in rows]


class UncertainSystem:
    """An uncertain linear system ``x' = A x + B u, y = C x + D u`` (continuous or discrete).

    Attributes
    ----------
    n, nu, ny : int
        Numbers of states, inputs and outputs.
    dt : float or None
        Sample time (s); None for continuous time.
    parameters : dict of str -> UncertainParameter
        The uncertain parameters, in block order (any whose channels cancel exactly last).
    lft : LFT
        The system matrix ``[[A, B], [C, D]]`` as an LFT, channels grouped by parameter.
    entries : list of list of UncertainExpression
        The entries of ``[[A, B], [C, D]]`` as given.
    blocks : list of (str, int)
        Each parameter with channels and its number of repetitions (the size of its real
        scalar block).
    exact : callable or None
        For a system whose LFT is an approximation with a bounded remainder (a sampled loop,
        :mod:`segctrl.robust.sampled`): parameter values -> the exact ``(A, B, C, D)``, used by
        :meth:`matrices`, :meth:`sample` and the searches; None: the LFT is exact.
    remainder : (float, float)
        Bounds of ``||A - A_lft||`` and ``||B - B_lft||`` (2-norms) over the box scaled by up to
        ``certified_scale``; (0, 0) for an exact LFT.
    certified_scale : float
        The largest box scaling ``remainder`` holds for (inf for an exact LFT): no guarantee is
        claimed beyond it.
    remainder_split : (float, ndarray) or None
        The same remainder of A in two parts, where it was built so (a sampled design loop,
        :func:`segctrl.robust.design_loop.design_loop`): a bound of the series' part's 2-norm and
        an entrywise bound (n, n) of the realization's measured part; their sum of norms is within
        ``remainder[0]``. The entrywise part keeps a large row's rounding (a command in N beside
        angles in rad) in that row (:mod:`segctrl.robust.partition` uses it). None: ``remainder`` only.
    """

    exact: Callable[[Mapping[str, float]], tuple[NDArray[np.float64], ...]] | None = None
    remainder: tuple[float, float] = (0.0, 0.0)
    certified_scale: float = math.inf
    remainder_split: tuple[float, NDArray[np.float64]] | None = None

    def __init__(self, matrix: list[list[UncertainExpression]], n: int, nu: int, ny: int,
                 dt: float | None) -> None:
        self.n, self.nu, self.ny, self.dt = n, nu, ny, dt
        self.entries = [list(r) for r in matrix]
        params: dict[str, UncertainParameter] = {}
        rows, cols = n + ny, n + nu
        total = LFT.constant(np.zeros((rows, cols)))
        for i, row in enumerate(matrix):
            for j, e in enumerate(row):
                params = merge_parameters(params, e.parameters)
                ei = LFT.constant(np.eye(rows)[:, [i]])
                ej = LFT.constant(np.eye(cols)[[j], :])
                total = total + (ei @ e.lft) @ ej
        reduced = total.reduced()
        order = tuple(dict.fromkeys(reduced.names))
        # a parameter whose channels all cancel stays a parameter (sampling it is allowed)
        self.parameters = {k: params[k] for k in order} | {k: v for k, v in params.items() if k not in order}
        self.lft = reduced.grouped(order)
        self.blocks = [(k, self.lft.names.count(k)) for k in order]

    @classmethod
    def from_lft(cls, lft: LFT, n: int, nu: int, ny: int, dt: float | None,
                 parameters: Mapping[str, UncertainParameter], *,
                 exact: Callable[[Mapping[str, float]], tuple[NDArray[np.float64], ...]] | None = None,
                 remainder: tuple[float, float] = (0.0, 0.0), certified_scale: float = math.inf) -> UncertainSystem:
        """A system from its LFT ``[[A, B], [C, D]]`` directly (no expressions: :meth:`entries_a` is unavailable).

        Parameters
        ----------
        lft : LFT
            Of shape (n + ny, n + nu); its channels' names among ``parameters``.
        exact, remainder, certified_scale
            See the class attributes.
        """
        self = cls.__new__(cls)
        self.n, self.nu, self.ny, self.dt = n, nu, ny, dt
        self.entries = []
        reduced = lft.reduced()
        order = tuple(dict.fromkeys(reduced.names))
        unknown = [k for k in order if k not in parameters]
        if unknown:
            raise ParameterError(f"from_lft: channels of {unknown}: allowed: the given parameters")
        self.parameters = {k: parameters[k] for k in order} | {k: v for k, v in parameters.items() if k not in order}
        self.lft = reduced.grouped(order)
        self.blocks = [(k, self.lft.names.count(k)) for k in order]
        self.exact, self.remainder, self.certified_scale = exact, (float(remainder[0]), float(remainder[1])), \
            float(certified_scale)
        return self

    def entries_a(self) -> list[list[UncertainExpression]]:
        """The entries of A, as expressions (to build other systems from)."""
        return [r[:self.n] for r in self.entries[:self.n]]

    def entries_b(self) -> list[list[UncertainExpression]]:
        """The entries of B, as expressions."""
        return [r[self.n:] for r in self.entries[:self.n]]

    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names in block order."""
        return tuple(self.parameters)

    def matrices(self, values: Mapping[str, float] | None = None) -> tuple[NDArray[np.float64], ...]:
        """``(A, B, C, D)`` at the given parameter values (name -> value; missing: nominal)."""
        deltas = deltas_of(self.parameters, values)
        if self.exact is not None:
            full = {k: self.parameters[k].value(d) for k, d in deltas.items()}
            return tuple(np.asarray(x, dtype=float) for x in self.exact(full))
        m = self.lft.evaluate(deltas)
        n = self.n
        return m[:n, :n], m[:n, n:], m[n:, :n], m[n:, n:]

    def matrices_at_deltas(self, deltas: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """``(A, B, C, D)`` at normalized variables ``deltas`` (one per parameter, block order)."""
        if self.exact is not None:
            return self.matrices(self.values_at_deltas(deltas))
        m = self.lft.evaluate(dict(zip(self.names, np.asarray(deltas, dtype=float).tolist(), strict=True)))
        n = self.n
        return m[:n, :n], m[:n, n:], m[n:, :n], m[n:, n:]

    def values_at_deltas(self, deltas: NDArray[np.float64]) -> dict[str, float]:
        """The physical parameter values at normalized ``deltas`` (block order)."""
        return {k: self.parameters[k].value(float(d)) for k, d in zip(self.names, deltas, strict=True)}

    def sample(self, values: Mapping[str, float] | None = None) -> Any:
        """The system at the given parameter values, a python-control ``StateSpace``.

        A system without inputs (outputs) gets one zero input (output): python-control
        cannot hold an empty B or C.

        Raises
        ------
        ParameterError
            For a name that is not a parameter of the system, or a non-finite value.
        """
        import control

        A, B, C, D = self.matrices(values)
        # python-control cannot hold a system without inputs or outputs: one zero channel stands in
        if B.shape[1] == 0:
            B, D = np.zeros((self.n, 1)), np.zeros((C.shape[0], 1))
        if C.shape[0] == 0:
            C, D = np.zeros((1, self.n)), np.zeros((1, B.shape[1]))
        return control.ss(A, B, C, D, self.dt if self.dt is not None else 0)

    def nominal(self) -> Any:
        """The system at the nominal parameters, a python-control ``StateSpace``."""
        return self.sample({})

    def __repr__(self) -> str:
        kind = "continuous" if self.dt is None else f"discrete, dt={self.dt:g} s"
        blocks = ", ".join(f"{k} x{r}" for k, r in self.blocks) or "none"
        return f"UncertainSystem({self.n} states, {self.nu} inputs, {self.ny} outputs, {kind}; blocks: {blocks})"


def uss(A: Any, B: Any = None, C: Any = None, D: Any = None, dt: float | None = None) -> UncertainSystem:
    """An uncertain state-space system from matrices mixing numbers and uncertain expressions.

    Parameters
    ----------
    A : array of shape (n, n)
        Entries: numbers or :class:`~segctrl.robust.uncertain.UncertainExpression`.
    B : array of shape (n, nu), optional
        Default: no inputs.
    C : array of shape (ny, n), optional
        Default: no outputs.
    D : array of shape (ny, nu), optional
        Default: zeros.
    dt : float, optional
        Sample time (s) of a discrete system (``x[k+1] = A x[k] + B u[k]``); None: continuous.

    Returns
    -------
    UncertainSystem

    Raises
    ------
    ParameterError
        For mismatched shapes, an entry that is neither a number nor an expression, a
        non-positive ``dt``, or one parameter name defined with two ranges.
    """
    a = _matrix("A", A)
    n = len(a)
    if n == 0 or any(len(r) != n for r in a):
        raise ParameterError(f"uss A: shape ({n}, {len(a[0]) if a else 0}): allowed: a square matrix, n >= 1")
    b = _matrix("B", B) if B is not None else [[] for _ in range(n)]
    nu = len(b[0]) if b else 0
    c = _matrix("C", C) if C is not None else []
    ny = len(c)
    d = _matrix("D", D) if D is not None else [[as_expression(0.0)] * nu for _ in range(ny)]
    if len(b) != n:
        raise ParameterError(f"uss B: {len(b)} rows: allowed: {n} (the rows of A)")
    if any(len(r) != n for r in c):
        raise ParameterError(f"uss C: {len(c[0])} columns: allowed: {n} (the columns of A)")
    if len(d) != ny or any(len(r) != nu for r in d):
        raise ParameterError(f"uss D: shape ({len(d)}, {len(d[0]) if d else 0}): allowed: ({ny}, {nu})")
    if dt is not None:
        dt = Interval(0, float("inf"), closed="neither", unit="s").check("uss dt", dt)
    matrix = [ra + rb for ra, rb in zip(a, b, strict=True)] + [rc + rd for rc, rd in zip(c, d, strict=True)]
    return UncertainSystem(matrix, n, nu, ny, dt)
