"""A signed-distance field of a scene's static obstacles on a regular grid: collision and
clearance queries whose cost does not depend on the obstacles (1 pillar, 1000, or a voxel map).

The packed field is a tuple of three plain arrays, the same types for every scene (so one
compiled kernel serves them all, the empty scene included):

    F[0] fmeta   float64 (8,)         FM_* slots below
    F[1] values  float32 (nx, ny, nz) values[i, j, k] = G(origin + h (i, j, k))
    F[2] coarse  float32 (⌈(nx−1)/8⌉, …) the least value over each block of 8³ fine cells (its
                 9³ samples): since the interpolant lies between its corners' values, field_sd ≥
                 coarse anywhere in the block — one read of a small, cache-resident array proves
                 a rollout step clear (`field_segment_bound`)

Both are read-only views (`DistanceField.add_points` writes the values through its own
writeable handle). Sample point (i, j, k) is origin + h·(i, j, k): FM_ORIGIN is sample 0
itself (not a cell corner), and the box the field covers is [origin, origin + h·(n − 1)].

What is stored. With sd_O the signed distance to obstacle piece O (negative inside) and

    f(p) = min_O sd_O(p)        (the scene's `clearance(p) + vehicle_radius`)

the pieces being the spheres, cylinders, oriented boxes, the walls' solid boxes and the
voxel grid's occupied cubes, the field stores G = clamp(f, −cap, cap) at the samples, as
float32. The vehicle radius r is NOT subtracted in the values; the queries subtract
fmeta[FM_RADIUS]. f is the scene's own quantity, exact outside the obstacles; inside a union
of pieces (a wall, a block of voxels) it is the deepest single piece's depth, ≤ 0 (see
`collision`). For the voxel grid the field holds the true distance to the occupied cubes:
the scene's grid term saturates at r + max_clearance, so the two agree wherever the
scene's value is below that (with the defaults, 2.25 m > cap = 2 m: everywhere the clamp
leaves). Each sd_O is 1-Lipschitz, hence so are f and G.

Slots of fmeta:

    FM_ORIGIN  0   3 entries: sample point (0, 0, 0) [m]
    FM_RES     3   h, the sample spacing [m]
    FM_INV     4   1/h [1/m]
    FM_RADIUS  5   vehicle radius r, subtracted by `field_clearance` [m]
    FM_CAP     6   cap: values are clamped to [−cap, cap]; outside the box a query gives cap [m]
    FM_ERR     7   err = (√3/2)·h + cap·2⁻²²: bound on |field_sd − G| (below) [m]

The box is `scene.bounds()` grown by cap + r on every side (by `bounds=` too, if given), so
outside it f ≥ cap + r ≥ cap: a query there returns cap, which is G there, and the samples
on the box's faces all hold cap (no jump at the box's edge). A scene without obstacles (and
no `bounds`) gives a (2, 2, 2) field of cap at origin 0: every query returns cap.

Interpolation error. field_sd(p) is the trilinear interpolant I(p) = Σ_v w_v G(v) over the
8 corners v of p's cell, with weights w_v ≥ 0, Σ w_v = 1, w_v = Π_a (t_a or 1 − t_a) for the
fractional coordinates t ∈ [0, 1]³. By the Lipschitz property and then Jensen (Σ w_v = 1),

    |I(p) − G(p)| ≤ Σ w_v |G(v) − G(p)| ≤ Σ w_v ‖v − p‖ ≤ (Σ w_v ‖v − p‖²)^½,

and the last sum separates by axis: Σ_a [(1 − t_a) t_a² + t_a (1 − t_a)²] h² =
Σ_a t_a (1 − t_a) h² ≤ 3h²/4. So |I − G| ≤ (√3/2)·h, attained at a cell centre by
G = distance to that centre. float32 storage rounds each value by ≤ 2⁻²⁴·cap, which the
term cap·2⁻²² of FM_ERR covers with room for the float64 arithmetic. Hence, with
err = fmeta[FM_ERR]: |field_sd(p) − G(p)| ≤ err everywhere in the box, and so
|field_sd(p) − f(p)| ≤ err wherever −cap < f(p) < cap; outside the box field_sd = cap ≤ f.
In every case where field_sd(p) − err > −cap:   f(p) ≥ field_sd(p) − err    (*)
(if G(p) > −cap then G(p) = min(f(p), cap) ≤ f(p)).

Resolution. h = `resolution` unless the box would need more than `max_cells` samples; then h
grows (by the cube root of the excess, then in 0.1 % steps) until it fits, and err grows
with it. `DistanceField.resolution` is the h used.

Construction (`DistanceField.from_scene`): values start at cap; a parallel Numba loop
(`prange`) over blocks of 4 x-slices lowers them obstacle by obstacle. Each block visits only
the samples within an obstacle's bounding box grown by cap (outside it sd_O ≥ cap, which
the clamp turns into the initial value anyway; for spheres, cylinders and cubes also only
the (x, y) columns within cap), so the work is ∝ the obstacles' grown volume, not the box's.
sd_O is computed with the operations of `collision.clearance` (sd_sphere, sd_cylinder,
sd_box, the grid's _sd_aabb, in the same order, with their z-independent parts hoisted),
so at the samples the field is the scene's value rounded to float32. For the voxel grid
only the occupied cubes with a free face neighbour (or none, at the grid's edge) are
visited: the nearest point of a union of cubes, seen from outside, lies on such a cube (on
a unit-step path from a cube holding that point to the free cube beyond it, the cube before
the first free one holds the point and has a free face neighbour). Samples inside occupied
cells take that cell's depth, as `collision.grid_sd` does. Where the scene has moving
obstacles, `scene.static()` is used. Measured (2-core machine, warm): 150 cylinders over
25 m × 15 m × 10 m at h = 0.1 m (8.9 M samples) ≈ 0.06–0.1 s; `voxel_demo` ≈ 0.04 s.

Queries (scalar Numba functions, inline, no allocation, no exceptions):

    field_sd(F, x, y, z)             trilinear I(p); outside the box: cap; non-finite p: −cap
    field_clearance(F, x, y, z)      field_sd − r
    field_sd_nearest(F, x, y, z)     G at the nearest sample: one read, within (√3/2)h too
    field_segment_clearance(F, x0, y0, z0, x1, y1, z1, stop)
    field_segment_sampled(F, x0, y0, z0, x1, y1, z1, spacing)   fixed-count point tests
    sample_spacing(F, clear)         the spacing that keeps a ball of radius `clear` clear

The rollouts use the nearest-sample read and the fixed-count point tests (a bounded number of
reads a step, branch-light); the sphere tracing below serves the host queries.

`field_segment_clearance` sphere-traces the segment p(s) = p0 + s·(p1 − p0)/L, s ∈ [0, L]:
samples s_0 = 0 < s_1 < … < s_m = L (the end point always included) with
s_{k+1} = min(L, s_k + max(c_k − err, δ)), c_k = field_clearance at s_k and the floor
δ = max(h/2, L/64) (so at most 64 steps, 65 samples: segments longer than 32 h are stepped more
coarsely where near obstacles). For each step it also forms the gap bound
b_k = (c_k + c_{k+1} − Δ_k)/2, Δ_k = s_{k+1} − s_k. It returns the least c_k, or the least
b_k if that is smaller and ≤ err ("the least clearance found"); it returns at once when that
value is ≤ `stop` (pass −inf for the full minimum). A non-finite segment returns −cap − r.

Guarantee: if the returned value is > err, no point of the segment has true clearance
f − r ≤ 0, i.e. the vehicle ball moving from p0 to p1 touches no obstacle. Proof: every
c_k > err, so (*) applies and the true clearance at s_k is ≥ c_k − err > 0; being
1-Lipschitz, it is > 0 on the open balls of radius ρ_k = c_k − err around the samples. Every
b_k > err (else the returned value would be ≤ b_k ≤ err), i.e. ρ_k + ρ_{k+1} > Δ_k: the two
balls around consecutive samples overlap along the segment, so they cover [s_k, s_{k+1}].
(With a full step Δ_k = ρ_k the gap bound is b_k = (c_{k+1} + err)/2, never below
min(c_{k+1}, err): it only matters after a floor step, which can leave a gap.) Conversely a
segment touching an obstacle returns ≤ err, whatever its length: it cannot tunnel through a
thin wall. So a collision test is `result ≤ err` ("maybe"), not `result ≤ 0`: a result in
(0, err] can still be a collision (and a collision-free segment may return ≤ err when it
passes within about 2·err of an obstacle).

Incremental updates (a voxel map growing from LiDAR hits in flight). `add_points(points,
cube=None)` marks the cubes of edge c (default h) holding the points as occupied: cube m
spans anchor + c·[m, m + 1] per axis with anchor = origin − c/2 (for c = h each sample is
a cube centre; `cube_lattice`, `occupied_cubes`). For each new cube (one already marked is
skipped; non-finite points are dropped) an njit(nogil=True) kernel lowers the values of the
samples within cap of the cube to min(old, max(sd_cube, −cap)): the update radius is cap,
the exact one, since farther samples have sd_cube ≥ cap ≥ their value. (A smaller radius U
would leave samples in (U, cap] above the new true distance; sphere tracing would then
step over the new cube. It is sound only if the queries read min(value, U) — the field of
a smaller cap; so choose cap to trade the update cost (∝ cap³) against step length.) The
cost is O(new cubes × (2cap/h)³) at most (the samples of the cube's grown ball, about
(4π/3)(cap/h)³). The box does not grow: a cube outside the box shrunk by cap lowers the
samples it reaches, but a query outside the box still returns cap, so the guarantee does
not cover it; `outside_cubes` counts such cubes. Build with `bounds=` covering the flight
volume when the map will grow.

Values only decrease: each sample is rewritten with min(old, new) (an unchanged one with its
own bits), so a rollout kernel reading concurrently sees at every sample either the old value
or the new one (aligned 4-byte stores do not tear): a field between the old and the new
(each of its samples ≥ the new field's and ≤ the old's), never one above the old. `add_points_async`
runs `add_points` on one background worker thread; the kernel releases the GIL, so the
control loop keeps running. Updates are serialised by a lock (the read–min–write of two
updates must not interleave). The kernel is serial, not `prange`: Numba's default threading
layer cannot run two parallel regions from two threads at once. After an update a CUDA
copy of the values must be uploaded again (`revision` counts the updates).

CUDA: the queries use only scalar maths, loops and numeric array indexing, so they compile
unchanged as device functions: pass fmeta and values as separate kernel arguments and
rebuild `F = (fmeta, values, coarse)` inside the kernel.
"""
from __future__ import annotations

