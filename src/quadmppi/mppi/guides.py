"""Guide samples: input sequences from ancillary policies, flown closed loop on the rollout model.

A share of the K rollouts is drawn around these sequences instead of around the nominal
(`kernels.rollout_costs`, component blocks), as in the authors' follow-up (SE(3) rollouts mixed
into the sample set) and Biased-MPPI (Trevisan & Alonso-Mora, RA-L 2024); `mixture_shift`
corrects the weights for the mixture. The policies (`GUIDE_*`):

- GUIDE_SE3: the geometric SE(3) law (Lee et al.; `baselines.se3`) tracking the reference;
- GUIDE_GLOBAL: the same law tracking the global guide's repaired reference (`planning`);
- GUIDE_BRAKE: braking to hover: horizontally a_d = −k_v,brake v, the starting height held.

(The previous nominal, unperturbed, is rollout 0 of every iteration already.) Each policy is
flown from x0 through the rollout model itself — the same `feasible_input` and `rk4_step` as
the rollouts, one input held per prediction step — so the unperturbed guide rollout is exactly
that closed loop, and the sequence of its inputs is what the guide block samples around.

The law, scalar and without allocation (compiles for CPU and CUDA like the model):

    a_d = a_ref + K_p (p_ref − p) + K_v (v_ref − v)
    F_d = m (a_d + g e_z) − f_ext                      (f_ext: the observer's force, slot P_FEXT)
    z_d = F_d/‖F_d‖ (tilt ≤ max_tilt), x_c = [cos ψ_ref, sin ψ_ref, 0],
    y_d = z_d × x_c/‖·‖, x_d = y_d × z_d,  e_R = ½ vee(R_dᵀR − RᵀR_d)
    f = (F_d · R e_z)/η,   ω = −K_q e_R
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model.dynamics import P_ETA, P_FEXT, P_G, P_MASS, clip, feasible_input, rk4_step

GUIDE_SE3, GUIDE_GLOBAL, GUIDE_BRAKE = 0, 1, 2
GUIDE_NAMES = {"se3": GUIDE_SE3, "global": GUIDE_GLOBAL, "brake": GUIDE_BRAKE}

# Gains of the guide law: stiffer than the MRS "soft" set of the SE(3) baseline, as a guide
# should hold the (repaired) reference tightly over a 1.5 s horizon, yet stable with the input
# held over a 0.1 s prediction step: k_p,xy = 12, k_v,xy = 6 (or k_q = 5) end in a growing
# roll oscillation there; these settle a 0.6 m, 6 m/s offset in 2 s (tests/test_guides.py).
KP_XY, KV_XY, KP_Z, KV_Z, KQ_XY, KQ_Z = 8.0, 5.0, 15.0, 8.0, 8.0, 4.0
KV_BRAKE = 3.0  # 1/s, velocity gain of the braking guide
MAX_TILT = math.radians(70.0)

_jit = njit(cache=True, inline="always")


@_jit
def se3_input(P, x, px, py, pz, vx, vy, vz, ax, ay, az, yaw, kp_xy, kv_xy, kp_z, kv_z):
    """(f, ω_x, ω_y, ω_z) of the guide law (module doc) at state tuple x for the reference
    position, velocity, acceleration and heading ψ given."""
    m = P[P_MASS]
    g = P[P_G]
    fx = m * (ax + kp_xy * (px - x[0]) + kv_xy * (vx - x[7])) - P[P_FEXT]
    fy = m * (ay + kp_xy * (py - x[1]) + kv_xy * (vy - x[8])) - P[P_FEXT + 1]
    fz = m * (az + kp_z * (pz - x[2]) + kv_z * (vz - x[9]) + g) - P[P_FEXT + 2]
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not (fz > 1e-6 and n > 1e-6):
        zx, zy, zz = 0.0, 0.0, 1.0
    else:
        zx, zy, zz = fx / n, fy / n, fz / n
        cmax = math.cos(MAX_TILT)
        if zz < cmax:  # keep the azimuth, reduce the tilt
            h = math.sqrt(zx * zx + zy * zy)
            s = math.sin(MAX_TILT) / h
            zx, zy, zz = zx * s, zy * s, cmax
    cx, cy = math.cos(yaw), math.sin(yaw)
    # y_d = z_d × x_c, x_c = (cx, cy, 0)
    yx, yy, yz = -zz * cy, zz * cx, zx * cy - zy * cx
    yn = 1.0 / math.sqrt(yx * yx + yy * yy + yz * yz)  # ≥ cos(max_tilt) > 0
    yx, yy, yz = yx * yn, yy * yn, yz * yn
    xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx
    # R(q), body → world
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    # E = R_dᵀ R (columns of R_d: x_d, y_d, z_d); e_R = ½ vee(E − Eᵀ)
    e01 = xx * r01 + xy * r11 + xz * r21
    e10 = yx * r00 + yy * r10 + yz * r20
    e02 = xx * r02 + xy * r12 + xz * r22
    e20 = zx * r00 + zy * r10 + zz * r20
    e12 = yx * r02 + yy * r12 + yz * r22
    e21 = zx * r01 + zy * r11 + zz * r21
    erx = 0.5 * (e21 - e12)
    ery = 0.5 * (e02 - e20)
    erz = 0.5 * (e10 - e01)
    f = (fx * r02 + fy * r12 + fz * r22) / P[P_ETA]
    return f, -KQ_XY * erx, -KQ_XY * ery, -KQ_Z * erz


@njit(cache=True)
def guide_sequences(P, x0, policies, ref_state, ref_acc, ref_yaw, guide_state, guide_acc, lo, hi, dt, out):
    """out[g] (N, 4) = the inputs of policy `policies[g]` flown closed loop from x0 on the rollout
    model over N steps of dt (module doc). ref_state/guide_state (N+1, 13) and ref_acc/guide_acc
    (N+1, 3) are the reference and the repaired reference at the prediction times; ref_yaw (N+1,).
    Inputs are clipped to [lo, hi] as the rollouts' are."""
    N = out.shape[1]
    for g in range(policies.shape[0]):
        x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6], x0[7], x0[8], x0[9], x0[10], x0[11], x0[12])
        pol = policies[g]
        bx, by, bz = x0[0], x0[1], x0[2]
        for j in range(N):
            if pol == GUIDE_BRAKE:
                # horizontally a_d = −k v only (no position term); the height where it started held
                u = se3_input(P, x, bx, by, bz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ref_yaw[j],
                              0.0, KV_BRAKE, KP_Z, KV_Z)
            else:
                r = ref_state if pol == GUIDE_SE3 else guide_state
                a = ref_acc if pol == GUIDE_SE3 else guide_acc
                u = se3_input(P, x, r[j, 0], r[j, 1], r[j, 2], r[j, 7], r[j, 8], r[j, 9],
                              a[j, 0], a[j, 1], a[j, 2], ref_yaw[j], KP_XY, KV_XY, KP_Z, KV_Z)
            u0 = clip(u[0], lo[0], hi[0])
            u1 = clip(u[1], lo[1], hi[1])
            u2 = clip(u[2], lo[2], hi[2])
            u3 = clip(u[3], lo[3], hi[3])
            if not (math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2) and math.isfinite(u3)):
                u0, u1, u2, u3 = 0.5 * (lo[0] + hi[0]), 0.0, 0.0, 0.0
            out[g, j, 0], out[g, j, 1], out[g, j, 2], out[g, j, 3] = u0, u1, u2, u3
            fe = feasible_input(P, x[10], x[11], x[12], u0, u1, u2, u3, dt)
            x = rk4_step(P, x, fe[0], fe[1], fe[2], fe[3], dt)


