"""Moving obstacles: their packed arrays and scalar Numba queries at a time t.

A moving obstacle is a sphere or a vertical cylinder whose position is its `centre` plus
an offset o(t) given by its motion (`scene.VelocityMotion`, `PathMotion`, `SinusoidMotion`,
`PendulumMotion`; the TOML form is in docs/scenes.md). `scene.packed()` holds only the
static obstacles; `scene.moving_packed()` returns `Mp = (M, K)`, two read-only float64
arrays:

    M (nm, 20)  one row per moving obstacle: the moving spheres in file order, then the
                moving cylinders in file order
        0  kind           0 sphere, 1 vertical cylinder
        1  radius         R [m]
        2  half-height    h [m] (cylinder: (z_max − z_min)/2; sphere: 0)
        3–5 centre        c0 [m] (cylinder: axis x, y and the mid-height (z_min + z_max)/2)
        6  motion type    0 velocity, 1 path, 2 sinusoid, 3 pendulum
        7  accel bound    A ≥ sup ‖o''(t)‖ [m/s²] (0 for velocity and path)
        8  span           D ≥ ‖o(t) − o(t')‖ for all t, t' [m] (inf for velocity and path)
        9–19 parameters   (unused columns are 0)
           velocity  vx, vy, vz                                      [m/s]
           path      knot offset j0 and count n into K, repeat (0 loop, 1 reverse, 2 hold),
                     T = times[-1]                                   [s]
           sinusoid  ax, ay, az [m], ωx, ωy, ωz = 2π f [rad/s], φx, φy, φz [rad]
           pendulum  pivot x, y, z [m], L [m], θ0 [rad], ω = 2π/T [rad/s], α [rad], φ [rad],
                     q0 x, y, z [m] (the bob at t = 0)
    K (nk, 4)   the knots of every path motion, [t, dx, dy, dz], rows j0 … j0 + n − 1 of a path

with shapes (0, 20) and (0, 4) when there are none, so one compiled kernel serves every
scene. The position at time t is c0 + o(t):

    velocity  o = v t
    path      o = the piecewise-linear interpolation of the knots at the local time u:
              loop u = t mod T; reverse u = the triangle wave of period 2T (0 → T → 0);
              hold u = clamp(t, 0, T) (so before 0 it is at points[0], after T at points[-1])
    sinusoid  o_i = a_i sin(ω_i t + φ_i)
    pendulum  o = q(t) − q0, q(t) = pivot + L (sin θ cos α, sin θ sin α, −cos θ),
              θ = θ0 sin(ω t + φ)

A cylinder stays vertical: o's x, y move its axis, o's z moves z_min and z_max.

Segment test (`moving_segment_hit`). Over one step [t0, t1] the vehicle moves straight
p0 → p1 (uniformly in time) and each obstacle is replaced by the chord of its motion,
c(t0) → c(t1), uniformly in time; the pair is then tested exactly in relative coordinates:
a sphere by the closest approach of the relative motion; a cylinder by intersecting the
s-interval where the horizontal relative distance is ≤ R + r (a quadratic in s) with the
s-interval where the relative height is within h + r (linear in s). The latter treats the
inflated cylinder as a cylinder of radius R + r and half-height h + r, i.e. with square
instead of rounded rims: conservative by at most (√2 − 1) r at the rim. The chord misses
the true motion by at most A Δt²/8 (and never by more than the span D), Δt = t1 − t0, the
bound of linear interpolation for a curve with ‖o''‖ ≤ A; each obstacle is grown by that
much, so the test never misses a contact of the true motion. A path motion is exact
between knots, so for it the step is split at every knot time it spans (the vehicle's
straight motion split with it; more than MAX_PATH_PIECES pieces count as a hit) and only
1 nm of growth covers rounding at the knots. Velocity motions are exact. Non-finite input
counts as a hit.

Point queries (`moving_clearance`, `moving_point_hit`) are exact at time t: for a sphere
‖p − c(t)‖ − R, for a cylinder its signed distance (as in `collision.sd_cylinder`), minus r.

CUDA: the functions use only scalar maths, loops and indexing of numeric arrays; pass M
and K as separate device arrays and rebuild `Mp = (M, K)` in the kernel.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .collision import sd_rect2

# columns of M
M_KIND, M_RADIUS, M_HALF, M_CENTRE, M_TYPE, M_ACCEL, M_SPAN, M_PARAM = 0, 1, 2, 3, 6, 7, 8, 9
MOVING_COLS = 20
KNOT_COLS = 4
KIND_SPHERE, KIND_CYLINDER = 0, 1
VELOCITY, PATH, SINUSOID, PENDULUM = 0, 1, 2, 3
LOOP, REVERSE, HOLD = 0, 1, 2
MAX_PATH_PIECES = 4096  # a step spanning more knot times than this counts as a hit

_jit = njit(cache=True, inline="always")


def empty_moving() -> tuple[np.ndarray, np.ndarray]:
    """The packed moving obstacles of a scene without any: read-only (0, 20) and (0, 4) arrays."""
    out = (np.zeros((0, MOVING_COLS)), np.zeros((0, KNOT_COLS)))
    for a in out:
        a.setflags(write=False)
    return out


# ---------------------------------------------------------------- motion
@_jit
def _path_local(M, i, t):
    """Local time u ∈ [0, T] of path row i at time t."""
    mode = M[i, M_PARAM + 2]
    T = M[i, M_PARAM + 3]
    if mode == LOOP:
        u = t - T * math.floor(t / T)
    elif mode == REVERSE:
        w = t - 2.0 * T * math.floor(t / (2.0 * T))
        u = w if w <= T else 2.0 * T - w
    else:
        u = t if t > 0.0 else 0.0
    return 0.0 if u < 0.0 else (T if u > T else u)


@_jit
def _path_offset(M, K, i, t):
    """Piecewise-linear offset of path row i at time t."""
    j0 = int(M[i, M_PARAM])
    n = int(M[i, M_PARAM + 1])
    u = _path_local(M, i, t)
    lo = 0
    hi = n - 1
    while hi - lo > 1:  # K[j0 + lo, 0] <= u <= K[j0 + hi, 0]
        mid = (lo + hi) // 2
        if K[j0 + mid, 0] <= u:
            lo = mid
        else:
            hi = mid
    ta = K[j0 + lo, 0]
    tb = K[j0 + hi, 0]
    s = (u - ta) / (tb - ta)
    s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
    a = j0 + lo
    b = j0 + hi
    return (K[a, 1] + s * (K[b, 1] - K[a, 1]), K[a, 2] + s * (K[b, 2] - K[a, 2]),
            K[a, 3] + s * (K[b, 3] - K[a, 3]))


@_jit
def _next_break(M, K, i, tau):
    """The first knot time of path row i strictly after tau (inf if none)."""
    j0 = int(M[i, M_PARAM])
    n = int(M[i, M_PARAM + 1])
    mode = M[i, M_PARAM + 2]
    T = M[i, M_PARAM + 3]
    if mode == HOLD:
        if tau < 0.0:
            return 0.0
        for j in range(n):
            if K[j0 + j, 0] > tau:
                return K[j0 + j, 0]
        return math.inf
    if mode == LOOP:
        base = T * math.floor(tau / T)
        u = tau - base
        for j in range(1, n):
            if K[j0 + j, 0] > u:
                return base + K[j0 + j, 0]
        return base + T + K[j0 + 1, 0]
    base = 2.0 * T * math.floor(tau / (2.0 * T))
    w = tau - base
    if w < T:
        for j in range(1, n):
            if K[j0 + j, 0] > w:
                return base + K[j0 + j, 0]
    for j in range(n - 2, -1, -1):  # the way back: breaks at 2T − times[j]
        b = 2.0 * T - K[j0 + j, 0]
        if b > w:
            return base + b
    return base + 2.0 * T + K[j0 + 1, 0]


@_jit
def moving_offset(Mp, i, t):
    """The offset o(t) (ox, oy, oz) [m] of moving obstacle i."""
    M, K = Mp
    typ = M[i, M_TYPE]
    P = M_PARAM
    if typ == VELOCITY:
        return M[i, P] * t, M[i, P + 1] * t, M[i, P + 2] * t
    if typ == PATH:
        return _path_offset(M, K, i, t)
    if typ == SINUSOID:
        return (M[i, P] * math.sin(M[i, P + 3] * t + M[i, P + 6]),
                M[i, P + 1] * math.sin(M[i, P + 4] * t + M[i, P + 7]),
                M[i, P + 2] * math.sin(M[i, P + 5] * t + M[i, P + 8]))
    # pendulum
    L = M[i, P + 3]
    th = M[i, P + 4] * math.sin(M[i, P + 5] * t + M[i, P + 7])
    al = M[i, P + 6]
    st = math.sin(th)
    return (M[i, P] + L * st * math.cos(al) - M[i, P + 8], M[i, P + 1] + L * st * math.sin(al) - M[i, P + 9],
            M[i, P + 2] - L * math.cos(th) - M[i, P + 10])


@_jit
def moving_count(Mp):
    """Number of moving obstacles."""
    return Mp[0].shape[0]


@_jit
def moving_centre(Mp, i, t):
    """Centre (x, y, z) [m] of moving obstacle i at time t (cylinder: axis x, y and mid-height)."""
    M = Mp[0]
    ox, oy, oz = moving_offset(Mp, i, t)
    return M[i, M_CENTRE] + ox, M[i, M_CENTRE + 1] + oy, M[i, M_CENTRE + 2] + oz


@_jit
def shape_sd(kind, radius, half, dx, dy, dz):
    """Signed distance of the point at offset (dx, dy, dz) from an obstacle's centre: a sphere
    (kind KIND_SPHERE) of `radius`, else a vertical cylinder of `radius` and half-height `half`
    (`collision.sd_rect2` of its radial and axial excesses). The one copy of these expressions
    for the simulator's truth, the chord clearance and the CPU kernel's term-by-term loop."""
    if kind == KIND_SPHERE:
        return math.sqrt(dx * dx + dy * dy + dz * dz) - radius
    return sd_rect2(math.sqrt(dx * dx + dy * dy) - radius, abs(dz) - half)


@_jit
def _sd(M, i, cx, cy, cz, x, y, z):
    """Signed distance of p to obstacle row i placed at centre c."""
    return shape_sd(M[i, M_KIND], M[i, M_RADIUS], M[i, M_HALF], x - cx, y - cy, z - cz)


@_jit
def moving_clearance(Mp, r, t, x, y, z):
    """min over moving obstacles of sd(p, at time t) − r [m], exact; +inf if there are none,
    NaN for non-finite input."""
    M = Mp[0]
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(t) and math.isfinite(r)):
        return math.nan
    best = math.inf
    for i in range(M.shape[0]):
        cx, cy, cz = moving_centre(Mp, i, t)
        d = _sd(M, i, cx, cy, cz, x, y, z)
        best = d if d < best else best
    return best - r


@_jit
def moving_point_hit(Mp, r, t, x, y, z):
    """True iff the vehicle ball (radius r) at p touches a moving obstacle at time t;
    non-finite input counts as a hit."""
    M = Mp[0]
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(t) and math.isfinite(r)):
        return True
    for i in range(M.shape[0]):
        cx, cy, cz = moving_centre(Mp, i, t)
        if _sd(M, i, cx, cy, cz, x, y, z) <= r:
            return True
    return False


@_jit
def _pair_hit(M, i, rho, ax, ay, az, bx, by, bz):
    """Relative motion a → b (vehicle minus obstacle centre, s ∈ [0, 1]) against row i grown
    by rho (= r + chord error): exact closest approach for a sphere; for a cylinder the
    horizontal quadratic interval intersected with the vertical linear one."""
    return pair_hit(M[i, M_KIND], M[i, M_RADIUS], M[i, M_HALF], rho, ax, ay, az, bx, by, bz)


@_jit
def pair_hit(kind, radius, half, rho, ax, ay, az, bx, by, bz):
    """`_pair_hit` for an obstacle given by its kind, radius and half-height."""
    wx = bx - ax
    wy = by - ay
    wz = bz - az
    R = radius + rho
    if kind == KIND_SPHERE:
        w2 = wx * wx + wy * wy + wz * wz
        s = 0.0
        if w2 > 0.0:
            s = -(ax * wx + ay * wy + az * wz) / w2
            s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
        ex = ax + s * wx
        ey = ay + s * wy
        ez = az + s * wz
        return ex * ex + ey * ey + ez * ez <= R * R
    # vertical: |az + s wz| <= h + rho
    H = half + rho
    s0 = 0.0
    s1 = 1.0
    if wz == 0.0:
        if abs(az) > H:
            return False
    else:
        u0 = (-H - az) / wz
        u1 = (H - az) / wz
        if u0 > u1:
            u0, u1 = u1, u0
        s0 = u0 if u0 > s0 else s0
        s1 = u1 if u1 < s1 else s1
        if s0 > s1:
            return False
    # horizontal: qa s² + 2 qb s + qc <= 0
    qa = wx * wx + wy * wy
    qb = ax * wx + ay * wy
    qc = ax * ax + ay * ay - R * R
    if qa == 0.0:
        return qc <= 0.0
    disc = qb * qb - qa * qc
    if disc < 0.0:
        return False
    sq = math.sqrt(disc)
    h0 = (-qb - sq) / qa
    h1 = (-qb + sq) / qa
    return (h0 if h0 > s0 else s0) <= (h1 if h1 < s1 else s1)


@_jit
def _piece_hit(Mp, i, r, grow, ta, tb, t0, t1, x0, y0, z0, x1, y1, z1):
    """Row i over the sub-step [ta, tb] of the vehicle's step [t0, t1] (chord motions)."""
    M = Mp[0]
    span = t1 - t0
    sa = (ta - t0) / span if span > 0.0 else 0.0
    sb = (tb - t0) / span if span > 0.0 else 0.0
    ca = moving_centre(Mp, i, ta)
    cb = moving_centre(Mp, i, tb)
    ax = x0 + sa * (x1 - x0) - ca[0]
    ay = y0 + sa * (y1 - y0) - ca[1]
    az = z0 + sa * (z1 - z0) - ca[2]
    bx = x0 + sb * (x1 - x0) - cb[0]
    by = y0 + sb * (y1 - y0) - cb[1]
    bz = z0 + sb * (z1 - z0) - cb[2]
    return _pair_hit(M, i, r + grow, ax, ay, az, bx, by, bz)


