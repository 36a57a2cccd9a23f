"""quadmppi's rollout problem written once for array libraries (torch and jax.numpy).

The same maths as `quadmppi.model.dynamics` (feasible input, eqs. 8–15; one RK4 step of
eq. 6 with the quaternion renormalised) and `quadmppi.mppi.cost` (tracking cost eq. 18
with the quaternion metric of eq. 21; input cost eq. 16 against a base input plus the
input-change term), vectorised over a leading batch axis: every function takes arrays
whose last axis is the state (13) or input (4) axis, so it serves both torch's batched
(K, 13) calls and jax's per-rollout (13,) calls under `vmap`.

`Ops` hides the few spelling differences between the two libraries (stack, clip).
Nothing here imports torch or jax: each peer's module passes its own array module in.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Ops:
    """The array operations the model needs, for one library."""

    stack: object  # stack(list_of_arrays) along a new last axis
    clip: object  # clip(a, lo, hi) with array bounds broadcast over the last axis
    sqrt: object


def torch_ops():
    import torch

    return Ops(
        stack=lambda xs: torch.stack(xs, dim=-1),
        clip=lambda a, lo, hi: torch.clamp(a, lo, hi),
        sqrt=torch.sqrt,
    )


def jax_ops():
    import jax.numpy as jnp

    return Ops(stack=lambda xs: jnp.stack(xs, axis=-1), clip=jnp.clip, sqrt=jnp.sqrt)


@dataclass(frozen=True)
class Problem:
    """The numbers that define the problem, as float64 numpy (converted by each peer)."""

    mass: float
    gravity: float
    J: tuple[float, float, float]
    t_min: float
    t_max: float
    Ginv_T: np.ndarray  # (4, 4) Γ⁻¹ transposed: T = [f, τ] @ Ginv_T
    Gamma_T: np.ndarray  # (4, 4) Γ transposed: [f, τ] = T @ Gamma_T
    dt: float
    c_p: float
    c_v: float
    c_q: float
    c_w: float
    R: np.ndarray  # (4,)
    R_delta: np.ndarray  # (4,)
    sigma: np.ndarray  # (4,) variances of the input noise (Σ diagonal)
    lam: float
    u_min: np.ndarray  # (4,)
    u_max: np.ndarray  # (4,)
    hover: np.ndarray  # (4,)
    drag_linear: float = 0.0  # N s/m (quadmppi's rollout model has drag since issue #12)
    drag_quadratic: float = 0.0  # N s²/m²

    @classmethod
    def from_quadmppi(cls, vehicle, config) -> "Problem":
        if config.quat_metric != "approx":
            raise ValueError("only the eq. 21 quaternion metric is written here")
        gamma = vehicle.allocation
        return cls(
            mass=vehicle.mass, gravity=vehicle.gravity, J=tuple(vehicle.inertia),
            t_min=vehicle.t_min, t_max=vehicle.t_max,
            Ginv_T=np.linalg.inv(gamma).T.copy(), Gamma_T=gamma.T.copy(), dt=config.dt,
            c_p=config.c_p, c_v=config.c_v, c_q=config.c_q, c_w=config.c_w,
            R=np.asarray(config.R), R_delta=np.asarray(config.R_delta), sigma=np.asarray(config.sigma),
            lam=config.lam,
            u_min=np.array([vehicle.thrust_min, -vehicle.omega_xy_max, -vehicle.omega_xy_max, -vehicle.omega_z_max]),
            u_max=np.array([vehicle.thrust_max, vehicle.omega_xy_max, vehicle.omega_xy_max, vehicle.omega_z_max]),
            hover=np.array([vehicle.hover_thrust, 0.0, 0.0, 0.0]),
            drag_linear=vehicle.drag_linear, drag_quadratic=vehicle.drag_quadratic,
        )


class Model:
    """Rollout model and running cost of `Problem` for one library and dtype.

    `arr(np_array)` converts the problem's constants to that library's arrays.
    """

    def __init__(self, prob: Problem, ops: Ops, arr):
        self.p = prob
        self.ops = ops
        self.Ginv_T = arr(prob.Ginv_T)
        self.Gamma_T = arr(prob.Gamma_T)
        self.R = arr(prob.R)
        self.R_delta = arr(prob.R_delta)
        self.Jx, self.Jy, self.Jz = prob.J
        self.t_lo = arr(np.full(4, prob.t_min))
        self.t_hi = arr(np.full(4, prob.t_max))

    # -- dynamics ----------------------------------------------------------------------
    def gyroscopic(self, wx, wy, wz):
        """ω × Jω."""
        jx, jy, jz = self.Jx * wx, self.Jy * wy, self.Jz * wz
        return wy * jz - wz * jy, wz * jx - wx * jz, wx * jy - wy * jx

    def feasible_input(self, w, u):
        """Eqs. 8–15 for rates w (..., 3) and input u (..., 4) = [f, ω_d].

        Returns (f (...), τ (..., 3), ω_sent (..., 3)).
        """
        dt = self.p.dt
        wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
        gx, gy, gz = self.gyroscopic(wx, wy, wz)
        tdx = self.Jx * (u[..., 1] - wx) / dt + gx
        tdy = self.Jy * (u[..., 2] - wy) / dt + gy
        tdz = self.Jz * (u[..., 3] - wz) / dt + gz
        wrench_d = self.ops.stack([u[..., 0], tdx, tdy, tdz])
        T = self.ops.clip(wrench_d @ self.Ginv_T, self.t_lo, self.t_hi)  # eqs. 10, 12
        wr = T @ self.Gamma_T  # eq. 13
        f, tx, ty, tz = wr[..., 0], wr[..., 1], wr[..., 2], wr[..., 3]
        sent = self.ops.stack([
            wx + (tx - gx) / self.Jx * dt,
            wy + (ty - gy) / self.Jy * dt,
            wz + (tz - gz) / self.Jz * dt,
        ])
        return f, self.ops.stack([tx, ty, tz]), sent

    def derivative(self, x, f, tau, kd):
        """Eq. 6 with drag: ẋ (..., 13) for collective thrust f (...), body torque τ (..., 3) and
        the drag rate kd = (k₁ + k₂‖v‖)/m (...) [1/s]."""
        qw, qx, qy, qz = x[..., 3], x[..., 4], x[..., 5], x[..., 6]
        wx, wy, wz = x[..., 10], x[..., 11], x[..., 12]
        a = f / self.p.mass
        gx, gy, gz = self.gyroscopic(wx, wy, wz)
        return self.ops.stack([
            x[..., 7], x[..., 8], x[..., 9],
            0.5 * (-qx * wx - qy * wy - qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            a * 2.0 * (qx * qz + qw * qy) - kd * x[..., 7],
            a * 2.0 * (qy * qz - qw * qx) - kd * x[..., 8],
            a * (1.0 - 2.0 * (qx * qx + qy * qy)) - kd * x[..., 9] - self.p.gravity,
            (tau[..., 0] - gx) / self.Jx,
            (tau[..., 1] - gy) / self.Jy,
            (tau[..., 2] - gz) / self.Jz,
        ])

    def rk4_step(self, x, f, tau):
        """One classical RK4 step over dt with (f, τ) and the drag rate (at the step's start) held;
        the quaternion renormalised (quadmppi's `rk4_step`)."""
        dt = self.p.dt
        vx, vy, vz = x[..., 7], x[..., 8], x[..., 9]
        kd = (self.p.drag_linear + self.p.drag_quadratic * self.ops.sqrt(vx * vx + vy * vy + vz * vz)) / self.p.mass
        k1 = self.derivative(x, f, tau, kd)
        k2 = self.derivative(x + 0.5 * dt * k1, f, tau, kd)
        k3 = self.derivative(x + 0.5 * dt * k2, f, tau, kd)
        k4 = self.derivative(x + dt * k3, f, tau, kd)
        y = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        qw, qx, qy, qz = y[..., 3], y[..., 4], y[..., 5], y[..., 6]
        n = 1.0 / self.ops.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        return self.ops.stack([y[..., 0], y[..., 1], y[..., 2], qw * n, qx * n, qy * n, qz * n,
                               *(y[..., i] for i in range(7, 13))])

    def step(self, x, u):
        """x_{j+1} from x_j (..., 13) and the input u_j (..., 4): feasible input, then RK4."""
        f, tau, _ = self.feasible_input(x[..., 10:13], u)
        return self.rk4_step(x, f, tau)

    # -- cost ----------------------------------------------------------------------------
    def tracking_cost(self, x, ref):
        """Eq. 18 with d_q of eq. 21 between x (..., 13) and the reference row ref (13,)."""
        p = self.p
        e = x - ref
        d = (x[..., 3:7] * ref[3:7]).sum(-1)
        dq = 1.0 - d * d
        return (
            p.c_p * (e[..., 0:3] * e[..., 0:3]).sum(-1)
            + p.c_v * (e[..., 7:10] * e[..., 7:10]).sum(-1)
            + p.c_w * (e[..., 10:13] * e[..., 10:13]).sum(-1)
            + p.c_q * dq * dq
        )

    def input_cost(self, u, base, u_prev):
        """Eq. 16 terms of one step: ‖u − base‖²_R + ‖u − u_prev‖²_RΔ."""
        e = u - base
        d = u - u_prev
        return (self.R * e * e).sum(-1) + (self.R_delta * d * d).sum(-1)
