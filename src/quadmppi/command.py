"""The command every controller returns, and the controller interface."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Command:
    """Collective thrust [N] and desired body rates [rad/s] (body FLU), paper eq. 7."""

    thrust: float
    body_rates: np.ndarray

    def as_array(self) -> np.ndarray:
        """u = [F_t, ωx_d, ωy_d, ωz_d]."""
        return np.array([self.thrust, *self.body_rates], dtype=np.float64)


class Controller(Protocol):
    """What `sim.fly` and the experiments need of a controller."""

    name: str

    def reset(self, state: np.ndarray, t: float = 0.0) -> None: ...

    def step(self, t: float, state: np.ndarray, trajectory) -> Command: ...


def check_state(state: np.ndarray, field: str = "state") -> np.ndarray:
    """Validate a 13-vector state: finite, unit quaternion (within 1e-3)."""
    x = np.asarray(state, dtype=np.float64)
    if x.shape != (13,):
        raise ValueError(f"{field}: shape {x.shape}, expected (13,) = [p, q(wxyz), v, ω]")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{field}: contains NaN or inf ({x.tolist()})")
    qn = float(np.linalg.norm(x[3:7]))
    if abs(qn - 1.0) > 1e-3:
        raise ValueError(f"{field}: quaternion norm {qn:.6f}, expected a unit quaternion (|q| = 1 ± 1e-3)")
    return x


def validated(state: np.ndarray, safe_mode: bool) -> np.ndarray | None:
    """`check_state(state)`; with `safe_mode` a bad state gives None (the caller's safe command)
    instead of the ValueError."""
    try:
        return check_state(state)
    except ValueError:
        if safe_mode:
            return None
        raise
