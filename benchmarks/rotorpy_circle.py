"""quadmppi's MPPI and RotorPy's own SE3Control on the same RotorPy run, aerodynamics on.

    python benchmarks/rotorpy_circle.py [--vehicle hummingbird crazyflie] [--trajectory rotorpy-circle]
                                        [--t-final 10] [--K 896] [--out FILE.json]

Needs RotorPy (``pip install .[rotorpy]``). For each vehicle (RotorPy's parameter dicts) and
trajectory, flies RotorPy's simulator (``Environment``, 100 Hz, ``aero=True``, true state,
no wind) from the same initial state on the reference with:

- ``mppi``: `MPPIRotorPyController` (``suggested_config``, K rollouts) in ``cmd_ctbr``;
- ``se3``: RotorPy's ``SE3Control`` in ``cmd_motor_speeds`` (RotorPy's default abstraction);
- ``se3-ctbr``: the same controller in ``cmd_ctbr`` (RotorPy's rate loop, as MPPI uses).

Trajectories: ``rotorpy-circle`` is ``ThreeDCircularTraj()`` with RotorPy's defaults (centre 0,
radius 1 m on every axis, 0.2 Hz: a tilted ellipse, ≤ 1.6 m/s); ``fast-circle`` a horizontal
circle of radius 1.5 m at 0.5 Hz (4.7 m/s, 14.8 m/s²) at z = 1 m; ``quadmppi-circle`` quadmppi's
own ``circle`` (r ≈ 10.2 m, 8.5 m/s) through `FlatOutputs`. Prints the mean and max position
error per controller and writes them, with the settings, to ``--out`` (whole: temporary name,
then rename).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

try:
    import rotorpy  # noqa: F401
except ImportError:  # pragma: no cover - the message is the point
    sys.exit("benchmarks/rotorpy_circle.py needs RotorPy: pip install '.[rotorpy]'")

from importlib.metadata import version

from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.environments import Environment
from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
from rotorpy.vehicles.multirotor import Multirotor

import quadmppi as qm
from quadmppi.experiments.timing import cpu_name
from quadmppi.integrations.rotorpy import FlatOutputs, MPPIRotorPyController, initial_state, suggested_config
from quadmppi.io import write_json

TRAJECTORIES = {
    "rotorpy-circle": lambda: ThreeDCircularTraj(),
    "fast-circle": lambda: ThreeDCircularTraj(center=np.array([0.0, 0.0, 1.0]), radius=np.array([1.5, 1.5, 0.0]),
                                              freq=np.array([0.5, 0.5, 0.0])),
    "quadmppi-circle": lambda: FlatOutputs(qm.trajectories.get("circle")),
}


def vehicle(name: str) -> dict:
    if name == "hummingbird":
        from rotorpy.vehicles.hummingbird_params import quad_params
    elif name == "crazyflie":
        from rotorpy.vehicles.crazyflie_params import quad_params
    else:
        raise ValueError(f"vehicle = {name!r}: expected hummingbird or crazyflie")
    return quad_params


def fly(quad_params: dict, controller, traj, abstraction: str, t_final: float) -> dict:
    veh = Multirotor(quad_params, initial_state=initial_state(traj, quad_params), control_abstraction=abstraction,
                     aero=True)
    wall = time.perf_counter()
    res = Environment(vehicle=veh, controller=controller, trajectory=traj, sim_rate=100).run(t_final=t_final,
                                                                                           terminate=False)
    wall = time.perf_counter() - wall
    err = np.linalg.norm(res["state"]["x"] - res["flat"]["x"], axis=1)
    finite = bool(np.all(np.isfinite(err)))
    return {"abstraction": abstraction, "exit": res["exit"].name, "sim_time_s": float(res["time"][-1]),
            "error_mean_m": float(np.nanmean(err)) if finite else float("nan"),
            "error_max_m": float(np.nanmax(err)) if finite else float("nan"), "wall_s": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", nargs="+", default=["hummingbird"], choices=["hummingbird", "crazyflie"])
    ap.add_argument("--trajectory", nargs="+", default=["rotorpy-circle"], choices=list(TRAJECTORIES))
    ap.add_argument("--t-final", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--K", type=int, default=qm.MPPIConfig().K, help="MPPI rollouts")
    ap.add_argument("--out", default=None, help="JSON file for the results")
    args = ap.parse_args()
    print(f"RotorPy {version('rotorpy')}, aero on, 100 Hz, {args.t_final:g} s per run, MPPI K = {args.K}; "
          f"position error [m]")
    print(f"{'vehicle':12s} {'trajectory':16s} {'controller':10s} {'abstraction':17s} {'mean':>8s} {'max':>8s}  exit")
    rows = []
    for vname in args.vehicle:
        qp = vehicle(vname)
        cfg = suggested_config(qp).replace(K=args.K)
        for tname in args.trajectory:
            runs = {}
            traj = TRAJECTORIES[tname]()
            runs["mppi"] = fly(qp, MPPIRotorPyController(qp, traj, cfg), traj, "cmd_ctbr", args.t_final)
            runs["se3"] = fly(qp, SE3Control(qp), traj, "cmd_motor_speeds", args.t_final)
            runs["se3-ctbr"] = fly(qp, SE3Control(qp), traj, "cmd_ctbr", args.t_final)
            for cname, r in runs.items():
                print(f"{vname:12s} {tname:16s} {cname:10s} {r['abstraction']:17s} {r['error_mean_m']:8.4f} "
                      f"{r['error_max_m']:8.4f}  {r['exit']}", flush=True)
            rows.append({"vehicle": vname, "trajectory": tname, "runs": runs})
    if args.out:
        write_json(args.out, {"rotorpy": version("rotorpy"), "quadmppi": qm.__version__, "aero": True,
                              "sim_rate_hz": 100, "t_final_s": args.t_final, "K": args.K,
                              "machine": cpu_name(), "rows": rows})
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
