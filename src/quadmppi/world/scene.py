"""Scenes: the obstacles of the paper's Sec. IV-D (eq. 22), their TOML form and packed arrays.

A `Scene` holds spheres, vertical cylinders, oriented boxes, walls with rectangular
windows and one voxel occupancy grid, plus the vehicle radius r that inflates them all:
the vehicle, a ball of radius r, collides iff its centre is within r of an obstacle.
Spheres and cylinders may move (a `Motion`: velocity, path, sinusoid, pendulum).
`scene.packed()` is the tuple of plain arrays the kernels take for the static obstacles
(layout in `collision`), `scene.moving_packed()` the moving ones (layout in `moving`);
`collides`, `clearance` and `segment_collides` are the same queries, vectorised on the host,
at a time t when the scene has moving obstacles.
The TOML format is documented in docs/scenes.md.
"""
from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from .. import validation
from . import collision as col
from . import moving as mov

__all__ = ["Box", "Cylinder", "FieldError", "Motion", "PathMotion", "PendulumMotion", "Scene", "SinusoidMotion",
           "Sphere", "VelocityMotion", "VoxelGrid", "Wall", "Window"]

DEFAULT_VEHICLE_RADIUS = 0.25  # m
DEFAULT_WALL_THICKNESS = 0.2  # m
DEFAULT_MAX_CLEARANCE = 2.0  # m, where the grid's clearance saturates
MIN_SEGMENT_STEP = 0.02  # m, segment sub-sampling step when r is smaller
_TOL = 1e-9  # m, slack of containment checks
MAX_GRID_CELLS = 1 << 26  # cells of a voxel grid (406³; its distance field is 512 MiB)
MAX_FILE = 16 << 20  # bytes: the largest scene file read (the built-in forest is 12 kB)


# ---------------------------------------------------------------- validation
class FieldError(validation.FieldError):
    """A bad value of one field of a scene: str is ``scene '<source>': <field><detail>``, e.g.
    ``scene 'x.toml': obstacles.cylinder[2].radius = -1: must be a finite number > 0 [m]``."""

    @staticmethod
    def _head(source: str | None) -> str:
        return f"scene {source!r}: " if source is not None else ""


def _show(value: Any) -> str:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _bad(name: str, value: Any, allowed: str) -> FieldError:
    return FieldError(name, f" = {_show(value)}: {allowed}")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _real(name: str, value: Any, *, gt: float | None = None, ge: float | None = None, unit: str = "m") -> float:
    """A finite float, optionally > gt or ≥ ge (`validation.finite`, as a scene's FieldError)."""
    lo = gt if gt is not None else (ge if ge is not None else -math.inf)
    try:
        return validation.finite(name, value, lo=lo, strict=gt is not None, unit=f"[{unit}]")
    except validation.FieldError as e:
        raise FieldError(e.field, e.detail) from None


