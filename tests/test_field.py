"""The distance field (quadmppi.world.field) against the scene's exact geometry: the
interpolation error bound, exact values at the samples, the box and the empty field, the
segment guarantee (no tunnelling), incremental updates and argument checks."""
from __future__ import annotations

import math
import re
import threading

import numpy as np
import pytest

from quadmppi.world import Box, Cylinder, Scene, Sphere, VoxelGrid, Wall, Window
from quadmppi.world import field as fd
from quadmppi.world.field import FM_CAP, FM_ERR, FM_RADIUS, DistanceField

R = 0.25  # vehicle radius of the tests [m]
H = 0.1  # field resolution of the tests [m]
F32 = 2.0 ** -23  # relative float32 rounding slack (2 ulp of 2^-24)


def rot(yaw: float, pitch: float, roll: float) -> np.ndarray:
    cy, sy, cp, sp, cr, sr = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll),
                              math.sin(roll))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def voxel_grid() -> VoxelGrid:
    """An L-shaped block, a 1-cell pillar and a stray voxel in 0.2 m cells."""
    occ = np.zeros((12, 10, 8), bool)
    occ[2:6, 2:8, 0:5] = True
    occ[2:9, 2:4, 0:5] = True
    occ[10, 7, 0:8] = True
    occ[8, 8, 6] = True
    return VoxelGrid([-1.0, -1.0, 0.0], 0.2, occ)


SCENES = {
    "sphere": lambda: Scene(spheres=(Sphere([0.3, -0.2, 2.0], 0.8),), vehicle_radius=R),
    "cylinder": lambda: Scene(cylinders=(Cylinder([0.5, 0.4], 0.5, z_min=1.0, z_max=2.5),), vehicle_radius=R),
    "oriented_box": lambda: Scene(boxes=(Box([0.2, 0.1, 1.2], [0.5, 0.25, 0.35], rot(0.4, 0.6, -0.3)),),
                                  vehicle_radius=R),
    "wall_window": lambda: Scene(walls=(Wall([-1.5, -0.5], [1.5, 1.5], z_max=3.0, thickness=0.2,
                                             windows=(Window(1.8, 1.5, 0.9, 1.0),)),), vehicle_radius=R),
    "voxel_grid": lambda: Scene(grid=voxel_grid(), vehicle_radius=R),
}


def exact_sd(scene: Scene, p: np.ndarray) -> np.ndarray:
    """min over the obstacle pieces of the signed distance at p (the scene's exact query)."""
    return scene.clearance(p) + scene.vehicle_radius


def near(scene: Scene, rng, n: int, margin: float) -> np.ndarray:
    lo, hi = scene.bounds()
    return rng.uniform(lo - margin, hi + margin, (n, 3))


@pytest.fixture(scope="module")
def fields():
    return {name: (make(), DistanceField.from_scene(make(), resolution=H)) for name, make in SCENES.items()}


# ---------------------------------------------------------------- values
@pytest.mark.parametrize("name", list(SCENES))
def test_interpolation_error_within_bound(name, fields):
    scene, f = fields[name]
    F = f.packed
    err = F[0][FM_ERR]
    assert err == pytest.approx(math.sqrt(3) / 2 * H, abs=1e-6)
    rng = np.random.default_rng(11)
    p = np.concatenate([near(scene, rng, 20000, 0.6), near(scene, rng, 5000, f.cap)])
    ex = exact_sd(scene, p)
    sd = np.empty(len(p))
    fd.field_sd_batch(F, np.ascontiguousarray(p), sd)
    use = np.abs(ex) < f.cap - H
    assert use.sum() > 15000 and (ex[use] < 0).sum() > 200  # points inside and out
    assert np.abs(sd[use] - ex[use]).max() <= err
    clear = np.empty(len(p))
    fd.field_clearance_batch(F, np.ascontiguousarray(p), clear)
    assert np.array_equal(clear, sd - R)


