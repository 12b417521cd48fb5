r"""Guaranteed structured-singular-value (mu) bounds over the whole frequency axis.

The loop is :math:`w = \Delta z`, :math:`z = M(\cdot)\,w` with
:math:`M = D_{zw} + C_z (\xi I - A)^{-1} B_w`, :math:`\Delta` block diagonal of repeated
real scalars :math:`\delta_i I_{n_i}` (the uncertain parameters), repeated complex scalars
(the disk-margin perturbation) and full complex blocks (a remainder of bounded norm), each
scaled to the unit disk, and ``row_scale`` multiplying M's rows (the size of the box, or of the disk).

**The certificate at one frequency** (Fan, Tits & Doyle 1991): if block-diagonal Hermitian
:math:`D \succeq 0` (full on each block) and :math:`G` (full Hermitian on each *real* block,
0 on complex ones) satisfy

.. math::

    F(M) = M^* D M + j(G M - M^* G) - D \prec 0,

then :math:`\det(I - M\Delta) \ne 0` for every admissible :math:`\Delta`. Proof: if
:math:`v = M\Delta v` with :math:`v \ne 0`, let :math:`u = \Delta v`, so :math:`v = Mu`,
:math:`u \ne 0` and :math:`u^* F u = v^* D v - v^*\Delta D \Delta v + j(v^*\Delta G v - v^* G \Delta v)`;
D and G commute with :math:`\Delta` and the real :math:`\delta_i` make the G term vanish, so
:math:`u^*Fu = v^* D^{1/2}(I - \Delta^*\Delta)D^{1/2} v \ge 0`, a contradiction. The LMI
(one per frequency, linear in D and G for the fixed M: written in a basis of the block structure) is
solved by the open conic solver Clarabel (PSD cones of its real embedding),
maximizing the slack :math:`\eta` in :math:`F \preceq -\eta I` with :math:`D \preceq I`,
:math:`-I \preceq G \preceq I`; the returned D, G are then *checked* independently (eigenvalues
of D clipped to >= 0, :math:`\eta = -\lambda_{\max}(F)` recomputed in numpy): the solver's
own accuracy is not trusted.

**Between frequencies** (the frequency-interval argument). A continuous loop is first
mapped by the bilinear transform :math:`s = c\,(z - 1)/(z + 1)` (c: the geometric mean of
the nominal poles' moduli), which sends :math:`\omega \in [0, \infty]` onto
:math:`z = e^{j\theta}`, :math:`\theta \in [0, \pi]` (``omega = c tan(theta/2)``; theta = pi
is omega = infinity, where M is :math:`D_{zw}`: well-posedness). A discrete loop is on the
unit circle already (``omega = theta/dt``, theta = pi the Nyquist frequency) and its
well-posedness :math:`\det(I - D_{zw}\Delta) \ne 0` (z = infinity) is certified by one more LMI.

*One (D, G) for a whole interval* (the generalized KYP lemma, Iwasaki & Hara 2005, its
sufficient direction). With :math:`\theta_c, \theta_w` the centre and half-width of
:math:`[\theta_1, \theta_2]`, :math:`U = [C_z\; D_{zw}]`, :math:`V = [0\; I]`, if Hermitian P
and :math:`Q \succeq 0` (state-sized) and D, G as above satisfy

.. math::

    W = U^*DU - V^*DV + V^*(jG)U - U^*(jG)V
        + \begin{bmatrix} A & B_w \\ I & 0 \end{bmatrix}^*
          \begin{bmatrix} P & e^{j\theta_c}Q \\ e^{-j\theta_c}Q & -P - 2\cos\theta_w\,Q \end{bmatrix}
          \begin{bmatrix} A & B_w \\ I & 0 \end{bmatrix} \prec 0,

then :math:`F(M(\theta)) \prec 0` for **every** :math:`\theta \in [\theta_1, \theta_2]`. Proof:
for :math:`w \ne 0` let :math:`x = (zI - A)^{-1}B_w w`, :math:`z = e^{j\theta}`, so
:math:`[A\; B_w]\xi = zx` with :math:`\xi = (x, w) \ne 0`, :math:`U\xi = Mw`, :math:`V\xi = w`, and
:math:`0 > \xi^*W\xi = w^*F(M)w + (|z|^2 - 1)x^*Px + 2(\cos(\theta - \theta_c) - \cos\theta_w)x^*Qx`;
on the unit circle the P term is 0 and inside the interval the Q term is :math:`\ge 0`, so
:math:`w^*F(M)w < 0`. W is linear in (D, G, P, Q): :meth:`SlackLMI.solve_interval` maximizes
the slack of :math:`W \preceq -\eta I` (D, G normalized as above) and the result is *checked*
in numpy (:func:`check_interval_certificate`: D and Q made PSD, W rebuilt from them, its
largest eigenvalue less a bound of its rounding, :math:`10^3 (n_x + q)\epsilon` times the sum of
its terms' norms). There is no Taylor remainder: an interval is certified or it is not. A
model remainder (:attr:`FrequencyLoop.perturbation`: every :math:`[A\; B_w] + E` with
:math:`\|E\| \le \varepsilon`, a sampled loop's truncated series) moves W by at most
:math:`\varepsilon(2\|P\|\|[A\; B_w]\| + \|P\|\varepsilon + 2\|Q\|)`, which is subtracted too, so the
certificate holds for each such loop (the proof above applies to each); the LMI is solved with
that move included (bounds :math:`\bar p \ge \|P\|`, :math:`\bar q \ge \|Q\|` as variables).

*Where an interval fails* (the walk halves it down to 1e-3 rad), the point certificate at
its left end is used with a bound of its spread. With :math:`R_0 = (e^{j\theta_0} I - A)^{-1}`
and :math:`\epsilon = e^{j\theta} - e^{j\theta_0}` (:math:`|\epsilon| \le |\theta - \theta_0|`), exactly

.. math::

    M(\theta) - M(\theta_0) = -\epsilon\, C_z R_0 (I + \epsilon R_0)^{-1} R_0 B_w,

so M is smooth in theta with derivatives bounded through :math:`R_0` (or A's modes), and
:func:`radii` bounds :math:`\lambda_{\max}(F(M(\theta)))` by a third-order Taylor argument
(its docstring) kept below 0.1 of the checked slack (the 10 % safety). Where even the point
certificate fails, the size p of the uncertainty set is lowered (bisection of the LMI at that
frequency) and the walk goes on: intervals certified for a larger set hold for a smaller one.
:func:`cover` walks [0, pi] with such intervals, each starting where the last ended, so
**every** frequency is covered, including isolated ones (omega = 0, a crossing, Nyquist)
where a real-parameter mu can be nonzero while it is zero around them.

**A bounded remainder of the model** (:attr:`FrequencyLoop.perturbation`, e.g. a sampled
loop's truncated exponential series, :mod:`segctrl.robust.sampled`): the loop is certified for
every :math:`A + E_a`, :math:`B_w + E_b` with :math:`\|E_a\| \le \epsilon_a`,
:math:`\|E_b\| \le \epsilon_b` at once: the KYP intervals as above; for a point certificate, on
an interval with :math:`\sup\|R\| \le r` (:math:`r = \|R_0\|/(1 - |t|\|R_0\|)`, and
:math:`\epsilon_a r < 1`), :math:`\|M' - M\| \le \|C_z\|\, r\,(\epsilon_a r\|B_w\| + \epsilon_b)/(1 - \epsilon_a r)`,
added to the bound of :func:`radii` before the slack test; the balancing similarity scales
:math:`\epsilon_a` by its condition number. No pole of a perturbed nominal reaches the circle
(:math:`\epsilon_a r < 1` on every point interval; on a KYP interval an eigenvector x of
:math:`A + E_a` on the arc would give :math:`\xi = (x, 0)` with :math:`\xi^*W\xi \ge 0`), so zero
exclusion applies to each perturbed loop.

With the nominal loop stable (checked), zero exclusion over the connected set
:math:`\{t\Delta\}` gives stability for every admissible :math:`\Delta`: no pole can reach the
stability boundary (or infinity) without :math:`\det(I - M\Delta) = 0` somewhere on it.
The result is rigorous up to floating-point rounding in the checks (bounded as above for
the interval certificates; a 10 % safety factor on the slack for the point ones).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import SegctrlError

__all__ = ["Block", "Certificate", "FrequencyLoop", "IntervalCertificate", "SlackLMI", "check_certificate",
           "check_interval_certificate", "cover", "need_clarabel", "radii"]


def need_clarabel() -> Any:
    """Import Clarabel (the conic solver of the LMIs), or raise a user error naming what to install."""
    try:
        import clarabel
    except ImportError:
        raise SegctrlError("the robust analysis needs the Clarabel conic solver: "
                           "pip install 'segctrl[robust]'") from None
    return clarabel


@dataclass(frozen=True)
class Block:
    """One block of the uncertainty structure.

    Attributes
    ----------
    kind : {"real", "complex", "full"}
        A repeated real scalar :math:`\\delta I` (a parameter), a repeated complex scalar
        :math:`\\delta I` (the disk), or a full square complex block :math:`\\|\\Delta\\| \\le 1`
        (a remainder of bounded norm; its scaling is :math:`dI`, no G).
    size : int
        Its number of repetitions.
    """

    kind: str
    size: int


@dataclass
class FrequencyLoop:
    """The loop ``M = Dzw + Cz (z I - A)^{-1} Bw`` on the unit circle ``z = exp(j theta)``, theta in [0, pi].

    Build it with :meth:`continuous` or :meth:`discrete`.
    """

    a: NDArray[np.float64]
    bw: NDArray[np.float64]
    cz: NDArray[np.float64]
    dzw: NDArray[np.float64]
    dt: float | None
    c: float  # bilinear-transform frequency (rad/s), continuous only
    #: (eps_a, eps_b): the loop is certified for every A + E_a, Bw + E_b with ||E_a|| <= eps_a,
    #: ||E_b|| <= eps_b as well (a bounded remainder of the model, absorbed in the slack)
    perturbation: tuple[float, float] = (0.0, 0.0)

    @staticmethod
    def continuous(a: Any, bw: Any, cz: Any, dzw: Any) -> FrequencyLoop:
        """From ``x' = A x + Bw w, z = Cz x + Dzw w`` (A Hurwitz): the bilinear transform."""
        a, bw, cz, dzw = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (a, bw, cz, dzw))
        n = a.shape[0]
        mods = np.abs(np.linalg.eigvals(a))
        mods = mods[mods > 1e-12]
        c = float(np.exp(np.mean(np.log(mods)))) if mods.size else 1.0
        ri = np.linalg.inv(c * np.eye(n) - a)
        s2c = math.sqrt(2 * c)
        return FrequencyLoop(ri @ (c * np.eye(n) + a), s2c * ri @ bw, s2c * cz @ ri, dzw + cz @ ri @ bw, None, c)

    @staticmethod
    def discrete(a: Any, bw: Any, cz: Any, dzw: Any, dt: float) -> FrequencyLoop:
        """From ``x+ = A x + Bw w, z = Cz x + Dzw w`` with sample time ``dt`` (s)."""
        a, bw, cz, dzw = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (a, bw, cz, dzw))
        return FrequencyLoop(a, bw, cz, dzw, float(dt), 0.0)

    def balanced(self) -> FrequencyLoop:
        """The same M with its states and channels scaled (diagonal, powers of 2) to similar sizes.

        A state similarity leaves M unchanged; a diagonal channel scaling T gives
        :math:`T M T^{-1}`, which has the same mu (T commutes with every :math:`\\Delta` of
        repeated scalars) and whose certificates map back as :math:`(T D T, T G T)`. It keeps the
        LMIs well conditioned and the interval bounds (norms) tight. A model remainder
        (:attr:`perturbation`) is carried into the new coordinates (it grows by the scalings'
        spread, which is then capped at :math:`2^{10}`).
        """
        from scipy.linalg import matrix_balance

        n = self.a.shape[0]
        big = np.block([[self.a, self.bw], [self.cz, self.dzw]])
        with warnings.catch_warnings():  # scipy casts a NaN exponent of an all-zero row (a state nothing reads)
            warnings.simplefilter("ignore", RuntimeWarning)
            _, t = matrix_balance(np.abs(big) + 1e-300, permute=False, separate=True)
        sx, sw = t[0][:n], t[0][n:]
        if not (np.all(np.isfinite(t[0])) and np.all(t[0] > 0)):  # a scaling lost: none at all
            sx, sw = np.ones(n), np.ones(t[0].size - n)
        if any(self.perturbation):
            # the remainder grows by the scalings' spread (below): keep it within 2^10 (a state
            # that nothing reaches, such as a delay's, is otherwise scaled without limit)
            mid = float(np.median(np.log2(sx)))
            sx, sw = (np.exp2(np.clip(np.log2(v), mid - 5, mid + 5)) for v in (sx, sw))
        a = self.a * (1 / sx)[:, None] * sx[None, :]
        bw = self.bw * (1 / sx)[:, None] * sw[None, :]
        cz = self.cz * (1 / sw)[:, None] * sx[None, :]
        dzw = self.dzw * (1 / sw)[:, None] * sw[None, :]
        # the remainder in the new coordinates: S^-1 E_a S and S^-1 E_b T_w
        ea, eb = self.perturbation
        cond = float(np.max(sx) / np.min(sx))
        pert = (ea * cond, eb * float(np.max(sw)) / float(np.min(sx)))
        return FrequencyLoop(a, bw, cz, dzw, self.dt, self.c, pert)

    def omega(self, theta: float) -> float:
        """The frequency (rad/s) of theta (inf at pi for a continuous loop)."""
        if self.dt is not None:
            return theta / self.dt
        return math.inf if theta >= math.pi - 1e-15 else self.c * math.tan(theta / 2)

    def theta(self, omega: float) -> float:
        """The theta of a frequency (rad/s), clipped to [0, pi]."""
        if self.dt is not None:
            return min(max(omega * self.dt, 0.0), math.pi)
        return math.pi if math.isinf(omega) else 2 * math.atan(max(omega, 0.0) / self.c)

    def modes(self) -> tuple[NDArray[np.complex128], NDArray[np.complex128], NDArray[np.complex128]] | None:
        """``(lambda, Cz V, V^-1 Bw)`` of A's eigendecomposition (None if V is ill-conditioned)."""
        if not hasattr(self, "_modes"):
            lam, v = np.linalg.eig(self.a)
            self._modes = None if np.linalg.cond(v) > 1e8 else (lam, self.cz @ v, np.linalg.solve(v, self.bw))
        return self._modes

    def resolvent(self, theta: float) -> NDArray[np.complex128]:
        """``(exp(j theta) I - A)^{-1}``."""
        n = self.a.shape[0]
        return np.linalg.inv(np.exp(1j * theta) * np.eye(n) - self.a)

    def at(self, theta: float) -> NDArray[np.complex128]:
        """M at theta."""
        return self.dzw + self.cz @ self.resolvent(theta) @ self.bw


