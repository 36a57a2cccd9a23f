"""quadmppi's MPPI controller inside RotorPy (https://github.com/spencerfolk/rotorpy).

    import numpy as np
    from rotorpy.environments import Environment
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from quadmppi.integrations.rotorpy import MPPIRotorPyController, initial_state

    traj = ThreeDCircularTraj(center=np.array([0, 0, 1]), radius=np.array([1, 1, 0]), freq=np.array([0.3, 0.3, 0]))
    ctrl = MPPIRotorPyController(quad_params, traj)
    vehicle = Multirotor(quad_params, initial_state=initial_state(traj, quad_params), control_abstraction="cmd_ctbr", aero=True)
    result = Environment(vehicle=vehicle, controller=ctrl, trajectory=traj, sim_rate=100).run(t_final=5)

**Frames.** Read from RotorPy 3.0's source (``vehicles/multirotor.py``): the world frame has
z up (the weight is ``[0, 0, −m g]``, g = 9.81 m/s²), the attitude ``q = [x, y, z, w]`` is
scalar-last and maps body to world (``Rotation.from_quat(q)``, force ``R @ F_body``), the
rotors push along body +z, the body x axis is the one the yaw ψ points (``c1 = [cos ψ,
sin ψ, 0]`` in ``SE3Control``), the velocity ``v`` is in the world frame and the rates ``w``
in the body frame (``q̇ = ½ q ⊗ [w, 0]``, Euler's equation in body axes). These are
quadmppi's frames (ENU world, FLU body, body→world), so the only conversion is the order of
the quaternion: ``q_quadmppi = [w, x, y, z]``. Flat outputs (x … x_ddddot, yaw) need none.

**Control.** With ``control_abstraction="cmd_ctbr"`` RotorPy reads ``cmd_thrust`` [N] and
``cmd_w`` [rad/s, body] and closes its own rate loop ``τ = J k_w (w_cmd − w)``, then
allocates rotor speeds (clipped to its limits). The dict returned by `update` also carries
the keys RotorPy's ``SE3Control`` returns, computed from the same command exactly as RotorPy's
``cmd_ctbr`` branch does (``cmd_moment``, ``cmd_motor_thrusts``, ``cmd_motor_speeds``), so the
controller flies the same with ``cmd_ctbm`` or ``cmd_motor_speeds``; ``cmd_q``, ``cmd_v`` and
``cmd_acc`` are consistent derived values for logs and plots, not attitude/velocity set points.

**Rate loop.** MPPI's rollout model (eqs. 8–15) lets the commanded rate happen within one
prediction step, and its observer models the vehicle's rate loop as a first-order lag of
~0.03 s (PX4's tune). RotorPy's loop is a first-order lag of time constant 1/k_w, with k_w a
vehicle parameter far from that: 1 s⁻¹ for the Hummingbird (a 1 s lag: MPPI loses the
circle, mean error ~3 m) and 200 s⁻¹ for the Crazyflie, which with the Crazyflie's 72 ms motor
lag oscillates at a 100 Hz control rate (RotorPy's own ``SE3Control`` diverges in ``cmd_ctbr``
too). `rate_setpoint` scales the rate error, w_cmd = w + (w_mppi − w)/(k_w τ), so that
RotorPy's loop responds with ``rate_time_constant`` τ (default 0.03 s), as if its k_w were 1/τ;
the rotor-speed limits still apply. ``rate_time_constant=None`` sends MPPI's rates unchanged.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..command import Command
from ..mppi import MPPIConfig, MPPIController
from ..reference.trajectory import FlatOutput, Trajectory
from ..vehicle import GRAVITY, VehicleParams

__all__ = [
    "FlatOutputs",
    "MPPIRotorPyController",
    "RotorPyTrajectory",
    "RotorPyVehicle",
    "as_trajectory",
    "control_dict",
    "initial_state",
    "quat_from_rotorpy",
    "quat_to_rotorpy",
    "rate_setpoint",
    "state_from_rotorpy",
    "state_to_rotorpy",
    "suggested_config",
    "vehicle_params",
]

_PAPER_MASS = VehicleParams.mass  # kg: the vehicle MPPIConfig() is tuned for (paper Table I)
_FLAT_KEYS = ("x", "x_dot", "x_ddot", "x_dddot", "x_ddddot")


# ------------------------------------------------------------------ states and quaternions


def quat_from_rotorpy(q_xyzw) -> np.ndarray:
    """RotorPy's scalar-last quaternion [x, y, z, w] (..., 4) as quadmppi's [w, x, y, z].

    Both describe the same body→world rotation; only the order changes."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"q: shape {q.shape}: expected (..., 4) = [x, y, z, w]")
    return q[..., [3, 0, 1, 2]]


