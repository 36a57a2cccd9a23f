"""`Trajectory` (a time-parameterised flat output) and `ReferenceSample` (full reference states)."""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..vehicle import VehicleParams
from .flatness import flat_to_state

__all__ = ["FlatOutput", "ReferenceSample", "Trajectory", "as_times"]

_MASS = VehicleParams.mass  # 1.21 kg, Table I
_GRAVITY = VehicleParams.gravity  # 9.81 m/s²

class FlatOutput(NamedTuple):
    """A flat output at n times (a tuple: `p, v, a, j, s, yaw, yaw_rate, yaw_acc = traj.flat(t)`
    still unpacks it). World ENU, SI units."""

    p: np.ndarray  # (n, 3) position [m]
    v: np.ndarray  # (n, 3) velocity [m/s]
    a: np.ndarray  # (n, 3) acceleration [m/s²], kinematic (without gravity)
    j: np.ndarray  # (n, 3) jerk [m/s³]
    s: np.ndarray  # (n, 3) snap [m/s⁴]
    yaw: np.ndarray  # (n,) heading ψ [rad]
    yaw_rate: np.ndarray  # (n,) ψ̇ [rad/s]
    yaw_acc: np.ndarray  # (n,) ψ̈ [rad/s²]


def as_times(times) -> np.ndarray:
    """Times as a 1-D float64 array (a scalar becomes shape (1,)); ValueError if not finite."""
    t = np.asarray(times, dtype=np.float64)
    if t.ndim == 0:
        t = t.reshape(1)
    elif t.ndim != 1:
        raise ValueError(f"times: shape {t.shape}: expected a scalar or a 1-D array")
    if not np.isfinite(t).all():
        raise ValueError("times: contains NaN or inf")
    return t


@dataclass(frozen=True, eq=False)
class ReferenceSample:
    """A reference at n times: the flat output and the full states derived from it.

    t (n,) [s]; p, v, a, j, s (n, 3): position [m] and its derivatives to snap (world
    ENU); yaw, yaw_rate, yaw_acc (n,) [rad, rad/s, rad/s²]; state (n, 13) =
    [p, q, v, ω] (q body→world scalar first, ω body FLU); thrust (n,) collective [N].
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    s: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_acc: np.ndarray
    state: np.ndarray
    thrust: np.ndarray

    @classmethod
    def from_flat(cls, t: np.ndarray, flat: FlatOutput, mass: float = _MASS, gravity: float = _GRAVITY) -> "ReferenceSample":
        """Build from a flat output via differential flatness (`flat_to_state`)."""
        p, v, a, j, s, yaw, yaw_rate, yaw_acc = flat
        q, omega, thrust = flat_to_state(p, v, a, j, yaw, yaw_rate, mass, gravity)
        state = np.concatenate([p, q, v, omega], axis=1)
        return cls(t, p, v, a, j, s, yaw, yaw_rate, yaw_acc, state, thrust)

    @property
    def q(self) -> np.ndarray:
        """Attitude quaternions (n, 4), a view of state[:, 3:7]."""
        return self.state[:, 3:7]

    @property
    def body_rates(self) -> np.ndarray:
        """Body rates ω (n, 3) [rad/s, body FLU], a view of state[:, 10:13]."""
        return self.state[:, 10:13]

    def __len__(self) -> int:
        return self.t.shape[0]


class Trajectory(ABC):
    """A flat output p(t) (to snap) and heading ψ(t); `sample` adds q, ω, F by flatness.

    Subclasses set `name` and `period` (duration of one loop [s]) and implement `flat`.
    """

    name: str
    period: float

    @abstractmethod
    def flat(self, times: np.ndarray) -> FlatOutput:
        """(p, v, a, j, s, yaw, yaw_rate, yaw_acc) at a 1-D float64 array of times."""

    def sample(self, times, mass: float = _MASS, gravity: float = _GRAVITY) -> ReferenceSample:
        """The reference at `times` (scalar or 1-D array, seconds) for a vehicle of `mass` [kg]."""
        t = as_times(times)
        return ReferenceSample.from_flat(t, self.flat(t), mass, gravity)

    def _dense(self, dt: float) -> np.ndarray:
        return np.arange(0.0, self.period + 0.5 * dt, dt)

    def max_speed(self, dt: float = 1e-3) -> float:
        """max ‖v‖ [m/s] over one period, sampled every `dt` seconds."""
        v = self.flat(self._dense(dt))[1]
        return float(np.sqrt(np.einsum("ij,ij->i", v, v).max()))

    def max_accel(self, dt: float = 1e-3) -> float:
        """max ‖a‖ [m/s²] (kinematic, without gravity) over one period, sampled every `dt`."""
        a = self.flat(self._dense(dt))[2]
        return float(np.sqrt(np.einsum("ij,ij->i", a, a).max()))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, period={self.period:.4g})"
