"""The CPU rollout kernel: K rollouts of eqs. 2, 6, 8–15 and their costs (eqs. 16–18), in
one Numba function parallel over rollouts, plus the weighted update of eqs. 4–5."""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numba.core.compiler import Compiler
from numba.np.unsafe.ndarray import to_fixed_tuple

from ..model.dynamics import P_SIZE, ZERO, clip, feasible_input, rk4_step
from ..world.collision import META_RADIUS, obstacle_count
from ..world.field import (FM_ERR, FM_RADIUS, field_box_bound, field_sd_clamped, field_sd_nearest,
                           field_segment_sampled, sample_spacing)
from ..world.moving import Q_C0, Q_C1, Q_GROW, Q_HALF, Q_KIND, Q_RADIUS, QCOLS, chord_apart, pair_hit, shape_sd
from .guides import rollout_shift
from .cost import (C_BROAD, C_CLEAR, C_EXACT, C_MARGIN, C_METRIC, C_SIZE, C_SPACING, end_clearance, has_obstacles,
                   input_cost, obstacle_cost, obstacle_sum, obstacle_terms, tracking_cost, tracking_cost_metric)
from .noise import normals4

# LLVM may fuse multiply-adds, reassociate and use fast reciprocals/approximations in the
# rollouts, but not assume "no NaN / no inf": the finiteness guard on the cost must stay.
# tests/test_cuda_sim.py bounds the effect against exact IEEE arithmetic (the CUDA simulator runs
# the same rollout body interpreted).
FAST = {"contract", "reassoc", "nsz", "arcp", "afn"}
COST_CAP = 1e300  # the cost of a rollout whose cost is not finite

LANES = 64  # rollouts per block of the CPU kernel
R_U, R_PREV, R_COST, R_CLR = 13, 17, 20, 21  # rows of a block: state (13), last input (4), last position (3),
ROWS = 22  # cost, the clearance carried from step to step (cost.obstacle_cost)
# The broad phase of the obstacle terms (a block's step at a time): a bound is trusted only
# beyond the threshold it must prove plus this slack [m] (the float32 kernel rounds the
# clearances it stores), and the field's bound reads at most this many coarse blocks.
CUT_SLACK = 1e-3
CUT_BLOCKS = 64


class NoAliasCompiler(Compiler):
    """Numba's pipeline with the function's pointer arguments declared `noalias` to LLVM, as
    Numba's parallel lowering declares those of the function it makes of a parallel loop's body:
    for a function whose callers never pass it arrays that overlap one it writes. Without it the
    lane loops of a non-inlined function may not vectorise: a store to one array might change
    another it reads."""

    def define_pipelines(self):
        self.state.flags.noalias = True
        return super().define_pipelines()


@njit(cache=True, inline="always")
def component_of(bounds, k):
    """The sampling component c of rollout k: bounds[c] <= k < bounds[c + 1] (see `rollout_costs`)."""
    c = 0
    while c + 2 < bounds.shape[0] and k >= bounds[c + 1]:
        c += 1
    return c


@njit(cache=True, inline="always")
def rollout_one(P, C, S, F, Q, Z, x0, means, bounds, base, u_prev, ref, std, lo, hi, dt, key, k, noise, costs, maha):
    """Rollout k of `rollout_costs`: writes noise[k], costs[k] and maha[k] (doc there).

    The one body of every rollout kernel: the CPU kernel runs the same scalar functions in its
    lane loop, the CUDA kernel (`quadmppi.mppi.cuda`) calls this from its thread k, so both run
    the same maths. It uses only scalars, tuples and numeric array indexing, and so compiles
    unchanged as CUDA device code (Numba-CUDA compiles a called njit function for the device).
    """
    N = means.shape[1]
    G1 = means.shape[0]
    c = component_of(bounds, k)
    z = 0.0 if k == bounds[c] else 1.0  # the first rollout of each component: its mean itself
    x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6], x0[7], x0[8], x0[9], x0[10], x0[11], x0[12])
    p0, p1, p2, p3 = u_prev[0], u_prev[1], u_prev[2], u_prev[3]
    s = 0.0
    ca = end_clearance(C, S, F, x[0], x[1], x[2])
    for g in range(G1):
        maha[k, g] = 0.0
    for j in range(N):
        n0, n1, n2, n3 = normals4(Z, key, k, j, N)
        u0 = clip(means[c, j, 0] + std[0] * n0 * z, lo[0], hi[0])
        u1 = clip(means[c, j, 1] + std[1] * n1 * z, lo[1], hi[1])
        u2 = clip(means[c, j, 2] + std[2] * n2 * z, lo[2], hi[2])
        u3 = clip(means[c, j, 3] + std[3] * n3 * z, lo[3], hi[3])
        noise[k, j, 0] = u0 - means[0, j, 0]
        noise[k, j, 1] = u1 - means[0, j, 1]
        noise[k, j, 2] = u2 - means[0, j, 2]
        noise[k, j, 3] = u3 - means[0, j, 3]
        if G1 > 1:
            for g in range(G1):
                maha[k, g] += mahalanobis4(u0, u1, u2, u3, means[g, j, 0], means[g, j, 1], means[g, j, 2],
                                           means[g, j, 3], std)
        fe = feasible_input(P, x[10], x[11], x[12], u0, u1, u2, u3, dt)
        px, py, pz = x[0], x[1], x[2]
        x = rk4_step(P, x, fe[0], fe[1], fe[2], fe[3], dt)
        if has_obstacles(S, Q):
            cb = end_clearance(C, S, F, x[0], x[1], x[2])
            s += obstacle_cost(C, S, F, Q, j, px, py, pz, x[0], x[1], x[2], ca, cb)
            ca = cb
        s += tracking_cost(C, x, ref[j + 1]) + input_cost(C, u0, u1, u2, u3, base[j], p0, p1, p2, p3)
        p0, p1, p2, p3 = u0, u1, u2, u3
    costs[k] = s if math.isfinite(s) else COST_CAP


