"""Geometric tracking on SE(3) (Lee, Leok & McClamroch 2010/2013) as the MRS UAV system flies it.

Position loop (Lee et al. eq. 15 with the MRS gain set; e_p = p_ref − p, e_v = v_ref − v):

    F_d = m (a_ref + K_p e_p + K_v e_v + g e_z),      K_p = diag(kp_xy, kp_xy, kp_z), K_v likewise
    F   = F_d · z_b                                    (collective thrust along the current body z)

Desired attitude (the heading construction of `reference.flatness`, MRS `so3transform` "Lee"):

    z_d = F_d / ‖F_d‖ (tilt saturated),  x_c = [cos ψ, sin ψ, 0],
    y_d = z_d × x_c / ‖z_d × x_c‖,       x_d = y_d × z_d,        R_d = [x_d y_d z_d]

Attitude loop on SO(3), kinematic form for a body-rate output (Lee et al. eqs. 10–11 without
the torque layer; MRS `common::attitudeController`):

    e_R   = ½ vee(R_dᵀ R − Rᵀ R_d)
    ω_cmd = Rᵀ R_d ω_ref − K_q e_R,                    K_q = diag(kq_xy, kq_xy, kq_z)

ω_ref is the jerk feed-forward for the *desired* attitude (MRS "jerk feedforward"), i.e. the
flatness body rates of `reference.flatness` evaluated on R_d with c = ‖F_d‖/m:

    ω_ref,x = −j·y_d / c,   ω_ref,y = j·x_d / c,
    ω_ref,z = (ω_ref,x (z_d·x_c) + ψ̇ (y_d·y_c)) / (x_d·x_c).

`attitude_command` is the part after F_d; the MPC baseline reuses it unchanged.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..command import Command, validated
from ..reference.flatness import quat_to_rot
from ..vehicle import VehicleParams

__all__ = ["SE3Gains", "SE3Controller", "attitude_command", "desired_attitude"]

_E_Z = np.array([0.0, 0.0, 1.0])
_MIN_SPECIFIC_THRUST = 0.5  # m/s², floor on ‖F_d‖/m in the jerk feed-forward (avoids 1/0)


def _check_number(name: str, value, lo: float, hi: float = math.inf, lo_open: bool = False, what: str = "") -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        rel = ">" if lo_open else ">="
        rng = f"{rel} {lo:g}" + (f" and <= {hi:g}" if math.isfinite(hi) else "")
        raise ValueError(f"{name} = {value!r}: must be a finite number {rng}{what}")


@dataclass(frozen=True)
class SE3Gains:
    """Gains of the SE(3) controller; defaults are the MRS "soft"-class gains (docs/baselines.md)."""

    kp_xy: float = 6.0  # 1/s², horizontal position gain (m/s² per m)
    kv_xy: float = 4.0  # 1/s, horizontal velocity gain (m/s² per m/s)
    kp_z: float = 15.0  # 1/s², vertical position gain
    kv_z: float = 8.0  # 1/s, vertical velocity gain
    kq_xy: float = 5.0  # 1/s, roll/pitch attitude gain (rad/s per rad of e_R)
    kq_z: float = 5.0  # 1/s, yaw attitude gain
    max_tilt: float = math.radians(80.0)  # rad, saturation of the angle between z_d and e_z

    def __post_init__(self) -> None:
        for name in ("kp_xy", "kv_xy", "kp_z", "kv_z", "kq_xy", "kq_z"):
            _check_number(name, getattr(self, name), 0.0)
            object.__setattr__(self, name, float(getattr(self, name)))
        _check_number("max_tilt", self.max_tilt, 0.0, math.radians(89.0), lo_open=True, what=" rad (< 89°)")
        object.__setattr__(self, "max_tilt", float(self.max_tilt))

    @property
    def kp(self) -> np.ndarray:
        return np.array([self.kp_xy, self.kp_xy, self.kp_z])

    @property
    def kv(self) -> np.ndarray:
        return np.array([self.kv_xy, self.kv_xy, self.kv_z])

    @property
    def kq(self) -> np.ndarray:
        return np.array([self.kq_xy, self.kq_xy, self.kq_z])


def desired_attitude(force: np.ndarray, yaw: float, max_tilt: float) -> np.ndarray:
    """R_d = [x_d y_d z_d] from the desired force (world) and heading ψ (module docstring).

    A force with no upward component (or zero) gives z_d = e_z (MRS "mitigating flip"); a
    tilt above `max_tilt` is reduced to it at the same azimuth (MRS `sanitizeDesiredForce`).
    """
    f = np.asarray(force, dtype=np.float64)
    n = float(np.linalg.norm(f))
    if not (n > 1e-9 and f[2] > 0.0 and math.isfinite(n)):
        z = _E_Z.copy()
    else:
        z = f / n
        if math.acos(min(1.0, z[2])) > max_tilt:
            phi = math.atan2(z[1], z[0])
            s = math.sin(max_tilt)
            z = np.array([s * math.cos(phi), s * math.sin(phi), math.cos(max_tilt)])
    xc = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y = np.cross(z, xc)
    y /= np.linalg.norm(y)  # ‖z × x_c‖ >= cos(max_tilt) > 0
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def attitude_command(
    vehicle: VehicleParams,
    state: np.ndarray,
    force: np.ndarray,
    yaw: float,
    yaw_rate: float,
    jerk: np.ndarray,
    kq: np.ndarray,
    max_tilt: float,
) -> Command:
    """Thrust and body rates that realise the desired force F_d [N, world] (module docstring).

    state (13,) validated; yaw ψ [rad], yaw_rate ψ̇ [rad/s], jerk j [m/s³] of the reference;
    kq (3,) attitude gains [1/s]. Thrust F_d·z_b and rates are clipped to the vehicle's limits;
    a non-finite result becomes the hover command.
    """
    R = quat_to_rot(state[3:7])
    f = np.asarray(force, dtype=np.float64)
    Rd = desired_attitude(f, yaw, max_tilt)
    xd, yd, zd = Rd[:, 0], Rd[:, 1], Rd[:, 2]
    # jerk feed-forward of the desired attitude (flatness rates on R_d)
    c = max(float(np.linalg.norm(f)) / vehicle.mass, _MIN_SPECIFIC_THRUST)
    j = np.asarray(jerk, dtype=np.float64)
    wx = -float(j @ yd) / c
    wy = float(j @ xd) / c
    xc = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    yc = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    wz = (wx * float(zd @ xc) + yaw_rate * float(yd @ yc)) / float(xd @ xc)
    # SO(3) error and rate law
    E = Rd.T @ R - R.T @ Rd
    e_r = 0.25 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])  # ½ vee(E)
    rates = R.T @ Rd @ np.array([wx, wy, wz]) - np.asarray(kq, dtype=np.float64) * e_r
    thrust = float(f @ R[:, 2])
    lim = np.array([vehicle.omega_xy_max, vehicle.omega_xy_max, vehicle.omega_z_max])
    if not (math.isfinite(thrust) and np.all(np.isfinite(rates))):
        return hover_command(vehicle)
    return Command(float(np.clip(thrust, vehicle.thrust_min, vehicle.thrust_max)), np.clip(rates, -lim, lim))


def hover_command(vehicle: VehicleParams) -> Command:
    """m g (clipped to the thrust range) and zero rates: the safe command."""
    return Command(float(np.clip(vehicle.hover_thrust, vehicle.thrust_min, vehicle.thrust_max)), np.zeros(3))


class SE3Controller:
    """Geometric SE(3) tracking controller (Lee et al.) with MRS gains; see the module docstring.

    Stateless between periods: `reset` does nothing but is part of the Controller protocol.
    With `safe_mode`, an invalid state (NaN, non-unit quaternion) gives the hover command
    instead of a ValueError.
    """

    name = "se3"

    def __init__(self, vehicle: VehicleParams | None = None, gains: SE3Gains | None = None,
                 safe_mode: bool = False) -> None:
        self.vehicle = vehicle or VehicleParams.paper_sim()
        self.gains = gains or SE3Gains()
        if not isinstance(self.gains, SE3Gains):
            raise ValueError(f"gains = {self.gains!r}: must be an SE3Gains")
        self.safe_mode = safe_mode
        self._kp, self._kv, self._kq = self.gains.kp, self.gains.kv, self.gains.kq

    def reset(self, state: np.ndarray | None = None, t: float = 0.0) -> None:
        """Nothing to reset (no integrators)."""

    def desired_acceleration(self, state: np.ndarray, ref) -> np.ndarray:
        """a_d = a_ref + K_p e_p + K_v e_v [m/s²] from row 0 of a ReferenceSample."""
        return ref.a[0] + self._kp * (ref.p[0] - state[0:3]) + self._kv * (ref.v[0] - state[7:10])

    def step(self, t: float, state: np.ndarray, trajectory) -> Command:
        """One control period at time t [s]: F_d from the position loop, then `attitude_command`."""
        x = validated(state, self.safe_mode)
        if x is None:
            return hover_command(self.vehicle)
        ref = trajectory.sample(float(t), mass=self.vehicle.mass, gravity=self.vehicle.gravity)
        v = self.vehicle
        force = v.mass * (self.desired_acceleration(x, ref) + v.gravity * _E_Z)
        return attitude_command(v, x, force, float(ref.yaw[0]), float(ref.yaw_rate[0]), ref.j[0],
                                self._kq, self.gains.max_tilt)