def _vector(name: str, value: Any, n: int, what: str) -> np.ndarray:
    """A read-only float64 vector of n finite numbers (what: e.g. '[x, y, z] [m]')."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or any(isinstance(v, (list, tuple)) for v in value):
        raise _bad(name, value, f"must be {n} finite numbers {what}")
    try:
        arr = np.array(validation.vector(name, value, n), dtype=np.float64)
    except validation.FieldError:
        raise _bad(name, value, f"must be {n} finite numbers {what}") from None
    arr.setflags(write=False)
    return arr


def _heights(obj: Any) -> None:
    """Validate and store obj.z_min < obj.z_max."""
    z0 = _real("z_min", obj.z_min)
    z1 = _real("z_max", obj.z_max)
    if not z1 > z0:
        raise _bad("z_max", obj.z_max, f"must be > z_min = {z0:g} [m]")
    object.__setattr__(obj, "z_min", z0)
    object.__setattr__(obj, "z_max", z1)


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


# ---------------------------------------------------------------- motion
_POSITION_TOL = 1e-6  # m, a pendulum sphere's given centre vs its bob at t = 0
_CLOSED_TOL = 1e-9  # m, a looped path's last point vs its first


def _triple(name: str, value: Any, what: str, unit: str, ge: float | None = None) -> np.ndarray:
    """One finite number (the same on x, y, z) or 3 of them, as a read-only (3,) array."""
    bound = f" >= {ge:g}" if ge is not None else ""
    allowed = f"must be a finite number or 3 finite numbers {what}{bound} [{unit}]"
    if _is_number(value):
        if not math.isfinite(float(value)) or (ge is not None and not float(value) >= ge):
            raise _bad(name, value, allowed)
        return _frozen(np.full(3, float(value)))
    try:
        arr = _vector(name, value, 3, what)
    except FieldError:
        raise _bad(name, value, allowed) from None
    if ge is not None and not (arr >= ge).all():
        raise _bad(name, value, allowed)
    return arr


def _num(v: float) -> str:
    return repr(float(v))


def _arr(a) -> str:
    return "[" + ", ".join(_num(v) for v in np.asarray(a).reshape(-1)) + "]"


def _string(s: str) -> str:
    """A TOML basic string (as `tomlfile.string`: the control characters escaped, the rest as it is)."""
    return '"' + "".join("\\\\" if c == "\\" else '\\"' if c == '"' else
                         f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c for c in s) + '"'


def _one_or_three(a: np.ndarray) -> str:
    return _num(a[0]) if a[0] == a[1] == a[2] else _arr(a)


class Motion:
    """An obstacle's motion: the offset o(t) [m] added to its `centre` (docs/scenes.md).

    Subclasses: `VelocityMotion`, `PathMotion`, `SinusoidMotion`, `PendulumMotion`. Each has
    `offset(t)` ((..., 3) for t of shape (...)), the TOML inline table `to_toml()`, and what
    the segment test needs (`accel_bound`, `span`; see `quadmppi.world.moving`).
    """

    type: str = ""
    code: int = -1

    def offset(self, t) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def accel_bound(self) -> float:
        """A ≥ sup ‖o''(t)‖ [m/s²]: the chord of the motion over Δt misses it by ≤ A Δt²/8."""
        return 0.0

    def span(self) -> float:
        """D ≥ ‖o(t) − o(t')‖ for all t, t' [m] (inf when unbounded)."""
        return math.inf

    def params(self, knot_offset: int) -> list[float]:  # pragma: no cover - abstract
        """The parameter columns of `moving_packed()`'s row (knot_offset: where its knots go)."""
        raise NotImplementedError

    def knots(self) -> np.ndarray:
        """Rows [t, dx, dy, dz] of the knot array (path motions only)."""
        return np.zeros((0, 4))

    def fields(self) -> list[tuple[str, str]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def to_toml(self) -> str:
        """The inline TOML table, e.g. ``{ type = "velocity", velocity = [1.0, 0.0, 0.0] }``."""
        return "{ " + ", ".join([f'type = "{self.type}"'] + [f"{k} = {v}" for k, v in self.fields()]) + " }"


@dataclass(frozen=True, eq=False)
class VelocityMotion(Motion):
    """o(t) = v t: straight on at constant velocity."""

    velocity: np.ndarray  # (3,) m/s
    type = "velocity"
    code = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", _vector("velocity", self.velocity, 3, "[vx, vy, vz] [m/s]"))

    def offset(self, t) -> np.ndarray:
        return np.multiply.outer(np.asarray(t, dtype=np.float64), self.velocity)

    def params(self, knot_offset: int) -> list[float]:
        return [*self.velocity]

    def fields(self) -> list[tuple[str, str]]:
        return [("velocity", _arr(self.velocity))]


_REPEATS = ("loop", "reverse", "hold")


@dataclass(frozen=True, eq=False)
class PathMotion(Motion):
    """o(t) piecewise-linear through `points` (n, 3) [m] at `times` (n,) [s] (0 = times[0] < …);
    after times[-1] = T: `repeat` "loop" (period T; points[-1] must equal points[0]),
    "reverse" (back and forth, period 2T) or "hold" (stays at points[-1]; before 0 at points[0])."""

    times: np.ndarray
    points: np.ndarray
    repeat: str = "hold"
    type = "path"
    code = 1

    def __post_init__(self) -> None:
        allowed = "must be 2 or more finite numbers, the first 0, strictly increasing [s]"
        try:
            ok = np.ndim(self.times) == 1 and all(_is_number(v) for v in np.asarray(self.times, dtype=object))
            t = np.array(self.times, dtype=np.float64)
        except (TypeError, ValueError):
            raise _bad("times", self.times, allowed) from None
        if not ok or t.shape[0] < 2 or not np.isfinite(t).all() or t[0] != 0.0 or not (np.diff(t) > 0).all():
            raise _bad("times", self.times, allowed)
        n = t.shape[0]
        pts = self.points
        if not isinstance(pts, (list, tuple, np.ndarray)) or len(pts) != n:
            raise _bad("points", pts, f"must be {n} offsets [dx, dy, dz] [m], one per time")
        p = np.stack([_vector(f"points[{j}]", q, 3, "[dx, dy, dz] [m]") for j, q in enumerate(pts)])
        if self.repeat not in _REPEATS:
            raise _bad("repeat", self.repeat, 'must be "loop", "reverse" or "hold"')
        if self.repeat == "loop" and not np.allclose(p[-1], p[0], rtol=0.0, atol=_CLOSED_TOL):
            raise _bad(f"points[{n - 1}]", p[-1], f'must equal points[0] = {p[0].tolist()} with repeat = "loop" '
                       "(a closed path: the obstacle may not jump)")
        object.__setattr__(self, "times", _frozen(t))
        object.__setattr__(self, "points", _frozen(p))

    @property
    def period(self) -> float:
        """T = times[-1] [s]."""
        return float(self.times[-1])

    def local_time(self, t) -> np.ndarray:
        """The time u ∈ [0, T] on the knots at time t."""
        t = np.asarray(t, dtype=np.float64)
        T = self.period
        if self.repeat == "loop":
            u = t - T * np.floor(t / T)
        elif self.repeat == "reverse":
            w = t - 2 * T * np.floor(t / (2 * T))
            u = np.where(w <= T, w, 2 * T - w)
        else:
            u = t
        return np.clip(u, 0.0, T)

    def offset(self, t) -> np.ndarray:
        u = self.local_time(t)
        return np.stack([np.interp(u, self.times, self.points[:, i]) for i in range(3)], axis=-1)

    def params(self, knot_offset: int) -> list[float]:
        return [float(knot_offset), float(len(self.times)), float(_REPEATS.index(self.repeat)), self.period]

    def knots(self) -> np.ndarray:
        return np.column_stack([self.times, self.points])

    def fields(self) -> list[tuple[str, str]]:
        return [("times", _arr(self.times)), ("points", "[" + ", ".join(_arr(q) for q in self.points) + "]"),
                ("repeat", f'"{self.repeat}"')]


@dataclass(frozen=True, eq=False)
class SinusoidMotion(Motion):
    """o_i(t) = a_i sin(2π f_i t + φ_i); frequency and phase a number (every axis) or 3."""

    amplitude: np.ndarray  # (3,) m
    frequency: Any  # Hz, >= 0: a number or (3,)
    phase: Any = 0.0  # rad: a number or (3,)
    type = "sinusoid"
    code = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _vector("amplitude", self.amplitude, 3, "[ax, ay, az] [m]"))
        object.__setattr__(self, "frequency", _triple("frequency", self.frequency, "[fx, fy, fz]", "Hz", ge=0.0))
        object.__setattr__(self, "phase", _triple("phase", self.phase, "[φx, φy, φz]", "rad"))

    @property
    def omega(self) -> np.ndarray:
        """2π f [rad/s] per axis."""
        return 2.0 * math.pi * self.frequency

    def offset(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        return self.amplitude * np.sin(np.multiply.outer(t, self.omega) + self.phase)

    def accel_bound(self) -> float:
        return float(np.linalg.norm(np.abs(self.amplitude) * self.omega ** 2))

    def span(self) -> float:
        return 2.0 * float(np.linalg.norm(self.amplitude))

    def params(self, knot_offset: int) -> list[float]:
        return [*self.amplitude, *self.omega, *self.phase]

    def fields(self) -> list[tuple[str, str]]:
        out = [("amplitude", _arr(self.amplitude)), ("frequency", _one_or_three(self.frequency))]
        if self.phase.any():
            out.append(("phase", _one_or_three(self.phase)))
        return out


@dataclass(frozen=True, eq=False)
class PendulumMotion(Motion):
    """A bob on a rigid pendulum: q(t) = pivot + L (sin θ cos α, sin θ sin α, −cos θ),
    θ = θ0 sin(2π t / T + φ), swinging in the vertical plane of azimuth α. The offset is
    o(t) = q(t) − q(0); a sphere on a pendulum is the bob (its centre is q(0))."""

    pivot: np.ndarray  # (3,) m
    length: float  # L, m
    amplitude: float  # θ0, rad, in [0, π]
    period: float  # T, s
    azimuth: float = 0.0  # α, rad
    phase: float = 0.0  # φ, rad
    type = "pendulum"
    code = 3

    def __post_init__(self) -> None:
        object.__setattr__(self, "pivot", _vector("pivot", self.pivot, 3, "[x, y, z] [m]"))
        object.__setattr__(self, "length", _real("length", self.length, gt=0.0))
        th = _real("amplitude", self.amplitude, ge=0.0, unit="rad")
        if th > math.pi:
            raise _bad("amplitude", self.amplitude, "must be a finite number in [0, π] [rad]")
        object.__setattr__(self, "amplitude", th)
        object.__setattr__(self, "period", _real("period", self.period, gt=0.0, unit="s"))
        object.__setattr__(self, "azimuth", _real("azimuth", self.azimuth, unit="rad"))
        object.__setattr__(self, "phase", _real("phase", self.phase, unit="rad"))

    @property
    def omega(self) -> float:
        return 2.0 * math.pi / self.period

    def angle(self, t) -> np.ndarray:
        """θ(t) [rad]."""
        return self.amplitude * np.sin(self.omega * np.asarray(t, dtype=np.float64) + self.phase)

    def position(self, t) -> np.ndarray:
        """q(t) (..., 3) [m], the bob."""
        th = self.angle(t)
        s = np.sin(th)
        return self.pivot + self.length * np.stack(
            [s * math.cos(self.azimuth), s * math.sin(self.azimuth), -np.cos(th)], axis=-1)

    @property
    def bob0(self) -> np.ndarray:
        """q(0) [m]."""
        return self.position(0.0)

    def offset(self, t) -> np.ndarray:
        return self.position(t) - self.bob0

    def accel_bound(self) -> float:
        # ‖q''‖ = L √(θ''² + θ'⁴) ≤ L θ0 ω² √(1 + θ0²)
        th = self.amplitude
        return self.length * th * self.omega ** 2 * math.sqrt(1.0 + th * th)

    def span(self) -> float:
        th = self.amplitude
        return 2.0 * self.length * (math.sin(th) if th <= math.pi / 2 else 1.0)

    def params(self, knot_offset: int) -> list[float]:
        return [*self.pivot, self.length, self.amplitude, self.omega, self.azimuth, self.phase, *self.bob0]

    def fields(self) -> list[tuple[str, str]]:
        out = [("pivot", _arr(self.pivot)), ("length", _num(self.length)), ("amplitude", _num(self.amplitude)),
               ("period", _num(self.period))]
        if self.azimuth != 0.0:
            out.append(("azimuth", _num(self.azimuth)))
        if self.phase != 0.0:
            out.append(("phase", _num(self.phase)))
        return out


_MOTIONS: dict[str, type] = {"velocity": VelocityMotion, "path": PathMotion, "sinusoid": SinusoidMotion,
                             "pendulum": PendulumMotion}


def _check_motion(obj: Any) -> Motion | None:
    m = obj.motion
    if m is not None and not isinstance(m, Motion):
        raise _bad("motion", m, "must be a VelocityMotion, PathMotion, SinusoidMotion, PendulumMotion or None")
    return m


# ---------------------------------------------------------------- primitives
@dataclass(frozen=True, eq=False)
class Sphere:
    """Ball ‖p − c(t)‖ ≤ radius, c(t) = centre + motion.offset(t) (centre when static).

    With a `PendulumMotion` the sphere is the bob: centre may be None (it is then the bob at
    t = 0) and, when given, must be that position (within 1 µm; it is stored exactly so)."""

    centre: np.ndarray | None  # (3,) m
    radius: float  # m
    motion: Motion | None = None

    def __post_init__(self) -> None:
        m = _check_motion(self)
        if isinstance(m, PendulumMotion):
            q0 = m.bob0
            if self.centre is not None:
                c = _vector("centre", self.centre, 3, "[x, y, z] [m]")
                if not np.linalg.norm(c - q0) <= _POSITION_TOL:
                    raise _bad("centre", c, f"must be the pendulum's bob at t = 0, {q0.tolist()} [m], or be "
                               "left out")
            object.__setattr__(self, "centre", _frozen(q0))
        else:
            object.__setattr__(self, "centre", _vector("centre", self.centre, 3, "[x, y, z] [m]"))
        object.__setattr__(self, "radius", _real("radius", self.radius, gt=0.0))

    def row(self) -> list[float]:
        return [*self.centre, self.radius]

    def centre_at(self, t) -> np.ndarray:
        """c(t) (..., 3) [m] for t of shape (...)."""
        t = np.asarray(t, dtype=np.float64)
        if self.motion is None:
            return np.broadcast_to(self.centre, t.shape + (3,)).copy()
        return self.centre + self.motion.offset(t)

    def at(self, t: float) -> "Sphere":
        """The static sphere where this one is at time t [s]."""
        return self if self.motion is None else Sphere(self.centre_at(float(t)), self.radius)


@dataclass(frozen=True, eq=False)
class Cylinder:
    """Vertical pillar: ‖(x, y) − centre‖ ≤ radius, z_min ≤ z ≤ z_max (at t = 0 when it moves).

    A moving cylinder stays vertical: at time t its axis is centre + (ox, oy) and its ends
    z_min + oz, z_max + oz, with o = motion.offset(t)."""

    centre: np.ndarray  # (2,) m, axis position (x, y)
    radius: float  # m
    z_max: float  # m
    z_min: float = 0.0  # m
    motion: Motion | None = None

    def __post_init__(self) -> None:
        _check_motion(self)
        object.__setattr__(self, "centre", _vector("centre", self.centre, 2, "[x, y] [m]"))
        object.__setattr__(self, "radius", _real("radius", self.radius, gt=0.0))
        _heights(self)

    def row(self) -> list[float]:
        return [*self.centre, self.radius, self.z_min, self.z_max]

    def at(self, t: float) -> "Cylinder":
        """The static cylinder where this one is at time t [s]."""
        if self.motion is None:
            return self
        o = self.motion.offset(float(t))
        return Cylinder(self.centre + o[:2], self.radius, z_max=self.z_max + o[2], z_min=self.z_min + o[2])


def yaw_matrix(yaw: float) -> np.ndarray:
    """R_z(ψ): rotation by ψ [rad] about the world z axis."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class Box:
    """Oriented box {centre + R q : |q_i| ≤ half_extents_i}; R body→world (columns = box axes)."""

    centre: np.ndarray  # (3,) m
    half_extents: np.ndarray  # (3,) m, all > 0
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))  # (3, 3) proper rotation

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vector("centre", self.centre, 3, "[x, y, z] [m]"))
        h = _vector("half_extents", self.half_extents, 3, "[hx, hy, hz] > 0 [m]")
        if not (h > 0).all():
            raise _bad("half_extents", h, "must be 3 finite numbers [hx, hy, hz] > 0 [m]")
        object.__setattr__(self, "half_extents", h)
        allowed = "must be a 3×3 rotation matrix (rows of numbers, RᵀR = I, det R = +1)"
        try:
            R = np.array(self.rotation, dtype=np.float64)
        except (TypeError, ValueError):
            raise _bad("rotation", self.rotation, allowed) from None
        if (R.shape != (3, 3) or not np.isfinite(R).all() or not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
                or np.linalg.det(R) < 0):
            raise _bad("rotation", self.rotation, allowed)
        object.__setattr__(self, "rotation", _frozen(R))

    @classmethod
    def yawed(cls, centre, half_extents, yaw: float) -> "Box":
        """A box rotated by yaw ψ [rad] about the world z axis."""
        return cls(centre, half_extents, yaw_matrix(_real("yaw", yaw, unit="rad")))

    def row(self) -> list[float]:
        # world half-extents of the rotated box, e_a = Σ_b |R_ab| h_b: the segment test's cheap reject
        ext = np.abs(self.rotation) @ np.asarray(self.half_extents, dtype=np.float64)
        return [*self.centre, *self.half_extents, *self.rotation.reshape(-1), *ext]


@dataclass(frozen=True, eq=False)
class Window:
    """A rectangular opening through a wall: centre at `offset` along the wall from its
    start and at height `z`; `width` along the wall, `height` vertical."""

    offset: float  # m, from the wall's start to the window's centre
    z: float  # m, height of the window's centre
    width: float  # m
    height: float  # m

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset", _real("offset", self.offset))
        object.__setattr__(self, "z", _real("z", self.z))
        object.__setattr__(self, "width", _real("width", self.width, gt=0.0))
        object.__setattr__(self, "height", _real("height", self.height, gt=0.0))

    def rect(self) -> tuple[float, float, float, float]:
        """(u0, u1, z0, z1) in the wall's face coordinates."""
        return (self.offset - self.width / 2, self.offset + self.width / 2, self.z - self.height / 2,
                self.z + self.height / 2)


@dataclass(frozen=True, eq=False)
class Wall:
    """A vertical slab on the ground line start → end: u ∈ [0, L] along it, |v| ≤ thickness/2
    across it, z_min ≤ z ≤ z_max, minus the windows (each cut through the whole thickness)."""

    start: np.ndarray  # (2,) m
    end: np.ndarray  # (2,) m
    z_max: float  # m
    z_min: float = 0.0  # m
    thickness: float = DEFAULT_WALL_THICKNESS  # m
    windows: tuple[Window, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vector("start", self.start, 2, "[x, y] [m]"))
        object.__setattr__(self, "end", _vector("end", self.end, 2, "[x, y] [m]"))
        with np.errstate(over="ignore"):
            length = float(np.linalg.norm(self.end - self.start))
        if not 0.0 < length < math.inf:
            raise _bad("end", self.end, f"must differ from start = {self.start.tolist()} (by a finite length)")
        _heights(self)
        object.__setattr__(self, "thickness", _real("thickness", self.thickness, gt=0.0))
        windows = tuple(self.windows)
        L = self.length
        for i, w in enumerate(windows):
            name = f"windows[{i}]"
            if not isinstance(w, Window):
                raise _bad(name, w, "must be a Window")
            u0, u1, z0, z1 = w.rect()
            if w.width > L + _TOL:
                raise FieldError(f"{name}.width", f" = {w.width:g}: must be <= the wall's length {L:g} [m]")
            if w.height > self.z_max - self.z_min + _TOL:
                raise FieldError(f"{name}.height", f" = {w.height:g}: must be <= the wall's height "
                                 f"z_max - z_min = {self.z_max - self.z_min:g} [m]")
            if u0 < -_TOL or u1 > L + _TOL:
                raise FieldError(f"{name}.offset", f" = {w.offset:g}: the window spans [{u0:g}, {u1:g}] m along "
                                 f"the wall, outside [0, {L:g}] m; offset must lie in "
                                 f"[{w.width / 2:g}, {L - w.width / 2:g}]")
            if z0 < self.z_min - _TOL or z1 > self.z_max + _TOL:
                raise FieldError(f"{name}.z", f" = {w.z:g}: the window spans z in [{z0:g}, {z1:g}] m, outside "
                                 f"the wall's [{self.z_min:g}, {self.z_max:g}] m; z must lie in "
                                 f"[{self.z_min + w.height / 2:g}, {self.z_max - w.height / 2:g}]")
        object.__setattr__(self, "windows", windows)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    @property
    def yaw(self) -> float:
        d = self.end - self.start
        return math.atan2(d[1], d[0])

    def _face_box(self, u0: float, u1: float, z0: float, z1: float, depth: float) -> Box:
        d = (self.end - self.start) / self.length
        c = self.start + d * (u0 + u1) / 2
        return Box([c[0], c[1], (z0 + z1) / 2], [(u1 - u0) / 2, depth / 2, (z1 - z0) / 2], yaw_matrix(self.yaw))

    def slab(self) -> Box:
        """The wall without its windows."""
        return self._face_box(0.0, self.length, self.z_min, self.z_max, self.thickness)

    def window_boxes(self) -> tuple[Box, ...]:
        """The openings as boxes of the wall's thickness (for drawing)."""
        return tuple(self._face_box(*w.rect(), self.thickness) for w in self.windows)

    def pieces(self) -> tuple[Box, ...]:
        """The solid as boxes: the face [0, L] × [z_min, z_max] cut along every window edge
        into a grid of cells, solid cells (centre in no window) merged into horizontal runs
        and runs of equal span merged upward. Their union is exactly the wall solid."""
        L = self.length
        rects = [w.rect() for w in self.windows]

        def cuts(lo: float, hi: float, edges: Iterable[float]) -> list[float]:
            out = [lo]
            for e in sorted(min(max(e, lo), hi) for e in edges):
                if e - out[-1] > _TOL:
                    out.append(e)
            if hi - out[-1] > _TOL:
                out.append(hi)
            else:
                out[-1] = hi
            return out

        us = cuts(0.0, L, [e for r in rects for e in r[:2]])
        zs = cuts(self.z_min, self.z_max, [e for r in rects for e in r[2:]])
        done: list[tuple[float, float, float, float]] = []
        open_runs: dict[tuple[float, float], float] = {}  # (u0, u1) -> z0 of a run still growing
        for b in range(len(zs) - 1):
            zc = (zs[b] + zs[b + 1]) / 2
            runs: list[tuple[float, float]] = []
            for a in range(len(us) - 1):
                uc = (us[a] + us[a + 1]) / 2
                if any(r[0] < uc < r[1] and r[2] < zc < r[3] for r in rects):
                    continue
                if runs and runs[-1][1] == us[a]:
                    runs[-1] = (runs[-1][0], us[a + 1])
                else:
                    runs.append((us[a], us[a + 1]))
            for key in list(open_runs):
                if key not in runs:
                    done.append((key[0], key[1], open_runs.pop(key), zs[b]))
            for key in runs:
                open_runs.setdefault(key, zs[b])
        done += [(k[0], k[1], z0, self.z_max) for k, z0 in open_runs.items()]
        return tuple(self._face_box(u0, u1, z0, z1, self.thickness) for u0, u1, z0, z1 in done)


# ---------------------------------------------------------------- voxel grid
@dataclass(frozen=True, eq=False)
class VoxelGrid:
    """Occupancy grid: cell (i, j, k) is the cube origin + res·[i, i+1] × [j, j+1] × [k, k+1];
    occupied cells are obstacles, every other point (outside the grid included) is free."""

    origin: np.ndarray  # (3,) m, corner of cell (0, 0, 0)
    resolution: float  # m, cell edge
    occupancy: np.ndarray  # (nx, ny, nz) bool
    max_clearance: float = DEFAULT_MAX_CLEARANCE  # m, the grid's clearance saturates here

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin", _vector("origin", self.origin, 3, "[x, y, z] [m]"))
        object.__setattr__(self, "resolution", _real("resolution", self.resolution, gt=0.0))
        object.__setattr__(self, "max_clearance", _real("max_clearance", self.max_clearance, gt=0.0))
        occ = np.asarray(self.occupancy)
        if occ.ndim != 3 or min(occ.shape) < 1 or not (occ.dtype == bool or np.isin(occ, (0, 1)).all()):
            raise FieldError("occupancy", f": array of shape {occ.shape} and dtype {occ.dtype}: must be a "
                             "3-D array (nx, ny, nz >= 1) of booleans or 0/1")
        object.__setattr__(self, "occupancy", _frozen(np.array(occ, dtype=bool)))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.occupancy.shape)  # type: ignore[return-value]

    @property
    def upper(self) -> np.ndarray:
        """The grid's far corner origin + res·shape [m]."""
        return self.origin + self.resolution * np.array(self.shape)

    def cells(self) -> np.ndarray:
        """Indices (m, 3) of the occupied cells."""
        return np.argwhere(self.occupancy)

    @staticmethod
    def _shape(shape: Any) -> tuple[int, int, int]:
        if (not isinstance(shape, (list, tuple, np.ndarray)) or len(shape) != 3
                or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1 for n in shape)):
            raise _bad("shape", shape, "must be 3 integers [nx, ny, nz] >= 1")
        if math.prod(int(n) for n in shape) > MAX_GRID_CELLS:
            raise _bad("shape", shape, f"must have at most {MAX_GRID_CELLS} cells (nx ny nz)")
        return tuple(int(n) for n in shape)  # type: ignore[return-value]

    @classmethod
    def from_cells(cls, origin, resolution: float, shape, cells=(), boxes=(),
                   max_clearance: float = DEFAULT_MAX_CLEARANCE) -> "VoxelGrid":
        """Occupied cells given as indices (m, 3) and/or world boxes {min: [x, y, z], max: [x, y, z]}
        rasterised conservatively (every cell overlapping a box with positive volume)."""
        origin = _vector("origin", origin, 3, "[x, y, z] [m]")
        res = _real("resolution", resolution, gt=0.0)
        shp = cls._shape(shape)
        occ = np.zeros(shp, dtype=bool)
        if not isinstance(cells, (list, tuple, np.ndarray)):
            raise _bad("cells", cells, "must be an array of [i, j, k] cell indices")
        if len(cells):
            try:
                idx = np.asarray(cells)
            except ValueError:
                idx = np.zeros(0)
            if idx.ndim != 2 or idx.shape[1] != 3 or idx.dtype.kind not in "iu":
                for i, c in enumerate(cells):  # find the first bad entry to name it
                    if (not isinstance(c, (list, tuple, np.ndarray)) or len(c) != 3
                            or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in c)):
                        raise _bad(f"cells[{i}]", c, "must be 3 integer cell indices [i, j, k]")
                raise _bad("cells", cells, "must be an array of [i, j, k] cell indices")
            idx = idx.astype(np.int64)
            bad = np.flatnonzero(np.any((idx < 0) | (idx >= np.array(shp)), axis=1))
            if bad.size:
                i = int(bad[0])
                raise _bad(f"cells[{i}]", idx[i], f"each index must lie in [0, n) for shape = {list(shp)}")
            occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        upper = origin + res * np.array(shp)
        if not isinstance(boxes, (list, tuple)):
            raise _bad("boxes", boxes, "must be an array of tables {min = [x, y, z], max = [x, y, z]}")
        for i, b in enumerate(boxes):
            name = f"boxes[{i}]"
            if not isinstance(b, dict):
                raise _bad(name, b, "must be a table {min = [x, y, z], max = [x, y, z]}")
            for k in b:
                if k not in ("min", "max"):
                    raise FieldError(f"{name}.{k}", ": unknown field; expected min, max")
            for k in ("min", "max"):
                if k not in b:
                    raise FieldError(f"{name}.{k}", ": missing; required: [x, y, z] [m]")
            lo = _vector(f"{name}.min", b["min"], 3, "[x, y, z] [m]")
            hi = _vector(f"{name}.max", b["max"], 3, "[x, y, z] [m]")
            if not (hi > lo).all():
                raise _bad(f"{name}.max", hi, f"must exceed min = {lo.tolist()} on every axis")
            if (lo < origin - _TOL).any() or (hi > upper + _TOL).any():
                raise _bad(name, {"min": lo.tolist(), "max": hi.tolist()},
                           f"must lie within the grid [{origin.tolist()}, {upper.tolist()}] m")
            i0 = np.clip(np.floor((lo - origin) / res + 1e-9).astype(int), 0, np.array(shp))
            i1 = np.clip(np.ceil((hi - origin) / res - 1e-9).astype(int), 0, np.array(shp))
            occ[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]] = True
        return cls(origin, res, occ, max_clearance)

    @classmethod
    def from_points(cls, points, origin, resolution: float, shape,
                    max_clearance: float = DEFAULT_MAX_CLEARANCE) -> "VoxelGrid":
        """The cells hit by a point cloud (n, 3) [m], e.g. LiDAR returns; points outside are dropped."""
        origin = _vector("origin", origin, 3, "[x, y, z] [m]")
        res = _real("resolution", resolution, gt=0.0)
        shp = cls._shape(shape)
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        idx = np.floor((pts - origin) / res).astype(np.int64)
        keep = np.all((idx >= 0) & (idx < np.array(shp)), axis=1)
        occ = np.zeros(shp, dtype=bool)
        occ[tuple(idx[keep].T)] = True
        return cls(origin, res, occ, max_clearance)


