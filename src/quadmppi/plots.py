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


def _draw_scene(ax, scene, alpha: float = 0.35) -> None:
    """Obstacles of a Scene on a 3-D axis: cylinders and spheres as surfaces, boxes and wall
    pieces as faces, voxels as their occupied cell centres."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    th = np.linspace(0, 2 * np.pi, 32)
    for c in scene.cylinders:
        z = np.array([c.z_min, c.z_max])
        T, Z = np.meshgrid(th, z)
        ax.plot_surface(c.centre[0] + c.radius * np.cos(T), c.centre[1] + c.radius * np.sin(T), Z,
                        color="0.35", alpha=alpha, linewidth=0)
    u, v = np.meshgrid(th, np.linspace(0, np.pi, 16))
    for s in scene.spheres:
        ax.plot_surface(s.centre[0] + s.radius * np.cos(u) * np.sin(v), s.centre[1] + s.radius * np.sin(u) * np.sin(v),
                        s.centre[2] + s.radius * np.cos(v), color="0.35", alpha=alpha, linewidth=0)
    _, _, _, boxes, occ, _ = scene.packed()
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    for b in boxes:
        R = b[6:15].reshape(3, 3)
        corners = b[0:3] + (signs * b[3:6]) @ R.T
        ax.add_collection3d(Poly3DCollection([corners[f] for f in faces], facecolor="0.35", alpha=alpha,
                                             edgecolor="0.2", linewidth=0.3))
    if occ.size:
        meta = scene.packed()[0]
        idx = np.argwhere(occ > 0)
        ctr = meta[2:5] + (idx + 0.5) * meta[5]
        ax.scatter(ctr[:, 0], ctr[:, 1], ctr[:, 2], s=4, c="0.3", marker="s", alpha=0.6)


def _equal_box(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, max((hi - lo).max() / 2, 1.0)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def plot_rollouts(scene, log, rollouts, costs, c_obs: float, path, title: str = "") -> None:
    """Fig. 1 / Fig. 9: obstacles, reference, flown path and one iteration's rollouts coloured
    by cost (green cheap → yellow dear), those that collide (cost ≥ c_obs) in red."""
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    _draw_scene(ax, scene)
    ref, p = log.reference[:, :3], log.state[:, :3]
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "b--", lw=1.2, label="reference")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:orange", lw=1.5, label="flown")
    hit = costs >= c_obs
    free = ~hit
    if free.any():
        c = costs[free]
        span = np.ptp(c) or 1.0
        cmap = plt.get_cmap("summer")
        for r, v in zip(rollouts[free], c):
            ax.plot(r[:, 0], r[:, 1], r[:, 2], color=cmap((v - c.min()) / span), lw=0.6, alpha=0.8)
    for r in rollouts[hit]:
        ax.plot(r[:, 0], r[:, 1], r[:, 2], color="red", lw=0.6, alpha=0.6)
    ax.plot([], [], color="green", lw=0.8, label="rollouts (cheap → dear)")
    ax.plot([], [], color="red", lw=0.8, label=f"colliding rollouts ({int(hit.sum())})")
    _equal_box(ax, np.vstack([ref, rollouts.reshape(-1, 3)]))
    ax.set_title(title or scene.name)
    ax.legend(loc="upper left", fontsize=8)
    _save(fig, path)


def plot_scene_loops(scene, log, path, title: str = "") -> None:
    """Fig. 10: obstacles, the reference and every flown loop."""
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    _draw_scene(ax, scene)
    ref, p = log.reference[:, :3], log.state[:, :3]
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "b-", lw=1.5, label="reference")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:orange", lw=0.5, alpha=0.7, label=f"flown ({log.loops} loops)")
    _equal_box(ax, ref)
    ax.set_title(title or f"{scene.name}: {log.collisions} collisions, min clearance {log.min_clearance:.2f} m")
    ax.legend(loc="upper left", fontsize=8)
    _save(fig, path)


def plot_faults(runs, path: str | os.PathLike, bound: float | None = 0.10) -> None:
    """Fault suite: tracking error mean (bar) and max (tick) per fault, one panel per trajectory,
    one bar per controller; a dashed line at `bound`."""
    faults = list(dict.fromkeys(r.fault for r in runs))
    trajs = list(dict.fromkeys(r.trajectory for r in runs))
    ctrls = list(dict.fromkeys(r.controller for r in runs))
    by = {(r.fault, r.trajectory, r.controller): r for r in runs}
    fig, axes = plt.subplots(len(trajs), 1, figsize=(min(16.0, max(8.0, 0.25 * len(faults) * len(ctrls))), 2.4 * len(trajs)),
                             sharex=True, squeeze=False)
    width = 0.8 / max(1, len(ctrls))
    x = np.arange(len(faults))
    for ax, t in zip(axes[:, 0], trajs):
        for i, c in enumerate(ctrls):
            mean = np.array([by[(f, t, c)].error_mean_m if (f, t, c) in by else np.nan for f in faults])
            mx = np.array([by[(f, t, c)].error_max_m if (f, t, c) in by else np.nan for f in faults])
            xs = x - 0.4 + width * (i + 0.5)
            ax.bar(xs, mean, width, label=c, color=f"C{i}")
            ax.plot(xs, mx, "_", color=f"C{i}", ms=8, mew=1.5)
        if bound is not None:
            ax.axhline(bound, color="k", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_ylabel(f"{t}\nerror [m]")
        ax.grid(axis="y", alpha=0.3, which="both")
    axes[0, 0].legend(ncol=len(ctrls), loc="upper left", fontsize=8, title="bar: mean, tick: max", title_fontsize=8)
    axes[-1, 0].set_xticks(x, faults, rotation=35, ha="right")
    axes[0, 0].set_title("Tracking error under faults" + (f" (dashed: {bound:.2f} m)" if bound is not None else ""))
    _save(fig, path)


def plot_estimate(log, vehicle, plant, path: str | os.PathLike, title: str = "") -> None:
    """The observer's thrust scale and force estimates against the plant's truth over one flight."""
    from .experiments.faults import truth

    eta, force = truth(log, vehicle, plant)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axes[0].plot(log.t, eta, "k-", lw=1.0, label="true η")
    axes[0].plot(log.t, log.estimate[:, 3], "C3-", lw=1.0, label="estimated η̂")
    axes[0].set_ylabel("thrust scale")
    axes[0].legend(loc="lower right", fontsize=8)
    for i, name in enumerate("xyz"):
        axes[1].plot(log.t, force[:, i], f"C{i}-", lw=0.8, alpha=0.6, label=f"true f_{name}")
        axes[1].plot(log.t, log.estimate[:, i], f"C{i}--", lw=1.2, label=f"f̂_{name}")
    axes[1].set_ylabel("force the model lacks [N]")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(ncol=3, fontsize=7, loc="lower right")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(title or f"{log.trajectory}: observer estimate vs truth")
    _save(fig, path)
