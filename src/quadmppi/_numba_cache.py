"""Numba's disk cache, keyed on the package's source.

Numba keys a cached kernel on its own source file's timestamp only. A kernel that inlines
functions from another module (the rollout kernel inlines `mppi/cost.py`, `world/field.py`,
`model/dynamics.py`) would load stale machine code after an edit of one of those modules. So
quadmppi points Numba's cache at a directory named by a hash of every `.py` file of the
package: any edit gives a new directory, and so a fresh compile; an unchanged tree reuses it.

Where: `<package>/__pycache__/numba-<hash>` when the package directory is writable (a source
checkout), else `~/.cache/quadmppi/numba-<hash>` (an installed package). Older `numba-*`
siblings are removed. A user's own `NUMBA_CACHE_DIR` is respected and left as it is.
This must run before any `@njit(cache=True)` function is defined: `quadmppi/__init__.py`
calls `configure()` first.
"""
from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def source_hash(root: Path = PACKAGE) -> str:
    """sha256 (16 hex digits) of every .py file under `root`: relative path and content."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def cache_dir(root: Path = PACKAGE) -> Path:
    """The cache directory for the source under `root` (module docstring)."""
    name = f"numba-{source_hash(root)}"
    local = root / "__pycache__"
    try:
        local.mkdir(exist_ok=True)
        if os.access(local, os.W_OK):
            return local / name
    except OSError:
        pass
    return Path.home() / ".cache" / "quadmppi" / name


def configure(root: Path = PACKAGE) -> Path | None:
    """Point Numba's cache at `cache_dir(root)` (unless NUMBA_CACHE_DIR is set); prune older ones."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    from numba.core import config

    target = cache_dir(root)
    try:
        target.mkdir(parents=True, exist_ok=True)
        for old in target.parent.glob("numba-*"):
            if old != target and old.is_dir():
                shutil.rmtree(old, ignore_errors=True)
    except OSError:
        return None  # an unwritable home as well: Numba's own default stands
    config.CACHE_DIR = str(target)
    return target
