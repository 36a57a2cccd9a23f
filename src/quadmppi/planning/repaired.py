"""`RepairedTrajectory`: a reference with the guide's detours spliced in."""
from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from ..reference.trajectory import FlatOutput, Trajectory
from .guide import Detour, Repair, is_periodic

__all__ = ["RepairedTrajectory"]

_TOL = 1e-9  # s


class RepairedTrajectory(Trajectory):
    """`base` outside the detours of `repairs`, the detour curves inside (yaw always from base).

    name: base.name + "+guide"; period: base.period. A periodic base (`is_periodic`) has its
    detours stored in phase [0, period): a detour applies at the same phase of every loop
    (the instance of loop m spans [ts + m·period, te + m·period]), so the repair of one
    period serves a run of any length; a repair's since/until gate keeps only the instances
    starting in [since, until). Outside every detour `flat` returns exactly base.flat.
    Applying instances must not overlap (ValueError); one may end where the next starts.
    """

    def __init__(self, base: Trajectory, repairs: Iterable[Repair] | Repair = ()) -> None:
        if not isinstance(base, Trajectory):
            raise ValueError(f"base = {base!r}: must be a quadmppi Trajectory")
        if isinstance(repairs, Repair):
            repairs = (repairs,)
        repairs = tuple(repairs)
        if isinstance(base, RepairedTrajectory):  # flatten: the base's repairs first
            repairs = base.repairs + repairs
            base = base.base
        for i, r in enumerate(repairs):
            if not isinstance(r, Repair):
                raise ValueError(f"repairs[{i}] = {r!r}: must be a Repair")
        self.base = base
        self.repairs = repairs
        self.name = f"{base.name}+guide"
        self.period = float(base.period)
        self.periodic = is_periodic(base)
        P = self.period if self.periodic else None
        for i, r in enumerate(repairs):
            if (r.period is None) != (P is None) or (P is not None and not math.isclose(r.period, P, rel_tol=1e-12)):
                raise ValueError(f"repairs[{i}]: planned with period {r.period!r}, but the base "
                                 f"{'repeats every ' + format(P, '.6g') + ' s' if P else 'is not periodic'}")
        #: (detour, since, until) for every detour, sorted by ts
        self.detours: tuple[tuple[Detour, float, float], ...] = tuple(
            sorted(((d, r.since, r.until) for r in repairs for d in r.detours), key=lambda x: x[0].ts))
        for a, _, _ in self.detours:
            if P is not None and a.duration > P + _TOL:
                raise ValueError(f"detour [{a.ts:.6g}, {a.te:.6g}] s is longer than the period {P:.6g} s: "
                                 f"its instances would overlap")
        for i, (a, sa, ua) in enumerate(self.detours):
            for b, sb, ub in self.detours[i + 1:]:
                if self._overlap(a, sa, ua, b, sb, ub):
                    raise ValueError(f"detours [{a.ts:.6g}, {a.te:.6g}] and [{b.ts:.6g}, {b.te:.6g}] s overlap"
                                     f"{' (phase, period ' + format(P, '.6g') + ' s)' if P else ''}")

    def _overlap(self, a: Detour, sa: float, ua: float, b: Detour, sb: float, ub: float) -> bool:
        """Whether an applying instance of a overlaps one of b in time."""
        if not self.periodic:
            return (sa - _TOL <= a.ts < ua - _TOL and sb - _TOL <= b.ts < ub - _TOL
                    and a.ts < b.te - _TOL and b.ts < a.te - _TOL)
        P = self.period

        def loops(d: Detour, since: float, until: float) -> tuple[float, float]:
            lo = -math.inf if since == -math.inf else math.ceil((since - d.ts) / P - 1e-9)
            hi = math.inf if until == math.inf else math.ceil((until - d.ts) / P - 1e-9) - 1
            return lo, hi

        la, ha = loops(a, sa, ua)
        lb, hb = loops(b, sb, ub)
        for k in (-1, 0, 1):  # b's instance m + k against a's instance m
            if a.ts < b.te + k * P - _TOL and b.ts + k * P < a.te - _TOL and max(la, lb - k) <= min(ha, hb - k):
                return True
        return False

    def flat(self, times: np.ndarray) -> FlatOutput:
        """The base's flat output, with p, v, a, j, s replaced by the detour curve inside each detour."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        p, v, a, j, s, yaw, yaw_rate, yaw_acc = self.base.flat(t)
        if not self.detours:
            return FlatOutput(p, v, a, j, s, yaw, yaw_rate, yaw_acc)
        p, v, a, j, s = (x.copy() for x in (p, v, a, j, s))
        for d, since, until in self.detours:
            tau = self._local(d, since, until, t)
            inside = np.isfinite(tau)
            if inside.any():
                out = d.flat(tau[inside])
                for dst, src in zip((p, v, a, j, s), out):
                    dst[inside] = src
        return FlatOutput(p, v, a, j, s, yaw, yaw_rate, yaw_acc)

    def _local(self, d: Detour, since: float, until: float, t: np.ndarray) -> np.ndarray:
        """The detour's own time ts + (t − instance start) for each t inside an applying instance, else NaN."""
        if self.periodic:
            m = np.floor((t - d.ts) / self.period)
            start = d.ts + m * self.period
        else:
            start = np.full(t.shape, d.ts)
        u = t - start
        ok = (u >= 0.0) & (u <= d.duration) & (start >= since - _TOL) & (start < until - _TOL)
        return np.where(ok, d.ts + u, np.nan)

    def inside(self, times) -> np.ndarray:
        """bool (n,): whether each time lies in an applying detour instance."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        out = np.zeros(t.shape, dtype=bool)
        for d, since, until in self.detours:
            out |= np.isfinite(self._local(d, since, until, t))
        return out

    def detour_at(self, t: float) -> Detour | None:
        """The detour whose applying instance holds time t, or None."""
        tt = np.array([float(t)])
        for d, since, until in self.detours:
            if np.isfinite(self._local(d, since, until, tt))[0]:
                return d
        return None

    def __repr__(self) -> str:
        return f"RepairedTrajectory(base={self.base!r}, detours={len(self.detours)})"
