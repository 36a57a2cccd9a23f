"""The command every controller returns, and the controller interface.

Hostile input (docs/decisions.md, "Hostile input"): `screen_state`, `check_time` and
`sample_reference` are what every controller's `step` runs its input through. Without
`safe_mode` an unusable state, time or reference is a `ValueError` that names the field, the
value and what is allowed; with it the controller flies its fallback and says so in
`Command.status`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
from numba import njit

# -- Command.status: what produced a command, least to most severe. The index in STATUSES is the
# code that `FlightLog.status` stores (0 = ok). A command carries one status: the most severe
# that applies (`worse`).
OK = "ok"  # computed as usual from the state and the reference
REPAIRED = "repaired"  # computed from a repaired state: a non-unit (nonzero) quaternion normalised
DEADLINE = "deadline"  # the iteration ran late: the previous plan advanced in time (MPPI)
FALLBACK = "fallback"  # the controller's own computation failed (MPC: QP unsolved → SE(3) position
# loop; any controller: a non-finite result → hover thrust, zero rates)
INVALID_REFERENCE = "invalid_reference"  # the reference gave NaN/inf (or raised): the controller's
# hold fallback (see each controller's `step`)
INVALID_STATE = "invalid_state"  # the state or its time is unusable (NaN/inf, zero quaternion, not
# 13 numbers): the last plan while it lasts (MPPI), else hover thrust with zero rates
STATUSES = (OK, REPAIRED, DEADLINE, FALLBACK, INVALID_REFERENCE, INVALID_STATE)

QUAT_TOLERANCE = 1e-3  # |‖q‖ − 1| accepted as a unit quaternion
QUAT_MIN_NORM = 1e-6  # ‖q‖ below this is a zero quaternion (no attitude to repair)


def worse(*statuses: str) -> str:
    """The most severe of `statuses` (their order in STATUSES)."""
    return max(statuses, key=STATUSES.index)


@dataclass(frozen=True)
class Command:
    """Collective thrust [N] and desired body rates [rad/s] (body FLU), paper eq. 7, and `status`:
    what produced it, one of STATUSES (module constants OK, REPAIRED, DEADLINE, FALLBACK,
    INVALID_REFERENCE, INVALID_STATE; default OK). Every controller's command is finite and
    within the vehicle's limits whatever its status."""

    thrust: float
    body_rates: np.ndarray
    status: str = OK

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status = {self.status!r}: must be one of {', '.join(STATUSES)}")

    def as_array(self) -> np.ndarray:
        """u = [F_t, ωx_d, ωy_d, ωz_d]."""
        u = np.empty(4)  # (filled, not built from a list: half the time, once per control period)
        u[0] = self.thrust
        u[1:] = self.body_rates
        return u

    def with_status(self, status: str) -> "Command":
        """The same command with `status` (unchanged when it is the same)."""
        return self if status == self.status else replace(self, status=status)

    @classmethod
    def unchecked(cls, thrust: float, body_rates: np.ndarray, status: str) -> "Command":
        """`Command(thrust, body_rates, status)` for a status that is one of STATUSES already (a
        controller's own constants), without the check: the frozen dataclass's `__init__` and
        `__post_init__` take a microsecond, once per control period. The same object otherwise."""
        c = _NEW(cls)
        d = c.__dict__
        d["thrust"], d["body_rates"], d["status"] = thrust, body_rates, status
        return c


_NEW = object.__new__


class Controller(Protocol):
    """What `sim.fly` and the experiments need of a controller."""

    name: str

    def reset(self, state: np.ndarray, t: float = 0.0) -> None: ...

    def step(self, t: float, state: np.ndarray, trajectory) -> Command: ...


def _vector(state, field: str) -> np.ndarray:
    """`state` as a float64 13-vector (ValueError naming `field` otherwise)."""
    try:
        x = np.array(state, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field}: {type(state).__name__} is not 13 numbers [p, q(wxyz), v, ω] ({exc})") from None
    if x.shape != (13,):
        raise ValueError(f"{field}: shape {x.shape}, expected (13,) = [p, q(wxyz), v, ω]")
    return x


def _flyable_copy(state) -> np.ndarray | None:
    """A copy of `state` when it is a float64 13-vector of finite numbers with a unit quaternion
    (the common case, tested in one compiled call: ~1 µs against ~15 for the general path), else
    None: the caller's general path then says what is wrong with it."""
    if type(state) is not np.ndarray or state.dtype != np.float64 or state.shape != (13,):
        return None
    x = state.copy()
    return x if _finite_unit(x) else None


