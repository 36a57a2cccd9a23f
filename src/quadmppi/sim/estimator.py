"""What the state estimator of a real vehicle gets wrong: correlated noise, a drifting bias, latency.

The controller never sees the plant's state, only an estimate

    x̂(t) = x(t − L) + b(t) + n(t) + white noise,

with
- L the estimator's latency (`latency`, rounded to whole plant steps): the estimate the
  controller gets at t describes the vehicle at t − L;
- n a first-order Gauss–Markov process per axis of position and velocity,
  n_{k+1} = e^{−h/τ} n_k + σ √(1 − e^{−2h/τ}) w_k, w ~ N(0, 1): stationary standard deviation σ,
  autocorrelation e^{−|Δt|/τ} (an EKF's output error is coloured, not white);
- b a slowly drifting bias, the same process with the long time constant `bias_tau` (a GNSS
  or visual-odometry drift that the filter cannot observe), started from its stationary
  distribution: the vehicle takes off with whatever bias it has;
- white noise on every component, the `*_noise_std` fields of `PlantParams` (attitude as a
  small body rotation), drawn by the caller's generator as before.

Every process is exact for any step h, so the statistics do not depend on the control period.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..validation import Params, finite


@dataclass(frozen=True)
class EstimatorParams(Params):
    """Errors of the state estimate beyond white noise (module docstring)."""

    position_std: float = 0.0  # m, Gauss–Markov noise on each position axis (stationary σ)
    position_tau: float = 0.2  # s, its correlation time
    velocity_std: float = 0.0  # m/s, Gauss–Markov noise on each velocity axis
    velocity_tau: float = 0.1  # s
    position_bias_std: float = 0.0  # m, drifting bias on each position axis (stationary σ)
    velocity_bias_std: float = 0.0  # m/s, drifting bias on each velocity axis
    bias_tau: float = 60.0  # s, correlation time of the biases
    latency: float = 0.0  # s, age of the estimate when the controller receives it

    def __post_init__(self) -> None:
        for name in ("position_std", "velocity_std", "position_bias_std", "velocity_bias_std"):
            object.__setattr__(self, name, finite(name, getattr(self, name), lo=0.0, unit="m" if "position" in name else "m/s"))
        for name in ("position_tau", "velocity_tau", "bias_tau"):
            object.__setattr__(self, name, finite(name, getattr(self, name), lo=0.0, strict=True, unit="s"))
        object.__setattr__(self, "latency", finite("latency", self.latency, lo=0.0, hi=1.0, unit="s"))


    @property
    def active(self) -> bool:
        """True when any coloured noise or bias is configured (latency aside)."""
        return any(s > 0.0 for s in (self.position_std, self.velocity_std, self.position_bias_std,
                                     self.velocity_bias_std))


def gauss_markov_step(z: np.ndarray, std: float, tau: float, h: float, w: np.ndarray) -> np.ndarray:
    """Exact step of the stationary first-order Gauss–Markov process over h: e^{−h/τ} z + σ√(1 − e^{−2h/τ}) w."""
    a = math.exp(-h / tau)
    return a * z + std * math.sqrt(max(0.0, 1.0 - a * a)) * w


class EstimateErrors:
    """The coloured noise and biases of one run, advanced each time an estimate is taken."""

    def __init__(self, params: EstimatorParams, seed: int = 0) -> None:
        self.params = params
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED_E57]))
        p = params
        z = self._rng.standard_normal((4, 3))
        # noise and biases start stationary; rows: position noise, velocity noise, position bias, velocity bias
        self._z = z * np.array([[p.position_std], [p.velocity_std], [p.position_bias_std], [p.velocity_bias_std]])
        self._t: float | None = None

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position error, velocity error) at time t [s]: noise + bias, each (3,)."""
        p = self.params
        if self._t is not None and t > self._t:
            h = t - self._t
            w = self._rng.standard_normal((4, 3))
            z = self._z
            z[0] = gauss_markov_step(z[0], p.position_std, p.position_tau, h, w[0])
            z[1] = gauss_markov_step(z[1], p.velocity_std, p.velocity_tau, h, w[1])
            z[2] = gauss_markov_step(z[2], p.position_bias_std, p.bias_tau, h, w[2])
            z[3] = gauss_markov_step(z[3], p.velocity_bias_std, p.bias_tau, h, w[3])
        self._t = t if self._t is None else max(self._t, t)
        return self._z[0] + self._z[2], self._z[1] + self._z[3]
