"""Cost terms of the rollouts (eqs. 16–21) as scalar functions shared by every kernel.

The packed cost vector `C` (see `pack_cost`) holds the weights; slots are `C_*`. `C`, and
the reference row `r` and input base `b`, may be arrays or tuples: the CPU kernel passes
tuples (values in registers, which lets LLVM vectorise across rollouts), CUDA arrays.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model.dynamics import ONE, TWO
from ..world.collision import META_RADIUS, clearance, obstacle_count, segment_in_collision
from ..world.field import FM_ERR, FM_RADIUS, field_sd_clamped, field_sd_nearest, field_segment_sampled, sample_spacing
from ..world.moving import chord_clearance, chord_hit

C_P, C_V, C_Q, C_W = 0, 1, 2, 3
C_R = 4  # 4 entries, diag R
C_RD = 8  # 4 entries, diag R_Δ
C_METRIC = 12  # 0: eq. 21, 1: eq. 19
C_OBS = 13
C_CLEAR = 14  # weight of the graded clearance term
C_MARGIN = 15  # margin of the graded clearance term [m]
C_EXACT = 16  # 1: exact primitives for the rollouts' obstacle checks, 0: the distance field
C_SPACING = 17  # spacing of the point tests along a step the field's end balls leave uncovered [m]; 0: field default
C_BROAD = 18  # 1: the CPU kernel's broad phase of the obstacle terms (kernels.rollout_costs); 0: lane by lane
C_SIZE = 19

_jit = njit(cache=True, inline="always")


@_jit
def quat_distance(qw, qx, qy, qz, rw, rx, ry, rz, metric):
    """d_q of eq. 21 (metric 0): 1 − ⟨q, r⟩², or eq. 19 (metric 1): θ = acos(2⟨q, r⟩² − 1).

    Both are zero for r = ±q; eq. 21 is largest (1) at a 180° rotation.
    """
    d = qw * rw + qx * rx + qy * ry + qz * rz
    d2 = d * d
    if metric == 0:
        return ONE - d2
    c = TWO * d2 - ONE
    c = -ONE if c < -ONE else (ONE if c > ONE else c)
    return math.acos(c)


@_jit
def tracking_cost(C, x, r):
    """ρ_ref of eq. 18 between the state tuple x and the reference state r (13 entries)."""
    return tracking_cost_metric(C, x, r, int(C[C_METRIC]))


@_jit
def tracking_cost_metric(C, x, r, metric):
    """`tracking_cost` with the quaternion metric given (0: eq. 21, 1: eq. 19). The CPU kernel
    passes it as a constant, so that its lane loop holds no acos where eq. 21 is used."""
    ex = x[0] - r[0]
    ey = x[1] - r[1]
    ez = x[2] - r[2]
    vx = x[7] - r[7]
    vy = x[8] - r[8]
    vz = x[9] - r[9]
    wx = x[10] - r[10]
    wy = x[11] - r[11]
    wz = x[12] - r[12]
    dq = quat_distance(x[3], x[4], x[5], x[6], r[3], r[4], r[5], r[6], metric)
    return (
        C[C_P] * (ex * ex + ey * ey + ez * ez)
        + C[C_V] * (vx * vx + vy * vy + vz * vz)
        + C[C_W] * (wx * wx + wy * wy + wz * wz)
        + C[C_Q] * dq * dq
    )


@_jit
def input_cost(C, u0, u1, u2, u3, b, p0, p1, p2, p3):
    """Eq. 16 terms of one step: ‖u − b‖²_R + ‖u − u_prev‖²_RΔ (b = 0 is the paper's form)."""
    e0 = u0 - b[0]
    e1 = u1 - b[1]
    e2 = u2 - b[2]
    e3 = u3 - b[3]
    d0 = u0 - p0
    d1 = u1 - p1
    d2 = u2 - p2
    d3 = u3 - p3
    return (
        C[C_R] * e0 * e0 + C[C_R + 1] * e1 * e1 + C[C_R + 2] * e2 * e2 + C[C_R + 3] * e3 * e3
        + C[C_RD] * d0 * d0 + C[C_RD + 1] * d1 * d1 + C[C_RD + 2] * d2 * d2 + C[C_RD + 3] * d3 * d3
    )


@_jit
def has_obstacles(S, Q):
    """Whether the packed static scene S or the moving obstacles' chord table Q
    (`world.moving.moving_chords`) hold anything to check."""
    return obstacle_count(S) > 0 or Q.shape[1] > 0


@_jit
def end_clearance(C, S, F, x, y, z):
    """The distance field's clearance at a rollout position, which `obstacle_cost` takes for
    the end of each step (and carries to the next as its start); +inf when the exact
    primitives are used or there is no static obstacle.

    One read of the nearest sample (`field_sd_nearest`, within err of the truth like the
    interpolant); where that is below the graded cost's margin m + 2·err, the trilinear
    interpolant instead, so that the graded term is the smooth function of the position that
    the interpolant gives (beyond m + 2·err the nearest sample proves the true clearance ≥
    m + err and the interpolant ≥ m: the graded term is 0 either way). Both values are within
    err of the truth, so every collision verdict keeps its guarantee. The CPU kernel computes
    the same in two loops over a block of lanes (a read for all, the refinement for the few
    near an obstacle)."""
    if C[C_EXACT] != 0.0 or obstacle_count(S) == 0:
        return math.inf
    fm = F[0]
    e = field_sd_nearest(F, x, y, z) - fm[FM_RADIUS]
    if C[C_CLEAR] > 0.0 and C[C_MARGIN] > 0.0 and e < C[C_MARGIN] + 2.0 * fm[FM_ERR]:
        e = field_sd_clamped(F, x, y, z) - fm[FM_RADIUS]
    return e


@_jit
def field_step_clearance(F, spacing, ax, ay, az, bx, by, bz, ca, cb):
    """The least clearance the distance field F finds along the motion a → b of a rollout
    step, given ca and cb, the field's clearances at a and b (`end_clearance`; the caller
    carries each step's cb to the next as ca).

    The balls of radius ca − err and cb − err about the ends are clear of obstacles ((*) of
    `world.field`); when ca + cb − 2·err ≥ ‖b − a‖ they cover the motion and cb is the answer
    (no further read). Otherwise the interior points `spacing` apart are read too
    (`field_segment_sampled`: nearest samples, a fixed count) and the least value returned.
    A result ≤ 0 is a collision ("touches an obstacle"); a result > 0 means that every point
    tested is clear to within err and, with spacing = `field.sample_spacing(F, r_real)`,
    that the chord keeps a ball of radius r_real clear. A motion that touches an obstacle
    returns ≤ 0 however fast: a rollout cannot tunnel through a thin wall."""
    err = F[0][FM_ERR]
    dx, dy, dz = bx - ax, by - ay, bz - az
    L = math.sqrt(dx * dx + dy * dy + dz * dz)
    c = cb
    if not (ca + cb - 2.0 * err >= L):  # the end balls leave a gap (or L is not finite)
        cm = field_segment_sampled(F, ax, ay, az, bx, by, bz, spacing)
        c = cm if cm < c else c
    return c


# Not inlined (one compiled body, a short compile): the exact primitives (the fallback of
# collision_check="exact"); the distance field's path and the moving obstacles' stay inline in
# the lane loop, where a call that passes arrays costs ~150 ns in reference counting.
@njit(cache=True)
def exact_step(S, graded, ax, ay, az, bx, by, bz):
    """(hit, c) of the motion a → b against the exact primitives of S: the segment test of
    `collision.segment_in_collision`, and (when `graded`) the clearance at b."""
    hit = segment_in_collision(S, ax, ay, az, bx, by, bz)
    c = clearance(S, bx, by, bz) if graded else math.inf
    return hit, c


@_jit
def moving_step(Q, j, r, graded, ax, ay, az, bx, by, bz):
    """(hit, c) of the motion a → b of step j against the moving obstacles' chords Q
    (`world.moving.moving_chords`): their predicted positions over [t + j dt, t + (j+1) dt]."""
    hit = chord_hit(Q, j, r, ax, ay, az, bx, by, bz)
    c = chord_clearance(Q, j, r, bx, by, bz) if graded else math.inf
    return hit, c


@_jit
def obstacle_cost(C, S, F, Q, j, ax, ay, az, bx, by, bz, ca, cb):
    """The obstacle terms of rollout step j, the motion a → b:

        c_obs · 1[the motion touches an obstacle]  +  c_clear (1 − max(c, −m)/m)²  if c < m,

    the indicator of eq. 22 on the whole segment, and a graded clearance term inside a margin m
    (Nav2's "critical cost" idea: of two collision-free rollouts the one farther from the
    obstacles costs less, which the indicator alone cannot tell apart); c is the least
    clearance found along the motion.

    With the distance field F (`world.field`, the default): `field_step_clearance`, ca and cb
    being the field's clearances at a and b, its point tests C[C_SPACING] apart (0: the
    field's own tolerance, `sample_spacing(F, −1)`); "touches" means c ≤ 0. The controller
    sets the spacing for the real vehicle radius, and its obstacle margin exceeds the field's
    error err, so a motion the field passes keeps the real vehicle clear of the obstacles.
    With the exact primitives of S (C[C_EXACT] = 1): `exact_step`. Moving
    obstacles are tested at their predicted positions over the step: `moving_step` on the
    chords of their motion in Q (made once an iteration). The vehicle radius (grown by the
    controller's margin) is S's."""
    return obstacle_terms(C, S, F, Q, j, True, ax, ay, az, bx, by, bz, ca, cb)


@_jit
def obstacle_terms(C, S, F, Q, j, static, ax, ay, az, bx, by, bz, ca, cb):
    """`obstacle_cost`, the static obstacles tested only when `static`. The CPU kernel's broad
    phase leaves them out (and passes Q with only the moving obstacles near a block of
    rollouts) where it has proved that they add nothing: no hit and a clearance beyond the
    margin."""
    w = C[C_CLEAR]
    m = C[C_MARGIN]
    graded = w > 0.0 and m > 0.0
    hit = False
    c = math.inf
    if static and obstacle_count(S) > 0:
        if C[C_EXACT] != 0.0:
            hit, c = exact_step(S, graded, ax, ay, az, bx, by, bz)
        else:
            sp = C[C_SPACING] if C[C_SPACING] > 0.0 else sample_spacing(F, -1.0)
            c = field_step_clearance(F, sp, ax, ay, az, bx, by, bz, ca, cb)
            hit = not (c > 0.0)
    if Q.shape[1] > 0:
        hm, cm = moving_step(Q, j, S[0][META_RADIUS], graded, ax, ay, az, bx, by, bz)
        hit = hit or hm
        c = cm if cm < c else c
    return obstacle_sum(C, hit, c)


@_jit
def obstacle_sum(C, hit, c):
    """c_obs · 1[hit] + c_clear (1 − max(c, −m)/m)² if c < m: the terms of `obstacle_cost` from
    its verdict and least clearance c.

    The graded term goes on rising inside the (inflated) obstacle, down to a depth of m (at most
    4 c_clear per step), rather than stopping at c = 0. A step with c ≤ 0 has hit = True, so this
    changes only colliding rollouts, whose weight e^(−c_obs/λ) is 0 (at λ = 100) while some
    rollout is free: there the weights are the same. Where every rollout collides (the plant
    has drifted into the rollouts' obstacle margin, which happens at a window taken at 12 m/s)
    it tells the rollouts apart by how deep they are in, so the update steers back out instead
    of choosing among equally costly collisions on tracking alone (`line_walls`: a graze of a
    window's corner)."""
    w = C[C_CLEAR]
    m = C[C_MARGIN]
    s = C[C_OBS] if hit else 0.0
    if w > 0.0 and m > 0.0 and c < m:
        e = 1.0 - (c if c > -m else -m) / m
        s += w * e * e
    return s


def pack_cost(cfg) -> np.ndarray:
    """The cost weights of an `MPPIConfig` as the packed vector C."""
    c = np.zeros(C_SIZE)
    c[C_P], c[C_V], c[C_Q], c[C_W] = cfg.c_p, cfg.c_v, cfg.c_q, cfg.c_w
    c[C_R : C_R + 4] = cfg.R
    c[C_RD : C_RD + 4] = cfg.R_delta
    c[C_METRIC] = 0.0 if cfg.quat_metric == "approx" else 1.0
    c[C_OBS] = cfg.c_obs
    c[C_CLEAR] = cfg.c_clear
    c[C_MARGIN] = cfg.clearance_margin
    c[C_EXACT] = 1.0 if cfg.collision_check == "exact" else 0.0
    c[C_BROAD] = 1.0  # the same costs either way (tests/test_moving.py): 0 is the reference path
    return c
