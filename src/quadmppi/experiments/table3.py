"""Table III of the paper: MPPI, MPC and SE(3) on the four trajectories, beside the paper's numbers."""
from __future__ import annotations

import csv
import os
from pathlib import Path

from ..io import atomic_path
from .common import TABLE3_CONTROLLERS, make_controller


# Table III (simulation): error mean, std [m]; ‖v‖max [m/s], ‖a‖max [m/s²].
PAPER = {
    "eight": {"v_max": 8.853, "a_max": 7.571, "mppi": (0.633, 0.123), "mpc": (1.668, 0.396), "se3": (0.430, 0.132)},
    "slanted_circle": {"v_max": 5.652, "a_max": 5.289, "mppi": (0.412, 0.068), "mpc": (0.921, 0.163), "se3": (0.061, 0.054)},
    "line": {"v_max": 12.271, "a_max": 19.782, "mppi": (0.691, 0.310), "mpc": (1.704, 0.617), "se3": (0.500, 0.198)},
    "circle": {"v_max": 8.459, "a_max": 7.034, "mppi": (0.646, 0.127), "mpc": (1.591, 0.202), "se3": (0.114, 0.083)},
}


def run_table3(loops: int = 20, controllers=TABLE3_CONTROLLERS, trajectories=None, progress: bool = True, seed: int = 0,
               store=None, config=None):
    """Fly every controller on every trajectory; returns (rows, logs). config: MPPI's
    `MPPIConfig` (default: the tuned default), flown with `seed`.

    rows: [{"trajectory", "v_max", "a_max", "results": {ctrl: {"mean", "std", "max", "diverged"}}}]
    with v_max, a_max measured on our trajectory; logs: {(trajectory, controller): FlightLog}.
    Each run gets a controller of its own (built fresh: a run does not depend on which ran
    before it). store: a `checkpoint.RunStore` — each finished run is checkpointed there, and
    one it holds (resume) is loaded instead of flown.
    """
    import quadmppi as qm

    names = list(trajectories or qm.trajectories.NAMES)
    for n in names:
        qm.trajectories.get(n)  # a clear error before any flight
    controllers = list(controllers)

    def build(c):
        return make_controller(c, seed=seed, **({"config": config} if config is not None and c == "mppi" else {}))

    for c in controllers:
        build(c)  # a clear error (and MPPI's kernels compiled) before any flight
    if store is not None:
        store.begin(f"{n}--{c}" for n in names for c in controllers)
    rows, logs = [], {}
    for n in names:
        traj = qm.trajectories.get(n)
        row = {"trajectory": n, "v_max": traj.max_speed(), "a_max": traj.max_accel(), "results": {}}
        for c in controllers:
            key = f"{n}--{c}"
            if store is not None and store.done(key):
                log = store.get(key, log=True)[1]
            else:
                log = qm.sim.fly(build(c), traj, loops=loops, seed=seed,
                                 progress=f"{c:>4s} {n}" if progress else False)
                if store is not None:
                    store.put(key, {"trajectory": n, "controller": c}, log=log)
            m = log.metrics()
            row["results"][c] = {"mean": m["error_mean_m"], "std": m["error_std_m"], "max": m["error_max_m"],
                                 "diverged": m["diverged"], "iteration_ms_p99": m["iteration_ms"]["p99"]}
            logs[(n, c)] = log
        rows.append(row)
    return rows, logs


def format_table(rows) -> str:
    """Table III's layout: trajectory, ‖v‖max, ‖a‖max, error mean ± std per controller, paper beside."""
    ctrls = list(rows[0]["results"]) if rows else []
    head = f"{'trajectory':15s} {'|v|max':>7s} {'|a|max':>7s}"
    for c in ctrls:
        head += f" | {c.upper() + ' ours':>15s} {c.upper() + ' paper':>15s}"
    lines = [head, "-" * len(head)]
    for r in rows:
        p = PAPER.get(r["trajectory"], {})
        line = f"{r['trajectory']:15s} {r['v_max']:7.3f} {r['a_max']:7.3f}"
        for c in ctrls:
            res = r["results"][c]
            ours = f"{res['mean']:.3f} ± {res['std']:.3f}" + ("!" if res["diverged"] else "")
            paper = f"{p[c][0]:.3f} ± {p[c][1]:.3f}" if c in p else "—"
            line += f" | {ours:>15s} {paper:>15s}"
        lines.append(line)
    return "\n".join(lines)


def write_csv(rows, path: str | os.PathLike) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trajectory", "v_max", "a_max", "controller", "error_mean_m", "error_std_m", "error_max_m",
                    "paper_mean_m", "paper_std_m", "diverged"])
        for r in rows:
            p = PAPER.get(r["trajectory"], {})
            for c, res in r["results"].items():
                pm, ps = p.get(c, (float("nan"), float("nan")))
                w.writerow([r["trajectory"], f"{r['v_max']:.3f}", f"{r['a_max']:.3f}", c, f"{res['mean']:.4f}",
                            f"{res['std']:.4f}", f"{res['max']:.4f}", pm, ps, res["diverged"]])


def to_json(rows) -> dict:
    return {"rows": [{"trajectory": r["trajectory"], "v_max": r["v_max"], "a_max": r["a_max"],
                      "results": {c: {k: res[k] for k in ("mean", "std", "max")} for c, res in r["results"].items()}}
                     for r in rows]}


def write_figures(logs, out: Path) -> list[Path]:
    """Fig. 6: the flown paths of every controller over the reference, one figure per trajectory."""
    from ..plots import plot_path_3d

    paths = []
    for n in dict.fromkeys(k[0] for k in logs):
        runs = [logs[k] for k in logs if k[0] == n]
        p = out / f"fig6_{n}.png"
        plot_path_3d(runs, p, title=f"{n}: flown paths")
        paths.append(p)
    return paths
