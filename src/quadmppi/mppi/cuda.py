"""The CUDA rollout kernel: the CPU kernel's rollouts, one GPU thread per rollout k.

No second copy of the maths: the kernel's body is `kernels.rollout_one`, the very function
that the CPU kernel `rollout_costs` runs in its prange loop, and through it the same scalar
model (`model.dynamics`), cost (`mppi.cost`), noise (`mppi.noise`) and collision
(`world.collision`) functions. Numba-CUDA, when the numba package is installed beside it,
types a CPU dispatcher (`@njit` function) called from a `@cuda.jit` kernel as a device
function compiled for CUDA from the dispatcher's Python source with the dispatcher's own
options (here `inline="always"`, so the whole rollout is inlined into one kernel); this
fails only for an njit function given an explicit signature (its compilation is then
disabled). So those modules need no CUDA decorators and the CPU build is untouched. The
kernel itself is cached on disk (`cache=True`). The packed scene arrives as its six
arrays, separately, and is rebuilt as the tuple `S` inside the kernel (`world.collision`);
so does the distance field `F` (three arrays, `world.field`); the moving obstacles
(`world.moving`) arrive as this iteration's chord table Q. The guide sequences travel with the
nominal as `means`; the Mahalanobis
distances of the mixture's correction (`guides.mixture_shift`) come back with the costs.

Precision: float64 throughout, as on the host, so that the GPU's costs equal the CPU's up
to rounding (NVVM contracts a*b + c into FMAs and libdevice's exp/log/sin/cos may differ
from the host's libm by an ulp; the CPU's results are reproduced to ~1e-12 relative, not
bit for bit). Numba's CUDA simulator (`NUMBA_ENABLE_CUDASIM=1`, set before numba.cuda is
imported) runs the kernel in Python threads on the host; it needs `NUMBA_DISABLE_JIT=1`
too, so that the shared functions run from their Python source (it hands the kernel
array objects of its own, which compiled CPU functions cannot take). There the results
equal the compiled CPU kernel's (tests/test_cuda_sim.py).

The update of eqs. 4–5 is split: the weights (eq. 4) come from the CPU's own
`kernels.softmin_weights` on the K costs copied back (needed on the host anyway:
`MPPIController.costs`); the weighted sum Σ_k ω_k δu^k (eq. 5), which reads the whole
(K, N, 4) noise, runs on the device in a fixed order (chunks of k, then the chunks), so it
is deterministic, and only the (N, 4) result comes back.

This module imports `numba.cuda`; import it only when the CUDA backend is asked for.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from .kernels import rollout_one, softmin_weights
from .noise import NORMALS

try:  # numba.cuda is Numba-CUDA (NVIDIA's numba-cuda package) when it is installed
    from numba import cuda
except Exception as exc:  # pragma: no cover - depends on the installation
    cuda = None
    _IMPORT_ERROR: Exception | None = exc
else:
    _IMPORT_ERROR = None

THREADS_PER_BLOCK = 128  # rollout kernel: one thread per rollout
_SUM_THREADS = 128  # weighted-sum kernels


def simulator_active() -> bool:
    """True when numba.cuda is Numba's CUDA simulator (NUMBA_ENABLE_CUDASIM=1 at its import)."""
    try:
        from numba.cuda.core import config as cfg  # numba-cuda
    except ImportError:  # pragma: no cover - Numba's built-in CUDA target
        from numba.core import config as cfg
    return bool(getattr(cfg, "ENABLE_CUDASIM", 0))


def unavailable_reason() -> str | None:
    """None when CUDA kernels can run here (a GPU with its driver, or the simulator),
    else a sentence saying what is missing."""
    if cuda is None:
        return (f"numba.cuda cannot be imported ({_IMPORT_ERROR!r}); install NVIDIA's numba-cuda "
                "package (pip install 'numba-cuda[cu12]' or 'numba-cuda[cu13]', matching the driver)")
    if simulator_active():
        from numba.core import config as core_config

        if not core_config.DISABLE_JIT:
            return ("Numba's CUDA simulator (NUMBA_ENABLE_CUDASIM=1) runs this backend only with NUMBA_DISABLE_JIT=1 "
                    "as well: the simulator hands the kernel its own array objects, which the CPU-compiled "
                    "model, cost and collision functions cannot take")
        return None
    try:
        if cuda.is_available():
            return None
    except Exception as exc:  # pragma: no cover - driver specific
        return f"numba.cuda.is_available() raised {exc!r}"
    detail = ""
    try:
        err = cuda.cuda_error()
        if err is not None:
            detail = ": " + " ".join(str(err).split())
    except Exception:  # pragma: no cover
        pass
    return ("no usable CUDA GPU: numba.cuda.is_available() is False (needs an NVIDIA GPU, its driver and "
            f"numba-cuda with the CUDA libraries, e.g. pip install 'numba-cuda[cu12]'){detail}")


class CudaUnavailable(RuntimeError, ValueError):
    """backend='cuda' asked for where CUDA kernels cannot run. A RuntimeError (as it always was) and
    a ValueError: the value asked for is not one this machine allows (the CLI: one line, exit 2)."""