# ---------------------------------------------------------------- scene
_KINDS: dict[str, tuple[str, type]] = {  # TOML array name -> (Scene field, class)
    "sphere": ("spheres", Sphere),
    "cylinder": ("cylinders", Cylinder),
    "box": ("boxes", Box),
    "wall": ("walls", Wall),
}
# TOML keys per obstacle type: key -> (required, what is allowed)
_SCHEMA: dict[str, dict[str, tuple[bool, str]]] = {
    "sphere": {"centre": (False, "[x, y, z] [m]"), "radius": (True, "a number > 0 [m]"),
               "motion": (False, "a table {type = ...}")},
    "cylinder": {"centre": (True, "[x, y] [m] of the axis"), "radius": (True, "a number > 0 [m]"),
                 "z_max": (True, "a number > z_min [m]"), "z_min": (False, "a number [m], default 0"),
                 "motion": (False, "a table {type = ...}")},
    "motion.velocity": {"type": (True, '"velocity"'), "velocity": (True, "[vx, vy, vz] [m/s]")},
    "motion.path": {"type": (True, '"path"'), "times": (True, "[0, t1, ...] strictly increasing [s]"),
                    "points": (True, "an array of offsets [dx, dy, dz] [m], one per time"),
                    "repeat": (False, '"loop", "reverse" or "hold", default "hold"')},
    "motion.sinusoid": {"type": (True, '"sinusoid"'), "amplitude": (True, "[ax, ay, az] [m]"),
                        "frequency": (True, "a number or [fx, fy, fz] >= 0 [Hz]"),
                        "phase": (False, "a number or [φx, φy, φz] [rad], default 0")},
    "motion.pendulum": {"type": (True, '"pendulum"'), "pivot": (True, "[x, y, z] [m]"),
                        "length": (True, "a number > 0 [m]"), "amplitude": (True, "a number in [0, π] [rad]"),
                        "period": (True, "a number > 0 [s]"), "azimuth": (False, "a number [rad], default 0"),
                        "phase": (False, "a number [rad], default 0")},
    "box": {"centre": (True, "[x, y, z] [m]"), "half_extents": (True, "[hx, hy, hz] > 0 [m]"),
            "yaw": (False, "a number [rad]"), "rotation": (False, "a 3×3 rotation matrix, rows")},
    "wall": {"start": (True, "[x, y] [m]"), "end": (True, "[x, y] [m]"), "z_max": (True, "a number > z_min [m]"),
             "z_min": (False, "a number [m], default 0"),
             "thickness": (False, f"a number > 0 [m], default {DEFAULT_WALL_THICKNESS}"),
             "windows": (False, "an array of tables {offset, z, width, height}")},
    "window": {"offset": (True, "a number [m] along the wall from start to the window centre"),
               "z": (True, "a number [m], height of the window centre"),
               "width": (True, "a number > 0 [m]"), "height": (True, "a number > 0 [m]")},
    "grid": {"origin": (True, "[x, y, z] [m]"), "resolution": (True, "a number > 0 [m]"),
             "shape": (True, "[nx, ny, nz] integers >= 1"), "cells": (False, "an array of [i, j, k]"),
             "boxes": (False, "an array of tables {min = [x, y, z], max = [x, y, z]}"),
             "max_clearance": (False, f"a number > 0 [m], default {DEFAULT_MAX_CLEARANCE}")},
    "scene": {"name": (False, "a string"), "trajectory": (False, "a trajectory name (string)"),
              "vehicle_radius": (False, f"a number >= 0 [m], default {DEFAULT_VEHICLE_RADIUS}"),
              "obstacles": (False, "a table of obstacle arrays")},
}