def test_interpolation_against_closed_forms(fields):
    """Independent of the scene code: a sphere's and a cylinder's distance by formula."""
    rng = np.random.default_rng(3)
    scene, f = fields["sphere"]
    p = near(scene, rng, 20000, 1.0)
    ex = np.linalg.norm(p - [0.3, -0.2, 2.0], axis=1) - 0.8
    use = np.abs(ex) < f.cap - H
    assert np.abs(f.sd(p)[use] - ex[use]).max() <= f.error
    scene, f = fields["cylinder"]
    p = near(scene, rng, 20000, 1.0)
    a = np.linalg.norm(p[:, :2] - [0.5, 0.4], axis=1) - 0.5
    b = np.abs(p[:, 2] - 1.75) - 0.75
    ex = np.hypot(np.maximum(a, 0), np.maximum(b, 0)) + np.minimum(np.maximum(a, b), 0)
    use = np.abs(ex) < f.cap - H
    assert np.abs(f.sd(p)[use] - ex[use]).max() <= f.error


def test_exact_at_sample_points():
    scene = Scene(spheres=(Sphere([1.5, 0.0, 2.0], 0.4),), cylinders=(Cylinder([0.0, 0.5], 0.3, z_max=3.0),),
                  boxes=(Box([-0.8, -0.6, 1.0], [0.3, 0.5, 0.4], rot(0.3, 0.2, 0.1)),),
                  walls=(Wall([-2.0, 1.5], [2.0, 1.5], z_max=2.5, windows=(Window(2.0, 1.2, 0.8, 0.8),)),),
                  grid=voxel_grid(), vehicle_radius=R)
    f = DistanceField.from_scene(scene, resolution=H, cap=1.5)
    vals = f.packed[1]
    rng = np.random.default_rng(5)
    idx = np.stack([rng.integers(0, n, 30000) for n in f.shape], 1)
    p = f.origin + H * idx
    ex = np.clip(exact_sd(scene, p), -f.cap, f.cap)
    assert (np.abs(ex) < f.cap).sum() > 5000
    tol = F32 * f.cap + 1e-12
    assert np.abs(vals[tuple(idx.T)] - ex).max() <= tol
    assert np.abs(f.sd(p) - ex).max() <= tol + 1e-9


def test_outside_box_empty_scene_and_non_finite(fields):
    scene, f = fields["cylinder"]
    cap = f.cap
    lo, hi = f.origin, f.upper
    assert np.all(lo <= scene.bounds()[0] - cap - R + 1e-9) and np.all(hi >= scene.bounds()[1] + cap + R - 1e-9)
    out = np.array([lo - 0.01, hi + 0.01, [lo[0] - 5, 0.0, 1.0], [0.0, hi[1] + 1e6, 1.0], [1e300, 0.0, 0.0]])
    assert np.array_equal(f.sd(out), np.full(len(out), cap))
    bad = np.array([[np.nan, 0.5, 1.5], [0.5, np.inf, 1.5], [0.5, 0.4, -np.inf]])
    assert np.array_equal(f.sd(bad), np.full(3, -cap))
    assert np.array_equal(f.clearance(bad), np.full(3, -cap - R))
    seg = np.empty(2)
    fd.field_segment_batch(f.packed, np.array([[0.5, 0.4, 5.0], [np.nan, 0.0, 0.0]]),
                           np.array([[np.inf, 0.4, 5.0], [1.0, 0.0, 0.0]]), -np.inf, seg)
    assert np.array_equal(seg, np.full(2, -cap - R))

    empty = DistanceField.from_scene(Scene(vehicle_radius=0.3), resolution=0.2, cap=1.5)
    assert empty.shape == (2, 2, 2) and np.all(empty.packed[1] == np.float32(1.5))
    p = np.random.default_rng(0).uniform(-50, 50, (1000, 3))
    assert np.array_equal(empty.sd(p), np.full(1000, 1.5))
    assert np.array_equal(empty.clearance(p), np.full(1000, 1.5 - 0.3))
    F = fd.empty_field(0.3, 1.5)
    assert [a.dtype for a in F] == [a.dtype for a in empty.packed] and not F[1].flags.writeable
    assert F[0][FM_CAP] == 1.5 and F[0][FM_RADIUS] == 0.3


