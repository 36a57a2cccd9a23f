"""PX4's frames (world NED, body FRD) and quadmppi's (world ENU, body FLU), exactly.

Both changes of frame are proper rotations by π, so every map here is its own inverse:

- world:  ENU → NED is the rotation by π about (e_x + e_y)/√2,  P_w = [[0,1,0],[1,0,0],[0,0,−1]],
  a vector v maps to P_w v = (v_y, v_x, −v_z);
- body:   FLU → FRD is the rotation by π about x,                P_b = diag(1, −1, −1),
  a vector maps to (v_x, −v_y, −v_z) (body rates alike: p = ω_x, q = −ω_y, r = −ω_z).

An attitude R (body → world) in one pair of frames is R' = P_w R P_b in the other; as
quaternions (scalar first, Hamilton product) q' = q_w ⊗ q ⊗ q_b with q_w = (0, 1/√2, 1/√2, 0)
and q_b = (0, 1, 0, 0). The sign is fixed to w ≥ 0 (q and −q are the same attitude).
Yaw: ψ_NED = π/2 − ψ_ENU (wrapped to (−π, π]).
"""
from __future__ import annotations

import math

import numpy as np

_S = math.sqrt(0.5)
Q_WORLD = np.array([0.0, _S, _S, 0.0])  # ENU ↔ NED
Q_BODY = np.array([0.0, 1.0, 0.0, 0.0])  # FLU ↔ FRD


def world_vector(v) -> np.ndarray:
    """A world vector ENU ↔ NED: (x, y, z) → (y, x, −z) (its own inverse)."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def body_vector(v) -> np.ndarray:
    """A body vector (or body rates) FLU ↔ FRD: (x, y, z) → (x, −y, −z) (its own inverse)."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b of scalar-first quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def attitude(q) -> np.ndarray:
    """The body→world attitude ENU/FLU ↔ NED/FRD: q_w ⊗ q ⊗ q_b, normalised, w ≥ 0 (its own inverse
    up to sign, and the sign is fixed)."""
    q = np.asarray(q, dtype=np.float64)
    n = float(np.linalg.norm(q))
    if q.shape != (4,) or not math.isfinite(n) or n < 0.5:
        raise ValueError(f"quaternion = {q.tolist()}: must be 4 finite numbers of norm ≈ 1 (w, x, y, z)")
    out = quat_multiply(quat_multiply(Q_WORLD, q / n), Q_BODY)
    return -out if out[0] < 0 else out


def yaw(psi: float) -> float:
    """Yaw ENU ↔ NED: π/2 − ψ, wrapped to (−π, π]."""
    a = math.pi / 2 - float(psi)
    return math.pi - (math.pi - a) % (2 * math.pi)


def state_from_ned(position, q, velocity_world, rates_frd) -> np.ndarray:
    """quadmppi's state (13,) [p ENU, q body FLU → ENU, v ENU, ω FLU] from PX4's NED/FRD estimate."""
    x = np.empty(13)
    x[0:3] = world_vector(position)
    x[3:7] = attitude(q)
    x[7:10] = world_vector(velocity_world)
    x[10:13] = body_vector(rates_frd)
    return x


def state_to_ned(state) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(position NED, q body FRD → NED, velocity NED, rates FRD) of a quadmppi state."""
    x = np.asarray(state, dtype=np.float64)
    return world_vector(x[0:3]), attitude(x[3:7]), world_vector(x[7:10]), body_vector(x[10:13])


def rotate(q, v) -> np.ndarray:
    """R(q) v for a scalar-first unit quaternion q (body → world)."""
    w, x, y, z = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return R @ np.asarray(v, dtype=np.float64)