import math
import numbers
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
from numba import njit, prange

from ..validation import finite
from . import collision as col

__all__ = [
    "DistanceField", "FM_CAP", "FM_ERR", "FM_INV", "FM_ORIGIN", "FM_RADIUS", "FM_RES", "FM_SIZE",
    "MAX_TRACE_STEPS", "empty_field", "field_clearance", "field_clearance_batch", "field_sd", "field_sd_batch",
    "field_sd_clamped", "field_sd_nearest", "field_segment_bound", "field_segment_clearance", "field_segment_batch",
    "field_segment_sampled", "sample_spacing",
]

# Slots of F[0] (fmeta).
FM_ORIGIN = 0  # 3 entries: sample point (0, 0, 0) [m]
FM_RES = 3  # sample spacing h [m]
FM_INV = 4  # 1/h [1/m]
FM_RADIUS = 5  # vehicle radius r subtracted by the clearance queries [m]
FM_CAP = 6  # values clamped to [-cap, cap] [m]
FM_ERR = 7  # |field_sd - G| <= err = (√3/2) h + cap 2^-22 [m]
FM_SIZE = 8

COARSE = 8  # fine cells per edge of a block of F[2] (the coarse lower bounds)
MAX_TRACE_STEPS = 64  # sphere-tracing floor step max(h/2, L/64): at most 65 samples a segment
HALF_SQRT3 = 0.8660254037844386
ROUNDING = 2.0 ** -22  # float32 storage slack of FM_ERR, relative to cap
_BLOCK = 4  # x-slices per task of the parallel build

_jit = njit(cache=True, inline="always")


# ---------------------------------------------------------------- queries (device-safe)
@_jit
def _trilinear(v, a, b, c, fx, fy, fz):
    """The interpolant in cell (a, b, c) (0 ≤ a ≤ nx − 2 …) at fractions (fx, fy, fz) ∈ [0, 1]³.
    Unsigned indices: no negative-index wrap-around code on the loads."""
    i = np.uint64(a)
    j = np.uint64(b)
    k = np.uint64(c)
    i1 = i + np.uint64(1)
    j1 = j + np.uint64(1)
    k1 = k + np.uint64(1)
    c00 = v[i, j, k] + fz * (v[i, j, k1] - v[i, j, k])
    c01 = v[i, j1, k] + fz * (v[i, j1, k1] - v[i, j1, k])
    c10 = v[i1, j, k] + fz * (v[i1, j, k1] - v[i1, j, k])
    c11 = v[i1, j1, k] + fz * (v[i1, j1, k1] - v[i1, j1, k])
    c0 = c00 + fy * (c01 - c00)
    c1 = c10 + fy * (c11 - c10)
    return c0 + fx * (c1 - c0)