def test_max_cells_coarsens_and_keeps_the_bound():
    scene = SCENES["oriented_box"]()
    f = DistanceField.from_scene(scene, resolution=0.05, cap=1.0, max_cells=20000)
    assert int(np.prod(f.shape)) <= 20000 and f.resolution > 0.05
    assert f.error == pytest.approx(math.sqrt(3) / 2 * f.resolution + 2.0 ** -22, rel=1e-12)
    p = near(scene, np.random.default_rng(8), 20000, 0.8)
    ex = exact_sd(scene, p)
    use = np.abs(ex) < f.cap - f.resolution
    assert np.abs(f.sd(p)[use] - ex[use]).max() <= f.error


# ---------------------------------------------------------------- segments
def dense_min_clearance(scene: Scene, p0: np.ndarray, p1: np.ndarray, n: int = 300) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    pts = p0[:, None, :] + s[None, :, None] * (p1 - p0)[:, None, :]
    return scene.clearance(pts).min(axis=1)


def test_segment_guarantee_on_random_segments():
    scene = Scene(spheres=(Sphere([1.2, 0.8, 1.5], 0.35),), cylinders=(Cylinder([0.0, 0.0], 0.4, z_max=3.0),),
                  boxes=(Box([-1.2, 0.9, 1.2], [0.4, 0.2, 0.6], rot(0.5, 0.3, 0.0)),),
                  walls=(Wall([-1.5, -1.2], [1.5, -1.2], z_max=3.0, thickness=0.1,
                              windows=(Window(1.5, 1.5, 0.9, 0.9),)),), vehicle_radius=R)
    f = DistanceField.from_scene(scene, resolution=H, cap=1.5)
    err = f.error
    rng = np.random.default_rng(21)
    # rollout steps (0.05 to 3 m), and long motions (20 to 60 m, the floor step L/64 then
    # exceeds the obstacles' chords) through points near the obstacles
    n, n_long = 4000, 1000
    q = rng.uniform([-2.5, -2.5, 0.0], [2.5, 2.5, 3.5], (n + n_long, 3))
    d = rng.normal(size=(n + n_long, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    length = np.concatenate([rng.uniform(0.05, 3.0, n), rng.uniform(20.0, 60.0, n_long)])
    a = rng.uniform(0.0, 1.0, n + n_long) * np.where(length > 3.0, length, 0.0)
    p0 = q - a[:, None] * d
    p1 = p0 + length[:, None] * d
    n += n_long
    v = np.empty(n)
    fd.field_segment_batch(f.packed, p0, p1, -np.inf, v)
    truth = np.concatenate([dense_min_clearance(scene, p0[:-n_long], p1[:-n_long]),
                            dense_min_clearance(scene, p0[-n_long:], p1[-n_long:], 4000)])
    hits = scene.segment_collides(p0, p1)
    free = v > err
    assert free.sum() > 1000 and hits.sum() > 1000 and (truth <= 0).sum() > 1000
    assert free[-n_long:].sum() > 50 and (truth[-n_long:] <= 0).sum() > 50
    assert not hits[free].any()
    assert np.all(truth[free] > 0)
    assert np.all(v[truth <= 0] <= err)
    # stopping early returns a value <= stop exactly where the full minimum is <= stop
    for stop in (0.0, err):
        w = np.empty(n)
        fd.field_segment_batch(f.packed, p0, p1, stop, w)
        assert np.array_equal(w <= stop, v <= stop)
        assert np.all(w[v > stop] == v[v > stop])


def test_segment_through_obstacles_returns_at_most_stop(fields):
    for name in ("sphere", "cylinder", "oriented_box", "voxel_grid"):
        scene, f = fields[name]
        lo, hi = scene.bounds()
        c = 0.5 * (lo + hi)
        if name == "voxel_grid":
            c = np.array([-1.0 + 0.2 * 3.5, -1.0 + 0.2 * 4.5, 0.5])  # inside the block
        assert scene.collides(c[None])[0]
        rng = np.random.default_rng(2)
        d = rng.normal(size=(200, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        p0, p1 = c - 1.5 * d, c + 1.5 * d
        for stop in (0.0, f.error, -0.2):
            v = np.empty(200)
            fd.field_segment_batch(f.packed, p0, p1, stop, v)
            assert np.all(v <= stop), name


def test_thin_wall_is_not_tunnelled():
    """0.2 m wall across x = 0 (y ∈ [-3, 3], z ∈ [0, 4]); motions across it at 1.2 m per step
    and 60 m per step (the floor step L/64 ~ 0.94 m then exceeds the inflated 0.7 m thickness)."""
    scene = Scene(walls=(Wall([0.0, -3.0], [0.0, 3.0], z_max=4.0, thickness=0.2),), vehicle_radius=R)
    f = DistanceField.from_scene(scene, resolution=H, cap=2.0)
    rng = np.random.default_rng(4)
    n = 500
    y = rng.uniform(-2.5, 2.5, n)
    z = rng.uniform(0.5, 3.5, n)
    for length in (1.2, 60.0):
        a = rng.uniform(0.05, 0.95, n) * length  # where the crossing falls along the step
        p0 = np.stack([-a, y, z], 1)
        p1 = np.stack([length - a, y + rng.uniform(-0.2, 0.2, n), z], 1)
        assert scene.segment_collides(p0, p1).all()
        v = np.empty(n)
        fd.field_segment_batch(f.packed, p0, p1, -np.inf, v)
        assert np.all(v <= f.error), length
        w = np.empty(n)
        fd.field_segment_batch(f.packed, p0, p1, 0.0, w)
        assert np.all(w <= f.error)
    # the same motions beside the wall's end (y = 3.6 + 0.3: 0.65 m clear) are free
    p0 = np.stack([-np.full(n, 0.6), np.full(n, 3.9), z], 1)
    p1 = p0 + [1.2, 0.0, 0.0]
    v = np.empty(n)
    fd.field_segment_batch(f.packed, p0, p1, -np.inf, v)
    assert np.all(v > f.error)


# ---------------------------------------------------------------- incremental updates
BASE = Scene(cylinders=(Cylinder([0.0, 0.0], 0.3, z_max=2.0),), vehicle_radius=R)
VOLUME = ([-2.0, -2.0, 0.0], [2.0, 2.0, 2.5])


def scan(seed: int) -> np.ndarray:
    """LiDAR-like hits: a patch of the plane x = 1.13 and scattered points."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(0, 1, (300, 2))
    patch = np.stack([np.full(300, 1.13), -0.8 + 1.2 * u[:, 0], 0.4 + 1.2 * u[:, 1]], 1)
    return np.concatenate([patch, rng.uniform([-1.8, -1.8, 0.1], [1.8, 1.8, 2.4], (60, 3))])


def union_scene(f: DistanceField) -> Scene:
    """BASE plus the marked cubes as a voxel grid (its term saturates at r + cap > cap)."""
    cubes = f.occupied_cubes()
    anchor, c = f.cube_lattice()
    m0 = cubes.min(axis=0)
    occ = np.zeros(tuple(cubes.max(axis=0) - m0 + 1), bool)
    occ[tuple((cubes - m0).T)] = True
    return BASE.replace(grid=VoxelGrid(anchor + c * m0, c, occ, max_clearance=f.cap))


def test_add_points_matches_the_union_and_only_lowers():
    f = DistanceField.from_scene(BASE, resolution=H, cap=1.0, bounds=VOLUME)
    before = f.packed[1].copy()
    pts = scan(1)
    new = f.add_points(pts)
    after = f.packed[1].copy()
    cubes = f.occupied_cubes()
    assert new == len(cubes) > 100 and f.revision == 1 and f.outside_cubes == 0
    assert np.all(after <= before) and np.any(after < before - 0.1)
    # each point lies in its marked cube (the grid built from the points has the same cells)
    union = union_scene(f)
    g = union.grid
    assert np.array_equal(VoxelGrid.from_points(pts, g.origin, g.resolution, g.shape).occupancy, g.occupancy)
    # samples: the union's exact sd, clamped (the update radius is cap, so equality)
    rng = np.random.default_rng(9)
    idx = tuple(np.stack([rng.integers(0, n, 40000) for n in f.shape]))
    ex = np.clip(exact_sd(union, f.origin + H * np.stack(idx, 1)), -f.cap, f.cap)
    tol = F32 * f.cap + 1e-9
    assert (ex < before[idx] - 0.1).sum() > 1000  # samples the new cubes changed
    assert np.all(after[idx] <= ex + tol)
    assert np.abs(after[idx] - ex).max() <= tol
    # queries between the samples keep the error bound against the union
    p = rng.uniform(VOLUME[0], VOLUME[1], (20000, 3))
    exq = exact_sd(union, p)
    use = np.abs(exq) < f.cap - H
    assert np.abs(f.sd(p)[use] - exq[use]).max() <= f.error
    # the same points again: nothing new, nothing changes
    assert f.add_points(pts) == 0 and np.array_equal(f.packed[1], after)
    # a second scan lowers further, never raises
    f.add_points(scan(2))
    assert np.all(f.packed[1] <= after)
    # cubes outside the region the box covers are counted
    last = f.packed[1].copy()
    assert f.add_points(np.array([[f.upper[0] - 0.3, 0.0, 1.0], [np.nan, 0.0, 0.0], [1e4, 0.0, 1.0]])) == 2
    assert f.outside_cubes == 2 and np.all(f.packed[1] <= last)


def test_add_points_async_equals_sync_and_readers_see_between_old_and_new():
    a = DistanceField.from_scene(BASE, resolution=H, cap=1.0, bounds=VOLUME)
    b = DistanceField.from_scene(BASE, resolution=H, cap=1.0, bounds=VOLUME)
    old = b.packed[1].copy()
    counts = [a.add_points(scan(s)) for s in (1, 2, 3)]
    final = a.packed[1]
    futures = [b.add_points_async(scan(s)) for s in (1, 2, 3)]
    probe = np.random.default_rng(1).integers(0, np.array(b.shape), (4000, 3))
    idx = tuple(probe.T)
    seen = 0
    while not futures[-1].done() or seen == 0:  # the control loop keeps reading meanwhile
        snap = b.packed[1][idx]
        assert np.all(snap <= old[idx]) and np.all(snap >= final[idx])
        seen += 1
    assert [fu.result(timeout=60) for fu in futures] == counts
    assert np.array_equal(b.packed[1], final)
    assert b.revision == 3 and threading.current_thread() is threading.main_thread()
    assert np.array_equal(b.occupied_cubes(), a.occupied_cubes())
    b.close()


# ---------------------------------------------------------------- arguments
@pytest.mark.parametrize("kw, pattern", [
    ({"resolution": -1}, r"^resolution = -1: must be a finite number > 0 \[m\]"),
    ({"resolution": float("nan")}, r"^resolution = nan: must be a finite number > 0"),
    ({"resolution": "0.1"}, r"^resolution = '0.1': must be a finite number"),
    ({"cap": 0.0}, r"^cap = 0.0: must be a finite number > 0 \[m\]"),
    ({"cap": float("inf")}, r"^cap = inf: must be a finite number > 0"),
    ({"max_cells": 4}, r"^max_cells = 4: must be an integer >= 8"),
    ({"max_cells": 1e6}, r"^max_cells = 1000000.0: must be an integer >= 8"),
    ({"max_cells": True}, r"^max_cells = True: must be an integer >= 8"),
    ({"bounds": [0, 1, 2]}, r"^bounds = \[0, 1, 2\]: must be \(lower, upper\)"),
    ({"bounds": [0, 1]}, r"^bounds\[0\] = 0: must be 3 numbers \[m\]"),
    ({"bounds": ([0, 0], [1, 1, 1])}, r"^bounds\[0\] = \[0, 0\]: must be 3 numbers"),
    ({"bounds": ([0, 0, 0], [1, -1, 1])}, r"^bounds\[1\] = \[1.0, -1.0, 1.0\]: must be >= bounds\[0\]"),
])
def test_bad_construction_arguments_name_the_field(kw, pattern):
    with pytest.raises(ValueError, match=pattern):
        DistanceField.from_scene(BASE, **kw)


def test_bad_update_arguments_name_the_field():
    with pytest.raises(ValueError, match=r"^scene = str: must be a quadmppi.world.Scene"):
        DistanceField.from_scene("pillar")
    f = DistanceField.from_scene(BASE, resolution=0.2, cap=0.5)
    with pytest.raises(ValueError, match=r"^cube = -0.1: must be a finite number > 0 \[m\]"):
        f.add_points(np.zeros((1, 3)), cube=-0.1)
    with pytest.raises(ValueError, match=re.escape("points: shape (3,): must be (n, 3) positions [m]")):
        f.add_points(np.zeros(3))
    with pytest.raises(ValueError, match=r"^cube = nan"):
        f.add_points_async(np.zeros((1, 3)), cube=float("nan"))
    with pytest.raises(ValueError, match=re.escape("points: shape (2, 2): must be (n, 3) positions [m]")):
        f.add_points_async(np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"^vehicle_radius = -1: must be a finite number >= 0"):
        fd.empty_field(-1)
    with pytest.raises(AttributeError):
        f.resolution = 0.3
    with pytest.raises(ValueError):
        f.packed[1][0, 0, 0] = 0.0  # the kernels' view is read-only


# ---------------------------------------------------------------- device code
SIM_CHECK = r"""
import sys
import numpy as np
from numba import cuda
from quadmppi.world import Cylinder, Scene, Wall
from quadmppi.world import field as fd

@cuda.jit
def kernel(fmeta, values, coarse, p0, p1, out):
    i = cuda.grid(1)
    if i < out.shape[0]:
        F = (fmeta, values, coarse)  # rebuilt inside the kernel from the three device arrays
        out[i, 0] = fd.field_segment_clearance(F, p0[i, 0], p0[i, 1], p0[i, 2], p1[i, 0], p1[i, 1], p1[i, 2], 0.0)
        out[i, 1] = fd.field_clearance(F, p0[i, 0], p0[i, 1], p0[i, 2])

scene = Scene(cylinders=(Cylinder([0, 0], 0.4, z_max=3.0),), walls=(Wall([-2, 1], [2, 1], z_max=3.0),))
f = fd.DistanceField.from_scene(scene, resolution=0.2, cap=1.0)
rng = np.random.default_rng(0)
p0 = rng.uniform([-2, -1, 0], [2, 2, 3], (64, 3))
p1 = p0 + rng.normal(size=(64, 3))
p0[0, 0] = np.nan
out = np.zeros((64, 2))
fm, v, cv = f.packed
kernel[2, 32](fm.copy(), v.copy(), cv.copy(), p0, p1, out)
np.save(sys.argv[1], np.concatenate([p0, p1, out], 1))
"""


def test_queries_run_in_a_cuda_kernel_under_the_simulator(tmp_path):
    """The device path: the queries called from a @cuda.jit kernel (Numba's CUDA simulator,
    which runs their Python source, in a process of its own) give the compiled CPU results."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    import quadmppi

    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1", NUMBA_DISABLE_JIT="1")
    src = str(Path(quadmppi.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    out = tmp_path / "sim.npy"
    proc = subprocess.run([sys.executable, "-c", SIM_CHECK, str(out)], env=env, capture_output=True, text=True,
                          timeout=120)
    if proc.returncode != 0 and "cuda" in proc.stderr.lower() and "simulator" not in proc.stderr.lower():
        pytest.skip(f"numba.cuda simulator unavailable: {proc.stderr.strip().splitlines()[-1][:160]}")
    assert proc.returncode == 0, proc.stderr
    data = np.load(out)
    p0, p1, sim = data[:, :3], data[:, 3:6], data[:, 6:]
    scene = Scene(cylinders=(Cylinder([0, 0], 0.4, z_max=3.0),), walls=(Wall([-2, 1], [2, 1], z_max=3.0),))
    f = DistanceField.from_scene(scene, resolution=0.2, cap=1.0)
    seg = np.empty(64)
    fd.field_segment_batch(f.packed, p0, p1, 0.0, seg)
    assert np.allclose(sim[:, 0], seg, rtol=0, atol=1e-12)
    assert np.allclose(sim[:, 1], f.clearance(p0), rtol=0, atol=1e-12)
    assert sim[0, 1] == -1.0 - R  # the NaN point


def test_coarse_blocks_bound_the_field_from_below_and_follow_updates():
    scene = Scene(cylinders=(Cylinder([0, 0], 0.4, z_max=3.0),), walls=(Wall([-2, 1], [2, 1], z_max=3.0),))
    f = DistanceField.from_scene(scene, resolution=0.1, cap=1.5)
    rng = np.random.default_rng(7)
    pts = rng.uniform(f.origin, f.upper, (20000, 3))
    sd = f.sd(pts)
    lb = np.array([fd.coarse_sd(f.packed, *p) for p in pts[:2000]])
    assert np.all(lb <= sd[:2000] + 1e-6)
    assert np.any(lb >= f.cap - 1e-6) and np.any(lb < 0.0)  # far blocks read cap, blocks at obstacles less
    f.add_points(np.array([[1.0, -1.0, 1.5], [1.2, -1.0, 1.5]]))
    sd = f.sd(pts[:2000])
    lb = np.array([fd.coarse_sd(f.packed, *p) for p in pts[:2000]])
    assert np.all(lb <= sd + 1e-6)


def test_segment_bound_stops_early_only_when_the_motion_is_clear_by_enough():
    """field_segment_bound returns a value v ≥ `enough` only for a motion without collision whose ends
    have true clearance ≥ v − err (dense exact check); below `enough` it is the tracing's answer."""
    scene = Scene(cylinders=(Cylinder([0, 0], 0.4, z_max=3.0),), walls=(Wall([-2, 1], [2, 1], z_max=3.0),),
                  vehicle_radius=0.3)
    f = DistanceField.from_scene(scene, resolution=0.1)
    err = f.error
    rng = np.random.default_rng(8)
    p0 = rng.uniform([-3, -2, 0], [3, 3, 3], (3000, 3))
    p1 = p0 + rng.normal(scale=0.6, size=(3000, 3))
    s = np.linspace(0, 1, 201)
    enough = 0.3
    early = 0
    for a, b in zip(p0, p1):
        v = fd.field_segment_bound(f.packed, *a, *b, 0.0, enough)
        true = scene.clearance(a[None] + s[:, None] * (b - a)[None])
        if v >= enough:
            early += 1
            assert true.min() > 0.0 and true[0] >= v - err - 1e-9 and true[-1] >= v - err - 1e-9
        else:
            full = fd.field_segment_clearance(f.packed, *a, *b, 0.0)
            assert v == full or (v <= 0.0 and full <= 0.0)
    assert 100 < early < 3000


def test_box_bound_is_below_every_read_in_the_box():
    """`field_box_bound` (the CPU kernel's broad phase) is at most every nearest-sample read and
    every interpolant at points of the box, boxes reaching past the field's faces included; −inf
    for a non-finite box or one needing more blocks than allowed; and it proves far boxes clear."""
    scene = Scene(cylinders=(Cylinder([0, 0], 0.4, z_max=3.0),), walls=(Wall([-2, 1], [2, 1], z_max=3.0),))
    f = DistanceField.from_scene(scene, resolution=0.1, cap=1.5)
    F = f.packed
    rng = np.random.default_rng(3)
    positive = negative = 0
    for _ in range(400):
        lo = rng.uniform(f.origin - 1.0, f.upper + 0.5)
        hi = lo + rng.uniform(0.0, 1.5, 3) * (rng.uniform(size=3) < 0.9)
        b = fd.field_box_bound(F, *lo, *hi, 10**6)
        assert b > -np.inf
        positive += b > 0.5
        negative += b < 0.0
        for p in rng.uniform(lo, hi, (40, 3)):
            assert b <= fd.field_sd_nearest(F, *p) and b <= fd.field_sd_clamped(F, *p) + 1e-6
    assert positive > 20 and negative > 20
    assert fd.field_box_bound(F, 0.0, 0.0, 0.0, np.nan, 1.0, 1.0, 100) == -np.inf
    assert fd.field_box_bound(F, 0.0, 0.0, -np.inf, 1.0, 1.0, 1.0, 100) == -np.inf
    assert fd.field_box_bound(F, *f.origin, *f.upper, 1) == -np.inf  # the whole box: more than one block
