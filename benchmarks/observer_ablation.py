"""What each part of the disturbance observer buys: MPPI's tracking error under faults with one
part (or one tuning) changed at a time.

    python benchmarks/observer_ablation.py [--loops 3] [--faults none estimator all ...] [--out FILE.json]

Flies `MPPIConfig()` (told the plant's command delay and estimate latency, as the fault suite
does) with each variant of `ObserverParams` on the four trajectories, seed 0, and prints the
mean position error per (fault, trajectory). Rows: the default; no drag estimate (κ); no
torque estimate (b); the force random walk halved and doubled; the velocity noise doubled;
observer and delay compensation off (`mppi-plain`).
"""
from __future__ import annotations

import argparse

import quadmppi as qm
from quadmppi.experiments.timing import cpu_name
from quadmppi.io import write_json
from quadmppi.mppi.observer import ObserverParams
from quadmppi.sim import faults

VARIANTS = [
    ("default", {}),
    ("no drag estimate (κ)", {"observer": {"drag_walk": 0.0}}),
    ("no torque estimate (δ)", {"observer": {"rate_offset_walk": 0.0}}),
    ("force walk 0.5 m/s²/√s", {"observer": {"force_walk": 0.5}}),
    ("force walk 2 m/s²/√s", {"observer": {"force_walk": 2.0}}),
    ("velocity noise 0.1 m/s", {"observer": {"velocity_noise": 0.1}}),
    ("observer and delay compensation off", {"config": {"disturbance_observer": False, "delay_compensation": False}}),
]
FAULTS = ("none", "rotor1-70", "wind", "dryden-moderate", "estimator", "all")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", type=int, default=3)
    ap.add_argument("--faults", nargs="+", default=list(FAULTS))
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    veh = qm.VehicleParams.paper_sim()
    trajs = qm.trajectories.NAMES
    plants = {f: faults.get(f) for f in args.faults}
    print(f"MPPI error mean [m] per trajectory ({', '.join(trajs)}), {args.loops} loops, seed 0, {cpu_name()}")
    print(f"{'variant':38s} " + " ".join(f"{f:>30s}" for f in args.faults))
    rows = []
    for label, change in VARIANTS:
        errs = {}
        for f, p in plants.items():
            cfg = qm.MPPIConfig(observer=ObserverParams(**change.get("observer", {})), command_delay=p.command_delay,
                                estimate_delay=p.estimator.latency).replace(**change.get("config", {}))
            ctrl = qm.MPPIController(veh, cfg)
            errs[f] = {t: qm.sim.fly(ctrl, qm.trajectories.get(t), loops=args.loops, plant=p).metrics()["error_mean_m"]
                       for t in trajs}
        rows.append({"variant": label, "errors_m": errs})
        print(f"{label:38s} " + " ".join(f"{' / '.join(f'{errs[f][t]:.3f}' for t in trajs):>30s}" for f in args.faults),
              flush=True)
    if args.out:
        write_json(args.out, {"machine": cpu_name(), "loops": args.loops, "trajectories": list(trajs), "rows": rows})


if __name__ == "__main__":
    main()
