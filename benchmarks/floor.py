"""The floor of the CPU rollout kernel: flops per rollout step × K × N against this CPU's rate.

    python benchmarks/floor.py

Counts (by hand, from the source; ±10 %) the floating-point operations of one rollout step
— noise scaling and clipping, `feasible_input` (eqs. 8–15), one RK4 step of eq. 6, the
tracking and input costs (eqs. 16–21), the (empty-scene) collision test — and measures
this machine's float64 rate as NumPy's matrix product on all cores (vectorised FMA, near
the peak). The floor is the time those flops take at that rate; the kernel is scalar code
(one rollout per thread iteration), so it runs several times above it.
"""
from __future__ import annotations

import time

import numba
import numpy as np

FLOPS = {
    "noise scale + clip (4 channels)": 20,
    "feasible_input (eqs. 8-15)": 101,
    "rk4_step: 4 derivatives (eq. 6)": 240,
    "rk4_step: drag, external wrench, thrust scale (4 derivatives: 13 each; the drag rate once: 9)": 61,
    "rk4_step: 3 stage sums + combination + renormalisation": 183,
    "tracking cost (eqs. 18, 21)": 41,
    "input cost (eq. 16)": 31,
    "collision test (empty scene) + accumulation": 12,
}


def vector_rate(n: int = 2048) -> float:
    a = np.random.default_rng(0).random((n, n))
    a @ a
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        a @ a
        best = min(best, time.perf_counter() - t)
    return 2.0 * n**3 / best


def kernel_time(K: int, N: int = 15, reps: int = 50) -> float:
    import quadmppi as qm
    from quadmppi.mppi.kernels import rollout_costs
    from quadmppi.mppi.noise import NORMALS, iteration_key

    # the float64 kernel: the flop rate below is NumPy's float64 one
    ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig().replace(K=K, N=N, precision="float64"))
    traj = qm.trajectories.get("circle")
    ref = traj.sample(np.arange(N + 1) * ctrl.config.dt)
    x0 = ref.state[0]
    nominal = np.column_stack([ref.thrust, ref.body_rates])[:N].copy()
    args = (ctrl._P, ctrl._C, ctrl._S, ctrl._F, ctrl._Q, NORMALS, x0, nominal[None], ctrl._bounds, nominal,
            nominal[0], ref.state, ctrl._std, ctrl._lo, ctrl._hi, ctrl.config.dt, iteration_key(0, 1),
            ctrl._noise, ctrl._costs, ctrl._maha, 0.0, np.zeros(0), np.zeros((N, 4)))
    rollout_costs(*args)
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        rollout_costs(*args)
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main() -> None:
    per_step = sum(FLOPS.values())
    for k, v in FLOPS.items():
        print(f"  {k:58s} {v:4d}")
    print(f"  {'one rollout step':58s} {per_step:4d} flops")
    v = vector_rate()
    print(f"this CPU: {v / 1e9:.1f} GFLOP/s (float64 matrix product, {numba.get_num_threads()} threads)")
    print(f"{'K':>6s} {'N':>3s} {'Mflop':>7s} {'kernel ms':>10s} {'GFLOP/s':>8s} {'floor ms':>9s} {'× floor':>8s}")
    for K in (896, 8192):
        N = 15
        flops = per_step * K * N
        t = kernel_time(K, N)
        print(f"{K:6d} {N:3d} {flops / 1e6:7.1f} {t * 1e3:10.3f} {flops / t / 1e9:8.1f} {flops / v * 1e3:9.3f} "
              f"{t / (flops / v):8.1f}")


if __name__ == "__main__":
    main()