def _keys(table: Any, where: str, kind: str) -> dict:
    """Check a TOML table against _SCHEMA[kind]: a table, no unknown keys, no missing ones."""
    schema = _SCHEMA[kind]
    if not isinstance(table, dict):
        raise _bad(where or "(top level)", table, "must be a table")
    pre = f"{where}." if where else ""
    for k in table:
        if k not in schema:
            raise FieldError(f"{pre}{k}", f": unknown field; expected one of {', '.join(schema)}")
    for k, (required, what) in schema.items():
        if required and k not in table:
            raise FieldError(f"{pre}{k}", f": missing; required: {what}")
    return table


def _motion(table: Any) -> Motion:
    """A motion from its TOML table (errors name fields under ``motion``)."""
    if not isinstance(table, dict):
        raise _bad("motion", table, "must be a table {type = ...}")
    kinds = ", ".join(f'"{k}"' for k in _MOTIONS)
    if "type" not in table:
        raise FieldError("motion.type", f": missing; required: one of {kinds}")
    kind = table["type"]
    if kind not in _MOTIONS:
        raise _bad("motion.type", kind, f"must be one of {kinds}")
    _keys(table, "motion", f"motion.{kind}")
    try:
        return _MOTIONS[kind](**{k: v for k, v in table.items() if k != "type"})
    except FieldError as e:
        raise e.within("motion") from None


