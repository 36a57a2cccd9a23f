"""Collision and clearance queries as scalar Numba functions, usable inside rollout kernels.

Every query takes the packed scene `S = scene.packed()`, a tuple of six plain arrays

    S[0] meta       float64 (8,)      META_* slots below (vehicle radius r, segment step, grid)
    S[1] spheres    float64 (ns, 4)   cx, cy, cz, radius
    S[2] cylinders  float64 (nc, 5)   x, y, radius, z_min, z_max        (vertical axis)
    S[3] boxes      float64 (nb, 18)  cx, cy, cz, hx, hy, hz, R00 … R22 (R row-major, body→world:
                                      its columns are the box axes; walls arrive here as the
                                      solid pieces left around their windows), then ex, ey, ez:
                                      the half-extents of the box's world-axis bounding box
    S[4] occupancy  uint8 (nx, ny, nz) voxel grid, 1 = occupied; shape (0, 0, 0) without a grid
    S[5] distance   float64 (nx, ny, nz) distance from each cell centre to the nearest occupied
                                      cell centre [m] (prunes the clearance search)

with shape (0, m) for an absent obstacle type, so one compiled kernel serves every scene.

Maths. For an obstacle O with signed distance sd_O (negative inside) and vehicle radius r,
the vehicle (a ball of radius r centred at p) collides iff min_O sd_O(p) ≤ r, and

    clearance(p) = min_O sd_O(p) − r,

which is exact for spheres, cylinders and boxes, exact outside a wall with windows and
outside the voxel grid's occupied cubes (the distance to a union of convex pieces is the
minimum over the pieces); inside such a union it is the deepest single piece's depth,
which is ≤ 0 but may be nearer 0 than the union's depth (at seams between pieces). The
grid's term saturates at `r + max_clearance` so that its cost is bounded; space outside
the grid is free. Being a minimum of 1-Lipschitz functions, clearance is 1-Lipschitz in p.

A segment is tested against spheres exactly (closest point of the segment). Any other
obstacle whose world bounding box, grown by r, misses the segment's own bounding box is
skipped at the cost of a few comparisons (most obstacles, for most rollout steps: the
divisions of the clip below are what the collision check spends its time on). Otherwise
the segment is clipped to the obstacle's bounding box grown by r, and that part is
sampled at points at most h = meta[META_STEP] apart (h = r, floored at 2 cm), its ends
included: it is reported in collision whenever it comes within (√3/2) r of an obstacle
(its chord through the ball of radius r about the nearest obstacle point is then ≥ r ≥ h,
or is cut by an end of the segment, which is sampled), and never when it stays farther
than r. A segment crossing a wall of any thickness t has a chord ≥ t + 2r through the
inflated wall, so it can never tunnel.

CUDA: the functions use only scalar maths, loops and indexing of numeric arrays, so they
compile unchanged as device functions. A CUDA kernel should take the six device arrays as
separate arguments and rebuild `S = (meta, spheres, cylinders, boxes, occupancy, distance)`
inside the kernel (a tuple of arrays is a valid local value in device code).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# Slots of S[0] (meta).
META_RADIUS = 0  # vehicle radius r [m]
META_STEP = 1  # segment sub-sampling step h [m]
META_ORIGIN = 2  # 3 entries: grid origin (corner of cell (0, 0, 0)) [m]
META_RES = 5  # grid cell edge [m]
META_CAP = 6  # grid clearance saturates at this value [m]
META_SIZE = 8

SPHERE_COLS, CYLINDER_COLS, BOX_COLS = 4, 5, 18
MAX_SEGMENT_SAMPLES = 4096  # a longer segment is sampled more coarsely than h
HALF_SQRT3 = 0.8660254037844386

_jit = njit(cache=True, inline="always")


# ---------------------------------------------------------------- signed distances
@_jit
def sd_sphere(sph, i, x, y, z):
    """‖p − c‖ − R for sphere row i."""
    dx = x - sph[i, 0]
    dy = y - sph[i, 1]
    dz = z - sph[i, 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz) - sph[i, 3]


@_jit
def sd_rect2(a, b):
    """Signed distance of a 2-D 'slab intersection' from its per-axis excesses a, b."""
    oa = a if a > 0.0 else 0.0
    ob = b if b > 0.0 else 0.0
    m = a if a > b else b
    return math.sqrt(oa * oa + ob * ob) + (m if m < 0.0 else 0.0)


@_jit
def sd_cylinder(cyl, i, x, y, z):
    """Vertical cylinder row i: with a = ρ − R (ρ radial distance), b = |z − z_c| − h_z,
    sd = ‖(a, b)₊‖ + min(max(a, b), 0)."""
    dx = x - cyl[i, 0]
    dy = y - cyl[i, 1]
    a = math.sqrt(dx * dx + dy * dy) - cyl[i, 2]
    zc = 0.5 * (cyl[i, 3] + cyl[i, 4])
    b = abs(z - zc) - 0.5 * (cyl[i, 4] - cyl[i, 3])
    return sd_rect2(a, b)


@_jit
def _sd_aabb(qx, qy, qz, hx, hy, hz):
    """Signed distance to the box |q| ≤ h centred at 0: ‖(|q| − h)₊‖ + min(max(|q| − h), 0)."""
    ax = abs(qx) - hx
    ay = abs(qy) - hy
    az = abs(qz) - hz
    ox = ax if ax > 0.0 else 0.0
    oy = ay if ay > 0.0 else 0.0
    oz = az if az > 0.0 else 0.0
    m = ax if ax > ay else ay
    m = m if m > az else az
    return math.sqrt(ox * ox + oy * oy + oz * oz) + (m if m < 0.0 else 0.0)


@_jit
def sd_box(box, i, x, y, z):
    """Oriented box row i: local q = Rᵀ(p − c), then the axis-aligned formula."""
    dx = x - box[i, 0]
    dy = y - box[i, 1]
    dz = z - box[i, 2]
    qx = box[i, 6] * dx + box[i, 9] * dy + box[i, 12] * dz
    qy = box[i, 7] * dx + box[i, 10] * dy + box[i, 13] * dz
    qz = box[i, 8] * dx + box[i, 11] * dy + box[i, 14] * dz
    return _sd_aabb(qx, qy, qz, box[i, 3], box[i, 4], box[i, 5])


# ---------------------------------------------------------------- voxel grid
@_jit
def _gap(x, a, h):
    """Distance from x to the interval [a, a + h]."""
    if x < a:
        return a - x
    if x > a + h:
        return x - a - h
    return 0.0


@_jit
def _index(v, n):
    """floor(v) clamped to [-1, n] without integer overflow (v finite, possibly huge)."""
    if v < -1.0:
        return -1
    if v > n:
        return n
    return int(math.floor(v))


@_jit
def _cells(meta, nx, ny, nz, x, y, z, r):
    """Index ranges (i0, i1, j0, j1, k0, k1) of the grid cells that meet the cube p ± r."""
    ox, oy, oz, h = meta[META_ORIGIN], meta[META_ORIGIN + 1], meta[META_ORIGIN + 2], meta[META_RES]
    return (
        max(_index((x - r - ox) / h, nx), 0), min(_index((x + r - ox) / h, nx), nx - 1),
        max(_index((y - r - oy) / h, ny), 0), min(_index((y + r - oy) / h, ny), ny - 1),
        max(_index((z - r - oz) / h, nz), 0), min(_index((z + r - oz) / h, nz), nz - 1),
    )


@_jit
def grid_hit(meta, occ, x, y, z, r):
    """True iff an occupied cube lies within distance r of p (exact)."""
    nx, ny, nz = occ.shape
    if nx == 0:
        return False
    ox, oy, oz, h = meta[META_ORIGIN], meta[META_ORIGIN + 1], meta[META_ORIGIN + 2], meta[META_RES]
    i0, i1, j0, j1, k0, k1 = _cells(meta, nx, ny, nz, x, y, z, r)
    r2 = r * r
    for i in range(i0, i1 + 1):
        gx = _gap(x, ox + i * h, h)
        gx2 = gx * gx
        if gx2 > r2:
            continue
        for j in range(j0, j1 + 1):
            gy = _gap(y, oy + j * h, h)
            gxy = gx2 + gy * gy
            if gxy > r2:
                continue
            for k in range(k0, k1 + 1):
                if occ[i, j, k] != 0:
                    gz = _gap(z, oz + k * h, h)
                    if gxy + gz * gz <= r2:
                        return True
    return False


@_jit
def grid_sd(meta, occ, dist, x, y, z, cap):
    """min(cap, min over occupied cubes of their signed distance at p).

    With c the centre of the cell nearest p and e = dist[c]: the nearest cube lies within
    e + ‖p − c‖ of p (a cube is no farther than its centre), and no cube is nearer than
    e − (√3/2)h − ‖p − c‖, so only cells within min(cap, e + ‖p − c‖) are searched.
    """
    nx, ny, nz = occ.shape
    if nx == 0:
        return math.inf
    ox, oy, oz, h = meta[META_ORIGIN], meta[META_ORIGIN + 1], meta[META_ORIGIN + 2], meta[META_RES]
    ci = min(max(_index((x - ox) / h, nx), 0), nx - 1)
    cj = min(max(_index((y - oy) / h, ny), 0), ny - 1)
    ck = min(max(_index((z - oz) / h, nz), 0), nz - 1)
    ex = x - (ox + (ci + 0.5) * h)
    ey = y - (oy + (cj + 0.5) * h)
    ez = z - (oz + (ck + 0.5) * h)
    dpc = math.sqrt(ex * ex + ey * ey + ez * ez)
    e = dist[ci, cj, ck]
    if e - HALF_SQRT3 * h - dpc >= cap:
        return cap
    R = e + dpc
    R = cap if cap < R else R
    i0, i1, j0, j1, k0, k1 = _cells(meta, nx, ny, nz, x, y, z, R)
    best = cap
    hh = 0.5 * h
    for i in range(i0, i1 + 1):
        qx = x - (ox + (i + 0.5) * h)
        if abs(qx) - hh > best:
            continue
        for j in range(j0, j1 + 1):
            qy = y - (oy + (j + 0.5) * h)
            if abs(qy) - hh > best:
                continue
            for k in range(k0, k1 + 1):
                if occ[i, j, k] != 0:
                    d = _sd_aabb(qx, qy, z - (oz + (k + 0.5) * h), hh, hh, hh)
                    if d < best:
                        best = d
    return best


# ---------------------------------------------------------------- scene queries
@_jit
def point_in_collision(S, x, y, z):
    """True iff the vehicle ball of radius r centred at (x, y, z) touches an obstacle
    (min_O sd_O ≤ r). A non-finite point counts as in collision."""
    meta, sph, cyl, box, occ, dist = S
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return True
    r = meta[META_RADIUS]
    for i in range(sph.shape[0]):
        if sd_sphere(sph, i, x, y, z) <= r:
            return True
    for i in range(cyl.shape[0]):
        if sd_cylinder(cyl, i, x, y, z) <= r:
            return True
    for i in range(box.shape[0]):
        if sd_box(box, i, x, y, z) <= r:
            return True
    return grid_hit(meta, occ, x, y, z, r)


@_jit
def clearance(S, x, y, z):
    """min_O sd_O(p) − r [m]: ≤ 0 iff in collision, +inf in an empty scene, NaN for a
    non-finite point (see module doc)."""
    meta, sph, cyl, box, occ, dist = S
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return math.nan
    r = meta[META_RADIUS]
    best = math.inf
    for i in range(sph.shape[0]):
        d = sd_sphere(sph, i, x, y, z)
        best = d if d < best else best
    for i in range(cyl.shape[0]):
        d = sd_cylinder(cyl, i, x, y, z)
        best = d if d < best else best
    for i in range(box.shape[0]):
        d = sd_box(box, i, x, y, z)
        best = d if d < best else best
    if occ.shape[0] > 0:
        cap = r + meta[META_CAP]
        d = grid_sd(meta, occ, dist, x, y, z, cap if cap < best else best)
        best = d if d < best else best
    return best - r


@_jit
def _slab(a, d, lo, hi, s0, s1):
    """Narrow [s0, s1] to where lo ≤ a + s d ≤ hi (one axis of a Liang–Barsky clip)."""
    if d == 0.0:
        if a < lo or a > hi:
            return 1.0, 0.0
        return s0, s1
    t0 = (lo - a) / d
    t1 = (hi - a) / d
    if t0 > t1:
        t0, t1 = t1, t0
    return (t0 if t0 > s0 else s0), (t1 if t1 < s1 else s1)


@_jit
def _clip(ax, ay, az, dx, dy, dz, lx, ly, lz, hx, hy, hz):
    """The parameter interval [s0, s1] ⊂ [0, 1] of a + s d inside the box [l, h] (s0 > s1: none)."""
    s0, s1 = _slab(ax, dx, lx, hx, 0.0, 1.0)
    s0, s1 = _slab(ay, dy, ly, hy, s0, s1)
    return _slab(az, dz, lz, hz, s0, s1)


@_jit
def _samples(s0, s1, length, step):
    """Number of intervals m so that s0 + (s1 − s0) k/m, k = 0..m, are at most `step` apart."""
    m = int(math.ceil((s1 - s0) * length / step))
    return 1 if m < 1 else (MAX_SEGMENT_SAMPLES if m > MAX_SEGMENT_SAMPLES else m)


@_jit
def _segment_dist(x0, y0, z0, dx, dy, dz, l2, cx, cy, cz):
    """Distance from c to the segment p0 + s d, s ∈ [0, 1] (l2 = ‖d‖²)."""
    s = 0.0
    if l2 > 0.0:
        s = ((cx - x0) * dx + (cy - y0) * dy + (cz - z0) * dz) / l2
        s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
    ex = x0 + s * dx - cx
    ey = y0 + s * dy - cy
    ez = z0 + s * dz - cz
    return math.sqrt(ex * ex + ey * ey + ez * ez)


@_jit
def bbox_overlap(mx, my, mz, wx, wy, wz, cx, cy, cz, ex, ey, ez):
    """Whether the boxes centre m ± half-widths w and centre c ± half-extents e intersect."""
    return abs(mx - cx) <= wx + ex and abs(my - cy) <= wy + ey and abs(mz - cz) <= wz + ez


@_jit
def obstacle_count(S):
    """Number of obstacles for `obstacle_bbox`: spheres, cylinders, boxes, then the grid (one)."""
    meta, sph, cyl, box, occ, dist = S
    return sph.shape[0] + cyl.shape[0] + box.shape[0] + (1 if occ.shape[0] > 0 else 0)


@_jit
def segment_in_collision(S, x0, y0, z0, x1, y1, z1):
    """True iff the straight motion p0 → p1 touches an obstacle: exact for spheres; for the
    others the segment is clipped to the obstacle's bounding box grown by r and that part
    sampled at most meta[META_STEP] apart, its ends included (guarantee: module doc).
    A non-finite segment counts as in collision."""
    meta, sph, cyl, box, occ, dist = S
    r = meta[META_RADIUS]
    step = meta[META_STEP]
    dx = x1 - x0
    dy = y1 - y0
    dz = z1 - z0
    l2 = dx * dx + dy * dy + dz * dz
    if not (math.isfinite(l2) and math.isfinite(x0) and math.isfinite(y0) and math.isfinite(z0)):
        return True
    length = math.sqrt(l2)
    for i in range(sph.shape[0]):
        if _segment_dist(x0, y0, z0, dx, dy, dz, l2, sph[i, 0], sph[i, 1], sph[i, 2]) <= sph[i, 3] + r:
            return True
    # the segment's bounding box, as centre ± half-width per axis
    mx, my, mz = x0 + 0.5 * dx, y0 + 0.5 * dy, z0 + 0.5 * dz
    wx, wy, wz = 0.5 * abs(dx) + r, 0.5 * abs(dy) + r, 0.5 * abs(dz) + r
    for i in range(cyl.shape[0]):
        e = cyl[i, 2] + r
        if not bbox_overlap(mx, my, mz, wx, wy, wz, cyl[i, 0], cyl[i, 1], 0.5 * (cyl[i, 3] + cyl[i, 4]),
                            cyl[i, 2], cyl[i, 2], 0.5 * (cyl[i, 4] - cyl[i, 3])):
            continue
        s0, s1 = _clip(x0, y0, z0, dx, dy, dz, cyl[i, 0] - e, cyl[i, 1] - e, cyl[i, 3] - r,
                       cyl[i, 0] + e, cyl[i, 1] + e, cyl[i, 4] + r)
        if s0 > s1:
            continue
        m = _samples(s0, s1, length, step)
        for k in range(m + 1):
            s = s0 + (s1 - s0) * k / m
            if sd_cylinder(cyl, i, x0 + s * dx, y0 + s * dy, z0 + s * dz) <= r:
                return True
    for i in range(box.shape[0]):
        if not bbox_overlap(mx, my, mz, wx, wy, wz, box[i, 0], box[i, 1], box[i, 2], box[i, 15], box[i, 16],
                            box[i, 17]):
            continue
        # local frame: q = Rᵀ(p − c), direction Rᵀ d
        ax, ay, az = x0 - box[i, 0], y0 - box[i, 1], z0 - box[i, 2]
        qx = box[i, 6] * ax + box[i, 9] * ay + box[i, 12] * az
        qy = box[i, 7] * ax + box[i, 10] * ay + box[i, 13] * az
        qz = box[i, 8] * ax + box[i, 11] * ay + box[i, 14] * az
        ux = box[i, 6] * dx + box[i, 9] * dy + box[i, 12] * dz
        uy = box[i, 7] * dx + box[i, 10] * dy + box[i, 13] * dz
        uz = box[i, 8] * dx + box[i, 11] * dy + box[i, 14] * dz
        hx, hy, hz = box[i, 3], box[i, 4], box[i, 5]
        s0, s1 = _clip(qx, qy, qz, ux, uy, uz, -hx - r, -hy - r, -hz - r, hx + r, hy + r, hz + r)
        if s0 > s1:
            continue
        m = _samples(s0, s1, length, step)
        for k in range(m + 1):
            s = s0 + (s1 - s0) * k / m
            if _sd_aabb(qx + s * ux, qy + s * uy, qz + s * uz, hx, hy, hz) <= r:
                return True
    nx, ny, nz = occ.shape
    if nx > 0:
        h = meta[META_RES]
        ox, oy, oz = meta[META_ORIGIN], meta[META_ORIGIN + 1], meta[META_ORIGIN + 2]
        s0, s1 = _clip(x0, y0, z0, dx, dy, dz, ox - r, oy - r, oz - r, ox + nx * h + r, oy + ny * h + r,
                       oz + nz * h + r)
        if s0 <= s1:
            m = _samples(s0, s1, length, step)
            for k in range(m + 1):
                s = s0 + (s1 - s0) * k / m
                if grid_hit(meta, occ, x0 + s * dx, y0 + s * dy, z0 + s * dz, r):
                    return True
    return False


# ---------------------------------------------------------------- host batches
@njit(cache=True)
def collides_batch(S, pts, out):
    """out[i] = point_in_collision(S, *pts[i])."""
    for i in range(pts.shape[0]):
        out[i] = point_in_collision(S, pts[i, 0], pts[i, 1], pts[i, 2])


@njit(cache=True)
def clearance_batch(S, pts, out):
    """out[i] = clearance(S, *pts[i])."""
    for i in range(pts.shape[0]):
        out[i] = clearance(S, pts[i, 0], pts[i, 1], pts[i, 2])


@njit(cache=True)
def segment_batch(S, p0, p1, out):
    """out[i] = segment_in_collision(S, *p0[i], *p1[i])."""
    for i in range(p0.shape[0]):
        out[i] = segment_in_collision(S, p0[i, 0], p0[i, 1], p0[i, 2], p1[i, 0], p1[i, 1], p1[i, 2])


def empty_packed(vehicle_radius: float = 0.25) -> tuple[np.ndarray, ...]:
    """The packed form of a scene without obstacles (every query free, clearance +inf):
    read-only arrays of the same types as `Scene.packed()`, so no kernel compiles twice."""
    meta = np.zeros(META_SIZE)
    meta[META_RADIUS] = vehicle_radius
    meta[META_STEP] = max(vehicle_radius, 0.02)
    meta[META_RES] = 1.0
    out = (
        meta, np.zeros((0, SPHERE_COLS)), np.zeros((0, CYLINDER_COLS)), np.zeros((0, BOX_COLS)),
        np.zeros((0, 0, 0), np.uint8), np.zeros((0, 0, 0)),
    )
    for a in out:
        a.setflags(write=False)
    return out