@_jit
def moving_segment_hit(Mp, r, t0, t1, x0, y0, z0, x1, y1, z1):
    """True iff the vehicle ball (radius r) moving straight p0 → p1 over [t0, t1] may touch a
    moving obstacle: conservative, never a miss of the true motion (see the module doc).
    t1 < t0 is the same step backwards; non-finite input counts as a hit."""
    M, K = Mp
    if not (math.isfinite(t0) and math.isfinite(t1) and math.isfinite(r) and math.isfinite(x0)
            and math.isfinite(y0) and math.isfinite(z0) and math.isfinite(x1) and math.isfinite(y1)
            and math.isfinite(z1)):
        return True
    if t1 < t0:
        t0, t1 = t1, t0
        x0, x1 = x1, x0
        y0, y1 = y1, y0
        z0, z1 = z1, z0
    dt = t1 - t0
    for i in range(M.shape[0]):
        if M[i, M_TYPE] == PATH:
            ta = t0
            pieces = 0
            while True:
                tb = _next_break(M, K, i, ta)
                if not tb > ta:  # rounding: step past it
                    tb = ta + 1e-12 * (1.0 + abs(ta))
                if tb > t1:
                    tb = t1
                if _piece_hit(Mp, i, r, 1e-9, ta, tb, t0, t1, x0, y0, z0, x1, y1, z1):
                    return True
                if tb >= t1:
                    break
                ta = tb
                pieces += 1
                if pieces > MAX_PATH_PIECES:
                    return True
        else:
            grow = M[i, M_ACCEL] * dt * dt / 8.0
            span = M[i, M_SPAN]
            grow = span if span < grow else grow
            if _piece_hit(Mp, i, r, grow, t0, t1, t0, t1, x0, y0, z0, x1, y1, z1):
                return True
    return False


