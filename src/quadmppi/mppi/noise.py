"""Counter-based Gaussian noise: the same numbers for a seed whatever the thread count.

Each normal is a pure function of (key, iteration, rollout k, step j, channel): a
SplitMix64 hash of the counter gives 64 random bits, split into two uniforms for one
Box–Muller pair. No generator state is shared between threads, so the kernels can be
parallel over rollouts and still reproducible, and the CUDA kernel draws the same numbers.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

_jit = njit(cache=True, inline="always")

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_LOW32 = np.uint64(0xFFFFFFFF)
_TWO_M32 = 2.0**-32


@_jit
def splitmix64(z):
    """SplitMix64 finaliser (Steele, Lea, Flood 2014) on a uint64."""
    z = z + _GOLDEN
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@_jit
def normal_pair(key, counter):
    """Two independent N(0, 1) numbers from one 64-bit hash (Box–Muller)."""
    h = splitmix64(key ^ splitmix64(counter))
    u1 = (float(h >> uint64(32)) + 0.5) * _TWO_M32
    u2 = (float(h & _LOW32) + 0.5) * _TWO_M32
    r = math.sqrt(-2.0 * math.log(u1))
    a = 2.0 * math.pi * u2
    return r * math.cos(a), r * math.sin(a)


def iteration_key(seed: int, iteration: int) -> np.uint64:
    """The key of one controller iteration: a hash of (seed, iteration)."""
    z = (np.uint64(seed) * np.uint64(0x100000001B3)) ^ np.uint64(iteration)
    return np.uint64(splitmix64(z))


@_jit
def normals4(key, k, j, n_steps):
    """The four N(0, 1) numbers of rollout k, step j."""
    c = uint64(2) * (uint64(k) * uint64(n_steps) + uint64(j))
    a, b = normal_pair(key, c)
    d, e = normal_pair(key, c + uint64(1))
    return a, b, d, e
