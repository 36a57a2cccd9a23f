"""Sweep and tune specs: the TOML files of `quadmppi sweep` and `quadmppi tune` (`SweepSpec`).

    name = "table3_seeds"
    controllers = ["mppi", "mpc", "se3"]          # mppi, mppi-plain, mpc, se3, se3-plain
    trajectories = ["eight", "circle"]            # the paper's four (default: all of them)
    faults = ["none", "all"]                      # presets or fault files (default: "none")
    seeds = [0, 1, 2]                             # MPPI's noise key and the plant's noise
    loops = 3
    [[config]]                                    # MPPI configurations (default: one, "default")
    name = "lam300"
    base = "default"                              # default | paper | obstacles | an earlier config | a TOML file
    changes = { lam = 300.0 }                     # MPPIConfig fields
    [tune]                                        # for `quadmppi tune` (`TuneSpec`)
    [[tune.param]]                                # what it searches (`SearchParam`)
    name = "lam"

With `scenes = [...]` (built-in names or scene files) the runs are MPPI through each scene along
its own trajectory; trajectories and faults other than "none" are then refused, not ignored.
Files named in a spec are relative to the spec's folder. Every type is a `validation.Params`:
a bad value is a ValueError naming the file, the table and the field.
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..validation import FieldError, Params, bad, choice, finite, instance, integer, names

MPPI_CONTROLLERS = ("mppi", "mppi-plain")
CONTROLLERS = ("mppi", "mppi-plain", "mpc", "se3", "se3-plain")
BASES = ("default", "paper", "obstacles")


def _names_or_files(name: str, value, allowed) -> tuple[str, ...]:
    """A tuple of distinct strings, each one of `allowed` or ending in .toml (a file)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)) or \
            not all(isinstance(v, str) and v for v in value):
        raise bad(name, value, f"must be a list of names ({', '.join(allowed)}) or .toml files")
    for v in value:
        if v not in allowed and not v.endswith(".toml"):
            raise bad(name, value, f"unknown name {v!r}; expected {', '.join(allowed)} or a .toml file")
    if len(set(value)) != len(value):
        raise bad(name, value, "a name is given twice")
    return tuple(value)


def _seeds(name: str, value) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)) or not value:
        raise bad(name, value, "must be a non-empty list of integers >= 0")
    out = tuple(integer(f"{name}[{i}]", v, 0) for i, v in enumerate(value))
    if len(set(out)) != len(out):
        raise bad(name, value, "a seed is given twice")
    return out


@dataclass(frozen=True)
class Variant(Params):
    """One MPPI configuration of a sweep: `base` with `changes` (MPPIConfig fields)."""

    name: str = "default"
    base: str = "default"  # "default", "paper", "obstacles", an earlier config's name, or an MPPIConfig TOML file
    changes: dict = field(default_factory=dict)  # MPPIConfig field -> value

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip() or "/" in self.name:
            raise bad("name", self.name, "must be a non-empty name without '/'")
        if not isinstance(self.base, str) or not self.base:
            raise bad("base", self.base, f"must be {', '.join(BASES)}, an earlier config's name or a .toml file")
        if not isinstance(self.changes, dict):
            raise bad("changes", self.changes, "must be a table of MPPIConfig fields")
        from ..mppi import MPPIConfig

        known = [f.name for f in dataclasses.fields(MPPIConfig)]
        for k in self.changes:
            if k not in known:
                raise FieldError(f"changes.{k}", f": unknown field of MPPIConfig; expected one of {', '.join(known)}")
            if k == "seed":
                raise FieldError("changes.seed", ": the spec's seeds set it; remove it here")
        changes = {k: _frozen(v) for k, v in self.changes.items()}
        # each value checked as MPPIConfig checks it (on its defaults; the one check across fields,
        # control_period <= dt, waits for the real base: `configs`)
        probe = {k: _plain_value(v) for k, v in changes.items()}
        if "dt" in probe and "control_period" not in probe and isinstance(probe["dt"], (int, float)) \
                and not isinstance(probe["dt"], bool):
            probe["control_period"] = min(MPPIConfig().control_period, probe["dt"]) if probe["dt"] > 0 else 0.01
        if "control_period" in probe and "dt" not in probe:
            probe["dt"] = max(MPPIConfig().dt, probe["control_period"]) if isinstance(
                probe["control_period"], (int, float)) and not isinstance(probe["control_period"], bool) else 0.05
        try:
            MPPIConfig.from_dict(probe, section="changes")
        except ValueError as exc:  # "changes.<field> = …: …" as a FieldError, so that the file's name and table join it
            text = str(exc)
            cut = min((i for i in (text.find(" = "), text.find(": ")) if i > 0), default=len(text))
            raise FieldError(text[:cut], text[cut:]) from None
        object.__setattr__(self, "changes", changes)

    def __hash__(self) -> int:
        return hash((self.name, self.base, tuple(sorted((k, repr(v)) for k, v in self.changes.items()))))