# ---------------------------------------------------------------- the horizon's chords
QCOLS = 10  # columns of a chord table: kind, R, h, growth, c(t_j) xyz, c(t_j+1) xyz
Q_KIND, Q_RADIUS, Q_HALF, Q_GROW, Q_C0, Q_C1 = 0, 1, 2, 3, 4, 7


@njit(cache=True)
def moving_chords(Mp, t0, dt, N, out):
    """The chord table of a rollout horizon, out (N, nm, QCOLS): for step j (over [t0 + j dt,
    t0 + (j + 1) dt]) and moving obstacle i, its kind, radius, half-height, the growth that
    keeps the chord conservative, and its centres at the step's two ends. The growth is the
    bound of `moving_segment_hit` (A Δt²/8, at most the span) for smooth motions and, for a
    path, the largest distance between the path and its chord at the path's knots inside the
    step (a piecewise-linear curve is farthest from a chord at a knot). Computed once an
    iteration on the host, so that each rollout step's test (`chord_hit`) is a closest approach
    without a trigonometric call or a knot search."""
    M, K = Mp
    for i in range(M.shape[0]):
        for j in range(N):
            ta = t0 + j * dt
            tb = ta + dt
            ca = moving_centre(Mp, i, ta)
            cb = moving_centre(Mp, i, tb)
            if M[i, M_TYPE] == PATH:
                grow = 1e-9
                tau = ta
                pieces = 0
                while pieces < MAX_PATH_PIECES:
                    tk = _next_break(M, K, i, tau)
                    if not tk > tau:
                        tk = tau + 1e-12 * (1.0 + abs(tau))
                    if tk >= tb:
                        break
                    s = (tk - ta) / dt
                    ck = moving_centre(Mp, i, tk)
                    ex = ck[0] - (ca[0] + s * (cb[0] - ca[0]))
                    ey = ck[1] - (ca[1] + s * (cb[1] - ca[1]))
                    ez = ck[2] - (ca[2] + s * (cb[2] - ca[2]))
                    d = math.sqrt(ex * ex + ey * ey + ez * ez)
                    grow = d if d > grow else grow
                    tau = tk
                    pieces += 1
                if pieces >= MAX_PATH_PIECES:
                    grow = math.inf
            else:
                grow = M[i, M_ACCEL] * dt * dt / 8.0
                span = M[i, M_SPAN]
                grow = span if span < grow else grow
            out[j, i, Q_KIND] = M[i, M_KIND]
            out[j, i, Q_RADIUS] = M[i, M_RADIUS]
            out[j, i, Q_HALF] = M[i, M_HALF]
            out[j, i, Q_GROW] = grow
            out[j, i, Q_C0], out[j, i, Q_C0 + 1], out[j, i, Q_C0 + 2] = ca[0], ca[1], ca[2]
            out[j, i, Q_C1], out[j, i, Q_C1 + 1], out[j, i, Q_C1 + 2] = cb[0], cb[1], cb[2]


