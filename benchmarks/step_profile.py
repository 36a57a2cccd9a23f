"""Where one MPPI iteration's time goes, and the rollout kernel in float64 against float32.

    python benchmarks/step_profile.py [--K 896 8192] [--out out/step_profile]

1. The rollout kernel alone (`kernels.rollout_costs` on the same inputs), float64 and float32
   interleaved in blocks so that both see the same load; median and p99 [ms].
2. `MPPIController.step` in the closed loop of `experiments.timing.time_steps`, with each stage
   timed (the controller's methods and the kernels it calls, wrapped): median and p99 per stage.
Prints both, writes step_profile.json and step_profile.png (stage medians) to --out.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import quadmppi as qm
from quadmppi.experiments.timing import cpu_name, time_steps
from quadmppi.mppi import controller as cm
from quadmppi.mppi import kernels as km
from quadmppi.mppi.noise import NORMALS, NORMALS32, iteration_key

# (rollout_costs includes eqs. 4–5, fused into its blocks at the default fixed λ)
STAGES = ("screen_state", "_start_state", "_references", "_key", "iteration_inputs", "rollout_costs",
          "finish_iteration", "_sent")
COSTS = 18  # the costs among rollout_costs's arguments


def kernel_times(K: int, rounds: int = 40) -> dict:
    ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig(K=K, precision="float64"))
    c, N = ctrl.config, ctrl.config.N
    ref = qm.trajectories.get("circle").sample(np.arange(N + 1) * c.dt + 0.3)
    x0 = ref.state[0].copy()
    x0[0] += 0.05
    nominal = np.column_stack([ref.thrust, ref.body_rates])[:N].copy()

    def args(dt):
        cv = lambda a: np.ascontiguousarray(a, dtype=dt)  # noqa: E731
        return (cv(ctrl._P), cv(ctrl._C), ctrl._S, ctrl._F, ctrl._Q, NORMALS if dt == np.float64 else NORMALS32,
                cv(x0), cv(nominal[None]), ctrl._bounds, cv(nominal), cv(nominal[0]), cv(ref.state), cv(ctrl._std),
                cv(ctrl._lo), cv(ctrl._hi), dt(c.dt), iteration_key(0, 1), np.zeros((K, N, 4), dt), np.zeros(K),
                ctrl._maha.copy(), c.lam, np.zeros(0), np.zeros((N, 4)))

    runs = {"float64": args(np.float64), "float32": args(np.float32)}
    for a in runs.values():
        km.rollout_costs(*a)
    reps = 30 if K < 2000 else 5
    ts: dict[str, list] = {n: [] for n in runs}
    for _ in range(rounds):
        for n, a in runs.items():
            for _ in range(reps):
                t = time.perf_counter()
                km.rollout_costs(*a)
                ts[n].append(time.perf_counter() - t)
    rel = np.abs(runs["float32"][COSTS] - runs["float64"][COSTS]) / np.abs(runs["float64"][COSTS])
    out = {n: {"median_ms": float(np.median(v) * 1e3), "p99_ms": float(np.percentile(v, 99) * 1e3)} for n, v in ts.items()}
    out["cost_rel_diff_max"] = float(rel.max())
    return out


def stage_times(K: int, precision: str, iterations: int = 1000) -> dict:
    ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig(K=K, precision=precision))
    acc: dict[str, list] = {}

    def timed(name, f):
        def g(*a, **kw):
            t = time.perf_counter()
            r = f(*a, **kw)
            acc.setdefault(name, []).append(time.perf_counter() - t)
            return r
        return g

    for name in ("_start_state", "_references", "_key", "_sent"):
        setattr(ctrl, name, timed(name, getattr(ctrl, name)))
    saved = {n: getattr(cm, n) for n in ("rollout_costs", "iteration_inputs", "finish_iteration", "screen_state")}
    try:
        for n, f in saved.items():
            setattr(cm, n, timed(n, f))
        ms = time_steps(ctrl, qm.trajectories.get("circle"), iterations, 20)
    finally:
        for n, f in saved.items():
            setattr(cm, n, f)
    out = {"step": {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99))}}
    for name in STAGES:
        v = np.array(acc.get(name, [np.nan])[-iterations:]) * 1e3
        out[name] = {"median_ms": float(np.median(v)), "p99_ms": float(np.percentile(v, 99))}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", type=int, nargs="+", default=[896, 8192])
    ap.add_argument("--out", type=Path, default=Path("out/step_profile"))
    args = ap.parse_args()
    res = {"cpu": cpu_name(), "kernel": {}, "stages": {}}
    for K in args.K:
        k = kernel_times(K)
        res["kernel"][K] = k
        print(f"kernel K={K}: float64 {k['float64']['median_ms']:.3f} / {k['float64']['p99_ms']:.3f} ms, "
              f"float32 {k['float32']['median_ms']:.3f} / {k['float32']['p99_ms']:.3f} ms (median / p99), "
              f"costs within {k['cost_rel_diff_max']:.1e} relative")
    for K in args.K:
        for p in ("float64", "float32"):
            s = stage_times(K, p, 1000 if K < 2000 else 300)
            res["stages"][f"{K} {p}"] = s
            print(f"step K={K} {p}: median {s['step']['median_ms']:.3f} p99 {s['step']['p99_ms']:.3f} ms")
            for name in STAGES:
                print(f"    {name:16s} {s[name]['median_ms']:.4f} / {s[name]['p99_ms']:.4f}")
    args.out.mkdir(parents=True, exist_ok=True)
    tmp = args.out / ".step_profile.json.tmp"
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(args.out / "step_profile.json")
    from quadmppi.plots import _save, plt

    fig, ax = plt.subplots(figsize=(8, 4))
    labels = list(res["stages"])
    bottom = np.zeros(len(labels))
    for name in STAGES:
        v = np.array([res["stages"][lab][name]["median_ms"] for lab in labels])
        ax.bar(labels, v, bottom=bottom, label=name)
        bottom += np.nan_to_num(v)
    ax.set_ylabel("median ms per step")
    ax.set_title(f"MPPIController.step by stage ({res['cpu']})")
    ax.legend(fontsize=7, ncol=2)
    _save(fig, args.out / "step_profile.png")
    print(f"wrote {args.out}/step_profile.json and step_profile.png")


if __name__ == "__main__":
    main()
