"""The CPU rollout kernel: K rollouts of eqs. 2, 6, 8–15 and their costs (eqs. 16–18), in
one Numba function parallel over rollouts, plus the weighted update of eqs. 4–5."""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numba.np.unsafe.ndarray import to_fixed_tuple

from ..model.dynamics import P_SIZE, feasible_input, rk4_step
from ..world.collision import obstacle_count, segment_in_collision
from .cost import C_OBS, C_SIZE, input_cost, tracking_cost
from .noise import normals4

# LLVM may fuse multiply-adds, reassociate and use fast reciprocals/approximations in the
# rollouts, but not assume "no NaN / no inf": the finiteness guard on the cost must stay.
# tests/test_mppi_parts.py bounds the effect against the exact (IEEE) kernel.
FAST = {"contract", "reassoc", "nsz", "arcp", "afn"}
COST_CAP = 1e300  # the cost of a rollout whose cost is not finite

LANES = 64  # rollouts per block of the CPU kernel
R_U, R_PREV, R_COST = 13, 17, 20  # rows of a block: state (13), last input (4), last position (3), cost
ROWS = 21


@njit(cache=True, inline="always")
def _clip(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


@njit(cache=True, inline="always")
def rollout_one(P, C, S, Z, x0, nominal, base, u_prev, ref, std, lo, hi, dt, key, k, noise, costs):
    """Rollout k of `rollout_costs`: writes noise[k] and costs[k] (doc there).

    The one body of every rollout kernel: the CPU kernel calls it from its prange loop,
    the CUDA kernel (`quadmppi.mppi.cuda`) from its thread k, so both run the same maths.
    It uses only scalars, tuples and numeric array indexing, and so compiles unchanged as
    CUDA device code (Numba-CUDA compiles a called njit function for the device).
    """
    N = nominal.shape[0]
    x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6], x0[7], x0[8], x0[9], x0[10], x0[11], x0[12])
    p0, p1, p2, p3 = u_prev[0], u_prev[1], u_prev[2], u_prev[3]
    s = 0.0
    for j in range(N):
        if k == 0:
            n0 = n1 = n2 = n3 = 0.0
        else:
            n0, n1, n2, n3 = normals4(Z, key, k, j, N)
        u0 = _clip(nominal[j, 0] + std[0] * n0, lo[0], hi[0])
        u1 = _clip(nominal[j, 1] + std[1] * n1, lo[1], hi[1])
        u2 = _clip(nominal[j, 2] + std[2] * n2, lo[2], hi[2])
        u3 = _clip(nominal[j, 3] + std[3] * n3, lo[3], hi[3])
        noise[k, j, 0] = u0 - nominal[j, 0]
        noise[k, j, 1] = u1 - nominal[j, 1]
        noise[k, j, 2] = u2 - nominal[j, 2]
        noise[k, j, 3] = u3 - nominal[j, 3]
        fe = feasible_input(P, x[10], x[11], x[12], u0, u1, u2, u3, dt)
        px, py, pz = x[0], x[1], x[2]
        x = rk4_step(P, x, fe[0], fe[1], fe[2], fe[3], dt)
        if segment_in_collision(S, px, py, pz, x[0], x[1], x[2]):
            s += C[C_OBS]
        s += tracking_cost(C, x, ref[j + 1]) + input_cost(C, u0, u1, u2, u3, base[j], p0, p1, p2, p3)
        p0, p1, p2, p3 = u0, u1, u2, u3
    costs[k] = s if math.isfinite(s) else COST_CAP


