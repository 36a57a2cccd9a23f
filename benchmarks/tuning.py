"""From Table II to the default: the tracking error of each step of the tuning.

    python benchmarks/tuning.py [--loops 3] [--out benchmarks/tuning.json]

Flies each configuration on the four trajectories (the nominal plant of `quadmppi.sim`, seed
0; the controller's model has the plant's drag, `VehicleParams.paper_sim()`) and prints the mean
position error per trajectory. Each row changes one thing from the row above it; the last row
is `MPPIConfig()`. (With no delay configured, delay compensation has nothing to do here.)
"""
from __future__ import annotations

import argparse
import platform

import quadmppi as qm
from quadmppi.io import write_json

STEPS = [
    ("Table II (MPPIConfig.paper())", {}),
    ("λ = 100 instead of 1e-4", {"lam": 100.0}),
    ("+ input cost relative to the reference input", {"input_cost": "reference"}),
    ("+ nominal extended with the reference input", {"tail": "reference"}),
    ("+ prediction step 0.05 s (horizon 0.75 s)", {"dt": 0.05}),
    ("+ c_p = 3200", {"c_p": 3200.0}),
    ("+ disturbance observer (= MPPIConfig())", {"disturbance_observer": True, "delay_compensation": True}),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", type=int, default=3)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    veh = qm.VehicleParams.paper_sim()
    cfg = qm.MPPIConfig.paper()
    rows = []
    names = qm.trajectories.NAMES
    print(f"{'configuration':48s} " + " ".join(f"{n:>15s}" for n in names))
    for label, change in STEPS:
        cfg = cfg.replace(**change)
        ctrl = qm.MPPIController(veh, cfg)
        errs = {}
        for n in names:
            errs[n] = qm.sim.fly(ctrl, qm.trajectories.get(n), loops=args.loops).metrics()["error_mean_m"]
        rows.append({"step": label, "errors_m": errs})
        print(f"{label:48s} " + " ".join(f"{errs[n]:15.3f}" for n in names), flush=True)
    assert cfg == qm.MPPIConfig(), "the last step must be the default configuration"
    if args.out:
        write_json(args.out, {"machine": platform.processor() or platform.machine(), "loops": args.loops, "rows": rows})


if __name__ == "__main__":
    main()
