"""The closed loop: a controller at 100 Hz flying the plant at 1 kHz, and its log.

`fly` starts the plant on the reference (state and thrust at t = 0), then every control
period Δt: estimate x̂ (`Plant.measure`: latency, bias, noise), u = controller.step(t, x̂,
trajectory) (timed), plant advances Δt with u. The log holds, for each period k, t_k = k Δt,
the true state x(t_k), the reference x_ref(t_k), the command u_k and its compute time, and
what the plant knows of its disturbances beside what the controller estimated of them.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..command import OK, STATUSES
from .plant import Plant, PlantParams

_UMASK = os.umask(0)
os.umask(_UMASK)

DIVERGENCE_DISTANCE = 25.0  # m, position error that ends a run as diverged
MAX_STEPS = 8_640_000  # control periods of one flight (24 h at 100 Hz: a log of about 3 GB)

_ARRAYS = ("t", "state", "reference", "command", "compute_time", "plant_force", "thrust_efficiency", "estimate", "ess",
           "temperature", "deadline_missed", "estimate_age", "estimated", "status")
_SCALARS = ("trajectory", "controller", "loops", "period", "diverged", "wall_time", "collisions", "min_clearance",
            "control_period", "lead_in", "outcome", "provenance")
_OPTIONAL = {"lead_in": 0.0, "outcome": "completed", "provenance": "{}"}  # scalars that logs of older versions lack
STATUS_CODES = {name: code for code, name in enumerate(STATUSES)}  # FlightLog.status: Command.status → code


def status_code(cmd) -> int:
    """The `FlightLog.status` code of a command's status (0, "ok", for a command without one)."""
    return STATUS_CODES.get(getattr(cmd, "status", OK), 0)


