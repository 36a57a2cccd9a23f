"""Cost terms of the rollouts (eqs. 16–21) as scalar functions shared by every kernel.

The packed cost vector `C` (see `pack_cost`) holds the weights; slots are `C_*`. `C`, and
the reference row `r` and input base `b`, may be arrays or tuples: the CPU kernel passes
tuples (values in registers, which lets LLVM vectorise across rollouts), CUDA arrays.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

C_P, C_V, C_Q, C_W = 0, 1, 2, 3
C_R = 4  # 4 entries, diag R
C_RD = 8  # 4 entries, diag R_Δ
C_METRIC = 12  # 0: eq. 21, 1: eq. 19
C_OBS = 13
C_SIZE = 14

_jit = njit(cache=True, inline="always")


@_jit
def quat_distance(qw, qx, qy, qz, rw, rx, ry, rz, metric):
    """d_q of eq. 21 (metric 0): 1 − ⟨q, r⟩², or eq. 19 (metric 1): θ = acos(2⟨q, r⟩² − 1).

    Both are zero for r = ±q; eq. 21 is largest (1) at a 180° rotation.
    """
    d = qw * rw + qx * rx + qy * ry + qz * rz
    d2 = d * d
    if metric == 0:
        return 1.0 - d2
    c = 2.0 * d2 - 1.0
    c = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)
    return math.acos(c)


@_jit
def tracking_cost(C, x, r):
    """ρ_ref of eq. 18 between the state tuple x and the reference state r (13 entries)."""
    ex = x[0] - r[0]
    ey = x[1] - r[1]
    ez = x[2] - r[2]
    vx = x[7] - r[7]
    vy = x[8] - r[8]
    vz = x[9] - r[9]
    wx = x[10] - r[10]
    wy = x[11] - r[11]
    wz = x[12] - r[12]
    dq = quat_distance(x[3], x[4], x[5], x[6], r[3], r[4], r[5], r[6], int(C[C_METRIC]))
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


def pack_cost(cfg) -> np.ndarray:
    """The cost weights of an `MPPIConfig` as the packed vector C."""
    c = np.zeros(C_SIZE)
    c[C_P], c[C_V], c[C_Q], c[C_W] = cfg.c_p, cfg.c_v, cfg.c_q, cfg.c_w
    c[C_R : C_R + 4] = cfg.R
    c[C_RD : C_RD + 4] = cfg.R_delta
    c[C_METRIC] = 0.0 if cfg.quat_metric == "approx" else 1.0
    c[C_OBS] = cfg.c_obs
    return c
