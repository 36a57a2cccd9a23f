"""The simulated quadrotor ("plant"): higher fidelity than the controller's rollout model.

What runs every plant step (default dt = 1 ms), in this order:

1. PX4-like body-rate PID (RateControl.cpp structure, SI units):
   e = ω_d − ω,  α = P e + i − D ω̇_f,  τ_d = J α + ω × Jω,
   where i is the integrator (itself the term I ∫e, clamped to ±rate_i_limit, with PX4's
   i-factor 1 − (e / 400°/s)² and no integration into a saturated torque direction) and
   ω̇_f is the finite-difference angular acceleration low-passed at `rate_d_cutoff`.
2. Mixer Γ⁻¹ with PX4's sequential desaturation ("airmode" for roll/pitch): roll/pitch
   torque is kept first (the collective is shifted to fit it), then collective, then yaw
   (reduced to fit, with 15 % headroom above t_max), then the collective is only reduced
   if a rotor is still above t_max; finally every setpoint is clipped to [t_min, t_max].
3. First-order motor lag per rotor, T' = (T_sp − T)/τ_m, discretised exactly:
   T(s) = T_sp + (T₀ − T_sp) e^{−s/τ_m} over the step (also at the RK4 stage times).
4. Rigid body, eq. 6 with the wrench of the *actual* rotor thrusts [F, τ] = Γ T and
   linear drag: ṗ = v, q̇ = ½ q ⊗ (0, ω), v̇ = (F R e_z − k (v − w)) / m − g e_z,
   ω̇ = J⁻¹ (τ − ω × Jω); classical RK4, quaternion renormalised after each step.

One call of the Numba kernel `plant_advance` runs n plant steps, so a 100 Hz controller
costs one compiled call per period. `Plant` wraps the kernel with the command-delay FIFO
and the state-estimate noise.
"""
from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..command import Command
from ..model.dynamics import axpy, quat_rate
from ..vehicle import VehicleParams

# ---------------------------------------------------------------------------- parameters


def _finite(name: str, value, lo: float = 0.0, strict: bool = False, what: str = "") -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > lo if strict else value >= lo)
    if not ok:
        rel = ">" if strict else ">="
        raise ValueError(f"{name} = {value!r}: must be a finite number {rel} {lo:g}{what}")
    return float(value)


def _triple(name: str, value, lo: float = 0.0, allow_negative: bool = False) -> tuple[float, float, float]:
    try:
        vals = tuple(value)
    except TypeError:
        vals = ()
    if len(vals) != 3:
        raise ValueError(f"{name} = {value!r}: must be 3 numbers (x, y, z)")
    out = []
    for i, v in enumerate(vals):
        if allow_negative:
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise ValueError(f"{name}[{i}] = {v!r}: must be a finite number")
            out.append(float(v))
        else:
            out.append(_finite(f"{name}[{i}]", v, lo))
    return tuple(out)  # type: ignore[return-value]


