"""The obstacle experiments of Sec. IV-D — the pillar (Fig. 9), the slanted circle with pillars
(Fig. 10a), the line with walls (Fig. 10b) — and the scenes beyond the paper (a voxel map, moving
obstacles, a forest), flown by MPPI with eq. 22, the graded clearance cost, guide samples and
the global guide."""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

PAPER_SCENES = ("pillar", "slanted_circle_pillars", "line_walls")  # Sec. IV-D
SCENES = ("pillar", "slanted_circle_pillars", "line_walls", "voxel_demo", "crossing", "swinging", "forest")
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
    """Samples where both the reference and the drone are ≥ FREE_CLEARANCE from every obstacle
    (moving ones where they are at that sample's time)."""
    return (scene.clearance(log.reference[:, :3], t=log.t) >= FREE_CLEARANCE) & (
        scene.clearance(log.state[:, :3], t=log.t) >= FREE_CLEARANCE
    )


def _longest_run(above: np.ndarray, period: float) -> float:
    best = run = 0
    for a in above:
        run = run + 1 if a else 0
        best = max(best, run)
    return best * period


def behind(log) -> np.ndarray:
    """How far the drone is behind the reference along its direction of motion [m] (negative:
    ahead): −(p − p_ref)·v̂_ref, or the whole position error where the reference moves slower
    than 0.5 m/s (at a turn-around the direction means nothing)."""
    e = log.state[:, 0:3] - log.reference[:, 0:3]
    v = log.reference[:, 7:10]
    speed = np.linalg.norm(v, axis=1)
    along = -np.einsum("ij,ij->i", e, v) / np.maximum(speed, 1e-9)
    return np.where(speed > 0.5, along, np.linalg.norm(e, axis=1))


def longest_lag(log, threshold: float = 1.0) -> float:
    """Longest stretch [s] with the drone more than `threshold` behind the reference along its
    path (`behind`): a drone stuck at a dead end shows here, one flying a detour beside the
    reference does not."""
    return _longest_run(behind(log) > threshold, log.control_period)


def longest_off(log, threshold: float = 1.0) -> float:
    """Longest stretch [s] with the position error above `threshold` in any direction (a detour
    beside the reference counts)."""
    return _longest_run(log.position_error > threshold, log.control_period)


class _Snapshot:
    """Wraps an MPPI controller; keeps a sample of the rollouts of the iteration of least
    clearance to an obstacle (closest approach, for the Fig. 1 / Fig. 9 picture), or none when
    the drone never comes within `distance` of one.

    Each iteration costs one clearance query of the state the controller was given (kept in
    `clearance`); the rollouts are captured only when that clearance is within `margin` of the
    least so far (captures that fall out of that band are dropped: with margin 0, only the
    best so far). `pick(log)` then takes the capture at the iteration of least clearance of the
    log's (true) path; margin > 0 keeps that one among the captures where the controller's
    estimate is off the true state by less than margin / 2 (`run_scene`'s plant has exact
    estimates: margin 0)."""

    def __init__(self, ctrl, scene, distance: float = 2.0, count: int = 120, margin: float = 0.0) -> None:
        self.ctrl, self.scene, self.distance, self.count, self.margin = ctrl, scene, distance, count, margin
        self.name = ctrl.name
        self.step_times: list[float] = []  # [s] of the wrapped controller's step, each iteration
        self.clearance: list[float] = []  # [m] of the state given to step, each iteration
        self._best = np.inf
        self._captures: dict[int, tuple] = {}  # iteration -> (clearance, snapshot tuple)

    def reset(self, state, t=0.0):
        self.ctrl.reset(state, t)

    def prepare(self, trajectory, t=0.0):
        self.ctrl.prepare(trajectory, t)

    @property
    def disturbance(self):
        """The wrapped controller's disturbance estimate (logged by `fly`)."""
        return self.ctrl.disturbance

    @property
    def vehicle(self):
        return self.ctrl.vehicle

    @property
    def last_ess(self):
        return self.ctrl.last_ess

    @property
    def last_lambda(self):
        return self.ctrl.last_lambda

    def _capture(self, t) -> tuple:
        """(t, paths, costs, guide rollouts, repaired reference over the horizon) of the last step."""
        from ..mppi.inspect import guide_rollouts, last_rollouts

        paths, costs = last_rollouts(self.ctrl, self.count)
        svc = self.ctrl.guide_service
        guide = None
        if svc is not None:
            times = self.ctrl.state.t + np.linspace(0.0, self.ctrl.config.horizon, 31)
            guide = svc.trajectory().sample(times).p
        return (t, paths, costs, guide_rollouts(self.ctrl), guide)

    def step(self, t, state, trajectory):
        t0 = time.perf_counter()
        cmd = self.ctrl.step(t, state, trajectory)
        self.step_times.append(time.perf_counter() - t0)  # the controller's own time, not the picture's
        c = float(self.scene.clearance(state[None, :3], t=t)[0])
        self.clearance.append(c)
        if c < self.distance and c <= self._best + self.margin:
            if c < self._best:
                self._best = c
                self._captures = {k: v for k, v in self._captures.items() if v[0] <= c + self.margin}
            self._captures[len(self.clearance) - 1] = (c, self._capture(t))
        return cmd

    def pick(self, log=None):
        """The snapshot tuple at the iteration of least clearance of `log`'s path (moving obstacles
        at the log's times), or, without a log or where that iteration was not captured, the
        capture of least clearance of the controller's states; None without captures."""
        if not self._captures:
            return None
        if log is not None and len(log.t):
            k = int(np.argmin(self.scene.clearance(log.state[:, :3], t=log.t)))
            if k in self._captures:
                return self._captures[k][1]
        return min(self._captures.items(), key=lambda kv: (kv[1][0], kv[0]))[1][1]

    @property
    def taken(self):
        """The capture of least clearance of the controller's states (`pick()`), or None."""
        return self.pick()


