"""How many rollouts the obstacle scenes need: error away from obstacles, lag and iteration
time against K.

    python benchmarks/obstacle_rollouts.py [--loops 30] [--K 896 2048 4096 8192 16384]
                                           [--scene slanted_circle_pillars line_walls] [--seed 0]
                                           [--out benchmarks/obstacle_rollouts.json]

Flies `obstacles.obstacle_config()` with each K (everything else as `quadmppi obstacles`)
through each scene and prints, per run: collisions, least clearance [m], mean error where
reference and drone are ≥ 1 m clear [m], longest stretch > 1 m behind [s] and the p99 of
`MPPIController.step` [ms]. One run at a time: the timings need the machine to themselves.
"""
from __future__ import annotations

import argparse
import platform

from quadmppi.experiments import obstacles as ob
from quadmppi.io import write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", type=int, default=30)
    ap.add_argument("--K", type=int, nargs="+", default=[896, 2048, 4096, 8192, 16384])
    ap.add_argument("--scene", nargs="+", default=list(ob.SCENES[1:]))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    head = f"{'scene':24s} {'K':>6s} {'collisions':>10s} {'min clear.':>10s} {'error away':>10s} {'longest lag':>11s} {'p99 [ms]':>8s}"
    print(f"{args.loops} loops, seed {args.seed}\n{head}\n{'-' * len(head)}", flush=True)
    rows = []
    for scene in args.scene:
        for K in args.K:
            cfg = ob.obstacle_config().replace(K=K)
            run, _, _ = ob.run_scene(scene, args.loops, seed=args.seed, config=cfg)
            rows.append({"K": K, **run.as_dict()})
            print(f"{scene:24s} {K:6d} {run.collisions:10d} {run.min_clearance_m:10.3f} {run.error_away_m:10.3f} "
                  f"{run.longest_lag_s:11.2f} {run.iteration_p99_ms:8.2f}", flush=True)
    if args.out:
        write_json(args.out, {"machine": platform.processor() or platform.machine(), "loops": args.loops,
                              "seed": args.seed, "runs": rows})


if __name__ == "__main__":
    main()