def _svec_index(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Rows, columns, weights of Clarabel's PSD-triangle vector (upper, by columns, sqrt 2 off the diagonal)."""
    rows, cols = [], []
    for j in range(n):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    r, c = np.array(rows), np.array(cols)
    return r, c, np.where(r == c, 1.0, math.sqrt(2.0))


def _embed(h: NDArray[np.complex128]) -> NDArray[np.float64]:
    """The real symmetric 2n x 2n image of a Hermitian n x n matrix (PSD iff it is)."""
    return np.block([[h.real, -h.imag], [h.imag, h.real]])


def _svec_map(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64]]:
    """Where each entry of the PSD-triangle vector of the real embedding of an n x n Hermitian H comes from.

    Entry k is ``sign_k * (Im if imag_k else Re) H[i_k, j_k]``, the weight sqrt 2 off the
    diagonal included (the embedding ``[[Re, -Im], [Im, Re]]``, :func:`_embed`).
    """
    r, c, w = _svec_index(2 * n)
    imag = (r >= n) != (c >= n)
    sign = np.where(imag & (r < n), -1.0, 1.0) * w
    return r % n, c % n, imag, sign


def _hermitian_basis(n: int, offset: int = 0, size: int | None = None) -> NDArray[np.complex128]:
    """The real basis (e_ij + e_ji, j(e_ij - e_ji)) of Hermitian matrices on a diagonal block, shape (k, n, n)."""
    size = n if size is None else size
    out = []
    for i in range(size):
        for j in range(i, size):
            e = np.zeros((n, n), dtype=complex)
            e[offset + i, offset + j] = e[offset + j, offset + i] = 1.0
            out.append(e)
            if j > i:
                e = np.zeros((n, n), dtype=complex)
                e[offset + i, offset + j], e[offset + j, offset + i] = 1j, -1j
                out.append(e)
    return np.array(out).reshape(-1, n, n)


