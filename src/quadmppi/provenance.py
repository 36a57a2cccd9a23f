"""How a result was made: the provenance record every FlightLog and every `--json` carries.

A record is a plain dict (JSON-ready): the command line (when the `quadmppi` command runs,
else None), the package versions, the seed, the controller with its whole configuration, the
vehicle, the plant and fault settings, the scene (name and content hash) and the trajectory
(name and, for one read from a file, the file's hash). Dataclasses become dicts of their
fields (`dataclasses.asdict`), tuples lists, and numbers that JSON cannot hold (inf, NaN) the
strings "inf", "-inf", "nan", so that the record is strict JSON.

    record(controller, trajectory, seed=0, scene=scene, plant=PlantParams())  # what sim.fly stores
    with command_line(["fly", "circle"]): ...                                  # what the CLI does
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import platform
import shlex
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

__all__ = ["command_line", "current_command_line", "dumps", "plain", "record", "run_record", "scene_record",
           "sha256_file", "trajectory_record", "version"]

_COMMAND_LINE: list[str | None] = [None]  # the running `quadmppi` command, set by `command_line`


def version() -> str:
    """quadmppi's version: the installed distribution's, else `quadmppi.__version__`."""
    try:
        from importlib.metadata import PackageNotFoundError, version as dist_version

        return dist_version("quadmppi")
    except PackageNotFoundError:
        import quadmppi

        return str(getattr(quadmppi, "__version__", "unknown"))


@contextmanager
def command_line(argv: list[str] | None = None) -> Iterator[str]:
    """While the block runs, records made carry this command line: ``quadmppi`` and `argv`
    (default sys.argv[1:]), shell-quoted. The CLI's `main` runs its command inside it."""
    args = sys.argv[1:] if argv is None else list(argv)
    text = shlex.join(["quadmppi", *map(str, args)])
    before = _COMMAND_LINE[0]
    _COMMAND_LINE[0] = text
    try:
        yield text
    finally:
        _COMMAND_LINE[0] = before


def current_command_line() -> str | None:
    """The command line of the running `quadmppi` command, or None outside it (library use)."""
    return _COMMAND_LINE[0]


def plain(value: Any) -> Any:
    """`value` as JSON-ready data: dataclasses as dicts of their fields, tuples and arrays as
    lists, numpy scalars as numbers, paths as strings, inf/NaN as "inf"/"-inf"/"nan"."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, "tolist") and callable(value.tolist):  # numpy arrays and scalars
        return plain(value.tolist())
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else ("nan" if math.isnan(value) else ("inf" if value > 0 else "-inf"))
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return repr(value)


def sha256_file(path: str | os.PathLike) -> str | None:
    """Hex sha256 of a file's bytes, or None when it cannot be read."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def _sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def scene_record(scene) -> dict | None:
    """{name, sha256 of its TOML (`Scene.to_toml`), vehicle_radius, trajectory}; None for no scene."""
    if scene is None:
        return None
    rec: dict[str, Any] = {"name": str(getattr(scene, "name", type(scene).__name__))}
    to_toml = getattr(scene, "to_toml", None)
    rec["sha256"] = _sha256_text(to_toml()) if callable(to_toml) else None
    rec["vehicle_radius"] = plain(getattr(scene, "vehicle_radius", None))
    rec["trajectory"] = getattr(scene, "trajectory", None)
    return rec


def trajectory_record(trajectory) -> dict:
    """{name, type, period, source, sha256}: source is the file a trajectory was read from
    (`.source`, e.g. a waypoint CSV) and sha256 that file's hash; both None for a built-in one."""
    source = getattr(trajectory, "source", None)
    return {
        "name": str(getattr(trajectory, "name", type(trajectory).__name__)),
        "type": type(trajectory).__name__,
        "period": plain(getattr(trajectory, "period", None)),
        "source": os.fspath(source) if source is not None else None,
        "sha256": sha256_file(source) if source is not None else None,
        "allocation": plain(getattr(trajectory, "allocation", None)),  # waypoints timed from limits
    }


def _inner(controller):
    """The controller itself, or the one a wrapper (`.ctrl`, e.g. the obstacle runs' snapshot) drives."""
    inner = getattr(controller, "ctrl", None)
    return inner if inner is not None and hasattr(inner, "step") else controller


def controller_record(controller) -> dict:
    """{name, type, vehicle, scene, and its parameters}: `config` (MPPIConfig), `gains` (SE3Gains)
    or `params` (MPCParams), each as the dict of its fields; `backend` where it has one."""
    c = _inner(controller)
    rec: dict[str, Any] = {"name": str(getattr(controller, "name", type(controller).__name__)),
                           "type": type(c).__name__}
    for attr in ("config", "gains", "params"):
        value = getattr(c, attr, None)
        if dataclasses.is_dataclass(value):
            rec[attr] = plain(value)
    if hasattr(c, "backend"):
        rec["backend"] = plain(c.backend)
    rec["vehicle"] = plain(getattr(c, "vehicle", None))
    if hasattr(c, "scene"):
        rec["scene"] = scene_record(c.scene)  # the scene the controller avoids (None: free space)
    return rec


def plant_record(plant) -> dict | None:
    """{params: PlantParams as a dict, fault_toml: its fault file (`sim.faults.dumps`: what differs
    from the nominal plant; "" for the nominal one)}; None for no plant (a real vehicle)."""
    if plant is None:
        return None
    params = getattr(plant, "params", plant)  # a Plant or its PlantParams
    from .sim import faults

    try:
        toml = faults.dumps(params).strip("\n")
        toml = toml + "\n" if toml else ""
    except (TypeError, ValueError, AttributeError):  # not a PlantParams
        toml = None
    return {"params": plain(params), "fault_toml": toml}


def run_record(seed: int | None = None, **extra: Any) -> dict:
    """The part every record has: command line, versions, seed; `extra` entries added as plain data."""
    import numpy as np

    try:
        import numba

        numba_version = numba.__version__
    except ImportError:  # pragma: no cover
        numba_version = None
    rec: dict[str, Any] = {
        "command_line": current_command_line(),
        "quadmppi_version": version(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba_version,
        "seed": seed,
    }
    rec.update({k: plain(v) for k, v in extra.items()})
    return rec


def record(controller, trajectory, seed: int | None = 0, scene=None, plant=None, **extra: Any) -> dict:
    """The provenance of one flight: `run_record` with the controller (its configuration and vehicle),
    the trajectory, the scene flown through and the plant (or None for a real vehicle)."""
    return run_record(seed, controller=controller_record(controller), trajectory=trajectory_record(trajectory),
                      scene=scene_record(scene), plant=plant_record(plant), **extra)


def dumps(rec: dict) -> str:
    """A record as one strict-JSON line (sorted keys, so equal records give equal text)."""
    return json.dumps(plain(rec), sort_keys=True, allow_nan=False, separators=(",", ":"))
