"""Sweeps: every combination of a spec's controllers, MPPI configurations, trajectories, scenes,
faults and seeds (`spec.SweepSpec`), flown as independent runs on a local pool or Ray
(`backends`), one row each.

`expand(spec)` builds every `Run` here, before any flight (each with its MPPIConfig, plant and
scene objects: a worker needs no files); `fly_run(run)` is what a worker calls; `run_sweep`
flies them on a backend. A run's row (`ROW_FIELDS`) holds what identifies it and its metrics.
The rows of a sweep are in run order whatever the backend, and every column but the timing ones
(`TIMING_FIELDS`) is the same for the same spec on any backend and any number of workers.
"""
from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .spec import MPPI_CONTROLLERS, SweepSpec, _resolve, configs

FORMATS = ("csv", "parquet")

# a row: what the run is, then its metrics
KEY_FIELDS = ("run_id", "config", "controller", "trajectory", "scene", "fault", "seed", "loops")
METRIC_FIELDS = ("error_mean_m", "error_std_m", "error_max_m", "error_away_m", "diverged", "collisions",
                 "min_clearance_m", "thrust_scale_est", "thrust_scale_true")
TIMING_FIELDS = ("iteration_ms_p50", "iteration_ms_p99", "wall_s")  # these depend on the machine and its load
ROW_FIELDS = KEY_FIELDS + METRIC_FIELDS + TIMING_FIELDS


@dataclass(frozen=True)
class Run:
    """One run of a sweep, everything it needs with it (picklable: it travels to a worker)."""

    run_id: str
    config: str  # the Variant's name ("" for a controller that is not MPPI)
    controller: str
    trajectory: str
    scene: str
    fault: str
    seed: int
    loops: float
    mppi: object = None  # MPPIConfig, seed set (None for a controller that is not MPPI)
    plant: object = None  # PlantParams of the fault
    scene_obj: object = None  # the Scene (scene runs)

    def key(self) -> dict:
        return {k: getattr(self, k) for k in KEY_FIELDS}


def expand(spec: SweepSpec, folder: str | os.PathLike = ".", seeds=None, mppi: dict | None = None) -> list[Run]:
    """Every run of the spec, in order: configuration (MPPI's variants, then the other
    controllers), fault, trajectory or scene, seed. `seeds` replaces the spec's; `mppi`
    ({name: MPPIConfig}) its configurations (tune's trials). Every file is read and every name
    checked here, before any flight."""
    import quadmppi as qm
    from ..sim import faults as fl
    from ..world import load_scene
    from .obstacles import scene_trajectory

    folder = Path(folder)
    seeds = tuple(spec.seeds if seeds is None else seeds)
    mppi = configs(spec, folder) if mppi is None else mppi
    plants = []
    for f in spec.faults:
        name, plant = fl.resolve(f if f in fl.NAMES else str(_resolve(f, folder)))
        plants.append((name if f in fl.NAMES else f, plant))
    scenes = []
    for s in spec.scenes:
        sc = load_scene(s if not s.endswith(".toml") else str(_resolve(s, folder)))
        scene_trajectory(sc)  # names a trajectory that does not start in collision
        scenes.append((s, sc))
    cells = [(c, name, cfg) for c in spec.controllers if c in MPPI_CONTROLLERS for name, cfg in mppi.items()]
    cells += [(c, "", None) for c in spec.controllers if c not in MPPI_CONTROLLERS]
    runs = []
    for c, cname, cfg in cells:
        for fault, plant in plants:
            targets = [(t, "", None) for t in spec.trajectories] if not scenes else \
                [(sc.trajectory, s, sc) for s, sc in scenes]
            for traj, sname, sc in targets:
                qm.trajectories.get(traj)
                for seed in seeds:
                    label = f"{c}:{cname}" if cname else c
                    rid = "/".join([label, fault, sname or traj, f"s{seed}"])
                    runs.append(Run(rid, cname, c, traj, sname, fault, seed, spec.loops,
                                    mppi=None if cfg is None else cfg.replace(seed=seed), plant=plant, scene_obj=sc))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        raise ValueError("two runs of the spec have the same id (a fault file and a preset of the same name?)")
    return runs


