r"""n riders stepped together at the engine's RK4 substeps: the rider in the simulated loop.

Each substep of length h (the engine's, 1 ms by default), every rider

1. perceives his **true** speed v, position x and acceleration (his own senses: the eyes, the
   vestibular organ, the platform's push on the feet -- not the vehicle's sensors, their noise or
   their delay): the speed error e = v_wish - v and its rate e' = v_wish' - a, with a the
   speed's change over the last substep divided by h (the acceleration he feels, causal: no
   algebraic loop through the lean he is about to apply);
2. computes his undelayed lean y = C x_r + D [e, e'] (:func:`segctrl.rider.model.rider_dynamics`)
   and writes it into a history at substep resolution;
3. leans by the history read at t - tau, linearly interpolated between the two substeps around
   it: the delay is exact to the interpolation, for any tau (0.155 s is 155 substeps of 1 ms, and
   0.1555 s lies between two), never rounded to the controller's period. Before t = 0 the history
   is the rider standing upright (0);
4. the body's limits act on that lean: the rate to ``lean_rate_max`` (rad/s), then the angle to
   ``lean_max`` (rad);
5. advances his state exactly over the substep with [e, e'] held (zero-order hold, the
   discretization by the matrix exponential of :func:`discretize`).

The lean is held over the substep; the engine adds it to the actuator's beta.

**Pushback** (:mod:`segctrl.controllers.pushback`): a rider feels the platform tilt back under his
feet (the firmware's warning is meant to be felt, not seen) and does what riders are taught to do
with it: he stops asking for more speed. While he feels a tilt (:meth:`RiderBatch.feel_tilt`,
any tilt-back > 0), the most he wishes is the speed he has: his wish is capped at his perceived
|v|, and the cap falls with his speed; he keeps it after the tilt has gone (he has learnt where the
vehicle's limit is), so he rides at the speed where the tilt released. Nothing else changes: his
lean answers the capped wish through the same law (a speed above the cap is a negative error: he
leans back), and the tilt itself rotates him back (the platform under his feet is nose up).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from segctrl.analysis.loops import zoh_matrices
from segctrl.rider.model import rider_dynamics
from segctrl.rider.settings import RiderSettings
from segctrl.rider.wish import WishBatch

__all__ = ["RiderBatch", "discretize", "lean_response"]

#: Largest number of rider states (the lag and the neuromuscular lag).
MAX_ORDER = 2


def discretize(rider: RiderSettings, h: float) -> tuple[NDArray[np.float64], ...]:
    """The rider's lags over a substep h (s), input held: Phi, Gamma, C, D padded to :data:`MAX_ORDER` states.

    Returns
    -------
    Phi : ndarray of shape (2, 2)
    Gamma : ndarray of shape (2, 2)
        x(t + h) = Phi x(t) + Gamma [e, e'] (exact for [e, e'] constant over the substep).
    C : ndarray of shape (2,)
    D : ndarray of shape (2,)
        The undelayed lean (rad) y = C x + D [e, e'].
    """
    dyn = rider_dynamics(rider)
    n = dyn.order
    Phi, Gam, C = np.zeros((MAX_ORDER, MAX_ORDER)), np.zeros((MAX_ORDER, 2)), np.zeros(MAX_ORDER)
    if n:
        Phi[:n, :n], Gam[:n] = zoh_matrices(dyn.A, dyn.B, h)
        C[:n] = dyn.C[0]
    return Phi, Gam, C, np.asarray(dyn.D[0], dtype=float).copy()


@functools.lru_cache(maxsize=1024)
def _discretized(rider: RiderSettings, h: float) -> tuple[NDArray[np.float64], ...]:
    """:func:`discretize`, kept for the riders met again (a batch's riders, the next batch's), read-only."""
    mats = discretize(rider, h)
    for m in mats:
        m.setflags(write=False)
    return mats


class RiderBatch:
    """n riders of a batch (one per run), stepped at the substeps of length ``h``.

    Parameters
    ----------
    riders : sequence of RiderSettings
        One per run.
    h : float
        The substep (s).
    speed_cap : float
        The vehicle's top speed (m/s): the tracking reference is the wish capped to it (a wish
        beyond it is what a speed limiter refuses).
    track_after : float
        A sample counts in the tracking error once the capped wish has been steady this long (s):
        the verdict's ``tracking_settle_time`` after each change, applied to every plateau.

    Attributes
    ----------
    wish, rate : ndarray of shape (n,)
        The wish (m/s) and its rate (m/s^2) at the last :meth:`step`.
    lean : ndarray of shape (n,)
        The lean (rad) of the last :meth:`step`, after the delay and the limits.
    """

    def __init__(self, riders: Sequence[RiderSettings], h: float, speed_cap: float = math.inf,
                 track_after: float = 0.0) -> None:
        self.riders = tuple(riders)
        n = len(self.riders)
        self.h = float(h)
        mats = [_discretized(r, self.h) for r in self.riders]
        self.Phi = np.array([m[0] for m in mats]).reshape(n, MAX_ORDER, MAX_ORDER)
        self.Gam = np.array([m[1] for m in mats]).reshape(n, MAX_ORDER, 2)
        self.C = np.array([m[2] for m in mats]).reshape(n, MAX_ORDER)
        self.D = np.array([m[3] for m in mats]).reshape(n, 2)
        # the step on z = [x, e, e'] (n, 4): y = CD . z, x' = PG z
        self.CD = np.hstack((self.C, self.D))
        self.PG = np.concatenate((self.Phi, self.Gam), axis=2)
        self.delay_steps = np.array([r.delay for r in self.riders]) / self.h  # fractional substeps
        # substep g reads the history at g - delay_steps = (g - whole) + frac: between g - whole and the next
        self.whole = np.ceil(self.delay_steps - 1e-9).astype(np.int64)
        self.frac = np.clip(self.whole - self.delay_steps, 0.0, 1.0)  # weight of the later substep
        self.size = int(self.whole.max(initial=0)) + 2  # history ring length
        self.rate_step = np.array([r.lean_rate_max for r in self.riders]) * self.h
        self.lean_max = np.array([r.lean_max for r in self.riders])
        self.speed_cap = float(speed_cap)
        self.track_after = float(track_after)
        self.rows = np.arange(n)
        self.reset()

    @property
    def n(self) -> int:
        return len(self.riders)

    def take(self, idx: slice | NDArray[np.int64]) -> RiderBatch:
        """The riders of runs ``idx``, fresh (as after :meth:`reset`)."""
        chosen = np.asarray(self.riders, dtype=object)[idx]
        return RiderBatch(tuple(chosen), self.h, self.speed_cap, self.track_after)

    def reset(self) -> None:
        """Every rider upright (no lean, no lag state), his wish as at the start."""
        n = self.n
        self.x = np.zeros((n, MAX_ORDER))
        self.hist = np.zeros((n, self.size))
        self.lean = np.zeros(n)
        self.v_prev: NDArray[np.float64] | None = None
        self.wishes = WishBatch.of(self.riders)
        self.wish, self.rate = np.zeros(n), np.zeros(n)
        self.steady_from = np.zeros(n)
        self.ref: NDArray[np.float64] | None = None
        self.cap = np.full(n, np.inf)  # the most he wishes (m/s) since he felt a pushback
        self.tilted = np.zeros(n, dtype=bool)

    def feel_tilt(self, tilt: NDArray[np.float64] | None) -> None:
        """The platform's tilt-back (n,) (rad, nose up) he stands on from now; None: no pushback."""
        if tilt is not None:
            self.tilted = np.asarray(tilt, dtype=float) > 0.0

    def _capped(self, v: NDArray[np.float64]) -> None:
        """The wish (and its rate) capped at the speed he had while he felt a tilt (module docstring)."""
        old = self.cap
        self.cap = np.where(self.tilted, np.minimum(old, np.abs(v)), old)
        over = np.abs(self.wish) > self.cap
        if over.any():
            sign = np.sign(self.wish)
            falling = np.where(np.isfinite(old), (self.cap - np.where(np.isfinite(old), old, 0.0)) / self.h, 0.0)
            self.wish = np.where(over, sign * self.cap, self.wish)
            self.rate = np.where(over, sign * falling, self.rate)

    def step(self, g: int, t: float, x: NDArray[np.float64], v: NDArray[np.float64],
             alive: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
        """Substep g (at t = g h, s): perceive the true position x (n,) (m) and speed v (n,) (m/s), lean.

        Returns the lean (n,) (rad) to hold over the substep; a run not ``alive`` keeps its rider as he was.
        """
        acc = np.zeros(self.n) if self.v_prev is None else (v - self.v_prev) / self.h
        self.wish, self.rate = self.wishes.evaluate(t, x, v)
        if self.tilted.any() or np.isfinite(self.cap).any():
            self._capped(v)
        u = np.empty((self.n, 2))
        u[:, 0], u[:, 1] = self.wish - v, self.rate - acc
        lean = self.act(g, u, alive)
        self.v_prev = v.copy() if (alive is None or self.v_prev is None) else np.where(alive, v, self.v_prev)
        return lean

    def act(self, g: int, u: NDArray[np.float64], alive: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
        """Substep g with the perceived [e, e'] (n, 2) (m/s, m/s^2) given: the lean (n,) (rad) to hold over it.

        The undelayed lean goes into the history, the delayed one through the body's limits, and the
        lags advance over the substep (a run not ``alive`` keeps its rider as he was).
        """
        z = np.empty((u.shape[0], MAX_ORDER + 2))
        z[:, :MAX_ORDER], z[:, MAX_ORDER:] = self.x, u
        self.hist[:, g % self.size] = np.einsum("ij,ij->i", self.CD, z)
        self.lean = self._limit(self._delayed(g))
        x_new = np.einsum("ijk,ik->ij", self.PG, z)
        self.x = x_new if alive is None else np.where(alive[:, None], x_new, self.x)
        return self.lean

    def _delayed(self, g: int) -> NDArray[np.float64]:
        """The undelayed lean's history read at substep g - tau/h, linearly interpolated between the
        substeps around it (0 before t = 0: the ring's slots not yet written hold 0)."""
        i0 = g - self.whole  # before t = 0 (i0 < 0) a slot beyond g: not yet written, 0
        early = self.hist[self.rows, i0 % self.size]
        late = self.hist[self.rows, (i0 + 1) % self.size]  # at most g when frac > 0 (whole >= 1)
        return early + self.frac * (late - early)

    def _limit(self, cmd: NDArray[np.float64]) -> NDArray[np.float64]:
        """The body's limits on the delayed lean: rate, then angle."""
        lean = self.lean + np.minimum(np.maximum(cmd - self.lean, -self.rate_step), self.rate_step)
        return np.minimum(np.maximum(lean, -self.lean_max), self.lean_max)

    def tracking(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """At a controller sample t (s), after its :meth:`step`: the tracking reference (the wish capped
        to ``speed_cap``, m/s) and which runs count it (steady for ``track_after``)."""
        ref = np.clip(self.wish, -self.speed_cap, self.speed_cap)
        if self.ref is not None:
            self.steady_from = np.where(ref != self.ref, t, self.steady_from)
        self.ref = ref
        return ref, t - self.steady_from >= self.track_after - 1e-9


def lean_response(rider: RiderSettings, e: NDArray[np.float64], e_rate: NDArray[np.float64],
                  h: float) -> NDArray[np.float64]:
    """The lean (rad) of one rider driven by a given speed error e (m/s) and its rate (m/s^2), sampled at h.

    The rider alone (:class:`RiderBatch` with the perceived signals imposed instead of read from a
    plant), for checks against the model's analytical response.

    Parameters
    ----------
    rider : RiderSettings
    e, e_rate : ndarray of shape (N,)
        The perceived speed error and its rate at t = 0, h, 2h, ...
    h : float
        The step (s).

    Returns
    -------
    ndarray of shape (N,)
        The lean held over each step, after the delay and the limits.
    """
    batch = RiderBatch([rider], h)
    u = np.column_stack((np.asarray(e, dtype=float), np.asarray(e_rate, dtype=float)))
    return np.array([batch.act(g, u[g:g + 1])[0] for g in range(u.shape[0])])