# Not inlined (one compiled body per precision, a shorter compile of the kernel): the general
# path of the kernel's obstacle terms, called once per block and step where it is needed.
@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy")
def obstacle_lanes(C, S, F, Qa, na, static, W, E, n):
    """W[R_COST, i] += `cost.obstacle_terms` of lane i's step (from W[R_PREV] to W[0:3], the
    field's clearances W[R_CLR] and E at its ends) against the static obstacles when `static`
    and the first na chords of Qa, for the lanes i < n: lane by lane, for every case."""
    Qj = Qa[:, :na]
    for i in range(n):
        W[R_COST, i] += obstacle_terms(C, S, F, Qj, 0, static, W[R_PREV, i], W[R_PREV + 1, i], W[R_PREV + 2, i],
                                       W[0, i], W[1, i], W[2, i], W[R_CLR, i], E[i])


# Not inlined either: the moving obstacles' terms, called only for a block's step that some
# obstacle's chord comes near (the broad phase), so its call costs little.
@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy")
def moving_lanes(Qa, na, r_body, graded, W, G, H, M, n):
    """`cost.moving_step` for the lanes i < n of a block, term by term: H[i] |= the hit of lane
    i's step against the first na chords of Qa (`world.moving.chord_hit`), and with `graded`
    G[i] = min(G[i], their clearance at its end (`chord_clearance`)); M is scratch."""
    for i in range(n):
        M[i] = math.inf
    for q in range(na):  # `world.moving.chord_hit` and `chord_clearance`, obstacle by obstacle
        kind, rad, half = Qa[0, q, Q_KIND], Qa[0, q, Q_RADIUS], Qa[0, q, Q_HALF]
        rho = r_body + Qa[0, q, Q_GROW]
        a0, a1, a2 = Qa[0, q, Q_C0], Qa[0, q, Q_C0 + 1], Qa[0, q, Q_C0 + 2]
        b0, b1, b2 = Qa[0, q, Q_C1], Qa[0, q, Q_C1 + 1], Qa[0, q, Q_C1 + 2]
        for i in range(n):
            H[i] = H[i] or pair_hit(kind, rad, half, rho, W[R_PREV, i] - a0, W[R_PREV + 1, i] - a1,
                                    W[R_PREV + 2, i] - a2, W[0, i] - b0, W[1, i] - b1, W[2, i] - b2)
        if graded:
            for i in range(n):
                d = shape_sd(kind, rad, half, W[0, i] - b0, W[1, i] - b1, W[2, i] - b2)
                M[i] = d if d < M[i] else M[i]
    if graded:
        for i in range(n):
            cm = M[i] - r_body
            G[i] = cm if cm < G[i] else G[i]


@njit(cache=True, inline="always")
def lane_step(P, C, W, D, i, j, m, o, sd, lo, hi, b, r, dt, metric):
    """Step j of lane i in `rollout_costs`'s lane loop (the state in W[:, i], the noise in D[j, :, i]):
    u = clip(m + σ n, lo, hi), D ← u − o (the nominal), made feasible (eqs. 8–15), one RK4 step,
    and the tracking (eq. 18, quaternion metric `metric`) and input costs added to W[R_COST, i]."""
    u0 = clip(m[0] + sd[0] * D[j, 0, i], lo[0], hi[0])
    u1 = clip(m[1] + sd[1] * D[j, 1, i], lo[1], hi[1])
    u2 = clip(m[2] + sd[2] * D[j, 2, i], lo[2], hi[2])
    u3 = clip(m[3] + sd[3] * D[j, 3, i], lo[3], hi[3])
    D[j, 0, i] = u0 - o[0]
    D[j, 1, i] = u1 - o[1]
    D[j, 2, i] = u2 - o[2]
    D[j, 3, i] = u3 - o[3]
    x = (W[0, i], W[1, i], W[2, i], W[3, i], W[4, i], W[5, i], W[6, i], W[7, i], W[8, i], W[9, i],
         W[10, i], W[11, i], W[12, i])
    W[R_PREV, i], W[R_PREV + 1, i], W[R_PREV + 2, i] = x[0], x[1], x[2]
    fe = feasible_input(P, x[10], x[11], x[12], u0, u1, u2, u3, dt)
    y = rk4_step(P, x, fe[0], fe[1], fe[2], fe[3], dt)
    W[R_COST, i] += tracking_cost_metric(C, y, r, metric) + input_cost(
        C, u0, u1, u2, u3, b, W[R_U, i], W[R_U + 1, i], W[R_U + 2, i], W[R_U + 3, i])
    W[0, i], W[1, i], W[2, i], W[3, i], W[4, i], W[5, i], W[6, i] = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
    W[7, i], W[8, i], W[9, i], W[10, i], W[11, i], W[12, i] = y[7], y[8], y[9], y[10], y[11], y[12]
    W[R_U, i], W[R_U + 1, i], W[R_U + 2, i], W[R_U + 3, i] = u0, u1, u2, u3


