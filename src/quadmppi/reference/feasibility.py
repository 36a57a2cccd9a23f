"""Can the vehicle fly this reference? Its thrust and body rates against the vehicle's limits.

By differential flatness (`reference.flatness`) a reference p(t), ψ(t) needs, at every time,
the collective thrust F = m ‖a + g e_z‖ and the body rates ω(j, ψ̇) of `Trajectory.sample`.
The vehicle provides F ∈ [4 t_min, 4 t_max] and |ω_x|, |ω_y| ≤ ω_xy,max, |ω_z| ≤ ω_z,max (Table I).
`check` samples the reference (every `dt`, 5 ms by default; coarser beyond MAX_SAMPLES samples)
and names each limit it exceeds: where (time, position), how much is asked, how much there is,
and the ratio. Speed is reported (there is no speed limit in the model; drag grows with it)
beside the kinematic acceleration.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..vehicle import VehicleParams

MAX_SAMPLES = 200_000  # samples of one check (1000 s at 5 ms); a longer reference is sampled coarser


@dataclass(frozen=True)
class Feasibility:
    """What a reference asks of a vehicle (module docstring)."""

    max_speed: float  # m/s, ‖v‖ max
    max_accel: float  # m/s², ‖a‖ max (kinematic, without gravity)
    thrust_min: float  # N, least collective thrust asked
    thrust_max: float  # N, most collective thrust asked
    rate_xy_max: float  # rad/s, max |ω_x|, |ω_y|
    rate_z_max: float  # rad/s, max |ω_z|
    problems: tuple[str, ...]  # one line per limit exceeded

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self) -> str:
        return (f"‖v‖max {self.max_speed:.2f} m/s, ‖a‖max {self.max_accel:.2f} m/s², thrust "
                f"{self.thrust_min:.1f}–{self.thrust_max:.1f} N, rates ≤ {self.rate_xy_max:.2f} (xy) / "
                f"{self.rate_z_max:.2f} (z) rad/s")


def check(trajectory, vehicle: VehicleParams | None = None, duration: float | None = None,
          dt: float = 0.005) -> Feasibility:
    """The reference over [0, duration] (default one period) against `vehicle`'s limits."""
    v = vehicle or VehicleParams.paper_sim()
    T = float(trajectory.period if duration is None else duration)
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"duration = {duration!r}: must be a finite number > 0 s")
    dt = max(dt, T / MAX_SAMPLES)  # a long reference: coarser, within memory
    t = np.arange(0.0, T + 0.5 * dt, dt)
    try:
        ref = trajectory.sample(t, mass=v.mass, gravity=v.gravity)
    except ValueError as exc:  # flatness fails where the thrust vanishes (free fall)
        return Feasibility(math.nan, math.nan, 0.0, math.nan, math.nan, math.nan,
                           (f"{getattr(trajectory, 'name', 'reference')}: {exc}",))
    speed = np.linalg.norm(ref.v, axis=1)
    accel = np.linalg.norm(ref.a, axis=1)
    F = np.asarray(ref.thrust, dtype=np.float64)
    w = ref.body_rates
    wxy = np.max(np.abs(w[:, 0:2]), axis=1)
    wz = np.abs(w[:, 2])
    name = getattr(trajectory, "name", "reference")
    problems = []

    def where(i: int) -> str:
        p = ref.p[i]
        return f"t = {t[i]:.2f} s (p = [{p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}] m)"

    for asked, limit, what, unit, above in (
            (F, v.thrust_max, "collective thrust", "N", True),
            (F, v.thrust_min, "collective thrust", "N", False),
            (wxy, v.omega_xy_max, "roll/pitch rate", "rad/s", True),
            (wz, v.omega_z_max, "yaw rate", "rad/s", True)):
        bad = asked > limit * (1 + 1e-9) if above else asked < limit * (1 - 1e-9)
        if bad.any():
            i = int(np.argmax(asked)) if above else int(np.argmin(asked))
            ratio = asked[i] / limit if above else (limit / asked[i] if asked[i] > 0 else math.inf)
            problems.append(f"{name}: needs {what} {asked[i]:.2f} {unit} at {where(i)}; the vehicle has "
                            f"{'at most' if above else 'at least'} {limit:.2f} {unit} ({ratio:.2f}×; "
                            f"{100 * bad.mean():.0f} % of the reference)")
    return Feasibility(float(speed.max()), float(accel.max()), float(F.min()), float(F.max()), float(wxy.max()),
                       float(wz.max()), tuple(problems))