@_jit
def field_sd(F, x, y, z):
    """Trilinear interpolation of the stored signed distance G at p [m] (r not subtracted):
    within fmeta[FM_ERR] of G; cap outside the box; −cap for a non-finite p (collision)."""
    fm = F[0]
    v = F[1]
    inv = fm[FM_INV]
    u = (x - fm[FM_ORIGIN]) * inv
    w = (y - fm[FM_ORIGIN + 1]) * inv
    t = (z - fm[FM_ORIGIN + 2]) * inv
    nx, ny, nz = v.shape
    # NaN fails every comparison, ±inf the upper or lower one: both leave by this branch
    if not (u >= 0.0 and w >= 0.0 and t >= 0.0 and u <= nx - 1 and w <= ny - 1 and t <= nz - 1):
        cap = fm[FM_CAP]
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
            return cap
        return -cap
    a = int(u)
    b = int(w)
    c = int(t)
    a = nx - 2 if a > nx - 2 else a
    b = ny - 2 if b > ny - 2 else b
    c = nz - 2 if c > nz - 2 else c
    fx = u - a
    fy = w - b
    fz = t - c
    return _trilinear(v, a, b, c, fx, fy, fz)


@_jit
def _clamped_coords(F, x, y, z, shift):
    """p in sample units, (p − origin)/h + shift on each axis, clamped into [0, n − 1]; a NaN
    coordinate gives 0. Branch-free (selects), for the lane loops."""
    fm = F[0]
    nx, ny, nz = F[1].shape
    inv = fm[FM_INV]
    u = (x - fm[FM_ORIGIN]) * inv + shift
    w = (y - fm[FM_ORIGIN + 1]) * inv + shift
    t = (z - fm[FM_ORIGIN + 2]) * inv + shift
    hx, hy, hz = nx - 1.0, ny - 1.0, nz - 1.0
    u = 0.0 if not (u > 0.0) else (hx if u > hx else u)
    w = 0.0 if not (w > 0.0) else (hy if w > hy else w)
    t = 0.0 if not (t > 0.0) else (hz if t > hz else t)
    return u, w, t


@_jit
def field_sd_clamped(F, x, y, z):
    """field_sd without branches, for loops over many points at once: p is clamped into the box
    first, and since every sample on the box's faces holds cap, a point outside gets cap, as in
    field_sd. A non-finite coordinate reads some sample of the box (callers test finiteness)."""
    v = F[1]
    nx, ny, nz = v.shape
    u, w, t = _clamped_coords(F, x, y, z, 0.0)
    a = min(int(u), nx - 2)
    b = min(int(w), ny - 2)
    c = min(int(t), nz - 2)
    fx = u - a
    fy = w - b
    fz = t - c
    return _trilinear(v, a, b, c, fx, fy, fz)


@_jit
def field_sd_nearest(F, x, y, z):
    """G at the sample nearest p (p clamped into the box first, as in field_sd_clamped): one
    read instead of trilinear's eight, and the same bound, since |f(p) − G(g)| ≤ ‖p − g‖ ≤
    (√3/2)·h for the nearest sample g (f is 1-Lipschitz; module doc). Piecewise constant, so
    for collision tests, not for a graded cost. Branch-free; a non-finite p reads some sample."""
    v = F[1]
    u, w, t = _clamped_coords(F, x, y, z, 0.5)  # + ½: int() then rounds to the nearest sample
    return v[np.uint64(int(u)), np.uint64(int(w)), np.uint64(int(t))]


