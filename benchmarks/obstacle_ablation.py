"""What each part of obstacle flight buys: the obstacle configuration with one part switched at a time.

    python benchmarks/obstacle_ablation.py [--loops 10] [--scenes pillar slanted_circle_pillars line_walls]
                                           [--out FILE.json]

Rows: the obstacle configuration (`experiments.obstacles.obstacle_config`); without guide
samples; without the global guide; the tracking cost on every detour of the global guide
(track_deviation = 0, not only the dead ends'); without the graded clearance cost; with adaptive λ
switched (on if the configuration has it off, and the reverse); the paper's form (eq. 22
alone: no guides, no global guide, no graded cost, fixed λ). Per scene: collisions, error
away from obstacles [m], longest stretch > 1 m behind [s] and iteration p99 [ms], seed 0.
"""
from __future__ import annotations

import argparse

from quadmppi.experiments import obstacles as ob
from quadmppi.experiments.timing import cpu_name
from quadmppi.io import write_json

SCENES = ("pillar", "slanted_circle_pillars", "line_walls")


def variants(cfg):
    flip = not cfg.adaptive_lambda
    return [
        ("obstacle configuration", {}),
        ("no guide samples", {"guides": ()}),
        ("no global guide", {"global_guide": False}),
        ("tracks every detour", {"track_deviation": 0.0}),
        ("no graded cost", {"c_clear": 0.0}),
        (f"adaptive λ {'on' if flip else 'off'}", {"adaptive_lambda": flip}),
        ("eq. 22 alone", {"guides": (), "global_guide": False, "c_clear": 0.0, "adaptive_lambda": False}),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", type=float, default=10)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    base = ob.obstacle_config()
    print(f"obstacle ablation, {args.loops:g} loops per scene, seed 0, {cpu_name()}")
    print("per scene: collisions / error away [m] / longest lag > 1 m [s] / iteration p99 [ms]")
    print(f"{'variant':24s} " + " ".join(f"{s:>34s}" for s in args.scenes), flush=True)
    rows = []
    for label, change in variants(base):
        cfg = base.replace(**change)
        cells, runs = [], {}
        for name in args.scenes:
            loops = args.loops
            run, _, _ = ob.run_scene(name, loops, config=cfg)
            runs[name] = run.as_dict()
            cells.append(f"{run.collisions:3d} / {run.error_away_m:5.3f} / {run.longest_lag_s:4.2f} / "
                         f"{run.iteration_p99_ms:5.2f}")
        print(f"{label:24s} " + " ".join(f"{c:>34s}" for c in cells), flush=True)
        rows.append({"variant": label, "change": {k: list(v) if isinstance(v, tuple) else v for k, v in change.items()},
                     "runs": runs})
    if args.out:
        write_json(args.out, {"cpu": cpu_name(), "loops": args.loops, "rows": rows})


if __name__ == "__main__":
    main()