class SlackLMI:
    r"""The D-G scaling LMI of one block structure: maximize :math:`\eta` with :math:`F(M) \preceq -\eta I`.

    Written in the basis form :math:`F = \sum_i x_i F_i(M)` (:math:`x`: the real coordinates of
    D and G on the block structure; the :math:`F_i` built at once, as stacked matrix products)
    and handed to Clarabel as PSD-triangle cones of the real embedding: the LMI itself, and on
    each block :math:`0 \preceq D_k \preceq I`, :math:`-I \preceq G_k \preceq I` (D and G are block
    diagonal, so these are :math:`0 \preceq D \preceq I`, :math:`-I \preceq G \preceq I`).
    :meth:`solve_interval` is the same LMI over a whole frequency interval (the generalized
    KYP lemma, module docstring).

    Parameters
    ----------
    blocks : list of Block
        The structure (sizes sum to M's dimension).
    """

    def __init__(self, blocks: list[Block]) -> None:
        self.clarabel = need_clarabel()
        self.blocks = list(blocks)
        n = sum(b.size for b in blocks)
        self.n = n
        nvars = sum(b.size * b.size * (2 if b.kind == "real" else 1) for b in self.blocks)
        if nvars * n * n * 16 > 2**31:  # the stacked basis alone would pass 2 GiB: no LMI of this size is solvable
            raise SegctrlError(f"the D-G LMI of {n} channels (blocks {[(b.kind, b.size) for b in self.blocks]}) "
                               f"is too large ({nvars} scaling variables): reduce the uncertain system's LFT")
        dparts: list[NDArray[np.complex128]] = []
        gparts: list[NDArray[np.complex128]] = []
        spans = []  # (block, offset, d range, g range)
        k = nd = ng = 0
        for b in self.blocks:
            if b.kind == "full":  # a full complex block: D = d I on it, no G
                e = np.zeros((1, n, n), dtype=complex)
                e[0, k:k + b.size, k:k + b.size] = np.eye(b.size)
                dparts.append(e)
                spans.append((b, k, (nd, nd + 1), (ng, ng)))
                nd += 1
            else:
                hb = _hermitian_basis(n, k, b.size)
                dparts.append(hb)
                gk = len(hb) if b.kind == "real" else 0
                if gk:
                    gparts.append(hb)
                spans.append((b, k, (nd, nd + len(hb)), (ng, ng + gk)))
                nd, ng = nd + len(hb), ng + gk
            k += b.size
        self.dbasis = np.concatenate(dparts) if dparts else np.zeros((0, n, n), complex)
        self.gbasis = np.concatenate(gparts) if gparts else np.zeros((0, n, n), complex)
        self.nd, self.ng = nd, ng
        self.nx = nd + ng + 1
        self._map = _svec_map(n)
        self.m = len(self._map[0])
        self._sv_i = np.where(self._map[0] == self._map[1], 1.0, 0.0) * (~self._map[2])
        self.solves = 0
        self.last_seconds = 0.0
        self.equilibrate = False
        # the constant cones, per block: D_k >= 0, I - D_k >= 0, I - G_k >= 0, I + G_k >= 0
        rows_a, rows_b, cones = [], [], []
        for b, off, (d0, d1), (g0, g1) in spans:
            if b.kind == "full":  # 0 <= d <= 1
                a = np.zeros((2, self.nx))
                a[0, d0], a[1, d0] = -1.0, 1.0
                rows_a.append(a)
                rows_b.append(np.array([0.0, 1.0]))
                cones.append(("nonneg", 2))
                continue
            bmap = _svec_map(b.size)
            eye_b = np.where(bmap[0] == bmap[1], 1.0, 0.0) * (~bmap[2])
            sub = self.dbasis[d0:d1, off:off + b.size, off:off + b.size]
            dc = self._svec_h(sub, bmap)
            for sgn, rhs in ((-1.0, np.zeros(len(eye_b))), (1.0, eye_b)):
                a = np.zeros((len(eye_b), self.nx))
                a[:, d0:d1] = sgn * dc
                rows_a.append(a)
                rows_b.append(rhs)
                cones.append(("psd", 2 * b.size))
            if g1 > g0:
                gc = self._svec_h(self.gbasis[g0:g1, off:off + b.size, off:off + b.size], bmap)
                for sgn in (1.0, -1.0):
                    a = np.zeros((len(eye_b), self.nx))
                    a[:, nd + g0:nd + g1] = sgn * gc
                    rows_a.append(a)
                    rows_b.append(eye_b)
                    cones.append(("psd", 2 * b.size))
        self._fixed_a = np.vstack(rows_a)
        self._fixed_b = np.concatenate(rows_b)
        self._fixed_cones = cones

    def _svec_h(self, h: NDArray[np.complex128], where: tuple[NDArray[Any], ...] | None = None) -> NDArray[np.float64]:
        """Columns: the PSD-triangle vectors of the real embeddings of a stack of Hermitian matrices (k, n, n)."""
        hi, hj, imag, sign = self._map if where is None else where
        v = h[:, hi, hj]
        return (np.where(imag[None, :], v.imag, v.real) * sign[None, :]).T

    def _settings(self) -> Any:
        settings = self.clarabel.DefaultSettings()
        settings.verbose = False
        # the certificate is checked afterwards: a moderately accurate optimum is enough
        settings.tol_gap_abs = settings.tol_gap_rel = 1e-6
        settings.tol_feas = 1e-7
        settings.max_iter = 60
        settings.equilibrate_enable = self.equilibrate
        settings.max_threads = 1  # measured faster on a shared 2-core machine, and no oversubscription in workers
        return settings

    def _run(self, lmi_cols: NDArray[np.float64], big: int, extra_a: NDArray[np.float64] | None = None,
             extra_cones: list[tuple[str, int]] | None = None) -> NDArray[np.float64] | None:
        """Maximize eta (the last variable) with ``-(lmi_cols x) in PSD(big)`` and the constant cones; x or None."""
        from scipy import sparse

        cl = self.clarabel
        nx = lmi_cols.shape[1]
        fixed = self._fixed_a
        if fixed.shape[1] != nx:  # more variables than D, G (and eta last)
            fixed = np.hstack([fixed[:, :-1], np.zeros((fixed.shape[0], nx - fixed.shape[1])), fixed[:, -1:]])
        parts = [lmi_cols, fixed] + ([extra_a] if extra_a is not None else [])
        a = sparse.csc_matrix(np.vstack(parts))
        b = np.concatenate([np.zeros(lmi_cols.shape[0]), self._fixed_b,
                            np.zeros(0 if extra_a is None else extra_a.shape[0])])
        q = np.zeros(nx)
        q[-1] = -1.0
        cones = [cl.PSDTriangleConeT(n) if kind == "psd" else cl.NonnegativeConeT(n)
                 for kind, n in [("psd", big), *self._fixed_cones, *(extra_cones or [])]]
        self.solves += 1
        t0 = time.perf_counter()
        sol = cl.DefaultSolver(sparse.csc_matrix((nx, nx)), q, a, b, cones, self._settings()).solve()
        self.last_seconds = time.perf_counter() - t0
        x = np.asarray(sol.x, dtype=float)
        return x if x.size == nx and np.all(np.isfinite(x)) else None

    def _dg(self, x: NDArray[np.float64]) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        d = np.tensordot(x[:self.nd], self.dbasis, 1)
        g = (np.tensordot(x[self.nd:self.nd + self.ng], self.gbasis, 1) if self.ng
             else np.zeros((self.n, self.n), dtype=complex))
        return d, g

    def solve(self, m: NDArray[np.complex128]) -> Certificate:
        """Best certificate for M (shape (n, n)); its ``eta`` is checked, not the solver's."""
        mh = m.conj().T
        fd = mh[None] @ self.dbasis @ m[None] - self.dbasis
        fg = 1j * (self.gbasis @ m[None] - mh[None] @ self.gbasis)
        # s = -(sum x_i F_i) - eta I >= 0  ->  A x + s = 0 with A = [F_i ..., I]
        cols = np.hstack([self._svec_h(fd), self._svec_h(fg), self._sv_i[:, None]])
        x = self._run(cols, 2 * self.n)
        if x is None:
            return Certificate(-math.inf, np.eye(self.n, dtype=complex), np.zeros((self.n, self.n), complex))
        return check_certificate(m, *self._dg(x))

    def solve_interval(self, a: NDArray[np.float64], bw: NDArray[np.float64], cz: NDArray[np.float64],
                       dzw: NDArray[np.float64], theta1: float, theta2: float,
                       perturbation: tuple[float, float] = (0.0, 0.0)) -> IntervalCertificate:
        r"""Best (D, G) valid on all of :math:`\theta \in [\theta_1, \theta_2]` for
        ``M = dzw + cz (z I - a)^{-1} bw`` (cz, dzw already row-scaled), by the generalized KYP
        lemma (module docstring); its ``eta`` is checked, not the solver's."""
        ns, q = a.shape[0], self.n
        big = ns + q
        u = np.hstack([cz, dzw]).astype(complex)
        ab = np.hstack([a, bw]).astype(complex)
        tc, tw = 0.5 * (theta1 + theta2), 0.5 * (theta2 - theta1)
        hb = _hermitian_basis(ns)
        np_ = len(hb)

        def lower_right(e: NDArray[np.complex128]) -> NDArray[np.complex128]:
            out = np.zeros((len(e), big, big), dtype=complex)
            out[:, ns:, ns:] = e
            return out

        def upper_left(e: NDArray[np.complex128]) -> NDArray[np.complex128]:
            out = np.zeros((len(e), big, big), dtype=complex)
            out[:, :ns, :ns] = e
            return out

        uh, abh = u.conj().T, ab.conj().T
        wd = uh[None] @ self.dbasis @ u[None] - lower_right(self.dbasis)
        gu = self.gbasis @ u[None]  # (k, q, big)
        wg = np.zeros((self.ng, big, big), dtype=complex)
        wg[:, ns:, :] += 1j * gu
        wg[:, :, ns:] += -1j * gu.conj().transpose(0, 2, 1)
        wp = abh[None] @ hb @ ab[None] - upper_left(hb)
        hq = np.exp(1j * tc) * (abh[None] @ hb)  # (k, big, ns)
        wq = -2 * math.cos(tw) * upper_left(hb)
        wq[:, :, :ns] += hq
        wq[:, :ns, :] += hq.conj().transpose(0, 2, 1)
        bmap = _svec_map(big)
        eye_big = (np.where(bmap[0] == bmap[1], 1.0, 0.0) * (~bmap[2]))[:, None]
        eps = math.hypot(*perturbation)
        # with a model remainder: bounds pb >= ||P||, qb >= ||Q|| and the LMI tightened by the
        # largest move of W over the remainder, eps (2 ||[A Bw]|| + eps) pb + 2 eps qb (the check's)
        extra = [] if eps == 0 else [eps * (2 * float(np.linalg.norm(ab, 2)) + eps) * eye_big, 2 * eps * eye_big]
        cols = np.hstack([self._svec_h(wd, bmap), self._svec_h(wg, bmap), self._svec_h(wp, bmap),
                          self._svec_h(wq, bmap), *extra, eye_big])
        nx = cols.shape[1]
        qmap = _svec_map(ns)
        k0 = self.nd + self.ng
        hq_cols = self._svec_h(hb, qmap)
        eye_ns = np.where(qmap[0] == qmap[1], 1.0, 0.0) * (~qmap[2])
        qa = np.zeros((len(qmap[0]), nx))  # Q >= 0
        qa[:, k0 + np_:k0 + 2 * np_] = -hq_cols
        rows, cones = [qa], [("psd", 2 * ns)]
        if eps:  # pb I - P >= 0, pb I + P >= 0, qb I - Q >= 0
            for sl, sgn, var in ((slice(k0, k0 + np_), 1.0, 0), (slice(k0, k0 + np_), -1.0, 0),
                                 (slice(k0 + np_, k0 + 2 * np_), 1.0, 1)):
                r = np.zeros((len(qmap[0]), nx))
                r[:, sl] = sgn * hq_cols
                r[:, k0 + 2 * np_ + var] = -eye_ns
                rows.append(r)
                cones.append(("psd", 2 * ns))
        x = self._run(cols, 2 * big, np.vstack(rows), cones)
        if x is None:
            z = np.zeros((ns, ns), dtype=complex)
            return IntervalCertificate(-math.inf, np.eye(q, dtype=complex), np.zeros((q, q), complex), z, z)
        d, g = self._dg(x)
        k = self.nd + self.ng
        p = np.tensordot(x[k:k + np_], hb, 1)
        qq = np.tensordot(x[k + np_:k + 2 * np_], hb, 1)
        return check_interval_certificate(a, bw, cz, dzw, theta1, theta2, d, g, p, qq, perturbation)