@njit(cache=True)
def _finite_unit(x) -> bool:
    """All 13 entries finite and |‖q‖ − 1| ≤ QUAT_TOLERANCE (‖q‖ summed as `_norm` sums it)."""
    for i in range(13):
        if not math.isfinite(x[i]):
            return False
    n = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    return abs(n - 1.0) <= QUAT_TOLERANCE


def _norm(q: np.ndarray) -> float:
    """‖q‖ of a finite q (inf when it exceeds the largest float; 0 below ~1e-154)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if math.isinf(n):  # entries beyond ~1e154 overflow the squares: scale first
        m = max(abs(w), abs(x), abs(y), abs(z))
        n = m * math.sqrt((w / m) ** 2 + (x / m) ** 2 + (y / m) ** 2 + (z / m) ** 2)
    return n


def _unit(q: np.ndarray) -> np.ndarray:
    """q/‖q‖ of a finite nonzero q, scaled first so that huge entries do not overflow."""
    u = q / np.max(np.abs(q))
    return u / np.linalg.norm(u)


def check_state(state: np.ndarray, field: str = "state") -> np.ndarray:
    """Validate a 13-vector state: finite, unit quaternion (within 1e-3); ValueError otherwise."""
    x = _flyable_copy(state)
    if x is not None:
        return x
    x = _vector(state, field)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{field}: contains NaN or inf ({x.tolist()}); expected 13 finite numbers")
    qn = _norm(x[3:7])
    if abs(qn - 1.0) > QUAT_TOLERANCE:
        raise ValueError(f"{field}: quaternion norm {qn:.6f}, expected a unit quaternion (|q| = 1 ± 1e-3)")
    return x


def screen_state(state, safe_mode: bool, field: str = "state") -> tuple[np.ndarray | None, str]:
    """(x, status) of a state estimate. Without `safe_mode`: `check_state` (its ValueError) and OK.
    With it: (None, INVALID_STATE) for anything not 13 finite numbers or with ‖q‖ < 1e-6,
    (x with q normalised, REPAIRED) for another non-unit quaternion, else (x, OK)."""
    x = _flyable_copy(state)
    if x is not None:
        return x, OK
    if not safe_mode:
        return check_state(state, field), OK
    try:
        x = _vector(state, field)
    except ValueError:
        return None, INVALID_STATE
    if not np.all(np.isfinite(x)):
        return None, INVALID_STATE
    qn = _norm(x[3:7])
    if qn < QUAT_MIN_NORM:
        return None, INVALID_STATE
    if abs(qn - 1.0) <= QUAT_TOLERANCE:
        return x, OK
    x[3:7] = _unit(x[3:7])
    return x, REPAIRED


def validated(state: np.ndarray, safe_mode: bool) -> np.ndarray | None:
    """`check_state(state)`; with `safe_mode` a state that cannot be flown gives None (the caller's
    safe command) instead of the ValueError, and a non-unit quaternion is normalised (`screen_state`)."""
    return screen_state(state, safe_mode)[0]


def check_time(t, safe_mode: bool, field: str = "t") -> float | None:
    """t as a float; a non-finite or non-numeric t is a ValueError naming `field`, or None with `safe_mode`."""
    try:
        v = float(t)
    except (TypeError, ValueError):
        v = math.nan
    if math.isfinite(v):
        return v
    if safe_mode:
        return None
    raise ValueError(f"{field} = {t!r}: must be a finite time in s")


def check_reference(sample, names: tuple[str, ...], times, field: str = "reference"):
    """`sample` (a ReferenceSample) when its columns `names` are all finite; else a ValueError naming
    the column and the first time at which it is NaN or inf."""
    for name in names:
        a = np.asarray(getattr(sample, name), dtype=np.float64)
        if np.all(np.isfinite(a)):
            continue
        rows = a.reshape(a.shape[0], -1) if a.ndim else a.reshape(1, 1)
        bad = int(np.flatnonzero(~np.isfinite(rows).all(axis=1))[0])
        ts = np.atleast_1d(np.asarray(times, dtype=np.float64))
        at = f" at t = {ts[bad]:.4f} s" if bad < ts.size else ""
        raise ValueError(f"{field}: {name}{at} is {rows[bad].tolist()}; a trajectory must give finite values")
    return sample


def sample_reference(trajectory, times, names: tuple[str, ...], safe_mode: bool, field: str = "reference",
                     **kw):
    """`trajectory.sample(times, **kw)` checked by `check_reference`. With `safe_mode`, None instead
    of that ValueError or of any exception the trajectory raises (the controller's fallback flies)."""
    try:
        return check_reference(trajectory.sample(times, **kw), names, times, field)
    except Exception:
        if safe_mode:
            return None
        raise