def require_cuda() -> None:
    """Raise CudaUnavailable naming what is missing when CUDA kernels cannot run here."""
    why = unavailable_reason()
    if why is not None:
        raise CudaUnavailable(f"backend='cuda' is not available: {why}")


if cuda is not None:

    @cuda.jit(cache=True)
    def rollout_kernel(P, C, meta, spheres, cylinders, boxes, occupancy, distance, fmeta, fvalues, fcoarse, Q, Z, x0,
                       means, bounds, base, u_prev, ref, std, lo, hi, dt, key, noise, costs, maha):
        """Thread k runs rollout k: `kernels.rollout_one`, the CPU kernel's loop body."""
        k = cuda.grid(1)
        if k < costs.shape[0]:
            S = (meta, spheres, cylinders, boxes, occupancy, distance)
            F = (fmeta, fvalues, fcoarse)
            rollout_one(P, C, S, F, Q, Z, x0, means, bounds, base, u_prev, ref, std, lo, hi, dt, key, k, noise, costs,
                        maha)

    @cuda.jit(cache=True)
    def _partial_sums(weights, noise, chunk, partial):
        """partial[c, j, m] = Σ_{k in chunk c, ω_k > 0} ω_k noise[k, j, m], k ascending.

        Thread i handles (c, j, m) = divmod(i, N·4) …, so the threads of a warp read
        neighbouring entries of noise[k] (coalesced)."""
        i = cuda.grid(1)
        K, N, M = noise.shape
        nm = N * M
        if i < partial.shape[0] * nm:
            c = i // nm
            r = i - c * nm
            j = r // M
            m = r - j * M
            k0 = c * chunk
            k1 = min(k0 + chunk, K)
            acc = 0.0
            for k in range(k0, k1):
                w = weights[k]
                if w > 0.0:
                    acc += w * noise[k, j, m]
            partial[c, j, m] = acc

    @cuda.jit(cache=True)
    def _sum_chunks(partial, delta):
        """delta[j, m] = Σ_c partial[c, j, m], c ascending."""
        i = cuda.grid(1)
        n, N, M = partial.shape
        if i < N * M:
            j = i // M
            m = i - j * M
            acc = 0.0
            for c in range(n):
                acc += partial[c, j, m]
            delta[j, m] = acc


