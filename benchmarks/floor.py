"""The floor of the CPU rollout kernel: flops per rollout step × K × N against this CPU's rate,
in the kernel's own precision, measured in the same minutes as the kernel.

    python benchmarks/floor.py [--K 896 8192] [--rounds 9] [--out out/floor]

Counts (by hand, from the source; ±10 %) the floating-point operations of one rollout step
— noise scaling and clipping, `feasible_input` (eqs. 8–15), one RK4 step of eq. 6, the
tracking and input costs (eqs. 16–21), the (empty-scene) collision test — and measures this
machine's rate in float32 and float64 as NumPy's matrix product on all cores (vectorised FMA,
near the peak; it counts an FMA as two flops, as the count above does). The floor is the time
those flops take at that rate.

The kernel is replayed on the inputs of a real iteration: a controller in each precision flies
30 closed-loop periods of `circle` (`experiments.timing.time_steps`), then its last call of
`kernels.rollout_costs` is repeated. Each round measures, per precision, the rate and then the
kernel at every K, so that both see the same load on a shared machine; the ratio kernel / floor
is taken within a round, and its median over the rounds is reported, with the spread of the
kernel's own time. Prints a table, writes floor.json to --out.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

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
PRECISIONS = ("float32", "float64")


def vector_rate(dtype: str, n: int = 2048, reps: int = 3) -> float:
    """NumPy's matrix product on n × n in `dtype`: the best of `reps` [flop/s]."""
    a = np.random.default_rng(0).random((n, n)).astype(dtype)
    a @ a
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        a @ a
        best = min(best, time.perf_counter() - t)
    return 2.0 * n**3 / best


def kernel_args(K: int, N: int, precision: str) -> tuple:
    """The arguments of a real `rollout_costs` call: the last of 30 closed-loop periods."""
    import quadmppi as qm
    from quadmppi.experiments.timing import time_steps

    ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig().replace(K=K, N=N, precision=precision))
    time_steps(ctrl, qm.trajectories.get("circle"), 20, 10)
    return ctrl._last_args


def kernel_time(args: tuple, reps: int) -> float:
    """The median of `reps` calls of `rollout_costs` on `args` [s]."""
    from quadmppi.mppi.kernels import rollout_costs

    rollout_costs(*args)
    ts = np.empty(reps)
    for i in range(reps):
        t = time.perf_counter()
        rollout_costs(*args)
        ts[i] = time.perf_counter() - t
    return float(np.median(ts))


def main() -> None:
    from quadmppi.experiments.timing import cpu_name

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", type=int, nargs="+", default=[896, 8192])
    ap.add_argument("--N", type=int, default=15)
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--out", type=Path, default=Path("out/floor"))
    a = ap.parse_args()
    per_step = sum(FLOPS.values())
    for k, v in FLOPS.items():
        print(f"  {k:58s} {v:4d}")
    print(f"  {'one rollout step':58s} {per_step:4d} flops")
    cases = [(p, K) for p in PRECISIONS for K in a.K]
    args = {c: kernel_args(c[1], a.N, c[0]) for c in cases}
    rates: dict[str, list] = {p: [] for p in PRECISIONS}
    kernel: dict[tuple, list] = {c: [] for c in cases}
    ratio: dict[tuple, list] = {c: [] for c in cases}
    for _ in range(a.rounds):
        for p in PRECISIONS:
            v = vector_rate(p)
            rates[p].append(v)
            for K in a.K:
                t = kernel_time(args[(p, K)], 40 if K < 4096 else 8)
                kernel[(p, K)].append(t)
                ratio[(p, K)].append(t / (per_step * K * a.N / v))
    threads = numba.get_num_threads()
    print(f"{cpu_name()}, {threads} threads, {a.rounds} rounds; matrix product median "
          + ", ".join(f"{p} {np.median(rates[p]) / 1e9:.1f} GFLOP/s" for p in PRECISIONS))
    print(f"{'precision':>9s} {'K':>6s} {'N':>3s} {'Mflop':>7s} {'kernel ms (min–max)':>22s} {'GFLOP/s':>8s} "
          f"{'floor ms':>9s} {'× floor':>8s}")
    rows = []
    for p, K in cases:
        flops = per_step * K * a.N
        t = np.array(kernel[(p, K)])
        row = {"precision": p, "K": K, "N": a.N, "mflop": flops / 1e6, "kernel_ms": float(np.median(t) * 1e3),
               "kernel_ms_min": float(t.min() * 1e3), "kernel_ms_max": float(t.max() * 1e3),
               "gflops": float(flops / np.median(t) / 1e9),
               "floor_ms": float(flops / np.median(rates[p]) * 1e3), "x_floor": float(np.median(ratio[(p, K)]))}
        rows.append(row)
        span = f"{row['kernel_ms']:.3f} ({row['kernel_ms_min']:.3f}–{row['kernel_ms_max']:.3f})"
        print(f"{p:>9s} {K:6d} {a.N:3d} {row['mflop']:7.1f} {span:>22s} {row['gflops']:8.1f} {row['floor_ms']:9.3f} "
              f"{row['x_floor']:8.2f}")
    a.out.mkdir(parents=True, exist_ok=True)
    res = {"cpu": cpu_name(), "threads": threads, "rounds": a.rounds, "flops_per_step": per_step,
           "rate_gflops": {p: [v / 1e9 for v in rates[p]] for p in PRECISIONS}, "rows": rows}
    tmp = a.out / ".floor.json.tmp"
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(a.out / "floor.json")
    print(f"wrote {a.out / 'floor.json'}")


if __name__ == "__main__":
    main()