def _frozen(v):
    return tuple(_frozen(x) for x in v) if isinstance(v, list) else v


@dataclass(frozen=True)
class SearchParam(Params):
    """One dimension of a `quadmppi tune` search: an MPPIConfig field in [low, high] (log-uniform
    when `log`). An integer field (K, N, guide_rollouts) is searched over integers; a vector field
    (sigma, R, R_delta) by a common factor in [low, high] on the base configuration's vector."""

    name: str = "lam"
    low: float = 1.0
    high: float = 10.0
    log: bool = False

    def __post_init__(self) -> None:
        kinds = search_kinds()
        choice("name", self.name, tuple(kinds))
        lo = 1.0 if kinds[self.name] == "int" else 0.0
        object.__setattr__(self, "low", finite("low", self.low, lo=0.0 if self.log else -math.inf, strict=self.log))
        object.__setattr__(self, "high", finite("high", self.high))
        if not self.high > self.low:
            raise bad("high", self.high, f"must be > low = {self.low:g}")
        if kinds[self.name] == "int" and (self.low < lo or self.low != int(self.low) or self.high != int(self.high)):
            raise bad("low", self.low, f"{self.name} is an integer: low and high must be integers >= 1")
        if not isinstance(self.log, bool):
            raise bad("log", self.log, "must be true or false")


def search_kinds() -> dict[str, str]:
    """The MPPIConfig fields `tune` may search, by kind: "float", "int" or "vector" (a factor)."""
    return {"K": "int", "N": "int", "guide_rollouts": "int", "dt": "float", "lam": "float", "c_p": "float",
            "c_v": "float", "c_q": "float", "c_w": "float", "c_clear": "float", "clearance_margin": "float",
            "obstacle_margin": "float", "sigma": "vector", "R": "vector", "R_delta": "vector"}


@dataclass(frozen=True)
class TuneSpec(Params):
    """The `[tune]` table of a spec: a seeded Optuna search over `param` on the spec's seeds (the
    training seeds), the `finalists` best trials and the base configuration re-flown on
    `heldout_seeds`. `batch` trials are asked at once and flown in parallel; the batch size, not
    the number of workers, fixes the sequence of trials."""

    sampler: str = "tpe"  # "tpe" (Optuna's TPESampler) or "cmaes" (CmaEsSampler)
    trials: int = 40
    batch: int = 4  # trials per round (flown together)
    seed: int = 0  # the sampler's seed
    heldout_seeds: tuple[int, ...] = (100, 101, 102, 103, 104)
    finalists: int = 3  # best training trials re-flown on the held-out seeds
    objective: str = "error_mean_m"  # mean over the runs of a trial of: error_mean_m or error_max_m
    param: tuple[SearchParam, ...] = ()

    def __post_init__(self) -> None:
        choice("sampler", self.sampler, ("tpe", "cmaes"))
        object.__setattr__(self, "trials", integer("trials", self.trials, 1, 100000))
        object.__setattr__(self, "batch", integer("batch", self.batch, 1, 1024))
        object.__setattr__(self, "seed", integer("seed", self.seed, 0))
        object.__setattr__(self, "heldout_seeds", _seeds("heldout_seeds", self.heldout_seeds))
        object.__setattr__(self, "finalists", integer("finalists", self.finalists, 1, 100))
        choice("objective", self.objective, ("error_mean_m", "error_max_m"))
        if not isinstance(self.param, tuple) or not self.param:
            raise bad("param", self.param, "must be one or more [[tune.param]] tables")
        for i, p in enumerate(self.param):
            instance(f"param[{i}]", p, SearchParam)
        seen = [p.name for p in self.param]
        if len(set(seen)) != len(seen):
            raise bad("param", seen, "a parameter is given twice")


