"""Geometric tracking on SE(3) (Lee, Leok & McClamroch 2010/2013) as the MRS UAV system flies it.

Position loop (Lee et al. eq. 15 with the MRS gain set and MRS's integrators; e_p = p_ref − p,
e_v = v_ref − v):

    M   = m + Δm                                       (total mass: model mass + estimated difference)
    F_d = M (a_ref + K_p e_p + K_v e_v + g e_z) + [I_w + R_z(ψ) I_b, 0],
                                                       K_p = diag(kp_xy, kp_xy, kp_z), K_v likewise
    F   = F_d · z_b                                    (collective thrust along the current body z)

ψ is the current heading of the vehicle (of its body x axis projected on the horizontal plane)
and R_z(ψ) the 2-D rotation by ψ. The integrals are horizontal forces [N] and Δm a mass [kg];
after the command is computed from their values so far (MRS computes, then integrates), with
dt the time since the last period:

    I_w ← clip(I_w + k_iw e_p,xy dt,          ±kiw_lim)        world integral
    I_b ← clip(I_b + k_ib R_z(−ψ) e_p,xy dt,  ±kib_lim)        body ("fcu_untilted") integral
    Δm  ← clip(Δm  + k_m e_p,z dt,            ±km_lim)         mass estimator (and Δm ≥ −m/2)

`SE3Gains.plain()` sets k_iw = k_ib = k_m = 0: M = m, no integral, the plain Lee controller.

Desired attitude (the heading construction of `reference.flatness`, MRS `so3transform` "Lee"):

    z_d = F_d / ‖F_d‖ (tilt saturated),  x_c = [cos ψ_ref, sin ψ_ref, 0],
    y_d = z_d × x_c / ‖z_d × x_c‖,       x_d = y_d × z_d,        R_d = [x_d y_d z_d]

Attitude loop on SO(3), kinematic form for a body-rate output (Lee et al. eqs. 10–11 without
the torque layer; MRS `common::attitudeController`):

    e_R   = ½ vee(R_dᵀ R − Rᵀ R_d)
    ω_cmd = Rᵀ R_d ω_ref − K_q e_R,                    K_q = diag(kq_xy, kq_xy, kq_z)

ω_ref is the jerk feed-forward for the *desired* attitude (MRS "jerk feedforward"), i.e. the
flatness body rates of `reference.flatness` evaluated on R_d with c = ‖F_d‖/M:

    ω_ref,x = −j·y_d / c,   ω_ref,y = j·x_d / c,
    ω_ref,z = (ω_ref,x (z_d·x_c) + ψ̇_ref (y_d·y_c)) / (x_d·x_c).

`attitude_command` is the part after F_d; the MPC baseline reuses it unchanged (with M = m).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..command import (FALLBACK, INVALID_REFERENCE, INVALID_STATE, OK, Command, check_time, sample_reference,
                       screen_state, worse)
from ..reference.flatness import quat_to_rot
from ..validation import Params, finite
from ..vehicle import VehicleParams

__all__ = ["SE3Gains", "SE3Integrals", "SE3Controller", "attitude_command", "desired_attitude"]

_E_Z = np.array([0.0, 0.0, 1.0])
_MIN_SPECIFIC_THRUST = 0.5  # m/s², floor on ‖F_d‖/M in the jerk feed-forward (avoids 1/0)
_MIN_MASS_FRACTION = 0.5  # the mass estimate M = m + Δm is kept >= this × m (MRS: only |Δm| <= km_lim)
_REFERENCE_COLUMNS = ("p", "v", "a", "j", "yaw", "yaw_rate")  # what the position and attitude laws read


@dataclass(frozen=True)
class SE3Gains(Params):
    """Gains of the SE(3) controller; defaults are the MRS "soft"-class gains (docs/baselines.md)."""

    kp_xy: float = 6.0  # 1/s², horizontal position gain (m/s² per m)
    kv_xy: float = 4.0  # 1/s, horizontal velocity gain (m/s² per m/s)
    kp_z: float = 15.0  # 1/s², vertical position gain
    kv_z: float = 8.0  # 1/s, vertical velocity gain
    kq_xy: float = 5.0  # 1/s, roll/pitch attitude gain (rad/s per rad of e_R)
    kq_z: float = 5.0  # 1/s, yaw attitude gain
    max_tilt: float = math.radians(80.0)  # rad, saturation of the angle between z_d and e_z
    # integrators and mass estimator (MRS gain manager "soft" set); SE3Gains.plain() has none
    kiw_xy: float = 0.1  # N/(m s), world-frame horizontal position-error integral gain
    kiw_lim: float = 10.0  # N, limit of each component of the world integral
    kib_xy: float = 0.1  # N/(m s), body-frame ("fcu_untilted") horizontal position-error integral gain
    kib_lim: float = 10.0  # N, limit of each component of the body integral
    km: float = 0.5  # kg/(m s), mass estimator gain on the vertical position error
    km_lim: float = 20.0  # kg, limit of the estimated mass difference

    _NONNEGATIVE = ("kp_xy", "kv_xy", "kp_z", "kv_z", "kq_xy", "kq_z",
                    "kiw_xy", "kiw_lim", "kib_xy", "kib_lim", "km", "km_lim")

    def __post_init__(self) -> None:
        for name in self._NONNEGATIVE:
            object.__setattr__(self, name, finite(name, getattr(self, name), lo=0.0))
        object.__setattr__(self, "max_tilt", finite("max_tilt", self.max_tilt, 0.0, math.radians(89.0), strict=True,
                                                    unit="rad (< 89°)"))

    @classmethod
    def plain(cls, **changes) -> "SE3Gains":
        """The gains without integrators or mass estimator (kiw_xy = kib_xy = km = 0): plain Lee et al.

        `changes` override other fields as in the constructor, e.g. `SE3Gains.plain(kq_z=1.0)`.
        """
        return cls(**{"kiw_xy": 0.0, "kib_xy": 0.0, "km": 0.0, **changes})

    @property
    def has_integrators(self) -> bool:
        """Whether any integrator or the mass estimator is active (a non-zero gain)."""
        return self.kiw_xy > 0.0 or self.kib_xy > 0.0 or self.km > 0.0

    @property
    def kp(self) -> np.ndarray:
        return np.array([self.kp_xy, self.kp_xy, self.kp_z])

    @property
    def kv(self) -> np.ndarray:
        return np.array([self.kv_xy, self.kv_xy, self.kv_z])

    @property
    def kq(self) -> np.ndarray:
        return np.array([self.kq_xy, self.kq_xy, self.kq_z])


def _frozen_pair(name: str, value) -> np.ndarray:
    a = np.array(value, dtype=np.float64).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} = {value!r}: must be 2 finite numbers [N]")
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class SE3Integrals:
    """The SE(3) controller's changing state, replaced (never mutated) every period.

    world (2,) [N]: world-frame horizontal integral I_w; body (2,) [N]: body-frame integral I_b,
    in the heading-only ("fcu_untilted") frame; mass_difference Δm [kg]: the estimated mass is
    m + Δm; t [s]: time of the last period, None before the first one after a reset.
    """

    world: np.ndarray = (0.0, 0.0)
    body: np.ndarray = (0.0, 0.0)
    mass_difference: float = 0.0
    t: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "world", _frozen_pair("world", self.world))
        object.__setattr__(self, "body", _frozen_pair("body", self.body))
        object.__setattr__(self, "mass_difference", finite("mass_difference", self.mass_difference, unit="kg"))
        if self.t is not None:
            object.__setattr__(self, "t", finite("t", self.t, unit="s (or None)"))

    def __eq__(self, other) -> bool:
        if not isinstance(other, SE3Integrals):
            return NotImplemented
        return (np.array_equal(self.world, other.world) and np.array_equal(self.body, other.body)
                and self.mass_difference == other.mass_difference and self.t == other.t)

    __hash__ = None  # mutable-looking arrays inside: compared by value, not hashed


def _heading(R: np.ndarray) -> float:
    """ψ of the body x axis projected on the horizontal plane (MRS `getHeading`); 0 if it is vertical."""
    return math.atan2(float(R[1, 0]), float(R[0, 0]))


def _rot2(psi: float, v: np.ndarray) -> np.ndarray:
    """R_z(ψ) v for a horizontal 2-vector."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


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
    mass: float | None = None,
) -> Command:
    """Thrust and body rates that realise the desired force F_d [N, world] (module docstring).

    state (13,) validated; yaw ψ [rad], yaw_rate ψ̇ [rad/s], jerk j [m/s³] of the reference;
    kq (3,) attitude gains [1/s]; mass [kg] M of the specific thrust c = ‖F_d‖/M in the jerk
    feed-forward (default: the vehicle's mass). Thrust F_d·z_b and rates are clipped to the
    vehicle's limits; a non-finite result becomes the hover command (status "fallback").
    """
    R = quat_to_rot(state[3:7])
    f = np.asarray(force, dtype=np.float64)
    Rd = desired_attitude(f, yaw, max_tilt)
    xd, yd, zd = Rd[:, 0], Rd[:, 1], Rd[:, 2]
    # jerk feed-forward of the desired attitude (flatness rates on R_d)
    m = vehicle.mass if mass is None else float(mass)
    c = max(float(np.linalg.norm(f)) / m, _MIN_SPECIFIC_THRUST) if m > 0.0 else _MIN_SPECIFIC_THRUST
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
        return hover_command(vehicle, FALLBACK)
    return Command(float(np.clip(thrust, vehicle.thrust_min, vehicle.thrust_max)), np.clip(rates, -lim, lim))