@dataclass(frozen=True)
class Certificate:
    """A checked D-G certificate: ``eta = -lambda_max(F)`` (> 0: valid), with its D and G."""

    eta: float
    d: NDArray[np.complex128]
    g: NDArray[np.complex128]


def check_certificate(m: NDArray[np.complex128], d: NDArray[np.complex128],
                      g: NDArray[np.complex128]) -> Certificate:
    """Recompute the slack of (D, G) for M in numpy (D made Hermitian PSD, G Hermitian)."""
    n = m.shape[0]
    d = (d + d.conj().T) / 2
    g = (g + g.conj().T) / 2
    lam = np.linalg.eigvalsh(d)
    if lam[0] < 0:
        d = d + (-lam[0]) * np.eye(n)  # a multiple of I keeps the block structure
    f = m.conj().T @ d @ m + 1j * (g @ m - m.conj().T @ g) - d
    f = (f + f.conj().T) / 2
    return Certificate(float(-np.linalg.eigvalsh(f)[-1]), d, g)


@dataclass(frozen=True)
class IntervalCertificate:
    """A checked generalized-KYP certificate on a frequency interval (module docstring).

    ``eta`` is :math:`-\\lambda_{\\max}` of the checked KYP matrix less the bound of its rounding
    (> 0: valid on the whole interval), with the scalings D, G and the KYP multipliers P, Q.
    """

    eta: float
    d: NDArray[np.complex128]
    g: NDArray[np.complex128]
    p: NDArray[np.complex128]
    q: NDArray[np.complex128]


