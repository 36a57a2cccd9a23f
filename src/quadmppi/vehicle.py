"""Vehicle parameters (paper Table I) and the allocation matrix Γ (eq. 11)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .validation import Params, finite, vector

GRAVITY = 9.81  # m/s², along −z (ENU)


@dataclass(frozen=True)
class VehicleParams(Params):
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
        units = {"mass": "kg", "arm_length": "m", "c_tf": "m", "t_max": "N", "omega_xy_max": "rad/s",
                 "omega_z_max": "rad/s", "gravity": "m/s²"}
        for name, unit in units.items():
            object.__setattr__(self, name, finite(name, getattr(self, name), lo=0.0, strict=True, unit=unit))
        for name, unit in (("drag_linear", "N s/m"), ("drag_quadratic", "N s²/m²")):
            object.__setattr__(self, name, finite(name, getattr(self, name), lo=0.0, unit=unit))
        object.__setattr__(self, "inertia", vector("inertia", self.inertia, 3, lo=0.0, strict=True, unit="kg m²"))
        object.__setattr__(self, "t_min", finite("t_min", self.t_min, lo=0.0, unit="N"))
        if self.t_min >= self.t_max:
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
