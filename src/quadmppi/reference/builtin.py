"""The paper's four reference trajectories (Fig. 5, Table III) and their registry.

Each is a `HarmonicTrajectory`, a sum of sinusoids per axis, so every derivative up to
snap is exact:

    p(t) = c + Σ_k A_k sin(ω_k t + φ_k),    p⁽ⁿ⁾(t) = Σ_k ω_kⁿ A_k sin(ω_k t + φ_k + nπ/2)
    ψ(t) = ψ_0 + Σ_m b_m sin(ν_m t + χ_m)

with A_k ∈ R³. Geometry (yaw 0 throughout; ‖v‖max, ‖a‖max from Table III, a without
gravity); the value at t = 0 is where the vehicle starts, already at reference speed:

- ``eight``: horizontal figure eight at z = 3 m, x = A sin Ωt, y = (A/2) sin 2Ωt.
  With B = A/2, ‖v‖ = AΩ √(cos²Ωt + cos²2Ωt) peaks at AΩ√2 (t = 0) and
  ‖a‖ = AΩ² √(u + 16u(1−u)), u = sin²Ωt, peaks at (17/8) AΩ² (u = 17/32); so
  Ω = (a/v)(8√2/17), A = v/(Ω√2).  A ≈ 11.0 m, period ≈ 11.0 s. Starts at the centre.
- ``slanted_circle``: constant-speed circle, r = v²/a ≈ 6.04 m, Ω = a/v, in the plane
  through (0, 0, 5) m tilted 30° about the x axis (z from ≈ 2 to ≈ 8 m); period ≈ 6.7 s.
- ``line``: x = A sin Ωt along the x axis at z = 3 m (A = v²/a ≈ 7.61 m, Ω = a/v; speed
  peaks at the centre, acceleration at the turn points); period ≈ 3.9 s. Starts at the centre.
- ``circle``: horizontal constant-speed circle at z = 3 m centred at the origin,
  r = v²/a ≈ 10.2 m, Ω = a/v; period ≈ 7.6 s. Starts at (r, 0, 3) moving along +y.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .trajectory import FlatOutput, Trajectory

__all__ = ["ALL_NAMES", "EXTRA_NAMES", "HarmonicTrajectory", "NAMES", "TABLE_III", "get", "eight", "slanted_circle",
           "line", "circle", "pillar_line"]

NAMES: tuple[str, ...] = ("eight", "slanted_circle", "line", "circle")

#: Table III of the paper: name -> (‖v‖max [m/s], ‖a‖max [m/s²])
TABLE_III: dict[str, tuple[float, float]] = {
    "eight": (8.853, 7.571),
    "slanted_circle": (5.652, 5.289),
    "line": (12.271, 19.782),
    "circle": (8.459, 7.034),
}


@dataclass(frozen=True, eq=False, repr=False)
class HarmonicTrajectory(Trajectory):
    """p(t) = centre + Σ_k amplitudes[k] sin(frequencies[k] t + phases[k]); ψ likewise.

    amplitudes (K, 3) [m], frequencies (K,) [rad/s], phases (K,) [rad]; yaw terms
    yaw_amplitudes/frequencies/phases (M,) around yaw0 [rad]. Every frequency must be a
    whole multiple of 2π/period, so that the trajectory repeats every `period` seconds.
    """

    name: str
    period: float
    centre: np.ndarray
    amplitudes: np.ndarray
    frequencies: np.ndarray
    phases: np.ndarray
    yaw0: float = 0.0
    yaw_amplitudes: np.ndarray = field(default_factory=lambda: np.zeros(0))
    yaw_frequencies: np.ndarray = field(default_factory=lambda: np.zeros(0))
    yaw_phases: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        def arr(fname: str, shape: tuple[int, ...]) -> np.ndarray:
            x = np.array(getattr(self, fname), dtype=np.float64)
            if x.ndim < len(shape) and x.size == math.prod(shape):  # empty term lists, scalars
                x = x.reshape(shape)
            if x.shape != shape:
                raise ValueError(f"{self.name}: {fname} has shape {x.shape}, expected {shape}")
            if not np.isfinite(x).all():
                raise ValueError(f"{self.name}: {fname} = {x!r}: must be finite")
            x.flags.writeable = False
            object.__setattr__(self, fname, x)

        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"{self.name}: period = {self.period!r}: must be a finite number > 0 [s]")
        object.__setattr__(self, "period", float(self.period))
        object.__setattr__(self, "yaw0", float(self.yaw0))
        k = np.size(self.frequencies)
        m = np.size(self.yaw_frequencies)
        arr("centre", (3,))
        arr("amplitudes", (k, 3))
        arr("frequencies", (k,))
        arr("phases", (k,))
        arr("yaw_amplitudes", (m,))
        arr("yaw_frequencies", (m,))
        arr("yaw_phases", (m,))
        for fname in ("frequencies", "yaw_frequencies"):
            cycles = getattr(self, fname) * self.period / (2.0 * math.pi)
            bad = np.abs(cycles - np.round(cycles)) > 1e-9 * np.maximum(1.0, np.abs(cycles))
            if bad.any():
                raise ValueError(
                    f"{self.name}: {fname} = {getattr(self, fname).tolist()}: each must be a whole multiple "
                    f"of 2π/period = {2 * math.pi / self.period:.6g} rad/s"
                )

    def flat(self, times: np.ndarray) -> FlatOutput:
        """Exact p, v, a, j, s, ψ, ψ̇, ψ̈ at `times` (1-D): derivatives of sin/cos terms."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        w = self.frequencies
        arg = np.multiply.outer(t, w) + self.phases  # (n, K)
        sn, cs = np.sin(arg), np.cos(arg)
        w2 = w * w
        amp = self.amplitudes
        p = self.centre + sn @ amp
        v = (cs * w) @ amp
        a = -(sn * w2) @ amp
        j = -(cs * (w2 * w)) @ amp
        s = (sn * (w2 * w2)) @ amp
        n = t.shape[0]
        if self.yaw_frequencies.size:
            nu = self.yaw_frequencies
            yarg = np.multiply.outer(t, nu) + self.yaw_phases
            ysn, ycs = np.sin(yarg), np.cos(yarg)
            b = self.yaw_amplitudes
            yaw = self.yaw0 + ysn @ b
            yaw_rate = ycs @ (b * nu)
            yaw_acc = -(ysn @ (b * nu * nu))
        else:
            yaw = np.full(n, self.yaw0)
            yaw_rate = np.zeros(n)
            yaw_acc = np.zeros(n)
        return FlatOutput(p, v, a, j, s, yaw, yaw_rate, yaw_acc)