@_jit
def field_box_bound(F, x0, y0, z0, x1, y1, z1, max_blocks):
    """A lower bound of every nearest-sample read (`field_sd_nearest`) and every interpolant
    (`field_sd_clamped`) at points of the box [x0, x1] × [y0, y1] × [z0, z1]: the least value
    of F[2] over the coarse blocks holding the samples those reads can touch (indices
    ⌊u0⌋ … ⌊u1⌋ + 1 per axis, u the clamped sample coordinates, which are monotone in p).
    −inf when that takes more than `max_blocks` reads, or for a box that is not finite.
    The CPU kernel's broad phase: one bound proves a whole block of rollout steps clear."""
    if not (math.isfinite(x0) and math.isfinite(y0) and math.isfinite(z0) and math.isfinite(x1)
            and math.isfinite(y1) and math.isfinite(z1)):
        return -math.inf
    v, cv = F[1], F[2]
    nx, ny, nz = v.shape
    u0, w0, t0 = _clamped_coords(F, x0, y0, z0, 0.0)
    u1, w1, t1 = _clamped_coords(F, x1, y1, z1, 0.0)
    I0 = int(u0) // COARSE
    J0 = int(w0) // COARSE
    K0 = int(t0) // COARSE
    I1 = min(min(int(u1) + 1, nx - 1) // COARSE, cv.shape[0] - 1)
    J1 = min(min(int(w1) + 1, ny - 1) // COARSE, cv.shape[1] - 1)
    K1 = min(min(int(t1) + 1, nz - 1) // COARSE, cv.shape[2] - 1)
    if (I1 - I0 + 1) * (J1 - J0 + 1) * (K1 - K0 + 1) > max_blocks:
        return -math.inf
    m = math.inf
    for I in range(I0, I1 + 1):
        for J in range(J0, J1 + 1):
            for K in range(K0, K1 + 1):
                c = cv[np.uint64(I), np.uint64(J), np.uint64(K)]
                m = c if c < m else m
    return m


@_jit
def sample_spacing(F, clear):
    """The longest spacing s at which point tests prove a straight motion keeps a ball of
    radius `clear` ≤ r clear of the obstacles: s = 2·√((r − err)² − clear²), r =
    fmeta[FM_RADIUS], err = fmeta[FM_ERR]; clear < 0 asks for the field's own tolerance,
    clear = r − 2·err (each point's verdict is within err; the chord between two adds at most
    err more). Floor 2·err (when clear ≥ r − err, no spacing suffices: see below).

    If consecutive points of a motion, s apart, each have field clearance > 0, the true
    distance from each to the obstacle set A is > r − err (by (*)). For any a ∈ A and any
    point q of the chord between two of them, ‖q − a‖ ≥ √((r − err)² − s²/4) = clear. The
    controller passes the real vehicle radius (its rollouts test the ball grown by its
    obstacle margin, which exceeds err): a motion its rollouts pass keeps the real vehicle
    clear. With r = 0.4 m, clear = 0.25 m and h = 0.1 m: s ≈ 0.38 m."""
    fm = F[0]
    r = fm[FM_RADIUS]
    err = fm[FM_ERR]
    c = clear if clear >= 0.0 else r - 2.0 * err
    q = (r - err) * (r - err) - c * c
    s = 2.0 * math.sqrt(q) if q > 0.0 else 0.0
    return s if s > 2.0 * err else 2.0 * err


@_jit
def _motion(x0, y0, z0, x1, y1, z1):
    """(dx, dy, dz, L, finite) of the straight motion p0 → p1: its displacement, its length,
    and whether both are finite (a non-finite motion counts as a collision)."""
    dx = x1 - x0
    dy = y1 - y0
    dz = z1 - z0
    L = math.sqrt(dx * dx + dy * dy + dz * dz)
    return dx, dy, dz, L, math.isfinite(L) and math.isfinite(x0) and math.isfinite(y0) and math.isfinite(z0)


@_jit
def field_segment_sampled(F, x0, y0, z0, x1, y1, z1, spacing):
    """The least field clearance (nearest-sample reads, minus r) at the interior points
    p0 + (i/M)(p1 − p0), i = 1 … M − 1, M = ⌈L/spacing⌉ (at most MAX_TRACE_STEPS): with the two
    ends' clearances and this > 0 and spacing = `sample_spacing(F, clear)`, the motion keeps a
    ball of radius `clear` off the obstacles. +inf when no interior point is needed (L ≤
    spacing); −cap − r for a non-finite segment. A fixed number of reads, no sphere tracing:
    the rollouts' test of a step whose end balls do not cover it (`cost.field_step_clearance`)."""
    fm = F[0]
    r = fm[FM_RADIUS]
    dx, dy, dz, L, ok = _motion(x0, y0, z0, x1, y1, z1)
    if not ok:
        return -fm[FM_CAP] - r
    M = int(math.ceil(L / spacing))
    M = MAX_TRACE_STEPS if M > MAX_TRACE_STEPS else M
    best = math.inf
    inv = 1.0 / M if M > 0 else 0.0
    for i in range(1, M):
        a = i * inv
        c = field_sd_nearest(F, x0 + a * dx, y0 + a * dy, z0 + a * dz)
        best = c if c < best else best
    return best - r


@_jit
def field_clearance(F, x, y, z):
    """field_sd − r [m]: within err of the true clearance wherever |sd| < cap (module doc):
    > err means free, ≤ −err in collision, in between maybe."""
    return field_sd(F, x, y, z) - F[0][FM_RADIUS]


@_jit
def coarse_sd(F, x, y, z):
    """A lower bound of field_sd over the coarse block holding p (F[2], module doc): the least
    sample of the COARSE³ fine cells of p's block; cap outside the box, −cap for non-finite p."""
    fm, v, cv = F
    inv = fm[FM_INV]
    u = (x - fm[FM_ORIGIN]) * inv
    w = (y - fm[FM_ORIGIN + 1]) * inv
    t = (z - fm[FM_ORIGIN + 2]) * inv
    nx, ny, nz = v.shape
    if not (u >= 0.0 and w >= 0.0 and t >= 0.0 and u <= nx - 1 and w <= ny - 1 and t <= nz - 1):
        cap = fm[FM_CAP]
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
            return cap
        return -cap
    a = int(u)
    b = int(w)
    c = int(t)
    a = nx - 2 if a > nx - 2 else a
    b = ny - 2 if b > ny - 2 else b
    c = nz - 2 if c > nz - 2 else c
    return cv[np.uint64(a // COARSE), np.uint64(b // COARSE), np.uint64(c // COARSE)]


@_jit
def field_segment_bound(F, x0, y0, z0, x1, y1, z1, stop, enough):
    """`field_segment_clearance` that also returns early, with a value v ≥ `enough` (≥ stop), once
    the rest of the motion is shown clear by `enough`: first by the coarse block of p0 (one read
    of a small array: lb = coarse − err − r − L bounds the clearance of every point of the
    segment, by (*) and the Lipschitz property), then along the sphere tracing by
    c − err − (L − s) for the part after the current sample. A return v ≥ enough thus means: no
    point of the motion in collision, and the samples taken and the end within err of ≥ v. The
    rollouts need the clearance only up to their graded cost's margin: far from every obstacle
    a step costs one read."""
    fm = F[0]
    err = fm[FM_ERR]
    r = fm[FM_RADIUS]
    dx, dy, dz, L, ok = _motion(x0, y0, z0, x1, y1, z1)
    if not ok:
        return -fm[FM_CAP] - r
    lb = coarse_sd(F, x0, y0, z0) - err - r - L
    if lb >= enough:
        return lb
    c = field_clearance(F, x0, y0, z0)
    best = c
    if best <= stop or L == 0.0:
        return best
    floor = 0.5 * fm[FM_RES]
    coarse = L / MAX_TRACE_STEPS
    floor = coarse if coarse > floor else floor
    inv = 1.0 / L
    s = 0.0
    while s < L:
        rest = c - err - (L - s)
        if rest >= enough and best >= enough:
            return rest if rest < best else best
        step = c - err
        step = floor if step < floor else step
        sn = s + step
        sn = L if sn > L else sn
        a = sn * inv
        cn = field_clearance(F, x0 + a * dx, y0 + a * dy, z0 + a * dz)
        best = cn if cn < best else best
        gap = 0.5 * (c + cn - (sn - s))
        if gap <= err and gap < best:
            best = gap
        if best <= stop:
            return best
        s = sn
        c = cn
    return best


@_jit
def field_segment_clearance(F, x0, y0, z0, x1, y1, z1, stop):
    """The least clearance found along the straight motion p0 → p1 by sphere tracing (module
    doc); returns as soon as a value ≤ `stop` is found. Guarantee: a result > fmeta[FM_ERR]
    means no point of the segment is in collision. Non-finite input: −cap − r."""
    return field_segment_bound(F, x0, y0, z0, x1, y1, z1, stop, math.inf)


# ---------------------------------------------------------------- host batches
@njit(cache=True)
def field_clearance_batch(F, pts, out):
    """out[i] = field_clearance(F, *pts[i])."""
    for i in range(pts.shape[0]):
        out[i] = field_clearance(F, pts[i, 0], pts[i, 1], pts[i, 2])


@njit(cache=True)
def field_sd_batch(F, pts, out):
    """out[i] = field_sd(F, *pts[i])."""
    for i in range(pts.shape[0]):
        out[i] = field_sd(F, pts[i, 0], pts[i, 1], pts[i, 2])


@njit(cache=True)
def field_segment_batch(F, p0, p1, stop, out):
    """out[i] = field_segment_clearance(F, *p0[i], *p1[i], stop)."""
    for i in range(p0.shape[0]):
        out[i] = field_segment_clearance(F, p0[i, 0], p0[i, 1], p0[i, 2], p1[i, 0], p1[i, 1], p1[i, 2], stop)


# ---------------------------------------------------------------- construction kernels
@_jit
def _lo_index(v, n):
    """The first sample index ≥ v − 1 (clamped to [0, n]); v in sample units, finite."""
    if v < 0.0:
        return 0
    if v > n:
        return n
    return int(math.floor(v))


@_jit
def _hi_index(v, n):
    """The last sample index ≤ v + 1 (clamped to [-1, n − 1]); v in sample units, finite."""
    if v < -1.0:
        return -1
    if v >= n - 1:
        return n - 1
    return int(math.ceil(v))


@_jit
def _put(values, i, j, k, d, cap):
    """values[i, j, k] = min(values[i, j, k], max(d, −cap)), as a branch-free store (it
    rewrites an unchanged value with the same bits, so a value never rises)."""
    d32 = np.float32(-cap if d < -cap else d)
    cur = values[i, j, k]
    values[i, j, k] = d32 if d32 < cur else cur


@njit(cache=True, parallel=True)
def _build(values, ox, oy, oz, h, cap, sph, cyl, box, gmeta, occ, cells):
    """Lower `values` (filled with cap) to max(min over the pieces of sd, −cap): spheres,
    cylinders, boxes (rows as in `collision`), the voxel cubes `cells` (m, 3) of the grid `occ`
    (origin, resolution in gmeta at collision.META_*), and the depth of samples in occupied cells.
    Parallel over blocks of _BLOCK x-slices (each task writes its own slices only)."""
    nblk = (values.shape[0] + _BLOCK - 1) // _BLOCK
    for b in prange(nblk):
        _build_block(values, b * _BLOCK, ox, oy, oz, h, cap, sph, cyl, box, gmeta, occ, cells)


@njit(cache=True)
def _build_block(values, b0, ox, oy, oz, h, cap, sph, cyl, box, gmeta, occ, cells):
    """`_build` on the x-slices b0 … b0 + _BLOCK − 1. A plain function, so the parallel
    loop's body stays small (which keeps its compilation short). The signed distances are
    those of `collision` (sd_sphere, sd_cylinder, sd_box, the grid's _sd_aabb) with the same
    operations in the same order, their parts constant along z hoisted out of the loop over k,
    which runs over a contiguous run of samples and vectorises."""
    nx, ny, nz = values.shape
    inv = 1.0 / h
    b1 = min(nx, b0 + _BLOCK) - 1
    for n in range(sph.shape[0]):
        cx, cy, cz, R = sph[n, 0], sph[n, 1], sph[n, 2], sph[n, 3]
        e = R + cap
        i0 = max(_lo_index((cx - e - ox) * inv, nx), b0)
        i1 = min(_hi_index((cx + e - ox) * inv, nx), b1)
        j0, j1 = _lo_index((cy - e - oy) * inv, ny), _hi_index((cy + e - oy) * inv, ny)
        k0, k1 = _lo_index((cz - e - oz) * inv, nz), _hi_index((cz + e - oz) * inv, nz)
        for i in range(i0, i1 + 1):
            dx = ox + i * h - cx
            for j in range(j0, j1 + 1):
                dy = oy + j * h - cy
                dxy = dx * dx + dy * dy
                if math.sqrt(dxy) - R > cap:
                    continue
                run = values[i, j, k0:k1 + 1]
                for kk in range(run.shape[0]):
                    dz = oz + (k0 + kk) * h - cz
                    d = math.sqrt(dxy + dz * dz) - R
                    run[kk] = min(run[kk], np.float32(max(d, -cap)))
    for n in range(cyl.shape[0]):
        cx, cy, R, z0, z1 = cyl[n, 0], cyl[n, 1], cyl[n, 2], cyl[n, 3], cyl[n, 4]
        zc = 0.5 * (z0 + z1)
        hz = 0.5 * (z1 - z0)
        e = R + cap
        i0 = max(_lo_index((cx - e - ox) * inv, nx), b0)
        i1 = min(_hi_index((cx + e - ox) * inv, nx), b1)
        j0, j1 = _lo_index((cy - e - oy) * inv, ny), _hi_index((cy + e - oy) * inv, ny)
        k0, k1 = _lo_index((z0 - cap - oz) * inv, nz), _hi_index((z1 + cap - oz) * inv, nz)
        for i in range(i0, i1 + 1):
            dx = ox + i * h - cx
            for j in range(j0, j1 + 1):
                dy = oy + j * h - cy
                ar = math.sqrt(dx * dx + dy * dy) - R
                if ar > cap:
                    continue
                oa = max(ar, 0.0)
                run = values[i, j, k0:k1 + 1]
                for kk in range(run.shape[0]):
                    br = abs(oz + (k0 + kk) * h - zc) - hz
                    ob = max(br, 0.0)
                    d = math.sqrt(oa * oa + ob * ob) + min(max(ar, br), 0.0)
                    run[kk] = min(run[kk], np.float32(max(d, -cap)))
    for n in range(box.shape[0]):
        cx, cy, cz = box[n, 0], box[n, 1], box[n, 2]
        hx, hy, hz = box[n, 3], box[n, 4], box[n, 5]
        r00, r01, r02 = box[n, 6], box[n, 7], box[n, 8]
        r10, r11, r12 = box[n, 9], box[n, 10], box[n, 11]
        r20, r21, r22 = box[n, 12], box[n, 13], box[n, 14]
        ex, ey, ez = box[n, 15] + cap, box[n, 16] + cap, box[n, 17] + cap
        i0 = max(_lo_index((cx - ex - ox) * inv, nx), b0)
        i1 = min(_hi_index((cx + ex - ox) * inv, nx), b1)
        j0, j1 = _lo_index((cy - ey - oy) * inv, ny), _hi_index((cy + ey - oy) * inv, ny)
        k0, k1 = _lo_index((cz - ez - oz) * inv, nz), _hi_index((cz + ez - oz) * inv, nz)
        for i in range(i0, i1 + 1):
            dx = ox + i * h - cx
            for j in range(j0, j1 + 1):
                dy = oy + j * h - cy
                px = r00 * dx + r10 * dy  # q = Rᵀ(p − c), as sd_box sums it: (x + y) + z terms
                py = r01 * dx + r11 * dy
                pz = r02 * dx + r12 * dy
                run = values[i, j, k0:k1 + 1]
                for kk in range(run.shape[0]):
                    dz = oz + (k0 + kk) * h - cz
                    d = col._sd_aabb(px + r20 * dz, py + r21 * dz, pz + r22 * dz, hx, hy, hz)
                    run[kk] = min(run[kk], np.float32(max(d, -cap)))
    if occ.shape[0] == 0:
        return
    gox, goy, goz = gmeta[col.META_ORIGIN], gmeta[col.META_ORIGIN + 1], gmeta[col.META_ORIGIN + 2]
    gh = gmeta[col.META_RES]
    ghh = 0.5 * gh
    gnx, gny, gnz = occ.shape
    cap2 = cap * cap
    for n in range(cells.shape[0]):
        # the cube's centre as collision.grid_sd computes it
        cx = gox + (cells[n, 0] + 0.5) * gh
        cy = goy + (cells[n, 1] + 0.5) * gh
        cz = goz + (cells[n, 2] + 0.5) * gh
        e = ghh + cap
        i0 = max(_lo_index((cx - e - ox) * inv, nx), b0)
        i1 = min(_hi_index((cx + e - ox) * inv, nx), b1)
        j0, j1 = _lo_index((cy - e - oy) * inv, ny), _hi_index((cy + e - oy) * inv, ny)
        for i in range(i0, i1 + 1):
            ax = abs(ox + i * h - cx) - ghh
            gx = max(ax, 0.0)
            if gx > cap:
                continue
            for j in range(j0, j1 + 1):
                ay = abs(oy + j * h - cy) - ghh
                gy = max(ay, 0.0)
                g2 = gx * gx + gy * gy
                if g2 > cap2:
                    continue
                rz = ghh + math.sqrt(cap2 - g2)  # |z − cz| beyond this: sd_cube > cap
                k0 = _lo_index((cz - rz - oz) * inv, nz)
                k1 = _hi_index((cz + rz - oz) * inv, nz)
                mxy = max(ax, ay)
                run = values[i, j, k0:k1 + 1]
                for kk in range(run.shape[0]):
                    az = abs(oz + (k0 + kk) * h - cz) - ghh
                    gz = max(az, 0.0)
                    d = math.sqrt(g2 + gz * gz) + min(max(mxy, az), 0.0)
                    run[kk] = min(run[kk], np.float32(max(d, -cap)))
    # samples inside an occupied cell: that cell's (negative) depth
    ginv = 1.0 / gh
    i0 = max(_lo_index((gox - ox) * inv, nx), b0)
    i1 = min(_hi_index((gox + gnx * gh - ox) * inv, nx), b1)
    j0, j1 = _lo_index((goy - oy) * inv, ny), _hi_index((goy + gny * gh - oy) * inv, ny)
    k0, k1 = _lo_index((goz - oz) * inv, nz), _hi_index((goz + gnz * gh - oz) * inv, nz)
    for i in range(i0, i1 + 1):
        x = ox + i * h
        ci = int(math.floor((x - gox) * ginv))
        if ci < 0 or ci >= gnx:
            continue
        for j in range(j0, j1 + 1):
            y = oy + j * h
            cj = int(math.floor((y - goy) * ginv))
            if cj < 0 or cj >= gny:
                continue
            for k in range(k0, k1 + 1):
                z = oz + k * h
                ck = int(math.floor((z - goz) * ginv))
                if ck < 0 or ck >= gnz or occ[ci, cj, ck] == 0:
                    continue
                _put(values, i, j, k, col._sd_aabb(x - (gox + (ci + 0.5) * gh), y - (goy + (cj + 0.5) * gh),
                                                   z - (goz + (ck + 0.5) * gh), ghh, ghh, ghh), cap)


@njit(cache=True, nogil=True)
def _coarse_min(values, coarse, I0, I1, J0, J1, K0, K1):
    """coarse[I, J, K] = min of values over samples COARSE·I … COARSE·(I + 1) (ends included, so
    every corner of every fine cell of the block is in), for blocks I0 ≤ I ≤ I1 etc."""
    nx, ny, nz = values.shape
    for I in range(I0, I1 + 1):
        for J in range(J0, J1 + 1):
            for K in range(K0, K1 + 1):
                m = np.float32(np.inf)
                for i in range(COARSE * I, min(COARSE * (I + 1), nx - 1) + 1):
                    for j in range(COARSE * J, min(COARSE * (J + 1), ny - 1) + 1):
                        for k in range(COARSE * K, min(COARSE * (K + 1), nz - 1) + 1):
                            m = min(m, values[i, j, k])
                coarse[I, J, K] = m


def _coarse_of(values: np.ndarray) -> np.ndarray:
    """The block minima F[2] of a values array."""
    shape = tuple(max(1, -(-(n - 1) // COARSE)) for n in values.shape)
    coarse = np.empty(shape, dtype=np.float32)
    _coarse_min(values, coarse, 0, shape[0] - 1, 0, shape[1] - 1, 0, shape[2] - 1)
    return coarse


@njit(cache=True, nogil=True)
def _add_cubes(values, ox, oy, oz, h, cap, anchor_x, anchor_y, anchor_z, c, cubes):
    """Lower the samples within cap of each cube m of `cubes` (m, 3) — the cube
    anchor + c·[m, m + 1] per axis — to min(old, max(sd_cube, −cap)). Serial, releases the GIL."""
    nx, ny, nz = values.shape
    inv = 1.0 / h
    hh = 0.5 * c
    e = hh + cap
    cap2 = cap * cap
    for n in range(cubes.shape[0]):
        cx = anchor_x + (cubes[n, 0] + 0.5) * c
        cy = anchor_y + (cubes[n, 1] + 0.5) * c
        cz = anchor_z + (cubes[n, 2] + 0.5) * c
        i0, i1 = _lo_index((cx - e - ox) * inv, nx), _hi_index((cx + e - ox) * inv, nx)
        j0, j1 = _lo_index((cy - e - oy) * inv, ny), _hi_index((cy + e - oy) * inv, ny)
        for i in range(i0, i1 + 1):
            dx = abs(ox + i * h - cx) - hh
            gx = max(dx, 0.0)
            if gx > cap:
                continue
            for j in range(j0, j1 + 1):
                dy = abs(oy + j * h - cy) - hh
                gy = max(dy, 0.0)
                g2 = gx * gx + gy * gy
                if g2 > cap2:
                    continue
                rz = hh + math.sqrt(cap2 - g2)  # |z − cz| beyond this: sd_cube > cap
                k0 = _lo_index((cz - rz - oz) * inv, nz)
                k1 = _hi_index((cz + rz - oz) * inv, nz)
                mxy = max(dx, dy)
                run = values[i, j, k0:k1 + 1]  # a contiguous run: the loop below vectorises
                z0 = oz + k0 * h - cz
                for kk in range(run.shape[0]):
                    # col._sd_aabb(x − cx, y − cy, z − cz, hh, hh, hh), its x, y parts hoisted
                    dz = abs(z0 + kk * h) - hh
                    gz = max(dz, 0.0)
                    d = math.sqrt(g2 + gz * gz) + min(max(mxy, dz), 0.0)
                    run[kk] = min(run[kk], np.float32(max(d, -cap)))


# ---------------------------------------------------------------- host side
def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool) and type(value).__name__ != "bool_"


def _packed_field(fmeta: np.ndarray, values: np.ndarray, coarse: np.ndarray | None = None):
    """Read-only views of the three arrays (the owner keeps the writeable handles)."""
    if coarse is None:
        coarse = _coarse_of(values)
    a, b, c = fmeta.view(), values.view(), coarse.view()
    for x in (a, b, c):
        x.setflags(write=False)
    return a, b, c


def _fmeta(origin, h: float, radius: float, cap: float) -> np.ndarray:
    fm = np.zeros(FM_SIZE)
    fm[FM_ORIGIN:FM_ORIGIN + 3] = origin
    fm[FM_RES] = h
    fm[FM_INV] = 1.0 / h
    fm[FM_RADIUS] = radius
    fm[FM_CAP] = cap
    fm[FM_ERR] = HALF_SQRT3 * h + cap * ROUNDING
    return fm


def empty_field(vehicle_radius: float = 0.0, cap: float = 2.0, resolution: float = 0.1):
    """The packed field of a scene without obstacles: a (2, 2, 2) grid of cap at origin 0,
    so every query returns cap (minus r); the same array types as `DistanceField.packed`."""
    r = finite("vehicle_radius", vehicle_radius, lo=0.0, unit="[m]")
    cap = finite("cap", cap, lo=0.0, strict=True, unit="[m]")
    h = finite("resolution", resolution, lo=0.0, strict=True, unit="[m]")
    return _packed_field(_fmeta(np.zeros(3), h, r, cap), np.full((2, 2, 2), cap, dtype=np.float32),
                         np.full((1, 1, 1), cap, dtype=np.float32))


def _boundary_cells(occ: np.ndarray) -> np.ndarray:
    """(m, 3) int64 indices of the occupied cells with a free (or out-of-grid) face neighbour."""
    p = np.pad(occ, 1)
    inner = occ.copy()
    for ax in range(3):
        for d in (-1, 1):
            inner &= np.roll(p, d, axis=ax)[1:-1, 1:-1, 1:-1]
    return np.ascontiguousarray(np.argwhere(occ & ~inner), dtype=np.int64)


class DistanceField:
    """The signed-distance field of a scene's static obstacles (layout and guarantees: module doc).

    Attributes (read-only): `packed` F = (fmeta, values, coarse) for the kernels, `resolution` h [m],
    `shape` (nx, ny, nz), `origin` (sample 0) [m], `radius` r [m], `cap` [m], `error` err [m],
    `build_seconds` (wall time of the construction), `revision` (number of updates applied),
    `outside_cubes` (cubes added outside the region the guarantee covers, see `add_points`).
    """

    __slots__ = ("_fmeta", "_values", "_coarse", "_packed", "_build_seconds", "_lock", "_executor", "_marks", "_revision",
                 "_outside")

    def __init__(self, fmeta: np.ndarray, values: np.ndarray, build_seconds: float = 0.0, *,
                 copy: bool = True) -> None:
        """Wraps a packed field's two arrays (copied unless copy=False; prefer `from_scene`)."""
        fm = np.ascontiguousarray(fmeta, dtype=np.float64)
        vals = np.ascontiguousarray(values, dtype=np.float32)
        if copy:
            fm, vals = fm.copy(), vals.copy()
        if fm.shape != (FM_SIZE,) or vals.ndim != 3 or min(vals.shape) < 2:
            raise ValueError(f"fmeta, values: shapes {fm.shape}, {vals.shape}: must be ({FM_SIZE},) and "
                             "(nx, ny, nz) with every n >= 2")
        if not fm.flags.writeable or not vals.flags.writeable:
            fm, vals = fm.copy(), vals.copy()
        self._outside = 0
        self._fmeta = fm
        self._values = vals
        self._coarse = _coarse_of(vals)
        self._packed = _packed_field(fm, vals, self._coarse)
        self._build_seconds = float(build_seconds)
        self._lock = threading.Lock()
        self._executor: ThreadPoolExecutor | None = None
        self._marks: dict[float, set[tuple[int, int, int]]] = {}
        self._revision = 0

    # -- construction -----------------------------------------------------------------
    @classmethod
    def from_scene(cls, scene, resolution: float = 0.1, cap: float = 2.0, max_cells: int = 1 << 24, *,
                   bounds=None) -> "DistanceField":
        """The field of `scene`'s static obstacles (a `quadmppi.world.Scene`; where it has moving
        obstacles, `scene.static()` is used), sampled every `resolution` [m] over scene.bounds()
        (and `bounds` = (lower, upper) corners [m], e.g. the flight volume of a map that will
        grow) grown by cap + r; values clamped to ±cap [m]; at most `max_cells` samples (h is
        coarsened to fit). ValueError naming the argument for a bad value."""
        from .scene import Scene

        if not isinstance(scene, Scene):
            raise ValueError(f"scene = {type(scene).__name__}: must be a quadmppi.world.Scene")
        h = finite("resolution", resolution, lo=0.0, strict=True, unit="[m]")
        cap = finite("cap", cap, lo=0.0, strict=True, unit="[m]")
        if not _is_int(max_cells) or max_cells < 8:
            raise ValueError(f"max_cells = {max_cells!r}: must be an integer >= 8 (samples of the grid)")
        extra = None
        if bounds is not None:
            try:
                lo_b, hi_b = bounds
            except (TypeError, ValueError):
                raise ValueError(f"bounds = {bounds!r}: must be (lower, upper), each [x, y, z] [m]") from None
            from ..validation import vector

            lo_b = np.array(vector("bounds[0]", lo_b, 3, unit="m"))
            hi_b = np.array(vector("bounds[1]", hi_b, 3, unit="m"))
            if not (hi_b >= lo_b).all():
                raise ValueError(f"bounds[1] = {hi_b.tolist()}: must be >= bounds[0] = {lo_b.tolist()} on every axis")
            extra = (lo_b, hi_b)
        static = getattr(scene, "static", None)
        if callable(static):
            scene = static()
        t0 = time.perf_counter()
        r = float(scene.vehicle_radius)
        if scene.is_empty and extra is None:
            fm, vals, _ = empty_field(r, cap, h)
            return cls(fm, vals, time.perf_counter() - t0)  # copies the read-only views
        corners = [] if scene.is_empty else [scene.bounds()]
        if extra is not None:
            corners.append(extra)
        lo = np.min([c[0] for c in corners], axis=0) - (cap + r)
        hi = np.max([c[1] for c in corners], axis=0) + (cap + r)
        span = hi - lo

        def shape_of(step: float) -> np.ndarray:
            return np.maximum(2, np.ceil(span / step - 1e-9).astype(np.int64) + 1)

        n = shape_of(h)
        if int(np.prod(n)) > max_cells:
            h *= (float(np.prod(n)) / max_cells) ** (1.0 / 3.0)
            n = shape_of(h)
            while int(np.prod(n)) > max_cells:
                h *= 1.001
                n = shape_of(h)
        vals = np.full(tuple(int(v) for v in n), cap, dtype=np.float32)
        S = scene.packed()
        meta, sph, cyl, box, occ, _dist = S
        cells = _boundary_cells(occ.astype(bool)) if occ.shape[0] > 0 else np.zeros((0, 3), np.int64)
        _build(vals, float(lo[0]), float(lo[1]), float(lo[2]), h, cap, sph, cyl, box, meta, occ, cells)
        return cls(_fmeta(lo, h, r, cap), vals, time.perf_counter() - t0, copy=False)

    # -- attributes -------------------------------------------------------------------
    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """F = (fmeta, values, coarse): read-only views for the kernels (the values change in place
        under `add_points`)."""
        return self._packed

    @property
    def resolution(self) -> float:
        return float(self._fmeta[FM_RES])

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(v) for v in self._values.shape)  # type: ignore[return-value]

    @property
    def origin(self) -> np.ndarray:
        return self._packed[0][FM_ORIGIN:FM_ORIGIN + 3]

    @property
    def upper(self) -> np.ndarray:
        """The far corner of the box, origin + h·(shape − 1) [m]."""
        return self.origin + self.resolution * (np.array(self.shape) - 1)

    @property
    def radius(self) -> float:
        return float(self._fmeta[FM_RADIUS])

    @property
    def cap(self) -> float:
        return float(self._fmeta[FM_CAP])

    @property
    def error(self) -> float:
        return float(self._fmeta[FM_ERR])

    @property
    def build_seconds(self) -> float:
        return self._build_seconds

    @property
    def revision(self) -> int:
        return self._revision

    @property
    def outside_cubes(self) -> int:
        """Marked cubes not inside the box shrunk by cap: queries outside the box (which
        return cap) do not see them, so the guarantee does not cover them (rebuild with a
        larger `bounds`)."""
        return self._outside

    def __setattr__(self, name: str, value) -> None:
        if name in DistanceField.__slots__ and not hasattr(self, name):
            object.__setattr__(self, name, value)
        elif name in ("_revision", "_executor", "_outside"):
            object.__setattr__(self, name, value)
        else:
            raise AttributeError(f"DistanceField.{name} is read-only")

    def __repr__(self) -> str:
        return (f"DistanceField(shape={self.shape}, resolution={self.resolution:g}, cap={self.cap:g}, "
                f"radius={self.radius:g}, origin={self.origin.tolist()}, revision={self._revision})")

    # -- host queries -----------------------------------------------------------------
    def sd(self, points) -> np.ndarray:
        """field_sd at each point (..., 3) [m]."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 0 or p.shape[-1] != 3:
            raise ValueError(f"points: shape {p.shape}: must be (..., 3) positions [m]")
        flat = np.ascontiguousarray(p.reshape(-1, 3))
        out = np.empty(flat.shape[0])
        field_sd_batch(self._packed, flat, out)
        return out.reshape(p.shape[:-1])

    def clearance(self, points) -> np.ndarray:
        """field_clearance at each point (..., 3) [m]."""
        return self.sd(points) - self.radius

    # -- incremental updates ----------------------------------------------------------
    def _cube(self, cube) -> float:
        return self.resolution if cube is None else finite("cube", cube, lo=0.0, strict=True, unit="[m]")

    def cube_lattice(self, cube: float | None = None) -> tuple[np.ndarray, float]:
        """(anchor, c): cube m of edge c spans anchor + c·[m, m + 1] per axis (anchor = origin − c/2)."""
        c = self._cube(cube)
        return self.origin - 0.5 * c, c

    def occupied_cubes(self, cube: float | None = None) -> np.ndarray:
        """(m, 3) int64 indices of the cubes of edge `cube` marked by `add_points` (sorted)."""
        c = self._cube(cube)
        with self._lock:
            marks = sorted(self._marks.get(c, ()))
        return np.array(marks, dtype=np.int64).reshape(-1, 3)

    @staticmethod
    def _points(points) -> np.ndarray:
        p = np.array(points, dtype=np.float64, copy=True)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points: shape {p.shape}: must be (n, 3) positions [m]")
        return p

    def add_points(self, points, cube: float | None = None) -> int:
        """Mark the cubes of edge `cube` [m] (default: the resolution) holding each point (n, 3)
        [m] as occupied and lower the values within cap of each newly marked cube (module doc).
        Non-finite points (and any beyond 1e12 m) are dropped. Returns the number of new cubes."""
        c = self._cube(cube)
        p = self._points(points)
        p = p[(np.abs(p) < 1e12).all(axis=1)]  # finite, and cube indices fit int64
        anchor, _ = self.cube_lattice(c)
        idx = np.unique(np.floor((p - anchor) / c).astype(np.int64), axis=0)
        with self._lock:
            marks = self._marks.setdefault(c, set())
            new = [t for t in map(tuple, idx.tolist()) if t not in marks]
            if not new:
                return 0
            cubes = np.array(sorted(new), dtype=np.int64).reshape(-1, 3)
            lower = anchor + c * cubes
            inner_lo, inner_hi = self.origin + self.cap, self.upper - self.cap
            self._outside += int(np.count_nonzero(((lower < inner_lo) | (lower + c > inner_hi)).any(axis=1)))
            o = self.origin
            # (a cube out of reach of the box costs the kernel a few comparisons)
            _add_cubes(self._values, float(o[0]), float(o[1]), float(o[2]), self.resolution, self.cap,
                       float(anchor[0]), float(anchor[1]), float(anchor[2]), c, cubes)
            # then the block minima over the samples that may have changed (the fine values
            # first: a query in between sees the old blocks, i.e. the field before the update)
            h, n = self.resolution, np.array(self.shape)
            i0 = np.clip(np.floor((lower.min(axis=0) - self.cap - o) / h).astype(np.int64) - 1, 0, n - 1)
            i1 = np.clip(np.ceil((lower.max(axis=0) + c + self.cap - o) / h).astype(np.int64) + 1, 0, n - 1)
            b0 = np.minimum(i0 // COARSE, np.array(self._coarse.shape) - 1)
            b1 = np.minimum(i1 // COARSE, np.array(self._coarse.shape) - 1)
            _coarse_min(self._values, self._coarse, int(b0[0]), int(b1[0]), int(b0[1]), int(b1[1]), int(b0[2]),
                        int(b1[2]))
            marks.update(new)
            self._revision += 1
        return len(new)

    def add_points_async(self, points, cube: float | None = None) -> Future:
        """`add_points` on one background worker thread: a Future of its result. The arguments
        are checked and the points copied now; the kernel releases the GIL, so the caller runs
        on meanwhile. Updates run in the order submitted."""
        p = self._points(points)
        self._cube(cube)
        with self._lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="distance-field")
            ex = self._executor
        return ex.submit(self.add_points, p, cube)

    def close(self) -> None:
        """Stop the background worker (after the pending updates)."""
        ex = self._executor
        if ex is not None:
            ex.shutdown(wait=True)
            self._executor = None