@njit(cache=True, inline="always")
def mahalanobis4(u0, u1, u2, u3, m0, m1, m2, m3, std):
    """‖u − m‖² in units of σ: Σ_i ((u_i − m_i)/σ_i)² (terms with σ_i = 0 left out)."""
    s = 0.0
    if std[0] > 0.0:
        s += ((u0 - m0) / std[0]) ** 2
    if std[1] > 0.0:
        s += ((u1 - m1) / std[1]) ** 2
    if std[2] > 0.0:
        s += ((u2 - m2) / std[2]) ** 2
    if std[3] > 0.0:
        s += ((u3 - m3) / std[3]) ** 2
    return s


# Not inlined by Numba: the obstacle terms of a block's rollouts, the kernel's branchiest part.
# Inlined in the parallel loop's body, Numba's parfor passes and the gufunc's second typing ran
# over it in each precision: 45 % of the kernel's cold compile (float64 189 -> 105 s, float32
# 185 -> 111 s), for code that an obstacle-free flight never runs. It runs once per block, after
# the block's steps, on the positions they recorded; LLVM inlines it (forceinline: LLVM's part
# of the compile is small). Called once per block and step, as a function of its own, Numba's
# reference counts on its array arguments cost 7-24 % of a scene's kernel (each an atomic
# operation on an array that both threads share), hence _nrt=False: it allocates nothing, the
# kernel passes its scratch. Replayed on recorded flights, 0.98-1.04x the inlined code on the
# static scenes, 1.04-1.07x on the moving ones (docs/decisions.md, "Test run").
@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", pipeline_class=NoAliasCompiler, _nrt=False,
      forceinline=True)
def obstacle_block(C, S, F, Q, X, W, Qa, E, G, H, M, U, n, consts):
    """Eq. 22 and the graded term of `cost.obstacle_cost` on the motions of a block's lanes
    i < n (`rollout_costs`, doc there), step by step from X[j] to X[j + 1] (X: (N + 1, 3,
    lanes), the lanes' positions at steps 0…N): the broad phase, the field at the steps' ends,
    the terms added to W[R_COST] (W's rows R_PREV and 0:3 receive each step's two ends, R_CLR
    the clearance carried). consts holds the kernel's scalars (`rollout_costs`)."""
    use_field, refine, broad, r_field, near, cut_static, cut_moving, r_body, err, spacing, c0 = consts
    nm = Q.shape[1]
    for i in range(n):
        W[R_CLR, i] = c0
    cut_prev = False  # the last step's field reads were left out: W[R_CLR] is stale
    for j in range(X.shape[0] - 1):
        for i in range(n):
            W[R_PREV, i], W[R_PREV + 1, i], W[R_PREV + 2, i] = X[j, 0, i], X[j, 1, i], X[j, 2, i]
            W[0, i], W[1, i], W[2, i] = X[j + 1, 0, i], X[j + 1, 1, i], X[j + 1, 2, i]
        # the box of the block's motions over this step; fin is NaN if a lane is not finite
        lx = ly = lz = math.inf
        hx = hy = hz = -math.inf
        fin = ZERO
        for i in range(n):
            a, b = W[R_PREV, i], W[0, i]
            lx, hx = min(lx, a, b), max(hx, a, b)
            a, b = W[R_PREV + 1, i], W[1, i]
            ly, hy = min(ly, a, b), max(hy, a, b)
            a, b = W[R_PREV + 2, i], W[2, i]
            lz, hz = min(lz, a, b), max(hz, a, b)
            fin += (W[0, i] - W[0, i]) + (W[1, i] - W[1, i]) + (W[2, i] - W[2, i]) + (
                W[R_PREV, i] - W[R_PREV, i]) + (W[R_PREV + 1, i] - W[R_PREV + 1, i]) + (
                W[R_PREV + 2, i] - W[R_PREV + 2, i])
        boxed = fin == 0.0 and broad
        cut = use_field and boxed and (
            field_box_bound(F, lx, ly, lz, hx, hy, hz, CUT_BLOCKS) - r_field > cut_static)
        na = 0
        for q in range(nm):
            if not (boxed and chord_apart(Q, j, q, cut_moving, lx, ly, lz, hx, hy, hz)):
                for col in range(QCOLS):
                    Qa[0, na, col] = Q[j, q, col]
                na += 1
        static = obstacle_count(S) > 0 and not cut
        if use_field and not cut:  # the field at the steps' ends: `cost.end_clearance`, in a branch-free
            if cut_prev:  # loop for every lane, then refined for the few near an obstacle
                for i in range(n):  # (a cut step's reads were beyond the refinement's reach)
                    W[R_CLR, i] = field_sd_nearest(F, W[R_PREV, i], W[R_PREV + 1, i],
                                                   W[R_PREV + 2, i]) - r_field
            for i in range(n):
                E[i] = field_sd_nearest(F, W[0, i], W[1, i], W[2, i]) - r_field
            if refine:
                for i in range(n):
                    if E[i] < near:
                        E[i] = field_sd_clamped(F, W[0, i], W[1, i], W[2, i]) - r_field
        elif not use_field:
            for i in range(n):
                E[i] = math.inf
        if (static or na > 0) and not (boxed and (use_field or obstacle_count(S) == 0)):
            obstacle_lanes(C, S, F, Qa, np.int64(na), static, W, E, n)  # exact primitives, non-finite lanes
        elif static or na > 0:
            # `cost.obstacle_terms` on the field and the moving chords, term by term over the
            # lanes (the same expressions): loops that vectorise, and the point tests of
            # `cost.field_step_clearance` only for the lanes whose end balls leave a gap
            for i in range(n):
                G[i] = math.inf
                H[i] = False
            if static:
                nu = 0
                for i in range(n):
                    dx, dy, dz = W[0, i] - W[R_PREV, i], W[1, i] - W[R_PREV + 1, i], W[2, i] - W[R_PREV + 2, i]
                    L = math.sqrt(dx * dx + dy * dy + dz * dz)
                    G[i] = E[i]
                    U[nu] = i
                    nu += 0 if W[R_CLR, i] + E[i] - 2.0 * err >= L else 1
                for q in range(nu):
                    i = U[q]
                    cm = field_segment_sampled(F, W[R_PREV, i], W[R_PREV + 1, i], W[R_PREV + 2, i],
                                               W[0, i], W[1, i], W[2, i], spacing)
                    G[i] = cm if cm < G[i] else G[i]
                for i in range(n):
                    H[i] = not (G[i] > 0.0)
            if na > 0:
                moving_lanes(Qa, np.int64(na), r_body, refine, W, G, H, M, n)
            for i in range(n):
                W[R_COST, i] += obstacle_sum(C, H[i], G[i])
        if not cut:
            for i in range(n):
                W[R_CLR, i] = E[i]
        cut_prev = cut


