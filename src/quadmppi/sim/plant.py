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
4. Rigid body, eq. 6 with the wrench of the *actual* rotor thrusts [F, τ] = Γ (η ⊙ T)
   (η the rotors' efficiencies) plus an external body torque, and aerodynamic drag on the
   air-relative velocity v_a = v − w: ṗ = v, q̇ = ½ q ⊗ (0, ω),
   v̇ = (F R e_z − (k₁ + k₂‖v_a‖) v_a + f_ext) / m − g e_z,  ω̇ = J⁻¹ (τ + τ_ext − ω × Jω);
   classical RK4, quaternion renormalised after each step.

What a real flight adds (`PlantParams` fields, presets in `sim.faults`): the true vehicle
≠ the controller's, rotor efficiencies, wind w = mean + Dryden turbulence + 1 − cos gusts
(`sim.wind`), linear and quadratic drag, a battery whose voltage scales the rotor thrust
(`sim.battery`), external force and torque, command delay, and the state estimate's noise,
bias and latency (`sim.estimator`).

One call of the Numba kernel `plant_advance` runs n plant steps, so a 100 Hz controller
costs one compiled call per period. `Plant` wraps the kernel with the command-delay FIFO
and the state estimate.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..command import Command
from ..model.dynamics import axpy, quat_rate
from ..validation import Params, bad, finite, instance, vector
from ..vehicle import VehicleParams
from .battery import Battery, battery_step
from .estimator import EstimateErrors, EstimatorParams
from .wind import Dryden, Gust, gust_velocity, initial_turbulence_state, pack_gusts, turbulence_key, turbulence_step, wind_axes

# ---------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class PlantParams(Params):
    """Parameters of the simulated quadrotor; defaults and their reasons in docs/plant.md,
    the faults a real flight adds in docs/faults.md (presets: `quadmppi.sim.faults`)."""

    vehicle: VehicleParams = field(default_factory=VehicleParams.paper_sim)  # true m, J, l, c_tf, rotor limits, drag
    dt: float = 0.001  # s, plant integration step (1 kHz, PX4's rate-loop rate)
    motor_time_constant: float = 0.03  # s, first-order rotor thrust lag (0 = ideal motors)
    rate_p: tuple[float, float, float] = (50.0, 50.0, 30.0)  # 1/s, rate error → angular acceleration
    rate_i: tuple[float, float, float] = (5.0, 5.0, 2.0)  # 1/s², integral gain
    rate_d: tuple[float, float, float] = (0.8, 0.8, 0.5)  # -, gain on filtered ω̇ (derivative on measurement)
    rate_i_limit: tuple[float, float, float] = (30.0, 30.0, 5.0)  # rad/s², clamp on the integral term I∫e
    rate_d_cutoff: float = 30.0  # Hz, low-pass on ω̇ for the D term (PX4 IMU_DGYRO_CUTOFF)
    drag_coefficient: float | None = None  # N s/m, linear drag −k₁ v_a; None = vehicle.drag_linear
    drag_quadratic: float | None = None  # N s²/m², quadratic drag −k₂‖v_a‖ v_a; None = vehicle.drag_quadratic
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, mean wind, world frame
    turbulence: Dryden | None = None  # Dryden turbulence on top of the mean wind (sim.wind)
    gusts: tuple[Gust, ...] = ()  # discrete 1 − cos gusts (sim.wind)
    rotor_efficiency: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # thrust / commanded, per rotor (Γ order)
    external_force: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N, constant, world frame (a tether, a payload)
    external_torque: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N m, constant, body frame (a CoG offset)
    battery: Battery | None = None  # None = an ideal supply; else the rotors' thrust follows its voltage (sim.battery)
    position_noise_std: float = 0.0  # m, per axis, white noise on the state estimate
    velocity_noise_std: float = 0.0  # m/s, per axis
    attitude_noise_std: float = 0.0  # rad, per body axis (small rotation applied to q)
    rate_noise_std: float = 0.0  # rad/s, per axis
    estimator: EstimatorParams = field(default_factory=EstimatorParams)  # coloured noise, bias, latency (sim.estimator)
    command_delay: float = 0.0  # s, transport delay of commands (rounded to whole dt)

    def __post_init__(self) -> None:
        def put(name, v):
            object.__setattr__(self, name, v)

        instance("vehicle", self.vehicle, VehicleParams)
        put("dt", finite("dt", self.dt, 0.0, 0.01, strict=True, unit="s (the plant runs at least at 100 Hz)"))
        put("motor_time_constant", finite("motor_time_constant", self.motor_time_constant, lo=0.0, unit="s"))
        for name in ("rate_p", "rate_i", "rate_d", "rate_i_limit"):
            put(name, vector(name, getattr(self, name), 3, lo=0.0))
        put("rate_d_cutoff", finite("rate_d_cutoff", self.rate_d_cutoff, lo=0.0, strict=True, unit="Hz"))
        for name, unit in (("drag_coefficient", "N s/m"), ("drag_quadratic", "N s²/m²")):
            if getattr(self, name) is not None:
                put(name, finite(name, getattr(self, name), lo=0.0, unit=unit))
        for name in ("wind", "external_force", "external_torque"):
            put(name, vector(name, getattr(self, name), 3))
        instance("turbulence", self.turbulence, Dryden, optional=True)
        gusts = tuple(self.gusts) if isinstance(self.gusts, (tuple, list)) else None
        if gusts is None or not all(isinstance(g, Gust) for g in gusts):
            raise bad("gusts", self.gusts, "must be a sequence of sim.wind.Gust")
        put("gusts", gusts)
        put("rotor_efficiency", vector("rotor_efficiency", self.rotor_efficiency, 4, lo=0.0, hi=2.0, strict=True))
        instance("battery", self.battery, Battery, optional=True)
        instance("estimator", self.estimator, EstimatorParams)
        for name in ("position_noise_std", "velocity_noise_std", "attitude_noise_std", "rate_noise_std"):
            put(name, finite(name, getattr(self, name), lo=0.0))
        put("command_delay", finite("command_delay", self.command_delay, 0.0, 1.0, unit="s"))

    # A plant's file is a fault file (sim/faults.py): `PlantParams.load` reads what `faults.load` reads.
    def to_dict(self) -> dict:
        import tomllib

        from . import faults

        return tomllib.loads(faults.dumps(self))

    def to_toml(self) -> str:
        from . import faults

        return faults.dumps(self)

    @classmethod
    def from_dict(cls, table, source: str = "", section: str = "") -> "PlantParams":
        from . import faults

        where = ": ".join(s for s in (source, section) if s) or "plant"
        return faults.from_dict(table, source=where)

    @property
    def linear_drag(self) -> float:
        """k₁ [N s/m]: `drag_coefficient`, or the vehicle's when None."""
        return self.vehicle.drag_linear if self.drag_coefficient is None else self.drag_coefficient

    @property
    def quadratic_drag(self) -> float:
        """k₂ [N s²/m²]: `drag_quadratic`, or the vehicle's when None."""
        return self.vehicle.drag_quadratic if self.drag_quadratic is None else self.drag_quadratic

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
        out[S_DRAG] = self.linear_drag
        out[S_WIND:S_WIND + 3] = self.wind
        out[S_GAMMA:S_GAMMA + 16] = gamma.ravel()
        out[S_GINV:S_GINV + 16] = np.linalg.inv(gamma).ravel()
        out[S_DRAG2] = self.quadratic_drag
        out[S_EFF:S_EFF + 4] = self.rotor_efficiency
        out[S_FEXT:S_FEXT + 3] = self.external_force
        out[S_TEXT:S_TEXT + 3] = self.external_torque
        if self.turbulence is not None:
            out[S_TURB] = 1.0
            out[S_W20] = self.turbulence.wind_at_6m
            out[S_ALT] = -1.0 if self.turbulence.altitude is None else self.turbulence.altitude
            out[S_VMIN] = self.turbulence.min_airspeed
            out[S_WAXES:S_WAXES + 9] = wind_axes(self.wind).ravel()
        out[S_BATT] = 0.0 if self.battery is None else 1.0
        return out


# Slots of PlantParams.as_array().
S_MASS, S_J, S_TMIN, S_TMAX, S_G, S_DT, S_EHALF, S_EFULL = 0, 1, 4, 5, 6, 7, 8, 9
S_KP, S_KI, S_KD, S_ILIM = 10, 13, 16, 19
S_DALPHA, S_DRAG, S_WIND = 22, 23, 24
S_GAMMA = 27  # Γ, 16 entries row-major: [F, τx, τy, τz] = Γ T
S_GINV = 43  # Γ⁻¹, 16 entries row-major
S_DRAG2 = 59  # quadratic drag [N s²/m²]
S_EFF = 60  # 4 rotor efficiencies
S_FEXT, S_TEXT = 64, 67  # external force (world, N), torque (body, N m)
S_TURB, S_W20, S_ALT, S_VMIN = 70, 71, 72, 73  # turbulence on (1/0), W20 [m/s], fixed altitude (< 0: the vehicle's) [m], airspeed floor
S_WAXES = 74  # 9 entries: the turbulence axes (u, v, w) as the columns of a row-major 3×3
S_BATT = 83  # battery on (1/0)
S_SIZE = 84

# Slots of the kernel's work array `A` (state that lives across calls, and the last step's outputs).
A_TURB = 0  # 5 forming-filter states of the turbulence (sim.wind)
A_BATT = 5  # 3 battery states (sim.battery)
A_WIND = 8  # 3: the wind of the last step, world [m/s]
A_FORCE = 11  # 3: the aerodynamic + external force of the last step, world [N]
A_EFF = 14  # steady thrust over the commanded thrust in the last step (battery × rotor efficiencies)
A_VOLT, A_CURR = 15, 16  # battery terminal voltage [V] and current [A] (0 without a battery)
A_SIZE = 17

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
def _derivative(P, x, w, wind):
    """ẋ of the rigid body with wrench w = (F, τx, τy, τz), drag on v − wind and the external wrench."""
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    wx, wy, wz = x[10], x[11], x[12]
    m = P[S_MASS]
    jx, jy, jz = P[S_J], P[S_J + 1], P[S_J + 2]
    ex = 2.0 * (qx * qz + qw * qy)
    ey = 2.0 * (qy * qz - qw * qx)
    ez = 1.0 - 2.0 * (qx * qx + qy * qy)
    f = w[0]
    ax_, ay_, az_ = x[7] - wind[0], x[8] - wind[1], x[9] - wind[2]  # air-relative velocity
    k = P[S_DRAG] + P[S_DRAG2] * math.sqrt(ax_ * ax_ + ay_ * ay_ + az_ * az_)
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
        (f * ex - k * ax_ + P[S_FEXT]) / m,
        (f * ey - k * ay_ + P[S_FEXT + 1]) / m,
        (f * ez - k * az_ + P[S_FEXT + 2]) / m - P[S_G],
        (w[1] + P[S_TEXT] - (wy * hz - wz * hy)) / jx,
        (w[2] + P[S_TEXT + 1] - (wz * hx - wx * hz)) / jy,
        (w[3] + P[S_TEXT + 2] - (wx * hy - wy * hx)) / jz,
    )


