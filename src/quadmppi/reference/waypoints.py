"""Waypoints (arrays or a CSV file) flown as given: piecewise polynomials through them.

Between consecutive waypoints i → i+1 one polynomial of degree 9 per coordinate of [x, y, z, ψ]
meets position, velocity, acceleration, jerk and snap at both ends (10 conditions), so the
reference is C⁴ (snap continuous: the body rates' derivative too) and passes every waypoint
at its time. At the knots j = s = 0 and

    v_i = c_i (p_{i+1} − p_{i−1}) / (t_{i+1} − t_{i−1}),
    a_i = c_i · 2 [(p_{i+1} − p_i)/Δt_{i+1} − (p_i − p_{i−1})/Δt_i] / (Δt_i + Δt_{i+1}),
    c_i = max(0, d_in · d_out)   (the cosine of the turn at waypoint i, d the unit directions),

the central differences of the waypoints, scaled down by the turn: through a straight run of
waypoints the vehicle keeps its speed, at a corner of 90° or sharper it stops (c_i = 0), so the
reference stays on the polyline there instead of swinging out (a C⁶ interpolating spline
through five corners of a 6 m square went 2.95 m outside it). The first and last waypoints are
at rest (v = a = j = s = 0): the reference starts and ends hovering. Yaw uses the same rule on
the unwrapped angles (no turn factor).

Times: given (the CSV's `t` column), or allocated from a speed and an acceleration limit
(`WaypointTrajectory.timed`, and a CSV with columns x, y, z[, yaw] only): each segment starts
at its length over the speed and is stretched until its own peak speed and acceleration are
within the limits. Given times are kept; whether the vehicle can fly them is
`reference.feasibility.check`'s business (it names where and by how much).

Yaw is in radians: waypoints whose yaw jumps by more than π between neighbours in a way no
wrap explains (|Δψ| > π and more than π/2 from a multiple of 2π), or whose |ψ| exceeds 2π, are
refused as likely degrees. Wraps are unwrapped (3.1 → −3.1 rad turns 0.08 rad, not 6.2).

The trajectory is one pass: before t = 0 it holds the first waypoint, after `period` the last.
A closed path (last waypoint = first) can be repeated: `repeated(k)` is k passes through it.

CSV format: columns ``t, x, y, z`` and optionally ``yaw`` [s, m, m, m, rad], or ``x, y, z``
[, ``yaw``] with a header naming them (times allocated); separated by commas (or whitespace);
an optional header as the first row (required for the timeless form); ``#`` starts a comment;
blank lines are ignored.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .trajectory import FlatOutput, Trajectory

__all__ = ["WaypointTrajectory"]

_DEGREE = 9
_HEADER = ("t", "x", "y", "z", "yaw")
_ORDERS = 5  # position … snap
MAX_CSV = 16 << 20  # bytes: the largest waypoint file read (10 min at 100 Hz is about 3 MB)
MAX_DURATION = 86400.0  # s: the longest waypoint path (a day; sampling a longer one exhausts memory)
MAX_REPEATED = 1_000_000  # waypoints of `repeated(k)`


def _hermite_matrix() -> np.ndarray:
    """Rows: d^k/du^k of [1, u, …, u⁹] at u = 0 (k = 0…4), then at u = 1; a segment is fitted in
    u = τ / T ∈ [0, 1] (well conditioned for any T), so the k-th condition is scaled by T^k."""
    M = np.zeros((2 * _ORDERS, _DEGREE + 1))
    for k in range(_ORDERS):
        M[k, k] = math.factorial(k)
        for m in range(k, _DEGREE + 1):
            M[_ORDERS + k, m] = math.factorial(m) / math.factorial(m - k)
    return M


def _exact_inverse(M: np.ndarray) -> np.ndarray:
    """The inverse of an integer matrix by Gauss–Jordan in exact fractions, rounded once."""
    from fractions import Fraction

    n = M.shape[0]
    A = [[Fraction(int(round(M[i, j]))) for j in range(n)] + [Fraction(int(i == j)) for j in range(n)]
         for i in range(n)]
    for col in range(n):
        piv = next(r for r in range(col, n) if A[r][col] != 0)
        A[col], A[piv] = A[piv], A[col]
        inv = 1 / A[col][col]
        A[col] = [x * inv for x in A[col]]
        for r in range(n):
            if r != col and A[r][col] != 0:
                f = A[r][col]
                A[r] = [x - f * y for x, y in zip(A[r], A[col])]
    return np.array([[float(x) for x in row[n:]] for row in A])


_HERMITE_INV = _exact_inverse(_hermite_matrix())  # the conditions → coefficients map, exact to rounding


def _knot_derivatives(times: np.ndarray, data: np.ndarray, turn: bool) -> tuple[np.ndarray, np.ndarray]:
    """(v, a) at every waypoint by the rule of the module docstring; zero at both ends."""
    n = data.shape[0]
    v = np.zeros_like(data)
    a = np.zeros_like(data)
    if n < 3:
        return v, a
    dt = np.diff(times)
    dp = np.diff(data, axis=0)
    c = np.ones(n - 2)
    if turn:
        seg = dp[:, 0:3]
        length = np.linalg.norm(seg, axis=1)
        unit = np.divide(seg, length[:, None], out=np.zeros_like(seg), where=length[:, None] > 0)
        c = 0.5 * (1.0 + np.clip(np.einsum("ij,ij->i", unit[:-1], unit[1:]), -1.0, 1.0))
        c[(length[:-1] == 0) | (length[1:] == 0)] = 0.0  # a repeated waypoint: a stop
    v[1:-1] = c[:, None] * (data[2:] - data[:-2]) / (times[2:] - times[:-2])[:, None]
    slope = dp / dt[:, None]
    a[1:-1] = c[:, None] * 2.0 * (slope[1:] - slope[:-1]) / (dt[:-1] + dt[1:])[:, None]
    return v, a


def check_yaw_radians(yaw: np.ndarray, name: str) -> None:
    """Refuse yaw waypoints that look like degrees (module docstring)."""
    if yaw.size and np.abs(yaw).max() > 2 * math.pi + 1e-9:
        i = int(np.argmax(np.abs(yaw)))
        raise ValueError(f"{name}: yaw[{i}] = {yaw[i]:g}: beyond ±2π; yaw is in radians (degrees? "
                         f"{yaw[i]:g}° = {math.radians(yaw[i]):.4f} rad)")
    d = np.diff(yaw)
    wrap = np.abs(np.abs(d) - 2 * math.pi * np.round(np.abs(d) / (2 * math.pi)))
    bad = (np.abs(d) > math.pi) & (wrap > math.pi / 2)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}: yaw jumps from {yaw[i]:g} to {yaw[i + 1]:g} between waypoints {i} and {i + 1}, "
                         "more than π and not a wrap; yaw is in radians (degrees?)")


class WaypointTrajectory(Trajectory):
    """A reference through waypoints, flown as given (module docstring).

    times (n,) strictly increasing [s], n ≥ 2; points (n, 3) [m]; yaw (n,) [rad] or None
    (yaw 0). Attributes: `times` (shifted to start at 0), `points`, `yaw_points`,
    `t_offset` (the first original time), `period` (one pass), `name`, `source` (CSV path or
    None), `closed` (the last waypoint is the first).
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
        check_yaw_radians(yw, name)
        if t[-1] - t[0] > MAX_DURATION:
            raise ValueError(f"{name}: times span {t[-1] - t[0]:g} s (times[0] = {float(t[0])!r}, "
                             f"times[{t.shape[0] - 1}] = {float(t[-1])!r}): a waypoint path lasts at most "
                             f"{MAX_DURATION:g} s")

        self.name = name
        self.source = source
        self.allocation: dict | None = None  # {speed, accel} when the times were allocated (`timed`)
        self.t_offset = float(t[0])
        self.times = t - t[0]
        self.points = pts.copy()
        self.yaw_points = np.unwrap(yw)
        self.period = float(self.times[-1])
        self.closed = bool(np.allclose(pts[0], pts[-1], atol=1e-9) and
                           abs(math.remainder(yw[-1] - yw[0], 2 * math.pi)) < 1e-9)
        for x in (self.times, self.points, self.yaw_points):
            x.flags.writeable = False
        with np.errstate(over="ignore", invalid="ignore"):
            self._coeffs = self._fit(self.times, self.points, self.yaw_points)
        if not np.isfinite(self._coeffs).all():
            raise ValueError(f"{name}: the polynomials through these waypoints overflow (coordinates or speeds "
                             "beyond floating point)")

    @staticmethod
    def _fit(times: np.ndarray, points: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(segments, 5 orders, 10 coefficients, 4 channels): the k-th τ-derivative of each segment's
        polynomial, as coefficients of powers of u = τ / T."""
        vp, ap = _knot_derivatives(times, points, turn=True)
        vy, ay = _knot_derivatives(times, yaw[:, None], turn=False)
        data = np.column_stack([points, yaw])
        v = np.column_stack([vp, vy])
        a = np.column_stack([ap, ay])
        zero = np.zeros(4)
        S = times.shape[0] - 1
        coeffs = np.zeros((S, _ORDERS, _DEGREE + 1, 4))
        for i in range(S):
            T = times[i + 1] - times[i]
            rhs = np.stack([data[i], T * v[i], T * T * a[i], zero, zero,
                            data[i + 1], T * v[i + 1], T * T * a[i + 1], zero, zero])
            c = _HERMITE_INV @ rhs  # (10, 4), in u = τ / T
            for k in range(_ORDERS):
                coeffs[i, k] = c / T ** k  # d^k/dτ^k = T^−k d^k/du^k
                c = np.vstack([c[1:] * np.arange(1, c.shape[0])[:, None], np.zeros((1, 4))])
        return coeffs

    @classmethod
    def timed(cls, points, yaw=None, speed: float = 2.0, accel: float = 3.0, name: str = "waypoints",
              source: str | None = None) -> "WaypointTrajectory":
        """Waypoints without times: durations allocated so that each segment's peak speed and
        acceleration stay within `speed` [m/s] and `accel` [m/s²] (module docstring)."""
        for label, lim in (("speed", speed), ("accel", accel)):
            if not (isinstance(lim, (int, float)) and math.isfinite(lim) and lim > 0):
                raise ValueError(f"{label} = {lim!r}: must be a finite number > 0")
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
            raise ValueError(f"{name}: points has shape {pts.shape}: need (n >= 2, 3)")
        with np.errstate(over="ignore", invalid="ignore"):  # beyond floating point: refused below (times inf)
            length = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        yaw_arr = np.zeros(pts.shape[0]) if yaw is None else np.unwrap(np.asarray(yaw, dtype=np.float64))
        turn = np.abs(np.diff(yaw_arr))
        T = np.maximum(np.maximum(length / speed, np.sqrt(length / accel)), np.maximum(turn / 1.0, 0.2))
        for _ in range(60):
            traj = cls(np.concatenate([[0.0], np.cumsum(T)]), pts, yaw, name=name, source=source)
            traj.allocation = {"speed": float(speed), "accel": float(accel)}
            grow = traj._segment_peaks(speed, accel)
            if grow.max() <= 1.0 + 1e-3:
                return traj
            T *= np.maximum(grow, 1.0) ** 0.7  # damped: the neighbours' knot speeds change with T
        return traj

    def _segment_peaks(self, speed: float, accel: float) -> np.ndarray:
        """Per segment: max(peak speed / speed, √(peak acceleration / accel)) (sampled)."""
        out = np.empty(self.times.shape[0] - 1)
        for i in range(out.shape[0]):
            t = np.linspace(self.times[i], self.times[i + 1], 41)
            _, v, a, *_ = self.flat(t)
            out[i] = max(np.linalg.norm(v, axis=1).max() / speed, math.sqrt(np.linalg.norm(a, axis=1).max() / accel))
        return out

    def repeated(self, passes: int) -> "WaypointTrajectory":
        """`passes` passes through a closed path (the waypoint joining two passes is flown through)."""
        if not (isinstance(passes, int) and passes >= 1):
            raise ValueError(f"passes = {passes!r}: must be an integer >= 1")
        if passes == 1:
            return self
        if not self.closed:
            raise ValueError(f"{self.name}: the path ends at {self.points[-1].tolist()}, not where it starts "
                             f"({self.points[0].tolist()}): it is flown once; repeat only a closed path")
        n = self.times.shape[0]
        if passes * self.period > MAX_DURATION or passes * (n - 1) > MAX_REPEATED:
            raise ValueError(f"passes = {passes}: {passes} × {self.period:g} s ({passes} × {n - 1} waypoints) of "
                             f"{self.name}; a waypoint path lasts at most {MAX_DURATION:g} s and repeats to at most "
                             f"{MAX_REPEATED} waypoints")
        times = np.concatenate([self.times[: n - 1] + k * self.period for k in range(passes)] + [[passes * self.period]])
        pts = np.concatenate([self.points[: n - 1]] * passes + [self.points[-1:]])
        yaw = np.concatenate([self.yaw_points[: n - 1] + k * (self.yaw_points[-1] - self.yaw_points[0])
                              for k in range(passes)] + [[self.yaw_points[0] + passes * (self.yaw_points[-1] -
                                                                                         self.yaw_points[0])]])
        out = WaypointTrajectory(times, pts, yaw, name=self.name, source=self.source)
        out.allocation = self.allocation
        return out

    @classmethod
    def from_csv(cls, path: str | os.PathLike, name: str | None = None, speed: float = 2.0,
                 accel: float = 3.0) -> "WaypointTrajectory":
        """Load waypoints from a CSV file (format in the module docstring); a file without a `t`
        column gets its times from `speed` [m/s] and `accel` [m/s²] (`timed`).

        Raises ValueError with one line ``<path>: line <k>: <problem>`` for a missing file, one
        over MAX_CSV bytes, times spanning more than MAX_DURATION,
        a bad header, a wrong number of columns (the same on every row), a non-numeric or
        non-finite field, times not strictly increasing, or fewer than 2 waypoints; and for
        yaw that looks like degrees.
        """
        path = Path(path)
        times, pts, yaws = _read_csv(path)
        if times is None:
            return cls.timed(pts, yaws, speed=speed, accel=accel, name=name or path.stem, source=str(path))
        return cls(times, pts, yaws, name=name or path.stem, source=str(path))

    def flat(self, times: np.ndarray) -> FlatOutput:
        """Polynomial value and derivatives to snap at `times`; held (derivatives 0) outside [0, period]."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        tc = np.clip(t, 0.0, self.period)
        seg = np.clip(np.searchsorted(self.times, tc, side="right") - 1, 0, self.times.shape[0] - 2)
        u = (tc - self.times[seg]) / np.diff(self.times)[seg]
        powers = u[:, None] ** np.arange(_DEGREE + 1)  # (n, 10)
        out = [np.einsum("nm,nmc->nc", powers, self._coeffs[seg, k]) for k in range(_ORDERS)]  # each (n, 4)
        ends = np.column_stack([self.points, self.yaw_points])
        out[0][t <= 0.0] = ends[0]  # exactly the waypoints at and beyond the ends
        out[0][t >= self.period] = ends[-1]
        outside = (t < 0.0) | (t > self.period)
        if outside.any():
            for d in out[1:]:
                d[outside] = 0.0
        p, v, a, j, s = (d[:, :3] for d in out)
        return FlatOutput(p, v, a, j, s, out[0][:, 3], out[1][:, 3], out[2][:, 3])

    def __repr__(self) -> str:
        return f"WaypointTrajectory(name={self.name!r}, waypoints={self.times.shape[0]}, period={self.period:.4g})"


def _read_csv(path: Path) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None]:
    """Parse and validate the waypoint CSV; one-line ValueError naming file and line. Times are
    None for the timeless form (header x,y,z[,yaw])."""
    try:
        size = path.stat().st_size
        if size > MAX_CSV:
            raise ValueError(f"{path}: {size} bytes: a waypoint file must be at most {MAX_CSV} bytes")
        text = path.read_text()
    except FileNotFoundError:
        raise ValueError(f"{path}: waypoint file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read waypoint file ({type(e).__name__}: {e})") from None

    rows: list[tuple[int, list[float]]] = []
    columns = None  # the column names, once known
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
                if names not in (_HEADER[:4], _HEADER, _HEADER[1:4], _HEADER[1:]):
                    raise ValueError(f"{path}: line {lineno}: header {','.join(fields)!r}: expected 't,x,y,z', "
                                     "'t,x,y,z,yaw', or without t ('x,y,z[,yaw]': times from speed and "
                                     "acceleration limits)")
                columns = names
                continue
        if columns is None:
            if len(fields) not in (4, 5):
                raise ValueError(
                    f"{path}: line {lineno}: {len(fields)} columns: expected 4 (t,x,y,z) or 5 (t,x,y,z,yaw)"
                )
            columns = _HEADER[:len(fields)]
        elif len(fields) != len(columns):
            raise ValueError(f"{path}: line {lineno}: {len(fields)} columns: expected {len(columns)} "
                             f"({','.join(columns)})")
        vals = []
        for col, f in zip(columns, fields):
            try:
                x = float(f)
            except ValueError:
                raise ValueError(f"{path}: line {lineno}: {col} = {f!r} is not a number") from None
            if not math.isfinite(x):
                raise ValueError(f"{path}: line {lineno}: {col} = {f!r} is not finite")
            vals.append(x)
        if columns[0] == "t" and rows and vals[0] <= rows[-1][1][0]:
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
    timed = columns[0] == "t"
    t = data[:, 0] if timed else None
    xyz = data[:, 1:4] if timed else data[:, 0:3]
    yaw_col = 4 if timed else 3
    return t, xyz, (data[:, yaw_col] if data.shape[1] > yaw_col else None)


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