def _psd_shift(x: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """x made Hermitian, and PSD by adding a multiple of I if needed (keeps any block structure)."""
    x = (x + x.conj().T) / 2
    lam = np.linalg.eigvalsh(x)[0]
    return x + (-lam) * np.eye(len(x)) if lam < 0 else x


def check_interval_certificate(a: NDArray[np.float64], bw: NDArray[np.float64], cz: NDArray[np.float64],
                               dzw: NDArray[np.float64], theta1: float, theta2: float, d: NDArray[np.complex128],
                               g: NDArray[np.complex128], p: NDArray[np.complex128],
                               q: NDArray[np.complex128],
                               perturbation: tuple[float, float] = (0.0, 0.0)) -> IntervalCertificate:
    r"""Recompute the KYP matrix of (D, G, P, Q) in numpy and its slack, less a bound of its rounding.

    D and Q are made Hermitian PSD (a multiple of I added if needed), G and P Hermitian. The
    rounding bound is :math:`10^3 (n_x + q)\,\epsilon` times the sum of the norms of the matrix's
    terms, far above the error of forming them and of the eigenvalue (both a small multiple of
    :math:`(n_x + q)\,\epsilon` times that sum). With a model remainder ``perturbation`` = (e_a, e_b)
    (every :math:`[A\; B_w] + E`, :math:`\|E\| \le \varepsilon = (e_a^2 + e_b^2)^{1/2}`), W moves by
    at most :math:`\varepsilon(2\|P\|\|[A\; B_w]\| + \|P\|\varepsilon + 2\|Q\|)`, also subtracted: the
    certificate then holds for every such loop (the KYP argument applies to each).
    """
    ns, nq = a.shape[0], cz.shape[0]
    big = ns + nq
    d, q = _psd_shift(d), _psd_shift(q)
    g, p = (g + g.conj().T) / 2, (p + p.conj().T) / 2
    u = np.hstack([cz, dzw]).astype(complex)
    ab = np.hstack([a, bw]).astype(complex)
    tc, tw = 0.5 * (theta1 + theta2), 0.5 * (theta2 - theta1)
    uh, abh = u.conj().T, ab.conj().T
    w = uh @ d @ u + abh @ p @ ab
    w[ns:, ns:] -= d
    w[:ns, :ns] -= p + 2 * math.cos(tw) * q
    jgu = 1j * (g @ u)
    w[ns:, :] += jgu
    w[:, ns:] += jgu.conj().T
    hq = np.exp(1j * tc) * (abh @ q)
    w[:, :ns] += hq
    w[:ns, :] += hq.conj().T
    w = (w + w.conj().T) / 2
    nu, nab = np.linalg.norm(u, 2), np.linalg.norm(ab, 2)
    nd, ng, npp, nqq = (float(np.linalg.norm(x, 2)) for x in (d, g, p, q))
    scale = nd * (nu * nu + 1) + 2 * ng * nu + npp * (nab * nab + 1) + nqq * (2 * nab + 2)
    rounding = 1e3 * big * np.finfo(float).eps * scale
    # every loop (A + E_a, Bw + E_b) within the perturbation: W changes by at most this
    eps = math.hypot(*perturbation)
    moved = eps * (2 * npp * nab + npp * eps + 2 * nqq)
    return IntervalCertificate(float(-np.linalg.eigvalsh(w)[-1]) - rounding - moved, d, g, p, q)


@dataclass
class CoverResult:
    """What :func:`cover` certified.

    Attributes
    ----------
    p : float
        The certified size: ``det(I - diag(row_scale(p)) M Delta) != 0`` on all of [0, pi] (and
        at z = infinity for a discrete loop). 0 if nothing could be certified.
    intervals : list of (float, float, float)
        (theta_lo, theta_hi, p at the time) of each certified interval.
    solves : int
        LMI solves used.
    bottleneck_theta : float or None
        Where p was last lowered.
    complete : bool
        False if the solve budget ran out (p is then 0: no guarantee).
    """

    p: float
    intervals: list[tuple[float, float, float]] = field(default_factory=list)
    solves: int = 0
    bottleneck_theta: float | None = None
    complete: bool = True


def _lmax(f: NDArray[np.complex128]) -> float:
    return float(np.linalg.eigvalsh((f + f.conj().T) / 2)[-1])


def radii(loop: FrequencyLoop, cert: Certificate, scale: NDArray[np.float64], theta: float) -> tuple[float, float]:
    r"""How far below and above theta the certificate holds: (h_left, h_right) in rad of theta.

    A third-order Taylor argument about :math:`\theta_0` (``theta``). With the row scale S,
    :math:`M(\theta_0 \pm t) = M_0 \pm t M_1 + \tfrac{t^2}{2} M_2 + r_3`, the derivatives exact
    (:math:`M_1 = -j z_0 C R_0^2 B`, :math:`M_2 = C(z_0 R_0^2 - 2 z_0^2 R_0^3)B`, C the scaled
    :math:`C_z`, B :math:`B_w`) and :math:`\|r_3\| \le \tfrac{t^3}{6}\max\|M'''\|` over the interval,
    bounded by the modal sum :math:`\sum_i w_i (d_i^{-2} + 6 d_i^{-3} + 6 d_i^{-4})`
    (:math:`w_i = \|C v_i\|\|u_i^T B\|`, :math:`d_i = |z_0 - \lambda_i| - t \le |z - \lambda_i|`) or,
    when the eigenvectors are ill-conditioned, by
    :math:`\|CR_0\|\|R_0B\|(q^{-2} + 6\|R_0\|q^{-3} + 6\|R_0\|^2q^{-4})`, :math:`q = 1 - t\|R_0\|`
    (:math:`M''' = jC(zR^2 - 6z^2R^3 + 6z^3R^4)B`). Writing :math:`L(X) = X^*DM_0 + M_0^*DX + j(GX - X^*G)`
    and :math:`E = M - M_0`, exactly :math:`F(M) = F_0 + L(E) + E^*DE`, so

    .. math::

        F(M) = F_0 \pm t F_1 + t^2 F_2 + \Big[L(r_3) \pm t(M_1^*DQ + Q^*DM_1) + Q^*DQ\Big],\quad
        F_1 = L(M_1),\; F_2 = M_1^*DM_1 + \tfrac12 L(M_2),\; Q = \tfrac{t^2}{2}M_2 + r_3,

    and the bracket has norm at most
    :math:`\rho = (2\|DM_0\| + 2\|G\|)\|r_3\| + 2t\,\|D^{1/2}M_1\|\,q_n + q_n^2` with
    :math:`q_n = \tfrac{t^2}{2}\|D^{1/2}M_2\| + \|D^{1/2}\|\|r_3\|`. With :math:`F_2^+` the PSD part
    of :math:`F_2` and :math:`t^2 \le t h` on [0, h],
    :math:`F_0 \pm tF_1 + t^2F_2 \preceq F_0 + t(\pm F_1 + hF_2^+)`, whose largest eigenvalue is
    convex in t: at most the larger of its end values :math:`\lambda_{\max}(F_0)` and
    :math:`\lambda_{\max}(F_0 \pm hF_1 + h^2F_2^+)`. The radius is the largest h (bisection, to 5 %)
    at which that plus :math:`\rho(h)` (increasing in h) is at most 0.1 of
    :math:`\lambda_{\max}(F_0) < 0`: 10 % of the checked slack is kept as the safety for rounding.

    With a model remainder (:attr:`FrequencyLoop.perturbation`: every :math:`A + E_a`,
    :math:`B_w + E_b`), :math:`\|M' - M\| \le e_p = \|C\| r (e_a r \|B_w\| + e_b)/(1 - e_a r)` on the
    interval (:math:`r = \|R_0\|/(1 - h\|R_0\|) \ge \|(zI - A)^{-1}\|`), and :math:`\rho` gains
    :math:`(2\|DM_0\| + 2\|G\|)e_p + 2(h\|D^{1/2}M_1\| + q_n)\|D^{1/2}\|e_p + \|D\|e_p^2`.
    """
    s = np.asarray(scale, dtype=float)
    r0 = loop.resolvent(theta)
    z0 = np.exp(1j * theta)
    cz = s[:, None] * loop.cz
    cr, rb = cz @ r0, r0 @ loop.bw
    crrb = cr @ rb
    m0 = s[:, None] * loop.dzw + cr @ loop.bw
    m1 = -1j * z0 * crrb
    m2 = z0 * crrb - 2 * z0 * z0 * (cr @ r0 @ rb)
    d, g = cert.d, cert.g
    mh0 = m0.conj().T
    dm0 = d @ m0

    def lin(x: NDArray[np.complex128]) -> NDArray[np.complex128]:
        dx = d @ x
        return x.conj().T @ dm0 + mh0 @ dx + 1j * (g @ x - x.conj().T @ g)

    f0 = mh0 @ dm0 + 1j * (g @ m0 - mh0 @ g) - d
    l0 = _lmax(f0)
    if not l0 < 0:
        return 0.0, 0.0
    f1 = lin(m1)
    f2 = m1.conj().T @ d @ m1 + 0.5 * lin(m2)
    w2, v2 = np.linalg.eigh((f2 + f2.conj().T) / 2)
    f2p = (v2 * np.maximum(w2, 0.0)) @ v2.conj().T
    lam, v = np.linalg.eigh((d + d.conj().T) / 2)
    sq = (v * np.sqrt(np.maximum(lam, 0.0))) @ v.conj().T
    k_lin = 2 * np.linalg.norm(dm0, 2) + 2 * np.linalg.norm(g, 2)
    a1, a2 = np.linalg.norm(sq @ m1, 2), np.linalg.norm(sq @ m2, 2)
    nsq = math.sqrt(max(float(lam[-1]), 0.0))
    md = loop.modes()
    if md is not None:  # the modal bound: M = Dzw + sum_i c_i b_i^T / (z - lambda_i)
        wts = np.linalg.norm(s[:, None] * md[1], axis=0) * np.linalg.norm(md[2], axis=1)
        dist = np.abs(z0 - md[0])
    nr0, ncrb = np.linalg.norm(r0, 2), np.linalg.norm(cr, 2) * np.linalg.norm(rb, 2)
    ea, eb = loop.perturbation
    ncz, nbw = np.linalg.norm(cz, 2), np.linalg.norm(loop.bw, 2)
    target = 0.1 * l0

    def remainder(t: float) -> float:
        """Bound of ||M' - M|| on the interval for every perturbed loop (A + E_a, Bw + E_b)."""
        if ea == 0 and eb == 0:
            return 0.0
        if t * nr0 >= 1:
            return math.inf
        rt = nr0 / (1 - t * nr0)  # sup of ||(zI - A)^-1|| on the interval
        if ea * rt >= 1:
            return math.inf
        return float(ncz * rt * (ea * rt * nbw + eb) / (1 - ea * rt))

    def third(t: float) -> float:
        """A bound of ||M'''|| on |theta - theta0| <= t (inf where it fails)."""
        if md is not None:
            dl = dist - t
            if np.any(dl <= 0):
                return math.inf
            return float(np.sum(wts * (1 / dl**2 + 6 / dl**3 + 6 / dl**4)))
        q = 1 - t * nr0
        if q <= 0:
            return math.inf
        return float(ncrb * (1 / q**2 + 6 * nr0 / q**3 + 6 * nr0**2 / q**4))

    def ok(t: float, sign: float) -> bool:
        k3, ep = third(t), remainder(t)
        if not (math.isfinite(k3) and math.isfinite(ep)):
            return False
        r3 = t**3 / 6 * k3
        qn = 0.5 * t * t * a2 + nsq * r3
        rho = k_lin * r3 + 2 * t * a1 * qn + qn * qn
        if ep:  # F(M + E_p) - F(M) = L(E_p) + E^*DE_p + E_p^*DE + E_p^*DE_p, ||D^(1/2)E|| <= t a1 + qn
            rho += k_lin * ep + 2 * (t * a1 + qn) * nsq * ep + nsq * nsq * ep * ep
        if rho > target - l0:  # lambda_max >= l0: no h can pass
            return False
        return max(l0, _lmax(f0 + sign * t * f1 + t * t * f2p)) + rho <= target

    out = []
    for sign in (-1.0, 1.0):
        lo, hi = 0.0, 1e-3
        while ok(hi, sign) and hi < 2 * math.pi:
            lo, hi = hi, 2 * hi
        if hi >= 2 * math.pi and ok(hi, sign):
            out.append(hi)
            continue
        for _ in range(30):
            if hi - lo <= 0.05 * hi:
                break
            mid = 0.5 * (lo + hi)
            if ok(mid, sign):
                lo = mid
            else:
                hi = mid
        out.append(lo)
    return out[0], out[1]


def cover(loop: FrequencyLoop, lmi: SlackLMI, row_scale: Callable[[float], NDArray[np.float64]], p: float, *,
          rel_tol: float = 0.01, max_solves: int = 4000, eta_min: float = 1e-9) -> CoverResult:
    """Certify the largest p it can (at most the given p) over all of theta in [0, pi].

    Parameters
    ----------
    loop : FrequencyLoop
        The loop M on the unit circle.
    lmi : SlackLMI
        The LMI of the loop's block structure.
    row_scale : callable
        p -> the vector s scaling M's rows (the uncertainty set is ``diag(s) M`` against unit blocks);
        increasing in p.
    p : float
        The size to try first (> 0).
    rel_tol : float
        Where a certificate fails, p becomes (1 - rel_tol) times the LMI's largest size there.
    max_solves : int
        Budget of LMI solves; when exhausted the result has p = 0 and ``complete`` False.
    eta_min : float
        Smallest checked slack accepted.

    Returns
    -------
    CoverResult
    """
    res = CoverResult(p=p)
    loop = loop.balanced()
    nudged: list[float | None] = [None]

    def attempt(theta: float | None, p_try: float) -> tuple[Certificate, NDArray[np.complex128]]:
        m = loop.dzw if theta is None else loop.at(theta)
        s = row_scale(p_try)
        ms = np.asarray(s[:, None] * m, dtype=complex)
        res.solves += 1
        return lmi.solve(ms), ms

    def lower(theta: float | None) -> float:
        """Largest p' <= p (to rel_tol) that the LMI certifies at theta; 0 if none."""
        hi, lo = res.p, None
        trial = hi * (1 - 2 * rel_tol)  # where the walk lowers p, mu is usually just above it
        for _ in range(40):
            cert, _ = attempt(theta, trial)
            if cert.eta > eta_min:
                lo = trial
                break
            hi = trial
            trial /= 2 if trial > res.p / 2 else 4
        if lo is None:
            return 0.0
        while hi / lo > 1 + rel_tol / 2 and res.solves < max_solves:
            mid = math.sqrt(lo * hi)
            cert, _ = attempt(theta, mid)
            if cert.eta > eta_min:
                lo = mid
            else:
                hi = mid
        return lo * (1 - rel_tol / 2)

    def certify(theta: float | None) -> tuple[Certificate, NDArray[np.complex128]] | None:
        cert, ms = attempt(theta, res.p)
        if cert.eta > eta_min:
            return cert, ms
        if theta is not None and cert.eta == 0 and theta + 1e-4 <= math.pi:
            # a degenerate LMI (the solver's numerical failure, e.g. at omega = 0): a centre
            # 1e-4 away, whose interval must still reach back, before giving up
            cert, ms = attempt(theta + 1e-4, res.p)
            if cert.eta > eta_min:
                nudged[0] = theta + 1e-4
                return cert, ms
        res.p = lower(theta)
        res.bottleneck_theta = theta if theta is not None else math.inf
        if res.p <= 0:
            return None
        cert, ms = attempt(theta, res.p)
        return (cert, ms) if cert.eta > eta_min else None

    def interval(t1: float, t2: float) -> bool:
        """One generalized-KYP certificate on [t1, t2] at the current p."""
        s = row_scale(res.p)
        res.solves += 1
        cert = lmi.solve_interval(loop.a, loop.bw, s[:, None] * loop.cz, s[:, None] * loop.dzw, t1, t2,
                                  loop.perturbation)
        return cert.eta > eta_min

    def point_step(edge: float) -> float | None:
        """The point certificate at edge and its radii (p lowered where it fails): the new edge, None if none."""
        nudged[0] = None
        got = certify(edge)
        if got is None:
            return None
        cert, _ = got
        theta = edge if nudged[0] is None else nudged[0]
        h_left, h_right = radii(loop, cert, row_scale(res.p), theta)
        if theta - h_left <= edge and theta + h_right > edge + 1e-5:
            res.intervals.append((max(theta - h_left, 0.0), min(theta + h_right, math.pi), res.p))
            return theta + h_right
        # the certificate does not spread (by 1e-5 rad at least): lower p to gain slack there
        res.p *= 1 - rel_tol
        res.bottleneck_theta = theta
        return edge

    if loop.dt is not None:  # well-posedness: z = infinity
        if certify(None) is None:
            res.p = 0.0
            return res
    edge, width, w_min = 0.0, math.pi, 1e-3
    while edge < math.pi:
        if res.solves >= max_solves:
            res.p, res.complete = 0.0, False
            return res
        hi = min(edge + width, math.pi)
        if interval(edge, hi):
            res.intervals.append((edge, hi, res.p))
            edge, width = hi, 2 * (hi - edge)
            continue
        if hi - edge > 1.5 * w_min:
            width = max((hi - edge) / 4, w_min)
            continue
        # a narrow interval fails: mu is close to p there (or the LMI is degenerate)
        new_edge = point_step(edge)
        if new_edge is None:
            res.p = 0.0
            return res
        edge, width = new_edge, 4 * w_min
    return res