# The body of `rollout_costs`'s parallel loop, one block of rollouts, in a function of its own.
# Written in the loop, Numba's parfor passes and the gufunc's second typing ran over all of it in
# each precision; as a call they see one statement (the float32 kernel's cold compile 93 -> 64 s,
# docs/decisions.md, "Test run"). As `obstacle_block`: LLVM inlines it (forceinline), so the
# machine code is the same loops, and no reference counting (_nrt=False): it allocates nothing,
# the parallel loop passes its scratch.
@njit(cache=True, nogil=True, fastmath=FAST, error_model="numpy", pipeline_class=NoAliasCompiler, _nrt=False,
      forceinline=True)
def block_rollouts(Pt, Ct, sd, lo4, hi4, consts, C, S, F, Q, Z, x0, means, bounds, base, u_prev, ref, std, dt,
                   key, noise, costs, maha, lam, la, part, W, D, X, M, Qa, E, G, H, U, c, k0, n, metric, obstacles,
                   fused, keep, blk):
    """Block blk of `rollout_costs` (doc there): its rollouts k0 … k0 + n − 1 of component c."""
    N = means.shape[1]
    G1 = means.shape[0]
    for i in range(LANES):
        for r in range(13):
            W[r, i] = x0[r]
        W[R_U, i], W[R_U + 1, i], W[R_U + 2, i], W[R_U + 3, i] = u_prev[0], u_prev[1], u_prev[2], u_prev[3]
        W[R_COST, i] = 0.0
    if obstacles:
        for i in range(LANES):
            X[0, 0, i], X[0, 1, i], X[0, 2, i] = x0[0], x0[1], x0[2]
    # The noise first, in a plain loop: its integer hashing and table reads keep LLVM
    # from vectorising whatever loop they are in.
    for i in range(n):
        k = k0 + i
        for j in range(N):
            n0, n1, n2, n3 = normals4(Z, key, k, j, N)
            D[j, 0, i], D[j, 1, i], D[j, 2, i], D[j, 3, i] = n0, n1, n2, n3
    i0 = bounds[c] - k0  # the component's first rollout is its mean itself: no noise
    if 0 <= i0 < n:
        for j in range(N):
            D[j, 0, i0], D[j, 1, i0], D[j, 2, i0], D[j, 3, i0] = ZERO, ZERO, ZERO, ZERO
    for j in range(N):
        mj = (means[c, j, 0], means[c, j, 1], means[c, j, 2], means[c, j, 3])
        oj = (means[0, j, 0], means[0, j, 1], means[0, j, 2], means[0, j, 3])
        bj = (base[j, 0], base[j, 1], base[j, 2], base[j, 3])
        rj = to_fixed_tuple(ref[j + 1], 13)
        # the metric as a constant in each loop: a branch on it inside one loop kept eq. 19's
        # acos in the vectorised loop (called on every lane, then discarded: 20 % at K = 8192)
        if metric == 0:
            for i in range(n):
                lane_step(Pt, Ct, W, D, i, j, mj, oj, sd, lo4, hi4, bj, rj, dt, 0)
        else:
            for i in range(n):
                lane_step(Pt, Ct, W, D, i, j, mj, oj, sd, lo4, hi4, bj, rj, dt, 1)
        if obstacles:
            for i in range(n):
                X[j + 1, 0, i], X[j + 1, 1, i], X[j + 1, 2, i] = W[0, i], W[1, i], W[2, i]
    if obstacles:  # eq. 22 and the graded term on every step's motion (branchy: out of the lane loop)
        obstacle_block(C, S, F, Q, X, W, Qa, E, G, H, M, U, n, consts)  # (n: int64 already)
    if G1 > 1:  # ‖u − means[g]‖²_Σ⁻¹ from the stored u − nominal: u − means[g] = D − (means[g] − means[0])
        A = M  # one component's sums, contiguous over lanes (vectorised); M is scratch here
        for g in range(G1):
            A[:] = 0.0
            for j in range(N):
                for m in range(4):
                    if std[m] > 0.0:
                        d = means[g, j, m] - means[0, j, m]
                        r = 1.0 / std[m]
                        for i in range(LANES):
                            e = (D[j, m, i] - d) * r
                            A[i] += e * e
            for i in range(n):
                maha[k0 + i, g] = A[i]
    for i in range(n):
        k = k0 + i
        if keep:
            for j in range(N):
                noise[k, j, 0], noise[k, j, 1] = D[j, 0, i], D[j, 1, i]
                noise[k, j, 2], noise[k, j, 3] = D[j, 2, i], D[j, 3, i]
        cst = W[R_COST, i]
        costs[k] = cst if math.isfinite(cst) else COST_CAP
    if fused:
        block_share(costs, maha, la, lam, D, k0, n, M, U, part[blk])