def fly_run(run: Run) -> dict:
    """Fly one run; its row (ROW_FIELDS). Called in a worker."""
    import numpy as np

    import quadmppi as qm
    from . import common, faults as fx

    t0 = time.perf_counter()
    nan = float("nan")
    row = run.key()
    if run.scene_obj is not None:
        from .obstacles import run_scene

        r, log, _ = run_scene(run.scene_obj, run.loops, seed=run.seed, config=run.mppi)
        m = log.metrics()
        row.update(error_away_m=r.error_away_m, iteration_ms_p99=r.iteration_p99_ms)
        eta = (nan, nan)
    else:
        if run.controller in MPPI_CONTROLLERS:
            ctrl = fx.make_controller(run.controller, run.plant, seed=run.seed, config=run.mppi)
        else:
            ctrl = common.make_controller(run.controller)
        log = qm.sim.fly(ctrl, qm.trajectories.get(run.trajectory), loops=run.loops, seed=run.seed, plant=run.plant)
        m = log.metrics()
        true_eta, _ = fx.truth(log, ctrl.vehicle, run.plant)
        last = max(1, int(round(qm.trajectories.get(run.trajectory).period / log.control_period)))  # the last loop
        est = log.estimate[-last:, 3] if log.estimate is not None else np.full(0, nan)
        eta = (float(np.mean(est)) if len(est) and np.all(np.isfinite(est)) else nan,
               float(np.mean(true_eta[-last:])) if len(true_eta) else nan)
        row.update(error_away_m=nan, iteration_ms_p99=m["iteration_ms"]["p99"])
    row.update(error_mean_m=m["error_mean_m"], error_std_m=m["error_std_m"], error_max_m=m["error_max_m"],
               diverged=bool(m["diverged"]), collisions=int(m["collisions"]), min_clearance_m=m["min_clearance_m"],
               thrust_scale_est=eta[0], thrust_scale_true=eta[1], iteration_ms_p50=m["iteration_ms"]["p50"],
               wall_s=time.perf_counter() - t0)
    return {k: row[k] for k in ROW_FIELDS}


def warm_up(runs: list[Run]) -> None:
    """Fly a sliver of one run of each kind here, before the workers start, so that every kernel
    is in Numba's on-disk cache and every worker loads the same compiled code (a process that
    compiles a kernel and one that loads it may differ in the last bits: numba#10617)."""
    seen = set()
    for r in runs:
        kind = (r.controller, r.scene, r.fault if r.scene_obj is None else "")
        if kind in seen:
            continue
        seen.add(kind)
        fly_run(dataclasses.replace(r, loops=min(r.loops, 0.02)))


# ---------------------------------------------------------------------------------- rows


def _cell(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # exact: a row read back is the row written
    return str(v)


_INT = ("seed", "collisions")
_BOOL = ("diverged",)
_STR = ("run_id", "config", "controller", "trajectory", "scene", "fault")


def _typed(k: str, text: str):
    if k in _STR:
        return text
    if k in _INT:
        return int(text)
    if k in _BOOL:
        return text == "true"
    return float(text)


def write_rows(rows: list[dict], path: str | os.PathLike, fmt: str = "csv") -> None:
    """The rows, whole (temporary name, then rename), as CSV or Parquet (pyarrow)."""
    from ..io import atomic_path

    if fmt == "parquet":
        pa, pq = _arrow()
        table = pa.table({k: [r[k] for r in rows] for k in ROW_FIELDS})
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        return
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(ROW_FIELDS)
        for r in rows:
            w.writerow([_cell(r[k]) for k in ROW_FIELDS])


def read_rows(path: str | os.PathLike) -> list[dict]:
    """Rows written by `write_rows` (format by suffix); a ValueError naming the file if they aren't."""
    path = Path(path)
    if path.suffix == ".parquet":
        _, pq = _arrow()
        try:
            table = pq.read_table(path)
        except Exception as exc:  # noqa: BLE001 - pyarrow's errors are many
            raise ValueError(f"{path}: not a Parquet file of sweep rows ({exc})") from None
        cols = table.column_names
        rows = table.to_pylist()
    else:
        with open(path, newline="") as fh:
            reader = csv.reader(fh)
            cols = next(reader, [])
            rows = [dict(zip(cols, line)) for line in reader]
        try:
            rows = [{k: _typed(k, r[k]) for k in ROW_FIELDS} for r in rows]
        except (KeyError, ValueError) as exc:
            raise ValueError(f"{path}: not a file of sweep rows ({exc})") from None
    if tuple(cols) != ROW_FIELDS:
        raise ValueError(f"{path}: columns {cols[:4]}…: not the rows of this version of quadmppi's sweep")
    return rows


def _arrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ValueError("format = 'parquet': needs pyarrow (pip install pyarrow), or use csv") from None
    return pa, pq


# ------------------------------------------------------------------------------ the sweep


def sweep_key(spec: SweepSpec, folder: str | os.PathLike) -> str:
    """What the rows depend on: the spec, the content of the files it names, the package's source
    and the versions (`checkpoint.run_key`)."""
    from .checkpoint import run_key

    folder = Path(folder)
    files = [str(_resolve(f, folder)) for f in (*spec.faults, *spec.scenes, *(v.base for v in spec.config))
             if f.endswith(".toml")]
    return run_key("sweep", {"spec": spec.replace(tune=None).to_toml(), "files": files})


def run_sweep(runs: list[Run], backend, done: dict | None = None, on_row: Callable[[dict], None] | None = None,
              progress: bool = False, desc: str = "sweep") -> list[dict]:
    """Fly the runs on `backend` (entered, `backends.backend`), those in `done` ({run_id: row})
    excepted; returns every row in run order. `on_row(row)` after each finished run (the rows
    file is rewritten there). A run that raises stops the sweep with a ValueError naming it."""
    from .backends import RunFailed

    done = dict(done or {})
    todo = [r for r in runs if r.run_id not in done]
    bar = None
    if progress and todo:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=len(todo), file=sys.stderr, unit="run", desc=desc, disable=None)
    try:
        for i, result in backend.map(fly_run, todo):
            if isinstance(result, RunFailed):
                raise ValueError(f"run {todo[i].run_id}: {result.text}")
            done[todo[i].run_id] = result
            if on_row is not None:
                on_row(result)
            if bar is not None:
                bar.set_postfix_str(todo[i].run_id)
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return [done[r.run_id] for r in runs]