@dataclass(frozen=True, eq=False)
class FlightLog:
    """One closed-loop run. Arrays have one row per logged control period k (n rows).

    Columns (index: quantity [unit]):
    t (n,): t_k = k·control_period [s], the start of period k;
    state and reference (n, 13): 0–2 position px, py, pz [m] (ENU world), 3–6 quaternion qw, qx,
    qy, qz (scalar first, body→world), 7–9 velocity vx, vy, vz [m/s] (world), 10–12 body rates
    ωx, ωy, ωz [rad/s] (body FLU): the true plant state at t_k (a bridge flight: the vehicle's
    estimate) and the reference state at t_k;
    command (n, 4): 0 collective thrust F [N], 1–3 desired body rates ωx, ωy, ωz [rad/s], computed
    at t_k; compute_time (n,): wall time of that `step` [s];
    plant_force (n, 3): fx, fy, fz [N] (world), drag on the air-relative velocity + external
    force in the period's last plant step (NaN when unknown);
    thrust_efficiency (n,): steady thrust / commanded (rotors × battery) in that step [-];
    estimate (n, 4): 0–2 fx, fy, fz [N] (world), 3 thrust scale η [-]: the controller's
    disturbance estimate after `step` (its extra force at the true velocity and its thrust
    scale; NaN when it has none);
    ess (n,): the effective sample size of the period's rollout weights (1/Σw², the controller's
    `last_ess` after `step`) and temperature (n,): the λ those weights used (`last_lambda`),
    both NaN for a controller without them (and in logs written before they existed).
    A flight through the MAVLink bridge (`quadmppi.bridge`) adds: deadline_missed (n,) (1 where the
    step missed its deadline and the previous plan was sent, 0 where it did not, NaN where no step
    ran), estimate_age (n,) [s] (how old the estimate was when the period began), estimated (n,) (1
    where the state column is the vehicle's estimate, 0 where none was fresh and the reference
    stands in), lead_in [s] (the flight from rest before the trajectory, `reference.LeadIn`) and
    outcome ("completed", "stopped", "interrupted (Ctrl-C)", …). In simulation these are NaN /
    NaN / NaN / 0 / "completed".
    status (n,): what produced the command (its `Command.status`), as the code of the status in
    `quadmppi.command.STATUSES`: 0 ok, 1 repaired (non-unit quaternion normalised), 2 deadline
    (previous plan), 3 fallback (the controller's own computation failed), 4 invalid_reference
    (the reference gave NaN/inf), 5 invalid_state (NaN/inf or zero-quaternion state); all 0 in
    logs written before it existed. `status_counts()` counts them.
    Scalars: trajectory and controller names, loops (as asked), period [s] (one loop),
    diverged, wall_time [s], collisions (entries into an obstacle), min_clearance [m],
    control_period [s].
    provenance: how the run was made, one JSON text (`provenance_dict()`; `quadmppi.provenance`):
    command line, versions, seed, controller and its configuration, vehicle, plant and fault
    settings, scene name and hash, trajectory name and file hash ("{}" in older logs).
    """

    t: np.ndarray  # (n,) s
    state: np.ndarray  # (n, 13) true plant state at t
    reference: np.ndarray  # (n, 13) reference state at t
    command: np.ndarray  # (n, 4) [F N, ωx, ωy, ωz rad/s] computed at t
    compute_time: np.ndarray  # (n,) s, wall time of controller.step
    trajectory: str
    controller: str
    loops: float  # as passed to fly (int or float)
    period: float  # s, one loop of the trajectory
    diverged: bool
    wall_time: float  # s, the whole run
    collisions: int  # entries into an obstacle along the 1 kHz path (0 without a scene)
    min_clearance: float = math.inf  # m, least clearance of the vehicle ball along the 1 kHz path
    control_period: float = 0.01  # s
    plant_force: np.ndarray | None = None  # (n, 3) N, world (NaN when unknown)
    thrust_efficiency: np.ndarray | None = None  # (n,)
    estimate: np.ndarray | None = None  # (n, 4): force N world (3), thrust scale
    ess: np.ndarray | None = None  # (n,) effective sample size of the rollout weights (NaN: none)
    temperature: np.ndarray | None = None  # (n,) λ of the rollout weights (NaN: none)
    deadline_missed: np.ndarray | None = None  # (n,) 1 missed, 0 met, NaN no step (bridge flights)
    estimate_age: np.ndarray | None = None  # (n,) s, age of the estimate at the period's start (bridge flights)
    estimated: np.ndarray | None = None  # (n,) 1 where the state column is an estimate (bridge flights)
    status: np.ndarray | None = None  # (n,) code of each command's status (STATUS_CODES; 0 ok)
    lead_in: float = 0.0  # s, the flight from rest before the trajectory proper (bridge flights)
    outcome: str = "completed"  # how the run ended
    provenance: str = "{}"  # JSON: how the run was made (provenance_dict)

    def __post_init__(self) -> None:
        n = len(np.asarray(self.t))
        if not isinstance(self.provenance, str):
            raise ValueError(f"provenance = {self.provenance!r}: must be a JSON text (str)")
        for name, shape in (("plant_force", (n, 3)), ("thrust_efficiency", (n,)), ("estimate", (n, 4)), ("ess", (n,)),
                            ("temperature", (n,)), ("deadline_missed", (n,)), ("estimate_age", (n,)),
                            ("estimated", (n,))):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.full(shape, np.nan))
        if self.status is None:  # older logs: every command as computed
            object.__setattr__(self, "status", np.zeros(n))
        for name in _ARRAYS:
            a = np.array(getattr(self, name), dtype=np.float64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        for name, shape in (("state", (n, 13)), ("reference", (n, 13)), ("command", (n, 4)),
                            ("compute_time", (n,)), ("plant_force", (n, 3)), ("thrust_efficiency", (n,)),
                            ("estimate", (n, 4)), ("ess", (n,)), ("temperature", (n,)), ("deadline_missed", (n,)),
                            ("estimate_age", (n,)), ("estimated", (n,)), ("status", (n,))):
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name}: shape {getattr(self, name).shape}, expected {shape}")

    def __len__(self) -> int:
        return len(self.t)

    def provenance_dict(self) -> dict:
        """The provenance record (`quadmppi.provenance.record`) as a dict ({} for an older log)."""
        return json.loads(self.provenance) if self.provenance else {}

    def with_provenance(self, **entries) -> "FlightLog":
        """A copy whose provenance has these entries added (or replaced), e.g. ``fault="mass+20"``."""
        from ..provenance import dumps

        return dataclasses.replace(self, provenance=dumps({**self.provenance_dict(), **entries}))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FlightLog):
            return NotImplemented
        return all(np.array_equal(getattr(self, k), getattr(other, k), equal_nan=True) for k in _ARRAYS) and all(
            getattr(self, k) == getattr(other, k) for k in _SCALARS
        )

    __hash__ = None  # type: ignore[assignment]

    @property
    def position_error(self) -> np.ndarray:
        """‖p − p_ref‖ per logged period [m]."""
        return np.linalg.norm(self.state[:, 0:3] - self.reference[:, 0:3], axis=1)

    def status_counts(self) -> dict[str, int]:
        """How many commands had each status, {"ok": …, "repaired": …, …} in the order of STATUSES."""
        codes = np.asarray(self.status)
        return {name: int(np.count_nonzero(codes == code)) for name, code in STATUS_CODES.items()}

    @property
    def duration_s(self) -> float:
        """Simulated time covered by the log [s]."""
        return len(self.t) * self.control_period

    def metrics(self) -> dict:
        """Tracking error mean/std/max [m] (paper Table III), iteration time [ms], realtime factor."""
        err = self.position_error
        ms = self.compute_time * 1e3
        nan = float("nan")
        return {
            "error_mean_m": float(err.mean()) if len(err) else nan,
            "error_std_m": float(err.std()) if len(err) else nan,
            "error_max_m": float(err.max()) if len(err) else nan,
            "iteration_ms": {
                "p50": float(np.percentile(ms, 50)) if len(ms) else nan,
                "p99": float(np.percentile(ms, 99)) if len(ms) else nan,
                "max": float(ms.max()) if len(ms) else nan,
            },
            "realtime_factor": self.duration_s / self.wall_time if self.wall_time > 0 else math.inf,
            "diverged": bool(self.diverged),
            "collisions": int(self.collisions),
            "min_clearance_m": float(self.min_clearance),
            "duration_s": self.duration_s,
            "deadline_misses": int(np.nansum(self.deadline_missed)),
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the log as .npz, whole: to a temporary file in the same folder, then rename."""
        path = Path(path)
        data = {k: getattr(self, k) for k in _ARRAYS}
        data.update({k: np.asarray(getattr(self, k)) for k in _SCALARS})
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
        try:
            os.fchmod(fd, 0o666 & ~_UMASK)
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "FlightLog":
        with np.load(Path(path), allow_pickle=False) as z:
            # logs of older versions lack the disturbance columns, ess and temperature (NaN then)
            kw = {k: z[k] for k in _ARRAYS if k in z.files}
            kw.update({k: z[k].item() for k in _SCALARS if k in z.files or k not in _OPTIONAL})
        return cls(**kw)

    def replace(self, **changes) -> "FlightLog":
        return dataclasses.replace(self, **changes)

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write the per-period arrays as one CSV (for other tools), whole (temporary name, then
        rename): a header row of column names with units, then one row per period. The
        provenance goes in `#` comment lines above the header (JSON)."""
        from ..io import atomic_path

        state = ("px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz")
        units = ("m",) * 3 + ("",) * 4 + ("m/s",) * 3 + ("rad/s",) * 3
        names = ["t [s]"] + [f"{p}_{n}" + (f" [{u}]" if u else "") for p in ("state", "ref")
                             for n, u in zip(state, units)]
        names += ["cmd_thrust [N]", "cmd_wx [rad/s]", "cmd_wy [rad/s]", "cmd_wz [rad/s]", "compute_time [s]",
                  "ess", "temperature", "deadline_missed", "estimate_age [s]"]
        data = np.column_stack([self.t, self.state, self.reference, self.command, self.compute_time, self.ess,
                                self.temperature, self.deadline_missed, self.estimate_age])
        path = Path(path)
        with atomic_path(path) as tmp:
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(f"# quadmppi flight log: {self.trajectory} / {self.controller}; outcome {self.outcome}\n")
                fh.write(f"# provenance: {self.provenance}\n")
                fh.write(",".join(names) + "\n")
                np.savetxt(fh, data, delimiter=",", fmt="%.9g")
        return path

    def since(self, t0: float) -> "FlightLog":
        """The rows at t >= t0 [s] (the trajectory proper after a bridge flight's lead-in: `since(log.lead_in)`)."""
        keep = self.t >= t0 - 1e-9
        return dataclasses.replace(self, **{k: getattr(self, k)[keep] for k in _ARRAYS})


def count_entries(inside: np.ndarray) -> int:
    """Number of False→True transitions (an initial True counts as one entry)."""
    inside = np.asarray(inside, dtype=bool).reshape(-1)
    if inside.size == 0:
        return 0
    return int(inside[0]) + int(np.count_nonzero(inside[1:] & ~inside[:-1]))


def _scalar(value) -> float:
    """A controller's diagnostic as a float (NaN when absent or not a number)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


class SceneWarning(UserWarning):
    """`fly` was given a scene that its controller does not know: it will not avoid those obstacles."""


def _same_scene(a, b) -> bool:
    """The same object, or scenes with the same content (equal `to_toml` text)."""
    if a is b:
        return True
    ta, tb = getattr(a, "to_toml", None), getattr(b, "to_toml", None)
    return callable(ta) and callable(tb) and ta() == tb()


def scene_unknown(controller, scene) -> str | None:
    """Why `controller` will not avoid the obstacles of `scene`, or None when it knows that scene
    (its `.scene` is the same scene) or there is nothing to avoid."""
    if scene is None or getattr(scene, "is_empty", False):
        return None
    name = getattr(controller, "name", type(controller).__name__)
    where = f"the obstacles of scene {getattr(scene, 'name', 'scene')!r}"
    if not hasattr(controller, "scene"):
        return (f"controller {name!r} takes no scene: it will not avoid {where} (collisions are counted all the "
                "same; MPPIController(..., scene=scene) avoids them)")
    known = controller.scene
    if known is None:
        return (f"controller {name!r} was built without a scene: it will not avoid {where}; pass scene= to the "
                "controller as well")
    if not _same_scene(known, scene):
        return (f"controller {name!r} avoids scene {getattr(known, 'name', 'scene')!r}, not {where} flown through; "
                "pass the same scene= to the controller and to fly")
    return None


def check_start(trajectory, scene, mass: float | None = None) -> None:
    """Raise ValueError when the vehicle, a ball of the scene's vehicle radius at the trajectory's
    start (its reference at t = 0), touches an obstacle of `scene` (moving ones where they are at 0)."""
    collides = getattr(scene, "collides", None)
    if not callable(collides):
        return
    ref = trajectory.sample(np.zeros(1), **({} if mass is None else {"mass": mass}))
    p = np.asarray(ref.state, dtype=np.float64)[:1, 0:3]
    kw = {"t": np.zeros(1)} if getattr(scene, "has_moving", False) else {}
    if not bool(np.asarray(collides(p, **kw)).reshape(-1)[0]):
        return
    clearance = getattr(scene, "clearance", None)
    c = float(np.asarray(clearance(p, **kw)).reshape(-1)[0]) if callable(clearance) else math.nan
    x, y, z = (float(v) for v in p[0])
    raise ValueError(
        f"trajectory {getattr(trajectory, 'name', 'trajectory')!r} starts in collision: at ({x:.3f}, {y:.3f}, {z:.3f}) m "
        f"the vehicle (a ball of radius {getattr(scene, 'vehicle_radius', math.nan):g} m) is inside an obstacle of "
        f"scene {getattr(scene, 'name', 'scene')!r} (clearance {c:.3f} m); move the obstacle or the "
        "trajectory")


def _make_plant(plant) -> Plant:
    if plant is None:
        return Plant(PlantParams())
    if isinstance(plant, PlantParams):
        return Plant(plant)
    if isinstance(plant, Plant):
        return plant
    raise ValueError(f"plant = {plant!r}: must be None, a PlantParams or a Plant")


def fly(controller, trajectory, loops: float = 1, seed: int = 0, scene=None, plant=None,
        progress: bool | str = False, control_period: float = 0.01) -> FlightLog:
    """Fly `controller` along `trajectory` for `loops` × trajectory.period seconds on the plant.

    plant: None (default PlantParams()), a PlantParams, or a Plant (reset here).
    progress: False, True (a tqdm bar on stderr, when stderr is a terminal), or the bar's label.
    The wall-clock time (`wall_time`, the real-time factor) starts when the flight does: the
    plant kernel is compiled when the plant is built, the controller's when it is built, and the
    global guide plans in `controller.prepare` before it.
    scene: None, or a `Scene` (anything with `collides(points (n, 3)) -> bool (n,)` and
    `clearance(points) -> (n,)`): the plant's body, a ball of the scene's vehicle radius, is
    checked at every 1 kHz plant step; `collisions` counts entries into an obstacle and
    `min_clearance` is the least clearance along that path. A scene with moving obstacles
    (`scene.has_moving`) is asked at the true time of each plant step's end point,
    t_k + (i + 1)·plant dt, as `collides(points, t=times)` and `clearance(points, t=times)`.
    The log's `ess` and `temperature` are the controller's `last_ess` and `last_lambda`
    after each `step` (NaN when it has none).
    The run stops early, marked `diverged`, when the state turns non-finite or the
    position error exceeds 25 m. `seed` seeds the estimate's white noise, the plant's
    turbulence and the estimator's coloured noise and bias.
    A start in collision (the vehicle ball at the reference's t = 0 inside an obstacle) is a
    ValueError (`check_start`); a scene the controller does not know (SE(3), MPC, or an MPPI
    controller built without it or with another) gives a `SceneWarning`: the controller will not
    avoid those obstacles. The log's `provenance` records how the run was made
    (`quadmppi.provenance.record`: controller and its configuration, seed, scene, plant, trajectory).
    """
    if not (isinstance(loops, (int, float)) and math.isfinite(loops) and loops > 0):
        raise ValueError(f"loops = {loops!r}: must be a finite number > 0")
    if getattr(trajectory, "closed", None) is not None and loops > 1:  # waypoints: one pass, no hover padding
        raise ValueError(f"loops = {loops!r}: {getattr(trajectory, 'name', 'the waypoint path')} is one pass "
                         "(after it the reference hovers, which is not tracking); fly trajectory.repeated(k) for "
                         "k passes of a closed path")
    if not (isinstance(control_period, (int, float)) and math.isfinite(control_period) and control_period > 0):
        raise ValueError(f"control_period = {control_period!r}: must be a finite number > 0 s")
    pl = _make_plant(plant)  # compiles (or loads) the plant kernel: before the clock starts
    veh = pl.params.vehicle
    if scene is not None:
        check_start(trajectory, scene, mass=veh.mass)
        why = scene_unknown(controller, scene)
        if why is not None:
            warnings.warn(why, SceneWarning, stacklevel=2)
    from ..provenance import dumps, record

    provenance = dumps(record(controller, trajectory, seed=seed, scene=scene, plant=pl.params, loops=loops,
                              control_period=float(control_period)))
    period = float(trajectory.period)
    n = max(1, int(round(loops * period / control_period)))
    if n > MAX_STEPS:
        raise ValueError(f"loops = {loops!r}: {loops!r} × {period:g} s is {n} control periods of {control_period:g} s; "
                         f"a flight has at most {MAX_STEPS} (its log would not fit in memory)")
    times = np.arange(n + 1) * control_period
    ref = trajectory.sample(times, mass=veh.mass)
    ref_state = np.asarray(ref.state, dtype=np.float64)
    ref_thrust = np.asarray(ref.thrust, dtype=np.float64).reshape(-1)

    state0 = ref_state[0].copy()
    pl.reset(state0, float(ref_thrust[0]), seed=seed)
    controller.reset(state0.copy(), 0.0)
    prepare = getattr(controller, "prepare", None)  # MPPI with a global guide: plan before the flight
    if callable(prepare):
        prepare(trajectory, 0.0)
    rng = np.random.default_rng(seed)

    states = np.empty((n, 13))
    commands = np.empty((n, 4))
    compute = np.empty(n)
    plant_force = np.empty((n, 3))
    efficiency = np.empty(n)
    estimate = np.full((n, 4), np.nan)
    ess = np.full(n, np.nan)
    temperature = np.full(n, np.nan)
    missed = np.full(n, np.nan)  # deadline misses of a controller with a time budget (NaN: no budget)
    status = np.zeros(n)  # the commands' status codes (STATUS_CODES)
    deadline = getattr(getattr(controller, "config", None), "deadline", None) is not None and hasattr(
        controller, "last_missed")
    observer = hasattr(controller, "disturbance")  # MPPIController: its observer's estimate
    mass = getattr(getattr(controller, "vehicle", None), "mass", veh.mass)
    diverged = False
    count = 0
    collides = getattr(scene, "collides", None)
    path = [] if callable(collides) else None
    path_t: list[np.ndarray] = []
    timed = bool(getattr(scene, "has_moving", False))
    plant_dt = float(pl.params.dt)
    bar = None
    wall0 = time.perf_counter()  # the flight's clock: everything compiled and planned before it
    if progress and sys.stderr.isatty():  # progress bars only on a terminal: logs stay free of \r frames
        from tqdm import tqdm

        bar = tqdm(total=n, file=sys.stderr, unit="step", desc=progress if isinstance(progress, str) else f"{getattr(controller, 'name', 'controller')}")
    try:
        for k in range(n):
            t = float(times[k])
            states[k] = pl.state
            measured = pl.measure(rng)
            c0 = time.perf_counter()
            cmd = controller.step(t, measured, trajectory)
            compute[k] = time.perf_counter() - c0
            u = cmd.as_array() if hasattr(cmd, "as_array") else np.asarray(cmd, dtype=np.float64)
            commands[k] = u
            status[k] = status_code(cmd)
            ess[k] = _scalar(getattr(controller, "last_ess", None))
            if deadline:
                missed[k] = float(bool(controller.last_missed))
            temperature[k] = _scalar(getattr(controller, "last_lambda", None))
            if observer:
                d = controller.disturbance
                if d is not None:
                    estimate[k, 0:3] = d.force(mass, states[k, 7:10])
                    estimate[k, 3] = d.thrust_scale
            count = k + 1
            x = pl.step(u, control_period)
            plant_force[k] = pl.aero_force
            efficiency[k] = pl.thrust_efficiency
            if path is not None:
                fine = pl.path
                path.append(fine)
                path_t.append(t + plant_dt * np.arange(1, fine.shape[0] + 1))
            if bar is not None:
                bar.update(1)
            if not np.all(np.isfinite(x)) or np.linalg.norm(x[0:3] - ref_state[k + 1, 0:3]) > DIVERGENCE_DISTANCE:
                diverged = True
                break
    finally:
        if bar is not None:
            bar.close()

    states, commands, compute = states[:count], commands[:count], compute[:count]
    collisions, min_clearance = 0, math.inf
    if path:
        fine = np.concatenate(path)
        kw = {"t": np.concatenate(path_t)} if timed else {}
        collisions = count_entries(collides(fine, **kw))
        clearance = getattr(scene, "clearance", None)
        if callable(clearance):
            min_clearance = float(np.min(clearance(fine, **kw)))
    return FlightLog(
        t=times[:count].copy(),
        state=states,
        reference=ref_state[:count].copy(),
        command=commands,
        compute_time=compute,
        trajectory=str(getattr(trajectory, "name", type(trajectory).__name__)),
        controller=str(getattr(controller, "name", type(controller).__name__)),
        loops=loops,
        period=period,
        diverged=diverged,
        wall_time=time.perf_counter() - wall0,
        collisions=collisions,
        min_clearance=min_clearance,
        control_period=float(control_period),
        plant_force=plant_force[:count],
        thrust_efficiency=efficiency[:count],
        estimate=estimate[:count],
        ess=ess[:count],
        temperature=temperature[:count],
        deadline_missed=missed[:count],
        status=status[:count],
        provenance=provenance,
    )