@njit(cache=True, parallel=True, fastmath=FAST, error_model="numpy")
def rollout_costs(P, C, S, Z, x0, nominal, base, u_prev, ref, std, lo, hi, dt, key, noise, costs):
    """Roll out K perturbed copies of `nominal` (N, 4) from x0 and write their costs.

    u_j^k = clip(u_j^nom + σ ⊙ n_j^k, lo, hi) with n from the counter-based generator
    (rollout 0 is the nominal itself); `noise[k, j]` receives the effective perturbation
    u_j^k − u_j^nom. Each step makes u feasible (eqs. 8–15), advances one RK4 step of
    eq. 6 and adds ρ_ref(x_{j+1}, ref_{j+1}) + ‖u_j − base_j‖²_R + ‖u_j − u_{j−1}‖²_RΔ,
    plus c_obs when the motion x_j → x_{j+1} touches an obstacle of the packed scene S
    (eq. 22; the whole segment is checked, so a fast rollout cannot tunnel through a wall).
    Every step runs the same scalar functions as `rollout_one`, the CUDA kernel's thread body;
    tests/test_cuda_sim.py checks that both give the same costs and noise.
    """
    # Blocks of LANES rollouts, one block per thread task. Within a block the state lives in
    # a (ROWS, LANES) array and the vehicle and cost parameters in tuples, so the loop over
    # lanes — the same scalar model and cost functions as `rollout_one` — has no loads that
    # may alias its stores, and LLVM vectorises it across rollouts (AVX2/AVX-512).
    K = costs.shape[0]
    N = nominal.shape[0]
    Pt = to_fixed_tuple(P, P_SIZE)
    Ct = to_fixed_tuple(C, C_SIZE)
    s0, s1, s2, s3 = std[0], std[1], std[2], std[3]
    l0, l1, l2, l3 = lo[0], lo[1], lo[2], lo[3]
    h0, h1, h2, h3 = hi[0], hi[1], hi[2], hi[3]
    n_obs = obstacle_count(S)
    c_obs = C[C_OBS]
    blocks = (K + LANES - 1) // LANES
    for blk in prange(blocks):
        k0 = blk * LANES
        n = min(LANES, K - k0)
        W = np.empty((ROWS, LANES))
        D = np.empty((N, 4, LANES))
        for i in range(LANES):
            for r in range(13):
                W[r, i] = x0[r]
            W[R_U, i], W[R_U + 1, i], W[R_U + 2, i], W[R_U + 3, i] = u_prev[0], u_prev[1], u_prev[2], u_prev[3]
            W[R_COST, i] = 0.0
        # The noise first, in a plain loop: its integer hashing and table reads keep LLVM
        # from vectorising whatever loop they are in.
        for i in range(n):
            k = k0 + i
            for j in range(N):
                n0, n1, n2, n3 = normals4(Z, key, k, j, N)
                D[j, 0, i], D[j, 1, i], D[j, 2, i], D[j, 3, i] = n0, n1, n2, n3
        for j in range(N):
            m0, m1, m2, m3 = nominal[j, 0], nominal[j, 1], nominal[j, 2], nominal[j, 3]
            bj = (base[j, 0], base[j, 1], base[j, 2], base[j, 3])
            rj = to_fixed_tuple(ref[j + 1], 13)
            for i in range(n):
                z = 0.0 if k0 + i == 0 else 1.0  # rollout 0: the nominal itself
                u0 = _clip(m0 + s0 * D[j, 0, i] * z, l0, h0)
                u1 = _clip(m1 + s1 * D[j, 1, i] * z, l1, h1)
                u2 = _clip(m2 + s2 * D[j, 2, i] * z, l2, h2)
                u3 = _clip(m3 + s3 * D[j, 3, i] * z, l3, h3)
                D[j, 0, i] = u0 - m0
                D[j, 1, i] = u1 - m1
                D[j, 2, i] = u2 - m2
                D[j, 3, i] = u3 - m3
                x = (W[0, i], W[1, i], W[2, i], W[3, i], W[4, i], W[5, i], W[6, i], W[7, i], W[8, i], W[9, i],
                     W[10, i], W[11, i], W[12, i])
                W[R_PREV, i], W[R_PREV + 1, i], W[R_PREV + 2, i] = x[0], x[1], x[2]
                fe = feasible_input(Pt, x[10], x[11], x[12], u0, u1, u2, u3, dt)
                y = rk4_step(Pt, x, fe[0], fe[1], fe[2], fe[3], dt)
                W[R_COST, i] += tracking_cost(Ct, y, rj) + input_cost(
                    Ct, u0, u1, u2, u3, bj, W[R_U, i], W[R_U + 1, i], W[R_U + 2, i], W[R_U + 3, i])
                W[0, i], W[1, i], W[2, i], W[3, i], W[4, i], W[5, i], W[6, i] = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
                W[7, i], W[8, i], W[9, i], W[10, i], W[11, i], W[12, i] = y[7], y[8], y[9], y[10], y[11], y[12]
                W[R_U, i], W[R_U + 1, i], W[R_U + 2, i], W[R_U + 3, i] = u0, u1, u2, u3
            if n_obs > 0:  # eq. 22 on the motion of this step (branchy: kept out of the lane loop)
                for i in range(n):
                    if segment_in_collision(S, W[R_PREV, i], W[R_PREV + 1, i], W[R_PREV + 2, i],
                                            W[0, i], W[1, i], W[2, i]):
                        W[R_COST, i] += c_obs
        for i in range(n):
            k = k0 + i
            for j in range(N):
                noise[k, j, 0], noise[k, j, 1] = D[j, 0, i], D[j, 1, i]
                noise[k, j, 2], noise[k, j, 3] = D[j, 2, i], D[j, 3, i]
            c = W[R_COST, i]
            costs[k] = c if math.isfinite(c) else COST_CAP


@njit(cache=True)
def softmin_weights(costs, lam, weights):
    """Eq. 4: ω_k = exp(−(S_k − ρ)/λ)/η with ρ = min S, written to `weights`.

    Serial over k in a fixed order. A NaN or infinite cost counts as COST_CAP, so a
    non-finite rollout gets no weight and all of them non-finite still give finite weights.
    Returns the effective sample size 1/Σω².
    """
    K = costs.shape[0]
    rho = COST_CAP
    for k in range(K):
        if costs[k] < rho:
            rho = costs[k]
    eta = 0.0
    for k in range(K):
        c = costs[k] if costs[k] < COST_CAP else COST_CAP  # also catches NaN
        w = math.exp(-(c - rho) / lam)
        weights[k] = w
        eta += w
    ess = 0.0
    for k in range(K):
        weights[k] /= eta
        ess += weights[k] * weights[k]
    return 1.0 / ess


@njit(cache=True)
def weighted_update(costs, noise, lam, weights, delta):
    """Eqs. 4–5: ω_k = exp(−(S_k − ρ)/λ)/η with ρ = min S; delta = Σ_k ω_k δu^k.

    Serial over k in a fixed order, so the sum is the same whatever the thread count.
    Returns the effective sample size 1/Σω².
    """
    K, N, M = noise.shape
    ess = softmin_weights(costs, lam, weights)
    for j in range(N):
        for m in range(M):
            delta[j, m] = 0.0
    for k in range(K):
        w = weights[k]
        if w > 0.0:
            for j in range(N):
                for m in range(M):
                    delta[j, m] += w * noise[k, j, m]
    return ess