@njit(cache=True, parallel=True, nogil=True, fastmath=FAST, error_model="numpy")
def rollout_costs(P, C, S, F, Q, Z, x0, means, bounds, base, u_prev, ref, std, lo, hi, dt, key, noise, costs, maha,
                  lam, la, delta):
    """Roll out K perturbed input sequences from x0 and write their costs; with λ = lam > 0,
    also the update of eqs. 4–5 into delta (N, 4), returning the effective sample size.

    The K rollouts are drawn from G+1 components (the mixture of `guides`): rollouts
    bounds[c] ≤ k < bounds[c+1] sample around means[c] (N, 4), means[0] being the nominal:
    u_j^k = clip(means[c, j] + σ ⊙ n_j^k, lo, hi) with n from the counter-based generator, and
    the first rollout of each component is its mean itself. `noise[k, j]` receives u_j^k −
    u_j^nom (relative to the nominal, as eq. 5 needs), unless noise is empty (0, N, 4): storing
    it takes 7 % of the kernel at K = 8192, and it is a pure function of the inputs and the
    key, so whoever needs it later draws it again (`MPPIController.last_noise`); with G ≥ 1, maha[k, c] receives
    ‖u^k − means[c]‖²_Σ⁻¹ over the horizon (`guides.mixture_shift` turns it into the
    importance correction). Each step makes u feasible (eqs. 8–15), advances one RK4 step of
    eq. 6 and adds ρ_ref(x_{j+1}, ref_{j+1}) + ‖u_j − base_j‖²_R +
    ‖u_j − u_{j−1}‖²_RΔ and the obstacle terms of `cost.obstacle_cost` on the motion
    x_j → x_{j+1} (eq. 22 on the whole segment, so a fast rollout cannot tunnel through a wall,
    the graded clearance term, and the moving obstacles at their predicted positions: the chord
    table Q of `world.moving.moving_chords` for this horizon). Every step runs
    the same scalar functions as `rollout_one`, the CUDA kernel's thread body;
    tests/test_cuda_sim.py checks that both give the same costs and noise.

    The obstacle terms have a broad phase (C[C_BROAD] = 1): for each block of LANES rollouts
    and step, the box of their motions; the static field is left out of the step where
    `field.field_box_bound` proves every read in the box beyond the graded margin (and the
    refinement's reach), and each moving obstacle where `moving.chord_apart` proves it beyond
    the vehicle radius plus that margin: terms that would be 0 are not computed. The rest runs
    term by term over the lanes. The costs are those of `obstacle_cost` lane by lane (the
    path C[C_BROAD] = 0 takes; tests/test_moving.py).

    Eqs. 4–5 fused (lam > 0): each block also leaves its share of the update while its noise is
    still in cache — with z_k = −S_k/λ − shift_k (shift_k = `guides.rollout_shift` with
    la = log α, or 0 when la is empty) and z_b its largest z, the sums s_b = Σ e^(z_k − z_b),
    q_b = Σ e^(2(z_k − z_b)) and d_b = Σ e^(z_k − z_b) δu^k — and `combine_blocks` joins them in
    block order: delta = Σ_k ω_k δu^k with ω_k = e^(z_k − max z)/η, as `softmin_weights` and
    `weighted_sum` give it (to rounding), the same whatever the thread count. lam = 0 leaves
    delta alone and returns NaN: the caller weights the costs itself (an adaptive λ).
    """
    # Blocks of LANES rollouts of one component, one block per thread task. Within a block the
    # state lives in a (ROWS, LANES) array and the vehicle and cost parameters in tuples, so the
    # loop over lanes — the same scalar model and cost functions as `rollout_one` — has no loads
    # that may alias its stores, and LLVM vectorises it across rollouts (AVX2/AVX-512). It holds
    # no integer arithmetic either: LLVM sizes the vectors by the loop's widest type, and one int64
    # test (the mean's own lane, once in it) made the float32 loop 4 lanes wide on AVX2 instead of 8
    # (the kernel 1.3× slower), so that lane's noise is zeroed before the loop.
    N = means.shape[1]
    G1 = means.shape[0]
    Pt = to_fixed_tuple(P, P_SIZE)
    Ct = to_fixed_tuple(C, C_SIZE)
    sd = (std[0], std[1], std[2], std[3])
    lo4 = (lo[0], lo[1], lo[2], lo[3])
    hi4 = (hi[0], hi[1], hi[2], hi[3])
    metric = int(C[C_METRIC])
    obstacles = has_obstacles(S, Q)
    # `cost.end_clearance`'s test, made once here rather than in every lane's call
    use_field = C[C_EXACT] == 0.0 and obstacle_count(S) > 0
    r_field = F[0][FM_RADIUS]
    refine = C[C_CLEAR] > 0.0 and C[C_MARGIN] > 0.0
    near = C[C_MARGIN] + 2.0 * F[0][FM_ERR]
    # the broad phase: a block's step is left out of the static field's terms when the field's
    # bound over the box of its motions exceeds `cut_static` (no hit, no graded term, no
    # refinement), and a moving obstacle when `chord_apart` holds at `cut_moving`
    cut_static = (near if refine else 0.0) + CUT_SLACK
    cut_moving = S[0][META_RADIUS] + (C[C_MARGIN] if refine else 0.0) + CUT_SLACK
    broad = C[C_BROAD] != 0.0  # 0: every lane's step against everything (the reference path)
    r_body = S[0][META_RADIUS]
    err = F[0][FM_ERR]
    spacing = C[C_SPACING] if C[C_SPACING] > 0.0 else sample_spacing(F, -1.0)  # as `cost.obstacle_terms`
    c0 = end_clearance(C, S, F, x0[0], x0[1], x0[2])  # the field at x0, every lane's first clearance
    consts = (use_field, refine, broad, r_field, near, cut_static, cut_moving, r_body, err, spacing, c0)
    # the blocks of each component: component c has ceil(size_c / LANES) of them (np.empty: with
    # parallel=True Numba makes np.zeros a parallel loop of its own, a second launch of the
    # threads: 2.5 µs a call on the 2-core VM of benchmarks/RESULTS.md)
    first = np.empty(G1 + 1, np.int64)
    first[0] = 0
    for c in range(G1):
        first[c + 1] = first[c] + (bounds[c + 1] - bounds[c] + LANES - 1) // LANES
    fused = lam > 0.0
    keep = noise.shape[0] > 0  # (0, N, 4): the noise is not stored (the fused update has no need of it)
    part = np.empty((first[G1] if fused else 0, 3 + 4 * N))  # the blocks' shares of eqs. 4–5
    for blk in prange(first[G1]):
        c = 0
        while blk >= first[c + 1]:
            c += 1
        k0 = bounds[c] + (blk - first[c]) * LANES
        n = min(LANES, bounds[c + 1] - k0)
        W = np.empty((ROWS, LANES), x0.dtype)  # the kernel's precision: x0's (float64 or float32)
        D = np.empty((N, 4, LANES), x0.dtype)
        X = np.empty((N + 1 if obstacles else 0, 3, LANES), x0.dtype)  # the positions, for `obstacle_block`
        M = np.empty(LANES)  # scratch of `block_share`, `obstacle_block` and the mixture's sums
        Qa = np.empty((1, Q.shape[1], QCOLS))  # `obstacle_block`'s: the moving obstacles near the block at step j
        E = np.empty(LANES, x0.dtype)  # per lane: the field's clearance at the step's end, the least clearance
        G = np.empty(LANES)  # of the step, its verdict, and the lanes whose end balls leave a gap (the fast
        H = np.empty(LANES, np.bool_)  # path of `cost.obstacle_terms`)
        U = np.empty(LANES, np.int64)  # `obstacle_block`'s, then `block_share`'s
        block_rollouts(Pt, Ct, sd, lo4, hi4, consts, C, S, F, Q, Z, x0, means, bounds, base, u_prev, ref, std, dt,
                       key, noise, costs, maha, lam, la, part, W, D, X, M, Qa, E, G, H, U,
                       np.int64(c), np.int64(k0), np.int64(n), np.int64(metric), obstacles, fused, keep, np.int64(blk))
    if not fused:
        return math.nan
    return combine_blocks(part, delta)


