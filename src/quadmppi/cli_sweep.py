"""The `quadmppi sweep` and `quadmppi tune` commands (parsers in `cli.build_parser`)."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .interrupt import hold


def add_backend_options(p) -> None:
    from .cli import _positive_int

    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run on Ray: the cluster at ADDRESS, else a running one (ray start --head), else a local "
                        "instance started here (pip install 'quadmppi[ray]')")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="runs in parallel (default: one per core; with --ray, the cluster's CPUs)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _backend(args):
    from .experiments.backends import backend

    if args.ray is None:
        return backend("local", workers=args.workers)
    return backend("ray", workers=args.workers, address=args.ray or None)


def _note(text: str) -> None:
    sys.stderr.write(f"quadmppi: note: {text}\n")


def _rows_path(out: Path, fmt: str) -> Path:
    return out / f"runs.{fmt}"


def _provenance(spec, key: str, backend_name: str, workers: int, **extra) -> dict:
    from .provenance import run_record

    return run_record(None, spec=spec.to_toml(), sweep_key=key, backend=backend_name, workers=workers, **extra)


def cmd_sweep(args) -> int:
    from .experiments import sweep as sw
    from .io import write_json, write_text

    spec = sw.SweepSpec.named(args.spec)
    if spec.tune is not None:
        _note(f"{args.spec}: its [tune] table is for `quadmppi tune`; the sweep flies the spec's configs as they are")
    folder = Path(args.spec).resolve().parent
    runs = sw.expand(spec, folder)  # every name and file checked before a flight
    out = args.out if args.out is not None else Path("out") / "sweep" / spec.name
    rows_file = _rows_path(out, args.format)
    key = sw.sweep_key(spec, folder)
    done = {}
    if args.resume:
        done = _resumable(out, rows_file, key, runs)
    elif rows_file.exists():
        _note(f"replacing the rows in {rows_file} (--resume keeps them and flies only the missing runs)")
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "sweep.json", {"key": key, "complete": False, "spec_file": str(args.spec),
                                    "runs": len(runs)})
    finished = dict(done)
    last = [0.0]

    def on_row(row: dict) -> None:  # the rows file, rewritten whole, at most twice a second
        finished[row["run_id"]] = row
        now = time.monotonic()
        if now - last[0] > 0.5:
            sw.write_rows([finished[r.run_id] for r in runs if r.run_id in finished], rows_file, args.format)
            last[0] = now

    t0 = time.perf_counter()
    todo = [r for r in runs if r.run_id not in done]
    print(f"sweep {spec.name}: {len(runs)} runs ({len(todo)} to fly), "
          f"{'Ray' if args.ray is not None else 'local pool'}", flush=True)
    if todo:
        sw.warm_up(todo)
    try:
        with _backend(args) as b:
            workers = b.workers
            rows = sw.run_sweep(runs, b, done=done, on_row=on_row, progress=not args.no_progress, desc=spec.name)
    except BaseException:  # an interrupt or a failed run: the rows finished so far stay on disk for --resume
        if len(finished) > len(done):  # (whole: a second Ctrl-C now leaves the last rows file written)
            sw.write_rows([finished[r.run_id] for r in runs if r.run_id in finished], rows_file, args.format)
        raise
    wall = time.perf_counter() - t0
    hold()  # the results are written whole, all of them
    sw.write_rows(rows, rows_file, args.format)
    text = sw.format_summary(rows)
    print(text)
    md = [f"# Sweep {spec.name}", "", spec.description, "", "Mean position error [m] over the seeds.", ""]
    for f in sw.factors(rows):
        md += [f"## per {f}", "", sw.markdown_table(rows, f), ""]
    md += ["## summary", "", "```", text, "```", ""]
    write_text(out / "summary.txt", text + "\n")
    write_text(out / "summary.md", "\n".join(md))
    from .plots import plot_sweep

    figs = [plot_sweep(rows, f, out / f"box_{f}.png") for f in sw.factors(rows)]
    diverged = [r["run_id"] for r in rows if r["diverged"]]
    print(f"diverged: {', '.join(diverged) if diverged else 'none'} (of {len(rows)} runs); "
          f"wall time {wall:.1f} s on {workers} worker{'s' if workers != 1 else ''} "
          f"({len(todo)} flown, {len(runs) - len(todo)} resumed)")
    write_json(out / "sweep.json", {"key": key, "complete": True, "spec_file": str(args.spec), "runs": len(runs),
                                    "flown": len(todo), "wall_time_s": wall,
                                    "provenance": _provenance(spec, key, "ray" if args.ray is not None else "local",
                                                              workers)})
    print(f"wrote {rows_file}, {out}/summary.md and {', '.join(p.name for p in figs)}")
    return 1 if diverged or any(r["collisions"] for r in rows) else 0


def _resumable(out: Path, rows_file: Path, key: str, runs) -> dict:
    """{run_id: row} of the finished runs in `out` that belong to this sweep; a ValueError when
    `out` holds another sweep's rows."""
    from .experiments import sweep as sw

    meta = out / "sweep.json"
    if not meta.is_file() or not rows_file.is_file():
        _note(f"nothing to resume in {out}: flying all {len(runs)} runs")
        return {}
    try:
        old = json.loads(meta.read_text()).get("key")
    except (OSError, ValueError):
        old = None
    if old != key:
        raise ValueError(f"--resume: {out} holds the runs of another spec, other files or other code "
                         f"(key {old} ≠ {key}); use another --out or drop --resume")
    ids = {r.run_id for r in runs}
    done = {r["run_id"]: r for r in sw.read_rows(rows_file) if r["run_id"] in ids}
    _note(f"resuming: {len(done)} of {len(runs)} runs already done")
    return done


def cmd_tune(args) -> int:
    from .experiments import sweep as sw
    from .experiments import tune as tn
    from .io import write_json, write_text

    spec = sw.SweepSpec.named(args.spec)
    if spec.tune is None:
        raise ValueError(f"{args.spec}: has no [tune] table (what to search: [[tune.param]])")
    if args.trials is not None:
        spec = spec.replace(tune=spec.tune.replace(trials=args.trials))
    folder = Path(args.spec).resolve().parent
    out = args.out if args.out is not None else Path("out") / "tune" / spec.name
    t0 = time.perf_counter()
    with _backend(args) as b:
        result = tn.tune(spec, b, folder, progress=not args.no_progress)
        workers = b.workers
    wall = time.perf_counter() - t0
    hold()
    out.mkdir(parents=True, exist_ok=True)
    text = tn.format_report(result)
    print(text)
    best = result["best_config"]
    best.save(out / "best.toml")
    write_text(out / "report.md", text + "\n")
    write_json(out / "report.json", {**tn.to_json(result), "wall_time_s": wall, "workers": workers,
                                     "provenance": _provenance(spec, "", "ray" if args.ray is not None else "local",
                                                               workers)})
    sw.write_rows(result["rows"], out / "runs.csv")
    from .plots import plot_tune_history, plot_tune_importance

    plot_tune_history(result, out / "history.png")
    plot_tune_importance(result, out / "importance.png")
    print(f"wall time {wall:.1f} s on {workers} worker{'s' if workers != 1 else ''}; wrote {out}/best.toml, "
          "report.md, report.json, runs.csv, history.png, importance.png")
    return 0