@_inl
def _wind(P, G, A, x, key, k, t):
    """The wind at plant step k (time t): mean + gusts + Dryden turbulence (advancing its filter in A)."""
    wx, wy, wz = P[S_WIND], P[S_WIND + 1], P[S_WIND + 2]
    if G.shape[0] > 0:
        gx, gy, gz = gust_velocity(G, t)
        wx += gx
        wy += gy
        wz += gz
    if P[S_TURB] > 0.0:
        # Frozen turbulence advected past the vehicle at its speed through the mean air.
        rx, ry, rz = x[7] - P[S_WIND], x[8] - P[S_WIND + 1], x[9] - P[S_WIND + 2]
        airspeed = max(math.sqrt(rx * rx + ry * ry + rz * rz), P[S_VMIN])
        h = P[S_ALT] if P[S_ALT] >= 0.0 else x[2]
        tu, tv, tw = turbulence_step(A[A_TURB:A_TURB + 5], key, k, P[S_W20], airspeed, h, P[S_DT])
        a = S_WAXES
        wx += P[a + 0] * tu + P[a + 1] * tv + P[a + 2] * tw
        wy += P[a + 3] * tu + P[a + 4] * tv + P[a + 5] * tw
        wz += P[a + 6] * tu + P[a + 7] * tv + P[a + 8] * tw
    return wx, wy, wz