def quat_to_rotorpy(q_wxyz) -> np.ndarray:
    """quadmppi's scalar-first quaternion [w, x, y, z] (..., 4) as RotorPy's [x, y, z, w]."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"q: shape {q.shape}: expected (..., 4) = [w, x, y, z]")
    return q[..., [1, 2, 3, 0]]


def _vec3(state: Mapping, key: str, what: str) -> np.ndarray:
    if key not in state:
        raise ValueError(f"{what}: key {key!r} missing; expected keys x, v, q, w")
    v = np.asarray(state[key], dtype=np.float64)
    n = 4 if key == "q" else 3
    if v.shape != (n,):
        raise ValueError(f"{what}[{key!r}]: shape {v.shape}, expected ({n},)")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{what}[{key!r}] = {v.tolist()}: contains NaN or inf")
    return v


def state_from_rotorpy(state: Mapping) -> np.ndarray:
    """RotorPy's state dict {x, v, q [x,y,z,w], w} as quadmppi's (13,) state [p, q(wxyz), v, ω].

    p = x (world, z up), v = v (world), ω = w (body): copied; q reordered to scalar first and
    renormalised (RotorPy renormalises after each step; a noisy motion-capture estimate may
    not be unit). ValueError for a missing key, a wrong shape, NaN/inf or a zero quaternion."""
    x = _vec3(state, "x", "state")
    v = _vec3(state, "v", "state")
    q = _vec3(state, "q", "state")
    w = _vec3(state, "w", "state")
    n = float(np.linalg.norm(q))
    if n < 1e-6:
        raise ValueError(f"state['q'] = {q.tolist()}: not a rotation (norm {n:.3g}); expected a unit [x, y, z, w]")
    return np.concatenate([x, quat_from_rotorpy(q / n), v, w])


def state_to_rotorpy(x: np.ndarray) -> dict[str, np.ndarray]:
    """quadmppi's (13,) state as RotorPy's {x, v, q [x,y,z,w], w}: the inverse of
    `state_from_rotorpy` (exact for a unit quaternion)."""
    s = np.asarray(x, dtype=np.float64)
    if s.shape != (13,):
        raise ValueError(f"state: shape {s.shape}, expected (13,) = [p, q(wxyz), v, ω]")
    return {"x": s[0:3].copy(), "v": s[7:10].copy(), "q": quat_to_rotorpy(s[3:7]), "w": s[10:13].copy()}


# ------------------------------------------------------------------ the vehicle


def _param(quad_params: Mapping, key: str, lo: float = 0.0, strict: bool = True) -> float:
    if key not in quad_params:
        raise ValueError(f"quad_params: key {key!r} missing (see rotorpy/vehicles/*_params.py)")
    v = quad_params[key]
    ok = isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or (v <= lo if strict else v < lo):
        raise ValueError(f"quad_params[{key!r}] = {v!r}: must be a finite number {'>' if strict else '>='} {lo:g}")
    return float(v)


def _rotor_layout(quad_params: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """(positions (4, 3) [m], directions (4,)) in RotorPy's order, checked to be an X quad
    whose yaw torques have the signs of quadmppi's Γ (eq. 11)."""
    if quad_params.get("num_rotors") != 4:
        raise ValueError(f"quad_params['num_rotors'] = {quad_params.get('num_rotors')!r}: must be 4 (a quadrotor)")
    pos = quad_params.get("rotor_pos")
    if not isinstance(pos, Mapping) or len(pos) != 4:
        raise ValueError(f"quad_params['rotor_pos'] = {pos!r}: must map 4 rotor names to positions (3,) [m]")
    r = np.array([np.asarray(p, dtype=np.float64) for p in pos.values()])
    if r.shape != (4, 3) or not np.all(np.isfinite(r)):
        raise ValueError(f"quad_params['rotor_pos']: positions of shape {r.shape}, expected 4 finite (3,) vectors")
    d = np.asarray(quad_params.get("rotor_directions"), dtype=np.float64)
    if d.shape != (4,) or not np.all(np.abs(d) == 1.0):
        raise ValueError(f"quad_params['rotor_directions'] = {quad_params.get('rotor_directions')!r}: "
                         "must be 4 entries of ±1")
    arms = np.linalg.norm(r[:, :2], axis=1)
    l = float(arms.mean())
    s = l / math.sqrt(2.0)
    x_layout = (np.all(np.abs(r[:, 2]) <= 1e-3 * l) and np.allclose(np.abs(r[:, :2]), s, rtol=1e-3)
                and len({(bool(a > 0), bool(b > 0)) for a, b in r[:, :2]}) == 4)
    if not x_layout:
        raise ValueError(f"quad_params['rotor_pos'] = {r.tolist()}: must be an X quad, rotors at (±l/√2, ±l/√2, 0) "
                         "(quadmppi's allocation Γ, eq. 11)")
    # Γ: the front-left (+x, +y) and rear-right rotors turn the body +z, the other two −z.
    diag = np.sign(r[:, 0] * r[:, 1])  # +1 for front-left and rear-right
    if not np.all(d == diag):
        raise ValueError(f"quad_params['rotor_directions'] = {d.tolist()}: the rotors at (+x, +y) and (−x, −y) must "
                         "have +1 (yaw torque +z), the other two −1, as in quadmppi's Γ (eq. 11)")
    return r, d


