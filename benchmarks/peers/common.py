"""What every part of the peer benchmark shares: the problem, the inputs, the timing, the check.

Every controller (quadmppi and each peer) is driven through the same sequence of
(t, state) pairs: the circle reference at t = i·control_period, perturbed by a fixed,
seeded amount, so each one solves the same problems in the same order. One timed
iteration is a whole control period as a user runs it: sample the reference window at
t + j·dt (differential flatness, numpy, as quadmppi's `step` does inside), run the
controller, get the input back as a numpy array.
"""
from __future__ import annotations

import inspect
import time

import numpy as np

import quadmppi as qm

from problem import Problem

TRAJECTORY = "circle"
LEAD_S = 0.010  # the untimed lead-in of every block [s] (`time_paired`)


def vehicle_config(K: int, N: int):
    """The paper's vehicle (Table I, simulation) and quadmppi's default config at K, N."""
    return qm.VehicleParams.paper_sim(), qm.MPPIConfig().replace(K=K, N=N)


def problem(K: int, N: int) -> Problem:
    return Problem.from_quadmppi(*vehicle_config(K, N))


def reference_window(traj, t: float, cfg, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """(ref states (N+1, 13) at t + j dt, base inputs (N, 4)): what quadmppi's step uses."""
    ref = traj.sample(t + np.arange(cfg.N + 1) * cfg.dt, mass=mass)
    return ref.state, np.column_stack([ref.thrust, ref.body_rates])[: cfg.N]


def state_sequence(n: int, control_period: float, mass: float, seed: int = 1):
    """n (t, state) pairs near the circle: reference + a fixed seeded perturbation."""
    traj = qm.trajectories.get(TRAJECTORY)
    t = np.arange(n) * control_period
    x = traj.sample(t, mass=mass).state.copy()
    rng = np.random.default_rng(seed)
    x[:, 0:3] += 0.10 * rng.standard_normal((n, 3))
    x[:, 3:7] += 0.02 * rng.standard_normal((n, 4))
    x[:, 3:7] /= np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
    x[:, 7:10] += 0.20 * rng.standard_normal((n, 3))
    x[:, 10:13] += 0.30 * rng.standard_normal((n, 3))
    return t, x


def _summary(ms: np.ndarray) -> dict:
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)),
            "mean_ms": float(ms.mean()), "min_ms": float(ms.min())}


def _limits(veh):
    lo = np.array([veh.thrust_min, -veh.omega_xy_max, -veh.omega_xy_max, -veh.omega_z_max])
    hi = np.array([veh.thrust_max, veh.omega_xy_max, veh.omega_xy_max, veh.omega_z_max])
    return lo, hi


def time_paired(make_peer, K: int, N: int, iters: int, warmup: int, block: int = 10) -> dict:
    """Time a peer and quadmppi's `MPPIController.step` side by side, in alternating blocks.

    `make_peer(vehicle, config)` builds a fresh peer controller and returns its
    `step(t, state, trajectory) -> u (4,)`. Both controllers are warmed up (`warmup`
    iterations each: compilation, caches), then run the same `iters` (t, state) pairs,
    `block` iterations of one, then `block` of the other, so that both see the same load
    on a shared machine; each block starts with untimed iterations (at least one, for at
    least LEAD_S). Returns the peer's median/p99/mean/min [ms] and quadmppi's as
    `baseline_*`.
    """
    veh, cfg = vehicle_config(K, N)
    traj = qm.trajectories.get(TRAJECTORY)
    steps = {"peer": make_peer(veh, cfg), "quadmppi": quadmppi_step(veh, cfg)}
    ts, xs = state_sequence(warmup + iters, cfg.control_period, veh.mass)
    ms = {name: np.empty(iters) for name in steps}
    last = {}
    for name, step in steps.items():
        for i in range(warmup):
            step(float(ts[i]), xs[i], traj)
    for b0 in range(0, iters, block):
        for name, step in steps.items():
            # Untimed iterations first (on the block's first pair), at least one and for at
            # least LEAD_S: no timing includes waking this library's threads, nor the other
            # library's threads still spinning on the cores after its block (XLA's Eigen pool
            # stays runnable for milliseconds: benchmarks/peers/README.md).
            t_lead = time.perf_counter()
            step(float(ts[warmup + b0]), xs[warmup + b0], traj)
            while time.perf_counter() - t_lead < LEAD_S:
                step(float(ts[warmup + b0]), xs[warmup + b0], traj)
            for i in range(b0, min(b0 + block, iters)):
                t0 = time.perf_counter()
                u = step(float(ts[warmup + i]), xs[warmup + i], traj)
                ms[name][i] = (time.perf_counter() - t0) * 1e3
            last[name] = np.asarray(u, dtype=np.float64)
    lo, hi = _limits(veh)
    row = {"K": K, "N": N, "iters": iters, "warmup": warmup, "block": block, **_summary(ms["peer"])}
    row.update({f"baseline_{k}": v for k, v in _summary(ms["quadmppi"]).items()})
    for name, u in last.items():
        key = "last_u" if name == "peer" else "baseline_last_u"
        row[key] = u.tolist()
        row[key + "_ok"] = bool(np.all(np.isfinite(u)) and np.all(u >= lo - 1e-4) and np.all(u <= hi + 1e-4))
    return row


