"""The obstacle experiments of Sec. IV-D: the pillar (Fig. 9), the slanted circle with pillars
(Fig. 10a) and the line with walls (Fig. 10b), flown by MPPI with the collision cost of eq. 22."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCENES = ("pillar", "slanted_circle_pillars", "line_walls")
FREE_CLEARANCE = 1.0  # m: a sample is "away from obstacles" when reference and drone are this clear


OBSTACLE_K = 8192  # rollouts: see obstacle_config


def obstacle_config():
    """`MPPIConfig()` with the paper's 1.5 s horizon (dt = 0.1 s, N = 15) and K = 8192 rollouts.

    Dodging a wall at 12 m/s needs to see it coming; the 0.75 s horizon of the default tracks
    best in free space. The detours round a pillar and through a window are narrow sets of
    input sequences, which the paper's 896 samples (its GPU budget) find late; the error away
    from obstacles falls with K up to 8192, where an iteration with the collision checks
    still fits the 10 ms of 100 Hz on a 2-core CPU (`benchmarks/obstacle_rollouts.py`)."""
    from ..mppi import MPPIConfig

    return MPPIConfig().replace(dt=0.1, K=OBSTACLE_K)


def away_mask(scene, log) -> np.ndarray:
    """Samples where both the reference and the drone are ≥ FREE_CLEARANCE from every obstacle."""
    return (scene.clearance(log.reference[:, :3]) >= FREE_CLEARANCE) & (
        scene.clearance(log.state[:, :3]) >= FREE_CLEARANCE
    )


def longest_lag(log, threshold: float = 1.0) -> float:
    """Longest stretch [s] with the position error above `threshold`: a stuck drone shows here."""
    above = log.position_error > threshold
    best = run = 0
    for a in above:
        run = run + 1 if a else 0
        best = max(best, run)
    return best * log.control_period


class _Snapshot:
    """Wraps an MPPI controller; keeps a sample of the rollouts of the first iteration at which
    the drone comes within `distance` of an obstacle (for the Fig. 1 / Fig. 9 picture)."""

    def __init__(self, ctrl, scene, distance: float = 2.0, count: int = 120) -> None:
        self.ctrl, self.scene, self.distance, self.count = ctrl, scene, distance, count
        self.name = ctrl.name
        self.taken = None  # (t, paths, costs)

    def reset(self, state, t=0.0):
        self.ctrl.reset(state, t)

    @property
    def disturbance(self):
        """The wrapped controller's disturbance estimate (logged by `fly`)."""
        return self.ctrl.disturbance

    @property
    def vehicle(self):
        return self.ctrl.vehicle

    def step(self, t, state, trajectory):
        cmd = self.ctrl.step(t, state, trajectory)
        if self.taken is None and float(self.scene.clearance(state[None, :3])[0]) < self.distance:
            from ..mppi.inspect import last_rollouts

            paths, costs = last_rollouts(self.ctrl, self.count)
            self.taken = (t, paths, costs)
        return cmd


@dataclass(frozen=True)
class ObstacleRun:
    scene: str
    trajectory: str
    loops: float
    collisions: int
    min_clearance_m: float
    error_mean_m: float
    error_away_m: float
    longest_lag_s: float
    iteration_p99_ms: float
    diverged: bool

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def run_scene(name_or_scene, loops: float, seed: int = 0, progress: bool | str = False, config=None):
    """Fly MPPI through one scene along its trajectory.

    Returns (ObstacleRun, FlightLog, snapshot) with snapshot = (t, rollout paths, costs) of the
    first iteration near an obstacle, or None.
    """
    import quadmppi as qm
    from ..world import load_scene

    scene = load_scene(name_or_scene) if not isinstance(name_or_scene, qm.Scene) else name_or_scene
    if not scene.trajectory:
        raise ValueError(f"scene {scene.name!r}: names no trajectory (field 'trajectory')")
    traj = qm.trajectories.get(scene.trajectory)
    cfg = (config or obstacle_config()).replace(seed=seed)
    ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), cfg, scene=scene)
    snap = _Snapshot(ctrl, scene)
    log = qm.sim.fly(snap, traj, loops=loops, seed=seed, scene=scene, progress=progress)
    m = log.metrics()
    away = away_mask(scene, log)
    err = log.position_error
    run = ObstacleRun(
        scene=scene.name, trajectory=traj.name, loops=loops, collisions=m["collisions"],
        min_clearance_m=m["min_clearance_m"], error_mean_m=m["error_mean_m"],
        error_away_m=float(err[away].mean()) if away.any() else float("nan"),
        longest_lag_s=longest_lag(log), iteration_p99_ms=m["iteration_ms"]["p99"], diverged=m["diverged"],
    )
    return run, log, snap.taken


def write_figures(scene, log, snapshot, c_obs: float, out) -> list:
    """Fig. 9-style rollouts picture (if a snapshot was taken) and the Fig. 10-style loops view."""
    from pathlib import Path

    from ..plots import plot_rollouts, plot_scene_loops

    out = Path(out)
    paths = []
    if snapshot is not None:
        t, roll, costs = snapshot
        p = out / f"{scene.name}_rollouts.png"
        plot_rollouts(scene, log, roll, costs, c_obs, p, title=f"{scene.name}: rollouts at t = {t:.2f} s")
        paths.append(p)
    p = out / f"{scene.name}_loops.png"
    plot_scene_loops(scene, log, p)
    paths.append(p)
    return paths