def vehicle_params(quad_params: Mapping, *, omega_xy_max: float = 10.0, omega_z_max: float = 2.0,
                   aero: bool = True) -> VehicleParams:
    """A RotorPy vehicle parameter dict (``rotorpy.vehicles.*_params.quad_params``) as `VehicleParams`.

        mass         = mass                              [kg]
        inertia      = (Ixx, Iyy, Izz)                   [kg m²]  (Ixy = Ixz = Iyz must be 0)
        arm_length   = ‖rotor_pos[i][:2]‖                [m]      (an X quad; all four equal)
        c_tf         = k_m / k_eta                       [m]      (rotor torque T k_m/k_eta per thrust T)
        t_min, t_max = k_eta rotor_speed_min², k_eta rotor_speed_max²   [N per rotor]
        drag_linear  = 4 k_d Ω_h,  Ω_h = √(m g / (4 k_eta))   [N s/m]   (aero only)
        drag_quadratic = (c_Dx + c_Dy) / 2               [N s²/m²] (aero only)

    Rotor thrust is k_eta Ω² in RotorPy, so the per-rotor limits follow from the rotor speed
    limits; its yaw torque is k_m Ω² = (k_m/k_eta) T. RotorPy's aerodynamics (``aero=True``)
    add per rotor the H-force −Ω diag(k_d, k_d, k_z) v_air (body) and at the centre the
    parasitic drag −‖v_air‖ diag(c_Dx, c_Dy, c_Dz) v_air: the model's isotropic drag
    −(k₁ + k₂‖v‖) v takes their horizontal coefficients with the four rotors at hover speed
    Ω_h. What that leaves out (the vertical coefficients, rotor speed away from hover, the
    translational lift k_h, flapping k_flap) is the disturbance observer's to estimate.
    ``aero=False`` (a RotorPy vehicle without aerodynamics): no drag.
    RotorPy has no body-rate limits: ``omega_xy_max``, ``omega_z_max`` [rad/s] bound what MPPI
    commands (defaults: Table I's). g is 9.81 m/s² in both. ValueError names a bad field.
    """
    mass = _param(quad_params, "mass")
    inertia = tuple(_param(quad_params, k) for k in ("Ixx", "Iyy", "Izz"))
    for k in ("Ixy", "Ixz", "Iyz"):
        v = float(quad_params.get(k, 0.0))
        if abs(v) > 1e-6 * min(inertia):
            raise ValueError(f"quad_params[{k!r}] = {v!r}: must be 0 (the rollout model takes a diagonal inertia)")
    r, _ = _rotor_layout(quad_params)
    k_eta = _param(quad_params, "k_eta")
    k_m = _param(quad_params, "k_m")
    w_min = _param(quad_params, "rotor_speed_min", strict=False)
    w_max = _param(quad_params, "rotor_speed_max")
    if w_min >= w_max:
        raise ValueError(f"quad_params['rotor_speed_min'] = {w_min!r}: must be < rotor_speed_max = {w_max!r}")
    if not isinstance(aero, bool):
        raise ValueError(f"aero = {aero!r}: must be True or False")
    drag_linear = drag_quadratic = 0.0
    if aero:
        k_d = _param(quad_params, "k_d", strict=False) if "k_d" in quad_params else 0.0
        c_dx = _param(quad_params, "c_Dx", strict=False) if "c_Dx" in quad_params else 0.0
        c_dy = _param(quad_params, "c_Dy", strict=False) if "c_Dy" in quad_params else 0.0
        omega_hover = math.sqrt(mass * GRAVITY / (4.0 * k_eta))
        drag_linear = 4.0 * k_d * omega_hover
        drag_quadratic = 0.5 * (c_dx + c_dy)
    return VehicleParams(
        mass=mass, arm_length=float(np.linalg.norm(r[:, :2], axis=1).mean()), c_tf=k_m / k_eta, inertia=inertia,
        t_min=k_eta * w_min * w_min, t_max=k_eta * w_max * w_max, omega_xy_max=omega_xy_max,
        omega_z_max=omega_z_max, drag_linear=drag_linear, drag_quadratic=drag_quadratic,
    )


