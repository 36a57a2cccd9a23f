"""The `quadmppi` command."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .experiments.common import CONTROLLERS, TABLE3_CONTROLLERS
from .experiments.faults import CONTROLLERS as _FAULT_CONTROLLERS
from .interrupt import Terminated, hold, holding, sigterm_raises
from .sim.faults import NAMES as _FAULT_NAMES
from .sim.flight import DIVERGENCE_DISTANCE

CONFIGS = ("default", "paper")
MAX_CPU_LOAD = 64  # --cpu-load: busy processes at most (each one spins a core)
TRAJECTORIES = ("eight", "slanted_circle", "line", "circle")


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exit status 2."""

    def error(self, message: str):  # noqa: D401
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _int_at_least(lo: int, hi: int | None = None):
    """An argparse type: an integer >= lo (and <= hi)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"{v} must be >= {lo}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"{v} must be <= {hi}")
        return v

    return parse


def _config_name(text: str) -> str:
    """An argparse type: a built-in MPPI configuration's name or the path of a TOML file."""
    if text in CONFIGS or text.endswith(".toml") or Path(text).is_file():
        return text
    raise argparse.ArgumentTypeError(f"{text!r}: expected {', '.join(CONFIGS)} or an MPPIConfig TOML file")


def _mppi_config(args):
    """The MPPIConfig of `--config FILE` (None for a built-in name); `--seed`, when not given,
    becomes the file's seed (else 0), so that a file's seed is never dropped in silence."""
    from .mppi import MPPIConfig

    name = getattr(args, "config", None)
    cfg = MPPIConfig.load(name) if name is not None and name not in CONFIGS else None
    if getattr(args, "seed", 0) is None:
        args.seed = cfg.seed if cfg is not None else 0
    return cfg


_positive_int = _int_at_least(1)
_nonneg_int = _int_at_least(0)


