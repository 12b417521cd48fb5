r"""Per-sample random streams: sample ``i`` of a campaign depends only on (seed, i).

Sample ``i`` draws from its own generator,
``Generator(PCG64(SeedSequence(seed, spawn_key=(i,))))`` -- the ``i``-th child of
``SeedSequence(seed).spawn(...)``, built directly so no sample needs the others. From it
each sample draws a block of :data:`~segctrl.robustness.uncertainty.N_SLOTS` uniforms and
then one noise seed; every uncertain key maps its own fixed slot through its inverse CDF.
So a sample's parameters are bit-identical whatever the executor, chunk size, number of
workers or order of evaluation, and making one more key uncertain leaves the values of
the others unchanged (common random numbers across designs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from segctrl.params import TransporterParams
from segctrl.robustness.uncertainty import (
    KEYS,
    N_RIDER_SLOTS,
    N_SENSOR_SLOTS,
    N_SLOTS,
    PUSH_KEYS,
    PUSH_SLOT0,
    RIDER_KEYS,
    SENSOR_KEYS,
    TRANSPORTER_KEYS,
    UncertaintySpec,
)

__all__ = ["SampleSet", "draw_samples", "sample_uniforms"]

NOISE_SEED_MAX = 2**63 - 1


def sample_uniforms(seed: int, indices: NDArray[np.int64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Uniform blocks (n, N_SLOTS) in [0, 1) and noise seeds (n,) for the given sample indices."""
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    u = np.empty((idx.size, N_SLOTS))
    seeds = np.empty(idx.size, dtype=np.int64)
    for j, i in enumerate(idx):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(int(i),))))
        u[j] = rng.random(N_SLOTS)
        seeds[j] = rng.integers(0, NOISE_SEED_MAX)
    return u, seeds


def sensor_uniforms(seed: int, indices: NDArray[np.int64], count: int = N_SENSOR_SLOTS) -> NDArray[np.float64]:
    """The blocks after the first block and the noise seed: ``count`` uniforms (n, count), the sensors'
    N_SENSOR_SLOTS first (then the riders' N_RIDER_SLOTS, with ``count`` = the sum)."""
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    u = np.empty((idx.size, count))
    for j, i in enumerate(idx):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(int(i),))))
        rng.random(N_SLOTS)
        rng.integers(0, NOISE_SEED_MAX)
        u[j] = rng.random(count)
    return u


def push_slot(key: str, j: int) -> int:
    """Stream slot of push ``j``'s ``key`` (push_force/push_duration/push_time)."""
    return KEYS[key].slot if j == 0 else PUSH_SLOT0 + 3 * (j - 1) + PUSH_KEYS.index(key)


@dataclass
class SampleSet:
    """A chunk of samples as columns.

    Attributes
    ----------
    indices : ndarray of int of shape (n,)
        Sample indices in the campaign.
    columns : dict of str to ndarray of shape (n,)
        Every transporter parameter (after the anthropometric rule), each sampled scenario
        key, ``push{j}_force``/``_duration``/``_time`` for each push j, and ``noise_seed``.
    """

    indices: NDArray[np.int64]
    columns: dict[str, NDArray]

    def __len__(self) -> int:
        return int(self.indices.size)

    def row(self, j: int) -> dict[str, float | int]:
        """Sample ``j`` of the chunk as a dict of Python scalars."""
        return {k: v[j].item() for k, v in self.columns.items()}


def column_names(spec: UncertaintySpec) -> list[str]:
    """The columns :func:`draw_samples` produces for ``spec``, in a fixed order."""
    cols = list(TRANSPORTER_KEYS)
    if spec.anthropometry is not None:
        cols.append("rider_height")
    cols += [k for k in KEYS if k in spec.dists and k not in TRANSPORTER_KEYS and k != "rider_height"
             and k not in PUSH_KEYS]
    for j in range(spec.pushes):
        cols += [f"push{j}_{k.removeprefix('push_')}" for k in PUSH_KEYS]
    cols.append("noise_seed")
    return cols


def draw_samples(spec: UncertaintySpec, nominal: TransporterParams, seed: int,
                 indices: NDArray[np.int64] | range) -> SampleSet:
    """Draw the samples at ``indices`` of the campaign ``(spec, nominal, seed)``.

    Parameters
    ----------
    spec : UncertaintySpec
        The parsed ``[uncertainty]`` table.
    nominal : TransporterParams
        The design's transporter; keys the spec does not give keep these values.
    seed : int
        Campaign seed (>= 0).
    indices : array of int of shape (n,)
        Sample indices (>= 0), in any order.

    Returns
    -------
    SampleSet
    """
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    u, noise_seeds = sample_uniforms(seed, idx)
    if any(k in spec.dists for k in RIDER_KEYS):  # the sensors' block, then the riders'
        u = np.hstack((u, sensor_uniforms(seed, idx, N_SENSOR_SLOTS + N_RIDER_SLOTS)))
    elif any(k in spec.dists for k in SENSOR_KEYS):
        u = np.hstack((u, sensor_uniforms(seed, idx)))
    n = idx.size
    cols: dict[str, NDArray] = {}
    for key in TRANSPORTER_KEYS:
        d = spec.dists.get(key)
        cols[key] = np.full(n, getattr(nominal, key)) if d is None else d.transform(u[:, KEYS[key].slot])
    if spec.anthropometry is not None:
        h = spec.dists["rider_height"].transform(u[:, KEYS["rider_height"].slot])
        cols["com_height"], cols["rider_inertia"] = spec.anthropometry.derive(cols["rider_mass"], h)
        cols["rider_height"] = h
    for key in KEYS:
        if key in spec.dists and key not in TRANSPORTER_KEYS and key != "rider_height" and key not in PUSH_KEYS:
            vals = spec.dists[key].transform(u[:, KEYS[key].slot])
            cols[key] = vals.astype(np.int64) if KEYS[key].integer else vals
    for j in range(spec.pushes):
        for key in PUSH_KEYS:
            cols[f"push{j}_{key.removeprefix('push_')}"] = spec.dists[key].transform(u[:, push_slot(key, j)])
    cols["noise_seed"] = noise_seeds
    return SampleSet(indices=idx, columns={k: cols[k] for k in column_names(spec)})