@dataclass(frozen=True, eq=False)
class RotorPyVehicle:
    """What RotorPy's ``cmd_ctbr`` branch computes with: m, J, k_w, k_eta, τ_m and its allocation.

    ``f_to_TM`` is RotorPy's matrix [F, τ] = A T, built as ``Multirotor`` builds it (rows: 1;
    (r_i × e_z)_x, (r_i × e_z)_y; (k_m/k_eta) dir_i), ``TM_to_f`` its inverse."""

    mass: float  # kg
    inertia: np.ndarray  # (3, 3) kg m²
    k_w: float  # 1/s, RotorPy's body-rate P gain (``quad_params.get('k_w', 1)``, as Multirotor reads it)
    k_eta: float  # N/(rad/s)²
    tau_m: float  # s, RotorPy's motor time constant
    f_to_TM: np.ndarray  # (4, 4)
    TM_to_f: np.ndarray  # (4, 4)

    @classmethod
    def from_params(cls, quad_params: Mapping) -> "RotorPyVehicle":
        r, d = _rotor_layout(quad_params)
        k_eta = _param(quad_params, "k_eta")
        ez = np.array([0.0, 0.0, 1.0])
        arms = np.array([np.cross(ri, ez)[:2] for ri in r]).T  # (2, 4)
        a = np.vstack([np.ones((1, 4)), arms, (_param(quad_params, "k_m") / k_eta * d).reshape(1, 4)])
        names = (("Ixx", "Ixy", "Ixz"), ("Ixy", "Iyy", "Iyz"), ("Ixz", "Iyz", "Izz"))
        j = np.array([[float(quad_params.get(k, 0.0)) for k in row] for row in names])
        k_w = float(quad_params.get("k_w", 1.0))
        if not (math.isfinite(k_w) and k_w > 0):
            raise ValueError(f"quad_params['k_w'] = {k_w!r}: must be a finite number > 0 (RotorPy's body-rate gain)")
        return cls(_param(quad_params, "mass"), j, k_w, k_eta, _param(quad_params, "tau_m", strict=False), a,
                   np.linalg.inv(a))


