"""Figures: flown path against the reference, tracking error over time."""
from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .io import atomic_path  # noqa: E402


def _save(fig, path: str | os.PathLike) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_path_3d(logs, path: str | os.PathLike, title: str = "") -> None:
    """Reference (first log's) and the flown paths of one or more FlightLogs, in 3-D."""
    logs = logs if isinstance(logs, (list, tuple)) else [logs]
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ref = logs[0].reference[:, :3]
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "b--", lw=1.2, label="reference")
    for log in logs:
        p = log.state[:, :3]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], lw=1.0, label=f"{log.controller}")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    lo, hi = ref.min(axis=0), ref.max(axis=0)
    mid, half = (lo + hi) / 2, max((hi - lo).max() / 2, 1.0)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_title(title or f"{logs[0].trajectory}")
    ax.legend(loc="upper left")
    _save(fig, path)


def plot_error(logs, path: str | os.PathLike, title: str = "") -> None:
    """Position error ‖p − p_ref‖ over time, with its mean."""
    logs = logs if isinstance(logs, (list, tuple)) else [logs]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for log in logs:
        e = np.linalg.norm(log.state[:, :3] - log.reference[:, :3], axis=1)
        ax.plot(log.t, e, lw=1.0, label=f"{log.controller}: mean {e.mean():.3f} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position error [m]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or f"{logs[0].trajectory}")
    _save(fig, path)
