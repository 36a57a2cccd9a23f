"""Figures: flown path against the reference (a 3-D view and a top view), tracking error per
axis and its norm over time with the effective sample size per iteration, scenes and rollouts
(and a GIF of a flight among moving obstacles: `animate_scene`)."""
from __future__ import annotations

import math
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


def _as_list(logs) -> list:
    return list(logs) if isinstance(logs, (list, tuple)) else [logs]


def _log_colour(i: int) -> str:
    """Colour of the i-th flown path: C1, C2, … (C0 is too close to the blue reference)."""
    return f"C{i + 1}"


def _max_error(log) -> tuple[int, float]:
    """Index and size [m] of the largest position error of a log (−1, nan when empty)."""
    e = np.linalg.norm(log.state[:, :3] - log.reference[:, :3], axis=1)
    if not len(e) or not np.isfinite(e).any():
        return -1, float("nan")
    k = int(np.nanargmax(e))
    return k, float(e[k])


def plot_path_3d(logs, path: str | os.PathLike, title: str = "", scene=None) -> None:
    """Reference (first log's) and the flown paths of one or more FlightLogs: a 3-D view (left)
    and a top view x–y with equal axes (right, `_draw_scene_top`), so that an error the equal-axis
    3-D view hides shows; each log's largest position error marked in both (reference point to
    flown point). With a `scene`, its obstacles in both views (`_draw_scene`; moving ones where
    they are at t = 0)."""
    logs = _as_list(logs)
    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1, projection="3d", label="3d view")
    if scene is not None:
        _draw_scene(ax, scene)
    ref = logs[0].reference[:, :3]
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "b--", lw=1.2, label="reference")
    for i, log in enumerate(logs):
        p = log.state[:, :3]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=_log_colour(i), lw=1.0, label=f"{log.controller}")
        k, e = _max_error(log)
        if k >= 0:
            seg = np.array([log.reference[k, :3], p[k]])
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="k", lw=1.5)
            ax.scatter([p[k, 0]], [p[k, 1]], [p[k, 2]], color=_log_colour(i), edgecolor="k", s=30, zorder=5)
    pts = [ref] + [log.state[:, :3] for log in logs]
    _equal_box(ax, np.vstack([q[np.isfinite(q).all(axis=1)] for q in pts]))
    name = f"{logs[0].trajectory}" + (f" through {scene.name}" if scene is not None else "")
    ax.set_title(title or name)
    ax.legend(loc="upper left", fontsize=8)

    top = fig.add_subplot(1, 2, 2, label="top view")
    if scene is not None:
        _draw_scene_top(top, scene)
    top.plot(ref[:, 0], ref[:, 1], "b--", lw=1.2, label="reference")
    for i, log in enumerate(logs):
        p = log.state[:, :3]
        top.plot(p[:, 0], p[:, 1], color=_log_colour(i), lw=1.0, label=f"{log.controller}", gid="flown")
        k, e = _max_error(log)
        if k >= 0:
            top.plot([log.reference[k, 0], p[k, 0]], [log.reference[k, 1], p[k, 1]], color="k", lw=1.5)
            top.plot([p[k, 0]], [p[k, 1]], "o", color=_log_colour(i), mec="k", ms=6,
                     label=f"{log.controller}: max error {e:.2f} m at t = {log.t[k]:.2f} s")
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.grid(alpha=0.3)
    top.set_title("top view (x–y)")
    top.legend(loc="best", fontsize=8)
    _save(fig, path)