EXP_MIN = -708.0  # `exp_parts`' domain ends here: e^x below it (< 3.3e-308) is taken as 0
_LOG2E = 1.4426950408889634
_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10  # ln 2 in two parts (Cody–Waite)


@njit(cache=True, inline="always")
def exp_parts(x):
    """e^x = 2^m · e^r for EXP_MIN < x ≤ 0: (e^r, m), with m = round(x / ln 2) (a float) and
    r = x − m ln 2 (|r| ≤ ln 2 / 2), e^r by its Taylor polynomial to r¹³/13! (truncation < 4e-18
    relative). Branch-free and without a libm call, so that a loop of it vectorises
    (`block_share`; the caller scales by 2^m from its bits, as `math.ldexp`, a call per number,
    would). Within 5e-14 relative of `math.exp` over the domain and 2e-15 for x > −20, with
    the kernels' fast math or without (measured: 2.4e-14 and 8e-16 with it, 2.2e-16 without)."""
    m = np.floor(x * _LOG2E + 0.5)  # (a float: math.floor's int64 would not vectorise on AVX2)
    r = (x - m * _LN2_HI) - m * _LN2_LO
    p = 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    return p * r + 1.0, m


@njit(cache=True, inline="always")
def block_share(costs, maha, la, lam, D, k0, n, Y, B, out):
    """One block's share of eqs. 4–5 (`rollout_costs`): out = (z_b, s_b, q_b, d_b (N·4)) over its
    rollouts k0 … k0 + n − 1, whose noise is D (N, 4, lanes); Y (lanes, float64) and B (lanes,
    int64) are scratch. The weights e^(z_k − z_b) are `exp_parts`' (z_k − z_b < EXP_MIN: 0), in
    loops that vectorise: 64 calls of libm's exp were a third of this share (0.4 of ~1 µs a block)."""
    rl = 1.0 / lam
    if la.shape[0] > 0:
        for i in range(n):
            Y[i] = -costs[k0 + i] * rl - rollout_shift(maha, la, k0 + i)
    else:
        for i in range(n):
            Y[i] = -costs[k0 + i] * rl
    zb = -math.inf
    for i in range(n):
        zb = max(zb, Y[i])
    # a block whose z are all −∞ (a λ so small that −COST_CAP/λ overflows) has no weight: NaN − NaN
    for i in range(n):  # is not > EXP_MIN either
        x = Y[i] - zb
        p, m = exp_parts(x if x > EXP_MIN else EXP_MIN)
        Y[i] = p if x > EXP_MIN else 0.0
        B[i] = (np.int64(np.int32(m)) + 1023) << 52  # the bits of the double 2^m (−1022 ≤ m ≤ 0)
    scale = B.view(np.float64)
    s = q = 0.0
    for i in range(n):
        w = Y[i] * scale[i]
        Y[i] = w
        s += w
        q += w * w
    N = D.shape[0]
    for j in range(N):  # (D is finite: clipped inputs less the finite nominal; no 0·inf to guard)
        for m in range(4):
            a = 0.0
            for i in range(n):
                a += Y[i] * D[j, m, i]
            out[3 + 4 * j + m] = a
    out[0], out[1], out[2] = zb, s, q