def build_parser() -> argparse.ArgumentParser:
    from .provenance import version

    p = _Parser(prog="quadmppi", description="MPPI control of agile quadrotors (Minařík et al., IROS 2024).")
    p.add_argument("--version", action="version", version=f"quadmppi {version()}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    f = sub.add_parser("fly", help="fly one controller along a trajectory on the simulated plant")
    f.add_argument("trajectory", help="built-in name (eight, slanted_circle, line, circle) or a waypoint CSV")
    f.add_argument("--controller", default="mppi", choices=CONTROLLERS,
                   help="controller (default mppi; se3 has MRS's integrators, se3-plain not)")
    f.add_argument("--config", default=None, type=_config_name, metavar="NAME|FILE", help="MPPI configuration: default (tuned; with --scene: the obstacle one, K = 8192 and a 1.5 s horizon), paper (Table II) or an MPPIConfig TOML file (docs/decisions.md); MPPI only")
    f.add_argument("--loops", type=_positive_int, default=None,
                   help="loops of the trajectory (default 3; a waypoint CSV: 1 pass, more only for a closed path)")
    f.add_argument("--speed", type=float, default=None, metavar="M/S",
                   help="a waypoint CSV without times: the speed its times are allocated for (default 2 m/s)")
    f.add_argument("--accel", type=float, default=None, metavar="M/S2",
                   help="a waypoint CSV without times: the acceleration limit of the allocation (default 3 m/s²)")
    f.add_argument("--deadline", type=float, default=None, metavar="MS",
                   help="MPPI's time budget per step: a later step flies the previous nominal advanced in time "
                        "(counted; its result is the next plan); default none, 9.5 ms with --cpu-load")
    f.add_argument("--cpu-load", type=_int_at_least(0, MAX_CPU_LOAD), default=0, metavar="N",
                   help="run N busy processes beside the loop, to see the controller under load")
    f.add_argument("--strict", action="store_true",
                   help="refuse a reference the vehicle cannot fly (thrust or rate limits) instead of warning")
    f.add_argument("--K", type=_positive_int, default=None, help="rollouts (default: the config's); MPPI only")
    f.add_argument("--N", type=_positive_int, default=None, help="prediction steps (default: the config's); MPPI only")
    f.add_argument("--seed", type=_nonneg_int, default=None, help="seed of the controller's noise (default: the --config file's, else 0)")
    f.add_argument("--out", type=Path, default=None, help="directory for plots and the log (npz)")
    f.add_argument("--json", type=Path, default=None, help="write the metrics as JSON here")
    f.add_argument("--csv", type=Path, default=None, help="write the log's per-period arrays as CSV here")
    f.add_argument("--scene", default=None, help="obstacles: a built-in scene name or a scene TOML file")
    f.add_argument("--fault", default=None, metavar="NAME|FILE",
                   help="fly a plant the model gets wrong: a preset (" + ", ".join(_FAULT_NAMES) + ") or a fault TOML file")
    f.add_argument("--no-progress", action="store_true", help="no progress bar")

    o = sub.add_parser("obstacles", help="Sec. IV-D and beyond: MPPI through every built-in obstacle scene")
    o.add_argument("--loops", type=_positive_int, default=30, help="loops per scene (default 30)")
    o.add_argument("--scene", nargs="+", default=None, help="built-in names or TOML files (default every built-in scene)")
    o.add_argument("--config", default="default", type=_config_name, metavar="NAME|FILE",
                   help="MPPI configuration: default (the obstacle one: K = 8192, 1.5 s horizon), paper (Table II) or an "
                        "MPPIConfig TOML file")
    o.add_argument("--seed", type=_nonneg_int, default=None, help="seed of the controller's noise (default: the --config file's, else 0)")
    o.add_argument("--out", type=Path, default=None, help="directory for the pictures")
    o.add_argument("--json", type=Path, default=None, help="write the runs as JSON here")
    o.add_argument("--no-progress", action="store_true", help="no progress bars")
    o.add_argument("--resume", action="store_true", help="skip the runs that an interrupted run of this same "
                   "command finished (checkpoints in $XDG_CACHE_HOME/quadmppi/runs)")

    tm = sub.add_parser("timing", help="Fig. 3: time of one MPPI iteration against K and N")
    tm.add_argument("--K", type=_positive_int, nargs="+", default=None, help="rollouts (default 128 … 16384)")
    tm.add_argument("--N", type=_positive_int, nargs="+", default=None, help="prediction steps (default 5 10 15 20 30)")
    tm.add_argument("--iterations", type=_positive_int, default=200, help="timed iterations per point (default 200)")
    tm.add_argument("--backend", default="cpu", choices=("cpu", "cuda"))
    tm.add_argument("--threads", type=_positive_int, default=None, help="Numba threads (default: all cores)")
    tm.add_argument("--precision", default=None, choices=("float32", "float64"),
                    help="the CPU rollout kernel's floats (default: MPPIConfig's, float32; CUDA runs float64)")
    tm.add_argument("--paced", action="store_true",
                    help="start each iteration on the 100 Hz control period, idle in between, as a real-time "
                    "loop does (default: back to back, the controller's own speed)")
    tm.add_argument("--out", type=Path, default=None, help="directory for the Fig. 3 plot")
    tm.add_argument("--json", type=Path, default=None, help="write the results as JSON here")
    tm.add_argument("--no-progress", action="store_true", help="no progress bar")

    fa = sub.add_parser("faults", help="fly every (fault × trajectory × controller) on a plant the model gets wrong")
    fa.add_argument("--loops", type=_positive_int, default=3, help="loops per run (default 3)")
    fa.add_argument("--faults", nargs="+", default=None, metavar="NAME",
                    help="presets (default all: " + ", ".join(_FAULT_NAMES) + ") or fault TOML files")
    fa.add_argument("--controllers", type=_names(_FAULT_CONTROLLERS), default=["mppi", "se3"],
                    help="comma-separated, of " + ",".join(_FAULT_CONTROLLERS) + " (default mppi,se3)")
    fa.add_argument("--trajectories", type=_names(TRAJECTORIES), default=list(TRAJECTORIES), help="comma-separated (default all four)")
    fa.add_argument("--config", default="default", type=_config_name, metavar="NAME|FILE", help="MPPI configuration: default (tuned), paper (Table II) or an MPPIConfig TOML file")
    fa.add_argument("--seed", type=_nonneg_int, default=None, help="seed of the controller's noise (default: the --config file's, else 0)")
    fa.add_argument("--out", type=Path, default=None, help="directory for the figure (faults.png) and faults.csv")
    fa.add_argument("--json", type=Path, default=None, help="write the runs as JSON here")
    fa.add_argument("--no-progress", action="store_true", help="no progress bar")
    fa.add_argument("--resume", action="store_true", help="skip the runs that an interrupted run of this same "
                    "command finished (checkpoints in $XDG_CACHE_HOME/quadmppi/runs)")

    si = sub.add_parser("sitl", help="the simulated vehicle as a PX4-like MAVLink endpoint over UDP")
    si.add_argument("--at", type=_triple, default=(0.0, 0.0, 0.0), metavar="X,Y,Z",
                    help="the pad the vehicle boots on, ENU [m] (default 0,0,0; the ground is at its height)")
    si.add_argument("--yaw", type=float, default=0.0, help="heading at boot, ENU [deg] (default 0: facing east)")
    si.add_argument("--vehicle", type=Path, default=None, metavar="FILE",
                    help="the simulated vehicle and its motor curve: a vehicle TOML file (the bridge's format)")
    si.add_argument("--fault", default=None, metavar="NAME|FILE",
                    help="what the real flight adds: a preset (" + ", ".join(_FAULT_NAMES) + ") or a fault TOML file")
    si.add_argument("--lockstep", action="store_true",
                    help="advance one control period per setpoint received (for tests and slow machines)")
    si.add_argument("--rate", type=float, default=100.0, help="telemetry rate [Hz] (default 100; the bridge asks "
                                                               "for ODOMETRY at 250)")
    si.add_argument("--offboard", type=_host_port, default=("127.0.0.1", 14540), metavar="HOST:PORT",
                    help="where offboard programs listen (default 127.0.0.1:14540)")
    si.add_argument("--gcs", type=_host_port, default=("127.0.0.1", 14550), metavar="HOST:PORT",
                    help="where ground stations listen (default 127.0.0.1:14550)")
    si.add_argument("--ports", type=_port_pair, default=(14580, 18570), metavar="OFFBOARD,GCS",
                    help="local UDP ports the vehicle sends from and listens on (default 14580,18570)")
    si.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    si.add_argument("--seed", type=_nonneg_int, default=0)

    px = sub.add_parser("px4", help="fly a trajectory on a PX4 vehicle (or quadmppi sitl) through MAVLink offboard")
    px.add_argument("trajectory", help="built-in name (eight, slanted_circle, line, circle) or a waypoint CSV")
    px.add_argument("--connect", default="udpin://0.0.0.0:14540", metavar="URL",
                    help="MAVLink URL (default udpin://0.0.0.0:14540, where PX4 SITL and quadmppi sitl send)")
    px.add_argument("--vehicle", type=Path, default=None, metavar="FILE",
                    help="vehicle TOML file: the controller's VehicleParams and the thrust map (default Table I, "
                         "linear map with T_max = t_max)")
    px.add_argument("--controller", default="mppi", choices=CONTROLLERS)
    px.add_argument("--config", default=None, type=_config_name, metavar="NAME|FILE", help="MPPI configuration: default, paper or an MPPIConfig TOML file; MPPI only")
    px.add_argument("--K", type=_positive_int, default=None, help="rollouts (default: the config's); MPPI only")
    px.add_argument("--scene", default=None, help="obstacles the controller avoids: a built-in name or a TOML file")
    px.add_argument("--loops", type=_positive_int, default=1, help="loops of the trajectory after the lead-in (default 1)")
    px.add_argument("--lockstep", action="store_true", help="tick on the vehicle's time (quadmppi sitl --lockstep)")
    px.add_argument("--hand-back", default="hold", choices=("hold", "land", "none"),
                    help="what the vehicle does when the flight ends (default hold)")
    px.add_argument("--stale-after", type=float, default=50.0, metavar="MS",
                    help="an estimate older than this is not planned from (default 50 ms)")
    px.add_argument("--timeout", type=float, default=10.0, metavar="S",
                    help="wait this long for the vehicle's heartbeat and first estimate (default 10 s)")
    px.add_argument("--seed", type=_nonneg_int, default=None, help="seed of the controller's noise (default: the --config file's, else 0)")
    px.add_argument("--out", type=Path, default=None, help="directory for plots and the log (npz)")
    px.add_argument("--json", type=Path, default=None, help="write the metrics as JSON here")
    px.add_argument("--no-progress", action="store_true", help="no progress bar")

    t = sub.add_parser("table3", help="Table III: MPPI, MPC and SE(3) on the four trajectories")
    t.add_argument("--loops", type=_positive_int, default=20, help="loops per run (default 20, as the paper)")
    t.add_argument("--controllers", type=_names(CONTROLLERS), default=list(TABLE3_CONTROLLERS),
                   help="comma-separated, of " + ",".join(CONTROLLERS) + " (default mppi,mpc,se3; se3 has MRS's integrators, "
                        "se3-plain is the SE(3) law without them)")
    t.add_argument("--trajectories", type=_names(TRAJECTORIES), default=list(TRAJECTORIES), help="comma-separated (default all four)")
    t.add_argument("--config", default="default", type=_config_name, metavar="NAME|FILE", help="MPPI configuration: default (tuned), paper (Table II) or an MPPIConfig TOML file")
    t.add_argument("--seed", type=_nonneg_int, default=None, help="seed of the controller's noise (default: the --config file's, else 0)")
    t.add_argument("--out", type=Path, default=None, help="directory for table3.csv and the Fig. 6 plots")
    t.add_argument("--json", type=Path, default=None, help="write the table as JSON here")
    t.add_argument("--no-progress", action="store_true", help="no progress bars")
    t.add_argument("--resume", action="store_true", help="skip the runs that an interrupted run of this same "
                   "command finished (checkpoints in $XDG_CACHE_HOME/quadmppi/runs)")

    from .cli_sweep import add_backend_options

    sw = sub.add_parser("sweep", help="fly every combination of a spec's controllers, configurations, trajectories, "
                                      "scenes, faults and seeds, on a local pool or Ray")
    sw.add_argument("spec", type=_toml_file, metavar="SPEC.toml", help="the sweep spec (configs/table3_seeds.toml)")
    add_backend_options(sw)
    sw.add_argument("--out", type=Path, default=None, help="directory for runs.csv, summary.md and the box plots "
                                                          "(default out/sweep/<spec name>)")
    sw.add_argument("--format", choices=("csv", "parquet"), default="csv", help="the rows' file (parquet: pyarrow)")
    sw.add_argument("--resume", action="store_true", help="keep the rows already in --out and fly only the missing runs")
    tu = sub.add_parser("tune", help="a seeded Optuna search over MPPI's parameters, judged on held-out seeds")
    tu.add_argument("spec", type=_toml_file, metavar="SPEC.toml", help="a sweep spec with a [tune] table "
                                                                       "(configs/tune_all.toml)")
    tu.add_argument("--trials", type=_positive_int, default=None, help="trials (default: the spec's tune.trials)")
    add_backend_options(tu)
    tu.add_argument("--out", type=Path, default=None, help="directory for best.toml, report.md and the plots "
                                                          "(default out/tune/<spec name>)")
    return p


def _toml_file(text: str) -> str:
    """An argparse type: the path of an existing .toml file."""
    if not text.endswith(".toml"):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a .toml file")
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"{text!r}: no such file")
    return text