def quadmppi_step(veh, cfg):
    ctrl = qm.MPPIController(veh, cfg)  # compiles (or loads) and warms its kernels
    _, xs = state_sequence(1, cfg.control_period, veh.mass)
    ctrl.reset(xs[0], 0.0)

    def step(t, x, trajectory):
        return ctrl.step(t, x, trajectory).as_array()

    return step


# -- agreement with quadmppi's own model and cost ------------------------------------------
def random_cases(n: int, seed: int = 7):
    """n random (state, input) pairs in float64: any attitude, fast rates, inputs anywhere
    inside the limits (so some rotor thrusts saturate and eq. 12's clip is exercised)."""
    veh, cfg = vehicle_config(64, 15)
    prob = Problem.from_quadmppi(veh, cfg)
    rng = np.random.default_rng(seed)
    x = np.empty((n, 13))
    x[:, 0:3] = rng.uniform(-5, 5, (n, 3))
    q = rng.standard_normal((n, 4))
    x[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 7:10] = rng.normal(0, 3, (n, 3))
    x[:, 10:13] = rng.normal(0, 3, (n, 3))
    u = rng.uniform(prob.u_min, prob.u_max, (n, 4))
    return veh, cfg, x, u


def quadmppi_model(veh, cfg, x, u):
    """quadmppi's feasible_input + rk4_step on each row: ((x_next, f, tau, w_sent), how many
    rows had a rotor thrust clipped by eq. 12)."""
    from quadmppi.model.dynamics import feasible_input, rk4_step

    P = veh.as_array()
    xn, f, tau, sent = (np.empty_like(x), np.empty(len(x)), np.empty((len(x), 3)), np.empty((len(x), 3)))
    saturated = 0
    for i in range(len(x)):
        fe = feasible_input(P, x[i, 10], x[i, 11], x[i, 12], u[i, 0], u[i, 1], u[i, 2], u[i, 3], cfg.dt)
        f[i], tau[i], sent[i] = fe[0], fe[1:4], fe[4:7]
        saturated += any(T in (veh.t_min, veh.t_max) for T in fe[7:11])
        xn[i] = rk4_step(P, tuple(float(v) for v in x[i]), fe[0], fe[1], fe[2], fe[3], cfg.dt)
    return (xn, f, tau, sent), saturated


