"""Wind for the plant: Dryden turbulence (MIL-F-8785C, low altitude) and discrete 1−cos gusts.

Building blocks for the plant kernel; everything here is ENU (z up), SI, float64.

Turbulence intensity and scales (MIL-F-8785C §3.7.2.3, low altitude, h < 1000 ft): with h in
feet, clamped to [10 ft, 1000 ft], and W20 the mean wind speed at 20 ft (6.1 m),

    L_w = h,   L_u = L_v = h / (0.177 + 0.000823 h)^1.2                     [ft]
    σ_w = 0.1 W20,   σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4

(MIL-HDBK-1797 halves L_v and L_w; this module follows 8785C, as MATLAB's Dryden block does
with its "MIL-F-8785C" option). At h = 1000 ft all three L are 1000 ft and all σ equal 0.1 W20.

Spectra in the spatial frequency Ω [rad/m] (one-sided, ∫₀^∞ Φ dΩ = σ²):

    Φ_u(Ω) = σ_u² (2 L_u/π) / (1 + L_u² Ω²)                  autocorrelation f(ξ) = e^{−ξ/L_u}
    Φ_v(Ω) = σ_v² (L_v/π) (1 + 3 L_v² Ω²) / (1 + L_v² Ω²)²   autocorrelation g(ξ) = e^{−ξ/L}(1 − ξ/(2L))

(Φ_w as Φ_v with σ_w, L_w). The turbulence is *frozen* (Taylor): a field in space that the
vehicle flies through, so the forming filters run in distance s through the air mass,
ds = airspeed · dt per plant step, and the airspeed may change from step to step.

Forming filters, unit variance, scaled by σ at the output (n_k white N(0, 1)):

* longitudinal, the exact discretisation of dz/ds = −z/L + √(2/L) η:
  z ← a z + √(1 − a²) n,  a = e^{−ds/L}  (exact for any ds: corr(z(s), z(s+ξ)) = e^{−ξ/L});
* transverse, a cascade of two first-order low passes with the same L:
  z1 as above; dz2/ds = (z1 − z2)/L discretised with z1 replaced by its mean over the step,
  z2 ← a z2 + (1 − a)(z1 + z1')/2  (z1' = the updated z1);
  output y = (√3 z1 + (1 − √3) z2)/√2.
  In continuous distance this is exact: z2 = z1 through 1/(1 + L d/ds), the transfer function
  of y is (α + β + α i L Ω)/(1 + i L Ω) with α = √(3/2), β = (1 − √3)/√2, so
  |·|² = ((α + β)² + α² L² Ω²)/(1 + L² Ω²) = ½ (1 + 3 L² Ω²)/(1 + L² Ω²) times the
  spectrum 2 L/(1 + L² Ω²) of z1: the Dryden transverse form with σ = 1. The stationary
  moments are var z1 = 1, var z2 = cov(z1, z2) = ½, and with τ = ξ/L
  R11 = e^{−τ}, R22 = ½ (1 + τ) e^{−τ}, R12 + R21 = (1 + τ) e^{−τ}, so
  R_y = e^{−τ} [α² + ½ β² (1 + τ) + α β (1 + τ)] = e^{−τ} (1 − τ/2) = g(ξ), var y = 1.
  The averaged-z1 step keeps var z1 = 1, var z2 = cov = ½ *exactly* for every ds (hence
  var y = 1 exactly); the correlations at a lag ξ are O((ds/L)²) off g(ξ) (2·10⁻⁴ at
  ds/L = 0.1). Holding the old z1 instead would make var y = 1 + 0.32 ds/L + O(ds²).

State: z = [z_u, z1_v, z2_v, z1_w, z2_w] (5 floats). The three normals of plant step k are a
pure function of (key, k, i), i = 0 (u), 1 (v), 2 (w): SplitMix64 (`mix64`) at stream
positions 2c + 1, 2c + 2, c = 4k + i, gives two 53-bit uniforms u₁ ∈ (0, 1], u₂ ∈ [0, 1);
n = √(−2 ln u₁) cos(2π u₂) (Box–Muller). So a series is the same however it is cut into
calls, and the turbulence of a run is reproducible from its seed.

Discrete gusts (MIL-F-8785C §3.7.5, 1−cos shape), τ = t − start, d = length, per row:

    v(τ) = A (1 − cos(π τ/d))/2            0 ≤ τ ≤ d          (rise)
         = A                               d ≤ τ ≤ d + hold
         = A (1 + cos(π (τ − d − hold)/d))/2   d + hold ≤ τ ≤ 2d + hold   (mirror-image fall)
         = 0                               elsewhere;

the gusts of all rows add.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, uint64

from ..mppi.noise import mix64
from ..validation import Params, finite, vector

# ---------------------------------------------------------------------------- constants

KNOT = 1852.0 / 3600.0  # m/s per knot (international nautical mile per hour)
FOOT = 0.3048  # m per international foot
W20_HEIGHT = 20.0 * FOOT  # m, the height (20 ft = 6.1 m) at which W20 is the mean wind speed
H_MIN_FT = 10.0  # ft, lower clamp of the low-altitude formulas
H_MAX_FT = 1000.0  # ft, upper end of the low-altitude region

# W20 [m/s] of the MIL-F-8785C low-altitude intensities (15, 30, 45 kt).
INTENSITIES = {"light": 15.0 * KNOT, "moderate": 30.0 * KNOT, "severe": 45.0 * KNOT}

N_STATE = 5  # [z_u, z1_v, z2_v, z1_w, z2_w]

SQRT3 = math.sqrt(3.0)
_Y1 = SQRT3 / math.sqrt(2.0)  # α = √3/√2, weight of z1
_Y2 = (1.0 - SQRT3) / math.sqrt(2.0)  # β = (1 − √3)/√2, weight of z2

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_TURB_SALT = np.uint64(0x5DEECE66D1CE4E5B)  # separates turbulence keys from other streams
_INIT_SALT = np.uint64(0xD1B54A32D192ED03)  # separates the initial state from the step normals
_TWO_M53 = 1.0 / 9007199254740992.0  # 2⁻⁵³
_TWO_PI = 2.0 * math.pi

# ---------------------------------------------------------------------------- kernels


@njit(cache=True)
def dryden_scales(w20, h):
    """MIL-F-8785C low-altitude intensities and scales at height h [m] for W20 [m/s].

    With h in feet clamped to [10, 1000]: L_w = h, L_u = L_v = h/(0.177 + 0.000823 h)^1.2,
    σ_w = 0.1 W20, σ_u = σ_v = σ_w/(0.177 + 0.000823 h)^0.4.
    Returns (σ_u, σ_v, σ_w, L_u, L_v, L_w) in m/s and m.
    """
    hf = min(max(h / FOOT, H_MIN_FT), H_MAX_FT)
    r = 0.177 + 0.000823 * hf
    s_w = 0.1 * w20
    s_u = s_w / r ** 0.4
    l_u = hf / r ** 1.2 * FOOT
    return s_u, s_u, s_w, l_u, l_u, hf * FOOT


@njit(cache=True)
def _normal(key, c):
    """N(0, 1) number c of stream `key`: Box–Muller on two 53-bit uniforms of SplitMix64."""
    key = uint64(key)
    p = uint64(2) * uint64(c)
    h1 = mix64(key + (p + uint64(1)) * _GOLDEN)
    h2 = mix64(key + (p + uint64(2)) * _GOLDEN)
    u1 = (float(h1 >> uint64(11)) + 1.0) * _TWO_M53  # (0, 1]
    u2 = float(h2 >> uint64(11)) * _TWO_M53  # [0, 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


@njit(cache=True)
def step_normal(key, k, i):
    """The white N(0, 1) number i (0 = u, 1 = v, 2 = w) of plant step k: stream position 4k + i."""
    return _normal(key, uint64(4) * uint64(k) + uint64(i))


@njit(cache=True)
def turbulence_init(z, key):
    """Write into z (5,) a draw from the stationary distribution of the filter state:
    z_u, z1 ~ N(0, 1); z2 = ½ z1 + ½ n (so var z2 = ½, cov(z1, z2) = ½), from stream
    mix64(key + salt), independent of the step normals."""
    ik = mix64(key + _INIT_SALT)
    z[0] = _normal(ik, uint64(0))
    n1 = _normal(ik, uint64(1))
    z[1] = n1
    z[2] = 0.5 * n1 + 0.5 * _normal(ik, uint64(2))
    n3 = _normal(ik, uint64(3))
    z[3] = n3
    z[4] = 0.5 * n3 + 0.5 * _normal(ik, uint64(4))


@njit(cache=True)
def turbulence_step(z, key, k, w20, airspeed, h, dt):
    """Advance the Dryden filter state z (5,) in place by one plant step; return (u, v, w).

    ds = airspeed · dt is the distance flown through the air (airspeed > 0, floored by the
    caller); σ and L from `dryden_scales(w20, h)`. With a = e^{−ds/L}, n_i = step_normal(key, k, i):
      z_u ← a_u z_u + √(1 − a_u²) n_0                                   u = σ_u z_u
      z1 ← a z1 + √(1 − a²) n,  z2 ← a z2 + (1 − a)(z1_old + z1_new)/2,  y = (√3 z1 + (1 − √3) z2)/√2
    for v (n_1, L_v) and w (n_2, L_w); v = σ_v y_v, w = σ_w y_w.
    (u, v, w) [m/s] are in the wind axes (`wind_axes`): u along the mean wind, w up.
    key: uint64 (`turbulence_key`); k: the global plant-step index (int ≥ 0).
    """
    s_u, s_v, s_w, l_u, l_v, l_w = dryden_scales(w20, h)
    ds = airspeed * dt
    # longitudinal (L_u = L_v in 8785C, but keep them separate for clarity)
    c = -math.expm1(-ds / l_u)  # 1 − a
    z[0] = (1.0 - c) * z[0] + math.sqrt(c * (2.0 - c)) * step_normal(key, k, 0)  # 1 − a² = c (2 − c)
    # lateral
    c = -math.expm1(-ds / l_v)
    a = 1.0 - c
    z1 = a * z[1] + math.sqrt(c * (2.0 - c)) * step_normal(key, k, 1)
    z[2] = a * z[2] + 0.5 * c * (z[1] + z1)
    z[1] = z1
    # vertical
    c = -math.expm1(-ds / l_w)
    a = 1.0 - c
    z1 = a * z[3] + math.sqrt(c * (2.0 - c)) * step_normal(key, k, 2)
    z[4] = a * z[4] + 0.5 * c * (z[3] + z1)
    z[3] = z1
    return (s_u * z[0],
            s_v * (_Y1 * z[1] + _Y2 * z[2]),
            s_w * (_Y1 * z[3] + _Y2 * z[4]))


@njit(cache=True)
def turbulence_series(z, key, k0, w20, airspeed, h, dt, out):
    """out[j] = turbulence_step(z, key, k0 + j, w20, airspeed[j], h[j], dt) for j < len(out)."""
    for j in range(out.shape[0]):
        u, v, w = turbulence_step(z, key, k0 + j, w20, airspeed[j], h[j], dt)
        out[j, 0] = u
        out[j, 1] = v
        out[j, 2] = w


@njit(cache=True)
def gust_velocity(G, t):
    """Sum of the 1−cos gusts of the rows [start, length, hold, ax, ay, az] of G at time t [s].

    τ = t − start, d = length: shape (1 − cos(π τ/d))/2 on [0, d], 1 on [d, d + hold],
    (1 + cos(π (τ − d − hold)/d))/2 on [d + hold, 2d + hold], 0 elsewhere; times (ax, ay, az).
    Returns (gx, gy, gz) [m/s], world frame.
    """
    gx = 0.0
    gy = 0.0
    gz = 0.0
    for r in range(G.shape[0]):
        tau = t - G[r, 0]
        d = G[r, 1]
        hold = G[r, 2]
        if tau <= 0.0 or tau >= 2.0 * d + hold:
            continue
        if tau < d:
            s = 0.5 * (1.0 - math.cos(math.pi * tau / d))
        elif tau <= d + hold:
            s = 1.0
        else:
            s = 0.5 * (1.0 + math.cos(math.pi * (tau - d - hold) / d))
        gx += s * G[r, 3]
        gy += s * G[r, 4]
        gz += s * G[r, 5]
    return gx, gy, gz


# ---------------------------------------------------------------------------- Python side


@njit(cache=True)
def _turbulence_key(seed):
    return mix64(mix64(seed ^ _TURB_SALT) + _GOLDEN)


def turbulence_key(seed: int) -> np.uint64:
    """The uint64 key of a run's turbulence: a SplitMix64 hash of the seed (taken mod 2⁶⁴),
    salted so that it differs from the controller's noise keys for the same seed."""
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, (bool, np.bool_)):
        raise ValueError(f"seed = {seed!r}: must be an integer")
    return np.uint64(_turbulence_key(np.uint64(int(seed) % (1 << 64))))


