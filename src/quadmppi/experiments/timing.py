"""The timing sweep of Fig. 3: time of one controller iteration against K and N."""
from __future__ import annotations

import platform
import time
from dataclasses import dataclass

import numpy as np

DEFAULT_K = (128, 256, 512, 896, 1024, 2048, 4096, 8192, 16384)
DEFAULT_N = (5, 10, 15, 20, 30)


@dataclass(frozen=True)
class TimingResult:
    K: int
    N: int
    median_ms: float
    p99_ms: float
    max_ms: float


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def time_iteration(K: int, N: int, iterations: int = 200, warmup: int = 20, backend: str = "cpu",
                   trajectory: str = "circle") -> TimingResult:
    """Median, p99 and max of `MPPIController.step` (Alg. 1 lines 3–18) at K rollouts, N steps.

    The controller flies the closed loop on the plant, so every iteration sees a realistic,
    changing state; only `step` is timed, and the warm-up iterations are excluded.
    """
    import quadmppi as qm

    veh = qm.VehicleParams.paper_sim()
    cfg = qm.MPPIConfig().replace(K=K, N=N)
    kwargs = {} if backend == "cpu" else {"backend": backend}
    ctrl = qm.MPPIController(veh, cfg, **kwargs)
    traj = qm.trajectories.get(trajectory)
    plant = qm.sim.Plant()
    x = traj.sample(np.array([0.0]), mass=veh.mass).state[0]
    plant.reset(x, float(traj.sample(np.array([0.0]), mass=veh.mass).thrust[0]))
    ctrl.reset(x, 0.0)
    times = np.empty(iterations)
    for i in range(warmup + iterations):
        t = i * cfg.control_period
        t0 = time.perf_counter()
        cmd = ctrl.step(t, plant.state, traj)
        dt = time.perf_counter() - t0
        plant.step(cmd, cfg.control_period)
        if i >= warmup:
            times[i - warmup] = dt
    ms = times * 1e3
    return TimingResult(K, N, float(np.median(ms)), float(np.percentile(ms, 99)), float(ms.max()))