@njit(cache=True)
def plant_advance(P, G, B, x, rotors, rate_int, rate_prev, rate_dfilt, A, cmd, n_steps, k0, key, trace, offset):
    """Advance the plant by `n_steps` plant steps with the command held; all arrays in place.

    P: PlantParams.as_array(); G: packed gusts (sim.wind.pack_gusts, (0, 6) for none);
    B: packed battery (sim.battery, ignored when P[S_BATT] = 0); x (13,) body state; rotors (4,)
    actual rotor thrusts before the efficiencies [N]; rate_int (3,) integral term I∫e [rad/s²];
    rate_prev (3,) ω of the previous step; rate_dfilt (3,) low-passed ω̇ [rad/s²]; A (A_SIZE,)
    turbulence and battery states and the last step's outputs; cmd (4,) = [F, ωx_d, ωy_d, ωz_d].
    k0 is the global index of the first step (it keys the turbulence noise, so the wind is the
    same whatever the steps per call), key the turbulence key of the run.
    trace (m, 13) receives the state after each plant step at rows offset … offset+n_steps−1
    (the 1 kHz path that collision checking and the estimator's latency need).
    """
    dt = P[S_DT]
    eh = P[S_EHALF]
    ef = P[S_EFULL]
    a_d = P[S_DALPHA]
    jx, jy, jz = P[S_J], P[S_J + 1], P[S_J + 2]
    tmax = P[S_TMAX]
    n0, n1, n2, n3 = P[S_EFF], P[S_EFF + 1], P[S_EFF + 2], P[S_EFF + 3]
    sp = np.empty(4)
    for step in range(n_steps):
        k = k0 + step
        wind = _wind(P, G, A, x, key, k, k * dt)
        gain = 1.0  # setpoint gain (the flight controller's battery compensation)
        vfac = 1.0  # thrust per setpoint at the present voltage, (V/V_full)²
        if P[S_BATT] > 0.0:
            gain, vfac, volt, curr = battery_step(B, A[A_BATT:A_BATT + 3], rotors[0], rotors[1], rotors[2],
                                                  rotors[3], dt)
            A[A_VOLT] = volt
            A[A_CURR] = curr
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
        # --- battery: the setpoints the motors reach at this voltage (throttle limited to t_max) ---
        s0 = min(sp[0] * gain, tmax) * vfac
        s1 = min(sp[1] * gain, tmax) * vfac
        s2 = min(sp[2] * gain, tmax) * vfac
        s3 = min(sp[3] * gain, tmax) * vfac
        total = sp[0] + sp[1] + sp[2] + sp[3]
        A[A_EFF] = (n0 * s0 + n1 * s1 + n2 * s2 + n3 * s3) / total if total > 0.0 else 1.0
        # --- motors (exact first-order lag) and rigid body (RK4), each rotor's thrust × its efficiency ---
        t0 = (rotors[0], rotors[1], rotors[2], rotors[3])
        th = (s0 + (t0[0] - s0) * eh, s1 + (t0[1] - s1) * eh, s2 + (t0[2] - s2) * eh, s3 + (t0[3] - s3) * eh)
        t1 = (s0 + (t0[0] - s0) * ef, s1 + (t0[1] - s1) * ef, s2 + (t0[2] - s2) * ef, s3 + (t0[3] - s3) * ef)
        w0 = _wrench(P, n0 * t0[0], n1 * t0[1], n2 * t0[2], n3 * t0[3])
        wh = _wrench(P, n0 * th[0], n1 * th[1], n2 * th[2], n3 * th[3])
        w1 = _wrench(P, n0 * t1[0], n1 * t1[1], n2 * t1[2], n3 * t1[3])
        xs = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12])
        k1 = _derivative(P, xs, w0, wind)
        k2 = _derivative(P, axpy(xs, 0.5 * dt, k1), wh, wind)
        k3 = _derivative(P, axpy(xs, 0.5 * dt, k2), wh, wind)
        k4 = _derivative(P, axpy(xs, dt, k3), w1, wind)
        ax_, ay_, az_ = xs[7] - wind[0], xs[8] - wind[1], xs[9] - wind[2]
        kd = P[S_DRAG] + P[S_DRAG2] * math.sqrt(ax_ * ax_ + ay_ * ay_ + az_ * az_)
        A[A_WIND], A[A_WIND + 1], A[A_WIND + 2] = wind[0], wind[1], wind[2]
        A[A_FORCE] = P[S_FEXT] - kd * ax_
        A[A_FORCE + 1] = P[S_FEXT + 1] - kd * ay_
        A[A_FORCE + 2] = P[S_FEXT + 2] - kd * az_
        h = dt / 6.0
        for i in range(13):
            x[i] = xs[i] + h * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        n = 1.0 / math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
        for i in range(3, 7):
            x[i] *= n
        for i in range(4):
            rotors[i] = t1[i]
        for i in range(13):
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