def _obstacle(kind: str, t: dict, where: str):
    _keys(t, where, kind)
    try:
        if kind in ("sphere", "cylinder") and "motion" in t:
            t = {**t, "motion": _motion(t["motion"])}
        if kind == "sphere" and "centre" not in t:
            if not isinstance(t.get("motion"), PendulumMotion):
                raise FieldError("centre", ": missing; required: [x, y, z] [m] (optional only with a pendulum "
                                 "motion)")
            t = {**t, "centre": None}
        if kind == "box":
            if "yaw" in t and "rotation" in t:
                raise FieldError("rotation", ": give either yaw or rotation, not both")
            kw = {k: v for k, v in t.items() if k != "yaw"}
            if "yaw" in t:
                kw["rotation"] = yaw_matrix(_real("yaw", t["yaw"], unit="rad"))
            return Box(**kw)
        if kind == "wall":
            kw = dict(t)
            ws = t.get("windows", [])
            if not isinstance(ws, list):
                raise _bad("windows", ws, "must be an array of tables {offset, z, width, height}")
            out = []
            for j, w in enumerate(ws):
                _keys(w, f"windows[{j}]", "window")
                try:
                    out.append(Window(**w))
                except FieldError as e:
                    raise e.within(f"windows[{j}]") from None
            kw["windows"] = tuple(out)
            return Wall(**kw)
        return _KINDS[kind][1](**t)
    except FieldError as e:
        raise e.within(where) from None


