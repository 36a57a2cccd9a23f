"""The CUDA backend on a real GPU: equivalence with the CPU kernels, then iteration times.

    python benchmarks/gpu_timing.py [--out gpu_timing.json] [--iterations 200]

1. Equivalence (K = 1024, N = 15): for the same inputs and key, the CUDA kernel's costs,
   noise, weights and nominal update against the CPU kernels', in free space and in three
   scenes placed so that some rollouts collide; then 20 closed-loop `step`s of a CPU and
   a CUDA controller from the same states. On a GPU the two agree to rounding, not bit for
   bit (FMA contraction, libdevice's transcendental functions): costs within rtol 1e-9.
2. Timing: `MPPIController(..., backend="cuda").step` at N = 15 for each K (median, p99,
   max ms over the iterations after a warm-up), the controller flying the closed loop on
   the plant; also the median of its two device phases (`rollouts`: inputs in, kernel,
   costs out; `update`: weights, weighted sum on the device, delta out), and the CPU
   backend beside it for K <= --cpu-max-k.

Prints a table; with --out writes the JSON whole (temporary name, then rename).
Exit status 1 when the equivalence fails (the timings are still taken and written).
"""
from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np

import quadmppi as qm
from quadmppi.experiments.timing import time_steps
from quadmppi.io import write_json
from quadmppi.mppi.config import MPPIConfig
from quadmppi.mppi.controller import MPPIController
from quadmppi.mppi.kernels import rollout_costs, weighted_update
from quadmppi.mppi.noise import NORMALS, iteration_key

SIGMA = (4.0, 1.0, 1.0, 0.5)
CASES = {  # name: (scene, position, velocity): the obstacle cases skim an obstacle's edge
    "free": (None, (0.0, 0.0, 2.0), (3.0, 1.0, 0.0)),
    "pillar": ("pillar", (-1.6, 1.13, 3.0), (6.0, 0.0, 0.0)),
    "line_walls": ("line_walls", (-2.3, 2.0, 6.38), (6.0, 0.0, 0.0)),
    "voxel_demo": ("voxel_demo", (1.3, 0.0, 4.18), (6.0, 0.0, 0.0)),
}


def _inputs(ctrl, cfg, pos, vel, seed):
    rng = np.random.default_rng(seed)
    N = cfg.N
    x0 = np.zeros(13)
    x0[0:3], x0[7:10] = pos, vel
    q = np.array([1.0, *rng.normal(0, 0.05, 3)])
    x0[3:7] = q / np.linalg.norm(q)
    x0[10:13] = rng.normal(0, 0.2, 3)
    nominal = np.clip(ctrl._hover + rng.normal(0, 0.3, (N, 4)) * [3, 1, 1, 0.3], ctrl._lo, ctrl._hi)
    base = ctrl._hover + rng.normal(0, 0.1, (N, 4))
    ref = np.tile(x0, (N + 1, 1))
    ref[:, 0:3] += np.arange(N + 1)[:, None] * cfg.dt * np.asarray(vel)
    return x0, nominal, base, ctrl._hover.copy(), ref