def _triple(text: str) -> tuple[float, float, float]:
    import math

    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r}: expected three finite numbers X,Y,Z")
    return vals  # type: ignore[return-value]


def _host_port(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT with PORT in 1–65535")
    return host or "127.0.0.1", int(port)


def _port_pair(text: str) -> tuple[int, int]:
    parts = text.split(",")
    if len(parts) != 2 or not all(p.isdigit() and 0 <= int(p) < 65536 for p in parts):
        raise argparse.ArgumentTypeError(f"{text!r}: expected two ports OFFBOARD,GCS (0 = any free one)")
    return int(parts[0]), int(parts[1])


def _names(allowed):
    def parse(text: str) -> list[str]:
        names = [n.strip() for n in text.split(",") if n.strip()]
        bad = [n for n in names if n not in allowed]
        if bad or not names:
            raise argparse.ArgumentTypeError(f"{','.join(bad) or repr(text)}: expected a comma-separated list of {', '.join(allowed)}")
        return list(dict.fromkeys(names))
    return parse


_MPPI_OPTIONS = {"K": "rollouts", "N": "prediction steps", "config": "MPPI configuration", "deadline": "time budget per step"}


def _mppi_only(args, options: tuple[str, ...]) -> None:
    """Refuse (ValueError) an MPPI-only option given with another --controller; then give
    --config its default ("default")."""
    if args.controller != "mppi":
        for name in options:
            value = getattr(args, name)
            if value is None:
                continue
            if name == "N" and args.controller == "mpc":
                from .baselines.mpc import MPCParams

                why = (f"--controller mpc has its own horizon (MPCParams.horizon = {MPCParams().horizon} steps), not set "
                       "from the command line")
            else:
                why = f"--controller {args.controller} has no {_MPPI_OPTIONS[name]}"
            raise ValueError(f"--{name} {value}: applies to --controller mppi only; {why} (drop --{name})")
    if args.config is None:
        args.config = "default"


def _note(text: str, kind: str = "note") -> None:
    """One line on stderr: ``quadmppi: <kind>: <text>``."""
    sys.stderr.write(f"quadmppi: {kind}: {text}\n")


def _over_budget(p99_ms: float, control_period: float) -> bool:
    """Whether the iteration time's 99th percentile [ms] exceeds the control period [s]."""
    import math

    return bool(not math.isnan(p99_ms) and p99_ms > control_period * 1e3)  # NaN (no iteration): not over


def _warn_budget(p99_ms: float, control_period: float, hint: str = "") -> None:
    """The one-line warning of a run whose iteration p99 [ms] exceeds the control period [s]."""
    _note(f"iteration p99 {p99_ms:.2f} ms exceeds the control period {control_period * 1e3:g} ms "
          f"({1.0 / control_period:g} Hz): this configuration does not keep up in real time on this machine "
          f"(the simulation waits for each step, a real vehicle would not){hint}", "warning")


def cmd_obstacles(args) -> int:
    from .experiments import obstacles as ob
    from .io import write_json
    from .world import load_scene

    scenes = [load_scene(n) for n in (args.scene or ob.SCENES)]  # validate all before flying
    for sc in scenes:
        ob.scene_trajectory(sc)  # each names a trajectory that starts clear of its obstacles
    cfg = _multi_run_config(args, "mppi", ob.obstacle_config)
    store = _run_store(args, cfg)
    flown = ob.run_scenes(scenes, args.loops, seed=args.seed, progress=not args.no_progress, config=cfg, store=store)
    runs = [r for r, _, _ in flown]
    hold()  # the results are written whole, all of them: an interrupt from here on waits for them
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        for sc, (_, log, snap) in zip(scenes, flown):
            ob.write_figures(sc, log, snap, cfg.c_obs, args.out)
    head = (f"{'scene':24s} {'trajectory':15s} {'loops':>5s} {'collisions':>10s} {'min clear.':>10s} {'error':>8s} "
            f"{'error away':>10s} {'lag':>6s} {'off':>6s} {'ESS':>7s} {'p99 [ms]':>8s}")
    print(f"MPPI through obstacles (K = {cfg.K}, horizon {cfg.horizon:.1f} s, margin {cfg.obstacle_margin} m); "
          "errors [m]; lag, off = longest time > 1 m behind the reference along its path, and > 1 m off it in any "
          "direction [s]; ESS = median effective sample size; p99 = iteration time")
    print(head)
    print("-" * len(head))
    for r in runs:
        print(f"{r.scene:24s} {r.trajectory:15s} {r.loops:5d} {r.collisions:10d} {r.min_clearance_m:10.3f} "
              f"{r.error_mean_m:8.3f} {r.error_away_m:10.3f} {r.longest_lag_s:6.2f} {r.longest_off_s:6.2f} "
              f"{r.ess_median:7.1f} {r.iteration_p99_ms:8.2f}")
    if args.out is not None:
        print(f"wrote pictures into {args.out}/")
    if args.json is not None:
        from .provenance import run_record, scene_record

        write_json(args.json, {"runs": [r.as_dict() for r in runs], "provenance": run_record(
            args.seed, loops=args.loops, controller="mppi", config=cfg.replace(seed=args.seed),
            scenes=[scene_record(sc) for sc in scenes])})
    store.remove()
    bad = [f"{r.scene} ({'diverged' if r.diverged else f'{r.collisions} collisions'})" for r in runs
           if r.collisions or r.diverged]
    if bad:
        _note(f"not flown clear: {', '.join(bad)}", "warning")
    return 1 if bad else 0


def cmd_timing(args) -> int:
    import numba

    from .experiments import timing as tm
    from .io import write_json

    if args.threads is not None:
        if args.threads > numba.config.NUMBA_NUM_THREADS:
            raise ValueError(f"--threads {args.threads}: at most {numba.config.NUMBA_NUM_THREADS} on this machine")
        numba.set_num_threads(args.threads)
    Ks, Ns = args.K or tm.DEFAULT_K, args.N or tm.DEFAULT_N
    tm.check_backend(args.backend)  # a one-line reason when CUDA cannot run here
    device = tm.device_name(args.backend)
    from .mppi import MPPIConfig

    precision = args.precision or MPPIConfig().precision
    results = tm.sweep(Ks, Ns, args.iterations, args.backend, progress=not args.no_progress, precision=precision,
                       paced=args.paced)
    threads = numba.get_num_threads()
    ran = precision if args.backend == "cpu" else "float64"
    pace = f", paced at {1.0 / MPPIConfig().control_period:.0f} Hz" if args.paced else ""
    print(f"MPPI iteration time, backend {args.backend} ({device}), {threads} threads, {ran}, {args.iterations} "
          f"iterations{pace}")
    print(f"{'K':>7s} {'N':>4s} {'median ms':>10s} {'p99 ms':>8s} {'p99.9 ms':>9s} {'max ms':>8s}")
    for r in results:
        mark = "" if r.p99_ms <= 10.0 else "  > 10 ms"
        print(f"{r.K:7d} {r.N:4d} {r.median_ms:10.3f} {r.p99_ms:8.3f} {r.p999_ms:9.3f} {r.max_ms:8.3f}{mark}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        tm.plot_sweep(results, args.out / f"timing_{args.backend}.png", device=device + pace)
        print(f"wrote {args.out}/timing_{args.backend}.png")
    if args.json is not None:
        from .provenance import run_record

        write_json(args.json, {"backend": args.backend, "device": device, "threads": threads, "precision": ran,
                               "paced": args.paced, "results": [dict(r.__dict__) for r in results],
                               "provenance": run_record(None, backend=args.backend, device=device, threads=threads,
                                                        iterations=args.iterations, K=list(Ks), N=list(Ns),
                                                        paced=args.paced,
                                                        config=MPPIConfig(precision=precision))})
    return 0


def cmd_table3(args) -> int:
    import time

    from .experiments import table3 as t3
    from .io import write_json

    t0 = time.perf_counter()
    cfg = _multi_run_config(args, [c for c in args.controllers if c == "mppi"], lambda: None)
    store = _run_store(args, cfg)
    rows, logs = t3.run_table3(args.loops, args.controllers, args.trajectories, progress=not args.no_progress, seed=args.seed,
                               config=cfg, store=store)
    wall = time.perf_counter() - t0
    hold()  # the results are written whole, all of them: an interrupt from here on waits for them
    print(f"Table III on the plant, {args.loops} loops each (ours vs the paper's simulation; error mean ± std [m])")
    print(t3.format_table(rows))
    print(f"wall time {wall:.0f} s")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        t3.write_csv(rows, args.out / "table3.csv")
        figs = t3.write_figures(logs, args.out)
        print(f"wrote {args.out}/table3.csv and {', '.join(p.name for p in figs)}")
    if args.json is not None:
        write_json(args.json, {**t3.to_json(rows), "loops": args.loops, "wall_time_s": wall,
                               "provenance": _runs_provenance(logs.values(), seed=args.seed, loops=args.loops,
                                                              trajectories=args.trajectories)})
    store.remove()
    return 1 if any(r["results"][c]["diverged"] for r in rows for c in r["results"]) else 0


def cmd_faults(args) -> int:
    import time

    from .experiments import faults as fx
    from .io import write_json

    t0 = time.perf_counter()
    cfg = _multi_run_config(args, [c for c in args.controllers if c.startswith("mppi")], lambda: None)
    store = _run_store(args, cfg)
    runs = fx.run_faults(args.faults, args.trajectories, args.controllers, loops=args.loops, seed=args.seed,
                         progress=not args.no_progress, config=cfg, store=store)
    wall = time.perf_counter() - t0
    hold()  # the results are written whole, all of them: an interrupt from here on waits for them
    print(f"Tracking under faults, {args.loops} loops each, seed {args.seed}: error mean (max) [m]; "
          "η̂ / η: MPPI's thrust-scale estimate / truth; |f̂−f| / |f|: its force error / the force the model lacks "
          "(means over the last loop)")
    print(fx.format_table(runs))
    diverged = [f"{r.fault}/{r.trajectory}/{r.controller}" for r in runs if r.diverged]
    print(f"diverged: {', '.join(diverged) if diverged else 'none'} (of {len(runs)} runs); wall time {wall:.0f} s")
    if args.out is not None:
        from .plots import plot_faults

        args.out.mkdir(parents=True, exist_ok=True)
        plot_faults(runs, args.out / "faults.png")
        fx.write_csv(runs, args.out / "faults.csv")
        print(f"wrote {args.out}/faults.png and faults.csv")
    if args.json is not None:
        from .provenance import run_record
        from .sim import faults as fl

        specs = [fl.resolve(f) for f in (args.faults or fl.NAMES)]
        write_json(args.json, {**fx.to_json(runs, args.loops, args.seed), "wall_time_s": wall,
                               "provenance": run_record(args.seed, loops=args.loops, controllers=args.controllers,
                                                        trajectories=args.trajectories,
                                                        faults={n: fl.dumps(p) for n, p in specs})})
    store.remove()
    return 1 if any(r.diverged for r in runs) else 0


_NOT_IN_KEY = ("resume", "no_progress", "out", "json")  # what does not change a command's results


def _multi_run_config(args, mppi_controllers, default):
    """MPPI's configuration for table3 / faults / obstacles from --config: `default()` for
    "default", Table II for "paper", else the file; refused when no MPPI controller flies."""
    from .mppi import MPPIConfig

    cfg = _mppi_config(args)  # settles --seed
    if args.config != "default" and not mppi_controllers:
        raise ValueError(f"--config {args.config}: applies to MPPI only, and no MPPI controller is flown (drop --config)")
    if cfg is None:
        cfg = MPPIConfig.paper() if args.config == "paper" else default()
    return cfg.replace(seed=args.seed) if cfg is not None else None


def _run_store(args, config=None):
    """The checkpoints of this multi-run command (`experiments.checkpoint`): keyed on its
    arguments but --resume, --no-progress, --out and --json, on the MPPI configuration flown
    (a --config file's content, not its name) and on the package's source."""
    from .experiments.checkpoint import RunStore, resume_note

    key = {k: v for k, v in sorted(vars(args).items()) if k not in _NOT_IN_KEY}
    if config is not None:
        key["config"] = config.to_toml()
    store = RunStore.for_command(args.command, key, resume=args.resume)
    store.on_resume = resume_note(store.directory)
    return store


def _runs_provenance(logs, seed: int, **extra) -> dict:
    """The provenance of a set of flights: the command line, versions and seed, with each
    controller's record (its configuration and vehicle) and the plant, taken from the logs."""
    from .provenance import run_record

    controllers, plant = {}, None
    for log in logs:
        rec = log.provenance_dict()
        if "controller" in rec:
            controllers.setdefault(rec["controller"]["name"], rec["controller"])
            plant = plant or rec.get("plant")
    return run_record(seed, controllers=controllers, plant=plant, **extra)


class _CompilingNote:
    """Says once, on stderr, that kernels are compiling when building a controller takes over 2 s
    (the first run on a machine: Numba caches them for the next)."""

    def __init__(self, delay: float = 2.0) -> None:
        self.delay = delay

    def __enter__(self):
        import threading

        self._timer = threading.Timer(self.delay, _note, ("compiling the kernels (the first run only: they are cached "
                                                   "for the next) …",))
        self._timer.daemon = True
        self._timer.start()
        return self

    def __exit__(self, *exc) -> None:
        self._timer.cancel()


class _CpuLoad:
    """N busy processes (one spinning loop each) for the duration of a `with` block."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._procs: list = []

    def __enter__(self):
        import multiprocessing as mp

        self._procs = [mp.Process(target=_spin, daemon=True) for _ in range(self.n)]
        for p in self._procs:
            p.start()
        return self

    def __exit__(self, *exc) -> None:
        for p in self._procs:
            p.terminate()
        for p in self._procs:
            p.join(5.0)


def _spin() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent stops us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler (forked): terminate() ends us quietly
    while True:
        pass


def _make_controller(args, scene=None, plant=None):
    """The controller of `fly`; MPPI is told the plant's command delay and estimate latency
    (what a user measures once), as the fault suite does."""
    from .experiments.common import make_controller

    cfg = _mppi_config(args)  # first: it settles --seed
    ctrl = make_controller(args.controller, K=args.K, seed=args.seed, config=cfg or args.config, scene=scene)
    if args.controller == "mppi":
        changes = {"N": args.N} if args.N is not None else {}
        deadline = getattr(args, "deadline", None)
        if deadline is None and getattr(args, "cpu_load", 0):
            deadline = 9.5  # the control period less a 0.5 ms margin
        if deadline is not None:
            import math

            if not (math.isfinite(deadline) and deadline > 0):
                raise ValueError(f"--deadline {deadline}: must be a number > 0 ms")
            changes["deadline"] = deadline * 1e-3
        if plant is not None:
            changes.update(command_delay=plant.command_delay, estimate_delay=plant.estimator.latency)
        if changes:
            ctrl = type(ctrl)(ctrl.vehicle, ctrl.config.replace(**changes), scene=scene)
    return ctrl


def _fault(spec: str):
    from .sim import faults

    return faults.resolve(spec)


def _flown_trajectory(args):
    """(the trajectory `fly` flies, its loops): a waypoint CSV is one pass by default, and k passes
    (`WaypointTrajectory.repeated`) only of a closed path; --speed/--accel only for a CSV without times."""
    import math

    from .reference import WaypointTrajectory, load_trajectory

    for name in ("speed", "accel"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"--{name} {v}: must be a number > 0")
    is_csv = str(args.trajectory).lower().endswith(".csv")
    if is_csv:
        traj = WaypointTrajectory.from_csv(args.trajectory, speed=args.speed or 2.0, accel=args.accel or 3.0)
        if traj.allocation is None and (args.speed is not None or args.accel is not None):
            raise ValueError(f"--speed/--accel: {args.trajectory} gives its times (a t column); they apply only to "
                             "waypoints without times (header x,y,z[,yaw])")
        loops = args.loops or 1
        return traj.repeated(loops), loops
    if args.speed is not None or args.accel is not None:
        raise ValueError(f"--speed/--accel: apply only to a waypoint CSV without times, not to {args.trajectory!r}")
    return load_trajectory(args.trajectory), args.loops or 3


def _loops_text(traj, loops: int) -> str:
    if getattr(traj, "closed", None) is not None:
        passes = f"{loops} passes" if loops > 1 else "1 pass"
        return f"{passes} of the waypoints, {traj.period:.2f} s"
    return f"{loops} × {traj.period:.2f} s"


def _feasibility(traj, vehicle, strict: bool):
    """The reference against the vehicle's thrust and rate limits: one warning line per limit
    exceeded, or (strict) a refusal naming the first."""
    from .reference.feasibility import check

    f = check(traj, vehicle)  # one period: the built-ins repeat it, a waypoint path is flown once
    if f.problems and strict:
        raise ValueError(f"{f.problems[0]} (--strict: not flown)")
    for p in f.problems:
        _note(f"the vehicle cannot fly this reference as given: {p}", kind="warning")
    return f


def _scene_laid_out_for(scene, traj) -> None:
    """A note when the scene names another reference than the one flown through it (allowed: a
    scene only records the name it was laid out for, docs/scenes.md)."""
    if scene.trajectory is not None and scene.trajectory != traj.name:
        _note(f"scene {scene.name!r} is laid out for trajectory {scene.trajectory!r}; flying {traj.name!r} through it")


def cmd_fly(args) -> int:
    import warnings

    from .io import write_json
    from .sim import fly
    from .sim.flight import SceneWarning, check_start

    _mppi_only(args, ("K", "N", "config", "deadline"))
    traj, args.loops = _flown_trajectory(args)
    scene = None
    if args.scene is not None:
        from .world import load_scene

        scene = load_scene(args.scene)
        check_start(traj, scene)  # before the controller is built (MPPI compiles and warms up)
        _scene_laid_out_for(scene, traj)
    fault, plant = (None, None) if args.fault is None else _fault(args.fault)
    feasible = _feasibility(traj, plant.vehicle if plant is not None else None, args.strict)
    with _CompilingNote():
        ctrl = _make_controller(args, scene, plant)
    if scene is not None and args.controller != "mppi":
        _note(f"{args.controller} ignores obstacles: it flies the reference through scene {scene.name!r} and the "
              "collisions are only counted (--controller mppi avoids them)")
    with warnings.catch_warnings(), _CpuLoad(args.cpu_load):
        warnings.simplefilter("ignore", SceneWarning)  # said above, in one line
        log = fly(ctrl, traj, loops=1 if getattr(traj, "closed", None) is not None else args.loops, seed=args.seed,
                  scene=scene, plant=plant,
                  progress=not args.no_progress)
    hold()  # flown: the results are written whole, all of them (an interrupt from here on waits for them)
    log = log.with_provenance(fault=fault, config_preset=args.config if ctrl.name == "mppi" else None)
    m = log.metrics()
    it = m["iteration_ms"]
    over = _over_budget(it["p99"], log.control_period)
    rows = [
        ("trajectory", traj.name),
        ("controller", f"{ctrl.name} ({args.config}, K={ctrl.config.K}, N={ctrl.config.N})" if ctrl.name == "mppi" else ctrl.name),
        ("loops", _loops_text(traj, args.loops)),
        ("reference", f"‖v‖max {feasible.max_speed:.2f} m/s, ‖a‖max {feasible.max_accel:.2f} m/s²"
                      + ("" if feasible.ok else f" (beyond the vehicle: {len(feasible.problems)} limits, see above)")),
        ("error mean ± std", f"{m['error_mean_m']:.3f} ± {m['error_std_m']:.3f} m (over {log.duration_s:.2f} s "
                             "of the reference)"),
        ("error max", f"{m['error_max_m']:.3f} m"),
        ("iteration p50 / p99 / max", f"{it['p50']:.2f} / {it['p99']:.2f} / {it['max']:.2f} ms"),
        ("real-time factor", f"{m['realtime_factor']:.1f}×"),
        *([("deadline misses", f"{m['deadline_misses']} of {len(log)} steps (budget "
            f"{ctrl.config.deadline * 1e3:.1f} ms" + (f", {args.cpu_load} busy processes beside" if args.cpu_load
                                                     else "") + ")")]
          if ctrl.name == "mppi" and ctrl.config.deadline is not None else []),
        *([("command status", ", ".join(f"{k} {v}" for k, v in log.status_counts().items() if v)
            + f" (of {len(log)} steps)")] if log.status_counts()["ok"] < len(log) else []),
        ("diverged", "yes" if m["diverged"] else "no"),
    ]
    if fault is not None:
        rows[1:1] = [("fault", fault)]
        if ctrl.name == "mppi" and ctrl.disturbance is not None:
            from .experiments.faults import truth

            eta, _ = truth(log, ctrl.vehicle, plant)
            rows.append(("thrust scale η̂ / η", f"{log.estimate[-1, 3]:.3f} / {eta[-1]:.3f}"))
    if scene is not None:
        rows[1:1] = [("scene", scene.name)]
        rows += [("collisions", str(m["collisions"])), ("min clearance", f"{m['min_clearance_m']:.3f} m")]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    if args.out is not None:
        from .plots import plot_error, plot_path_3d

        args.out.mkdir(parents=True, exist_ok=True)
        plot_path_3d(log, args.out / f"{traj.name}_path.png", scene=scene)
        plot_error(log, args.out / f"{traj.name}_error.png")
        log.save(args.out / f"{traj.name}_log.npz")
        print(f"wrote {args.out}/{traj.name}_path.png, {traj.name}_error.png, {traj.name}_log.npz")
    if args.csv is not None:
        log.to_csv(args.csv)
        print(f"wrote {args.csv}")
    if args.json is not None:
        write_json(
            args.json,
            {
                "trajectory": traj.name,
                "controller": ctrl.name,
                "config": args.config if ctrl.name == "mppi" else None,
                "loops": args.loops,
                **({"K": ctrl.config.K, "N": ctrl.config.N} if ctrl.name == "mppi" else {}),
                "error_mean_m": m["error_mean_m"],
                "error_std_m": m["error_std_m"],
                "error_max_m": m["error_max_m"],
                "iteration_ms": {k: it[k] for k in ("p50", "p99", "max")},
                "control_period_s": log.control_period,
                "over_budget": over,
                "realtime_factor": m["realtime_factor"],
                "deadline_misses": m["deadline_misses"],
                "deadline_s": ctrl.config.deadline if ctrl.name == "mppi" else None,
                "cpu_load": args.cpu_load,
                "diverged": m["diverged"],
                **({"scene": scene.name, "collisions": m["collisions"], "min_clearance_m": m["min_clearance_m"]}
                   if scene is not None else {}),
                **({"fault": fault} if fault is not None else {}),
                "provenance": log.provenance_dict(),
            },
        )
    if over:
        _warn_budget(it["p99"], log.control_period, "; lower --K or --N" if ctrl.name == "mppi" else "")
    if m["diverged"]:
        _note(f"the run diverged at t = {log.t[-1]:.2f} s (position error > "
              f"{DIVERGENCE_DISTANCE:g} m or a non-finite state)", "warning")
        return 1
    return 0


def cmd_sitl(args) -> int:
    import math
    import time

    from .sitl import Endpoint, SitlParams, SitlServer
    from .sitl.px4 import MotorCurve, read_vehicle_file
    from .sim.plant import PlantParams

    plant = _fault(args.fault)[1] if args.fault is not None else PlantParams()
    motors = MotorCurve(rotor_thrust_max=plant.vehicle.t_max)
    if args.vehicle is not None:
        vehicle, motors, unused = read_vehicle_file(args.vehicle)
        if args.fault is not None and plant.vehicle != PlantParams().vehicle:
            raise ValueError(f"--vehicle {args.vehicle} and --fault {args.fault}: both set the true vehicle; "
                             "give it in one place")
        plant = plant.replace(vehicle=vehicle)
        if unused:
            print(f"note: {args.vehicle}: thrust_map.{', '.join(unused)} concern the flight controller (the "
                  "bridge); the simulated vehicle does not use them", file=sys.stderr)
    if not (math.isfinite(args.rate) and 1 <= args.rate <= 1000):
        raise ValueError(f"--rate {args.rate}: must be in [1, 1000] Hz")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration {args.duration}: must be a number > 0 s")
    params = SitlParams(plant=plant, motors=motors, start=args.at, start_yaw=math.radians(args.yaw), seed=args.seed)
    links = (Endpoint(("0.0.0.0", args.ports[0]), args.offboard), Endpoint(("0.0.0.0", args.ports[1]), args.gcs))

    def event(t, what):
        print(f"[{t:8.3f} s] {what}", flush=True)

    server = SitlServer(params, links=links, lockstep=args.lockstep, telemetry_rate=args.rate, on_event=event)
    p = server.ports
    print(f"quadmppi sitl: PX4-like quadrotor on a pad at {tuple(round(v, 3) for v in args.at)} m (ENU), "
          f"{'fault ' + args.fault if args.fault else 'nominal plant'}; sending to {args.offboard[0]}:{args.offboard[1]} "
          f"(offboard) from UDP {p[0]} and to {args.gcs[0]}:{args.gcs[1]} (ground station) from {p[1]}; "
          f"{'lock-step' if args.lockstep else 'real time'}; Ctrl-C stops", flush=True)
    server.start()
    try:
        t0 = time.monotonic()
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    v = server.vehicle
    print(f"stopped at {v.t:.2f} s simulated: {v.mode_name}, {'armed' if v.armed else 'disarmed'}, "
          f"{v.setpoints} setpoints received", flush=True)
    return 0


def cmd_px4(args) -> int:
    import math

    import numpy as np

    from .bridge import Airframe, BridgeConfig, MavlinkLink, OffboardBridge
    from .experiments.common import make_controller
    from .io import write_json
    from .provenance import scene_record, sha256_file
    from .reference import load_trajectory

    _mppi_only(args, ("K", "config"))
    traj = load_trajectory(args.trajectory)
    airframe = Airframe.load(args.vehicle) if args.vehicle is not None else Airframe.default()
    scene = None
    if args.scene is not None:
        from .world import load_scene

        scene = load_scene(args.scene)
        _scene_laid_out_for(scene, traj)
    if not (math.isfinite(args.stale_after) and args.stale_after > 0):
        raise ValueError(f"--stale-after {args.stale_after}: must be a number > 0 ms")
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ValueError(f"--timeout {args.timeout}: must be a number > 0 s")
    config = BridgeConfig(lockstep=args.lockstep, hand_back=args.hand_back, stale_after=args.stale_after * 1e-3,
                          stale_abort=max(0.5, args.stale_after * 1e-3), connect_timeout=args.timeout)
    with _CompilingNote():
        cfg = _mppi_config(args)
        ctrl = make_controller(args.controller, vehicle=airframe.vehicle, K=args.K, seed=args.seed,
                               config=cfg or args.config, scene=scene)
    if scene is not None and args.controller != "mppi":
        _note(f"{args.controller} ignores obstacles: it flies the reference through scene {scene.name!r} "
              "(--controller mppi avoids them)")
    progress = "px4" if not args.no_progress and sys.stderr.isatty() else False
    with MavlinkLink(args.connect) as link:
        print(f"connecting on {args.connect} …", flush=True)
        log = OffboardBridge(link, airframe, config).fly(ctrl, traj, loops=args.loops, progress=progress)
    hold()  # the flight's log, whole (also of an interrupted flight: a real one is not flown again)
    log = log.with_provenance(seed=args.seed, connect=args.connect, scene=scene_record(scene),
                              vehicle_file=str(args.vehicle) if args.vehicle is not None else None,
                              vehicle_file_sha256=sha256_file(args.vehicle) if args.vehicle is not None else None,
                              config_preset=args.config if ctrl.name == "mppi" else None)
    flown = log.since(log.lead_in)
    m = flown.metrics()
    it = log.metrics()["iteration_ms"]
    age = log.estimate_age[np.isfinite(log.estimate_age)] * 1e3
    stale = int(np.count_nonzero(log.estimated == 0))
    rows = [
        ("trajectory", traj.name),
        ("controller", f"{ctrl.name} ({args.config}, K={ctrl.config.K}, N={ctrl.config.N})" if ctrl.name == "mppi"
         else ctrl.name),
        ("vehicle", f"{args.connect}" + (f", {args.vehicle}" if args.vehicle else "")),
        ("flight", f"lead-in {log.lead_in:.2f} s + {args.loops} × {traj.period:.2f} s; {log.outcome}"),
        ("error mean ± std", f"{m['error_mean_m']:.3f} ± {m['error_std_m']:.3f} m (after the lead-in)"),
        ("error max", f"{m['error_max_m']:.3f} m"),
        ("iteration p50 / p99 / max", f"{it['p50']:.2f} / {it['p99']:.2f} / {it['max']:.2f} ms"),
        ("deadline misses", f"{log.metrics()['deadline_misses']} of {len(log)} periods"),
        ("stale estimates", f"{stale} periods (older than {args.stale_after:g} ms)"),
        ("estimate age p50 / max", f"{np.median(age):.1f} / {age.max():.1f} ms" if age.size else "–"),
    ]
    if scene is not None:
        inside = scene.collides(log.state[:, 0:3])
        from .sim.flight import count_entries

        rows += [("scene", scene.name), ("collisions (estimates, 100 Hz)", str(count_entries(inside))),
                 ("min clearance (estimates)", f"{float(np.min(scene.clearance(log.state[:, 0:3]))):.3f} m")]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    if args.out is not None:
        from .plots import plot_error, plot_path_3d

        args.out.mkdir(parents=True, exist_ok=True)
        plot_path_3d(log, args.out / f"{traj.name}_px4_path.png", scene=scene)
        plot_error(log, args.out / f"{traj.name}_px4_error.png")
        log.save(args.out / f"{traj.name}_px4_log.npz")
        print(f"wrote {args.out}/{traj.name}_px4_path.png, {traj.name}_px4_error.png, {traj.name}_px4_log.npz")
    if args.json is not None:
        write_json(args.json, {
            "trajectory": traj.name, "controller": ctrl.name, "connect": args.connect, "loops": args.loops,
            "lead_in_s": log.lead_in, "outcome": log.outcome, "error_mean_m": m["error_mean_m"],
            "error_std_m": m["error_std_m"], "error_max_m": m["error_max_m"],
            "iteration_ms": {k: it[k] for k in ("p50", "p99", "max")},
            "deadline_misses": log.metrics()["deadline_misses"], "stale_periods": stale, "periods": len(log),
            "control_period_s": log.control_period, "over_budget": _over_budget(it["p99"], log.control_period),
            "provenance": log.provenance_dict(),
        })
    if _over_budget(it["p99"], log.control_period):
        _warn_budget(it["p99"], log.control_period, "; lower --K" if ctrl.name == "mppi" else "")
    if log.outcome.startswith("terminated"):
        return 143
    if log.outcome.startswith("interrupted"):
        return 130
    return 0 if log.outcome == "completed" else 1


def _cmd(name: str):
    def run(args) -> int:
        from . import cli_sweep

        return getattr(cli_sweep, name)(args)

    return run


def main(argv: list[str] | None = None) -> int:
    """The `quadmppi` command; returns its exit status: 0, 1 (a run diverged or collided), 2 (bad
    input, one line), 130 on SIGINT / 143 on SIGTERM (one line; no partial file, `interrupt`)."""
    from .provenance import command_line

    args = build_parser().parse_args(argv)
    try:
        with sigterm_raises(), holding(), command_line(argv):  # every record made now carries the command line
            return {"fly": cmd_fly, "table3": cmd_table3, "obstacles": cmd_obstacles, "timing": cmd_timing,
                    "faults": cmd_faults, "sitl": cmd_sitl, "px4": cmd_px4, "sweep": _cmd("cmd_sweep"),
                    "tune": _cmd("cmd_tune")}[args.command](args)
    except (ValueError, OSError) as exc:  # bridge.BridgeError is a ConnectionError
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        sys.stderr.write(f"quadmppi: error: {msg}\n")
        return 2
    except Terminated as exc:  # SIGTERM (a KeyboardInterrupt: caught first)
        sys.stderr.write(f"quadmppi: terminated{f' ({exc})' if str(exc) else ''}\n")
        return 143
    except KeyboardInterrupt as exc:
        sys.stderr.write(f"quadmppi: interrupted{f' ({exc})' if str(exc) else ''}\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
