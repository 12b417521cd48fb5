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
With :math:`R_0 = (e^{j\theta_0} I - A)^{-1}` and :math:`\epsilon = e^{j\theta} - e^{j\theta_0}`
(:math:`|\epsilon| \le |\theta - \theta_0|`), exactly

.. math::

    M(\theta) - M(\theta_0) = -\epsilon\, C_z R_0 (I + \epsilon R_0)^{-1} R_0 B_w, \qquad
    \|M(\theta) - M(\theta_0)\| \le e := \frac{|\epsilon| \, \|C_z R_0\| \|R_0 B_w\|}{1 - |\epsilon|\|R_0\|},

and :math:`F(M_0 + E) - F(M_0)` has norm at most
:math:`e(2\|D\|\|M_0\| + 2\|G\|) + \|D\| e^2`. The certificate found at :math:`\theta_0`
therefore holds on :math:`|\theta - \theta_0| \le h`, h chosen so that the bound stays below
0.9 of the checked slack (:func:`radii` uses the sharper second-order form of this bound, in the
certificate's own coordinates and with modal norms). :func:`cover` walks [0, pi] with such intervals, each overlapping
the last, so **every** frequency is covered, including isolated ones (omega = 0, a crossing,
Nyquist) where a real-parameter mu can be nonzero while it is zero around them. Where a
certificate fails, the size p of the uncertainty set is lowered (bisection of the LMI at that
frequency) and the walk goes on: intervals certified for a larger set hold for a smaller one.

With the nominal loop stable (checked), zero exclusion over the connected set
:math:`\{t\Delta\}` gives stability for every admissible :math:`\Delta`: no pole can reach the
stability boundary (or infinity) without :math:`\det(I - M\Delta) = 0` somewhere on it.
The result is rigorous up to floating-point rounding in the checks (a 10 % safety factor
is kept on the slack).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.errors import SegctrlError

__all__ = ["Block", "Certificate", "FrequencyLoop", "SlackLMI", "cover", "need_clarabel"]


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
        LMIs well conditioned and the interval bounds (norms) tight.
        """
        from scipy.linalg import matrix_balance

        n = self.a.shape[0]
        big = np.block([[self.a, self.bw], [self.cz, self.dzw]])
        _, t = matrix_balance(np.abs(big) + 1e-300, permute=False, separate=True)
        sx, sw = t[0][:n], t[0][n:]
        a = self.a * (1 / sx)[:, None] * sx[None, :]
        bw = self.bw * (1 / sx)[:, None] * sw[None, :]
        cz = self.cz * (1 / sw)[:, None] * sx[None, :]
        dzw = self.dzw * (1 / sw)[:, None] * sw[None, :]
        return FrequencyLoop(a, bw, cz, dzw, self.dt, self.c)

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


class SlackLMI:
    r"""The D-G scaling LMI of one block structure: maximize :math:`\eta` with :math:`F(M) \preceq -\eta I`.

    Written in the basis form :math:`F = \sum_i x_i F_i(M)` (:math:`x`: the real coordinates of
    D and G on the block structure) and handed to Clarabel as PSD-triangle cones of the real
    embedding: the LMI itself, :math:`0 \preceq D \preceq I` and :math:`-I \preceq G \preceq I`.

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
        dbasis: list[NDArray[np.complex128]] = []
        gbasis: list[NDArray[np.complex128]] = []
        k = 0
        for b in self.blocks:
            if b.kind == "full":  # a full complex block: D = d I on it, no G
                e = np.zeros((n, n), dtype=complex)
                e[k:k + b.size, k:k + b.size] = np.eye(b.size)
                dbasis.append(e)
                k += b.size
                continue
            for i in range(b.size):
                for j in range(i, b.size):
                    e = np.zeros((n, n), dtype=complex)
                    e[k + i, k + j] = e[k + j, k + i] = 1.0
                    dbasis.append(e)
                    if b.kind == "real":
                        gbasis.append(e)
                    if j > i:
                        e = np.zeros((n, n), dtype=complex)
                        e[k + i, k + j], e[k + j, k + i] = 1j, -1j
                        dbasis.append(e)
                        if b.kind == "real":
                            gbasis.append(e)
            k += b.size
        self.dbasis, self.gbasis = dbasis, gbasis
        self.nd, self.ng = len(dbasis), len(gbasis)
        self.rows, self.cols, self.w = _svec_index(2 * n)
        self.m = len(self.rows)
        self.solves = 0
        self.last_seconds = 0.0
        # the constant cones: D >= 0, I - D >= 0, I - G >= 0, I + G >= 0
        nx = self.nd + self.ng + 1
        sv_i = self._svec(np.eye(2 * n))
        blocks_a, blocks_b = [], []
        dcols = np.column_stack([self._svec(_embed(e)) for e in dbasis])
        gcols = np.column_stack([self._svec(_embed(e)) for e in gbasis]) if gbasis else np.zeros((self.m, 0))
        zd, zg, z1 = np.zeros((self.m, self.nd)), np.zeros((self.m, self.ng)), np.zeros((self.m, 1))
        blocks_a.append(np.hstack([-dcols, zg, z1]))
        blocks_b.append(np.zeros(self.m))
        blocks_a.append(np.hstack([dcols, zg, z1]))
        blocks_b.append(sv_i)
        if self.ng:
            blocks_a.append(np.hstack([zd, gcols, z1]))
            blocks_b.append(sv_i)
            blocks_a.append(np.hstack([zd, -gcols, z1]))
            blocks_b.append(sv_i)
        self._fixed_a = np.vstack(blocks_a)
        self._fixed_b = np.concatenate(blocks_b)
        self._sv_i = sv_i
        self.nx = nx

    def _svec(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return x[self.rows, self.cols] * self.w

    def solve(self, m: NDArray[np.complex128]) -> Certificate:
        """Best certificate for M (shape (n, n)); its ``eta`` is checked, not the solver's."""
        from scipy import sparse

        cl = self.clarabel
        mh = m.conj().T
        fcols = [self._svec(_embed(mh @ e @ m - e)) for e in self.dbasis]
        fcols += [self._svec(_embed(1j * (e @ m - mh @ e))) for e in self.gbasis]
        # s = -(sum x_i F_i) - eta I >= 0  ->  A x + s = 0 with A = [F_i ..., I]
        lmi_a = np.column_stack([*fcols, self._sv_i])
        a = sparse.csc_matrix(np.vstack([lmi_a, self._fixed_a]))
        b = np.concatenate([np.zeros(self.m), self._fixed_b])
        q = np.zeros(self.nx)
        q[-1] = -1.0
        settings = cl.DefaultSettings()
        settings.verbose = False
        # the certificate is checked afterwards: a moderately accurate optimum is enough
        settings.tol_gap_abs = settings.tol_gap_rel = 1e-6
        settings.tol_feas = 1e-7
        settings.max_iter = 60
        ncones = 2 + (2 if self.ng else 0)
        cones = [cl.PSDTriangleConeT(2 * self.n)] * (1 + ncones)
        self.solves += 1
        t0 = time.perf_counter()
        sol = cl.DefaultSolver(sparse.csc_matrix((self.nx, self.nx)), q, a, b, cones, settings).solve()
        self.last_seconds = time.perf_counter() - t0
        x = np.asarray(sol.x, dtype=float)
        if not np.all(np.isfinite(x)) or x.size != self.nx:
            return Certificate(-math.inf, np.eye(self.n, dtype=complex), np.zeros((self.n, self.n), complex))
        d = sum((xi * e for xi, e in zip(x[:self.nd], self.dbasis, strict=True)), np.zeros((self.n, self.n), complex))
        g = sum((xi * e for xi, e in zip(x[self.nd:self.nd + self.ng], self.gbasis, strict=True)),
                np.zeros((self.n, self.n), complex))
        return check_certificate(m, d, g)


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
    else:
        nr0, ncrb = np.linalg.norm(r0, 2), np.linalg.norm(cr, 2) * np.linalg.norm(rb, 2)
    target = 0.1 * l0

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
        k3 = third(t)
        if not math.isfinite(k3):
            return False
        r3 = t**3 / 6 * k3
        qn = 0.5 * t * t * a2 + nsq * r3
        rho = k_lin * r3 + 2 * t * a1 * qn + qn * qn
        if rho >= -target:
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
        trial = hi / 2
        for _ in range(40):
            cert, _ = attempt(theta, trial)
            if cert.eta > eta_min:
                lo = trial
                break
            hi = trial
            trial /= 4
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

    if loop.dt is not None:  # well-posedness: z = infinity
        if certify(None) is None:
            res.p = 0.0
            return res
    edge, theta, guess = 0.0, 0.0, 0.05
    while edge < math.pi:
        if res.solves >= max_solves:
            res.p, res.complete = 0.0, False
            return res
        nudged[0] = None
        got = certify(theta)
        if got is None:
            res.p = 0.0
            return res
        cert, _ = got
        if nudged[0] is not None:
            theta = nudged[0]
        h_left, h_right = radii(loop, cert, row_scale(res.p), theta)
        if theta - h_left <= edge:
            res.intervals.append((max(theta - h_left, 0.0), min(theta + h_right, math.pi), res.p))
            edge = theta + h_right
            guess = max(0.9 * h_right, 1e-12)
            # the same (D, G) often holds well beyond its first interval: chain it on (cheap:
            # no LMI, the slack and the bounds recomputed at each new centre)
            scale = row_scale(res.p)
            while edge < math.pi and lmi.last_seconds > 0.02:  # worth it where LMIs are costly
                t2 = min(edge + guess, math.pi)
                l2, r2 = radii(loop, cert, scale, t2)
                if t2 - l2 > edge:
                    t2 = edge + 0.9 * l2
                    l2, r2 = radii(loop, cert, scale, t2)
                if t2 - l2 > edge or r2 < 0.25 * h_right or l2 <= 0:
                    break
                res.intervals.append((max(t2 - l2, 0.0), min(t2 + r2, math.pi), res.p))
                edge = t2 + r2
                guess = max(0.9 * r2, 1e-12)
            theta = min(edge + guess, math.pi)
        elif h_left < 1e-12:
            # the certificate does not spread: lower p to gain slack there
            res.p *= 1 - rel_tol
            res.bottleneck_theta = theta
        else:
            theta = edge + 0.9 * h_left
    return res