def plot_error(logs, path: str | os.PathLike, title: str = "") -> None:
    """Position error p − p_ref of one or more FlightLogs against time: one panel per axis
    (e_x, e_y, e_z [m], each on its own scale), then ‖e‖ with its mean and max, then — where a
    log has it (MPPI; NaN for the baselines) — the effective sample size 1/Σw² of each
    iteration's rollout weights (`FlightLog.ess`, log scale)."""
    logs = _as_list(logs)
    with_ess = [log for log in logs if log.ess is not None and np.isfinite(log.ess).any()]
    rows = 4 + bool(with_ess)
    fig, axes = plt.subplots(rows, 1, figsize=(8, 1.55 * rows + 0.8), sharex=True)
    for ax, lab in zip(axes, ("ex", "ey", "ez", "norm", "ess")):
        ax.set_label(lab)
        ax.grid(alpha=0.3)
    for i, log in enumerate(logs):
        col = _log_colour(i)
        e = log.state[:, :3] - log.reference[:, :3]
        for j, name in enumerate("xyz"):
            big = float(np.nanmax(np.abs(e[:, j]))) if len(e) else float("nan")
            axes[j].plot(log.t, e[:, j], color=col, lw=1.0, gid=f"e{name}", label=f"{log.controller}: max |e_{name}| {big:.3f} m")
        n = np.linalg.norm(e, axis=1)
        mean = float(np.nanmean(n)) if len(n) else float("nan")
        big = float(np.nanmax(n)) if len(n) else float("nan")
        axes[3].plot(log.t, n, color=col, lw=1.0, gid="norm", label=f"{log.controller}: mean {mean:.3f} m, max {big:.3f} m")
        axes[3].axhline(mean, color=col, lw=0.8, ls=":")
        if with_ess and log.ess is not None and np.isfinite(log.ess).any():
            med = float(np.nanmedian(log.ess))
            axes[4].plot(log.t, log.ess, color=col, lw=0.8, gid="ess", label=f"{log.controller}: median {med:.1f}")
    for j, name in enumerate("xyz"):
        axes[j].axhline(0.0, color="k", lw=0.6)
        axes[j].set_ylabel(f"e_{name} [m]")
    axes[3].set_ylabel("‖e‖ [m]")
    if with_ess:
        axes[4].set_ylabel("ESS")
        axes[4].set_yscale("log")
    for ax in axes:
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title or f"{logs[0].trajectory}: position error p − p_ref")
    _save(fig, path)


def _round_surfaces(ax, spheres, cylinders, alpha: float, color="0.35") -> list:
    """Spheres and cylinders as surfaces on a 3-D axis; returns the artists."""
    out = []
    th = np.linspace(0, 2 * np.pi, 32)
    for c in cylinders:
        z = np.array([c.z_min, c.z_max])
        T, Z = np.meshgrid(th, z)
        out.append(ax.plot_surface(c.centre[0] + c.radius * np.cos(T), c.centre[1] + c.radius * np.sin(T), Z,
                                   color=color, alpha=alpha, linewidth=0))
    u, v = np.meshgrid(th, np.linspace(0, np.pi, 16))
    for s in spheres:
        out.append(ax.plot_surface(s.centre[0] + s.radius * np.cos(u) * np.sin(v),
                                   s.centre[1] + s.radius * np.sin(u) * np.sin(v),
                                   s.centre[2] + s.radius * np.cos(v), color=color, alpha=alpha, linewidth=0))
    return out


