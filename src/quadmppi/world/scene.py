"""Scenes: the obstacles of the paper's Sec. IV-D (eq. 22), their TOML form and packed arrays.

A `Scene` holds spheres, vertical cylinders, oriented boxes, walls with rectangular
windows and one voxel occupancy grid, plus the vehicle radius r that inflates them all:
the vehicle, a ball of radius r, collides iff its centre is within r of an obstacle.
`scene.packed()` is the tuple of plain arrays the kernels take (layout in `collision`);
`collides`, `clearance` and `segment_collides` are the same queries, vectorised on the host.
The TOML format is documented in docs/scenes.md.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from . import collision as col

__all__ = ["Box", "Cylinder", "FieldError", "Scene", "Sphere", "VoxelGrid", "Wall", "Window"]

DEFAULT_VEHICLE_RADIUS = 0.25  # m
DEFAULT_WALL_THICKNESS = 0.2  # m
DEFAULT_MAX_CLEARANCE = 2.0  # m, where the grid's clearance saturates
MIN_SEGMENT_STEP = 0.02  # m, segment sub-sampling step when r is smaller
_TOL = 1e-9  # m, slack of containment checks


# ---------------------------------------------------------------- validation
class FieldError(ValueError):
    """A bad value of one field: str is ``<field><detail>``, e.g. ``radius = -1: must be > 0 [m]``."""

    def __init__(self, field: str, detail: str, source: str | None = None) -> None:
        self.field, self.detail, self.source = field, detail, source
        head = f"scene {source!r}: " if source is not None else ""
        super().__init__(f"{head}{field}{detail}")

    def within(self, prefix: str) -> "FieldError":
        """The same error with the field named under `prefix` (``prefix.field``)."""
        return FieldError(f"{prefix}.{self.field}" if prefix else self.field, self.detail, self.source)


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
    """A finite float, optionally > gt or ≥ ge."""
    bound = f" > {gt:g}" if gt is not None else (f" >= {ge:g}" if ge is not None else "")
    allowed = f"must be a finite number{bound} [{unit}]"
    if not _is_number(value) or not math.isfinite(float(value)):
        raise _bad(name, value, allowed)
    v = float(value)
    if (gt is not None and not v > gt) or (ge is not None and not v >= ge):
        raise _bad(name, value, allowed)
    return v


def _vector(name: str, value: Any, n: int, what: str) -> np.ndarray:
    """A read-only float64 vector of n finite numbers (what: e.g. '[x, y, z] [m]')."""
    allowed = f"must be {n} finite numbers {what}"
    try:
        ok = all(_is_number(v) for v in np.asarray(value, dtype=object).reshape(-1)) and np.ndim(value) == 1
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _bad(name, value, allowed) from None
    if not ok or arr.shape != (n,) or not np.isfinite(arr).all():
        raise _bad(name, value, allowed)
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


# ---------------------------------------------------------------- primitives
@dataclass(frozen=True, eq=False)
class Sphere:
    """Ball ‖p − centre‖ ≤ radius."""

    centre: np.ndarray  # (3,) m
    radius: float  # m

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vector("centre", self.centre, 3, "[x, y, z] [m]"))
        object.__setattr__(self, "radius", _real("radius", self.radius, gt=0.0))

    def row(self) -> list[float]:
        return [*self.centre, self.radius]


@dataclass(frozen=True, eq=False)
class Cylinder:
    """Vertical pillar: ‖(x, y) − centre‖ ≤ radius, z_min ≤ z ≤ z_max."""

    centre: np.ndarray  # (2,) m, axis position (x, y)
    radius: float  # m
    z_max: float  # m
    z_min: float = 0.0  # m

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vector("centre", self.centre, 2, "[x, y] [m]"))
        object.__setattr__(self, "radius", _real("radius", self.radius, gt=0.0))
        _heights(self)

    def row(self) -> list[float]:
        return [*self.centre, self.radius, self.z_min, self.z_max]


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
        if not np.linalg.norm(self.end - self.start) > 0.0:
            raise _bad("end", self.end, f"must differ from start = {self.start.tolist()}")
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
    "sphere": {"centre": (True, "[x, y, z] [m]"), "radius": (True, "a number > 0 [m]")},
    "cylinder": {"centre": (True, "[x, y] [m] of the axis"), "radius": (True, "a number > 0 [m]"),
                 "z_max": (True, "a number > z_min [m]"), "z_min": (False, "a number [m], default 0")},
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


def _obstacle(kind: str, t: dict, where: str):
    _keys(t, where, kind)
    try:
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
            text = p.read_text(encoding="utf-8")
        except OSError as e:
            raise ValueError(f"scene {src!r}: cannot read: {e.strerror or e}") from None
        return cls.from_toml(text, src)

    def replace(self, **changes: Any) -> "Scene":
        """A copy with fields changed (validated again), e.g. ``scene.replace(vehicle_radius=0.4)``."""
        return dataclasses.replace(self, **changes)

    # -- TOML -------------------------------------------------------------------------
    def to_toml(self) -> str:
        """The scene in the TOML format that `load` reads (round trip exact)."""
        def num(v: float) -> str:
            return repr(float(v))

        def arr(a) -> str:
            return "[" + ", ".join(num(v) for v in np.asarray(a).reshape(-1)) + "]"

        out = [f"name = {json.dumps(self.name)}"]
        if self.trajectory is not None:
            out.append(f"trajectory = {json.dumps(self.trajectory)}")
        out.append(f"vehicle_radius = {num(self.vehicle_radius)}")
        for s in self.spheres:
            out += ["", "[[obstacles.sphere]]", f"centre = {arr(s.centre)}", f"radius = {num(s.radius)}"]
        for c in self.cylinders:
            out += ["", "[[obstacles.cylinder]]", f"centre = {arr(c.centre)}", f"radius = {num(c.radius)}",
                    f"z_min = {num(c.z_min)}", f"z_max = {num(c.z_max)}"]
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
        if self.spheres:
            sph = np.array([s.row() for s in self.spheres], dtype=np.float64)
        if self.cylinders:
            cyl = np.array([c.row() for c in self.cylinders], dtype=np.float64)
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
        """(meta, spheres, cylinders, boxes, occupancy, distance): read-only arrays, layout in
        `quadmppi.world.collision`; absent types are (0, m) arrays. Computed once per scene."""
        return self._packed

    # -- host queries -----------------------------------------------------------------
    @staticmethod
    def _points(points: Any, name: str = "points") -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 0 or p.shape[-1] != 3:
            raise ValueError(f"{name}: shape {p.shape}: must be (..., 3) positions [m]")
        return p

    def collides(self, points) -> np.ndarray:
        """bool (...): the vehicle ball centred at each point (..., 3) touches an obstacle."""
        p = self._points(points)
        flat = np.ascontiguousarray(p.reshape(-1, 3))
        out = np.empty(flat.shape[0], dtype=np.bool_)
        col.collides_batch(self._packed, flat, out)
        return out.reshape(p.shape[:-1])

    def clearance(self, points) -> np.ndarray:
        """float (...): distance from the vehicle ball at each point to the nearest obstacle [m]
        (negative when penetrating; +inf without obstacles; grid term saturates at max_clearance)."""
        p = self._points(points)
        flat = np.ascontiguousarray(p.reshape(-1, 3))
        out = np.empty(flat.shape[0])
        col.clearance_batch(self._packed, flat, out)
        return out.reshape(p.shape[:-1])

    def segment_collides(self, p0, p1) -> np.ndarray:
        """bool (...): the vehicle ball moving straight from p0 to p1 (each (..., 3)) touches an obstacle."""
        a, b = self._points(p0, "p0"), self._points(p1, "p1")
        if a.shape != b.shape:
            raise ValueError(f"p0, p1: shapes {a.shape} and {b.shape}: must be equal")
        fa = np.ascontiguousarray(a.reshape(-1, 3))
        fb = np.ascontiguousarray(b.reshape(-1, 3))
        out = np.empty(fa.shape[0], dtype=np.bool_)
        col.segment_batch(self._packed, fa, fb, out)
        return out.reshape(a.shape[:-1])

    # -- description ------------------------------------------------------------------
    @property
    def is_empty(self) -> bool:
        return not (self.spheres or self.cylinders or self.boxes or self.walls
                    or (self.grid is not None and self.grid.occupancy.any()))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned (lower, upper) corners [m] around every obstacle (not inflated);
        zeros for an empty scene."""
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
                f"{len(self.walls)} walls, grid {g})")