@dataclass(frozen=True)
class ObstacleRun:
    scene: str
    trajectory: str
    loops: float
    collisions: int
    min_clearance_m: float
    error_mean_m: float
    error_away_m: float
    longest_lag_s: float  # longest stretch > 1 m behind the reference along its path
    longest_off_s: float  # longest stretch with the position error > 1 m (in any direction)
    iteration_p99_ms: float
    diverged: bool
    ess_median: float  # effective sample size of the weights, median over the iterations
    detours: int  # stretches of one period the global guide repaired (0 without it)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def scene_trajectory(scene):
    """The trajectory a scene is flown along (its field `trajectory`), checked: ValueError when the
    scene names none or when that trajectory starts in collision (`sim.flight.check_start`)."""
    import quadmppi as qm
    from ..sim.flight import check_start

    if not scene.trajectory:
        raise ValueError(f"scene {scene.name!r}: names no trajectory (field 'trajectory')")
    traj = qm.trajectories.get(scene.trajectory)
    check_start(traj, scene)
    return traj


def run_scene(name_or_scene, loops: float, seed: int = 0, progress: bool | str = False, config=None):
    """Fly MPPI through one scene along its trajectory.

    Returns (ObstacleRun, FlightLog, snapshot) with snapshot = (t, rollout paths, costs, guide
    rollouts, repaired reference) of the iteration of least clearance of the flown path (the
    closest approach to an obstacle, `_Snapshot`), or None when the drone never came within 2 m
    of one.
    """
    import quadmppi as qm
    from ..world import load_scene

    scene = load_scene(name_or_scene) if not isinstance(name_or_scene, qm.Scene) else name_or_scene
    traj = scene_trajectory(scene)  # before the controller is built: a clear error, fast
    cfg = (config or obstacle_config()).replace(seed=seed)
    ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), cfg, scene=scene)
    snap = _Snapshot(ctrl, scene)
    try:
        log = qm.sim.fly(snap, traj, loops=loops, seed=seed, scene=scene, progress=progress)
        svc = ctrl.guide_service
        detours = 0 if svc is None else sum(len(r.detours) for r in svc.repairs)
    finally:
        ctrl.close()
    # the iteration times are the controller's: without the snapshot's clearance test and picture
    log = dataclasses.replace(log, compute_time=np.asarray(snap.step_times[: len(log.t)]))
    m = log.metrics()
    away = away_mask(scene, log)
    err = log.position_error
    run = ObstacleRun(
        scene=scene.name, trajectory=traj.name, loops=loops, collisions=m["collisions"],
        min_clearance_m=m["min_clearance_m"], error_mean_m=m["error_mean_m"],
        error_away_m=float(err[away].mean()) if away.any() else float("nan"),
        longest_lag_s=longest_lag(log), longest_off_s=longest_off(log), iteration_p99_ms=m["iteration_ms"]["p99"], diverged=m["diverged"],
        ess_median=float(np.nanmedian(log.ess)) if np.isfinite(log.ess).any() else float("nan"), detours=detours,
    )
    return run, log, snap.pick(log)