def rate_setpoint(w_mppi: np.ndarray, w: np.ndarray, k_w: float, time_constant: float | None) -> np.ndarray:
    """The ``cmd_w`` that makes RotorPy's rate loop ω̇ = k_w (w_cmd − ω) respond to MPPI's rate
    w_mppi as a first-order lag of time constant τ = ``time_constant`` [s]:

        w_cmd = ω + (w_mppi − ω) / (k_w τ)   ⇒   ω̇ = (w_mppi − ω) / τ

    (RotorPy's gain k_w is replaced by 1/τ). ``time_constant=None``: w_cmd = w_mppi."""
    w_mppi = np.asarray(w_mppi, dtype=np.float64)
    if time_constant is None:
        return w_mppi.copy()
    w = np.asarray(w, dtype=np.float64)
    return w + (w_mppi - w) / (k_w * time_constant)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of scalar-first quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def control_dict(thrust: float, w_cmd: np.ndarray, x: np.ndarray, rp: RotorPyVehicle, period: float) -> dict:
    """RotorPy's control dict for collective thrust F = ``thrust`` [N] and the rate set point
    ``w_cmd`` [rad/s, body] at the quadmppi state x (13,), with every key ``SE3Control`` returns:

        cmd_thrust = F,  cmd_w = w_cmd           what ``cmd_ctbr`` reads
        cmd_moment = J k_w (w_cmd − ω)           RotorPy's own ``cmd_ctbr`` rate loop, so that
        cmd_motor_thrusts = TM_to_f [F, τ]       these two are what RotorPy computes from
        cmd_motor_speeds = sign(T) √(|T|/k_eta)  cmd_ctbr (before its rotor-speed clip)
        cmd_acc = F R e_z / m                    mass-normalised thrust vector, world
        cmd_v   = v + (cmd_acc − g e_z) T        the velocity one control period T on
        cmd_q   = q ⊗ exp(½ w_cmd T), [x,y,z,w]  the attitude one period on

    The last three are consistent with the command for logs and plots; MPPI is made for
    ``cmd_ctbr`` and is not an attitude or velocity controller."""
    x = np.asarray(x, dtype=np.float64)
    w_cmd = np.asarray(w_cmd, dtype=np.float64)
    q, v, w = x[3:7], x[7:10], x[10:13]
    moment = rp.inertia @ (rp.k_w * (w_cmd - w))
    thrusts = rp.TM_to_f @ np.concatenate([[thrust], moment])
    speeds = np.sign(thrusts) * np.sqrt(np.abs(thrusts) / rp.k_eta)
    qw, qx, qy, qz = q
    ez = np.array([2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)])
    acc = thrust * ez / rp.mass
    rot = w_cmd * period
    angle = float(np.linalg.norm(rot))
    dq = np.array([1.0, 0.0, 0.0, 0.0]) if angle < 1e-12 else np.concatenate(
        [[math.cos(0.5 * angle)], math.sin(0.5 * angle) * rot / angle])
    q_next = _quat_mul(q, dq)
    return {
        "cmd_motor_speeds": speeds,
        "cmd_motor_thrusts": thrusts,
        "cmd_thrust": float(thrust),
        "cmd_moment": moment,
        "cmd_q": quat_to_rotorpy(q_next / np.linalg.norm(q_next)),
        "cmd_w": w_cmd.copy(),
        "cmd_v": v + (acc - np.array([0.0, 0.0, GRAVITY])) * period,
        "cmd_acc": acc,
    }