def empty_chords() -> np.ndarray:
    """The chord table of a scene without moving obstacles: shape (1, 0, QCOLS)."""
    return np.zeros((1, 0, QCOLS))


@_jit
def chord_hit(Q, j, r, x0, y0, z0, x1, y1, z1):
    """`moving_segment_hit` for rollout step j from the chord table Q (`moving_chords`): the
    vehicle ball (radius r) moving p0 → p1 over the step against every obstacle's chord, grown
    by its growth. Non-finite input counts as a hit."""
    if not (math.isfinite(x0) and math.isfinite(y0) and math.isfinite(z0) and math.isfinite(x1)
            and math.isfinite(y1) and math.isfinite(z1)):
        return True
    for i in range(Q.shape[1]):
        if pair_hit(Q[j, i, Q_KIND], Q[j, i, Q_RADIUS], Q[j, i, Q_HALF], r + Q[j, i, Q_GROW],
                    x0 - Q[j, i, Q_C0], y0 - Q[j, i, Q_C0 + 1], z0 - Q[j, i, Q_C0 + 2],
                    x1 - Q[j, i, Q_C1], y1 - Q[j, i, Q_C1 + 1], z1 - Q[j, i, Q_C1 + 2]):
            return True
    return False


@_jit
def chord_apart(Q, j, i, d, lx, ly, lz, hx, hy, hz):
    """Whether obstacle i's chord of step j (centres c(t_j), c(t_j+1) of Q) lies, along some
    axis, more than e + g + d from the box [l, h] (e: its extent on that axis, radius or
    half-height; g: its growth). Then, for every motion inside the box and d ≥ r, `chord_hit`
    finds no hit with the vehicle radius r, and `chord_clearance` at any point of the box is
    more than d − r (both are bounded below by one axis's separation). The CPU kernel's
    broad phase: it skips an obstacle for a whole block of rollouts at once."""
    g = Q[j, i, Q_GROW]
    ez = Q[j, i, Q_RADIUS] if Q[j, i, Q_KIND] == KIND_SPHERE else Q[j, i, Q_HALF]
    exy = Q[j, i, Q_RADIUS] + g + d
    ez = ez + g + d
    a, b = Q[j, i, Q_C0], Q[j, i, Q_C1]
    if (a if a < b else b) - hx > exy or lx - (a if a > b else b) > exy:
        return True
    a, b = Q[j, i, Q_C0 + 1], Q[j, i, Q_C1 + 1]
    if (a if a < b else b) - hy > exy or ly - (a if a > b else b) > exy:
        return True
    a, b = Q[j, i, Q_C0 + 2], Q[j, i, Q_C1 + 2]
    return (a if a < b else b) - hz > ez or lz - (a if a > b else b) > ez


