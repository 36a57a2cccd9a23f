"""Differential flatness of the quadrotor: flat outputs → attitude, body rates, thrust.

Mellinger & Kumar (2011), used by the paper (Sec. II, IV-C) to turn a reference
position p(t) with derivatives and a heading ψ(t) into full reference states.
With e_z = [0, 0, 1], g > 0 and the world frame ENU (gravity −g e_z):

    t_v  = a + g e_z,          F = m ‖t_v‖,          z_b = t_v / ‖t_v‖
    x_c  = [cos ψ, sin ψ, 0],  y_c = [−sin ψ, cos ψ, 0]
    y_b  = (z_b × x_c) / ‖z_b × x_c‖,                x_b = y_b × z_b
    R    = [x_b  y_b  z_b]     (body → world, columns are the body axes)

Body rates ω = [ω_x, ω_y, ω_z] (body frame FLU). With the world-frame angular
velocity Ω = ω_x x_b + ω_y y_b + ω_z z_b, ż_b = Ω × z_b = ω_y x_b − ω_x y_b, and
differentiating z_b = t_v/‖t_v‖ gives ż_b = h with

    h = (m / F) (j − (z_b·j) z_b),    so  ω_x = −h·y_b,  ω_y = h·x_b.

ω_z follows from differentiating the heading constraint y_b·x_c = 0:
ẏ_b = Ω × y_b = ω_x z_b − ω_z x_b and ẋ_c = ψ̇ y_c, hence
(ω_x z_b − ω_z x_b)·x_c + ψ̇ y_b·y_c = 0, i.e.

    ω_z = (ω_x (z_b·x_c) + ψ̇ (y_b·y_c)) / (x_b·x_c),

exact for this construction (x_b·x_c = ‖z_b × x_c‖ > 0 away from the singularity
z_b ∥ x_c). Quaternions are unit, scalar first [w, x, y, z], body → world.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["flat_to_state", "quat_to_rot", "rot_to_quat"]

_EPS = 1e-9


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions q = [w, x, y, z] (..., 4).

    R = I + 2w[v]× + 2[v]×² with v = [x, y, z]; maps body vectors to world vectors.
    """
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1.0 - 2.0 * (yy + zz)
    r[..., 0, 1] = 2.0 * (xy - wz)
    r[..., 0, 2] = 2.0 * (xz + wy)
    r[..., 1, 0] = 2.0 * (xy + wz)
    r[..., 1, 1] = 1.0 - 2.0 * (xx + zz)
    r[..., 1, 2] = 2.0 * (yz - wx)
    r[..., 2, 0] = 2.0 * (xz - wy)
    r[..., 2, 1] = 2.0 * (yz + wx)
    r[..., 2, 2] = 1.0 - 2.0 * (xx + yy)
    return r


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternions [w, x, y, z] (..., 4) of rotation matrices (..., 3, 3), w ≥ 0.

    Shepperd's method: of 4w² = 1 + tr R, 4x² = 1 + R00 − R11 − R22,
    4y² = 1 − R00 + R11 − R22, 4z² = 1 − R00 − R11 + R22 the largest is the pivot k and
    q ∝ row k of the symmetric matrix
        [[1+tr, R21−R12, R02−R20, R10−R01], [·, 1+R00−R11−R22, R01+R10, R02+R20],
         [·, ·, 1−R00+R11−R22, R12+R21], [·, ·, ·, 1−R00−R11+R22]],
    which stays accurate near 180° rotations. The result is normalised (tolerates a
    slightly non-orthogonal R) and put in the hemisphere w ≥ 0.
    """
    r = np.asarray(r, dtype=np.float64)
    lead = r.shape[:-2]
    m = r.reshape(-1, 9)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = m.T
    n = m.shape[0]
    c = np.empty((n, 4, 4))
    c[:, 0, 0] = 1.0 + r00 + r11 + r22
    c[:, 1, 1] = 1.0 + r00 - r11 - r22
    c[:, 2, 2] = 1.0 - r00 + r11 - r22
    c[:, 3, 3] = 1.0 - r00 - r11 + r22
    c[:, 0, 1] = c[:, 1, 0] = r21 - r12
    c[:, 0, 2] = c[:, 2, 0] = r02 - r20
    c[:, 0, 3] = c[:, 3, 0] = r10 - r01
    c[:, 1, 2] = c[:, 2, 1] = r01 + r10
    c[:, 1, 3] = c[:, 3, 1] = r02 + r20
    c[:, 2, 3] = c[:, 3, 2] = r12 + r21
    k = np.argmax(np.diagonal(c, axis1=1, axis2=2), axis=1)
    q = c[np.arange(n), k]
    q /= np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
    q *= np.where(q[:, 0] < 0.0, -1.0, 1.0)[:, None]
    return q.reshape(lead + (4,))


def flat_to_state(
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    yaw: np.ndarray,
    yaw_rate: np.ndarray,
    mass: float = 1.21,
    gravity: float = 9.81,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attitude, body rates and collective thrust from flat outputs (see module docstring).

    p, v, a, j: (n, 3) position [m] and its derivatives (world ENU); yaw ψ, yaw_rate ψ̇:
    (n,) [rad, rad/s]. p and v do not enter the result (attitude and inputs of a
    quadrotor depend only on a, j, ψ, ψ̇); they are accepted so that one flat-output
    tuple can be passed through. Returns q (n, 4) unit quaternions, sign-continuous
    along the samples with the first in w ≥ 0; ω (n, 3) body rates [rad/s, body FLU];
    F (n,) collective thrust [N].

    Evaluated component-wise for speed, using y_b ⟂ z_b, x_b (so h·y_b = j·y_b/‖t_v‖,
    h·x_b = j·x_b/‖t_v‖) and, with z' = R_z(−ψ) z_b, ‖z_b × x_c‖ = x_b·x_c = ρ =
    √(z'_y² + z'_z²), z_b·x_c = z'_x, y_b·y_c = z_b,z/ρ. The quaternion of R = [x_b y_b z_b]
    is formed in closed form: y_b ⟂ x_c is exactly the factorisation
    R = R_z(ψ) R_x(φ) R_y(θ) with θ = atan2(z'_x, ρ), φ = atan2(−z'_y, z'_z), so
    q = q_z(ψ) ⊗ q_x(φ) ⊗ q_y(θ) (equal, up to sign, to `rot_to_quat(R)`).

    Raises ValueError at a singular sample: zero thrust (a = −g e_z, attitude
    undefined) or thrust axis parallel to the heading x_c (yaw undefined).
    """
    # contiguous copies of slices: one compiled specialisation of the kernel for every caller
    a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 3)
    j = np.ascontiguousarray(j, dtype=np.float64).reshape(-1, 3)
    yaw = np.ascontiguousarray(yaw, dtype=np.float64).reshape(-1)
    yaw_rate = np.ascontiguousarray(yaw_rate, dtype=np.float64).reshape(-1)
    n = a.shape[0]
    if j.shape[0] != n or yaw.shape[0] != n or yaw_rate.shape[0] != n:
        raise ValueError(
            f"flat_to_state: a {a.shape}, j {j.shape}, yaw {yaw.shape}, yaw_rate {yaw_rate.shape}: "
            "need (n,3), (n,3), (n,), (n,) with the same n"
        )
    q, omega, tn = np.empty((n, 4)), np.empty((n, 3)), np.empty(n)
    bad = _flat_kernel(a, j, yaw, yaw_rate, float(gravity), q, omega, tn)
    if bad >= 0:
        i, kind = divmod(bad, 2)
        if kind == 0:
            raise ValueError(f"flat_to_state: sample {i} has zero thrust (a = -g e_z): attitude undefined")
        raise ValueError(f"flat_to_state: sample {i} has thrust axis parallel to the heading: yaw undefined")
    return q, omega, mass * tn


