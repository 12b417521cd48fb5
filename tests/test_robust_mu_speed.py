"""The fast parts of the guaranteed mu bound are still right: interval (KYP) certificates, the
third-order radii, the stacked LMI basis, and the cover walk built from them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from segctrl.robust import robstab, ureal, uss
from segctrl.robust.mu import (
    Block,
    FrequencyLoop,
    SlackLMI,
    check_certificate,
    check_interval_certificate,
    cover,
    radii,
)

pytest.importorskip("clarabel")


def _loop(sys: object) -> FrequencyLoop:
    n, lft = sys.n, sys.lft
    a0, lx, rx, k = lft.d[:n, :n], lft.c[:n], lft.b[:, :n], lft.a
    if sys.dt is None:
        return FrequencyLoop.continuous(a0, lx, rx, k)
    return FrequencyLoop.discrete(a0, lx, rx, k, sys.dt)


@pytest.fixture(scope="module")
def second_order() -> tuple[FrequencyLoop, SlackLMI]:
    """s^2 + a s + b, a in [1, 3], b in [2, 4]: stable up to the box scaled by 2 exactly."""
    a, b = ureal("a", 2, 1, 3), ureal("b", 3, 2, 4)
    sys = uss([[0, 1], [-b, -a]])
    return _loop(sys).balanced(), SlackLMI([Block("real", r) for _, r in sys.blocks])


def _grid_slack(loop: FrequencyLoop, s: np.ndarray, d: np.ndarray, g: np.ndarray, t1: float, t2: float) -> float:
    return min(check_certificate(s[:, None] * loop.at(t), d, g).eta for t in np.linspace(t1, t2, 400))


@pytest.mark.parametrize(("p", "t1", "t2"),
                         [(1.5, 0.0, math.pi), (1.9, 0.0, 0.7), (1.9, 1.2, 1.3), (1.9, 1.8, math.pi)])
def test_an_interval_certificate_holds_at_every_frequency_of_its_interval(second_order: tuple, p: float, t1: float,
                                                                           t2: float) -> None:
    loop, lmi = second_order
    s = np.full(lmi.n, p)
    cert = lmi.solve_interval(loop.a, loop.bw, s[:, None] * loop.cz, s[:, None] * loop.dzw, t1, t2)
    assert cert.eta > 0
    assert _grid_slack(loop, s, cert.d, cert.g, t1, t2) >= cert.eta * (1 - 1e-6)


def test_an_interval_certificate_is_refused_beyond_the_margin(second_order: tuple) -> None:
    loop, lmi = second_order
    s = np.full(lmi.n, 2.2)  # beyond the exact margin 2: some frequency has det(I - M Delta) = 0
    cert = lmi.solve_interval(loop.a, loop.bw, s[:, None] * loop.cz, s[:, None] * loop.dzw, 0.0, math.pi)
    assert not cert.eta > 0
    # a valid certificate of a sub-interval, checked on one wider than it, is refused
    s = np.full(lmi.n, 1.9)
    good = lmi.solve_interval(loop.a, loop.bw, s[:, None] * loop.cz, s[:, None] * loop.dzw, 2.0, 2.2)
    assert good.eta > 0
    wide = check_interval_certificate(loop.a, loop.bw, s[:, None] * loop.cz, s[:, None] * loop.dzw, 0.0, math.pi,
                                      good.d, good.g, good.p, good.q)
    assert wide.eta < 0 < _grid_slack(loop, s, good.d, good.g, 2.0, 2.2)


def test_the_radii_hold_on_their_interval(second_order: tuple) -> None:
    loop, lmi = second_order
    s = np.full(lmi.n, 1.9)
    for theta in (0.0, 0.5, 1.2, 2.5):
        cert = lmi.solve(s[:, None] * loop.at(theta))
        h_left, h_right = radii(loop, cert, s, theta)
        assert h_left > 0 and h_right > 0
        lo, hi = max(theta - h_left, 0.0), min(theta + h_right, math.pi)
        assert _grid_slack(loop, s, cert.d, cert.g, lo, hi) >= 0.1 * cert.eta * (1 - 1e-6)


def test_the_stacked_basis_is_the_lmi() -> None:
    blocks = [Block("real", 3), Block("complex", 2), Block("full", 2), Block("real", 1)]
    lmi = SlackLMI(blocks)
    rng = np.random.default_rng(1)
    n = lmi.n
    m = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
    x = rng.normal(size=lmi.nd + lmi.ng)
    d = np.tensordot(x[:lmi.nd], lmi.dbasis, 1)
    g = np.tensordot(x[lmi.nd:], lmi.gbasis, 1)
    # the structure: Hermitian, block diagonal, D = d I on the full block, G only on the real blocks
    assert np.allclose(d, d.conj().T) and np.allclose(g, g.conj().T)
    assert np.allclose(d[:3, 3:], 0) and np.allclose(d[5:7, 5:7], d[5, 5] * np.eye(2))
    assert np.allclose(g[3:7], 0) and np.allclose(g[:, 3:7], 0)
    assert lmi.nd == 9 + 4 + 1 + 1 and lmi.ng == 9 + 1
    mh = m.conj().T
    fd = mh[None] @ lmi.dbasis @ m[None] - lmi.dbasis
    fg = 1j * (lmi.gbasis @ m[None] - mh[None] @ lmi.gbasis)
    cols = np.hstack([lmi._svec_h(fd), lmi._svec_h(fg)])
    f = mh @ d @ m + 1j * (g @ m - mh @ g) - d
    emb = np.block([[f.real, -f.imag], [f.imag, f.real]])
    r, c = np.triu_indices(2 * n)
    want = {(i, j): emb[i, j] * (1.0 if i == j else math.sqrt(2)) for i, j in zip(r, c, strict=True)}
    got = cols @ x
    rows = [(i, j) for j in range(2 * n) for i in range(j + 1)]  # Clarabel's order: upper triangle by columns
    assert np.allclose(got, [want[k] for k in rows])


@pytest.mark.parametrize(("build", "exact", "p0"), [
    (lambda: uss([[0, 1], [-ureal("b", 3, 2, 4), -ureal("a", 2, 1, 3)]]), 2.0, 5.0),
    (lambda: uss([[0, 1], [-ureal("b", 3, 2, 4), -2]]), 3.0, 20.0),  # mu nonzero at omega = 0 only
    (lambda: uss([[ureal("a", -0.5, -0.75, -0.25)]], dt=0.1), 2.0, 6.0),  # lost at the Nyquist frequency
])
def test_cover_from_above_never_claims_more_than_the_exact_margin(build: object, exact: float, p0: float) -> None:
    sys = build()
    q = sys.lft.a.shape[0]
    res = cover(_loop(sys), SlackLMI([Block("real", r) for _, r in sys.blocks]), lambda p: np.full(q, p), p0)
    assert res.complete and 0.97 * exact <= res.p <= exact
    reach = 0.0
    for lo, hi, _ in res.intervals:  # in order, no gap, all of [0, pi]
        assert lo <= reach + 1e-15
        reach = max(reach, hi)
    assert reach == pytest.approx(math.pi)


def test_the_interval_walk_uses_few_solves() -> None:
    # the certificate of the textbook loop: a handful of solves, not one per grid point
    a, b = ureal("a", 2, 1, 3), ureal("b", 3, 2, 4)
    res = robstab(uss([[0, 1], [-b, -a]]))
    assert 1.98 <= res.lower <= 2.0 and res.solves <= 30


def test_an_interval_certificate_with_a_model_remainder_holds_for_the_perturbed_loops() -> None:
    # x+ = a x, a in 0.5 +- 0.1, scaled by 2 (a in [0.3, 0.7]); every A + e with |e| <= 0.05
    sys = uss([[ureal("a", 0.5, 0.4, 0.6)]], dt=0.1)
    loop = _loop(sys)
    lmi = SlackLMI([Block("real", 1)])
    s = np.full(1, 2.0)
    cz, dzw = s[:, None] * loop.cz, s[:, None] * loop.dzw
    cert = lmi.solve_interval(loop.a, loop.bw, cz, dzw, 0.0, math.pi, (0.05, 0.0))
    assert cert.eta > 0
    for e in (-0.05, 0.0, 0.05):
        moved = FrequencyLoop(loop.a + e, loop.bw, loop.cz, loop.dzw, loop.dt, loop.c)
        assert _grid_slack(moved, s, cert.d, cert.g, 0.0, math.pi) > 0
    # a remainder too large for the box: a + e reaches 1 within it, and no certificate is claimed
    assert not lmi.solve_interval(loop.a, loop.bw, cz, dzw, 0.0, math.pi, (0.35, 0.0)).eta > 0


def test_an_lmi_too_large_to_solve_is_refused_in_one_sentence() -> None:
    from segctrl.errors import SegctrlError

    with pytest.raises(SegctrlError, match=r"D-G LMI of 415 channels.*reduce the uncertain system's LFT"):
        SlackLMI([Block("real", 193), Block("real", 222)])