@njit(cache=True, inline="always")
def combine_blocks(part, delta):
    """Eqs. 4–5 from the blocks' shares (`block_share`), added in block order: with z = max z_b,
    f_b = e^(z_b − z) and η = Σ f_b s_b, delta = Σ f_b d_b / η; returns the effective sample size
    1/Σω² = η² / Σ f_b² q_b."""
    z = -math.inf
    for b in range(part.shape[0]):
        z = part[b, 0] if part[b, 0] > z else z
    L = part.shape[1] - 3
    out = delta.reshape(L)
    for i in range(L):
        out[i] = 0.0
    eta = q = 0.0
    for b in range(part.shape[0]):
        f = math.exp(part[b, 0] - z) if part[b, 0] > -math.inf else 0.0
        eta += f * part[b, 1]
        q += f * f * part[b, 2]
        for i in range(L):
            out[i] += f * part[b, 3 + i]
    r = 1.0 / eta
    for i in range(L):
        out[i] *= r
    return eta * eta / q


WEIGHT_BLOCK = 1024  # rollouts per partial sum of eq. 4's normalisation (`softmin_weights`)


@njit(cache=True, inline="always")
def _weight_pass(p, costs, shift, lam, weights, arg, b):
    """Pass p of `softmin_weights` over the rollouts of block b, in order of k:
    0: weights[k] = −S_k/λ − shift_k (a non-finite cost as COST_CAP), returns their maximum;
    1: weights[k] = exp(weights[k] − arg) (arg: the maximum), returns their sum;
    2: weights[k] *= arg (arg: 1/η), returns Σ weights[k]²."""
    r = -math.inf if p == 0 else 0.0
    for k in range(b * WEIGHT_BLOCK, min(costs.shape[0], (b + 1) * WEIGHT_BLOCK)):
        if p == 0:
            c = costs[k] if costs[k] < COST_CAP else COST_CAP  # also catches NaN
            z = -c / lam - shift[k]
            weights[k] = z
            r = z if z > r else r
        elif p == 1:
            w = math.exp(weights[k] - arg)
            weights[k] = w
            r += w
        else:
            w = weights[k] * arg
            weights[k] = w
            r += w * w
    return r