@njit(cache=True)
def _flat_kernel(a, j, yaw, yaw_rate, gravity, q, omega, tn):
    """The per-sample maths of `flat_to_state` (its docstring), sign-continuous q included.

    Writes q, ω and ‖a + g e_z‖ (= F/m); returns −1, or 2i (zero thrust at sample i) or
    2i + 1 (thrust axis parallel to the heading at sample i).
    """
    n = a.shape[0]
    for i in range(n):
        tz = a[i, 2] + gravity
        t = math.sqrt(a[i, 0] * a[i, 0] + a[i, 1] * a[i, 1] + tz * tz)
        if t < _EPS:
            return 2 * i
        tn[i] = t
        zx, zy, zz = a[i, 0] / t, a[i, 1] / t, tz / t
        c, s = math.cos(yaw[i]), math.sin(yaw[i])
        zpx = c * zx + s * zy  # z' = R_z(−ψ) z_b;  z'_z = zz
        zpy = c * zy - s * zx
        rho = math.sqrt(zpy * zpy + zz * zz)
        if rho < _EPS:
            return 2 * i + 1
        # y_b = (z_b × x_c)/ρ,  x_b = y_b × z_b
        ybx, yby, ybz = -zz * s / rho, zz * c / rho, -zpy / rho
        xbx = yby * zz - ybz * zy
        xby = ybz * zx - ybx * zz
        xbz = ybx * zy - yby * zx
        jx, jy, jz = j[i, 0], j[i, 1], j[i, 2]
        wx = -(jx * ybx + jy * yby + jz * ybz) / t
        omega[i, 0] = wx
        omega[i, 1] = (jx * xbx + jy * xby + jz * xbz) / t
        omega[i, 2] = (wx * zpx + yaw_rate[i] * zz / rho) / rho
        half_phi = 0.5 * math.atan2(-zpy, zz)
        half_theta = 0.5 * math.atan2(zpx, rho)
        c1, s1 = math.cos(half_phi), math.sin(half_phi)
        c2, s2 = math.cos(half_theta), math.sin(half_theta)
        c3, s3 = math.cos(0.5 * yaw[i]), math.sin(0.5 * yaw[i])
        tw, tx, ty, tq = c1 * c2, s1 * c2, c1 * s2, s1 * s2  # q_x(φ) ⊗ q_y(θ)
        q0 = c3 * tw - s3 * tq
        q1 = c3 * tx - s3 * ty
        q2 = c3 * ty + s3 * tx
        q3 = c3 * tq + s3 * tw
        # sign: the first sample in w ≥ 0, each later one in the hemisphere of the one before
        if i == 0:
            sign = -1.0 if q0 < 0.0 else 1.0
        else:
            dot = q0 * q[i - 1, 0] + q1 * q[i - 1, 1] + q2 * q[i - 1, 2] + q3 * q[i - 1, 3]
            sign = -1.0 if dot < 0.0 else 1.0
        q[i, 0], q[i, 1], q[i, 2], q[i, 3] = sign * q0, sign * q1, sign * q2, sign * q3
    return -1
