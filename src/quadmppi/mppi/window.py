"""The reference window of an iteration, served from a longer sampled stretch of the reference.

Every iteration needs the reference at t_plan + j·dt, j = 0..N. The plan time advances by one
control period h per step and dt is a whole number of periods (5 in the default), so an
iteration's times lie on the grid t0 + m·h of an earlier one's. Sampling a trajectory costs
tens of microseconds whatever the number of times (NumPy calls, flatness), a sixth of an
iteration at K = 896. So `ReferenceWindow` samples a stretch of grid points beyond the horizon at
once and serves the following iterations by indexing; a time off the grid (an irregular
step: more than 1e-6 h away from a grid point), beyond the stretch, another trajectory
object or another mass samples a new stretch. A served row is the trajectory's value at the
grid time, within 1e-6 h (1e-8 s at 100 Hz) of the time asked for.

A stretch's sampling is the one slow iteration among those it serves: ~0.1–0.25 ms at 175
rows, once every 100 iterations, which is exactly the iteration time's p99. So while one
trajectory is flown on the grid, each stretch that runs out is followed by one twice as long
(up to `max_rows`; the controller's: 1775 rows, 17 s at 100 Hz). With 175 rows first, the
slow iterations come at 100, 375, 1000, 2325, … iterations, then one in 1700 (~0.5 ms each:
the fixed cost of a sampling plus ~0.3 µs a row). Another trajectory object (a new repair of the global guide), another
mass or a time off the grid starts again at `rows`.

Where a stretch served no iteration but its first (irregular steps), the next
`BACKOFF` iterations sample their own times: the window then costs nothing. A stretch that
is not finite everywhere (or whose sampling raises) is not kept: those
iterations sample their own times, so a reference that fails only beyond the horizon, and
`safe_mode`'s handling of one that fails within it, are as without the window.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..command import sample_reference

COLUMNS = ("state", "thrust", "a", "yaw")  # what the controller reads (body rates: state[:, 10:13])


class Rows(NamedTuple):
    """Reference rows at an iteration's times (the columns of a `ReferenceSample` it reads).
    (A named tuple: built every iteration, in a third of a frozen dataclass's time.)"""

    state: np.ndarray  # (n, 13)
    thrust: np.ndarray  # (n,) N
    a: np.ndarray  # (n, 3) m/s²
    yaw: np.ndarray  # (n,) rad

    @property
    def body_rates(self) -> np.ndarray:
        return self.state[:, 10:13]


class ReferenceWindow:
    """A sampled stretch of one trajectory on the grid t0 + m·h, m = 0..rows−1 (module docstring)."""

    BACKOFF = 20  # iterations sampled directly after a stretch that served only its own

    def __init__(self, h: float, rows: int, max_rows: int | None = None) -> None:
        self.h = float(h)
        self.rows = int(rows)  # grid points of a first stretch (the horizon and the periods beyond)
        self.max_rows = self.rows if max_rows is None else max(int(max_rows), self.rows)
        self._rows = self.rows  # grid points of the present stretch
        self._key = None  # (trajectory, mass) of the stretch
        self._t0 = 0.0
        self._stretch = None  # Rows over the grid
        self._phases: dict = {}  # stride -> the stretch's rows p, p + stride, … for each phase p (`_phase`)
        self._served = 0  # iterations the stretch has served
        self._skip = 0  # iterations left to sample directly (irregular steps: a stretch would not pay)

    def sample(self, trajectory, t0: float, span: float, n: int, mass: float) -> Rows | None:
        """The rows at the n times t0 + j·span/(n − 1) (an iteration's horizon: t0 its first time,
        span its length [s]) from the stretch, sampling a new one when needed; None when it does
        not serve them (the caller samples those times itself). (Times as numbers, not an array:
        building one is a NumPy call, and most iterations need only its ends.)"""
        t1 = t0 + span
        idx = self._grid_slice(trajectory, t0, t1, n, mass)
        if idx is None:
            if self._stretch is not None and self._served <= 1:
                self._skip = self.BACKOFF
            ran_out = self._ran_out(trajectory, t0, t1, mass)
            self._rows = min(2 * self._rows, self.max_rows) if ran_out else self.rows
            self._stretch = None
            if self._skip > 0:
                self._skip -= 1
                return None
            grid = t0 + np.arange(self._rows) * self.h
            if grid[-1] < t1:
                return None  # the horizon is longer than the stretch: nothing to gain
            s = sample_reference(trajectory, grid, COLUMNS, True, mass=mass)
            if s is None:
                return None
            self._key, self._t0, self._served = (trajectory, mass), t0, 0
            self._stretch = Rows(s.state, s.thrust, s.a, s.yaw)
            self._phases = {}
            idx = self._grid_slice(trajectory, t0, t1, n, mass)
            if idx is None:
                return None
        self._served += 1
        m0, step, n = idx
        rows = self._phase(step, m0 % step)
        i = m0 // step
        return Rows(rows.state[i:i + n], rows.thrust[i:i + n], rows.a[i:i + n], rows.yaw[i:i + n])

    def _phase(self, step: int, p: int) -> Rows:
        """The stretch's rows p, p + step, p + 2 step, … (contiguous copies, made once per stretch
        and stride): an iteration's rows are then a contiguous view of one of them, which the
        kernels take without a copy."""
        phases = self._phases.get(step)
        if phases is None:
            s, c = self._stretch, np.ascontiguousarray
            phases = self._phases[step] = [Rows(*(c(col[q::step]) for col in s)) for q in range(step)]
        return phases[p]

    def _grid_slice(self, trajectory, a: float, b: float, n: int, mass: float) -> tuple[int, int, int] | None:
        """(first grid point, stride, count) of the stretch's grid points at the n times from a to
        b, or None when they are not on it."""
        if self._stretch is None or self._key[0] is not trajectory or self._key[1] != mass:
            return None
        q0 = (a - self._t0) / self.h
        qs = (b - a) / (self.h * (n - 1)) if n > 1 else 1.0  # the stride, in grid points
        m0, step = round(q0), round(qs)
        if abs(q0 - m0) > 1e-6 or abs(qs - step) * (n - 1) > 1e-6 or m0 < 0 or step < 1:
            return None
        return (m0, step, n) if m0 + step * (n - 1) < self._rows else None

    def _ran_out(self, trajectory, a: float, b: float, mass: float) -> bool:
        """Whether the times from a to b follow the present stretch of the same trajectory and mass,
        beyond its end."""
        if self._stretch is None or self._key[0] is not trajectory or self._key[1] != mass:
            return False
        return b > self._t0 + (self._rows - 1) * self.h and a >= self._t0

    def clear(self) -> None:
        self._key = None
        self._stretch = None
        self._phases = {}
        self._skip = 0
        self._rows = self.rows