def write_figures(scene, log, snapshot, c_obs: float, out) -> list:
    """Fig. 9-style rollouts picture at the closest approach to an obstacle (if a snapshot was
    taken, `run_scene`; with the guide rollouts and the global guide's path), the Fig. 10-style
    loops view, the position error per axis with the effective sample size per iteration
    (`plots.plot_error`) and, for a scene with moving obstacles, a GIF of the first pass."""
    from pathlib import Path

    from ..plots import plot_error, plot_rollouts, plot_scene_loops

    out = Path(out)
    paths = []
    if snapshot is not None:
        t, roll, costs, guides, guide_path = snapshot
        k = int(np.argmin(np.abs(log.t - t))) if len(log.t) else -1
        near = (f", clearance {float(scene.clearance(log.state[k:k + 1, :3], t=log.t[k:k + 1])[0]):.2f} m"
                if k >= 0 else "")
        p = out / f"{scene.name}_rollouts.png"
        plot_rollouts(scene, log, roll, costs, c_obs, p,
                      title=f"{scene.name}: rollouts at the closest approach, t = {t:.2f} s{near}",
                      t=t if scene.has_moving else None, guides=guides, guide_path=guide_path)
        paths.append(p)
    p = out / f"{scene.name}_loops.png"
    plot_scene_loops(scene, log, p)
    paths.append(p)
    p = out / f"{scene.name}_error.png"
    plot_error(log, p, title=f"{scene.name} ({log.trajectory}): position error p − p_ref")
    paths.append(p)
    if scene.has_moving:  # one pass of the moving obstacles, animated
        from ..plots import animate_scene

        p = out / f"{scene.name}_pass.gif"
        animate_scene(scene, log, p)
        paths.append(p)
    return paths


def snapshot_arrays(snapshot) -> dict | None:
    """A `run_scene` snapshot as named arrays (for a checkpoint, `snapshot_from_arrays`); None for none."""
    if snapshot is None:
        return None
    t, paths, costs, guides, guide_path = snapshot
    out = {"t": np.asarray(t), "paths": np.asarray(paths), "costs": np.asarray(costs),
           "guide_names": np.asarray([g[0] for g in guides], dtype=str)}
    if guides:
        out["guide_paths"] = np.stack([np.asarray(g[1]) for g in guides])
    if guide_path is not None:
        out["guide_path"] = np.asarray(guide_path)
    return out


def snapshot_from_arrays(arrays: dict | None):
    """The snapshot tuple of `snapshot_arrays`' output."""
    if arrays is None:
        return None
    names = [str(n) for n in arrays["guide_names"]]
    guides = [(n, arrays["guide_paths"][i]) for i, n in enumerate(names)]
    return (arrays["t"].item(), arrays["paths"], arrays["costs"], guides, arrays.get("guide_path"))


def run_scenes(scenes, loops: float, seed: int = 0, progress: bool = True, config=None, store=None) -> list:
    """`run_scene` for each scene; returns [(ObstacleRun, FlightLog, snapshot)]. store: a
    `checkpoint.RunStore` — each finished scene is checkpointed there (its run, log and snapshot),
    and one it holds (resume) is loaded instead of flown. Scenes are keyed by their position."""
    keys = [f"{i}--{sc.name}" if "/" not in sc.name and not sc.name.startswith(".") else str(i)
            for i, sc in enumerate(scenes)]
    if store is not None:
        store.begin(keys)
    out = []
    for key, sc in zip(keys, scenes):
        if store is not None and store.done(key):
            rec, log, arrays = store.get(key, log=True, arrays=store.has_arrays(key))
            out.append((ObstacleRun(**rec), log, snapshot_from_arrays(arrays)))
            continue
        run, log, snap = run_scene(sc, loops, seed=seed, progress=sc.name if progress else False, config=config)
        if store is not None:
            store.put(key, run.as_dict(), log=log, arrays=snapshot_arrays(snap))
        out.append((run, log, snap))
    return out