# ------------------------------------------------------------------ the MPPI configuration


def suggested_config(quad_params: Mapping, base: MPPIConfig | None = None, *, control_period: float = 0.01,
                     rate_time_constant: float | None = 0.03) -> MPPIConfig:
    """`base` (default `MPPIConfig()`, tuned for the paper's 1.21 kg vehicle) fitted to a RotorPy vehicle.

    - Thrust entries scale with the vehicle: with s = m / 1.21 kg the thrust noise variance
      σ_F² becomes s² σ_F² (a newton is a different share of the hover thrust on a 30 g
      Crazyflie than on a 1.21 kg quad), the thrust input weights R_F, R_ΔF become R_F/s², so that
      the noise and cost of a given fraction of the hover thrust stay those of the tuned default.
    - The disturbance observer's thrust lag becomes RotorPy's motor time constant τ_m (the
      thrust k_eta Ω² follows Ω's first-order lag τ_m, to first order), and its rate-loop time
      constant ``rate_time_constant``: what `rate_setpoint` makes of RotorPy's loop (None:
      RotorPy's own 1/k_w, for a controller that sends MPPI's rates unchanged).
    - ``control_period`` [s]: 1/sim_rate of RotorPy's ``Environment`` (default 100 Hz).
    """
    base = base or MPPIConfig()
    rp = RotorPyVehicle.from_params(quad_params)
    s = rp.mass / _PAPER_MASS
    sigma = (base.sigma[0] * s * s, *base.sigma[1:])
    r = (base.R[0] / (s * s), *base.R[1:])
    rd = (base.R_delta[0] / (s * s), *base.R_delta[1:])
    tau_rate = 1.0 / rp.k_w if rate_time_constant is None else float(rate_time_constant)
    observer = base.observer.replace(thrust_lag=rp.tau_m, rate_time_constant=tau_rate)
    return base.replace(sigma=sigma, R=r, R_delta=rd, observer=observer, control_period=control_period)


# ------------------------------------------------------------------ trajectories


class RotorPyTrajectory(Trajectory):
    """A RotorPy trajectory (any object with ``update(t) -> flat_output`` dict) as a quadmppi `Trajectory`.

    ``flat(times)`` calls ``update(t)`` at each time and stacks x, x_dot, x_ddot, x_dddot,
    x_ddddot (world, z up: quadmppi's frame unchanged), yaw, yaw_dot and yaw_ddot (0 where
    the trajectory gives none); `Trajectory.sample` then adds q, ω and F by quadmppi's
    differential flatness (`reference.flatness`), for the vehicle mass it is asked for.

    ``period`` [s]: one loop, used by `max_speed` and by planners that look one period ahead;
    None: 1/freq of a RotorPy circle (``ThreeDCircularTraj`` with equal nonzero ``freq``),
    else 1 s. It does not change the reference."""

    def __init__(self, trajectory, period: float | None = None, name: str | None = None) -> None:
        if not callable(getattr(trajectory, "update", None)):
            raise ValueError(f"trajectory = {trajectory!r}: must have RotorPy's update(t) -> flat_output dict")
        self.rotorpy = trajectory
        self.name = name or type(trajectory).__name__
        if period is None:
            f = np.atleast_1d(np.asarray(getattr(trajectory, "freq", 0.0), dtype=np.float64))
            nz = f[f != 0.0]
            period = 1.0 / abs(float(nz[0])) if nz.size and np.allclose(np.abs(nz), abs(nz[0])) else 1.0
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise ValueError(f"period = {period!r}: must be a finite number > 0 [s]")
        self.period = float(period)

    def flat(self, times: np.ndarray) -> FlatOutput:
        n = len(times)
        pos = np.empty((5, n, 3))
        yaw = np.zeros((3, n))
        for i, t in enumerate(times):
            out = self.rotorpy.update(float(t))
            for k, key in enumerate(_FLAT_KEYS):
                if key not in out:
                    raise ValueError(f"flat_output at t = {t}: key {key!r} missing; expected {', '.join(_FLAT_KEYS)}")
                v = np.asarray(out[key], dtype=np.float64)
                if v.shape != (3,) or not np.all(np.isfinite(v)):
                    raise ValueError(f"flat_output[{key!r}] = {out[key]!r} at t = {t}: expected 3 finite numbers")
                pos[k, i] = v
            for k, key in enumerate(("yaw", "yaw_dot", "yaw_ddot")):
                yaw[k, i] = float(out.get(key, 0.0))
        return FlatOutput(pos[0], pos[1], pos[2], pos[3], pos[4], yaw[0], yaw[1], yaw[2])


