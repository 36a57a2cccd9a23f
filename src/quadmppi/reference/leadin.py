"""`LeadIn`: a trajectory flown from rest, as a real vehicle must start it.

Two parts before the base trajectory p_b(τ), ψ_b(τ):

1. **Transfer** (0 ≤ t < T_a), from the start point s at rest to p_b(0) at rest:
   p = s + (p_b(0) − s) S9(t/T_a), ψ likewise to ψ_b(0) (the shorter way round), with the
   smoothstep S9(u) = 126u⁵ − 420u⁶ + 540u⁷ − 315u⁸ + 70u⁹, whose derivatives 1–4 vanish at
   both ends (velocity to snap are 0 at the joins). T_a = max(1 s, S9'max · d / v_transfer),
   S9'max = 630/256; no transfer when d < 1 cm.
2. **Ramp** (T_a ≤ t < T_a + T_r): the base in warped time, p = p_b(τ(t')), t' = t − T_a, with
   τ' = S7(t'/T_r), S7(u) = 35u⁴ − 84u⁵ + 70u⁶ − 20u⁷ (derivatives 1–3 vanish at both ends), so
   τ'(0) = 0 (at rest) and τ' = 1 from T_r on (the base at its own speed); τ = T_r ∫₀^{t'/T_r} S7 =
   T_r (7u⁵ − 14u⁶ + 10u⁷ − 2.5u⁸) and τ = T_r / 2 + (t' − T_r) after. By the chain rule (τₖ = dᵏτ/dtᵏ):
       v = p' τ₁,  a = p'' τ₁² + p' τ₂,  j = p''' τ₁³ + 3 p'' τ₁ τ₂ + p' τ₃,
       s = p'''' τ₁⁴ + 6 p''' τ₁² τ₂ + p'' (3 τ₂² + 4 τ₁ τ₃) + p' τ₄,
       ψ̇ = ψ_b' τ₁,  ψ̈ = ψ_b'' τ₁² + ψ_b' τ₂.
   T_r = clamp(S7max · v_max / a_ramp, 1 s, 10 s), S7max = 35/16, v_max the base's top speed:
   the ramp's tangential acceleration stays below a_ramp.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import Polynomial

from .trajectory import FlatOutput, Trajectory

_S9 = Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_S7 = Polynomial([0, 0, 0, 0, 35, -84, 70, -20])
_S7_INT = _S7.integ()
S9_PEAK = 630 / 256  # max S9'
S7_PEAK = 35 / 16  # max S7'


class LeadIn(Trajectory):
    """`base` flown from rest at `start` (module docstring); lasts `lead + loops × base.period`."""

    def __init__(self, base: Trajectory, start, start_yaw: float = 0.0, loops: float = 1.0,
                 transfer_speed: float = 2.0, ramp_accel: float = 4.0) -> None:
        s = np.asarray(start, dtype=np.float64).reshape(-1)
        if s.shape != (3,) or not np.all(np.isfinite(s)):
            raise ValueError(f"start = {start!r}: must be 3 finite numbers [m]")
        for name, v in (("start_yaw", start_yaw), ("loops", loops), ("transfer_speed", transfer_speed),
                        ("ramp_accel", ramp_accel)):
            if not (isinstance(v, (int, float)) and math.isfinite(v)) or (name != "start_yaw" and v <= 0):
                raise ValueError(f"{name} = {v!r}: must be a finite number" + (" > 0" if name != "start_yaw" else ""))
        self.base = base
        self.name = getattr(base, "name", "trajectory")
        b0 = base.flat(np.zeros(1))
        self.start = s
        self.goal = b0[0][0].copy()
        self.start_yaw = float(start_yaw)
        self.yaw_change = (float(b0[5][0]) - self.start_yaw + math.pi) % (2 * math.pi) - math.pi
        d = float(np.linalg.norm(self.goal - s))
        self.transfer = 0.0 if d < 0.01 and abs(self.yaw_change) < 0.01 else max(1.0, S9_PEAK * d / transfer_speed)
        self.ramp = min(max(S7_PEAK * base.max_speed() / ramp_accel, 1.0), 10.0)
        self.lead = self.transfer + self.ramp  # s before the base runs at its own speed
        self.loops = float(loops)
        self.period = self.lead + self.loops * float(base.period)  # s, the whole flight

    def base_time(self, t) -> np.ndarray:
        """τ(t): the base trajectory's time at flight time t (−∞ < τ ≤ 0 never: 0 during the transfer)."""
        t = np.asarray(t, dtype=np.float64)
        u = np.clip((t - self.transfer) / self.ramp, 0.0, 1.0)
        tau = self.ramp * _S7_INT(u)
        return np.where(t - self.transfer >= self.ramp, 0.5 * self.ramp + (t - self.transfer - self.ramp), tau)

    def flat(self, times: np.ndarray) -> FlatOutput:
        t = np.asarray(times, dtype=np.float64)
        n = t.shape[0]
        p, v, a, j, s = (np.zeros((n, 3)) for _ in range(5))
        yaw, yaw_rate, yaw_acc = np.zeros(n), np.zeros(n), np.zeros(n)
        A = t < self.transfer
        if A.any():
            T = self.transfer
            u = np.clip(t[A] / T, 0.0, 1.0)
            delta = self.goal - self.start
            for out, k in ((p, 0), (v, 1), (a, 2), (j, 3), (s, 4)):
                g = (_S9.deriv(k) if k else _S9)(u) / T ** k
                out[A] = (self.start if k == 0 else 0.0) + np.outer(g, delta)
            yaw[A] = self.start_yaw + self.yaw_change * _S9(u)
            yaw_rate[A] = self.yaw_change * _S9.deriv(1)(u) / T
            yaw_acc[A] = self.yaw_change * _S9.deriv(2)(u) / T ** 2
        B = ~A
        if B.any():
            tb = t[B] - self.transfer
            u = np.clip(tb / self.ramp, 0.0, 1.0)
            ramping = tb < self.ramp
            R = self.ramp
            t1 = np.where(ramping, _S7(u), 1.0)
            t2 = np.where(ramping, _S7.deriv(1)(u) / R, 0.0)
            t3 = np.where(ramping, _S7.deriv(2)(u) / R ** 2, 0.0)
            t4 = np.where(ramping, _S7.deriv(3)(u) / R ** 3, 0.0)
            P0, P1, P2, P3, P4, Y0, Y1, Y2 = self.base.flat(self.base_time(t[B]))
            c = lambda x: x[:, None]  # noqa: E731  (broadcast a time series over x, y, z)
            p[B] = P0
            v[B] = P1 * c(t1)
            a[B] = P2 * c(t1 ** 2) + P1 * c(t2)
            j[B] = P3 * c(t1 ** 3) + 3 * P2 * c(t1 * t2) + P1 * c(t3)
            s[B] = P4 * c(t1 ** 4) + 6 * P3 * c(t1 ** 2 * t2) + P2 * c(3 * t2 ** 2 + 4 * t1 * t3) + P1 * c(t4)
            yaw[B] = Y0
            yaw_rate[B] = Y1 * t1
            yaw_acc[B] = Y2 * t1 ** 2 + Y1 * t2
        return FlatOutput(p, v, a, j, s, yaw, yaw_rate, yaw_acc)
