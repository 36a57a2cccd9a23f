"""Reference trajectories: flat outputs p(t) to snap and ψ(t), and full reference states.

`trajectories.get(name)` gives the paper's four trajectories (Fig. 5, Table III);
`WaypointTrajectory.from_csv(path)` waypoints flown as given (timed, or timed from speed and
acceleration limits); `load_trajectory(name_or_path)` either. `Trajectory.flat(times)` returns a
`FlatOutput` (p, v, a, j, s, yaw, yaw_rate, yaw_acc) and `Trajectory.sample(times)` a
`ReferenceSample` with `.state` (n, 13), `.thrust`, `.body_rates` by differential flatness;
`feasibility.check(traj, vehicle)` what the reference asks beyond the vehicle's limits;
`LeadIn(traj, start)` the trajectory flown from rest.
"""
from __future__ import annotations

import os

from . import builtin as trajectories
from .builtin import ALL_NAMES, NAMES, HarmonicTrajectory
from .flatness import flat_to_state, quat_to_rot, rot_to_quat
from .trajectory import FlatOutput, ReferenceSample, Trajectory
from .waypoints import WaypointTrajectory

__all__ = [
    "FlatOutput",
    "NAMES",
    "HarmonicTrajectory",
    "ReferenceSample",
    "Trajectory",
    "WaypointTrajectory",
    "flat_to_state",
    "load_trajectory",
    "quat_to_rot",
    "rot_to_quat",
    "trajectories",
]


def load_trajectory(name_or_path: str | os.PathLike) -> Trajectory:
    """A built-in trajectory by name, or a waypoint CSV by a path ending in ``.csv``."""
    if isinstance(name_or_path, str) and name_or_path in ALL_NAMES:
        return trajectories.get(name_or_path)
    if isinstance(name_or_path, (str, os.PathLike)) and os.fspath(name_or_path).lower().endswith(".csv"):
        return WaypointTrajectory.from_csv(name_or_path)
    raise ValueError(
        f"unknown trajectory {name_or_path!r}: expected one of {', '.join(ALL_NAMES)} or a path to a .csv waypoint file"
    )
