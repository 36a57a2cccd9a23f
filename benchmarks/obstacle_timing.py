"""What the collision checks of eq. 22 add to an iteration: `MPPIController.step` time with
and without each obstacle scene, at the obstacle configuration.

    python benchmarks/obstacle_timing.py [--K 8192] [--iterations 400] [--scenes forest ...]

The controller flies each scene's trajectory on the plant (without a scene: the slanted
circle); only `step` is timed, after 20 warm-up iterations. Prints median and p99 [ms] and
the median's ratio to the step without obstacles. With a scene the step includes the guide
samples and the global guide's bookkeeping, not only the collision queries.
"""
from __future__ import annotations

import argparse

import numpy as np

import quadmppi as qm
from quadmppi.experiments import obstacles as ob
from quadmppi.experiments.timing import cpu_name, time_steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", type=int, default=ob.OBSTACLE_K)
    ap.add_argument("--iterations", type=int, default=400)
    ap.add_argument("--scenes", nargs="+", default=list(ob.SCENES))
    args = ap.parse_args()
    cfg = ob.obstacle_config().replace(K=args.K)
    print(f"K = {cfg.K}, N = {cfg.N}, dt = {cfg.dt} s; step time [ms], {cpu_name()}")
    base = None
    for name in (None, *args.scenes):
        scene = qm.world.load_scene(name) if name else None
        traj = qm.trajectories.get(scene.trajectory if scene else "slanted_circle")
        ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), cfg, scene=scene)
        try:
            ms = time_steps(ctrl, traj, args.iterations, 20)
        finally:
            ctrl.close()
        med = float(np.median(ms))
        base = med if base is None else base
        print(f"{name or '(no obstacles)':24s} median {med:6.2f}  p99 {np.percentile(ms, 99):6.2f}  "
              f"× no obstacles {med / base:4.2f}", flush=True)


if __name__ == "__main__":
    main()