@dataclass(frozen=True, eq=False)
class Scene:
    """Obstacles and the vehicle radius r that inflates them (the vehicle is a ball of radius r).

    `trajectory` optionally names the reference the scene was laid out for.
    """

    spheres: tuple[Sphere, ...] = ()
    cylinders: tuple[Cylinder, ...] = ()
    boxes: tuple[Box, ...] = ()
    walls: tuple[Wall, ...] = ()
    grid: VoxelGrid | None = None
    vehicle_radius: float = DEFAULT_VEHICLE_RADIUS  # m
    name: str = "scene"
    trajectory: str | None = None

    def __post_init__(self) -> None:
        for kind, (fname, cls) in _KINDS.items():
            items = getattr(self, fname)
            if isinstance(items, (str, bytes)) or not isinstance(items, Iterable):
                raise _bad(fname, items, f"must be a sequence of {cls.__name__}")
            items = tuple(items)
            for i, o in enumerate(items):
                if not isinstance(o, cls):
                    raise _bad(f"{fname}[{i}]", o, f"must be a {cls.__name__}")
            object.__setattr__(self, fname, items)
        if self.grid is not None and not isinstance(self.grid, VoxelGrid):
            raise _bad("grid", self.grid, "must be a VoxelGrid or None")
        object.__setattr__(self, "vehicle_radius", _real("vehicle_radius", self.vehicle_radius, ge=0.0))
        if not isinstance(self.name, str):
            raise _bad("name", self.name, "must be a string")
        if self.trajectory is not None and not isinstance(self.trajectory, str):
            raise _bad("trajectory", self.trajectory, "must be a trajectory name (string) or absent")

    # -- construction -----------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict, source: str | None = None) -> "Scene":
        """A scene from the parsed TOML table (format: docs/scenes.md). Errors are
        `FieldError`s naming the field, e.g. ``scene 'x.toml': obstacles.cylinder[2].radius = -1: ...``."""
        try:
            return cls._from_dict(data, source)
        except FieldError as e:
            raise FieldError(e.field, e.detail, source) from None

    @classmethod
    def _from_dict(cls, data: dict, source: str | None) -> "Scene":
        _keys(data, "", "scene")
        obstacles = data.get("obstacles", {})
        if not isinstance(obstacles, dict):
            raise _bad("obstacles", obstacles, "must be a table of obstacle arrays")
        kw: dict[str, Any] = {}
        allowed = ", ".join([*_KINDS, "grid"])
        for kind, items in obstacles.items():
            where = f"obstacles.{kind}"
            if kind == "grid":
                g = _keys(items, where, "grid")
                try:
                    kw["grid"] = VoxelGrid.from_cells(
                        g["origin"], g["resolution"], g["shape"], g.get("cells", []), g.get("boxes", []),
                        g.get("max_clearance", DEFAULT_MAX_CLEARANCE))
                except FieldError as e:
                    raise e.within(where) from None
                continue
            if kind not in _KINDS:
                raise FieldError(where, f": unknown obstacle type {kind!r}; expected one of {allowed}")
            if not isinstance(items, list):
                raise _bad(where, items, f"must be an array of tables ([[{where}]])")
            kw[_KINDS[kind][0]] = tuple(_obstacle(kind, t, f"{where}[{i}]") for i, t in enumerate(items))
        stem = Path(source).stem if source else "scene"
        return cls(**kw, vehicle_radius=data.get("vehicle_radius", DEFAULT_VEHICLE_RADIUS),
                   name=data.get("name", stem), trajectory=data.get("trajectory"))

    @classmethod
    def from_toml(cls, text: str, source: str | None = None) -> "Scene":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"scene {source or '<string>'!r}: not valid TOML: {e}") from None
        return cls.from_dict(data, source)

    @classmethod
    def load(cls, path: str | os.PathLike, source: str | None = None) -> "Scene":
        """A scene from a TOML file; `source` names it in error messages (default: the path)."""
        p = Path(path)
        src = source if source is not None else os.fspath(path)
        try:
            size = p.stat().st_size
            if size > MAX_FILE:
                raise ValueError(f"scene {src!r}: {size} bytes: a scene file must be at most {MAX_FILE} bytes")
            text = p.read_text(encoding="utf-8")
        except OSError as e:
            raise ValueError(f"scene {src!r}: cannot read: {e.strerror or e}") from None
        except UnicodeDecodeError as e:
            raise ValueError(f"scene {src!r}: not UTF-8 text ({e})") from None
        return cls.from_toml(text, src)

    def replace(self, **changes: Any) -> "Scene":
        """A copy with fields changed (validated again), e.g. ``scene.replace(vehicle_radius=0.4)``."""
        return dataclasses.replace(self, **changes)

    # -- moving obstacles -------------------------------------------------------------
    @property
    def has_moving(self) -> bool:
        """Whether a sphere or cylinder has a motion."""
        return any(o.motion is not None for o in (*self.spheres, *self.cylinders))

    def moving(self) -> tuple[Sphere | Cylinder, ...]:
        """The moving obstacles in the row order of `moving_packed()`: spheres, then cylinders."""
        return tuple(o for o in (*self.spheres, *self.cylinders) if o.motion is not None)

    def static(self) -> "Scene":
        """The scene without its moving obstacles."""
        if not self.has_moving:
            return self
        return self.replace(spheres=tuple(s for s in self.spheres if s.motion is None),
                            cylinders=tuple(c for c in self.cylinders if c.motion is None))

    def obstacles_at(self, t: float) -> "Scene":
        """A static snapshot: every moving obstacle placed where it is at time t [s]."""
        if not self.has_moving:
            return self
        t = _real("t", t, unit="s")
        return self.replace(spheres=tuple(s.at(t) for s in self.spheres),
                            cylinders=tuple(c.at(t) for c in self.cylinders))

    @cached_property
    def _moving_packed(self) -> tuple[np.ndarray, np.ndarray]:
        rows, knots, nk = [], [], 0
        for o in self.moving():
            m = o.motion
            if isinstance(o, Sphere):
                head = [mov.KIND_SPHERE, o.radius, 0.0, *o.centre]
            else:
                head = [mov.KIND_CYLINDER, o.radius, 0.5 * (o.z_max - o.z_min), *o.centre, 0.5 * (o.z_min + o.z_max)]
            row = head + [m.code, m.accel_bound(), m.span()] + m.params(nk)
            rows.append(row + [0.0] * (mov.MOVING_COLS - len(row)))
            k = m.knots()
            knots.append(k)
            nk += k.shape[0]
        M = np.array(rows, dtype=np.float64).reshape(-1, mov.MOVING_COLS)
        K = np.concatenate(knots).astype(np.float64) if knots else np.zeros((0, mov.KNOT_COLS))
        return _frozen(np.ascontiguousarray(M)), _frozen(np.ascontiguousarray(K.reshape(-1, mov.KNOT_COLS)))

    def moving_packed(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, K): the moving obstacles for kernels, read-only float64 arrays, layout in
        `quadmppi.world.moving`; shapes (0, 20) and (0, 4) without any. Computed once per scene."""
        return self._moving_packed

    # -- TOML -------------------------------------------------------------------------
    def to_toml(self) -> str:
        """The scene in the TOML format that `load` reads (round trip exact)."""
        num, arr = _num, _arr

        out = [f"name = {_string(self.name)}"]
        if self.trajectory is not None:
            out.append(f"trajectory = {_string(self.trajectory)}")
        out.append(f"vehicle_radius = {num(self.vehicle_radius)}")
        for s in self.spheres:
            out += ["", "[[obstacles.sphere]]"]
            if not isinstance(s.motion, PendulumMotion):  # a pendulum's bob: derived from the motion
                out.append(f"centre = {arr(s.centre)}")
            out.append(f"radius = {num(s.radius)}")
            if s.motion is not None:
                out.append(f"motion = {s.motion.to_toml()}")
        for c in self.cylinders:
            out += ["", "[[obstacles.cylinder]]", f"centre = {arr(c.centre)}", f"radius = {num(c.radius)}",
                    f"z_min = {num(c.z_min)}", f"z_max = {num(c.z_max)}"]
            if c.motion is not None:
                out.append(f"motion = {c.motion.to_toml()}")
        for b in self.boxes:
            out += ["", "[[obstacles.box]]", f"centre = {arr(b.centre)}", f"half_extents = {arr(b.half_extents)}"]
            if not np.array_equal(b.rotation, np.eye(3)):
                out.append("rotation = [" + ", ".join(arr(row) for row in b.rotation) + "]")
        for w in self.walls:
            out += ["", "[[obstacles.wall]]", f"start = {arr(w.start)}", f"end = {arr(w.end)}",
                    f"z_min = {num(w.z_min)}", f"z_max = {num(w.z_max)}", f"thickness = {num(w.thickness)}"]
            if w.windows:
                out.append("windows = [")
                out += [f"  {{ offset = {num(x.offset)}, z = {num(x.z)}, width = {num(x.width)}, "
                        f"height = {num(x.height)} }}," for x in w.windows]
                out.append("]")
        if self.grid is not None:
            g = self.grid
            out += ["", "[obstacles.grid]", f"origin = {arr(g.origin)}", f"resolution = {num(g.resolution)}",
                    f"shape = [{', '.join(str(n) for n in g.shape)}]", f"max_clearance = {num(g.max_clearance)}",
                    "cells = ["]
            out += [f"  [{i}, {j}, {k}]," for i, j, k in g.cells()]
            out.append("]")
        return "\n".join(out) + "\n"

    def save(self, path: str | os.PathLike) -> None:
        """Write `to_toml()` whole (temporary name, then rename)."""
        from ..io import atomic_path

        with atomic_path(path) as tmp:
            tmp.write_text(self.to_toml(), encoding="utf-8")

    # -- kernels ----------------------------------------------------------------------
    def solid_boxes(self) -> tuple[Box, ...]:
        """Boxes, then each wall's solid pieces: the rows of packed()[3]."""
        return self.boxes + tuple(p for w in self.walls for p in w.pieces())

    @cached_property
    def _packed(self) -> tuple[np.ndarray, ...]:
        r = self.vehicle_radius
        meta, sph, cyl, box, occ, dist = col.empty_packed(r)
        meta = meta.copy()
        meta[col.META_STEP] = max(r, MIN_SEGMENT_STEP)
        spheres = [s for s in self.spheres if s.motion is None]
        cylinders = [c for c in self.cylinders if c.motion is None]
        if spheres:
            sph = np.array([s.row() for s in spheres], dtype=np.float64)
        if cylinders:
            cyl = np.array([c.row() for c in cylinders], dtype=np.float64)
        boxes = self.solid_boxes()
        if boxes:
            box = np.array([b.row() for b in boxes], dtype=np.float64)
        g = self.grid
        if g is not None and g.occupancy.any():
            from scipy.ndimage import distance_transform_edt

            meta[col.META_ORIGIN:col.META_ORIGIN + 3] = g.origin
            meta[col.META_RES] = g.resolution
            meta[col.META_CAP] = g.max_clearance
            occ = np.ascontiguousarray(g.occupancy, dtype=np.uint8)
            dist = np.ascontiguousarray(distance_transform_edt(~g.occupancy, sampling=g.resolution), dtype=np.float64)
        return tuple(_frozen(np.ascontiguousarray(a)) for a in (meta, sph, cyl, box, occ, dist))

    def packed(self) -> tuple[np.ndarray, ...]:
        """(meta, spheres, cylinders, boxes, occupancy, distance) of the STATIC obstacles (the
        moving ones are in `moving_packed()`): read-only arrays, layout in
        `quadmppi.world.collision`; absent types are (0, m) arrays. Computed once per scene."""
        return self._packed

    # -- host queries -----------------------------------------------------------------
    @staticmethod
    def _points(points: Any, name: str = "points") -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 0 or p.shape[-1] != 3:
            raise ValueError(f"{name}: shape {p.shape}: must be (..., 3) positions [m]")
        return p

    def _timed(self, p: np.ndarray, t: Any, name: str = "t") -> tuple[np.ndarray, np.ndarray]:
        """Points (..., 3) and times broadcast together, flat: ((m, 3), (m,)); ValueError
        when t is missing."""
        if t is None:
            raise ValueError(f"scene {self.name!r} has moving obstacles: pass the time {name} [s]")
        tt = np.asarray(t, dtype=np.float64)
        try:
            shape = np.broadcast_shapes(p.shape[:-1], tt.shape)
        except ValueError:
            raise ValueError(f"{name}: shape {tt.shape} does not broadcast against points {p.shape[:-1]}") from None
        return (np.ascontiguousarray(np.broadcast_to(p, shape + (3,)).reshape(-1, 3)),
                np.ascontiguousarray(np.broadcast_to(tt, shape).reshape(-1)))

    def _shape(self, p: np.ndarray, t: Any) -> tuple[int, ...]:
        return np.broadcast_shapes(p.shape[:-1], np.shape(t))

    def collides(self, points, t=None) -> np.ndarray:
        """bool (...): the vehicle ball centred at each point (..., 3) touches an obstacle; with
        moving obstacles, at time t [s] (a scalar or an array broadcast against points[..., 0];
        required then, ignored by a static scene)."""
        p = self._points(points)
        if self.has_moving:
            flat, tt = self._timed(p, t)
            shape = self._shape(p, t)
        else:
            flat, shape = np.ascontiguousarray(p.reshape(-1, 3)), p.shape[:-1]
        out = np.empty(flat.shape[0], dtype=np.bool_)
        col.collides_batch(self._packed, flat, out)
        if self.has_moving:
            more = np.empty(flat.shape[0], dtype=np.bool_)
            mov.collides_batch(self._moving_packed, self.vehicle_radius, flat, tt, more)
            out |= more
        return out.reshape(shape)

    def clearance(self, points, t=None) -> np.ndarray:
        """float (...): distance from the vehicle ball at each point to the nearest obstacle [m]
        (negative when penetrating; +inf without obstacles; grid term saturates at max_clearance);
        with moving obstacles at time t [s], as in `collides`."""
        p = self._points(points)
        if self.has_moving:
            flat, tt = self._timed(p, t)
            shape = self._shape(p, t)
        else:
            flat, shape = np.ascontiguousarray(p.reshape(-1, 3)), p.shape[:-1]
        out = np.empty(flat.shape[0])
        col.clearance_batch(self._packed, flat, out)
        if self.has_moving:
            more = np.empty(flat.shape[0])
            mov.clearance_batch(self._moving_packed, self.vehicle_radius, flat, tt, more)
            out = np.minimum(out, more)
        return out.reshape(shape)

    def segment_collides(self, p0, p1, t0=None, t1=None) -> np.ndarray:
        """bool (...): the vehicle ball moving straight from p0 to p1 (each (..., 3)) touches an
        obstacle; with moving obstacles over the times [t0, t1] [s] (scalars or arrays broadcast
        against p0[..., 0]; required then, ignored by a static scene), conservatively
        (`quadmppi.world.moving`)."""
        a, b = self._points(p0, "p0"), self._points(p1, "p1")
        if a.shape != b.shape:
            raise ValueError(f"p0, p1: shapes {a.shape} and {b.shape}: must be equal")
        if self.has_moving:
            if t0 is None or t1 is None:
                self._timed(a, None, "t0" if t0 is None else "t1")
            shape = np.broadcast_shapes(a.shape[:-1], np.shape(t0), np.shape(t1))
            fa = np.ascontiguousarray(np.broadcast_to(a, shape + (3,)).reshape(-1, 3))
            fb = np.ascontiguousarray(np.broadcast_to(b, shape + (3,)).reshape(-1, 3))
            ta = np.ascontiguousarray(np.broadcast_to(np.asarray(t0, dtype=np.float64), shape).reshape(-1))
            tb = np.ascontiguousarray(np.broadcast_to(np.asarray(t1, dtype=np.float64), shape).reshape(-1))
        else:
            shape = a.shape[:-1]
            fa = np.ascontiguousarray(a.reshape(-1, 3))
            fb = np.ascontiguousarray(b.reshape(-1, 3))
        out = np.empty(fa.shape[0], dtype=np.bool_)
        col.segment_batch(self._packed, fa, fb, out)
        if self.has_moving:
            more = np.empty(fa.shape[0], dtype=np.bool_)
            mov.segment_batch(self._moving_packed, self.vehicle_radius, ta, tb, fa, fb, more)
            out |= more
        return out.reshape(shape)

    # -- description ------------------------------------------------------------------
    @property
    def is_empty(self) -> bool:
        return not (self.spheres or self.cylinders or self.boxes or self.walls
                    or (self.grid is not None and self.grid.occupancy.any()))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned (lower, upper) corners [m] around every obstacle (not inflated), the
        moving ones where they are at t = 0; zeros for an empty scene."""
        if self.has_moving:
            return self.obstacles_at(0.0).bounds()
        lo, hi = [], []
        for s in self.spheres:
            lo.append(s.centre - s.radius)
            hi.append(s.centre + s.radius)
        for c in self.cylinders:
            lo.append([c.centre[0] - c.radius, c.centre[1] - c.radius, c.z_min])
            hi.append([c.centre[0] + c.radius, c.centre[1] + c.radius, c.z_max])
        for b in self.solid_boxes():
            e = np.abs(b.rotation) @ b.half_extents
            lo.append(b.centre - e)
            hi.append(b.centre + e)
        if self.grid is not None and self.grid.occupancy.any():
            idx = self.grid.cells()
            lo.append(self.grid.origin + self.grid.resolution * idx.min(axis=0))
            hi.append(self.grid.origin + self.grid.resolution * (idx.max(axis=0) + 1))
        if not lo:
            return np.zeros(3), np.zeros(3)
        return np.min(lo, axis=0), np.max(hi, axis=0)

    def __repr__(self) -> str:
        g = "none" if self.grid is None else f"{self.grid.shape} with {int(self.grid.occupancy.sum())} occupied"
        return (f"Scene({self.name!r}, trajectory={self.trajectory!r}, vehicle_radius={self.vehicle_radius}, "
                f"{len(self.spheres)} spheres, {len(self.cylinders)} cylinders, {len(self.boxes)} boxes, "
                f"{len(self.walls)} walls, grid {g}, {len(self.moving())} moving)")