def quadmppi_nominal_cost(veh, cfg, x0, nominal, base, u_prev, ref) -> float:
    """The cost quadmppi's rollout kernel gives rollout 0 (the un-perturbed nominal)."""
    from quadmppi.mppi.cost import pack_cost
    from quadmppi.mppi.kernels import rollout_costs
    from quadmppi.mppi.noise import iteration_key
    from quadmppi.world.collision import empty_packed

    prob = Problem.from_quadmppi(veh, cfg)
    noise = np.zeros((1, cfg.N, 4))
    costs = np.zeros(1)
    known = {
        "P": veh.as_array(), "C": pack_cost(cfg), "S": empty_packed(0.25), "x0": x0, "nominal": nominal,
        "base": base, "u_prev": u_prev, "ref": ref, "std": np.sqrt(prob.sigma), "lo": prob.u_min,
        "hi": prob.u_max, "dt": cfg.dt, "key": iteration_key(0, 0), "noise": noise, "costs": costs,
        "means": nominal[None], "bounds": np.array([0, 1]), "maha": np.zeros((1, 1)),
        "lam": 0.0, "la": np.zeros(0), "delta": np.zeros((cfg.N, 4)),
    }
    try:  # the distance field and the moving obstacles, where the kernel takes them
        from quadmppi.world.field import empty_field
        from quadmppi.world.moving import empty_chords

        known["F"], known["Q"] = empty_field(), empty_chords()
    except ImportError:
        pass
    try:  # the noise table of the table-based generator, where the kernel takes one
        from quadmppi.mppi.noise import NORMALS

        known["Z"] = NORMALS
    except ImportError:
        pass
    # By name, so that the check follows the kernel's signature as quadmppi's own code does.
    names = list(inspect.signature(getattr(rollout_costs, "py_func", rollout_costs)).parameters)
    missing = [n for n in names if n not in known]
    if missing:
        raise RuntimeError(f"quadmppi.mppi.kernels.rollout_costs takes {missing}: update common.py")
    rollout_costs(*(known[n] for n in names))
    return float(costs[0])


def agreement(peer_model, peer_nominal_cost, n: int = 16) -> dict:
    """Compare a peer's float64 model with quadmppi's: max abs and relative differences.

    `peer_model(x (n,13), u (n,4)) -> (x_next, f, tau, w_sent)` as numpy;
    `peer_nominal_cost(x0, nominal, base, u_prev, ref) -> float`, the summed running cost.
    """
    veh, cfg, x, u = random_cases(n)
    ours, saturated = quadmppi_model(veh, cfg, x, u)
    theirs = peer_model(x, u)
    out = {"cases": n, "cases_with_a_saturated_rotor": int(saturated)}
    worst = 0.0
    for name, a, b in zip(("x_next", "thrust", "torque", "rates_sent"), ours, theirs):
        a, b = np.asarray(a), np.asarray(b)
        err = float(np.max(np.abs(a - b)))
        rel = float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1.0)))
        out[name] = {"max_abs": err, "max_rel": rel}
        worst = max(worst, rel)
    # Whole-rollout cost of one input sequence from a state near the circle.
    traj = qm.trajectories.get(TRAJECTORY)
    _, xs = state_sequence(1, cfg.control_period, veh.mass)
    ref, base = reference_window(traj, 0.0, cfg, veh.mass)
    rng = np.random.default_rng(3)
    prob = Problem.from_quadmppi(veh, cfg)
    nominal = np.clip(base + rng.normal(0.0, 1.0, base.shape) * np.sqrt(prob.sigma), prob.u_min, prob.u_max)
    u_prev = base[0] + 0.1
    c_ours = quadmppi_nominal_cost(veh, cfg, xs[0], nominal, base, u_prev, ref)
    c_theirs = float(peer_nominal_cost(xs[0], nominal, base, u_prev, ref))
    rel = abs(c_ours - c_theirs) / max(abs(c_ours), 1.0)
    out["rollout_cost"] = {"quadmppi": c_ours, "peer": c_theirs, "rel": rel}
    worst = max(worst, rel)
    out["max_rel"] = worst
    out["ok_1e-9"] = bool(worst < 1e-9)
    return out


def versions(*names: str) -> dict:
    from importlib.metadata import PackageNotFoundError, version
    import platform

    out = {"python": platform.python_version()}
    for n in ("quadmppi", "numpy", "numba", *names):
        try:
            out[n] = version(n)
        except PackageNotFoundError:
            out[n] = None
    return out