@njit(cache=True, parallel=True, nogil=True)
def softmin_weights(costs, shift, lam, weights):
    """Eq. 4 with the mixture's importance correction: ω_k ∝ exp(−S_k/λ − shift_k), Σω = 1.

    shift (K,) is `guides.mixture_shift` (all zeros without guides: then ω_k =
    exp(−(S_k − ρ)/λ)/η with ρ = min S, eq. 4 exactly). A NaN or infinite cost counts as
    COST_CAP, so a non-finite rollout gets no weight and all of them non-finite still give finite
    weights. Returns the effective sample size 1/Σω². Three passes (`_weight_pass`) over fixed
    blocks of WEIGHT_BLOCK rollouts (in parallel beyond two blocks), each block's result combined
    in block order: the same weights whatever the thread count.
    """
    K = costs.shape[0]
    B = (K + WEIGHT_BLOCK - 1) // WEIGHT_BLOCK
    part = np.empty(B)
    arg = 0.0
    for p in range(3):
        if B > 2:
            for b in prange(B):
                part[b] = _weight_pass(p, costs, shift, lam, weights, arg, b)
        else:  # a parallel launch costs more than these few blocks
            for b in range(B):
                part[b] = _weight_pass(p, costs, shift, lam, weights, arg, b)
        r = -math.inf if p == 0 else 0.0
        for b in range(B):
            r = (part[b] if part[b] > r else r) if p == 0 else r + part[b]
        arg = r if p == 0 else 1.0 / r  # the maximum; 1/η; the ESS
    return arg


@njit(cache=True)
def adapt_temperature(costs, shift, lam, target, lam_min, lam_max, weights):
    """The temperature λ ∈ [lam_min, lam_max] whose weights (`softmin_weights`) have an effective
    sample size within 25 % of `target`, searched from the last λ: the ESS grows with λ, so λ is
    multiplied by 4 (or divided) until the target is bracketed, then the bracket is bisected in
    log λ — at most 10 weightings. Leaves the weights of the λ returned; returns (λ, ESS)."""
    ess = softmin_weights(costs, shift, lam, weights)
    lo_ok, hi_ok = 0.8 * target, 1.25 * target
    if lo_ok <= ess <= hi_ok:
        return lam, ess
    a = b = lam
    n = 1
    if ess < lo_ok:  # λ too low: raise it until the ESS passes the target
        while ess < lo_ok and b < lam_max and n < 6:
            a = b
            b = min(4.0 * b, lam_max)
            ess = softmin_weights(costs, shift, b, weights)
            n += 1
        lam = b
    else:
        while ess > hi_ok and a > lam_min and n < 6:
            b = a
            a = max(0.25 * a, lam_min)
            ess = softmin_weights(costs, shift, a, weights)
            n += 1
        lam = a
    if (ess < lo_ok and lam >= lam_max) or (ess > hi_ok and lam <= lam_min):
        return lam, ess  # the target lies beyond a bound: held at it
    while not (lo_ok <= ess <= hi_ok) and n < 10 and b > a:
        lam = math.sqrt(a * b)
        ess = softmin_weights(costs, shift, lam, weights)
        n += 1
        if ess < lo_ok:
            a = lam
        else:
            b = lam
    return lam, ess


SUM_BLOCK = 128  # rollouts per partial sum of eq. 5 (`weighted_sum`)


@njit(cache=True, inline="always")
def _block_sum(weights, flat, b, out):
    """out[b] = Σ ω_k δu^k over the rollouts of block b, in order of k (flat: noise as (K, N·4),
    so that the inner loop runs over contiguous memory and vectorises)."""
    K, L = flat.shape
    for i in range(L):
        out[b, i] = 0.0
    for k in range(b * SUM_BLOCK, min(K, (b + 1) * SUM_BLOCK)):
        w = weights[k]
        if w > 0.0:
            for i in range(L):
                out[b, i] += w * flat[k, i]


@njit(cache=True, parallel=True, nogil=True)
def weighted_sum(weights, noise, delta):
    """Eq. 5: delta = Σ_k ω_k δu^k, in float64 whatever the noise's precision.

    Partial sums over fixed blocks of SUM_BLOCK rollouts (in parallel when there are more than
    four), then the blocks added in order: the same sum whatever the thread count."""
    K, N, M = noise.shape
    flat = noise.reshape(K, N * M)
    B = (K + SUM_BLOCK - 1) // SUM_BLOCK
    part = np.empty((B, N * M))
    if B > 4:
        for b in prange(B):
            _block_sum(weights, flat, b, part)
    else:  # a parallel launch costs more than these few blocks
        for b in range(B):
            _block_sum(weights, flat, b, part)
    out = delta.reshape(N * M)
    for i in range(N * M):
        s = 0.0
        for b in range(B):
            s += part[b, i]
        out[i] = s


@njit(cache=True)
def apply_update(nominal, delta, lo, hi):
    """nominal ← clip(nominal + delta, lo, hi) in place (eq. 5 and the input limits); False when
    a result is not finite (the caller then drops the update: nominal is not to be used)."""
    ok = True
    for j in range(nominal.shape[0]):
        for m in range(nominal.shape[1]):
            v = nominal[j, m] + delta[j, m]
            if not math.isfinite(v):
                ok = False
            nominal[j, m] = lo[m] if v < lo[m] else (hi[m] if v > hi[m] else v)
    return ok


@njit(cache=True)
def weighted_update(costs, noise, lam, weights, delta):
    """Eqs. 4–5 without guides or adaptation: ω_k = exp(−(S_k − ρ)/λ)/η, delta = Σ_k ω_k δu^k.

    Returns the effective sample size 1/Σω²."""
    ess = softmin_weights(costs, np.zeros(costs.shape[0]), lam, weights)
    weighted_sum(weights, noise, delta)
    return ess