class FlatOutputs:
    """A quadmppi `Trajectory` as a RotorPy trajectory: ``update(t)`` returns RotorPy's flat
    output dict (x, x_dot, x_ddot, x_dddot, x_ddddot, yaw, yaw_dot, yaw_ddot), so that RotorPy's
    ``Environment`` and its own controllers fly a quadmppi reference (no frame change: both
    are world z up). `as_trajectory` unwraps it again."""

    def __init__(self, trajectory: Trajectory) -> None:
        if not isinstance(trajectory, Trajectory):
            raise ValueError(f"trajectory = {trajectory!r}: must be a quadmppi Trajectory")
        self.trajectory = trajectory

    def update(self, t: float) -> dict:
        p, v, a, j, s, yaw, yaw_rate, yaw_acc = self.trajectory.flat(np.array([float(t)]))
        return {"x": p[0], "x_dot": v[0], "x_ddot": a[0], "x_dddot": j[0], "x_ddddot": s[0],
                "yaw": float(yaw[0]), "yaw_dot": float(yaw_rate[0]), "yaw_ddot": float(yaw_acc[0])}


def as_trajectory(trajectory) -> Trajectory:
    """A quadmppi `Trajectory` as it is (unwrapped from `FlatOutputs`), a RotorPy trajectory
    wrapped in `RotorPyTrajectory`."""
    if isinstance(trajectory, FlatOutputs):
        return trajectory.trajectory
    if isinstance(trajectory, Trajectory):
        return trajectory
    return RotorPyTrajectory(trajectory)


def initial_state(trajectory, quad_params: Mapping, t: float = 0.0) -> dict[str, np.ndarray]:
    """A RotorPy ``initial_state`` dict on the reference at time t [s]: the reference's position,
    velocity, attitude and body rates (by flatness, for the vehicle's mass), no wind, and the
    four rotors at the speed Ω = √(F / (4 k_eta)) that gives the reference thrust F (the hover
    speed √(m g / (4 k_eta)) in level flight)."""
    traj = as_trajectory(trajectory)
    ref = traj.sample(t, mass=_param(quad_params, "mass"))
    rotor = math.sqrt(float(ref.thrust[0]) / (4.0 * _param(quad_params, "k_eta")))
    return {**state_to_rotorpy(ref.state[0]), "wind": np.zeros(3), "rotor_speeds": np.full(4, rotor)}


# ------------------------------------------------------------------ the controller