def _draw_scene(ax, scene, alpha: float = 0.35, t: float | None = None) -> None:
    """Obstacles of a Scene on a 3-D axis: cylinders and spheres as surfaces, boxes and wall
    pieces as faces, voxels as their occupied cell centres; moving obstacles where they are
    at time t [s] (default 0)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if getattr(scene, "has_moving", False):
        scene = scene.obstacles_at(0.0 if t is None else t)
    _round_surfaces(ax, scene.spheres, scene.cylinders, alpha)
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


def plot_rollouts(scene, log, rollouts, costs, c_obs: float, path, title: str = "", t: float | None = None,
                  guides=None, guide_path=None) -> None:
    """Fig. 1 / Fig. 9: obstacles, reference, flown path and one iteration's rollouts coloured
    by cost (green cheap → yellow dear), those that collide (cost ≥ c_obs) in red; moving
    obstacles drawn where they are at time t [s] (default 0). guides: [(name, positions
    (N+1, 3))] of the unperturbed guide rollouts; guide_path (m, 3): the global guide's repaired
    reference over the horizon."""
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    _draw_scene(ax, scene, t=t)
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
    if len(rollouts):  # every rollout starts where the planner put the drone at this iteration
        x0 = rollouts[0, 0]
        ax.scatter([x0[0]], [x0[1]], [x0[2]], color="k", s=25, zorder=6, label="drone at this iteration")
    ax.plot([], [], color="green", lw=0.8, label="rollouts (cheap → dear)")
    ax.plot([], [], color="red", lw=0.8, label=f"colliding rollouts ({int(hit.sum())})")
    if guide_path is not None and len(guide_path):
        g = np.asarray(guide_path)
        ax.plot(g[:, 0], g[:, 1], g[:, 2], color="black", lw=2.0, label="global guide (repaired reference)")
    for (name, r), col in zip(guides or (), ("tab:purple", "tab:cyan", "tab:brown")):
        ax.plot(r[:, 0], r[:, 1], r[:, 2], color=col, lw=1.8, label=f"guide rollout: {name}")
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


# ---------------------------------------------------------------- animation
def _footprints(scene) -> list[np.ndarray]:
    """Top-view outlines (m, 2) of a static scene's boxes and wall pieces (convex hulls)."""
    from scipy.spatial import ConvexHull

    out = []
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    for b in scene.packed()[3]:
        corners = (b[0:3] + (signs * b[3:6]) @ b[6:15].reshape(3, 3).T)[:, :2]
        try:
            out.append(corners[ConvexHull(corners).vertices])
        except Exception:  # a degenerate (zero-area) footprint
            out.append(corners)
    return out


def _draw_scene_top(ax, scene, alpha: float = 0.45, t: float | None = None) -> None:
    """Obstacles of a Scene seen from above on a 2-D axis (x–y): cylinders and spheres as discs,
    boxes and wall pieces as their footprints, voxels as their occupied columns; moving obstacles
    where they are at time t [s] (default 0)."""
    from matplotlib.patches import Circle, Polygon

    if getattr(scene, "has_moving", False):
        scene = scene.obstacles_at(0.0 if t is None else t)
    for c in scene.cylinders:
        ax.add_patch(Circle(c.centre[:2], c.radius, color="0.35", alpha=alpha, lw=0))
    for s in scene.spheres:
        ax.add_patch(Circle(s.centre[:2], s.radius, color="0.35", alpha=alpha, lw=0))
    for poly in _footprints(scene):
        ax.add_patch(Polygon(poly, closed=True, color="0.35", alpha=alpha, lw=0))
    if scene.grid is not None and scene.grid.occupancy.any():
        g = scene.grid
        xy = np.unique(g.cells()[:, :2], axis=0)
        ctr = g.origin[:2] + (xy + 0.5) * g.resolution
        ax.scatter(ctr[:, 0], ctr[:, 1], s=3, c="0.35", marker="s")