class CudaRollouts:
    """Device-side rollouts and weighted update for fixed (P, C, S, σ, limits, dt, K, N).

    Allocates everything once: the constants (costs C, scene S, σ, lo, hi) are copied to the
    device here; the per-iteration inputs (the vehicle P with the observer's estimates, x0,
    u_prev, nominal, base, ref) travel in one packed host→device copy, the key as a kernel
    argument.

        r = CudaRollouts(P, C, S, std, lo, hi, dt, K, N)
        r.rollouts(x0, nominal, base, u_prev, ref, key, costs, P)   # costs (K,) on the host
        ess = r.update(costs, lam, weights, delta)                # eq. 4 on the host, eq. 5 on the GPU
        r.noise()                                                 # (K, N, 4) copy, for inspection

    `rollouts` computes exactly what `kernels.rollout_costs` computes (module doc).
    """

    def __init__(self, P, C, S, std, lo, hi, dt: float, K: int, N: int, F=None, bounds=None, moving: int = 0,
                 threads_per_block: int = THREADS_PER_BLOCK) -> None:
        require_cuda()
        from ..world.field import empty_field
        from ..world.moving import QCOLS

        self.K, self.N = int(K), int(N)
        self.dt = float(dt)
        self.threads_per_block = int(threads_per_block)
        f8 = np.float64
        self._P0 = np.ascontiguousarray(P, f8).copy()  # the vehicle when `rollouts` is given no P
        self._C = cuda.to_device(np.ascontiguousarray(C, f8))
        meta, sph, cyl, box, occ, dist = S
        self._S = tuple(cuda.to_device(np.ascontiguousarray(a)) for a in (meta, sph, cyl, box, occ, dist))
        self._F = tuple(cuda.to_device(np.ascontiguousarray(a)) for a in (F if F is not None else empty_field()))
        self._Q = cuda.device_array((max(int(N), 1), int(moving), QCOLS), f8)  # the chord table, per iteration
        b = np.array([0, self.K] if bounds is None else bounds, dtype=np.int64)
        self.G1 = b.shape[0] - 1  # sampling components: the nominal and the guides
        self._bounds = cuda.to_device(b)
        self._Z = cuda.to_device(np.ascontiguousarray(NORMALS))
        self._std = cuda.to_device(np.ascontiguousarray(std, f8))
        self._lo = cuda.to_device(np.ascontiguousarray(lo, f8))
        self._hi = cuda.to_device(np.ascontiguousarray(hi, f8))
        K, N, G1 = self.K, self.N, self.G1
        self._noise = cuda.device_array((K, N, 4), f8)
        self._costs = cuda.device_array(K, f8)
        self._maha = cuda.device_array((K, G1), f8)
        self._weights = cuda.device_array(K, f8)
        # Σ_k in ~√K chunks of ~√K rollouts, then Σ over the chunks: both short and fixed in order.
        self._chunk = max(1, math.isqrt(K))
        n_chunks = -(-K // self._chunk)
        self._partial = cuda.device_array((n_chunks, N, 4), f8)
        self._delta = cuda.device_array((N, 4), f8)
        # One packed input vector: [P | x0 (13) | u_prev (4) | means (G1·N·4) | base (N·4) | ref ((N+1)·13)].
        sizes = (self._P0.shape[0], 13, 4, G1 * 4 * N, 4 * N, 13 * (N + 1))
        ends = np.cumsum(sizes)
        starts = ends - np.asarray(sizes)
        shapes = (self._P0.shape, (13,), (4,), (G1, N, 4), (N, 4), (N + 1, 13))
        self._host_in = cuda.pinned_array(int(ends[-1]), f8)
        self._dev_in = cuda.device_array(int(ends[-1]), f8)
        self._host_views = [self._host_in[a:b].reshape(s) for a, b, s in zip(starts, ends, shapes)]
        dev = [self._dev_in[int(a):int(b)].reshape(s) for a, b, s in zip(starts, ends, shapes)]
        self._d_P, self._d_x0, self._d_uprev, self._d_means, self._d_base, self._d_ref = dev
        # Launch configurations made once (so is Numba-CUDA's low-occupancy warning, which small K
        # and the (N, 4)-sized sums trigger by design; it is silenced here).
        n = n_chunks * N * 4
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Grid size .* under-utilization")
            self._launch_rollouts = rollout_kernel[-(-K // self.threads_per_block), self.threads_per_block]
            self._launch_partial = _partial_sums[-(-n // _SUM_THREADS), _SUM_THREADS]
            self._launch_chunks = _sum_chunks[-(-(N * 4) // _SUM_THREADS), _SUM_THREADS]

    def rollouts(self, x0, nominal, base, u_prev, ref, key, costs: np.ndarray, P=None, means=None, Q=None,
                 maha: np.ndarray | None = None) -> None:
        """Run the K rollouts on the device; write their costs into the host array `costs` (K,).

        Same arguments and meaning as `kernels.rollout_costs` (the noise stays on the device):
        `means` (G1, N, 4) the nominal and the guide sequences (default: the nominal alone),
        `Q` this horizon's chord table of the moving obstacles (`world.moving.moving_chords`; needed
        when they were counted at construction), `maha` (K, G1) receives the Mahalanobis distances
        when there are guides. P, the packed
        vehicle with this iteration's disturbance estimates, defaults to the one given at
        construction."""
        hP, hx0, hup, hmeans, hbase, href = self._host_views
        hP[:] = self._P0 if P is None else P
        hx0[:] = x0
        hup[:] = u_prev
        hmeans[:] = nominal[None] if means is None else means
        hbase[:] = base
        href[:] = ref[: self.N + 1]
        self._dev_in.copy_to_device(self._host_in)
        m, sph, cyl, box, occ, dist = self._S
        fm, fv, fc = self._F
        if self._Q.shape[1]:
            self._Q.copy_to_device(np.ascontiguousarray(Q))
        self._launch_rollouts(
            self._d_P, self._C, m, sph, cyl, box, occ, dist, fm, fv, fc, self._Q, self._Z, self._d_x0, self._d_means,
            self._bounds, self._d_base, self._d_uprev, self._d_ref, self._std, self._lo, self._hi, self.dt,
            np.uint64(key), self._noise, self._costs, self._maha,
        )
        self._costs.copy_to_host(costs)
        if maha is not None and self.G1 > 1:
            self._maha.copy_to_host(maha)

    def update(self, costs: np.ndarray, lam: float, weights: np.ndarray, delta: np.ndarray,
               shift: np.ndarray | None = None) -> float:
        """Eqs. 4–5 for the last `rollouts`: weights (K,) and delta (N, 4) into the host arrays;
        returns the effective sample size 1/Σω² (as `kernels.softmin_weights`; `shift` the
        mixture's correction, default none)."""
        ess = softmin_weights(costs, np.zeros(self.K) if shift is None else shift, float(lam), weights)
        self.sum(weights, delta)
        return ess

    def sum(self, weights: np.ndarray, delta: np.ndarray) -> None:
        """Eq. 5 on the device for the host weights given: delta = Σ_k ω_k δu^k (N, 4)."""
        self._weights.copy_to_device(weights)
        self._launch_partial(self._weights, self._noise, self._chunk, self._partial)
        self._launch_chunks(self._partial, self._delta)
        self._delta.copy_to_host(delta)

    def noise(self, out: np.ndarray | None = None) -> np.ndarray:
        """The effective perturbations u − u_nom of the last `rollouts`, (K, N, 4), copied to the host."""
        if out is None:
            return self._noise.copy_to_host()
        self._noise.copy_to_host(out)
        return out