class MPPIRotorPyController:
    """quadmppi's `MPPIController` with RotorPy's controller interface.

    ``update(t, state, flat_output)`` converts RotorPy's state (`state_from_rotorpy`), runs one
    MPPI iteration on the reference ``trajectory`` (a RotorPy trajectory, wrapped in
    `RotorPyTrajectory`, or a quadmppi `Trajectory`) and returns `control_dict` for
    ``control_abstraction="cmd_ctbr"``. MPPI plans over a horizon, so it needs the trajectory
    itself, not just the flat output at t: give the controller the trajectory the
    ``Environment`` flies. ``flat_output`` is checked against it (``check_reference``: a
    ValueError if the positions differ by more than 1 mm).

    Built from RotorPy's ``quad_params``: ``vehicle`` defaults to `vehicle_params`
    (``omega_xy_max``, ``omega_z_max``, ``aero`` passed on), ``config`` to `suggested_config`;
    ``controller`` reuses an already built `MPPIController` (its kernels compiled) instead.
    A call with t not after the previous one (a new run) resets the controller at that state.
    ``last_command`` is MPPI's last `Command` (before `rate_setpoint`).

    Which RotorPy vehicle: both shipped quadrotors fly with the defaults (`suggested_config`,
    ``rate_time_constant=0.03``). The Hummingbird (0.5 kg, thrust/weight 10, 5 ms motors) is
    the closer match to the paper's vehicle and MPPI's model; the Crazyflie (30 g,
    thrust/weight 1.95, 72 ms motors) needs the mass-scaled thrust noise of `suggested_config`
    and has little thrust margin for fast manoeuvres.
    """

    def __init__(self, quad_params: Mapping, trajectory, config: MPPIConfig | None = None, *,
                 vehicle: VehicleParams | None = None, controller=None, rate_time_constant: float | None = 0.03,
                 omega_xy_max: float = 10.0, omega_z_max: float = 2.0, aero: bool = True,
                 check_reference: bool = True) -> None:
        if rate_time_constant is not None and not (
                isinstance(rate_time_constant, (int, float)) and math.isfinite(rate_time_constant)
                and rate_time_constant > 0):
            raise ValueError(f"rate_time_constant = {rate_time_constant!r}: must be None or a finite number > 0 [s]")
        self.rotorpy_vehicle = RotorPyVehicle.from_params(quad_params)
        if controller is not None:
            self.mppi = controller
        else:
            veh = vehicle or vehicle_params(quad_params, omega_xy_max=omega_xy_max, omega_z_max=omega_z_max,
                                            aero=aero)
            cfg = config or suggested_config(quad_params, rate_time_constant=rate_time_constant)
            self.mppi = MPPIController(veh, cfg)
        self.vehicle: VehicleParams = self.mppi.vehicle
        self.config: MPPIConfig = self.mppi.config
        self.trajectory = as_trajectory(trajectory)
        self.rate_time_constant = rate_time_constant
        self.check_reference = check_reference
        self.last_command: Command | None = None
        self._t_last: float | None = None

    def reset(self) -> None:
        """Forget the last run: the next `update` starts the controller afresh."""
        self._t_last = None
        self.last_command = None

    def update(self, t: float, state: Mapping, flat_output: Mapping) -> dict:
        """RotorPy's controller call: the control dict (`control_dict`) for time t [s] and ``state``."""
        t = float(t)
        x = state_from_rotorpy(state)
        if self.check_reference and flat_output is not None and "x" in flat_output:
            p_ref = self.trajectory.flat(np.array([t]))[0][0]
            off = float(np.linalg.norm(np.asarray(flat_output["x"], dtype=np.float64) - p_ref))
            if off > 1e-3:
                raise ValueError(f"flat_output['x'] at t = {t:g} s is {off:.3g} m from the controller's trajectory: "
                                 "give MPPIRotorPyController the trajectory the Environment flies")
        if self._t_last is None or t <= self._t_last:
            self.mppi.reset(x, t)
        self._t_last = t
        cmd = self.mppi.step(t, x, self.trajectory)
        self.last_command = cmd
        w_cmd = rate_setpoint(cmd.body_rates, x[10:13], self.rotorpy_vehicle.k_w, self.rate_time_constant)
        return control_dict(cmd.thrust, w_cmd, x, self.rotorpy_vehicle, self.config.control_period)