def hover_command(vehicle: VehicleParams, status: str = OK) -> Command:
    """m g (clipped to the thrust range) and zero rates: the safe command, with `status`."""
    return Command(float(np.clip(vehicle.hover_thrust, vehicle.thrust_min, vehicle.thrust_max)), np.zeros(3),
                   status)


class SE3Controller:
    """Geometric SE(3) tracking controller (Lee et al.) with MRS gains; see the module docstring.

    With the default gains it has MRS's world and body integrators and mass estimator; their
    state is `integrals` (an `SE3Integrals`, replaced every period), zeroed by `reset`. The
    first period after a reset (or construction) does not integrate, nor does a period whose
    dt = t − t_last is not a finite number > 0. `SE3Gains.plain()` gives the controller without
    them.

    Hostile input (docs/decisions.md, "Hostile input"): without `safe_mode` a state that is not
    13 finite numbers with a unit quaternion, a non-finite t, or a reference that gives NaN/inf
    is a ValueError naming it. With `safe_mode` the command's `status` says what flew:
    "invalid_state" (state or t unusable: hover thrust, zero rates), "repaired" (a non-unit
    nonzero quaternion normalised, then flown as usual), "invalid_reference" (`hold`: the PD
    position loop to the position and heading where the reference was lost, until it is finite
    again), "fallback" (a non-finite result: hover). None of these integrates.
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
        self._integrals = SE3Integrals()
        self._hold: tuple[np.ndarray, float] | None = None  # (position, heading) held without a reference

    @property
    def integrals(self) -> SE3Integrals:
        """The integrals and mass difference the next period's force will use (read-only)."""
        return self._integrals

    @property
    def mass_estimate(self) -> float:
        """M = m + Δm [kg], the total mass the next period's force will use."""
        return self._total_mass(self._integrals)

    def reset(self, state: np.ndarray | None = None, t: float = 0.0) -> None:
        """Zero the integrals and the mass difference; the next step does not integrate."""
        self._integrals = SE3Integrals()
        self._hold = None

    def desired_acceleration(self, state: np.ndarray, ref) -> np.ndarray:
        """a_d = a_ref + K_p e_p + K_v e_v [m/s²] from row 0 of a ReferenceSample.

        The PD part only (no integrals, nor mass): F_d = M (a_d + g e_z) + [I_w + R_z(ψ) I_b, 0].
        """
        return ref.a[0] + self._kp * (ref.p[0] - state[0:3]) + self._kv * (ref.v[0] - state[7:10])

    def _total_mass(self, integ: SE3Integrals) -> float:
        return self.vehicle.mass + integ.mass_difference

    def step(self, t: float, state: np.ndarray, trajectory) -> Command:
        """One control period at time t [s]: F_d from the position loop, then `attitude_command`.

        The force uses the integrals so far; they are updated afterwards for the next period.
        Hostile input and the command's status: the class docstring.
        """
        t = check_time(t, self.safe_mode)
        x, status = screen_state(state, self.safe_mode)
        if t is None or x is None:
            return hover_command(self.vehicle, INVALID_STATE)
        v = self.vehicle
        ref = sample_reference(trajectory, t, _REFERENCE_COLUMNS, self.safe_mode, mass=v.mass, gravity=v.gravity)
        if ref is None:
            return self.hold(x)
        self._hold = None
        integ = self._integrals
        mass = self._total_mass(integ)
        force = mass * (self.desired_acceleration(x, ref) + v.gravity * _E_Z)
        psi = 0.0
        if self.gains.has_integrators:
            psi = _heading(quat_to_rot(x[3:7]))
            force[0:2] += integ.world + _rot2(psi, integ.body)
        cmd = attitude_command(v, x, force, float(ref.yaw[0]), float(ref.yaw_rate[0]), ref.j[0],
                               self._kq, self.gains.max_tilt, mass=mass)
        self._integrals = self._integrate(integ, t, ref.p[0] - x[0:3], psi)
        return cmd.with_status(worse(cmd.status, status))

    def hold(self, state: np.ndarray) -> Command:
        """The command without a usable reference (status "invalid_reference"): the PD position
        loop (no integrals, the model mass) to a stop at the position and heading of the first
        such period, until `step` gets a finite reference again (or `reset`). state (13,) valid."""
        x = np.asarray(state, dtype=np.float64)
        if self._hold is None:
            self._hold = (x[0:3].copy(), _heading(quat_to_rot(x[3:7])))
        p, psi = self._hold
        v = self.vehicle
        acc = self._kp * (p - x[0:3]) - self._kv * x[7:10]
        cmd = attitude_command(v, x, v.mass * (acc + v.gravity * _E_Z), psi, 0.0, np.zeros(3), self._kq,
                               self.gains.max_tilt)
        return cmd.with_status(INVALID_REFERENCE)

    def _integrate(self, integ: SE3Integrals, t: float, e_p: np.ndarray, psi: float) -> SE3Integrals:
        """The integrals after a period at time t with position error e_p (world) and heading ψ."""
        if not math.isfinite(t):
            return integ
        dt = math.nan if integ.t is None else t - integ.t
        g = self.gains
        if not (g.has_integrators and math.isfinite(dt) and dt > 0.0 and np.all(np.isfinite(e_p))):
            return replace(integ, t=t)
        world = np.clip(integ.world + g.kiw_xy * e_p[0:2] * dt, -g.kiw_lim, g.kiw_lim)
        body = np.clip(integ.body + g.kib_xy * _rot2(-psi, e_p[0:2]) * dt, -g.kib_lim, g.kib_lim)
        lo = max(-g.km_lim, -(1.0 - _MIN_MASS_FRACTION) * self.vehicle.mass)
        dm = min(max(integ.mass_difference + g.km * float(e_p[2]) * dt, lo), g.km_lim)
        return SE3Integrals(world, body, dm, t)
