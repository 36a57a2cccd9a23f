"""Timed waypoints (arrays or a CSV file) smoothed into a trajectory with derivatives to snap.

Through waypoints (t_i, p_i, ψ_i) an interpolating septic B-spline (degree 7, C⁶) is
fitted per coordinate of [x, y, z, ψ], with v = a = j = 0 at both ends (3 conditions each
end: n + 6 coefficients for n points; for 2 points this is the rest-to-rest septic).
Zero jerk at the ends means the reference starts and ends hovering (ω = 0, level
attitude), so a vehicle at rest at the first waypoint starts exactly on it. Times are
shifted so the trajectory starts at t = 0; before 0 it holds the first waypoint, after
`period` = t_last − t_first the last one. Yaw waypoints are unwrapped (a step from 3.1
to −3.1 rad turns 0.08 rad, not 6.2).

CSV format: columns ``t, x, y, z`` and optionally ``yaw`` [s, m, m, m, rad], separated by
commas (or whitespace); an optional header ``t,x,y,z[,yaw]`` as the first row; ``#``
starts a comment; blank lines are ignored.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from scipy.interpolate import make_interp_spline

from .trajectory import FlatOutput, Trajectory

__all__ = ["WaypointTrajectory"]

_DEGREE = 7
_REST = [(1, np.zeros(4)), (2, np.zeros(4)), (3, np.zeros(4))]  # v = a = j = 0 for x, y, z, ψ
_HEADER = ("t", "x", "y", "z", "yaw")


class WaypointTrajectory(Trajectory):
    """A smooth (C⁶ septic spline) trajectory through timed waypoints, at rest at both ends.

    times (n,) strictly increasing [s], n ≥ 2; points (n, 3) [m]; yaw (n,) [rad] or None
    (yaw 0). Attributes: `times` (shifted to start at 0), `points`, `yaw_points`,
    `t_offset` (the first original time), `period`, `name`, `source` (CSV path or None).
    """

    def __init__(self, times, points, yaw=None, name: str = "waypoints", source: str | None = None) -> None:
        t = np.asarray(times, dtype=np.float64)
        pts = np.asarray(points, dtype=np.float64)
        if t.ndim != 1 or t.shape[0] < 2:
            raise ValueError(f"{name}: times has shape {t.shape}: need a 1-D array of at least 2 waypoint times")
        if pts.shape != (t.shape[0], 3):
            raise ValueError(f"{name}: points has shape {pts.shape}: expected ({t.shape[0]}, 3) to match times")
        yw = np.zeros(t.shape[0]) if yaw is None else np.asarray(yaw, dtype=np.float64)
        if yw.shape != t.shape:
            raise ValueError(f"{name}: yaw has shape {yw.shape}: expected {t.shape} to match times")
        for label, x in (("times", t), ("points", pts), ("yaw", yw)):
            if not np.isfinite(x).all():
                raise ValueError(f"{name}: {label} contains NaN or inf")
        dt = np.diff(t)
        if (dt <= 0).any():
            i = int(np.argmax(dt <= 0)) + 1
            raise ValueError(f"{name}: times must be strictly increasing (times[{i}] = {t[i]!r} <= times[{i - 1}] = {t[i - 1]!r})")

        self.name = name
        self.source = source
        self.t_offset = float(t[0])
        self.times = t - t[0]
        self.points = pts.copy()
        self.yaw_points = np.unwrap(yw)
        self.period = float(self.times[-1])
        for x in (self.times, self.points, self.yaw_points):
            x.flags.writeable = False
        data = np.column_stack([self.points, self.yaw_points])  # (n, 4): x, y, z, ψ
        self._spline = make_interp_spline(self.times, data, k=_DEGREE, bc_type=(_REST, _REST))
        self._derivs = [self._spline] + [self._spline.derivative(nu) for nu in range(1, 5)]

    @classmethod
    def from_csv(cls, path: str | os.PathLike, name: str | None = None) -> "WaypointTrajectory":
        """Load timed waypoints from a CSV file (format in the module docstring).

        Raises ValueError with one line ``<path>: line <k>: <problem>`` for a missing file,
        a bad header, a wrong number of columns (4 or 5, the same on every row), a
        non-numeric or non-finite field, times not strictly increasing, or fewer than 2
        waypoints.
        """
        path = Path(path)
        times, pts, yaws = _read_csv(path)
        return cls(times, pts, yaws, name=name or path.stem, source=str(path))

    def flat(self, times: np.ndarray) -> FlatOutput:
        """Spline value and derivatives to snap at `times`; held (derivatives 0) outside [0, period]."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        tc = np.clip(t, 0.0, self.period)
        out = [d(tc) for d in self._derivs]  # each (n, 4)
        outside = (t < 0.0) | (t > self.period)
        if outside.any():
            for d in out[1:]:
                d[outside] = 0.0
        p, v, a, j, s = (d[:, :3] for d in out)
        return p, v, a, j, s, out[0][:, 3], out[1][:, 3], out[2][:, 3]

    def __repr__(self) -> str:
        return f"WaypointTrajectory(name={self.name!r}, waypoints={self.times.shape[0]}, period={self.period:.4g})"


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Parse and validate the waypoint CSV; one-line ValueError naming file and line."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ValueError(f"{path}: waypoint file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read waypoint file ({type(e).__name__}: {e})") from None

    rows: list[tuple[int, list[float]]] = []
    ncol = None
    first = True
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split(",")] if "," in line else line.split()
        if first:
            first = False
            if not any(_is_number(f) for f in fields):  # header row
                names = tuple(f.lower() for f in fields)
                if names not in (_HEADER[:4], _HEADER):
                    raise ValueError(f"{path}: line {lineno}: header {','.join(fields)!r}: expected 't,x,y,z' or 't,x,y,z,yaw'")
                ncol = len(names)
                continue
        if len(fields) not in (4, 5):
            raise ValueError(
                f"{path}: line {lineno}: {len(fields)} columns: expected 4 (t,x,y,z) or 5 (t,x,y,z,yaw)"
            )
        if ncol is None:
            ncol = len(fields)
        elif len(fields) != ncol:
            raise ValueError(f"{path}: line {lineno}: {len(fields)} columns: expected {ncol} like the rows before")
        vals = []
        for col, f in zip(_HEADER, fields):
            try:
                x = float(f)
            except ValueError:
                raise ValueError(f"{path}: line {lineno}: {col} = {f!r} is not a number") from None
            if not math.isfinite(x):
                raise ValueError(f"{path}: line {lineno}: {col} = {f!r} is not finite")
            vals.append(x)
        if rows and vals[0] <= rows[-1][1][0]:
            raise ValueError(
                f"{path}: line {lineno}: t = {vals[0]:g} is not after the previous waypoint's t = "
                f"{rows[-1][1][0]:g} (line {rows[-1][0]}): times must be strictly increasing"
            )
        rows.append((lineno, vals))

    if not rows:
        raise ValueError(f"{path}: line {max(1, len(text.splitlines()))}: no waypoint rows before the end of the file (need at least 2 rows t,x,y,z[,yaw])")
    if len(rows) < 2:
        raise ValueError(f"{path}: line {rows[0][0]}: only 1 waypoint: need at least 2")
    data = np.array([v for _, v in rows])
    return data[:, 0], data[:, 1:4], (data[:, 4] if data.shape[1] == 5 else None)


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