def _circle(name: str, vmax: float, amax: float, centre, e1, e2) -> HarmonicTrajectory:
    """Constant-speed circle p = c + r(cos Ωt e1 + sin Ωt e2), r = v²/a, Ω = a/v."""
    r, om = vmax * vmax / amax, amax / vmax
    e1, e2 = np.asarray(e1, float), np.asarray(e2, float)
    return HarmonicTrajectory(
        name=name,
        period=2.0 * math.pi / om,
        centre=np.asarray(centre, float),
        amplitudes=np.stack([r * e1, r * e2]),
        frequencies=np.array([om, om]),
        phases=np.array([math.pi / 2, 0.0]),
    )


def eight() -> HarmonicTrajectory:
    """Horizontal figure eight x = A sin Ωt, y = (A/2) sin 2Ωt at z = 3 m (Table III maxima exact)."""
    vmax, amax = TABLE_III["eight"]
    om = (amax / vmax) * 8.0 * math.sqrt(2.0) / 17.0
    amp = vmax / (om * math.sqrt(2.0))
    return HarmonicTrajectory(
        name="eight",
        period=2.0 * math.pi / om,
        centre=np.array([0.0, 0.0, 3.0]),
        amplitudes=np.array([[amp, 0.0, 0.0], [0.0, amp / 2.0, 0.0]]),
        frequencies=np.array([om, 2.0 * om]),
        phases=np.zeros(2),
    )


def slanted_circle(tilt_deg: float = 30.0) -> HarmonicTrajectory:
    """Constant-speed circle around (0, 0, 5) m in a plane tilted `tilt_deg` about the x axis."""
    vmax, amax = TABLE_III["slanted_circle"]
    tl = math.radians(tilt_deg)
    return _circle("slanted_circle", vmax, amax, [0.0, 0.0, 5.0], [1.0, 0.0, 0.0], [0.0, math.cos(tl), math.sin(tl)])


def line() -> HarmonicTrajectory:
    """Back and forth x = A sin Ωt along the x axis at z = 3 m, A = v²/a, Ω = a/v."""
    vmax, amax = TABLE_III["line"]
    om = amax / vmax
    return HarmonicTrajectory(
        name="line",
        period=2.0 * math.pi / om,
        centre=np.array([0.0, 0.0, 3.0]),
        amplitudes=np.array([[vmax * vmax / amax, 0.0, 0.0]]),
        frequencies=np.array([om]),
        phases=np.zeros(1),
    )


def circle() -> HarmonicTrajectory:
    """Horizontal constant-speed circle around (0, 0, 3) m, r = v²/a, Ω = a/v."""
    vmax, amax = TABLE_III["circle"]
    return _circle("circle", vmax, amax, [0.0, 0.0, 3.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])


def pillar_line(speed: float = 6.0, half_length: float = 10.0) -> HarmonicTrajectory:
    """Fig. 9: back and forth between (∓10, 0, 3) m, x = −L cos Ωt, passing x = 0 at `speed`.

    Starts at rest at (−L, 0, 3); Ω = speed / L (0.6 rad/s, period 10.5 s, ‖a‖max 3.6 m/s²).
    """
    om = speed / half_length
    return HarmonicTrajectory(
        name="pillar_line",
        period=2.0 * math.pi / om,
        centre=np.array([0.0, 0.0, 3.0]),
        amplitudes=np.array([[half_length, 0.0, 0.0]]),
        frequencies=np.array([om]),
        phases=np.array([-math.pi / 2.0]),
    )


#: Trajectories beyond the paper's four: the obstacle experiments' (Sec. IV-D).
EXTRA_NAMES: tuple[str, ...] = ("pillar_line",)
ALL_NAMES: tuple[str, ...] = NAMES + EXTRA_NAMES

_REGISTRY: dict[str, HarmonicTrajectory] = {
    f.__name__: f() for f in (eight, slanted_circle, line, circle, pillar_line)
}


def get(name: str) -> Trajectory:
    """The built-in trajectory `name` (one of `ALL_NAMES`); ValueError for any other name."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown trajectory {name!r}: expected one of {', '.join(ALL_NAMES)}") from None