def equivalence(K: int = 1024, N: int = 15, steps: int = 20) -> dict:
    """CPU against CUDA for the same inputs; a dict of the largest differences and `ok`."""
    out = {"K": K, "N": N, "cases": {}, "ok": True}
    cfg = MPPIConfig(K=K, N=N, sigma=SIGMA, precision="float64")  # the CUDA kernel is float64: compared with the CPU one
    veh = qm.VehicleParams.paper_sim()
    for i, (name, (scene, pos, vel)) in enumerate(CASES.items()):
        ctrl = MPPIController(veh, cfg, scene=qm.scenes.get(scene) if scene else None, backend="cuda")
        x0, nominal, base, u_prev, ref = _inputs(ctrl, cfg, pos, vel, seed=i)
        key = iteration_key(3, 7)
        noise, costs = np.zeros((K, N, 4)), np.zeros(K)
        rollout_costs(ctrl._P, ctrl._C, ctrl._S, ctrl._F, ctrl._Q, NORMALS, x0, nominal[None], ctrl._bounds, base, u_prev,
                      ref, ctrl._std, ctrl._lo, ctrl._hi, cfg.dt, key, noise, costs, ctrl._maha, 0.0, np.zeros(0),
                      np.zeros((N, 4)))
        w, delta = np.zeros(K), np.zeros((N, 4))
        ess = weighted_update(costs, noise, cfg.lam, w, delta)
        gcosts = np.zeros(K)
        ctrl._cuda.rollouts(x0, nominal, base, u_prev, ref, key, gcosts)
        gw, gdelta = np.zeros(K), np.zeros((N, 4))
        gess = ctrl._cuda.update(gcosts, cfg.lam, gw, gdelta)
        gnoise = ctrl._cuda.noise()
        hit, ghit = costs >= cfg.c_obs, gcosts >= cfg.c_obs
        r = {
            "collided_cpu": int(hit.sum()),
            "collision_flag_mismatches": int((hit != ghit).sum()),
            "costs_max_rel": float(np.max(np.abs(gcosts - costs) / np.abs(costs))),
            "noise_max_abs": float(np.max(np.abs(gnoise - noise))),
            "weights_max_abs": float(np.max(np.abs(gw - w))),
            "delta_max_abs": float(np.max(np.abs(gdelta - delta))),
            "ess_rel": float(abs(gess - ess) / ess),
        }
        r["ok"] = (r["collision_flag_mismatches"] == 0 and r["costs_max_rel"] <= 1e-9 and r["noise_max_abs"] <= 1e-12
                   and r["delta_max_abs"] <= 1e-9)
        out["cases"][name] = r
        out["ok"] &= r["ok"]
    # Closed loop: the CPU controller flies the plant; the CUDA one sees the same states.
    scene = qm.scenes.get("pillar")
    traj = qm.trajectories.get("pillar_line")
    cpu = MPPIController(veh, cfg, scene=scene)
    gpu = MPPIController(veh, cfg, scene=scene, backend="cuda")
    plant = qm.sim.Plant()
    t0 = 2.0
    s0 = traj.sample(np.array([t0]), mass=veh.mass)
    x = s0.state[0].copy()
    x[1] += 1.0
    plant.reset(x, float(s0.thrust[0]))
    cpu.reset(x, t0)
    gpu.reset(x, t0)
    worst = 0.0
    for i in range(steps):
        t = t0 + i * cfg.control_period
        a = cpu.step(t, plant.state, traj)
        b = gpu.step(t, plant.state, traj)
        ca = np.concatenate([[a.thrust], a.body_rates])
        cb = np.concatenate([[b.thrust], b.body_rates])
        worst = max(worst, float(np.max(np.abs(ca - cb))))
        plant.step(a, cfg.control_period)
    out["controller_steps"] = steps
    out["controller_command_max_abs"] = worst
    out["controller_ok"] = worst <= 1e-6
    out["ok"] &= out["controller_ok"]
    return out


