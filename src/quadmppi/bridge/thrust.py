"""The thrust map: collective thrust [N] ↔ PX4's normalised thrust setpoint (throttle) u ∈ [0, 1].

Model (per rotor, n rotors sharing the collective equally, as at hover):

    T(u, V) = T_max · rel(u · V / V_ref),   rel(x) = f x² + (1 − f) x,

f = `thr_mdl_fac` (PX4's THR_MDL_FAC curve), T_max the thrust of one rotor at u = 1 and the
reference voltage V_ref. Rotor speed follows throttle × voltage, so a sagging battery is an
effective throttle u V / V_ref; without battery compensation V = V_ref.

What f means here: the curvature of *setpoint → thrust* as the vehicle flies it. If PX4's own
THR_MDL_FAC already matches the motors, PX4 linearises the setpoint and f = 0; with PX4's
default THR_MDL_FAC = 0 on propellers whose thrust grows with speed², f is the motors' measured
factor (≈ 0.3–1).

Inverse (`throttle`): r = F / (n T_max), x = rel⁻¹(r) = (−(1 − f) + √((1 − f)² + 4 f r)) / (2 f)
(x = r for f = 0), u = x V_ref / V, clipped to [0, 1]. The voltage ratio V_ref / V is clamped to
[1, max_compensation] (PX4's MC_BAT_SCALE_EN clamps its scale to [1, 1.3] the same way).

Calibrations (`ThrustMap.calibrated`): T_max given, or from a hover throttle u_h of a vehicle of
mass m (n T_max rel(u_h) = m g), or from a rotor constant k_f [N s²/rad²] and the rotors' top
speed ω_max [rad/s] (T_max = k_f ω_max²).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..validation import Params, finite, flag


@dataclass(frozen=True)
class ThrustMap(Params):
    """Collective thrust ↔ normalised thrust setpoint (module docstring)."""

    rotor_thrust_max: float = 19.0  # N, one rotor at throttle 1 and voltage_reference (Table I's T_max)
    thr_mdl_fac: float = 0.0  # -, f of rel(x) = f x² + (1 − f) x, in [0, 1]
    rotors: int = 4  # -, rotors sharing the collective
    battery_compensation: bool = False  # scale the throttle by V_ref / V from the vehicle's battery voltage
    voltage_reference: float = 16.8  # V, the pack voltage at which rotor_thrust_max holds (4S full: 4 × 4.2 V)
    max_compensation: float = 1.3  # -, largest V_ref / V applied (PX4: 1.3)

    def __post_init__(self) -> None:
        finite("rotor_thrust_max", self.rotor_thrust_max, 0.0, strict=True, unit="N")
        finite("thr_mdl_fac", self.thr_mdl_fac, 0.0, 1.0)
        if not (isinstance(self.rotors, int) and not isinstance(self.rotors, bool) and self.rotors >= 1):
            raise ValueError(f"rotors = {self.rotors!r}: must be an integer >= 1")
        flag("battery_compensation", self.battery_compensation)
        finite("voltage_reference", self.voltage_reference, 0.0, strict=True, unit="V")
        finite("max_compensation", self.max_compensation, 1.0, 3.0)


    @classmethod
    def calibrated(cls, *, hover_throttle: float | None = None, mass: float | None = None,
                   gravity: float = 9.81, rotor_constant: float | None = None,
                   rotor_speed_max: float | None = None, **fields) -> "ThrustMap":
        """A map whose T_max comes from a hover throttle (with `mass`) or a rotor constant (with
        `rotor_speed_max`) instead of `rotor_thrust_max` (module docstring)."""
        if hover_throttle is not None and rotor_constant is not None:
            raise ValueError("thrust_map: give one of hover_throttle or rotor_constant, not both")
        if hover_throttle is not None:
            u = finite("hover_throttle", hover_throttle, 0.0, 1.0, strict=True)
            if mass is None:
                raise ValueError("hover_throttle: needs the vehicle's mass")
            m = finite("mass", mass, 0.0, strict=True, unit="kg")
            f = finite("thr_mdl_fac", fields.get("thr_mdl_fac", 0.0), 0.0, 1.0)
            n = fields.get("rotors", 4)
            fields["rotor_thrust_max"] = m * gravity / (n * (f * u * u + (1.0 - f) * u))
        elif rotor_constant is not None:
            k = finite("rotor_constant", rotor_constant, 0.0, strict=True, unit="N s²/rad²")
            if rotor_speed_max is None:
                raise ValueError("rotor_constant: needs rotor_speed_max [rad/s]")
            w = finite("rotor_speed_max", rotor_speed_max, 0.0, strict=True, unit="rad/s")
            fields["rotor_thrust_max"] = k * w * w
        elif rotor_speed_max is not None:
            raise ValueError("rotor_speed_max: needs rotor_constant")
        return cls(**fields)

    def _ratio(self, voltage: float | None) -> float:
        """V_ref / V clamped to [1, max_compensation]; 1 without compensation or a usable voltage."""
        if not self.battery_compensation or voltage is None or not math.isfinite(voltage) or voltage <= 0:
            return 1.0
        return min(max(self.voltage_reference / voltage, 1.0), self.max_compensation)

    def thrust(self, throttle: float, voltage: float | None = None) -> float:
        """Collective thrust [N] at throttle u ∈ [0, 1] (clipped) and pack voltage V [V]."""
        u = min(max(float(throttle), 0.0), 1.0)
        x = u / self._ratio(voltage)
        f = self.thr_mdl_fac
        return self.rotors * self.rotor_thrust_max * (f * x * x + (1.0 - f) * x)

    def throttle(self, thrust: float, voltage: float | None = None) -> float:
        """Throttle u ∈ [0, 1] that gives collective thrust F [N] at pack voltage V (inverse of `thrust`)."""
        r = max(float(thrust), 0.0) / (self.rotors * self.rotor_thrust_max)
        f = self.thr_mdl_fac
        if r <= 0.0:
            x = 0.0
        elif f > 0.0:
            # the root of f x² + (1 − f) x − r = 0 in [0, ∞), written so that it stays exact as f → 0
            x = 2.0 * r / ((1.0 - f) + math.sqrt((1.0 - f) ** 2 + 4.0 * f * r))
        else:
            x = r
        return min(max(x * self._ratio(voltage), 0.0), 1.0)

    @property
    def thrust_limit(self) -> float:
        """Collective thrust at full throttle and the reference voltage [N]."""
        return self.rotors * self.rotor_thrust_max