@dataclass(frozen=True)
class PlantParams:
    """Parameters of the simulated quadrotor; defaults and their reasons in docs/plant.md."""

    vehicle: VehicleParams = field(default_factory=VehicleParams.paper_sim)  # true m, J, l, c_tf, rotor limits
    dt: float = 0.001  # s, plant integration step (1 kHz, PX4's rate-loop rate)
    motor_time_constant: float = 0.03  # s, first-order rotor thrust lag (0 = ideal motors)
    rate_p: tuple[float, float, float] = (50.0, 50.0, 30.0)  # 1/s, rate error → angular acceleration
    rate_i: tuple[float, float, float] = (5.0, 5.0, 2.0)  # 1/s², integral gain
    rate_d: tuple[float, float, float] = (0.8, 0.8, 0.5)  # -, gain on filtered ω̇ (derivative on measurement)
    rate_i_limit: tuple[float, float, float] = (30.0, 30.0, 5.0)  # rad/s², clamp on the integral term I∫e
    rate_d_cutoff: float = 30.0  # Hz, low-pass on ω̇ for the D term (PX4 IMU_DGYRO_CUTOFF)
    drag_coefficient: float = 0.04  # N s/m, linear drag force −k (v − wind)
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, world frame
    position_noise_std: float = 0.0  # m, per axis, on the state estimate
    velocity_noise_std: float = 0.0  # m/s, per axis
    attitude_noise_std: float = 0.0  # rad, per body axis (small rotation applied to q)
    rate_noise_std: float = 0.0  # rad/s, per axis
    command_delay: float = 0.0  # s, transport delay of commands (rounded to whole dt)

    def __post_init__(self) -> None:
        if not isinstance(self.vehicle, VehicleParams):
            raise ValueError(f"vehicle = {self.vehicle!r}: must be a VehicleParams")
        _finite("dt", self.dt, 0.0, strict=True)
        if self.dt > 0.01:
            raise ValueError(f"dt = {self.dt!r}: must be <= 0.01 s (the plant runs at least at 100 Hz)")
        _finite("motor_time_constant", self.motor_time_constant, 0.0)
        for name in ("rate_p", "rate_i", "rate_d", "rate_i_limit"):
            object.__setattr__(self, name, _triple(name, getattr(self, name)))
        _finite("rate_d_cutoff", self.rate_d_cutoff, 0.0, strict=True, what=" Hz")
        _finite("drag_coefficient", self.drag_coefficient, 0.0, what=" N s/m")
        object.__setattr__(self, "wind", _triple("wind", self.wind, allow_negative=True))
        for name in ("position_noise_std", "velocity_noise_std", "attitude_noise_std", "rate_noise_std"):
            _finite(name, getattr(self, name), 0.0)
        _finite("command_delay", self.command_delay, 0.0, what=" s")
        for name in ("dt", "motor_time_constant", "rate_d_cutoff", "drag_coefficient", "command_delay",
                     "position_noise_std", "velocity_noise_std", "attitude_noise_std", "rate_noise_std"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def replace(self, **changes) -> "PlantParams":
        return dataclasses.replace(self, **changes)

    @property
    def has_noise(self) -> bool:
        return any(s > 0.0 for s in (self.position_noise_std, self.velocity_noise_std,
                                     self.attitude_noise_std, self.rate_noise_std))

    def as_array(self) -> np.ndarray:
        """Packed float64 vector for `plant_advance`; layout in the `S_*` slots."""
        v = self.vehicle
        tau = self.motor_time_constant
        e_half = math.exp(-0.5 * self.dt / tau) if tau > 0.0 else 0.0
        e_full = math.exp(-self.dt / tau) if tau > 0.0 else 0.0
        a_d = 1.0 - math.exp(-2.0 * math.pi * self.rate_d_cutoff * self.dt)
        gamma = v.allocation
        out = np.zeros(S_SIZE)
        out[S_MASS] = v.mass
        out[S_J:S_J + 3] = v.inertia
        out[S_TMIN] = v.t_min
        out[S_TMAX] = v.t_max
        out[S_G] = v.gravity
        out[S_DT] = self.dt
        out[S_EHALF] = e_half
        out[S_EFULL] = e_full
        out[S_KP:S_KP + 3] = self.rate_p
        out[S_KI:S_KI + 3] = self.rate_i
        out[S_KD:S_KD + 3] = self.rate_d
        out[S_ILIM:S_ILIM + 3] = self.rate_i_limit
        out[S_DALPHA] = a_d
        out[S_DRAG] = self.drag_coefficient
        out[S_WIND:S_WIND + 3] = self.wind
        out[S_GAMMA:S_GAMMA + 16] = gamma.ravel()
        out[S_GINV:S_GINV + 16] = np.linalg.inv(gamma).ravel()
        return out


# Slots of PlantParams.as_array().
S_MASS, S_J, S_TMIN, S_TMAX, S_G, S_DT, S_EHALF, S_EFULL = 0, 1, 4, 5, 6, 7, 8, 9
S_KP, S_KI, S_KD, S_ILIM = 10, 13, 16, 19
S_DALPHA, S_DRAG, S_WIND = 22, 23, 24
S_GAMMA = 27  # Γ, 16 entries row-major: [F, τx, τy, τz] = Γ T
S_GINV = 43  # Γ⁻¹, 16 entries row-major
S_SIZE = 59

YAW_HEADROOM = 0.15  # PX4: yaw may use t_max + 15 % of the range before the collective is cut
I_FACTOR_RATE = math.radians(400.0)  # PX4: integration fades out as (e / 400°/s)² → 1

# ---------------------------------------------------------------------------- kernels

_inl = njit(cache=True, inline="always")


@_inl
def _desaturation_gain(T, d, lo, hi):
    """PX4 computeDesaturationGain: k such that T + k d best fits [lo, hi] (k_min + k_max)."""
    k_min = 0.0
    k_max = 0.0
    for i in range(4):
        if abs(d[i]) < 1e-12:
            continue
        if T[i] < lo:
            k = (lo - T[i]) / d[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
        if T[i] > hi:
            k = (hi - T[i]) / d[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
    return k_min + k_max


@_inl
def _desaturate(T, d, lo, hi, reduce_only):
    """PX4 desaturateActuators along d; `reduce_only` allows only k <= 0 (d = collective)."""
    k = _desaturation_gain(T, d, lo, hi)
    if reduce_only and k > 0.0:
        return
    for i in range(4):
        T[i] += k * d[i]
    k = _desaturation_gain(T, d, lo, hi)  # non-zero only if the spread exceeds hi − lo
    if reduce_only and k > 0.0:
        return
    for i in range(4):
        T[i] += 0.5 * k * d[i]


@njit(cache=True)
def mix(P, f, tx, ty, tz, out):
    """Rotor thrust setpoints for the wrench (f, τ) with PX4-style saturation handling.

    T = Γ⁻¹[f, τx, τy, 0], desaturated along the collective column (roll/pitch kept);
    + yaw column τz, desaturated along the yaw column with hi = t_max + 15 % (t_max − t_min);
    then desaturated along the collective, reduce only; finally clipped to [t_min, t_max].
    Writes `out` (4,).
    """
    g = S_GINV
    lo = P[S_TMIN]
    hi = P[S_TMAX]
    col_f = (P[g + 0], P[g + 4], P[g + 8], P[g + 12])
    col_z = (P[g + 3], P[g + 7], P[g + 11], P[g + 15])
    for i in range(4):
        out[i] = P[g + 4 * i] * f + P[g + 4 * i + 1] * tx + P[g + 4 * i + 2] * ty
    _desaturate(out, col_f, lo, hi, False)
    for i in range(4):
        out[i] += col_z[i] * tz
    _desaturate(out, col_z, lo, hi + YAW_HEADROOM * (hi - lo), False)
    _desaturate(out, col_f, lo, hi, True)
    for i in range(4):
        out[i] = min(max(out[i], lo), hi)


@_inl
def _wrench(P, t1, t2, t3, t4):
    """[F, τx, τy, τz] = Γ T."""
    a = S_GAMMA
    return (
        P[a + 0] * t1 + P[a + 1] * t2 + P[a + 2] * t3 + P[a + 3] * t4,
        P[a + 4] * t1 + P[a + 5] * t2 + P[a + 6] * t3 + P[a + 7] * t4,
        P[a + 8] * t1 + P[a + 9] * t2 + P[a + 10] * t3 + P[a + 11] * t4,
        P[a + 12] * t1 + P[a + 13] * t2 + P[a + 14] * t3 + P[a + 15] * t4,
    )


@_inl
def _derivative(P, x, w):
    """ẋ of the rigid body with wrench w = (F, τx, τy, τz) and linear drag."""
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    wx, wy, wz = x[10], x[11], x[12]
    m = P[S_MASS]
    jx, jy, jz = P[S_J], P[S_J + 1], P[S_J + 2]
    k = P[S_DRAG]
    ex = 2.0 * (qx * qz + qw * qy)
    ey = 2.0 * (qy * qz - qw * qx)
    ez = 1.0 - 2.0 * (qx * qx + qy * qy)
    f = w[0]
    hx, hy, hz = jx * wx, jy * wy, jz * wz  # Jω
    dqw, dqx, dqy, dqz = quat_rate(qw, qx, qy, qz, wx, wy, wz)
    return (
        x[7],
        x[8],
        x[9],
        dqw,
        dqx,
        dqy,
        dqz,
        (f * ex - k * (x[7] - P[S_WIND])) / m,
        (f * ey - k * (x[8] - P[S_WIND + 1])) / m,
        (f * ez - k * (x[9] - P[S_WIND + 2])) / m - P[S_G],
        (w[1] - (wy * hz - wz * hy)) / jx,
        (w[2] - (wz * hx - wx * hz)) / jy,
        (w[3] - (wx * hy - wy * hx)) / jz,
    )


@njit(cache=True)
def plant_advance(P, x, rotors, rate_int, rate_prev, rate_dfilt, cmd, n_steps, trace, offset):
    """Advance the plant by `n_steps` plant steps with the command held; all arrays in place.

    trace (m, 3) receives the position after each plant step at rows offset … offset+n_steps−1
    (the 1 kHz path that collision checking needs).

    P: PlantParams.as_array(); x (13,) body state; rotors (4,) actual rotor thrusts [N];
    rate_int (3,) integral term I∫e [rad/s²]; rate_prev (3,) ω of the previous step;
    rate_dfilt (3,) low-passed ω̇ [rad/s²]; cmd (4,) = [F, ωx_d, ωy_d, ωz_d].
    """
    dt = P[S_DT]
    eh = P[S_EHALF]
    ef = P[S_EFULL]
    a_d = P[S_DALPHA]
    jx, jy, jz = P[S_J], P[S_J + 1], P[S_J + 2]
    sp = np.empty(4)
    for step in range(n_steps):
        wx, wy, wz = x[10], x[11], x[12]
        w = (wx, wy, wz)
        # --- rate controller (PX4 RateControl::update, output in SI torque) ---
        for i in range(3):
            raw = (w[i] - rate_prev[i]) / dt
            rate_dfilt[i] += a_d * (raw - rate_dfilt[i])
            rate_prev[i] = w[i]
        e0 = cmd[1] - wx
        e1 = cmd[2] - wy
        e2 = cmd[3] - wz
        a0 = P[S_KP] * e0 + rate_int[0] - P[S_KD] * rate_dfilt[0]
        a1 = P[S_KP + 1] * e1 + rate_int[1] - P[S_KD + 1] * rate_dfilt[1]
        a2 = P[S_KP + 2] * e2 + rate_int[2] - P[S_KD + 2] * rate_dfilt[2]
        hx, hy, hz = jx * wx, jy * wy, jz * wz
        td0 = jx * a0 + (wy * hz - wz * hy)
        td1 = jy * a1 + (wz * hx - wx * hz)
        td2 = jz * a2 + (wx * hy - wy * hx)
        # --- mixer ---
        mix(P, cmd[0], td0, td1, td2, sp)
        ach = _wrench(P, sp[0], sp[1], sp[2], sp[3])
        # --- integrator with PX4 anti-windup ---
        td = (td0, td1, td2)
        e = (e0, e1, e2)
        for i in range(3):
            tol = 1e-9 * (1.0 + abs(td[i]))
            if e[i] > 0.0 and ach[i + 1] < td[i] - tol:
                continue  # positive torque saturated: do not integrate further up
            if e[i] < 0.0 and ach[i + 1] > td[i] + tol:
                continue
            r = e[i] / I_FACTOR_RATE
            fac = max(0.0, 1.0 - r * r)
            v = rate_int[i] + fac * P[S_KI + i] * e[i] * dt
            lim = P[S_ILIM + i]
            rate_int[i] = min(max(v, -lim), lim)
        # --- motors (exact first-order lag) and rigid body (RK4) ---
        t0 = (rotors[0], rotors[1], rotors[2], rotors[3])
        th = (sp[0] + (t0[0] - sp[0]) * eh, sp[1] + (t0[1] - sp[1]) * eh,
              sp[2] + (t0[2] - sp[2]) * eh, sp[3] + (t0[3] - sp[3]) * eh)
        t1 = (sp[0] + (t0[0] - sp[0]) * ef, sp[1] + (t0[1] - sp[1]) * ef,
              sp[2] + (t0[2] - sp[2]) * ef, sp[3] + (t0[3] - sp[3]) * ef)
        w0 = _wrench(P, t0[0], t0[1], t0[2], t0[3])
        wh = _wrench(P, th[0], th[1], th[2], th[3])
        w1 = _wrench(P, t1[0], t1[1], t1[2], t1[3])
        xs = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12])
        k1 = _derivative(P, xs, w0)
        k2 = _derivative(P, axpy(xs, 0.5 * dt, k1), wh)
        k3 = _derivative(P, axpy(xs, 0.5 * dt, k2), wh)
        k4 = _derivative(P, axpy(xs, dt, k3), w1)
        h = dt / 6.0
        for i in range(13):
            x[i] = xs[i] + h * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        n = 1.0 / math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
        for i in range(3, 7):
            x[i] *= n
        for i in range(4):
            rotors[i] = t1[i]
        for i in range(3):
            trace[offset + step, i] = x[i]


# ---------------------------------------------------------------------------- wrapper


def _command_array(command) -> np.ndarray:
    if isinstance(command, Command):
        u = command.as_array()
    else:
        u = np.asarray(command, dtype=np.float64).reshape(-1)
    if u.shape != (4,):
        raise ValueError(f"command: shape {u.shape}, expected a Command or (4,) = [F, ωx, ωy, ωz]")
    return u.astype(np.float64, copy=True)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b, scalar first."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


class Plant:
    """The simulated quadrotor: `reset`, then `step(command, duration)` per control period.

    Commands pass through a FIFO delayed by `command_delay` (rounded to whole plant steps);
    until the first command arrives the plant holds (thrust0, zero rates) from `reset`.
    """

    def __init__(self, params: PlantParams | None = None) -> None:
        self.params = params if params is not None else PlantParams()
        if not isinstance(self.params, PlantParams):
            raise ValueError(f"params = {self.params!r}: must be a PlantParams")
        self._P = self.params.as_array()
        self._delay_steps = int(round(self.params.command_delay / self.params.dt))
        self.reset(np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=np.float64))

    def reset(self, state0: np.ndarray, thrust0: float | None = None) -> None:
        """Set the body state, rotors at thrust0/4 each (default m g), rate loop at rest."""
        x = np.asarray(state0, dtype=np.float64).reshape(-1)
        if x.shape != (13,) or not np.all(np.isfinite(x)):
            raise ValueError(f"state0: expected a finite (13,) state, got shape {x.shape}")
        qn = float(np.linalg.norm(x[3:7]))
        if abs(qn - 1.0) > 1e-3:
            raise ValueError(f"state0: quaternion norm {qn:.6f}, expected a unit quaternion")
        veh = self.params.vehicle
        f0 = veh.hover_thrust if thrust0 is None else float(thrust0)
        if not math.isfinite(f0):
            raise ValueError(f"thrust0 = {thrust0!r}: must be finite")
        self._x = x.copy()
        self._x[3:7] /= qn
        self._rotors = np.full(4, min(max(f0 / 4.0, veh.t_min), veh.t_max))
        self._rate_int = np.zeros(3)
        self._rate_prev = self._x[10:13].copy()
        self._rate_dfilt = np.zeros(3)
        self._cmd = np.array([f0, 0.0, 0.0, 0.0])
        self._queue: collections.deque[tuple[int, np.ndarray]] = collections.deque()
        self._k = 0  # plant steps since reset
        self._trace = np.empty((0, 3))  # positions at each plant step of the last `step`

    def step(self, command, duration: float = 0.01) -> np.ndarray:
        """Send `command` (Command or [F, ωx, ωy, ωz]) and advance `duration` s; returns the state."""
        dt = self.params.dt
        n = int(round(duration / dt))
        if n < 1 or abs(n * dt - duration) > 1e-9 * max(1.0, duration):
            raise ValueError(f"duration = {duration!r}: must be a positive multiple of dt = {dt} s")
        self._queue.append((self._k + self._delay_steps, _command_array(command)))
        end = self._k + n
        if self._trace.shape[0] != n:
            self._trace = np.empty((n, 3))
        start = self._k
        while self._k < end:
            while self._queue and self._queue[0][0] <= self._k:
                self._cmd = self._queue.popleft()[1]
            nxt = self._queue[0][0] if self._queue else end
            m = min(end, nxt) - self._k
            plant_advance(self._P, self._x, self._rotors, self._rate_int, self._rate_prev,
                          self._rate_dfilt, self._cmd, m, self._trace, self._k - start)
            self._k += m
        return self._x.copy()

    @property
    def path(self) -> np.ndarray:
        """Positions after each plant step (1 kHz) of the last `step` call, (n, 3) copy."""
        return self._trace.copy()

    def measure(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """State estimate: the true state plus the configured Gaussian noise (attitude as a body rotation)."""
        x = self._x.copy()
        p = self.params
        if rng is None or not p.has_noise:
            return x
        z = rng.standard_normal(12)
        x[0:3] += p.position_noise_std * z[0:3]
        x[7:10] += p.velocity_noise_std * z[3:6]
        x[10:13] += p.rate_noise_std * z[9:12]
        dth = p.attitude_noise_std * z[6:9]
        ang = float(np.linalg.norm(dth))
        if ang > 0.0:
            dq = np.concatenate([[math.cos(0.5 * ang)], math.sin(0.5 * ang) * dth / ang])
            q = quat_mul(x[3:7], dq)
            x[3:7] = q / np.linalg.norm(q)
        return x

    @property
    def state(self) -> np.ndarray:
        """True body state (13,), a copy."""
        return self._x.copy()

    @property
    def rotor_thrusts(self) -> np.ndarray:
        """Actual rotor thrusts (4,) [N], a copy, in Γ's column order."""
        return self._rotors.copy()

    @property
    def rate_integrator(self) -> np.ndarray:
        """The rate loop's integral term I∫e (3,) [rad/s²], a copy."""
        return self._rate_int.copy()

    @property
    def t(self) -> float:
        """Simulated time since `reset` [s]."""
        return self._k * self.params.dt

    @property
    def applied_command(self) -> np.ndarray:
        """The command the rate loop currently acts on (after the delay FIFO), a copy."""
        return self._cmd.copy()