# ------------------------------------------------------------------------------ summaries


def configuration(row: dict) -> str:
    """The configuration a row flew: `mppi:<config>` or the controller's name."""
    return f"{row['controller']}:{row['config']}" if row["config"] else row["controller"]


def factors(rows: list[dict]) -> list[str]:
    """The factors that vary over the rows, of trajectory, scene and fault."""
    return [f for f in ("trajectory", "scene", "fault") if len({r[f] for r in rows}) > 1 or
            (f == "trajectory" and not any(r["scene"] for r in rows)) or (f == "scene" and any(r["scene"] for r in rows))]


def _stats(vals: list[float]) -> tuple[float, float]:
    import numpy as np

    a = np.asarray(vals, dtype=float)
    return (float(np.mean(a)), float(np.std(a))) if len(a) else (math.nan, math.nan)


def summary(rows: list[dict]) -> list[dict]:
    """Per (configuration, factor, level): runs, mean ± std of the runs' mean error, the worst
    run's mean error and the largest error of any, divergences and collisions; and per
    configuration over everything (factor "all")."""
    groups: dict = {}
    for r in rows:
        c = configuration(r)
        groups.setdefault((c, "all", "all"), []).append(r)
        for f in factors(rows):
            groups.setdefault((c, f, r[f]), []).append(r)
    out = []
    for (c, f, level), rs in groups.items():
        mean, std = _stats([r["error_mean_m"] for r in rs])
        out.append({"configuration": c, "factor": f, "level": level, "runs": len(rs), "mean_m": mean, "std_m": std,
                    "worst_mean_m": max(r["error_mean_m"] for r in rs), "max_m": max(r["error_max_m"] for r in rs),
                    "diverged": sum(r["diverged"] for r in rs), "collisions": sum(r["collisions"] for r in rs)})
    order = {c: i for i, c in enumerate(dict.fromkeys(configuration(r) for r in rows))}
    return sorted(out, key=lambda s: (s["factor"] != "all", s["factor"], order[s["configuration"]]))


def format_summary(rows: list[dict]) -> str:
    """`summary` as a text table."""
    head = f"{'configuration':28s} {'factor':10s} {'level':16s} {'runs':>5s} {'mean ± std [m]':>17s} " \
           f"{'worst mean':>10s} {'max':>7s} {'div':>4s} {'coll':>5s}"
    lines = [head, "-" * len(head)]
    for s in summary(rows):
        lines.append(f"{s['configuration'][:28]:28s} {s['factor']:10s} {str(s['level'])[:16]:16s} {s['runs']:5d} "
                     f"{s['mean_m']:8.4f} ± {s['std_m']:6.4f} {s['worst_mean_m']:10.4f} {s['max_m']:7.3f} "
                     f"{s['diverged']:4d} {s['collisions']:5d}")
    return "\n".join(lines)


def markdown_table(rows: list[dict], factor: str | None = None, digits: int = 3) -> str:
    """Mean error [m] (over seeds) per configuration (rows) and level of `factor` (columns; default
    the first that varies), as a Markdown table: the README's tuning table."""
    factor = factor or factors(rows)[0]
    confs = list(dict.fromkeys(configuration(r) for r in rows))
    levels = list(dict.fromkeys(r[factor] for r in rows))
    lines = ["| configuration | " + " | ".join(levels) + " |", "|---" * (len(levels) + 1) + "|"]
    for c in confs:
        cells = []
        for lv in levels:
            vals = [r["error_mean_m"] for r in rows if configuration(r) == c and r[factor] == lv]
            cells.append(f"{_stats(vals)[0]:.{digits}f}" if vals else "—")
        label = c.split(":", 1)[1] if c.startswith("mppi:") else c
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