@njit(cache=True, inline="always")
def rollout_shift(maha, la, k):
    """−log(p(u_k)/q(u_k)) of rollout k (`mixture_shift`), la = log α."""
    m = -1e300
    for c in range(maha.shape[1]):
        v = la[c] - 0.5 * maha[k, c]
        m = v if v > m else m
    s = 0.0
    for c in range(maha.shape[1]):
        e = la[c] - 0.5 * maha[k, c] - m
        if e > -40.0:
            s += math.exp(e)
    return 0.5 * maha[k, 0] + m + (math.log(s) if s != 1.0 else 0.0)


@njit(cache=True)
def mixture_shift(maha, alpha, out):
    """out[k] = −log(p(u_k)/q(u_k)) for the mixture proposal q = Σ_c α_c N(μ_c, Σ) and the MPPI
    sampling distribution p = N(μ_0, Σ) (μ_0 the nominal), from maha[k, c] = ‖u_k − μ_c‖²_Σ⁻¹:

        −log p/q = ½ d_0 + log Σ_c α_c exp(−½ d_c)     (log-sum-exp, stable)

    The importance weight of rollout k is then exp(−S_k/λ − out[k]) (eq. 4 with the mixture
    correction); with one component (α_0 = 1) out = 0 and eq. 4 is unchanged. Terms below
    e⁻⁴⁰ of the largest are left out of the sum (their share is < 1e-17). The rollout kernel
    computes the same per rollout (`rollout_shift`) when it fuses eqs. 4–5 into its blocks."""
    la = np.log(alpha)
    for k in range(maha.shape[0]):
        out[k] = rollout_shift(maha, la, k)


def policy_codes(names) -> np.ndarray:
    """The GUIDE_* codes of guide names (validated by `MPPIConfig`)."""
    return np.array([GUIDE_NAMES[n] for n in names], dtype=np.int64)