def initial_turbulence_state(key) -> np.ndarray:
    """A (5,) filter state [z_u, z1_v, z2_v, z1_w, z2_w] drawn from the stationary distribution
    (see `turbulence_init`), so that a run starts in steady turbulence; a function of key only."""
    z = np.empty(N_STATE)
    turbulence_init(z, np.uint64(key))
    return z


def wind_axes(mean_wind) -> np.ndarray:
    """(3, 3) rotation whose columns are the turbulence axes (u, v, w) in the world frame.

    u: the horizontal direction of the mean wind (world x when its horizontal speed is below
    0.1 m/s); w = +z (up); v = w × u, so (u, v, w) is right-handed and world = R @ (u, v, w).
    """
    wx, wy, _ = vector("mean_wind", mean_wind, 3)
    sp = math.hypot(wx, wy)
    ux, uy = (wx / sp, wy / sp) if sp >= 0.1 else (1.0, 0.0)
    return np.array([[ux, -uy, 0.0],
                     [uy, ux, 0.0],
                     [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Dryden(Params):
    """Dryden turbulence (MIL-F-8785C low altitude), parameters of the forming filters."""

    intensity: str = "moderate"  # light | moderate | severe: W20 = 15, 30, 45 kt
    w20: float | None = None  # m/s, wind speed at 20 ft (6.1 m); overrides `intensity`
    altitude: float | None = None  # m, fixed height for σ and L; None = the vehicle's height each step
    min_airspeed: float = 1.0  # m/s, floor on the airspeed that turns distance into time

    def __post_init__(self) -> None:
        if not isinstance(self.intensity, str) or self.intensity not in INTENSITIES:
            raise ValueError(f"intensity = {self.intensity!r}: expected one of {', '.join(INTENSITIES)}")
        if self.w20 is not None:
            object.__setattr__(self, "w20", finite("w20", self.w20, lo=0.0, unit="m/s"))
        if self.altitude is not None:
            object.__setattr__(self, "altitude", finite("altitude", self.altitude, lo=0.0, unit="m"))
        object.__setattr__(self, "min_airspeed",
                           finite("min_airspeed", self.min_airspeed, lo=0.0, strict=True, unit="m/s"))

    @staticmethod
    def _per_step(name: str, value, n: int) -> np.ndarray:
        try:
            arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a number or an array of shape ({n},)") from None
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: must be finite")
        return arr

    @property
    def wind_at_6m(self) -> float:
        """W20 [m/s]: `w20` if given, else the intensity's."""
        return self.w20 if self.w20 is not None else INTENSITIES[self.intensity]

    def height(self, h: float | None = None) -> float:
        """The height [m] the scales use: `altitude` if fixed, else h."""
        if self.altitude is not None:
            return self.altitude
        if h is None:
            raise ValueError("h = None: a height is needed when altitude is None")
        return finite("h", h, lo=0.0, unit="m")

    def scales(self, h: float | None = None) -> tuple[float, float, float, float, float, float]:
        """(σ_u, σ_v, σ_w, L_u, L_v, L_w) [m/s, m] at h (or at `altitude` when fixed)."""
        return dryden_scales(self.wind_at_6m, self.height(h))

    def series(self, n: int, dt: float, airspeed, h=None, seed: int = 0) -> np.ndarray:
        """(n, 3) turbulence (u, v, w) [m/s] in the wind axes at plant steps k = 0 … n−1.

        Starts from `initial_turbulence_state(turbulence_key(seed))` and calls `turbulence_step`
        each step. airspeed [m/s]: a number or (n,) array, floored at `min_airspeed`;
        h [m]: a number or (n,) array (ignored when `altitude` is fixed).
        """
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 0:
            raise ValueError(f"n = {n!r}: must be an integer >= 0")
        dt = finite("dt", dt, lo=0.0, strict=True, unit="s")
        va = self._per_step("airspeed", airspeed, n)
        va = np.ascontiguousarray(np.maximum(va, self.min_airspeed))
        if self.altitude is not None:
            hh = np.full(n, self.altitude)
        else:
            if h is None:
                raise ValueError("h = None: a height is needed when altitude is None")
            hh = np.ascontiguousarray(self._per_step("h", h, n))
        key = turbulence_key(seed)
        z = initial_turbulence_state(key)
        out = np.empty((n, 3))
        turbulence_series(z, key, 0, self.wind_at_6m, va, hh, dt, out)
        return out


@dataclass(frozen=True)
class Gust(Params):
    """A discrete 1−cos gust (MIL-F-8785C): rise over `length`, `hold`, mirror-image fall."""

    start: float  # s, when the rise begins
    length: float  # s, rise time d_m (and fall time)
    amplitude: tuple[float, float, float]  # m/s, world frame, the plateau velocity
    hold: float = 0.0  # s, time at full amplitude between rise and fall

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", finite("start", self.start, lo=0.0, unit="s"))
        object.__setattr__(self, "length", finite("length", self.length, lo=0.0, strict=True, unit="s"))
        object.__setattr__(self, "amplitude", vector("amplitude", self.amplitude, 3, unit="m/s"))
        object.__setattr__(self, "hold", finite("hold", self.hold, lo=0.0, unit="s"))

    @property
    def duration(self) -> float:
        """s, rise + hold + fall."""
        return 2.0 * self.length + self.hold

    def as_row(self) -> tuple[float, float, float, float, float, float]:
        return (self.start, self.length, self.hold, *self.amplitude)


def pack_gusts(gusts) -> np.ndarray:
    """(n, 6) float64 rows [start, length, hold, ax, ay, az] for `gust_velocity`; (0, 6) if none."""
    gusts = tuple(gusts) if gusts is not None else ()
    for i, g in enumerate(gusts):
        if not isinstance(g, Gust):
            raise ValueError(f"gusts[{i}] = {g!r}: must be a Gust")
    out = np.zeros((len(gusts), 6))
    for i, g in enumerate(gusts):
        out[i] = g.as_row()
    return out
