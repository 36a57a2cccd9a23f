"""The built-in scenes (paper Sec. IV-D, Figs. 9–10), stored as TOML in ``quadmppi/scenes/``.

- ``pillar`` (Fig. 9): one cylindrical pillar at the midpoint of the straight line
  (−10, 0, 3) → (10, 0, 3) m; goes with trajectory ``pillar_line``.
- ``slanted_circle_pillars`` (Fig. 10a): pillars standing on the ``slanted_circle`` path,
  three of them forming a concave pocket (a dead end) around its leftmost point.
- ``line_walls`` (Fig. 10b): three walls across the ``line`` trajectory, each with a window
  beside the path, so the vehicle must dodge through it.
- ``voxel_demo``: an occupancy grid (boxes rasterised and single cells) on the ``line``.

docs/scenes.md gives each one's geometry and why it is shaped so.
"""
from __future__ import annotations

from functools import lru_cache
from importlib import resources

from .scene import Scene

__all__ = ["NAMES", "get", "path"]

NAMES: tuple[str, ...] = ("pillar", "slanted_circle_pillars", "line_walls", "voxel_demo")


def path(name: str):
    """The packaged TOML file of built-in scene `name` (an importlib Traversable)."""
    if name not in NAMES:
        raise ValueError(f"unknown scene {name!r}: expected one of {', '.join(NAMES)}")
    return resources.files("quadmppi").joinpath("scenes", f"{name}.toml")


@lru_cache(maxsize=None)
def get(name: str) -> Scene:
    """The built-in scene `name` (one of `NAMES`); ValueError for any other name."""
    if not isinstance(name, str):
        raise ValueError(f"unknown scene {name!r}: expected one of {', '.join(NAMES)}")
    return Scene.from_toml(path(name).read_text(encoding="utf-8"), source=name)
