"""The timing sweep of Fig. 3: time of one controller iteration against K and N."""
from __future__ import annotations

import platform
import time
from dataclasses import dataclass

import numpy as np

DEFAULT_K = (128, 256, 512, 896, 1024, 2048, 4096, 8192, 16384)
DEFAULT_N = (5, 10, 15, 20, 30)
PAPER_K = 896  # the paper's rollouts (Table II)


@dataclass(frozen=True)
class TimingResult:
    K: int
    N: int
    median_ms: float
    p99_ms: float
    max_ms: float
    p999_ms: float = float("nan")


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_name(backend: str) -> str:
    """The CPU's model name, or the CUDA device's name."""
    if backend == "cuda":
        try:
            from numba import cuda

            return str(cuda.get_current_device().name.decode() if isinstance(cuda.get_current_device().name, bytes)
                       else cuda.get_current_device().name)
        except Exception as exc:  # no driver, no device: say so rather than fail here
            return f"CUDA unavailable ({type(exc).__name__})"
    return cpu_name()


def check_backend(backend: str) -> None:
    """ValueError for a backend other than "cpu" and "cuda", and for "cuda" where CUDA kernels cannot
    run (`mppi.cuda.CudaUnavailable`, naming what is missing: GPU, driver, numba-cuda)."""
    if backend not in ("cpu", "cuda"):
        raise ValueError(f"backend = {backend!r}: expected one of cpu, cuda")
    if backend == "cuda":
        from ..mppi.cuda import require_cuda

        require_cuda()


def time_iteration(K: int, N: int, iterations: int = 200, warmup: int = 20, backend: str = "cpu",
                   trajectory: str = "circle", precision: str | None = None, paced: bool = False) -> TimingResult:
    """Median, p99, p99.9 and max of `MPPIController.step` (Alg. 1 lines 3–18) at K rollouts, N
    steps (`precision`: the CPU kernel's, default MPPIConfig's; `paced`: see `time_steps`).

    The controller flies the closed loop on the plant, so every iteration sees a realistic,
    changing state; only `step` is timed, and the warm-up iterations are excluded.
    """
    import quadmppi as qm

    veh = qm.VehicleParams.paper_sim()
    cfg = qm.MPPIConfig().replace(K=K, N=N, **({"precision": precision} if precision else {}))
    kwargs = {} if backend == "cpu" else {"backend": backend}
    ctrl = qm.MPPIController(veh, cfg, **kwargs)
    ms = time_steps(ctrl, qm.trajectories.get(trajectory), iterations, warmup, paced=paced)
    return TimingResult(K, N, float(np.median(ms)), float(np.percentile(ms, 99)), float(ms.max()),
                        float(np.percentile(ms, 99.9)))


def time_steps(ctrl, traj, iterations: int = 200, warmup: int = 20, paced: bool = False) -> np.ndarray:
    """Wall time [ms] of `ctrl.step` over `iterations` control periods of a closed loop on the
    plant along `traj`, after `warmup` untimed ones.

    Back to back (the default), each step follows the last at once: the controller's own speed.
    With `paced`, each step starts on the next tick of the control period (monotonic clock), the
    loop sleeping until then, as a real-time loop (`bridge.offboard`) runs it: the iteration as a
    vehicle sees it, with the cores idle between periods (on the 2-core VM of benchmarks/RESULTS.md
    that made K = 896 about twice as slow). A step that overruns its period starts the next one at
    once."""
    import quadmppi as qm

    mass = ctrl.vehicle.mass
    period = ctrl.config.control_period
    plant = qm.sim.Plant()
    s0 = traj.sample(np.array([0.0]), mass=mass)
    plant.reset(s0.state[0], float(s0.thrust[0]))
    ctrl.reset(s0.state[0], 0.0)
    if hasattr(ctrl, "prepare"):  # the global guide plans before the flight, as `sim.fly` has it
        ctrl.prepare(traj, 0.0)
    times = np.empty(iterations)
    tick = time.monotonic()
    for i in range(warmup + iterations):
        if paced:
            tick += period
            delay = tick - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
            else:  # overran: this period starts now, not a burst of late ones
                tick = time.monotonic()
        t0 = time.perf_counter()
        cmd = ctrl.step(i * period, plant.state, traj)
        dt = time.perf_counter() - t0
        plant.step(cmd, period)
        if i >= warmup:
            times[i - warmup] = dt
    return times * 1e3


def sweep(Ks=DEFAULT_K, Ns=DEFAULT_N, iterations: int = 200, backend: str = "cpu", progress: bool = True,
          precision: str | None = None, paced: bool = False):
    """`time_iteration` for every (K, N); a tqdm bar over the grid when `progress`. A backend that
    cannot run here is a ValueError before the first point (`check_backend`)."""
    from .common import run_each

    check_backend(backend)
    grid = [(K, N) for N in Ns for K in Ks]
    return run_each(grid, lambda kn: time_iteration(kn[0], kn[1], iterations=iterations, backend=backend,
                                                    precision=precision, paced=paced),
                    progress, desc=f"timing ({backend})", unit="config", label=lambda kn: f"K={kn[0]} N={kn[1]}")


def plot_sweep(results, path, device: str = "", budget_ms: float = 10.0) -> None:
    """Fig. 3: iteration time against K (log scale, a labelled tick at each K measured), one line
    per N, with the 10 ms budget of 100 Hz."""
    from matplotlib.ticker import NullLocator

    from ..plots import _save, plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for N in sorted({r.N for r in results}):
        rs = sorted((r for r in results if r.N == N), key=lambda r: r.K)
        ks = [r.K for r in rs]
        ax.plot(ks, [r.median_ms for r in rs], "o-", ms=3, label=f"N = {N} (median)")
        ax.fill_between(ks, [r.median_ms for r in rs], [r.p99_ms for r in rs], alpha=0.15)
    ax.axhline(budget_ms, color="k", ls="--", lw=1, label="10 ms (100 Hz)")
    ax.set_xscale("log", base=2)
    measured = sorted({r.K for r in results})  # ticks at the K measured
    if PAPER_K in measured:
        ax.axvline(PAPER_K, color="0.5", ls=":", lw=1, label=f"K = {PAPER_K} (the paper's)")
    close = any(b / a < 1.3 for a, b in zip(measured, measured[1:]))  # 896 beside 1024: upright labels collide
    ax.set_xticks(measured, [str(k) for k in measured], rotation=90 if close else 0, fontsize=8 if close else None)
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_yscale("log")
    ax.set_xlabel("rollouts K")
    ax.set_ylabel("iteration time [ms] (band: median to p99)")
    ax.set_title(f"MPPI iteration (Alg. 1 lines 3–18){': ' + device if device else ''}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    _save(fig, path)
