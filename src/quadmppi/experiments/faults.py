"""The fault suite: every (fault × trajectory × controller) flown on a plant that is wrong the
way real vehicles are (`sim.faults`), with the controllers' estimates beside the plant's truth.

The controllers always carry the *nominal* vehicle (`VehicleParams.paper_sim()`): the fault is
what their model gets wrong. What they may know is what a user knows of a real system:
- `mppi`: `MPPIConfig()` with the disturbance observer and delay compensation, told the
  command delay and the estimate's latency (a user measures both once);
- `mppi-plain`: the same MPPI with the observer and delay compensation off;
- `se3`: `SE3Controller` with MRS's world and body integrators and mass estimator;
- `se3-plain`: the SE(3) law without them (`SE3Gains.plain()`).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

CONTROLLERS = ("mppi", "mppi-plain", "se3", "se3-plain")
DEFAULT_CONTROLLERS = ("mppi", "se3")


@dataclass(frozen=True)
class FaultRun:
    """One flight of the suite. Estimates vs truth are means over the last loop (NaN without an observer)."""

    fault: str
    trajectory: str
    controller: str
    loops: int
    error_mean_m: float
    error_max_m: float
    diverged: bool
    thrust_scale_true: float  # η: (m_model / m_true) × produced / commanded thrust
    thrust_scale_est: float
    force_true_n: float  # mean ‖f‖ of the force the model lacks (aerodynamic + external − the model's drag)
    force_error_n: float  # mean ‖f̂ − f‖
    iteration_p99_ms: float

    def as_dict(self) -> dict:
        return asdict(self)


def make_controller(name: str, plant, seed: int = 0, vehicle=None, config=None):
    """The controller `name` (CONTROLLERS) for a flight on `plant` (module docstring); MPPI's
    configuration is `config` (default `MPPIConfig()`) with `seed`."""
    import quadmppi as qm
    from . import common

    veh = vehicle or qm.VehicleParams.paper_sim()
    base = (config or qm.MPPIConfig()).replace(seed=seed)
    if name == "mppi":
        cfg = base.replace(command_delay=plant.command_delay, estimate_delay=plant.estimator.latency)
        return qm.MPPIController(veh, cfg)
    if name == "mppi-plain":
        return qm.MPPIController(veh, base.replace(disturbance_observer=False, delay_compensation=False))
    if name in ("se3", "se3-plain"):
        return common.make_controller(name, vehicle=veh)
    raise ValueError(f"controller = {name!r}: expected one of {', '.join(CONTROLLERS)}")


def truth(log, vehicle, plant) -> tuple[np.ndarray, np.ndarray]:
    """(thrust scale η (n,), force the model lacks (n, 3) N) along a log, from the plant's side.

    η = (m_model / m_true) × produced / commanded thrust; the force is the plant's drag on the
    air-relative velocity plus its external force, minus what the model's own drag predicts at
    the true velocity, −(k₁ + k₂‖v‖) v."""
    v = log.state[:, 7:10]
    model_drag = -(vehicle.drag_linear + vehicle.drag_quadratic * np.linalg.norm(v, axis=1))[:, None] * v
    eta = log.thrust_efficiency * vehicle.mass / plant.vehicle.mass
    return eta, log.plant_force - model_drag


def fly_fault(fault: str, plant, trajectory: str, controller: str, loops: int = 3, seed: int = 0, config=None):
    """Fly one cell of the suite; returns (FaultRun, FlightLog)."""
    import quadmppi as qm

    ctrl = make_controller(controller, plant, seed=seed, config=config)
    traj = qm.trajectories.get(trajectory)
    log = qm.sim.fly(ctrl, traj, loops=loops, seed=seed, plant=plant)
    m = log.metrics()
    eta, force = truth(log, ctrl.vehicle, plant)
    last = max(1, int(round(traj.period / log.control_period)))
    est = log.estimate[-last:]
    has_est = bool(np.all(np.isfinite(est)))
    run = FaultRun(
        fault=fault, trajectory=trajectory, controller=controller, loops=loops,
        error_mean_m=m["error_mean_m"], error_max_m=m["error_max_m"], diverged=m["diverged"],
        thrust_scale_true=float(np.mean(eta[-last:])),
        thrust_scale_est=float(np.mean(est[:, 3])) if has_est else math.nan,
        force_true_n=float(np.mean(np.linalg.norm(force[-last:], axis=1))),
        force_error_n=float(np.mean(np.linalg.norm(est[:, 0:3] - force[-last:], axis=1))) if has_est else math.nan,
        iteration_p99_ms=m["iteration_ms"]["p99"],
    )
    return run, log


def run_faults(faults=None, trajectories=None, controllers=DEFAULT_CONTROLLERS, loops: int = 3, seed: int = 0,
               progress: bool = False, config=None, store=None) -> list[FaultRun]:
    """The suite over `faults` (preset names or fault files; default every preset); MPPI flies
    `config` (default `MPPIConfig()`). store: a `checkpoint.RunStore` — each finished run is
    checkpointed there, and one it holds (resume) is loaded instead of flown."""
    import quadmppi as qm
    from ..sim import faults as fl

    specs = [fl.resolve(f) for f in (faults or fl.NAMES)]  # every fault validated before the first flight
    names = list(trajectories or qm.trajectories.NAMES)
    for n in names:
        qm.trajectories.get(n)
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f"controller = {c!r}: expected one of {', '.join(CONTROLLERS)}")
    from .common import run_each

    cells = [(f, p, t, c) for f, p in specs for t in names for c in controllers]
    keys = [f"{i}--{t}--{c}" for i in range(len(specs)) for t in names for c in controllers]  # a file's name: anything

    def run(item) -> FaultRun:
        key, cell = item
        if store is not None and store.done(key):
            return FaultRun(**store.get(key)[0])
        r = fly_fault(*cell, loops=loops, seed=seed, config=config)[0]
        if store is not None:
            store.put(key, r.as_dict())
        return r

    if store is not None:
        store.begin(keys)
    return run_each(list(zip(keys, cells)), run, progress, desc="faults",
                    label=lambda item: f"{item[1][0]} {item[1][2]} {item[1][3]}")


def format_table(runs: list[FaultRun]) -> str:
    """One row per (fault, trajectory): error mean (max) per controller, then MPPI's η̂ vs η and
    its force error against the force the model lacks."""
    ctrls = list(dict.fromkeys(r.controller for r in runs))
    by = {(r.fault, r.trajectory, r.controller): r for r in runs}
    head = f"{'fault':16s} {'trajectory':15s}" + "".join(f" {c + ' mean (max)':>19s}" for c in ctrls)
    head += f" {'η̂ / η':>13s} {'|f̂−f| / |f| [N]':>17s}"
    lines = [head, "-" * len(head)]
    for f, t in dict.fromkeys((r.fault, r.trajectory) for r in runs):
        line = f"{f:16s} {t:15s}"
        obs = None
        for c in ctrls:
            r = by.get((f, t, c))
            if r is None:
                line += f" {'—':>19s}"
                continue
            cell = f"{r.error_mean_m:.3f} ({r.error_max_m:.3f})" + ("!" if r.diverged else "")
            line += f" {cell:>19s}"
            if obs is None and math.isfinite(r.thrust_scale_est):
                obs = r
        if obs is not None:
            line += f" {obs.thrust_scale_est:6.3f}/{obs.thrust_scale_true:6.3f}"
            line += f" {obs.force_error_n:8.2f}/{obs.force_true_n:<8.2f}"
        lines.append(line)
    return "\n".join(lines)


def write_csv(runs: list[FaultRun], path) -> None:
    import csv

    from ..io import atomic_path

    fields = list(FaultRun.__dataclass_fields__)
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields)
        for r in runs:
            w.writerow([getattr(r, k) for k in fields])


def to_json(runs: list[FaultRun], loops: int, seed: int) -> dict:
    return {"loops": loops, "seed": seed, "runs": [r.as_dict() for r in runs]}