_WARM = False


def _warm_up() -> None:
    """Compile (or load from the cache) the plant kernel once per process, on a scratch plant, so
    that no flight's clock or progress bar counts it."""
    global _WARM
    if _WARM:
        return
    _WARM = True
    scratch = Plant.__new__(Plant)
    Plant.__init__(scratch, PlantParams(), warm=False)
    scratch.step(np.array([scratch.params.vehicle.hover_thrust, 0.0, 0.0, 0.0]), scratch.params.dt)


class Plant:
    """The simulated quadrotor: `reset`, then `step(command, duration)` per control period.

    Commands pass through a FIFO delayed by `command_delay` (rounded to whole plant steps);
    until the first command arrives the plant holds (thrust0, zero rates) from `reset`.
    `measure` gives the state estimate: the state `estimator.latency` ago plus its errors.
    """

    def __init__(self, params: PlantParams | None = None, warm: bool = True) -> None:
        if warm:
            _warm_up()
        self.params = params if params is not None else PlantParams()
        if not isinstance(self.params, PlantParams):
            raise ValueError(f"params = {self.params!r}: must be a PlantParams")
        p = self.params
        self._P = p.as_array()
        self._G = pack_gusts(p.gusts)
        self._B = p.battery.as_array() if p.battery is not None else np.zeros(1)
        self._delay_steps = int(round(p.command_delay / p.dt))
        self._latency_steps = int(round(p.estimator.latency / p.dt))
        self.reset(np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=np.float64))

    def reset(self, state0: np.ndarray, thrust0: float | None = None, seed: int = 0) -> None:
        """Set the body state, rotors at thrust0/4 each (default m g), rate loop at rest; `seed`
        keys the turbulence and the estimator's coloured noise and bias."""
        x = np.asarray(state0, dtype=np.float64).reshape(-1)
        if x.shape != (13,) or not np.all(np.isfinite(x)):
            raise ValueError(f"state0: expected a finite (13,) state, got shape {x.shape}")
        qn = float(np.linalg.norm(x[3:7]))
        if abs(qn - 1.0) > 1e-3:
            raise ValueError(f"state0: quaternion norm {qn:.6f}, expected a unit quaternion")
        if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0):
            raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
        p = self.params
        veh = p.vehicle
        f0 = veh.hover_thrust if thrust0 is None else float(thrust0)
        if not math.isfinite(f0):
            raise ValueError(f"thrust0 = {thrust0!r}: must be finite")
        self._x = x.copy()
        self._x[3:7] /= qn
        self._rotors = np.full(4, min(max(f0 / 4.0, veh.t_min), veh.t_max))
        self._rate_int = np.zeros(3)
        self._rate_prev = self._x[10:13].copy()
        self._rate_dfilt = np.zeros(3)
        self._key = turbulence_key(int(seed))
        self._A = np.zeros(A_SIZE)
        self._A[A_TURB:A_TURB + 5] = initial_turbulence_state(self._key)
        self._A[A_WIND:A_WIND + 3] = p.wind
        self._A[A_EFF] = 1.0
        if p.battery is not None:
            self._A[A_BATT:A_BATT + 3] = p.battery.initial_state()
            # the battery's voltage before the first step: at rest
            self._A[A_VOLT] = p.battery.cells * float(p.battery.ocv(p.battery.state_of_charge))
        self._cmd = np.array([f0, 0.0, 0.0, 0.0])
        self._queue: collections.deque[tuple[int, np.ndarray]] = collections.deque()
        self._k = 0  # plant steps since reset
        self._trace = np.empty((0, 13))  # states at each plant step of the last `step`
        # the states of the last `latency` plant steps, for the delayed estimate (ring, index k mod size)
        self._x0 = self._x.copy()  # what a latent estimate shows before the run has lasted its latency
        self._history = np.tile(self._x, (self._latency_steps + 1, 1))
        self._errors = EstimateErrors(p.estimator, int(seed)) if p.estimator.active else None

    def set_state(self, state: np.ndarray, reset_rate_loop: bool = False) -> None:
        """Replace the body state (a contact with the ground, say), keeping the rotors' thrusts, the
        command in force and the clock; `reset_rate_loop` zeroes the rate loop's integrator and
        filter as PX4 does while landed."""
        x = np.asarray(state, dtype=np.float64).reshape(-1)
        if x.shape != (13,) or not np.all(np.isfinite(x)):
            raise ValueError(f"state: expected a finite (13,) state, got shape {x.shape}")
        self._x[:] = x
        self._x[3:7] /= np.linalg.norm(self._x[3:7])
        if reset_rate_loop:
            self._rate_int[:] = 0.0
            self._rate_dfilt[:] = 0.0
            self._rate_prev[:] = self._x[10:13]

    def step(self, command, duration: float = 0.01) -> np.ndarray:
        """Send `command` (Command or [F, ωx, ωy, ωz]) and advance `duration` s; returns the state."""
        dt = self.params.dt
        n = int(round(duration / dt))
        if n < 1 or abs(n * dt - duration) > 1e-9 * max(1.0, duration):
            raise ValueError(f"duration = {duration!r}: must be a positive multiple of dt = {dt} s")
        self._queue.append((self._k + self._delay_steps, _command_array(command)))
        end = self._k + n
        if self._trace.shape[0] != n:
            self._trace = np.empty((n, 13))
        start = self._k
        while self._k < end:
            while self._queue and self._queue[0][0] <= self._k:
                self._cmd = self._queue.popleft()[1]
            nxt = self._queue[0][0] if self._queue else end
            m = min(end, nxt) - self._k
            plant_advance(self._P, self._G, self._B, self._x, self._rotors, self._rate_int, self._rate_prev,
                          self._rate_dfilt, self._A, self._cmd, m, self._k, self._key, self._trace, self._k - start)
            self._k += m
        if self._latency_steps > 0:
            size = self._history.shape[0]
            last = min(n, size)
            idx = np.arange(end - last + 1, end + 1) % size
            self._history[idx] = self._trace[n - last:]
        return self._x.copy()

    @property
    def path(self) -> np.ndarray:
        """Positions after each plant step (1 kHz) of the last `step` call, (n, 3) copy."""
        return self._trace[:, 0:3].copy()

    def measure(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """State estimate: the state `estimator.latency` ago, plus the estimator's coloured noise and
        bias, plus the white noise of the `*_noise_std` fields drawn from `rng` (attitude as a body
        rotation). Without `rng` no white noise is added."""
        p = self.params
        if self._latency_steps > 0:
            j = self._k - self._latency_steps  # the plant step the estimate describes
            x = self._history[j % self._history.shape[0]].copy() if j > 0 else self._x0.copy()
        else:
            x = self._x.copy()
        if self._errors is not None:
            ep, ev = self._errors.sample(self._k * p.dt)
            x[0:3] += ep
            x[7:10] += ev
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
        """Thrusts the rotors produce (4,) [N] (efficiencies included), a copy, in Γ's column order."""
        return self._rotors * np.asarray(self.params.rotor_efficiency)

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

    @property
    def wind(self) -> np.ndarray:
        """The wind of the last plant step (mean + gusts + turbulence), world [m/s]."""
        return self._A[A_WIND:A_WIND + 3].copy()

    @property
    def aero_force(self) -> np.ndarray:
        """Drag on the air-relative velocity plus the external force in the last plant step, world [N]."""
        return self._A[A_FORCE:A_FORCE + 3].copy()

    @property
    def thrust_efficiency(self) -> float:
        """Steady collective thrust over the commanded one in the last plant step (rotor efficiencies
        × the battery's voltage factor and the flight controller's compensation); 1 for an ideal vehicle."""
        return float(self._A[A_EFF])

    @property
    def battery_state(self) -> dict | None:
        """The battery's voltage [V], current [A] and state of charge, or None without a battery."""
        if self.params.battery is None:
            return None
        return {"voltage": float(self._A[A_VOLT]), "current": float(self._A[A_CURR]),
                "state_of_charge": float(self._A[A_BATT])}
