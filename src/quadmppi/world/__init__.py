"""The obstacle world (paper Sec. IV-D, eq. 22): scenes, their TOML files, collision queries.

    from quadmppi.world import Scene, scenes, load_scene
    scene = scenes.get("pillar")            # or Scene.load("my_scene.toml")
    scene.collides(points)                  # (n, 3) -> bool (n,): vehicle ball touches an obstacle
    scene.clearance(points)                 # (n, 3) -> (n,) m
    S = scene.packed()                      # arrays for kernels: collision.point_in_collision(S, x, y, z)

Scenes with moving obstacles (`scene.has_moving`) take the time: `scene.collides(points, t)`,
`scene.clearance(points, t)`, `scene.segment_collides(p0, p1, t0, t1)`; their moving part is
`scene.moving_packed()` for the kernels of `quadmppi.world.moving`.
"""
from __future__ import annotations

import os

from . import collision, moving, scenes
from .collision import clearance, point_in_collision, segment_in_collision
from .moving import moving_centre, moving_clearance, moving_count, moving_point_hit, moving_segment_hit
from .scene import (
    Box, Cylinder, FieldError, Motion, PathMotion, PendulumMotion, Scene, SinusoidMotion, Sphere, VelocityMotion,
    VoxelGrid, Wall, Window,
)

__all__ = [
    "Box", "Cylinder", "FieldError", "Motion", "PathMotion", "PendulumMotion", "Scene", "SinusoidMotion", "Sphere",
    "VelocityMotion", "VoxelGrid", "Wall", "Window", "clearance", "collision", "load_scene", "moving",
    "moving_centre", "moving_clearance", "moving_count", "moving_point_hit", "moving_segment_hit",
    "point_in_collision", "scenes", "segment_in_collision",
]


def load_scene(name_or_path: str | os.PathLike) -> Scene:
    """A built-in scene by name, or a scene file by a path ending in ``.toml``."""
    if isinstance(name_or_path, str) and name_or_path in scenes.NAMES:
        return scenes.get(name_or_path)
    if isinstance(name_or_path, (str, os.PathLike)) and os.fspath(name_or_path).lower().endswith(".toml"):
        return Scene.load(name_or_path)
    raise ValueError(
        f"unknown scene {name_or_path!r}: expected one of {', '.join(scenes.NAMES)} or a path to a .toml scene file"
    )