def animate_scene(scene, log, path, t0: float | None = None, t1: float | None = None, fps: float = 20,
                  view: str = "top", dpi: int = 72) -> None:
    """A GIF of one pass of a flight: the obstacles at each frame's time (moving ones moved,
    in red; in the top view drawn faint while out of the drone's height band), the reference
    (dashed), the path flown so far and the drone (a disc or ball of the vehicle radius).
    Frames every 1/fps s of simulated time from t0 (default the log's start) to t1 (default
    one trajectory period later, or the log's end); view "top" (x-y) or "3d"; ~200-300 kB
    for 4 s at 20 fps and the default dpi. Written whole (temporary file, then rename)."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle

    from .world.scene import Cylinder, Sphere

    if view not in ("top", "3d"):
        raise ValueError(f"view = {view!r}: expected top or 3d")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps = {fps!r}: must be a finite number > 0")
    tl = np.asarray(log.t, dtype=np.float64)
    if len(tl) < 2:
        raise ValueError("log: needs at least 2 logged periods to animate")
    t0 = float(tl[0]) if t0 is None else float(t0)
    if t1 is None:
        period = float(getattr(log, "period", 0.0) or 0.0)
        t1 = min(t0 + period, float(tl[-1])) if period > 0 else float(tl[-1])
    t1 = float(t1)
    if not t1 > t0:
        raise ValueError(f"t0 = {t0}, t1 = {t1}: need t1 > t0")
    times = t0 + np.arange(int(math.floor((t1 - t0) * fps + 1e-9)) + 1) / fps
    pos = np.column_stack([np.interp(times, tl, log.state[:, i]) for i in range(3)])
    keep = (tl >= t0 - 1e-9) & (tl <= t1 + 1e-9)
    ref = log.reference[keep, :3]
    flown_t, flown = tl[keep], log.state[keep, :3]
    moving = scene.moving() if getattr(scene, "has_moving", False) else ()
    static = scene.static() if moving else scene
    r = float(getattr(scene, "vehicle_radius", 0.25))
    snap = [tuple(o.at(t) for o in moving) for t in times]

    pts = [ref, flown, pos]
    lo, hi = static.bounds()
    if not static.is_empty:
        pts.append(np.array([lo, hi]))
    for objs in snap:
        for o in objs:
            c = o.centre if o.centre.shape == (3,) else np.array([*o.centre, 0.5 * (o.z_min + o.z_max)])
            pts.append(np.array([c - o.radius, c + o.radius]))
    allp = np.vstack(pts)

    fig = plt.figure(figsize=(6.4, 4.8) if view == "top" else (6.0, 5.0))
    if view == "top":
        ax = fig.add_subplot()
        _draw_scene_top(ax, static, alpha=0.6)
        discs = [ax.add_patch(Circle(o.centre[:2], o.radius, color="tab:red", alpha=0.75, lw=0)) for o in snap[0]]
        ax.plot(ref[:, 0], ref[:, 1], "b--", lw=1.0, label="reference")
        (line,) = ax.plot([], [], color="tab:orange", lw=1.4, label="flown")
        drone = ax.add_patch(Circle(pos[0, :2], r, color="tab:orange", zorder=5))
        lo2, hi2 = allp[:, :2].min(axis=0) - 0.5, allp[:, :2].max(axis=0) + 0.5
        ax.set_xlim(lo2[0], hi2[0])
        ax.set_ylim(lo2[1], hi2[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.25)
        ax.legend(loc="upper right", fontsize=7)

        def draw(k: int):
            z = pos[k, 2]
            for d, o in zip(discs, snap[k]):
                d.center = tuple(o.centre[:2])
                if isinstance(o, Sphere):
                    level = abs(o.centre[2] - z) <= o.radius + r
                else:
                    level = o.z_min - r <= z <= o.z_max + r
                d.set_alpha(0.8 if level else 0.25)
            m = flown_t <= times[k] + 1e-9
            line.set_data(flown[m, 0], flown[m, 1])
            drone.center = tuple(pos[k, :2])
            ax.set_title(f"{scene.name}: t = {times[k]:.2f} s", fontsize=9)
            return []
    else:
        ax = fig.add_subplot(projection="3d")
        _draw_scene(ax, static, alpha=0.3)
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "b--", lw=1.0, label="reference")
        (line,) = ax.plot([], [], [], color="tab:orange", lw=1.4, label="flown")
        (drone,) = ax.plot([pos[0, 0]], [pos[0, 1]], [pos[0, 2]], "o", color="tab:orange", ms=6)
        _equal_box(ax, allp)
        ax.legend(loc="upper left", fontsize=7)
        live: list = []

        def draw(k: int):
            for a in live:
                a.remove()
            live[:] = _round_surfaces(ax, [o for o in snap[k] if isinstance(o, Sphere)],
                                      [o for o in snap[k] if isinstance(o, Cylinder)], 0.6, "tab:red")
            m = flown_t <= times[k] + 1e-9
            line.set_data_3d(flown[m, 0], flown[m, 1], flown[m, 2])
            drone.set_data_3d([pos[k, 0]], [pos[k, 1]], [pos[k, 2]])
            ax.set_title(f"{scene.name}: t = {times[k]:.2f} s", fontsize=9)
            return []

    anim = FuncAnimation(fig, draw, frames=len(times), interval=1000.0 / fps, blit=False)
    with atomic_path(path) as tmp:
        anim.save(tmp, writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)


def plot_sweep(rows, factor: str, path: str | os.PathLike):
    """A sweep's runs as box plots: one panel per level of `factor` (trajectory, scene or fault),
    one box per configuration over its runs' mean position error (seeds and the other factors);
    a cross marks a run that diverged or collided. Returns `path`."""
    from .experiments.sweep import configuration

    levels = list(dict.fromkeys(r[factor] for r in rows))
    confs = list(dict.fromkeys(configuration(r) for r in rows))
    cols = min(4, len(levels))
    nrows = math.ceil(len(levels) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(max(4.0, 0.6 * len(confs) + 1.5) * cols, 3.2 * nrows),
                             squeeze=False, sharey=True)
    for ax, lv in zip(axes.flat, levels):
        data, bad_x, bad_y = [], [], []
        for i, c in enumerate(confs):
            rs = [r for r in rows if r[factor] == lv and configuration(r) == c]
            data.append([r["error_mean_m"] for r in rs if math.isfinite(r["error_mean_m"])] or [np.nan])
            for r in rs:
                if r["diverged"] or r["collisions"]:
                    bad_x.append(i + 1)
                    bad_y.append(r["error_mean_m"])
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(confs) + 1), confs, rotation=30, ha="right", fontsize=8)
        if bad_x:
            ax.plot(bad_x, bad_y, "rx", ms=7, label="diverged / collided")
            ax.legend(fontsize=7)
        ax.set_title(f"{factor} {lv}", fontsize=9)
        ax.set_yscale("log")
        ax.grid(axis="y", alpha=0.3, which="both")
    for ax in list(axes.flat)[len(levels):]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("mean position error [m]")
    _save(fig, path)
    return path


def plot_tune_history(result, path: str | os.PathLike) -> None:
    """A `quadmppi tune` search: each trial's training value, the best so far, and the finalists'
    held-out means (at their trial, the base at trial 0)."""
    from .experiments.tune import history

    xs, ys = history(result)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(xs, ys, "o", color="C0", ms=4, label="trial (training seeds)")
    if ys:
        ax.step(xs, np.minimum.accumulate(ys), where="post", color="C0", lw=1.2, label="best so far")
    for f in result["finalists"]:
        x = 0 if f["number"] is None else f["number"]
        ax.plot([x], [f["heldout"]], "s" if f["name"] != result["best"] else "*", color="C3",
                ms=7 if f["name"] != result["best"] else 12)
    ax.plot([], [], "s", color="C3", label="finalist, held-out seeds (★ best)")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"mean {result['spec'].tune.objective} [m]")
    ax.set_title(f"tune {result['spec'].name}: {result['spec'].tune.sampler}, seed {result['spec'].tune.seed}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_tune_importance(result, path: str | os.PathLike) -> None:
    """The importance of each searched parameter (fANOVA or PED-ANOVA: `tune.tune`)."""
    imp = result["importance"]
    fig, ax = plt.subplots(figsize=(6, 0.5 * max(2, len(imp)) + 1))
    if imp:
        keys = list(imp)[::-1]
        ax.barh(keys, [imp[k] for k in keys], color="C0")
        ax.set_xlabel(f"importance ({result.get('importance_method', '')})")
    else:
        ax.text(0.5, 0.5, "too few trials for importances", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    ax.set_title(f"tune {result['spec'].name}: parameter importance")
    _save(fig, path)