@dataclass(frozen=True)
class SweepSpec(Params):
    """A sweep (module docstring). `config` is the array of tables `[[config]]` (`Variant`)."""

    name: str = ""  # default: the file's name
    description: str = ""
    controllers: tuple[str, ...] = ("mppi",)
    trajectories: tuple[str, ...] = ()  # default: the paper's four (none with scenes)
    scenes: tuple[str, ...] = ()
    faults: tuple[str, ...] = ("none",)
    seeds: tuple[int, ...] = (0,)
    loops: float = 3.0
    config: tuple[Variant, ...] = (Variant(),)
    tune: TuneSpec | None = None

    def __post_init__(self) -> None:
        import quadmppi as qm
        from ..sim import faults as fl
        from ..world.scenes import NAMES as SCENES

        for k in ("name", "description"):
            if not isinstance(getattr(self, k), str):
                raise bad(k, getattr(self, k), "must be a string")
        object.__setattr__(self, "controllers", names("controllers", self.controllers, CONTROLLERS))
        if not self.controllers:
            raise bad("controllers", self.controllers, f"must name one or more of {', '.join(CONTROLLERS)}")
        object.__setattr__(self, "trajectories", names("trajectories", self.trajectories, qm.trajectories.NAMES))
        object.__setattr__(self, "scenes", _names_or_files("scenes", self.scenes, SCENES))
        object.__setattr__(self, "faults", _names_or_files("faults", self.faults, fl.NAMES))
        if not self.faults:
            raise bad("faults", self.faults, 'must name one or more faults ("none": the nominal plant)')
        object.__setattr__(self, "seeds", _seeds("seeds", self.seeds))
        object.__setattr__(self, "loops", finite("loops", self.loops, lo=0.0, hi=1000.0, strict=True))
        if not isinstance(self.config, tuple) or not self.config:
            raise bad("config", self.config, "must be one or more [[config]] tables")
        for i, v in enumerate(self.config):
            instance(f"config[{i}]", v, Variant)
        instance("tune", self.tune, TuneSpec, optional=True)
        seen = [v.name for v in self.config]
        if len(set(seen)) != len(seen):
            raise bad("config", seen, "two configs have the same name")
        if self.scenes:
            if self.trajectories:
                raise bad("trajectories", self.trajectories, "must be empty with scenes (each scene names its own)")
            if set(self.controllers) != {"mppi"}:
                raise bad("controllers", self.controllers, 'must be ["mppi"] with scenes (only MPPI knows obstacles)')
            if self.faults != ("none",):
                raise bad("faults", self.faults, 'must be ["none"] with scenes (scene runs fly the nominal plant)')
        elif not self.trajectories:
            object.__setattr__(self, "trajectories", tuple(qm.trajectories.NAMES))

    @classmethod
    def named(cls, path) -> "SweepSpec":
        """The spec in the file at `path`, its name defaulting to the file's stem."""
        spec = cls.load(path)
        return spec if spec.name else spec.replace(name=Path(path).stem)

    @property
    def flies_mppi(self) -> bool:
        return any(c in MPPI_CONTROLLERS for c in self.controllers)


def _resolve(path: str, folder: Path) -> Path:
    p = Path(path)
    return p if p.is_absolute() else folder / p


def configs(spec: SweepSpec, folder: str | os.PathLike = ".") -> dict:
    """{name: MPPIConfig} of the spec's `[[config]]` tables (seed 0; `run` sets each run's)."""
    from ..mppi import MPPIConfig
    from .obstacles import obstacle_config

    folder = Path(folder)
    out: dict = {}
    for i, v in enumerate(spec.config):
        where = f"config[{i}]"
        if v.base in out:
            base = out[v.base]
        elif v.base == "default":
            base = MPPIConfig()
        elif v.base == "paper":
            base = MPPIConfig.paper()
        elif v.base == "obstacles":
            base = obstacle_config()
        elif v.base.endswith(".toml"):
            base = MPPIConfig.load(_resolve(v.base, folder))
        else:
            raise bad(f"{where}.base", v.base, f"expected {', '.join(BASES)}, an earlier config's name "
                                                f"({', '.join(out) or 'none yet'}) or a .toml file")
        cfg = MPPIConfig.from_dict({**base.to_dict(), **{k: _plain_value(x) for k, x in v.changes.items()}},
                                   section=f"{where}.changes")
        out[v.name] = cfg.replace(seed=0)
    return out


def _plain_value(v):
    return list(v) if isinstance(v, tuple) else v
