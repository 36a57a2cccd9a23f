"""Counter-based Gaussian noise: the same numbers for a seed whatever the thread count.

The four normals of rollout k, step j are a pure function of (key, k, j): SplitMix64
(Steele, Lea & Flood 2014) at stream position c = k·N + j from the iteration's key gives
64 random bits, cut into four 16-bit indices into a table of the 2¹⁶ standard-normal
quantiles Φ⁻¹((i + ½)/2¹⁶) — inverse-transform sampling with a 16-bit uniform. No
generator state is shared between threads, so the kernels are parallel over rollouts and
still reproducible, and the CUDA kernel draws the very same numbers. One hash and four
table reads per step replace the logarithm, square root and sine/cosine of Box–Muller,
which took a third of an iteration (benchmarks/RESULTS.md).

The quantile table is exactly symmetric (mean 0) and scaled to unit variance; it spans
±4.33σ, so the sampled perturbations are bounded — harmless for MPPI, whose inputs are
clipped to the vehicle's limits anyway.
"""
from __future__ import annotations

import numpy as np
from numba import njit, uint64
from scipy.special import ndtri

_jit = njit(cache=True, inline="always")

NORMAL_BITS = 16
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_MASK = np.uint64((1 << NORMAL_BITS) - 1)


def normal_table(bits: int = NORMAL_BITS) -> np.ndarray:
    """The 2^bits standard-normal quantiles at the cell midpoints, scaled to unit variance."""
    m = 1 << bits
    z = ndtri((np.arange(m) + 0.5) / m)
    z = 0.5 * (z - z[::-1])  # exact antisymmetry: mean exactly 0
    return np.ascontiguousarray(z / np.sqrt(np.mean(z * z)))


NORMALS = normal_table()
NORMALS.setflags(write=False)
NORMALS32 = NORMALS.astype(np.float32)  # the float32 kernel's table (rounding keeps it antisymmetric)
NORMALS32.setflags(write=False)


@_jit
def mix64(z):
    """The SplitMix64 output function (a bijection of uint64)."""
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@_jit
def key_hash(seed, iteration):
    """The key of (seed, iteration) (uint64s): `mix64` twice over the seed's multiple and the count."""
    return mix64(mix64(seed * uint64(0x100000001B3) ^ iteration) + _GOLDEN)


@njit(cache=True)
def _key(seed, iteration):
    return key_hash(uint64(seed), uint64(iteration))


def iteration_key(seed: int, iteration: int) -> np.uint64:
    """The key of one controller iteration: a hash of (seed, iteration), wrapping uint64 arithmetic.
    (Python ints in int64's range go in as they are: a NumPy scalar argument costs a microsecond
    a call; one beyond it, as the int64 of the same bits.)"""
    s, i = int(seed), int(iteration)
    return np.uint64(_key(s - (1 << 64) if s >= 1 << 63 else s, i - (1 << 64) if i >= 1 << 63 else i))


@njit(cache=True)
def _keys(seed, first, out):
    for i in range(out.shape[0]):
        out[i] = key_hash(uint64(seed), uint64(first) + uint64(i))


def iteration_keys(seed: int, first: int, count: int) -> np.ndarray:
    """`iteration_key(seed, first + i)` for i < count (uint64, (count,)), in one compiled call."""
    out = np.empty(int(count), np.uint64)
    s, f = int(seed), int(first) % (1 << 64)
    _keys(s - (1 << 64) if s >= 1 << 63 else s, f - (1 << 64) if f >= 1 << 63 else f, out)
    return out


@_jit
def normals4(Z, key, k, j, n_steps):
    """The four N(0, 1) numbers of rollout k, step j: SplitMix64 at position k·N + j of the
    stream `key`, its 64 bits read as four indices into the quantile table Z."""
    c = uint64(k) * uint64(n_steps) + uint64(j) + uint64(1)
    h = mix64(key + c * _GOLDEN)
    return Z[h & _MASK], Z[(h >> uint64(16)) & _MASK], Z[(h >> uint64(32)) & _MASK], Z[h >> uint64(48)]
