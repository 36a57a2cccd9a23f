"""Vehicle parameters (paper Table I) and the allocation matrix Γ (eq. 11)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81  # m/s², along −z (ENU)


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r}: must be a finite number > 0")


@dataclass(frozen=True)
class VehicleParams:
    """Quadrotor parameters of the rollout model and its control limits (Table I)."""

    mass: float = 1.21  # kg
    arm_length: float = 0.15  # m, rotor distance from the centre (l)
    c_tf: float = 0.012  # m, rotor torque-to-thrust ratio
    inertia: tuple[float, float, float] = (7.06e-3, 7.06e-3, 13.6e-3)  # kg m², diag(J)
    t_min: float = 0.3  # N, per-rotor thrust
    t_max: float = 19.0  # N, per-rotor thrust
    omega_xy_max: float = 10.0  # rad/s, limit on commanded roll/pitch rate
    omega_z_max: float = 2.0  # rad/s, limit on commanded yaw rate
    gravity: float = GRAVITY  # m/s²
    # Aerodynamic drag on the air-relative velocity v_a: F = −(drag_linear + drag_quadratic ‖v_a‖) v_a.
    # Not in Table I: 0.04 N s/m is the plant's default (docs/plant.md), so by default the rollout
    # model and the simulated vehicle agree about drag as they do about the mass.
    drag_linear: float = 0.04  # N s/m
    drag_quadratic: float = 0.0  # N s²/m²

    def __post_init__(self) -> None:
        for name in ("mass", "arm_length", "c_tf", "t_max", "omega_xy_max", "omega_z_max", "gravity"):
            _positive(name, getattr(self, name))
        for name in ("drag_linear", "drag_quadratic"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v!r}: must be a finite number >= 0")
        if len(self.inertia) != 3:
            raise ValueError(f"inertia = {self.inertia!r}: must be the 3 diagonal entries of J in kg m²")
        object.__setattr__(self, "inertia", tuple(float(v) for v in self.inertia))
        for i, v in enumerate(self.inertia):
            _positive(f"inertia[{i}]", v)
        if not (math.isfinite(self.t_min) and 0.0 <= self.t_min < self.t_max):
            raise ValueError(f"t_min = {self.t_min!r}: must satisfy 0 <= t_min < t_max = {self.t_max}")
        if 4 * self.t_max <= self.mass * self.gravity:
            raise ValueError(
                f"t_max = {self.t_max!r}: four rotors must lift the vehicle (4 t_max > m g = {self.mass * self.gravity:.3f} N)"
            )

    @classmethod
    def paper_sim(cls) -> "VehicleParams":
        """Table I, simulation limits."""
        return cls()

    @classmethod
    def paper_real(cls) -> "VehicleParams":
        """Table I, real-world limits."""
        return cls(t_max=8.0, omega_xy_max=6.0, omega_z_max=0.5)

    def replace(self, **changes) -> "VehicleParams":
        return dataclasses.replace(self, **changes)

    @property
    def hover_thrust(self) -> float:
        """Collective thrust that holds hover, m g [N]."""
        return self.mass * self.gravity

    @property
    def thrust_min(self) -> float:
        return 4.0 * self.t_min

    @property
    def thrust_max(self) -> float:
        return 4.0 * self.t_max

    @property
    def allocation(self) -> np.ndarray:
        """Γ of eq. 11: [F, τx, τy, τz] = Γ T, PX4 quad-X order in FLU (1 FR, 2 RL, 3 FL, 4 RR)."""
        return allocation_matrix(self.arm_length, self.c_tf)

    @property
    def allocation_inv(self) -> np.ndarray:
        return np.linalg.inv(self.allocation)

    def as_array(self) -> np.ndarray:
        """Packed float64 vector for the kernels; layout in `model.dynamics.P_*`.

        The disturbance slots (external force and torque, thrust scale) hold "none": zero
        wrench, scale 1; the controller's observer writes its estimates there."""
        gamma = self.allocation
        return np.concatenate(
            [
                [self.mass, self.arm_length, self.c_tf],
                self.inertia,
                [self.t_min, self.t_max, self.gravity],
                np.linalg.inv(gamma).ravel(),
                gamma.ravel(),
                [1.0 / self.mass],
                [1.0 / j for j in self.inertia],
                [self.drag_linear, self.drag_quadratic],
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            ]
        ).astype(np.float64)


def allocation_matrix(arm_length: float, c_tf: float) -> np.ndarray:
    """Γ of eq. 11."""
    s = arm_length / math.sqrt(2.0)
    return np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [-s, s, s, -s],
            [-s, s, -s, s],
            [-c_tf, -c_tf, c_tf, c_tf],
        ]
    )
