"""The controller's rollout model (paper Sec. III-B) as small scalar functions.

Every function takes and returns scalars or tuples of scalars, so that the same source
compiles with Numba for the CPU (`njit`) and, unchanged, for CUDA device code. The vehicle
enters as the packed float64 vector `P` of `VehicleParams.as_array()`; `P_*` name its slots.

State x = (px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz): ENU world, FLU body,
unit quaternion scalar first (body→world), velocity in world, rates in body.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.core.config import DISABLE_JIT

# Slots of the packed parameter vector (VehicleParams.as_array()).
P_MASS, P_ARM, P_CTF, P_JX, P_JY, P_JZ, P_TMIN, P_TMAX, P_G = range(9)
P_GINV = 9  # 16 entries, Γ⁻¹ row-major
P_GAMMA = 25  # 16 entries, Γ row-major
P_INV_MASS = 41  # 1/m
P_INV_J = 42  # 3 entries, 1/Jx, 1/Jy, 1/Jz (kernels multiply: a division costs several multiplications)
P_DRAG = 45  # 2 entries: linear [N s/m] and quadratic [N s²/m²] drag coefficients
P_FEXT = 47  # 3 entries: external force [N], world frame (the observer's estimate)
P_TEXT = 50  # 3 entries: external torque [N m], body frame (the observer's estimate)
P_ETA = 53  # thrust scale η: the collective force is η f (1 = as commanded)
P_SIZE = 54

_jit = njit(cache=True, fastmath=False, inline="always")


def _literal(v: float):
    """The constant v for the scalar functions, keeping their arguments' precision.

    Numba types a float literal as float64, so `0.5 * x` is float64 even for a float32 x and
    a float32 kernel would compute in float64. A float32 constant (these values are exact in
    float32) gives a float32 result with float32 operands and, converted exactly, the same
    float64 result as the literal with float64 ones. Run as Python (NUMBA_DISABLE_JIT: the
    CUDA simulator) the plain float stays: NumPy 2 would make float32 of float32 × Python float."""
    return v if DISABLE_JIT else np.float32(v)


ZERO, HALF, ONE, TWO, SIX = (_literal(v) for v in (0.0, 0.5, 1.0, 2.0, 6.0))


@_jit
def rotate_ez(qw, qx, qy, qz):
    """Third column of R(q): the body z axis in the world frame."""
    return (
        TWO * (qx * qz + qw * qy),
        TWO * (qy * qz - qw * qx),
        ONE - TWO * (qx * qx + qy * qy),
    )


@_jit
def gyroscopic(P, wx, wy, wz):
    """ω × Jω = ((J_z − J_y) ω_y ω_z, (J_x − J_z) ω_z ω_x, (J_y − J_x) ω_x ω_y) for the diagonal J
    of P: two products a component instead of three (the J differences are loop-invariant in the
    kernels' lane loop, which runs this five times a step; docs/decisions.md, "Test run")."""
    return ((P[P_JZ] - P[P_JY]) * (wy * wz), (P[P_JX] - P[P_JZ]) * (wz * wx), (P[P_JY] - P[P_JX]) * (wx * wy))


@_jit
def quat_rate(qw, qx, qy, qz, wx, wy, wz):
    """q̇ = ½ q ⊙ [0, ω] (eq. 6) for body rates ω."""
    return (
        HALF * (-qx * wx - qy * wy - qz * wz),
        HALF * (qw * wx + qy * wz - qz * wy),
        HALF * (qw * wy - qx * wz + qz * wx),
        HALF * (qw * wz + qx * wy - qy * wx),
    )


@_jit
def drag_rate(P, x):
    """(k₁ + k₂‖v‖)/m [1/s]: the drag deceleration per unit of velocity at state x."""
    vx, vy, vz = x[7], x[8], x[9]
    return (P[P_DRAG] + P[P_DRAG + 1] * math.sqrt(vx * vx + vy * vy + vz * vz)) * P[P_INV_MASS]


@_jit
def derivative_held(P, x, f, tx, ty, tz, kd):
    """`derivative` with the drag rate kd = (k₁ + k₂‖v‖)/m given (held over an RK4 step)."""
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    vx, vy, vz = x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    ex, ey, ez = rotate_ez(qw, qx, qy, qz)
    im = P[P_INV_MASS]
    a = P[P_ETA] * f * im
    gx, gy, gz = gyroscopic(P, wx, wy, wz)
    dqw, dqx, dqy, dqz = quat_rate(qw, qx, qy, qz, wx, wy, wz)
    return (
        vx,
        vy,
        vz,
        dqw,
        dqx,
        dqy,
        dqz,
        a * ex - kd * vx + P[P_FEXT] * im,
        a * ey - kd * vy + P[P_FEXT + 1] * im,
        a * ez - kd * vz + P[P_FEXT + 2] * im - P[P_G],
        (tx + P[P_TEXT] - gx) * P[P_INV_J],
        (ty + P[P_TEXT + 1] - gy) * P[P_INV_J + 1],
        (tz + P[P_TEXT + 2] - gz) * P[P_INV_J + 2],
    )


@_jit
def derivative(P, x, f, tx, ty, tz):
    """Eq. 6 with drag and an external wrench: ẋ for collective thrust f [N], body torque τ [N m].

        v̇ = (η f R e_z − (k₁ + k₂‖v‖) v + f_ext) / m − g e_z,    ω̇ = J⁻¹(τ + τ_ext − ω × Jω)

    k₁, k₂ (drag), f_ext (world), τ_ext (body) and η are slots of P; with the defaults of
    `VehicleParams.as_array()` (η = 1, no wrench) and no drag this is eq. 6 exactly. The drag
    acts on the velocity over ground: the wind is not known to the model, its force is part of
    f_ext.
    """
    return derivative_held(P, x, f, tx, ty, tz, drag_rate(P, x))


@_jit
def axpy(x, h, k):
    """x + h k for 13-tuples."""
    return (
        x[0] + h * k[0], x[1] + h * k[1], x[2] + h * k[2], x[3] + h * k[3], x[4] + h * k[4],
        x[5] + h * k[5], x[6] + h * k[6], x[7] + h * k[7], x[8] + h * k[8], x[9] + h * k[9],
        x[10] + h * k[10], x[11] + h * k[11], x[12] + h * k[12],
    )


@_jit
def rk4_step(P, x, f, tx, ty, tz, dt):
    """One classical RK4 step of eq. 6 over dt with (f, τ) held; quaternion renormalised.

    The drag rate (k₁ + k₂‖v‖)/m is held at its value at the step's start, as the inputs are:
    one square root per step instead of four (they cost 40 % of a rollout), an error of
    O(k₂ Δ‖v‖ dt / m) that is nil without quadratic drag and at any steady speed."""
    kd = drag_rate(P, x)
    k1 = derivative_held(P, x, f, tx, ty, tz, kd)
    k2 = derivative_held(P, axpy(x, HALF * dt, k1), f, tx, ty, tz, kd)
    k3 = derivative_held(P, axpy(x, HALF * dt, k2), f, tx, ty, tz, kd)
    k4 = derivative_held(P, axpy(x, dt, k3), f, tx, ty, tz, kd)
    h = dt / SIX
    qw = x[3] + h * (k1[3] + TWO * k2[3] + TWO * k3[3] + k4[3])
    qx = x[4] + h * (k1[4] + TWO * k2[4] + TWO * k3[4] + k4[4])
    qy = x[5] + h * (k1[5] + TWO * k2[5] + TWO * k3[5] + k4[5])
    qz = x[6] + h * (k1[6] + TWO * k2[6] + TWO * k3[6] + k4[6])
    n = ONE / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return (
        x[0] + h * (k1[0] + TWO * k2[0] + TWO * k3[0] + k4[0]),
        x[1] + h * (k1[1] + TWO * k2[1] + TWO * k3[1] + k4[1]),
        x[2] + h * (k1[2] + TWO * k2[2] + TWO * k3[2] + k4[2]),
        qw * n,
        qx * n,
        qy * n,
        qz * n,
        x[7] + h * (k1[7] + TWO * k2[7] + TWO * k3[7] + k4[7]),
        x[8] + h * (k1[8] + TWO * k2[8] + TWO * k3[8] + k4[8]),
        x[9] + h * (k1[9] + TWO * k2[9] + TWO * k3[9] + k4[9]),
        x[10] + h * (k1[10] + TWO * k2[10] + TWO * k3[10] + k4[10]),
        x[11] + h * (k1[11] + TWO * k2[11] + TWO * k3[11] + k4[11]),
        x[12] + h * (k1[12] + TWO * k2[12] + TWO * k3[12] + k4[12]),
    )


@_jit
def clip(v, lo, hi):
    """v limited to [lo, hi] (lo ≤ hi; NaN stays NaN), as min(v, hi) then max(·, lo): the same
    value as `lo if v < lo else (hi if v > hi else v)`, but each select has the operand order of
    x86's minps / maxps, so that the vectorised lane loop clips in two instructions; the nested
    form compiled to compares and blends once the block body became a function of its own
    (`kernels.block_rollouts`), 29 more instructions in the lane loop. The one clip of the
    scalar functions (the kernels' and the guides' too)."""
    v = hi if hi < v else v
    return lo if v < lo else v


@_jit
def feasible_input(P, wx, wy, wz, f, wdx, wdy, wdz, dt):
    """Eqs. 8–15: make u = (f, ω_d) feasible from current rates ω over the step dt.

    ω̇_d = (ω_d − ω)/dt (8); τ_d = J ω̇_d + ω×Jω (9); T_d = Γ⁻¹[f, τ_d] (10);
    T = clip(T_d, T_min, T_max) (12); [f, τ] = Γ T (13); ω̇ = J⁻¹(τ − ω×Jω) (14);
    ω_sent = ω + ω̇ dt (15). Returns (f, τx, τy, τz, ωx, ωy, ωz, T1, T2, T3, T4).
    """
    gx, gy, gz = gyroscopic(P, wx, wy, wz)
    rdt = ONE / dt
    tdx = P[P_JX] * (wdx - wx) * rdt + gx
    tdy = P[P_JY] * (wdy - wy) * rdt + gy
    tdz = P[P_JZ] * (wdz - wz) * rdt + gz
    lo = P[P_TMIN]
    hi = P[P_TMAX]
    g = P_GINV
    t1 = clip(P[g + 0] * f + P[g + 1] * tdx + P[g + 2] * tdy + P[g + 3] * tdz, lo, hi)
    t2 = clip(P[g + 4] * f + P[g + 5] * tdx + P[g + 6] * tdy + P[g + 7] * tdz, lo, hi)
    t3 = clip(P[g + 8] * f + P[g + 9] * tdx + P[g + 10] * tdy + P[g + 11] * tdz, lo, hi)
    t4 = clip(P[g + 12] * f + P[g + 13] * tdx + P[g + 14] * tdy + P[g + 15] * tdz, lo, hi)
    a = P_GAMMA
    fc = P[a + 0] * t1 + P[a + 1] * t2 + P[a + 2] * t3 + P[a + 3] * t4
    tx = P[a + 4] * t1 + P[a + 5] * t2 + P[a + 6] * t3 + P[a + 7] * t4
    ty = P[a + 8] * t1 + P[a + 9] * t2 + P[a + 10] * t3 + P[a + 11] * t4
    tz = P[a + 12] * t1 + P[a + 13] * t2 + P[a + 14] * t3 + P[a + 15] * t4
    sx = wx + (tx - gx) * P[P_INV_J] * dt
    sy = wy + (ty - gy) * P[P_INV_J + 1] * dt
    sz = wz + (tz - gz) * P[P_INV_J + 2] * dt
    return (fc, tx, ty, tz, sx, sy, sz, t1, t2, t3, t4)