@_jit
def chord_clearance(Q, j, r, x, y, z):
    """The clearance of p from the moving obstacles at the end of rollout step j (exact there):
    min over i of sd(p, obstacle i at its end centre) − r; +inf without moving obstacles."""
    best = math.inf
    for i in range(Q.shape[1]):
        d = shape_sd(Q[j, i, Q_KIND], Q[j, i, Q_RADIUS], Q[j, i, Q_HALF], x - Q[j, i, Q_C1], y - Q[j, i, Q_C1 + 1],
                     z - Q[j, i, Q_C1 + 2])
        best = d if d < best else best
    return best - r


# ---------------------------------------------------------------- host batches
@njit(cache=True)
def centres_batch(Mp, t, out):
    """out[i] = moving_centre(Mp, i, t) for every moving obstacle."""
    for i in range(Mp[0].shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = moving_centre(Mp, i, t)


@njit(cache=True)
def clearance_batch(Mp, r, pts, ts, out):
    """out[i] = moving_clearance(Mp, r, ts[i], *pts[i])."""
    for i in range(pts.shape[0]):
        out[i] = moving_clearance(Mp, r, ts[i], pts[i, 0], pts[i, 1], pts[i, 2])


@njit(cache=True)
def collides_batch(Mp, r, pts, ts, out):
    """out[i] = moving_point_hit(Mp, r, ts[i], *pts[i])."""
    for i in range(pts.shape[0]):
        out[i] = moving_point_hit(Mp, r, ts[i], pts[i, 0], pts[i, 1], pts[i, 2])


@njit(cache=True)
def segment_batch(Mp, r, t0, t1, p0, p1, out):
    """out[i] = moving_segment_hit(Mp, r, t0[i], t1[i], *p0[i], *p1[i])."""
    for i in range(p0.shape[0]):
        out[i] = moving_segment_hit(Mp, r, t0[i], t1[i], p0[i, 0], p0[i, 1], p0[i, 2], p1[i, 0], p1[i, 1], p1[i, 2])