def time_backend(K: int, N: int, backend: str, iterations: int, warmup: int) -> dict:
    veh = qm.VehicleParams.paper_sim()
    cfg = MPPIConfig(K=K, N=N)
    t_build = time.perf_counter()
    ctrl = MPPIController(veh, cfg, backend=backend)
    t_build = time.perf_counter() - t_build
    traj = qm.trajectories.get("circle")
    ms = time_steps(ctrl, traj, iterations, warmup)
    t = (warmup + iterations - 1) * cfg.control_period  # time of the last iteration
    r = {"K": K, "N": N, "backend": backend, "iterations": iterations, "median_ms": float(np.median(ms)),
         "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()), "build_s": t_build}
    if backend == "cuda":  # the two device phases alone, on the last iteration's inputs
        x0, nominal = ctrl.last_inputs
        ref = traj.sample(t + np.arange(N + 1) * cfg.dt, mass=veh.mass).state
        costs, w, d = np.zeros(K), np.zeros(K), np.zeros((N, 4))
        tr, tu = [], []
        for _ in range(50):
            a = time.perf_counter()
            ctrl._cuda.rollouts(x0, nominal, ctrl._base, ctrl.state.u_prev, ref, iteration_key(0, 1), costs)
            b = time.perf_counter()
            ctrl._cuda.update(costs, cfg.lam, w, d)
            c = time.perf_counter()
            tr.append(b - a)
            tu.append(c - b)
        r["rollouts_median_ms"] = float(np.median(tr) * 1e3)
        r["update_median_ms"] = float(np.median(tu) * 1e3)
    return r


def _device() -> dict:
    info = {"python": platform.python_version(), "numpy": np.__version__}
    import numba

    info["numba"] = numba.__version__
    try:
        import numba_cuda

        info["numba_cuda"] = getattr(numba_cuda, "__version__", "?")
    except ImportError:
        info["numba_cuda"] = None
    try:
        from numba import cuda

        dev = cuda.get_current_device()
        name = dev.name.decode() if isinstance(dev.name, bytes) else str(dev.name)
        info.update(gpu=name, compute_capability=list(dev.compute_capability),
                    numba_cuda_implementation=str(getattr(cuda, "implementation", "?")))
    except Exception as exc:
        info["gpu"] = f"unavailable: {exc!r}"
    return info


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    ap.add_argument("--K", type=int, nargs="+", default=[896, 8192, 32768, 131072])
    ap.add_argument("--N", type=int, default=15)
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--cpu-max-k", type=int, default=8192, help="also time the CPU backend up to this K")
    ap.add_argument("--check-K", type=int, default=1024, help="rollouts of the equivalence check")
    ap.add_argument("--check-N", type=int, default=15)
    ap.add_argument("--skip-check", action="store_true")
    args = ap.parse_args()

    res = {"device": _device(), "cpu": platform.processor() or platform.machine()}
    print("device:", res["device"], flush=True)
    from quadmppi.mppi.cuda import require_cuda

    require_cuda()
    ok = True
    if not args.skip_check:
        t = time.perf_counter()
        eq = equivalence(args.check_K, args.check_N)
        eq["seconds"] = time.perf_counter() - t
        res["equivalence"] = eq
        ok = eq["ok"]
        print(f"\nequivalence CPU vs CUDA, K={eq['K']} N={eq['N']} ({eq['seconds']:.0f} s, compile included): "
              f"{'OK' if ok else 'FAILED'}")
        for name, r in eq["cases"].items():
            print(f"  {name:11s} collided {r['collided_cpu']:4d}/{eq['K']}  flag mismatches "
                  f"{r['collision_flag_mismatches']}  costs rel {r['costs_max_rel']:.1e}  noise abs "
                  f"{r['noise_max_abs']:.1e}  delta abs {r['delta_max_abs']:.1e}  ess rel {r['ess_rel']:.1e}")
        print(f"  controller: {eq['controller_steps']} closed-loop steps, command max abs diff "
              f"{eq['controller_command_max_abs']:.1e}")
    rows = []
    for K in args.K:
        for backend in ("cuda", "cpu"):
            if backend == "cpu" and K > args.cpu_max_k:
                continue
            rows.append(time_backend(K, args.N, backend, args.iterations, args.warmup))
            r = rows[-1]
            extra = (f"  rollouts {r['rollouts_median_ms']:.3f}  update {r['update_median_ms']:.3f}"
                     if backend == "cuda" else "")
            print(f"K={K:6d} N={args.N} {backend:4s}  median {r['median_ms']:.3f}  p99 {r['p99_ms']:.3f}  "
                  f"max {r['max_ms']:.3f} ms  (build {r['build_s']:.1f} s){extra}", flush=True)
    res["timing"] = rows
    print("\n| K | backend | median ms | p99 ms | max ms | rollouts ms | update ms |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['K']} | {r['backend']} | {r['median_ms']:.3f} | {r['p99_ms']:.3f} | {r['max_ms']:.3f} | "
              f"{r.get('rollouts_median_ms', float('nan')):.3f} | {r.get('update_median_ms', float('nan')):.3f} |")
    if args.out:
        write_json(args.out, res)
        print("wrote", args.out)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
