"""The obstacle world: collision and clearance against brute-force geometry, no tunnelling,
the built-in scenes, and scene-file validation."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from numba import njit
from scipy.spatial import cKDTree

from quadmppi.reference import trajectories
from quadmppi.world import (
    Box, Cylinder, FieldError, Scene, Sphere, VoxelGrid, Wall, Window, clearance, point_in_collision, scenes,
    segment_in_collision,
)
from quadmppi.world import collision as col

R = 0.25  # vehicle radius of the tests
H = 0.04  # lattice spacing of the brute-force point clouds [m]


# ---------------------------------------------------------------- independent geometry
def rot(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy, cp, sp, cr, sr = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def lattice(lo, hi, h=H) -> np.ndarray:
    """All points of a lattice with spacing ≤ h covering [lo, hi], boundaries included."""
    axes = [np.linspace(a, b, max(2, int(math.ceil((b - a) / h)) + 1)) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


class Sph:
    def __init__(self, c, r):
        self.c, self.r = np.array(c, float), r
        self.obj = Sphere(c, r)

    def inside(self, p):
        return np.linalg.norm(p - self.c, axis=-1) <= self.r

    def cloud(self):
        p = lattice(self.c - self.r, self.c + self.r)
        return p[self.inside(p)]

    def surface(self, rng, n, inflate):
        u = rng.normal(size=(n, 3))
        return self.c + (self.r + inflate) * u / np.linalg.norm(u, axis=1, keepdims=True)


class Cyl:
    def __init__(self, xy, r, z0, z1):
        self.xy, self.r, self.z0, self.z1 = np.array(xy, float), r, z0, z1
        self.obj = Cylinder(xy, r, z_min=z0, z_max=z1)

    def inside(self, p):
        return (np.linalg.norm(p[..., :2] - self.xy, axis=-1) <= self.r) & (p[..., 2] >= self.z0) & (p[..., 2] <= self.z1)

    def cloud(self):
        p = lattice([*(self.xy - self.r), self.z0], [*(self.xy + self.r), self.z1])
        return p[self.inside(p)]

    def surface(self, rng, n, inflate):
        phi = rng.uniform(0, 2 * math.pi, n)
        side = np.stack([self.xy[0] + (self.r + inflate) * np.cos(phi), self.xy[1] + (self.r + inflate) * np.sin(phi),
                         rng.uniform(self.z0, self.z1, n)], 1)
        rho = self.r * np.sqrt(rng.uniform(0, 1, n))
        top = np.stack([self.xy[0] + rho * np.cos(phi), self.xy[1] + rho * np.sin(phi),
                        np.where(rng.uniform(size=n) < 0.5, self.z1 + inflate, self.z0 - inflate)], 1)
        return np.concatenate([side, top])


class Bx:
    def __init__(self, c, h, Rm):
        self.c, self.h, self.R = np.array(c, float), np.array(h, float), Rm
        self.obj = Box(c, h, Rm)

    def local(self, p):
        return (p - self.c) @ self.R  # q = Rᵀ(p − c), row-wise

    def inside(self, p):
        return np.all(np.abs(self.local(p)) <= self.h, axis=-1)

    def cloud(self):
        return self.c + lattice(-self.h, self.h) @ self.R.T

    def surface(self, rng, n, inflate):
        q = rng.uniform(-1, 1, (n, 3)) * self.h
        ax = rng.integers(0, 3, n)
        sgn = rng.choice([-1.0, 1.0], n)
        q[np.arange(n), ax] = sgn * (self.h[ax] + inflate)
        return self.c + q @ self.R.T


class Wl:
    """Wall from start to end, thickness t, z in [z0, z1], windows (offset, z, w, h)."""

    def __init__(self, start, end, t, z0, z1, windows):
        self.s, self.e = np.array(start, float), np.array(end, float)
        self.t, self.z0, self.z1, self.win = t, z0, z1, windows
        self.L = np.linalg.norm(self.e - self.s)
        self.d = (self.e - self.s) / self.L
        self.n = np.array([-self.d[1], self.d[0]])
        self.obj = Wall(start, end, z_max=z1, z_min=z0, thickness=t, windows=tuple(Window(*w) for w in windows))

    def uvz(self, p):
        q = p[..., :2] - self.s
        return q @ self.d, q @ self.n, p[..., 2]

    def inside(self, p):
        u, v, z = self.uvz(p)
        solid = (u >= 0) & (u <= self.L) & (np.abs(v) <= self.t / 2) & (z >= self.z0) & (z <= self.z1)
        for o, zc, w, h in self.win:  # windows are open sets cut through the slab
            solid &= ~((np.abs(u - o) < w / 2) & (np.abs(z - zc) < h / 2))
        return solid

    def world(self, u, v, z):
        xy = self.s + np.multiply.outer(u, self.d) + np.multiply.outer(v, self.n)
        return np.concatenate([xy, np.asarray(z)[..., None]], -1)

    def cloud(self):
        q = lattice([0, -self.t / 2, self.z0], [self.L, self.t / 2, self.z1], H / 2)
        p = self.world(q[:, 0], q[:, 1], q[:, 2])
        return p[self.inside(p)]


def grid_sd_brute(p, origin, res, occ):
    """min over occupied cubes of the signed box distance (direct formula, all cubes)."""
    idx = np.argwhere(occ)
    centres = origin + (idx + 0.5) * res
    a = np.abs(p[:, None, :] - centres[None]) - res / 2  # (n, m, 3)
    out = np.linalg.norm(np.maximum(a, 0), axis=-1) + np.minimum(a.max(-1), 0)
    return out.min(axis=1)


SHAPES = {
    "sphere": lambda: Sph([0.3, -0.2, 2.0], 0.8),
    "cylinder": lambda: Cyl([0.5, 0.4], 0.5, 1.0, 2.5),
    "box_yaw": lambda: Bx([0.0, 0.0, 1.5], [0.6, 0.3, 0.4], rot(0.7)),
    "box_rotated": lambda: Bx([0.2, 0.1, 1.2], [0.5, 0.25, 0.35], rot(0.4, 0.6, -0.3)),
    "wall": lambda: Wl([-1.5, -0.5], [1.5, 1.5], 0.1, 0.0, 3.0, [(1.0, 1.2, 0.8, 0.9), (2.4, 2.0, 0.7, 1.0)]),
}


def scene_of(shape, r=R) -> Scene:
    kind = {Sph: "spheres", Cyl: "cylinders", Bx: "boxes", Wl: "walls"}[type(shape)]
    return Scene(**{kind: (shape.obj,)}, vehicle_radius=r)


def around(pts: np.ndarray, rng, n: int, margin: float = 0.7) -> np.ndarray:
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    return rng.uniform(lo, hi, (n, 3))


@pytest.fixture
def rng():
    return np.random.default_rng(7)


# ---------------------------------------------------------------- primitives vs brute force
@pytest.mark.parametrize("name", list(SHAPES))
def test_primitive_membership_matches_direct_formula(name, rng):
    shape = SHAPES[name]()
    cloud = shape.cloud()
    p = around(cloud, rng, 4000, 0.3)
    assert np.array_equal(scene_of(shape, r=0.0).collides(p), shape.inside(p))


@pytest.mark.parametrize("name", list(SHAPES))
def test_primitive_clearance_and_collision_match_point_cloud(name, rng):
    shape = SHAPES[name]()
    cloud = shape.cloud()
    scene = scene_of(shape)
    p = around(cloud, rng, 1500)
    inside = shape.inside(p)
    d_bf, _ = cKDTree(cloud).query(p)  # distance to solid points: an upper bound, tight to ~H
    sd = scene.clearance(p) + R
    hit = scene.collides(p)
    out = ~inside
    assert np.all(sd[out] <= d_bf[out] + 1e-9)
    assert np.all(sd[out] >= d_bf[out] - 2 * H)
    assert np.all(sd[inside] <= 1e-12)
    assert hit[inside].all()
    assert hit[out & (d_bf <= R)].all()
    assert not hit[out & (d_bf > R + 2 * H)].any()
    assert np.all(scene.clearance(p[out & (d_bf > R + 2 * H)]) > 0)
    assert np.array_equal(hit, scene.clearance(p) <= 0)


@pytest.mark.parametrize("name", ["sphere", "cylinder", "box_yaw", "box_rotated"])
def test_clearance_zero_on_inflated_surface(name, rng):
    shape = SHAPES[name]()
    surf = shape.surface(rng, 300, R)
    assert np.abs(scene_of(shape).clearance(surf)).max() < 1e-9
    outside = shape.surface(rng, 300, R + 0.05)
    assert np.all(scene_of(shape).clearance(outside) > 0.0)


def test_wall_clearance_zero_on_inflated_surface_and_inside_window():
    w = SHAPES["wall"]()
    scene = scene_of(w)
    # Faces, far from windows: u = 0.3, z = 2.6 is 0.3 m from window 0 and 0.75 m from window 1.
    face = w.world(np.array([0.3, 0.3]), np.array([w.t / 2 + R, -w.t / 2 - R]), np.array([2.6, 2.6]))
    # Inside window 0 (u ∈ [0.6, 1.4], z ∈ [0.75, 1.65]): r from its left side and from its sill.
    side = w.world(np.array([0.6 + R]), np.array([0.0]), np.array([1.2]))
    sill = w.world(np.array([1.0]), np.array([0.02]), np.array([0.75 + R]))
    pts = np.concatenate([face, side, sill])
    assert np.abs(scene.clearance(pts)).max() < 1e-9
    # Window centres are free, with their margin to the nearest edge minus r.
    centres = w.world(np.array([1.0, 2.4]), np.zeros(2), np.array([1.2, 2.0]))
    np.testing.assert_allclose(scene.clearance(centres), [0.4 - R, 0.35 - R], atol=1e-12)


def test_wall_pieces_tile_the_solid():
    w = SHAPES["wall"]()
    pieces = w.obj.pieces()
    vol = sum(np.prod(2 * b.half_extents) for b in pieces)
    holes = sum(ww * hh for _, _, ww, hh in w.win) * w.t
    assert vol == pytest.approx(w.L * w.t * (w.z1 - w.z0) - holes, rel=1e-12)
    assert len(pieces) <= 8


# ---------------------------------------------------------------- voxel grid
def random_grid(rng) -> VoxelGrid:
    occ = rng.uniform(size=(12, 10, 8)) < 0.04
    occ[3:5, 2:6, 1:3] = True  # a solid block, with interior seams
    return VoxelGrid([-1.5, -1.0, 0.2], 0.3, occ, max_clearance=1.0)


def test_grid_matches_direct_formula(rng):
    g = random_grid(rng)
    scene = Scene(grid=g, vehicle_radius=R)
    p = rng.uniform(g.origin - 1.5, g.upper + 1.5, (3000, 3))
    sd_bf = grid_sd_brute(p, g.origin, g.resolution, g.occupancy)
    np.testing.assert_allclose(scene.clearance(p), np.minimum(sd_bf, R + g.max_clearance) - R, atol=1e-12)
    assert np.array_equal(scene.collides(p), sd_bf <= R)
    idx = np.floor((p - g.origin) / g.resolution).astype(int)
    ok = np.all((idx >= 0) & (idx < g.shape), axis=1)
    inside = np.zeros(len(p), bool)
    inside[ok] = g.occupancy[tuple(idx[ok].T)]
    assert np.array_equal(Scene(grid=g, vehicle_radius=0.0).collides(p), inside)


def test_grid_clearance_zero_on_inflated_faces():
    occ = np.zeros((5, 5, 5), bool)
    occ[2, 2, 2] = True
    occ[2, 2, 3] = True
    g = VoxelGrid([0.0, 0.0, 0.0], 0.2, occ)
    scene = Scene(grid=g, vehicle_radius=R)
    c = np.array([0.5, 0.5, 0.5])  # centre of cell (2, 2, 2)
    faces = np.array([c + [0.1 + R, 0.03, 0.0], c - [0.1 + R, 0.0, 0.05], c - [0.0, 0.0, 0.1 + R],
                      c + [0.0, 0.0, 0.3 + R]])
    assert np.abs(scene.clearance(faces)).max() < 1e-12
    # On the seam between the two cubes the depth is 0.1 m; the union's value there is the
    # min over cubes, 0: closer to zero than the true −0.1, yet never positive inside.
    assert scene.clearance(c + [0.0, 0.0, 0.1])[()] == pytest.approx(-R)


def test_grid_rasterises_boxes_conservatively():
    g = VoxelGrid.from_cells([0, 0, 0], 0.5, [4, 4, 4], cells=[[0, 0, 0]],
                             boxes=[{"min": [0.5, 0.5, 0.5], "max": [1.5, 1.0, 1.2]}])
    expect = np.zeros((4, 4, 4), bool)
    expect[0, 0, 0] = True
    expect[1:3, 1:2, 1:3] = True
    assert np.array_equal(g.occupancy, expect)


def test_grid_from_points():
    pts = np.array([[1.1, 0.7, 1.9], [0.1, 0.1, 0.1], [9.0, 0.0, 0.0]])
    g = VoxelGrid.from_points(pts, [0, 0, 0], 0.5, [4, 4, 4])
    assert g.cells().tolist() == [[0, 0, 0], [2, 1, 3]]


# ---------------------------------------------------------------- Lipschitz
def lipschitz_ok(scene: Scene, rng, lo, hi, n=3000) -> None:
    p = rng.uniform(lo, hi, (n, 3))
    q = np.concatenate([p[: n // 2] + rng.normal(scale=0.2, size=(n // 2, 3)), rng.uniform(lo, hi, (n - n // 2, 3))])
    t = 0.7 if scene.has_moving else None  # in p at a fixed time
    cp, cq = scene.clearance(p, t), scene.clearance(q, t)
    assert np.isfinite(cp).all() and np.isfinite(cq).all()
    assert np.all(np.abs(cp - cq) <= np.linalg.norm(p - q, axis=1) * (1 + 1e-9) + 1e-12)


@pytest.mark.parametrize("name", scenes.NAMES)
def test_builtin_clearance_is_1_lipschitz(name, rng):
    s = scenes.get(name)
    lo, hi = s.bounds()
    lipschitz_ok(s, rng, lo - 1.0, hi + 1.0)


def test_primitive_and_grid_clearance_is_1_lipschitz(rng):
    s = Scene(spheres=(SHAPES["sphere"]().obj,), cylinders=(SHAPES["cylinder"]().obj,),
              boxes=(SHAPES["box_rotated"]().obj,), walls=(SHAPES["wall"]().obj,), grid=random_grid(rng))
    lo, hi = s.bounds()
    lipschitz_ok(s, rng, lo - 1.0, hi + 1.0)


# ---------------------------------------------------------------- segments
THIN = Wall([0.0, -3.0], [0.0, 3.0], z_max=4.0, thickness=0.1, windows=(Window(offset=4.5, z=2.0, width=1.2, height=1.2),))


def test_segment_cannot_tunnel_through_thin_wall():
    """12 m/s × 0.1 s = 1.2 m between prediction states, a 0.1 m wall in between."""
    s = Scene(walls=(THIN,), vehicle_radius=R)
    for ang in np.radians([0.0, 20.0, 40.0]):  # obliquity of the crossing
        d = 1.2 * np.array([math.cos(ang), math.sin(ang) * 0.6, math.sin(ang) * 0.8])
        edge = (0.05 + R) / d[0]  # both endpoints beyond the inflated wall
        for a in np.linspace(edge + 1e-3, 1 - edge - 1e-3, 40):  # where along the step the wall lies
            p0 = np.array([0.0, -1.0, 2.0]) - a * d
            p1 = p0 + d
            assert not s.collides(np.stack([p0, p1])).any()
            assert s.segment_collides(p0, p1)[()]


def test_segment_through_window_is_free():
    s = Scene(walls=(THIN,), vehicle_radius=R)
    p0, p1 = np.array([[-0.6, 1.5, 2.0], [-0.6, 1.6, 1.9]]), np.array([[0.6, 1.5, 2.0], [0.6, 1.4, 2.1]])
    assert not s.segment_collides(p0, p1).any()
    assert s.segment_collides(np.array([-0.6, 1.5, 2.0]), np.array([0.6, 2.3, 2.0]))[()]  # clips the jamb


def segment_vs_dense(scene: Scene, p0, p1) -> None:
    """Segment answer vs clearance at 1 mm steps: never a hit when the segment stays clear
    by > 1 mm, always one when it comes within (√3/2) r of an obstacle."""
    hit = scene.segment_collides(p0, p1)
    s = np.linspace(0, 1, 1201)
    for i in range(len(p0)):
        dense = scene.clearance(p0[i] + np.multiply.outer(s, p1[i] - p0[i])).min()
        if dense > 1e-3:
            assert not hit[i], (p0[i], p1[i], dense)
        if dense < -(1 - math.sqrt(3) / 2) * scene.vehicle_radius - 1e-3:
            assert hit[i], (p0[i], p1[i], dense)


def test_segments_agree_with_dense_sampling(rng):
    s = Scene(spheres=(SHAPES["sphere"]().obj,), cylinders=(SHAPES["cylinder"]().obj,),
              boxes=(SHAPES["box_rotated"]().obj,), walls=(SHAPES["wall"]().obj,), grid=random_grid(rng),
              vehicle_radius=R)
    lo, hi = s.bounds()
    p0 = rng.uniform(lo - 0.5, hi + 0.5, (400, 3))
    u = rng.normal(size=(400, 3))
    p1 = p0 + 1.2 * u / np.linalg.norm(u, axis=1, keepdims=True)
    segment_vs_dense(s, p0, p1)
    assert np.array_equal(s.segment_collides(p0, p0), s.collides(p0))


@pytest.mark.parametrize("name", ["cylinder", "box_yaw", "box_rotated", "wall"])
def test_segments_near_one_obstacle_agree_with_dense_sampling(name, rng):
    # short and long segments grazing the obstacle: where its bounding-box reject and the
    # clipped sampling meet
    shape = SHAPES[name]()
    scene = scene_of(shape)
    p0 = around(shape.cloud(), rng, 300, R)
    u = rng.normal(size=(300, 3))
    length = rng.uniform(0.05, 2.0, (300, 1))
    segment_vs_dense(scene, p0, p0 + length * u / np.linalg.norm(u, axis=1, keepdims=True))


def test_sphere_segment_is_exact():
    s = Scene(spheres=(Sphere([0, 0, 0], 1.0),), vehicle_radius=R)
    p0 = np.array([[-2.0, 1.2499, 0.0], [-2.0, 1.2501, 0.0]])
    assert s.segment_collides(p0, p0 + [4.0, 0.0, 0.0]).tolist() == [True, False]


# ---------------------------------------------------------------- kernels
@njit(cache=True)
def _kernel(S, pts, hit, clr, seg):
    for i in range(pts.shape[0]):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        hit[i] = point_in_collision(S, x, y, z)
        clr[i] = clearance(S, x, y, z)
        seg[i] = segment_in_collision(S, x, y, z, x + 1.0, y, z)


@pytest.mark.parametrize("name", scenes.NAMES)
def test_scalar_functions_compile_inside_a_kernel(name, rng):
    s = scenes.get(name)
    lo, hi = s.bounds()
    pts = rng.uniform(lo - 1, hi + 1, (300, 3))
    hit, clr, seg = np.empty(300, np.bool_), np.empty(300), np.empty(300, np.bool_)
    _kernel(s.packed(), pts, hit, clr, seg)
    s = s.static()  # packed() holds the static obstacles (the moving ones: test_moving.py)
    assert np.array_equal(hit, s.collides(pts))
    assert np.array_equal(clr, s.clearance(pts))
    assert np.array_equal(seg, s.segment_collides(pts, pts + [1.0, 0.0, 0.0]))


def test_packed_layout(rng):
    s = Scene(spheres=(Sphere([1, 2, 3], 0.5),), walls=(SHAPES["wall"]().obj,), vehicle_radius=0.3)
    meta, sph, cyl, box, occ, dist = s.packed()
    assert meta.shape == (col.META_SIZE,) and meta[col.META_RADIUS] == 0.3 and meta[col.META_STEP] == 0.3
    assert sph.tolist() == [[1.0, 2.0, 3.0, 0.5]]
    assert cyl.shape == (0, 5) and box.shape == (len(s.walls[0].pieces()), 18)
    assert occ.shape == (0, 0, 0) and occ.dtype == np.uint8 and dist.shape == (0, 0, 0)
    assert all(a.dtype in (np.float64, np.uint8) and a.flags.c_contiguous and not a.flags.writeable for a in s.packed())
    b = Box.yawed([1, 2, 3], [0.1, 0.2, 0.3], 0.5)
    row = Scene(boxes=(b,)).packed()[3][0]
    np.testing.assert_array_equal(row[:15], [1, 2, 3, 0.1, 0.2, 0.3, *rot(0.5).reshape(-1)])
    # then the half-extents of the world bounding box: from the 8 corners
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * [0.1, 0.2, 0.3]
    np.testing.assert_allclose(row[15:], np.abs(corners @ rot(0.5).T).max(axis=0), rtol=1e-12)
    g = random_grid(rng)
    meta, *_, occ, dist = Scene(grid=g).packed()
    assert occ.shape == g.shape and dist.shape == g.shape
    np.testing.assert_array_equal(meta[col.META_ORIGIN:col.META_ORIGIN + 3], g.origin)
    assert meta[col.META_RES] == g.resolution and meta[col.META_CAP] == g.max_clearance


def test_empty_scene_and_non_finite_points():
    s = Scene()
    for a, b in zip(s.packed(), col.empty_packed(0.25)):
        assert a.dtype == b.dtype and a.shape == b.shape and not b.flags.writeable
        np.testing.assert_array_equal(a, b)
    p = np.array([[0.0, 0.0, 0.0], [1e150, -1e150, 5.0]])
    assert not s.collides(p).any() and np.isinf(s.clearance(p)).all() and not s.segment_collides(p, p[::-1]).any()
    w = scenes.get("voxel_demo")
    bad = np.array([[np.nan, 0.0, 3.0], [0.0, np.inf, 3.0]])
    assert w.collides(bad).all() and np.isnan(w.clearance(bad)).all()
    assert w.segment_collides(bad, np.zeros((2, 3))).all()
    assert not w.collides(np.array([[1e300, 0.0, 3.0]]))[0] and w.clearance(np.array([1e300, 0.0, 3.0])) == 2.0


# ---------------------------------------------------------------- built-in scenes
@pytest.mark.parametrize("name", scenes.NAMES)
def test_builtin_scene_loads_and_names_an_existing_trajectory(name):
    s = scenes.get(name)
    assert s.name == name and not s.is_empty and s.vehicle_radius == 0.25
    assert isinstance(s.trajectory, str)
    assert s.trajectory in trajectories.ALL_NAMES
    trajectories.get(s.trajectory)


def path_of(s: Scene) -> np.ndarray:
    tr = trajectories.get(s.trajectory)
    return tr.flat(np.linspace(0, tr.period, 2001))[0]


@pytest.mark.parametrize("name", scenes.NAMES)
def test_builtin_scene_blocks_its_path_but_not_the_start(name):
    s = scenes.get(name)
    path = path_of(s)
    t = np.linspace(0, trajectories.get(s.trajectory).period, len(path)) if s.has_moving else None
    assert s.collides(path, t).any()
    assert s.clearance(path[0], None if t is None else 0.0) > 0.5


def test_pillar_geometry():
    (c,) = scenes.get("pillar").cylinders
    assert c.centre.tolist() == [0.0, 0.0] and 0.5 <= c.radius <= 1.0 and (c.z_min, c.z_max) == (0.0, 8.0)


def test_slanted_circle_pillars_stand_on_the_path_and_form_a_dead_end():
    s = scenes.get("slanted_circle_pillars")
    xy = path_of(s)[:, :2]
    for c in s.cylinders:
        assert c.z_max > 8.1  # taller than the path's highest point
    on_path = [np.min(np.linalg.norm(xy - c.centre, axis=1)) for c in s.cylinders]
    assert sum(d < 0.05 for d in on_path) >= 4
    back, left, right = s.cylinders[3:6]
    mid = lambda a, b: np.array([*(a.centre + b.centre) / 2, 5.0])  # noqa: E731
    assert s.clearance(mid(back, left)) < 0 and s.clearance(mid(back, right)) < 0  # closed sides
    assert s.clearance(mid(left, right)) > 0  # open mouth
    assert s.clearance(np.array([-6.04, 0.0, 5.0])) < 0  # the path runs into the back


def test_line_walls_windows_are_off_path_but_flyable():
    s = scenes.get("line_walls")
    assert len(s.walls) == 3
    # Two of the walls block the straight path itself.
    assert sum(bool(s.collides(np.array([w.start[0], 0.0, 3.0]))) for w in s.walls) == 2
    for w in s.walls:
        assert w.start[0] == w.end[0] and abs(w.start[0]) < 7.6  # across the line, within its span
        (win,) = w.windows
        assert win.width >= 1.2 and win.height >= 1.2
        y = w.start[1] + win.offset
        assert 0 < math.hypot(y, win.z - 3.0) <= 1.5
        x = w.start[0]
        assert s.clearance(np.array([x, y, win.z])) >= 0.3  # the window centre is comfortably free
        assert not s.segment_collides(np.array([x - 0.6, y, win.z]), np.array([x + 0.6, y, win.z]))


# ---------------------------------------------------------------- files
def everything(rng) -> Scene:
    return Scene(spheres=(SHAPES["sphere"]().obj,), cylinders=(SHAPES["cylinder"]().obj,),
                 boxes=(SHAPES["box_rotated"]().obj, Box([0, 0, 0], [1, 1, 1])), walls=(SHAPES["wall"]().obj,),
                 grid=random_grid(rng), vehicle_radius=0.3, name="all", trajectory="circle")


@pytest.mark.parametrize("name", [*scenes.NAMES, "everything"])
def test_toml_round_trip(name, rng, tmp_path):
    s = everything(rng) if name == "everything" else scenes.get(name)
    s.save(tmp_path / "s.toml")
    t = Scene.load(tmp_path / "s.toml")
    assert (t.name, t.trajectory, t.vehicle_radius) == (s.name, s.trajectory, s.vehicle_radius)
    for a, b in zip(s.packed(), t.packed()):
        np.testing.assert_array_equal(a, b)


GOOD_CYL = "[[obstacles.cylinder]]\ncentre = [0, 0]\nradius = 1\nz_max = 5\n"
BAD_FILES = {
    "unknown obstacle type": ("[[obstacles.cone]]\nradius = 1\n", r"obstacles\.cone: unknown obstacle type 'cone'; expected one of sphere, cylinder"),
    "negative radius": (GOOD_CYL * 2 + "[[obstacles.cylinder]]\ncentre = [0, 0]\nradius = -1\nz_max = 5\n",
                        r"obstacles\.cylinder\[2\]\.radius = -1: must be a finite number > 0"),
    "window wider than wall": ("[[obstacles.wall]]\nstart = [0, 0]\nend = [8, 0]\nz_max = 6\n"
                               "windows = [{offset = 4, z = 3, width = 9, height = 1}]\n",
                               r"obstacles\.wall\[0\]\.windows\[0\]\.width = 9: must be <= the wall's length 8"),
    "window taller than wall": ("[[obstacles.wall]]\nstart = [0, 0]\nend = [8, 0]\nz_max = 6\n"
                                "windows = [{offset = 4, z = 3, width = 1, height = 7}]\n",
                                r"obstacles\.wall\[0\]\.windows\[0\]\.height = 7"),
    "window off the wall": ("[[obstacles.wall]]\nstart = [0, 0]\nend = [8, 0]\nz_max = 6\n"
                            "windows = [{offset = 7.8, z = 3, width = 1, height = 1}]\n",
                            r"obstacles\.wall\[0\]\.windows\[0\]\.offset = 7\.8: .*must lie in \[0\.5, 7\.5\]"),
    "wrong array shape": ("[[obstacles.sphere]]\ncentre = [1, 2]\nradius = 1\n",
                          r"obstacles\.sphere\[0\]\.centre = \[1, 2\]: must be 3 finite numbers \[x, y, z\]"),
    "missing field": ("[[obstacles.cylinder]]\ncentre = [0, 0]\nz_max = 5\n",
                      r"obstacles\.cylinder\[0\]\.radius: missing; required: a number > 0"),
    "unknown field": ("[[obstacles.sphere]]\ncentre = [0, 0, 0]\nradius = 1\nradios = 2\n",
                      r"obstacles\.sphere\[0\]\.radios: unknown field; expected one of centre, radius"),
    "unknown top-level field": ("vehicle_radus = 0.3\n", r"vehicle_radus: unknown field"),
    "negative vehicle radius": ("vehicle_radius = -0.1\n", r"vehicle_radius = -0\.1: must be a finite number >= 0"),
    "z range": ("[[obstacles.cylinder]]\ncentre = [0, 0]\nradius = 1\nz_min = 5\nz_max = 2\n",
                r"obstacles\.cylinder\[0\]\.z_max = 2: must be > z_min = 5"),
    "bad rotation": ("[[obstacles.box]]\ncentre = [0, 0, 0]\nhalf_extents = [1, 1, 1]\n"
                     "rotation = [[1, 0, 0], [0, 2, 0], [0, 0, 1]]\n", r"obstacles\.box\[0\]\.rotation = .*rotation matrix"),
    "yaw and rotation": ("[[obstacles.box]]\ncentre = [0, 0, 0]\nhalf_extents = [1, 1, 1]\nyaw = 1\n"
                         "rotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n", r"obstacles\.box\[0\]\.rotation: give either"),
    "grid cell out of range": ("[obstacles.grid]\norigin = [0, 0, 0]\nresolution = 0.5\nshape = [4, 4, 4]\n"
                               "cells = [[0, 0, 0], [1, 4, 0]]\n", r"obstacles\.grid\.cells\[1\] = \[1, 4, 0\]: each index"),
    "grid shape": ("[obstacles.grid]\norigin = [0, 0, 0]\nresolution = 0.5\nshape = [4, 4]\n",
                   r"obstacles\.grid\.shape = \[4, 4\]: must be 3 integers"),
    "grid box outside": ("[obstacles.grid]\norigin = [0, 0, 0]\nresolution = 0.5\nshape = [4, 4, 4]\n"
                         "boxes = [{min = [0, 0, 0], max = [3, 1, 1]}]\n", r"obstacles\.grid\.boxes\[0\] = .*within the grid"),
    "table instead of array": ("[obstacles.sphere]\ncentre = [0, 0, 0]\nradius = 1\n",
                               r"obstacles\.sphere = .*must be an array of tables \(\[\[obstacles\.sphere\]\]\)"),
    "trajectory not a string": ("trajectory = 3\n", r"trajectory = 3: must be a trajectory name"),
    "not TOML": ("[[obstacles.sphere]\n", r"not valid TOML"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_scene_file_names_the_field(case, tmp_path):
    text, pattern = BAD_FILES[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as e:
        Scene.load(path)
    msg = str(e.value)
    assert msg.startswith(f"scene {str(path)!r}: "), msg
    assert re.search(pattern, msg), msg


def test_python_constructors_validate():
    with pytest.raises(FieldError, match=r"radius = -1: must be a finite number > 0"):
        Cylinder([0, 0], -1, z_max=3)
    with pytest.raises(FieldError, match=r"occupancy"):
        VoxelGrid([0, 0, 0], 0.1, np.zeros((3, 3)))
    with pytest.raises(FieldError, match=r"end = \[0\.0, 0\.0\]: must differ from start"):
        Wall([0, 0], [0, 0], z_max=3)
    with pytest.raises(FieldError, match=r"spheres\[0\]"):
        Scene(spheres=(Cylinder([0, 0], 1, z_max=3),))
    with pytest.raises(ValueError, match="unknown scene 'nope'"):
        scenes.get("nope")
