"""A LiPo battery for the plant: terminal voltage that sags with load and drains with time,
rotor thrust that scales with (V/V_full)², and PX4's battery-voltage compensation.

Building blocks for the plant kernel, called once per plant step (1 kHz); nothing here
knows about the rigid body.

Model (per step, SI units; `n` cells in series, per-cell parameters r0, r1 [Ω], τ1 [s]):

1. Open-circuit cell voltage OCV(SoC): piecewise linear through a typical LiPo table
   (`OCV_SOC`, `OCV_CELL`: SoC 0 → 3.27 V … 0.5 → 3.84 V … 1 → 4.20 V), held at the end
   values outside [0, 1] (the model is not meant for over-discharge).
2. Electrical power drawn, from momentum theory: an ideal rotor of disc area A producing
   thrust T needs T^1.5 / √(2ρA); with figure of merit × motor/ESC efficiency FM·η,
       P = P_base + k Σ_i T_i^1.5,   k = 1 / (FM·η·√(2ρA)).
   Default: 7-inch propeller A = π·0.089² = 0.02488 m², ρ = 1.225 kg/m³, FM·η = 0.48
   → k = 8.437 W/N^1.5 (`ROTOR_POWER_7IN`). Hover of a 1.21 kg quadrotor (2.97 N per
   rotor) is then 178 W, i.e. 10.7 A at full charge and 11.7 A at half charge (4S).
3. Thevenin equivalent circuit with one RC pair:
       V = n OCV(SoC) − V1 − n r0 I,   dV1/dt = (n r1 I − V1)/τ1,   dSoC/dt = −I / (3600 C)
   with C the capacity in Ah. The current follows from the power consistently: with
   E = n OCV(SoC) − V1 and R = n r0, V I = P and V = E − R I give
       V² − E V + R P = 0,   V = (E + √(E² − 4 R P)) / 2   (the larger root), I = P / V.
   If E² < 4 R P the pack cannot deliver P (P exceeds its maximum power E²/(4R)); it then
   runs at its maximum-power point V = E/2, I = E/(2R) and delivers less than P. If E ≤ 0
   (a dead pack) V = I = 0.
4. Thrust: rotor thrust is calibrated at full voltage V_full = n v_charged (PX4's
   BAT_V_CHARGED, default 4.2 V/cell). Rotor speed ∝ voltage × throttle and thrust ∝
   speed², so a setpoint T_sp [N, as calibrated] gives T_sp (V/V_full)² (`voltage_factor`).
5. PX4's compensation (MC_BAT_SCALE_EN = 1), optional:
       scale = clamp(v_charged / v_f, 1, 1.3)   (non-finite → 1; at most 30 % compensation),
   v_f a first-order low pass (time constant τ_f, `compensation_time_constant`) of the cell
   voltage V/n + r_c I, where r_c = `compensation_resistance` (default 0: the terminal
   voltage). PX4 multiplies the normalised thrust and torque setpoints by `scale`; with
   PX4's linear thrust model (THR_MDL_FAC = 0) that scales every rotor's throttle, i.e.
   multiplies its thrust setpoint in newtons by scale² (`setpoint_gain`), and a throttle
   cannot exceed 1, so
       T_eff = min(T_sp · scale², t_max) · (V/V_full)²           (`effective_thrust`).
   Without compensation scale = 1. At a steady sag (v_f = V/n, scale < 1.3) this gives
   scale² (V/V_full)² = 1: the calibrated thrust is restored exactly.

Discretisation over a step dt (zero-order hold on the current): V and I are computed from
the state at the start of the step and the rotor thrusts given, held over the step, then
    V1 ← V1 e^{−dt/τ1} + n r1 I (1 − e^{−dt/τ1})      (exact for constant I)
    SoC ← SoC − I dt / (3600 C)                       (exact charge count)
    v_f ← v_f + (1 − e^{−dt/τ_f}) (V/n + r_c I − v_f) (exact for constant input)
The returned (setpoint_gain, voltage_factor, V, I) are the values *of this step* (computed
before the state update), so the caller uses them for the same step's thrust.

Deviations from PX4 worth knowing:
- PX4 (1.14+) filters a *load-compensated* cell voltage, V/n + R_int I with BAT_R_INTERNAL
  or its RLS estimate; older versions used a voltage-based SoC with BAT_V_LOAD_DROP to the
  same effect. The default r_c = 0 filters the terminal voltage (so the load sag is
  compensated too); set r_c ≈ r0 to mimic PX4's load compensation.
- PX4 applies the scale to the wrench before the control allocator (whose desaturation then
  sees the scaled setpoints) at the battery topic's rate (~100 Hz) with an AlphaFilter
  (α = dt/(dt + τ)); here the scale is applied per rotor after the mixer with a per-rotor
  clip at t_max, updated every plant step with the exact exponential. The difference is
  second order for dt ≪ τ_f and only matters near saturation.
- PX4's default BAT_V_CHARGED is 4.05 V (a cell under mild load); 4.2 V is used here for
  both the thrust calibration voltage and PX4's v_charged.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..validation import Params, finite

# ---------------------------------------------------------------------------- constants

# Typical LiPo open-circuit cell voltage [V] against state of charge (piecewise linear).
OCV_SOC = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
OCV_CELL = (3.27, 3.61, 3.69, 3.73, 3.77, 3.80, 3.84, 3.87, 3.93, 4.00, 4.08, 4.20)
N_OCV = len(OCV_SOC)

AIR_DENSITY = 1.225  # kg/m³, ISA sea level
ROTOR_DISK_AREA_7IN = math.pi * 0.089 ** 2  # m², 7-inch propeller (radius 0.089 m)
FM_ETA_7IN = 0.48  # -, figure of merit × motor/ESC efficiency
ROTOR_POWER_7IN = 1.0 / (FM_ETA_7IN * math.sqrt(2.0 * AIR_DENSITY * ROTOR_DISK_AREA_7IN))  # ≈ 8.437 W/N^1.5

SCALE_MAX = 1.3  # PX4: at most 30 % compensation

# Slots of Battery.as_array().
B_CELLS = 0  # n, number of cells in series (as a float)
B_CAPACITY = 1  # C [Ah]
B_R0 = 2  # r0 [Ω per cell], ohmic
B_R1 = 3  # r1 [Ω per cell], polarisation
B_TAU1 = 4  # τ1 [s], polarisation time constant
B_ROTOR_POWER = 5  # k [W/N^1.5]
B_BASE_POWER = 6  # P_base [W]
B_COMP = 7  # 1.0 with PX4's compensation, 0.0 without
B_TAU_F = 8  # τ_f [s], low pass on the cell voltage for the scale (0 = unfiltered)
B_V_CHARGED = 9  # v_charged [V per cell]
B_V_FULL = 10  # V_full = n v_charged [V]
B_COMP_R = 11  # r_c [Ω per cell], load compensation added to the filtered cell voltage
B_OCV_N = 12  # number of OCV knots m (= N_OCV)
B_OCV = 13  # m SoC knots (increasing), then m cell voltages [V]
B_SIZE = B_OCV + 2 * N_OCV

# Slots of the state vector (Battery.initial_state(), advanced in place by battery_step).
BS_SOC, BS_V1, BS_VF = 0, 1, 2  # SoC [-], RC-pair voltage V1 [V, pack], filtered cell voltage v_f [V]
BS_SIZE = 3

# ---------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class Battery(Params):
    """A LiPo pack (Thevenin model, one RC pair); the model is in the module docstring.

    Defaults: a 4S 4000 mAh ~50C pack on a 7-inch quadrotor.
    """

    cells: int = 4  # in series
    capacity: float = 4.0  # Ah
    state_of_charge: float = 1.0  # initial SoC, in (0, 1]
    r0: float = 0.003  # Ω per cell, ohmic (a ~50C cell's ~2 mΩ + its share of leads and connector)
    r1: float = 0.002  # Ω per cell, polarisation (RC pair)
    tau1: float = 20.0  # s, polarisation time constant
    rotor_power: float = ROTOR_POWER_7IN  # W/N^1.5, k in P = k T^1.5 per rotor
    base_power: float = 5.0  # W, avionics, receiver, camera
    compensation: bool = False  # PX4 MC_BAT_SCALE_EN
    compensation_time_constant: float = 1.0  # s, PX4's low pass on the cell voltage (AlphaFilter τ = 1 s)
    v_charged: float = 4.2  # V per cell, PX4 BAT_V_CHARGED; thrust is calibrated at cells × v_charged
    compensation_resistance: float = 0.0  # Ω per cell, PX4's load compensation of v_f (0 = terminal voltage)

    def __post_init__(self) -> None:
        c = self.cells
        if not (isinstance(c, (int, np.integer)) and not isinstance(c, (bool, np.bool_)) and c >= 1):
            raise ValueError(f"cells = {c!r}: must be an integer >= 1 (cells in series)")
        object.__setattr__(self, "cells", int(c))
        finite("capacity", self.capacity, lo=0.0, strict=True, unit="Ah")
        finite("state_of_charge", self.state_of_charge, lo=0.0, strict=True, hi=1.0, unit="(initial SoC in (0, 1])")
        finite("r0", self.r0, lo=0.0, unit="Ω per cell")
        finite("r1", self.r1, lo=0.0, unit="Ω per cell")
        finite("tau1", self.tau1, lo=0.0, strict=True, unit="s (set r1 = 0 to disable the RC pair)")
        finite("rotor_power", self.rotor_power, lo=0.0, unit="W/N^1.5")
        finite("base_power", self.base_power, lo=0.0, unit="W")
        if not isinstance(self.compensation, (bool, np.bool_)):
            raise ValueError(f"compensation = {self.compensation!r}: must be a bool (PX4 MC_BAT_SCALE_EN)")
        object.__setattr__(self, "compensation", bool(self.compensation))
        finite("compensation_time_constant", self.compensation_time_constant, lo=0.0, unit="s (0 = unfiltered)")
        finite("v_charged", self.v_charged, lo=0.0, strict=True, unit="V per cell")
        finite("compensation_resistance", self.compensation_resistance, lo=0.0, unit="Ω per cell")
        for name in ("capacity", "state_of_charge", "r0", "r1", "tau1", "rotor_power", "base_power",
                     "compensation_time_constant", "v_charged", "compensation_resistance"):
            object.__setattr__(self, name, float(getattr(self, name)))


    @staticmethod
    def ocv(soc):
        """Open-circuit cell voltage [V] at state of charge `soc` (scalar or array), clamped outside [0, 1]."""
        return np.interp(soc, OCV_SOC, OCV_CELL)

    @property
    def full_voltage(self) -> float:
        """V_full = cells × v_charged [V], the voltage at which rotor thrust is calibrated."""
        return self.cells * self.v_charged

    def as_array(self) -> np.ndarray:
        """Packed float64 vector for `battery_step`; layout in the `B_*` slots."""
        out = np.zeros(B_SIZE)
        out[B_CELLS] = self.cells
        out[B_CAPACITY] = self.capacity
        out[B_R0] = self.r0
        out[B_R1] = self.r1
        out[B_TAU1] = self.tau1
        out[B_ROTOR_POWER] = self.rotor_power
        out[B_BASE_POWER] = self.base_power
        out[B_COMP] = 1.0 if self.compensation else 0.0
        out[B_TAU_F] = self.compensation_time_constant
        out[B_V_CHARGED] = self.v_charged
        out[B_V_FULL] = self.full_voltage
        out[B_COMP_R] = self.compensation_resistance
        out[B_OCV_N] = N_OCV
        out[B_OCV:B_OCV + N_OCV] = OCV_SOC
        out[B_OCV + N_OCV:B_OCV + 2 * N_OCV] = OCV_CELL
        return out

    def initial_state(self) -> np.ndarray:
        """State [SoC, V1, v_f] (`BS_*` slots): SoC as configured, V1 = 0, v_f = OCV(SoC) (a rested pack)."""
        return np.array([self.state_of_charge, 0.0, float(self.ocv(self.state_of_charge))])


# ---------------------------------------------------------------------------- kernels


@njit(cache=True)
def ocv_cell(B, soc):
    """Open-circuit cell voltage [V]: linear interpolation in the OCV table packed in B.

    OCV = v_j + (v_{j+1} − v_j)(soc − s_j)/(s_{j+1} − s_j) for s_j <= soc <= s_{j+1};
    v_0 below the first knot, v_{m−1} above the last; NaN stays NaN.
    """
    m = int(B[B_OCV_N])
    xs = B_OCV
    ys = B_OCV + m
    if soc != soc:
        return soc
    if soc <= B[xs]:
        return B[ys]
    for j in range(1, m):
        if soc <= B[xs + j]:
            x0 = B[xs + j - 1]
            y0 = B[ys + j - 1]
            return y0 + (B[ys + j] - y0) * (soc - x0) / (B[xs + j] - x0)
    return B[ys + m - 1]


@njit(cache=True)
def compensation_scale(v_charged, v_cell_filtered):
    """PX4 Battery::computeScale: clamp(v_charged / v_f, 1, 1.3); non-finite → 1."""
    sc = v_charged / v_cell_filtered if v_cell_filtered != 0.0 else math.inf
    if not math.isfinite(sc):
        return 1.0
    return min(max(sc, 1.0), SCALE_MAX)


@njit(cache=True)
def rotor_electrical_power(B, t1, t2, t3, t4):
    """P = P_base + k Σ_i max(T_i, 0)^1.5 [W] (momentum theory with FM·η folded into k)."""
    a = max(t1, 0.0)
    b = max(t2, 0.0)
    c = max(t3, 0.0)
    d = max(t4, 0.0)
    return B[B_BASE_POWER] + B[B_ROTOR_POWER] * (a * math.sqrt(a) + b * math.sqrt(b) + c * math.sqrt(c)
                                                 + d * math.sqrt(d))


@njit(cache=True)
def terminal_voltage(B, s, power):
    """(V, I) of the pack at state s delivering `power` [W]: V² − E V + R P = 0, larger root.

    E = n OCV(SoC) − V1, R = n r0. V = (E + √(E² − 4RP))/2 and I = P/V, so V I = P and
    V = E − R I. If E² < 4RP the pack cannot deliver P: it runs at its maximum-power point
    V = E/2, I = E/(2R) (delivering E²/(4R) < P). If E <= 0: V = I = 0.
    """
    n = B[B_CELLS]
    e = n * ocv_cell(B, s[BS_SOC]) - s[BS_V1]
    if e <= 0.0:
        return 0.0, 0.0
    r = n * B[B_R0]
    disc = e * e - 4.0 * r * power
    if disc >= 0.0:
        v = 0.5 * (e + math.sqrt(disc))
        return v, power / v
    return 0.5 * e, 0.5 * e / r


@njit(cache=True)
def battery_step(B, s, t1, t2, t3, t4, dt):
    """Advance the battery state s = [SoC, V1, v_f] by dt in place, loaded by rotor thrusts t1…t4 [N].

    Returns (setpoint_gain, voltage_factor, V, I) for *this* step, all computed from the
    state at the start of the step (before the update), so the caller applies them to the
    same step's thrust: T_eff = min(T_sp · setpoint_gain, t_max) · voltage_factor.
      P = P_base + k Σ T_i^1.5;  (V, I) from V² − E V + n r0 P = 0 (see `terminal_voltage`);
      voltage_factor = (V / V_full)²;
      setpoint_gain = clamp(v_charged / v_f, 1, 1.3)² with compensation, else 1.
    Update with I held over the step (exact for the linear parts):
      V1 ← V1 e^{−dt/τ1} + n r1 I (1 − e^{−dt/τ1});  SoC ← SoC − I dt/(3600 C);
      v_f ← v_f + (1 − e^{−dt/τ_f}) (V/n + r_c I − v_f)   (τ_f = 0: v_f ← V/n + r_c I).
    """
    n = B[B_CELLS]
    p = rotor_electrical_power(B, t1, t2, t3, t4)
    v, i = terminal_voltage(B, s, p)
    ratio = v / B[B_V_FULL]
    factor = ratio * ratio
    if B[B_COMP] != 0.0:
        sc = compensation_scale(B[B_V_CHARGED], s[BS_VF])
        gain = sc * sc
    else:
        gain = 1.0
    # --- state update (zero-order hold on I) ---
    e1 = math.exp(-dt / B[B_TAU1])
    s[BS_V1] = s[BS_V1] * e1 + n * B[B_R1] * i * (1.0 - e1)
    s[BS_SOC] = s[BS_SOC] - i * dt / (3600.0 * B[B_CAPACITY])
    tf = B[B_TAU_F]
    a = 1.0 - math.exp(-dt / tf) if tf > 0.0 else 1.0
    s[BS_VF] = s[BS_VF] + a * (v / n + B[B_COMP_R] * i - s[BS_VF])
    return gain, factor, v, i


@njit(cache=True)
def effective_thrust(t_sp, setpoint_gain, voltage_factor, t_max):
    """T_eff = min(T_sp · setpoint_gain, t_max) · voltage_factor [N] (throttle <= 1, thrust ∝ (throttle V)²)."""
    return min(t_sp * setpoint_gain, t_max) * voltage_factor


# ---------------------------------------------------------------------------- helper


def discharge(battery: Battery, thrusts, duration: float, dt: float = 0.001,
              state: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Run `battery_step` for `duration` s at step dt under rotor thrusts [N]; for tests and plots.

    thrusts: (4,) held constant, or (n, 4) one row per step (n = duration/dt). state: the
    start state (default `battery.initial_state()`), not modified. Returns arrays of length n,
    entry k for step k (t = k dt, values over the step, computed from the state at its start):
    t, voltage [V], current [A], soc (at the step's start), gain (setpoint_gain), factor
    (voltage_factor), v1 and v_filtered (at the step's start); and `state`, the state after
    the last step.
    """
    if not isinstance(battery, Battery):
        raise ValueError(f"battery = {battery!r}: must be a Battery")
    dt = finite("dt", dt, lo=0.0, strict=True, unit="s")
    duration = finite("duration", duration, lo=0.0, strict=True, unit="s")
    n = int(round(duration / dt))
    if n < 1:
        raise ValueError(f"duration = {duration!r}: must be at least one step dt = {dt} s")
    thr = np.asarray(thrusts, dtype=np.float64)
    if thr.shape == (4,):
        thr = np.broadcast_to(thr, (n, 4))
    if thr.shape != (n, 4) or not np.all(np.isfinite(thr)):
        raise ValueError(f"thrusts: shape {np.shape(thrusts)}, expected finite (4,) or ({n}, 4)")
    s = battery.initial_state() if state is None else np.array(state, dtype=np.float64).reshape(-1)
    if s.shape != (BS_SIZE,):
        raise ValueError(f"state: shape {s.shape}, expected ({BS_SIZE},) = [soc, v1, v_filtered]")
    B = battery.as_array()
    out = {k: np.empty(n) for k in ("voltage", "current", "soc", "gain", "factor", "v1", "v_filtered")}
    for k in range(n):
        out["soc"][k] = s[BS_SOC]
        out["v1"][k] = s[BS_V1]
        out["v_filtered"][k] = s[BS_VF]
        g, f, v, i = battery_step(B, s, thr[k, 0], thr[k, 1], thr[k, 2], thr[k, 3], dt)
        out["gain"][k] = g
        out["factor"][k] = f
        out["voltage"][k] = v
        out["current"][k] = i
    out["t"] = np.arange(n) * dt
    out["state"] = s
    return out
