"""`GlobalGuide.repair`: find where a reference runs into obstacles and plan detours round them.

The steps (the package docstring gives the design, docs/planning.md the why and the numbers):

1. Sample the reference positions every `sample_dt` and find the blocked intervals, where
   scene.clearance < clearance.
2. The partition: each interval becomes a stretch [b0 − lead, b1 + lag] (lead, lag at least
   the time a smoothstep of the blocked depth takes at max_lateral_accel); overlapping
   stretches merge (round the loop for a periodic reference). A repair plans the stretches
   it claims: every one (a whole period), those meeting [t0, t1] (claim="meet"), or those
   starting in [t0, t1) (claim="start", the service's windows); kept detours and
   not_before bound them, the unclaimed ones are neighbours they may merge with.
3. A stretch is planned leg by leg (via points where free gaps are long or the reference
   turns back) with A* on a grid round each leg, shortcut, re-timed on the reference's
   speed profile and fitted with a smoothing spline in a clearance corridor that matches
   the reference's p, v, a (and j) at both ends.
4. The curve is checked (clearance ≥ accept_fraction × clearance at fine samples, lateral
   acceleration ≤ max_lateral_accel); a failed check retries with less smoothing, more
   clearance or a wider grid; a failure or too much acceleration lengthens the stretch
   (merging it with neighbours it then meets), up to `growth_steps` times.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline
from scipy.ndimage import distance_transform_edt

from ..reference.trajectory import Trajectory
from ..world.scene import Scene
from .astar import astar
from .params import GuideParams

__all__ = ["Detour", "Failure", "GlobalGuide", "Leg", "Repair", "is_periodic"]

_SMOOTHSTEP_PEAK = 10.0 * math.sqrt(3.0) / 3.0  # max |y''| τ² / d of the quintic smoothstep


def is_periodic(trajectory: Trajectory) -> bool:
    """Whether `trajectory` repeats every `period` seconds (its attribute `periodic` if it has
    one, else p, v, a compared at four phases of the first and second loop)."""
    flag = getattr(trajectory, "periodic", None)
    if flag is not None:
        return bool(flag)
    P = float(trajectory.period)
    if not (math.isfinite(P) and P > 0):
        return False
    t = np.array([0.13, 0.37, 0.61, 0.89]) * P
    a, b = trajectory.flat(t), trajectory.flat(t + P)
    scale = 1.0 + max(float(np.abs(x).max()) for x in a[:3])
    return all(np.allclose(x, y, rtol=0.0, atol=1e-7 * scale) for x, y in zip(a[:3], b[:3]))


# ---------------------------------------------------------------- results
@dataclass(frozen=True)
class Leg:
    """One A* leg of a detour: [t0, t1] [s] (phase), its path length and the reference's [m]."""

    t0: float
    t1: float
    length: float
    ref_length: float

    @property
    def ratio(self) -> float:
        """L_det / L_ref of the leg: the detour's mean speed over the reference's."""
        return self.length / self.ref_length if self.ref_length > 0 else 1.0


@dataclass(frozen=True, eq=False)
class Detour:
    """A repaired piece of the reference: the curve p(t) on [ts, te] (phase time for a
    periodic reference: ts ∈ [0, period)), joining the reference at both ends.

    curve: the spline (degree 5 or 7) of position; legs: its A* legs; path: the shortcut
    polyline it was fitted to (m, 3) [m]; cells: the A* path's cell centres; blocked: the
    blocked intervals it repairs; length / ref_length: path length vs the reference's arc
    length over [ts, te] [m]; min_clearance [m], max_lateral_accel, max_accel [m/s²],
    max_jerk [m/s³], max_speed [m/s] of the curve, sampled finely; attempts: curve fits
    tried; note: why it was accepted beyond a bound ('' when within every bound).
    """

    ts: float
    te: float
    curve: BSpline
    legs: tuple[Leg, ...]
    path: np.ndarray
    cells: np.ndarray
    blocked: tuple[tuple[float, float], ...]
    length: float
    ref_length: float
    min_clearance: float
    max_lateral_accel: float
    max_accel: float
    max_jerk: float
    max_speed: float
    attempts: int
    note: str = ""
    _derivs: tuple = field(default=(), repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_derivs", tuple(self.curve.derivative(n) for n in range(1, 5)))

    @property
    def duration(self) -> float:
        return self.te - self.ts

    def flat(self, times) -> tuple[np.ndarray, ...]:
        """(p, v, a, j, s) of the curve at `times` (phase, within [ts, te]), each (n, 3)."""
        t = np.clip(np.asarray(times, dtype=np.float64).reshape(-1), self.ts, self.te)
        return (self.curve(t), *(d(t) for d in self._derivs))

    def sample(self, dt: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
        """(t, p): the curve every `dt` seconds from ts to te, for plots."""
        n = max(2, int(math.ceil(self.duration / dt)) + 1)
        t = np.linspace(self.ts, self.te, n)
        return t, self.curve(t)

    def shifted(self, dt: float) -> "Detour":
        """The same detour `dt` seconds later (knots moved; used to store it in phase)."""
        c = self.curve
        curve = BSpline(c.t + dt, c.c, c.k, extrapolate=False)
        legs = tuple(Leg(g.t0 + dt, g.t1 + dt, g.length, g.ref_length) for g in self.legs)
        blocked = tuple((a + dt, b + dt) for a, b in self.blocked)
        return dataclasses.replace(self, ts=self.ts + dt, te=self.te + dt, curve=curve, legs=legs, blocked=blocked)


@dataclass(frozen=True)
class Failure:
    """A stretch left unrepaired: [ts, te] (phase) [s], the blocked intervals and why."""

    ts: float
    te: float
    blocked: tuple[tuple[float, float], ...]
    reason: str


@dataclass(frozen=True, eq=False)
class Repair:
    """The outcome of `GlobalGuide.repair` over [t0, t1].

    detours: sorted by ts, in phase time when `period` is set (the reference is periodic)
    and absolute time otherwise; failures: stretches left unrepaired, with reasons;
    wall_time: planning time [s]; astar_time: the part spent in A* [s]; expansions: A* nodes
    expanded; cells: grid cells built; log: what each failed attempt ran into; searches:
    (grid cells, expansions, seconds) of each A* search.

    since, until [s]: a periodic detour applies at ts + m·period for every loop m; only the
    instances that start in [since, until) apply (default: all). `GuideService` uses them
    for the first loop of a run that starts inside a detour's span (docs/planning.md).
    """

    t0: float
    t1: float
    period: float | None
    detours: tuple[Detour, ...] = ()
    failures: tuple[Failure, ...] = ()
    wall_time: float = 0.0
    astar_time: float = 0.0
    expansions: int = 0
    cells: int = 0
    log: tuple[str, ...] = ()
    searches: tuple[tuple[int, int, float], ...] = ()
    since: float = -math.inf
    until: float = math.inf

    def gated(self, since: float = -math.inf, until: float = math.inf) -> "Repair":
        """The same repair, applying only to detour instances that start in [since, until)."""
        return dataclasses.replace(self, since=float(since), until=float(until))

    def spans(self, a: float, b: float) -> list[tuple[float, float]]:
        """Absolute [start, end] [s] of the detour instances that apply and meet [a, b]."""
        out = []
        for d in self.detours:
            if self.period is None:
                ms = [0]
            else:
                P = self.period
                ms = range(int(math.floor((a - d.te) / P)), int(math.ceil((b - d.ts) / P)) + 1)
            for m in ms:
                s0 = d.ts + m * (self.period or 0.0)
                if self.since - 1e-9 <= s0 < self.until - 1e-9 and s0 <= b and s0 + d.duration >= a:
                    out.append((s0, s0 + d.duration))
        return out

    @property
    def ok(self) -> bool:
        """True when no stretch was left unrepaired."""
        return not self.failures

    def paths(self) -> list[np.ndarray]:
        """The guide paths (shortcut polylines, (m, 3) each) for plots."""
        return [d.path for d in self.detours]

    def curves(self, dt: float = 0.02) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each detour's (t, p) sampled every `dt` seconds, for plots."""
        return [d.sample(dt) for d in self.detours]

    def summary(self) -> str:
        rows = [f"repair [{self.t0:.3f}, {self.t1:.3f}] s: {len(self.detours)} detours, {len(self.failures)} failed, "
                f"{1e3 * self.wall_time:.1f} ms (A* {1e3 * self.astar_time:.1f} ms, {self.expansions} expansions)"]
        for d in self.detours:
            rows.append(f"  detour [{d.ts:.3f}, {d.te:.3f}] s: L {d.length:.2f} m vs ref {d.ref_length:.2f} m, "
                        f"clearance >= {d.min_clearance:.3f} m, lateral accel <= {d.max_lateral_accel:.1f} m/s², "
                        f"|a| <= {d.max_accel:.1f} m/s², |j| <= {d.max_jerk:.0f} m/s³, |v| <= {d.max_speed:.2f} m/s"
                        + (f" ({d.note})" if d.note else ""))
        for f in self.failures:
            rows.append(f"  FAILED [{f.ts:.3f}, {f.te:.3f}] s: {f.reason}")
        return "\n".join(rows)


# ---------------------------------------------------------------- stretches
@dataclass
class _Interval:
    b0: float
    b1: float
    depth: float  # clearance − min clearance over the interval [m]


@dataclass
class _Stretch:
    blocked: list[_Interval]
    lead: float
    lag: float
    claimed: bool = True
    grown: int = 0
    outcome: object = None  # Detour | str (reason) | None (to plan)
    best: Detour | None = None  # the best curve so far that kept clearance but broke the acceleration bound
    lo: float = -math.inf
    hi: float = math.inf
    ts0: float = math.nan  # start in the partition (before any growth)

    @property
    def ts(self) -> float:
        return max(self.lo, self.blocked[0].b0 - self.lead)

    @property
    def te(self) -> float:
        return min(self.hi, self.blocked[-1].b1 + self.lag)


class _Stats:
    def __init__(self) -> None:
        self.astar_time = 0.0
        self.expansions = 0
        self.cells = 0
        self.log: list[str] = []
        self.searches: list[tuple[int, int, float]] = []


class GlobalGuide:
    """Repairs a reference where it runs into the obstacles of `scene` (module doc, docs/planning.md).

    GlobalGuide(scene, clearance=0.35, resolution=0.15, lead=0.4, ...) takes the fields of
    `GuideParams` as keywords, or `params=GuideParams(...)` (keywords then change it). Only
    static obstacles are planned round: a scene with moving ones is replaced by
    `scene.static()`.
    """

    def __init__(self, scene: Scene, params: GuideParams | None = None, **kw) -> None:
        if not isinstance(scene, Scene):
            raise ValueError(f"scene = {scene!r}: must be a quadmppi.world.Scene")
        if params is not None and not isinstance(params, GuideParams):
            raise ValueError(f"params = {params!r}: must be a GuideParams")
        base = params or GuideParams()
        names = {f.name for f in dataclasses.fields(GuideParams)}
        for k in kw:
            if k not in names:
                raise ValueError(f"{k}: unknown parameter; expected one of {', '.join(sorted(names))}")
        if getattr(scene, "has_moving", False):  # the guide plans round what stays put; MPPI dodges the rest
            scene = scene.static()
        self.scene = scene
        self.params = base.replace(**kw) if kw else base

    def __repr__(self) -> str:
        return f"GlobalGuide(scene={self.scene.name!r}, {self.params})"

    # -- public -----------------------------------------------------------------------
    def repair(self, trajectory: Trajectory, t0: float, t1: float, keep=(), not_before: float | None = None,
               since: float = -math.inf, until: float = math.inf, claim: str = "meet") -> Repair:
        """Detours for the blocked stretches of `trajectory` round [t0, t1] [s] (module doc).

        A periodic reference with t1 − t0 ≥ period, no `keep` and no `not_before` is repaired
        over one whole loop, stretches merging round its end; its detours, stored in phase,
        then cover a run of any length. Otherwise the claimed stretches are those meeting
        [t0, t1] (claim="meet") or starting in [t0, t1) (claim="start"), with the neighbours
        they merge with. keep: Detours or Repairs from earlier plans that the new detours
        must neither overlap (their instances included) nor re-plan; not_before [s]: no
        detour may start earlier; since, until [s]: the result's gate (`Repair.since`).
        Never raises for a planning problem (bad arguments are a ValueError): a stretch that
        cannot be repaired is a `Failure` in the result, with the reason.
        """
        if not isinstance(trajectory, Trajectory):
            raise ValueError(f"trajectory = {trajectory!r}: must be a quadmppi Trajectory")
        t0 = float(t0)
        t1 = float(t1)
        if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
            raise ValueError(f"t0, t1 = {t0!r}, {t1!r}: must be finite with t1 > t0 [s]")
        if not_before is not None and not math.isfinite(float(not_before)):
            raise ValueError(f"not_before = {not_before!r}: must be a finite time [s] or None")
        if claim not in ("meet", "start"):
            raise ValueError(f"claim = {claim!r}: must be 'meet' or 'start'")
        since, until = float(since), float(until)
        if math.isnan(since) or math.isnan(until) or not since < until:
            raise ValueError(f"since, until = {since!r}, {until!r}: must be times with since < until [s]")
        keep = tuple(keep)
        for i, item in enumerate(keep):
            if not isinstance(item, (Detour, Repair)):
                raise ValueError(f"keep[{i}] = {item!r}: must be a Detour or a Repair")
        start = time.perf_counter()
        periodic = is_periodic(trajectory)
        P = float(trajectory.period) if periodic else None
        stats = _Stats()
        try:
            detours, failures = self._repair(trajectory, t0, t1, keep, not_before, until, claim, P, stats)
        except Exception as e:  # pragma: no cover - the control loop's planner must not die
            detours, failures = [], [Failure(t0, t1, (), f"internal error: {type(e).__name__}: {e}")]
        if P is not None:  # a detour must leave part of the loop to the base (RepairedTrajectory)
            long = [d for d in detours if d.duration > P - 1e-6]
            detours = [d for d in detours if d.duration <= P - 1e-6]
            failures = list(failures) + [Failure(d.ts, d.te, tuple(d.blocked), f"the detour would last "
                                                 f"{d.duration:.3f} s, a whole loop of {P:.3f} s") for d in long]
        if P is not None:  # store in phase: ts in [0, period)
            detours = [d.shifted(-math.floor(d.ts / P) * P) for d in detours]
            failures = [_shift_failure(f, -math.floor(f.ts / P) * P) for f in failures]
        detours.sort(key=lambda d: d.ts)
        return Repair(t0, t1, P, tuple(detours), tuple(failures), time.perf_counter() - start, stats.astar_time,
                      stats.expansions, stats.cells, tuple(stats.log), tuple(stats.searches), since, until)

    def partition(self, trajectory: Trajectory, t0: float = 0.0) -> list[tuple[float, float]]:
        """The stretches [ts, te] [s] the reference's repair starts from, before any planning
        (blocked intervals with their first lead and lag, merged; module doc). For a periodic
        reference one loop's, with ts in [t0, t0 + period)."""
        P = float(trajectory.period) if is_periodic(trajectory) else None
        return [(st.ts, st.te) for st in self._partition(trajectory, float(t0), float(t0), P, [], [])]

    def path_for_plot(self, repair: Repair, dt: float = 0.02) -> list[np.ndarray]:
        """The repaired curves sampled every `dt` seconds: a list of (n, 3) positions [m]."""
        return [p for _, p in repair.curves(dt)]

    # -- blocked intervals -------------------------------------------------------------
    def _intervals(self, traj: Trajectory, a: float, b: float) -> tuple[list[_Interval], bool, bool]:
        """Blocked intervals on [a, b]; and whether the first / last sample is blocked."""
        dt = self.params.sample_dt
        n = max(2, int(math.ceil((b - a) / dt)) + 1)
        t = np.linspace(a, b, n)
        c = self.scene.clearance(traj.flat(t)[0])
        bad = c < self.params.clearance
        edge = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
        out = []
        for i, j in zip(np.flatnonzero(edge == 1), np.flatnonzero(edge == -1) - 1):
            # from the last free sample before to the first free one after (or the range's ends)
            out.append(_Interval(float(t[max(i - 1, 0)]), float(t[min(j + 1, n - 1)]),
                                 float(self.params.clearance - c[i:j + 1].min())))
        return out, bool(bad[0]), bool(bad[-1])

    def _sample(self, traj, a, b, a_min, b_max, P):
        """Blocked intervals on a range from [a, b], widened (to a_min, b_max at most, and to
        one period for a periodic reference) until none runs off its start and the last one
        ends more than 2 max_extension + 0.5 s before its end. Returns (intervals, a, b)."""
        E = self.params.max_extension
        for _ in range(200):
            if P is not None:
                b = min(b, a + P)
            ivs, first_bad, last_bad = self._intervals(traj, a, b)
            if first_bad and a - 1.0 >= a_min and (P is None or b - (a - 1.0) < P):
                a -= 1.0
                continue
            reach = ivs[-1].b1 + 2.0 * E + 0.5 if ivs else -math.inf
            if (last_bad or reach > b) and b < b_max and (P is None or b < a + P):
                b = min(b_max, max(b + 1.0, reach))
                continue
            break
        return ivs, a, b

    @staticmethod
    def _spans(keep, P, a, b, first=-math.inf, until=math.inf) -> list[tuple[float, float]]:
        """Absolute spans within [a, b] that a new detour (starting at `first` or later, its
        instances repeating a period apart while they start before `until`) must not
        overlap: for each applying instance of a kept detour (a Detour: every instance; a
        Repair: those its gate lets through) its copies shifted back by the m periods after
        which a new instance meets it."""
        out = []
        if P is None:
            for item in keep:
                r = item if isinstance(item, Repair) else Repair(0.0, 1.0, None, (item,))
                out += r.spans(a, b)
            return out
        s0 = max(a, first)
        M = math.inf if until == math.inf else max(0, math.ceil((until - s0) / P - 1e-9) - 1)  # new instances 0..M
        for item in keep:
            r = item if isinstance(item, Repair) else Repair(0.0, 1.0, P, (item,))
            for d in r.detours:
                j_lo = -math.inf if r.since == -math.inf else math.ceil((r.since - d.ts) / P - 1e-9)
                j_hi = math.inf if r.until == math.inf else math.ceil((r.until - d.ts) / P - 1e-9) - 1
                q_lo = max(j_lo - M, math.floor((a - d.te) / P))
                q_hi = min(j_hi, math.ceil((b - d.ts) / P))
                if q_lo > q_hi:
                    continue
                for q in range(int(q_lo), int(q_hi) + 1):
                    out.append((d.ts + q * P, d.te + q * P))
        return out

    def _first_lead(self, iv: _Interval) -> float:
        """Initial lead/lag of an interval: `lead`, or the time a smoothstep of the blocked
        depth takes at max_lateral_accel if longer (capped at max_extension)."""
        p = self.params
        tau = math.sqrt(_SMOOTHSTEP_PEAK * iv.depth / p.max_lateral_accel)
        return min(p.max_extension, max(p.lead, tau)), min(p.max_extension, max(p.lag, tau))

    # -- the whole repair ----------------------------------------------------------------
    def _partition(self, traj, t0: float, t1: float, P, lower, upper) -> list[_Stretch]:
        """The reference's stretches before any planning: the blocked intervals, each with
        its first lead and lag, merged where they overlap. Periodic: over one loop from t0,
        merged round the loop (cut at the middle of the longest gap if they close it), each
        stretch placed with its start in [t0, t0 + period); otherwise over a range holding
        [t0, t1] and the whole trajectory. It depends on the reference and scene alone, so
        every window of a service sees the same stretches."""
        p = self.params
        E = p.max_extension
        if P is not None:
            ivs, first_bad, last_bad = self._intervals(traj, t0, t0 + P)
            if first_bad and last_bad and len(ivs) >= 2:  # one interval across the wrap
                x, y = ivs[0], ivs.pop()
                ivs[0] = _Interval(y.b0 - P, x.b1, max(x.depth, y.depth))
            if len(ivs) == 1 and ivs[0].b1 - ivs[0].b0 >= P - p.sample_dt:
                return [_Stretch(ivs, 0.0, 0.0, outcome="the reference is blocked over the whole period")]
        else:
            lo, hi = min(t0, 0.0) - E - 1.0, max(t1, float(traj.period)) + E + 1.0
            ivs, _, _ = self._sample(traj, lo, hi, lo - 20.0, hi + 20.0, None)
        out = [_Stretch([iv], *self._first_lead(iv)) for iv in ivs]
        plo, pup = _Lower(), []  # its own bounds (split points), passed on to the caller's
        out = self._merge(out, P is not None, P, plo, pup)
        lower.extend(plo)
        upper.extend(pup)
        if P is not None:
            out = [st if st.ts >= t0 - 1e-9 else _shifted(st, P) for st in out]
            out.sort(key=lambda st: st.ts)
        for st in out:
            st.ts0 = st.ts
        return out

    def _repair(self, traj, t0, t1, keep, not_before, until, claim, P, stats):
        p = self.params
        E = p.max_extension
        circular = P is not None and t1 - t0 >= P - 1e-9 and not keep and not_before is None
        lower = _Lower()
        if not_before is not None:
            lower.floor = float(not_before)
        upper: list = []
        if P is not None and not circular:
            t1 = min(t1, t0 + P)  # a window spans at most one loop
        stretches = self._partition(traj, t0, t1, P, lower, upper)
        if circular:
            if len(stretches) == 1 and isinstance(stretches[0].outcome, str):
                st = stretches[0]
                return [], [Failure(st.ts, st.te, tuple((iv.b0, iv.b1) for iv in st.blocked), st.outcome)]
        else:
            if P is not None:  # neighbours on both sides: the loop's stretches a period earlier and later too
                stretches = [_shifted(st, -P) for st in stretches] + stretches + [_shifted(st, P) for st in stretches]
            first = -math.inf if not_before is None else float(not_before)
            spans = self._spans(keep, P, t0 - (P or 0.0) - 3.0 * E - 20.0, t1 + (P or 0.0) + 3.0 * E + 20.0, first,
                                until)
            for s0, s1 in spans:  # kept detours bound the new stretches; the intervals they cover are theirs
                lower.append(s1)
                upper.append(s0)
            picked = []
            for st in stretches:
                for run in _uncovered_runs(st, spans, self._first_lead):
                    if claim == "start":  # the partition's stretches that start in [t0, t1) (and, not periodic,
                        # the one that starts before and runs past t0: no earlier window will come for it)
                        run.claimed = t0 <= st.ts0 < t1 or (P is None and st.ts0 < t0 <= run.blocked[-1].b1)
                    else:  # "meet": those with an interval meeting [t0, t1]
                        run.claimed = any(t0 <= iv.b1 and iv.b0 <= t1 for iv in run.blocked)
                        early = [iv for iv in run.blocked if iv.b1 < t0]
                        if run.claimed and early and not_before is not None and early[0].b0 - run.lead < not_before:
                            # its intervals before t0 would start it too early: leave them room for their lag
                            lower.append((early[-1].b1, self._first_lead(early[-1])[1]))
                            rest = run.blocked[len(early):]
                            run = _Stretch(rest, self._first_lead(rest[0])[0], run.lag, claimed=True, grown=run.grown)
                    picked.append(run)
            if not_before is not None:  # a neighbour that would start a detour too early is a bound, not a neighbour
                for st in [st for st in picked if not st.claimed and st.blocked[0].b0 - st.lead < not_before]:
                    picked.remove(st)
                    if st.blocked[0].b0 < not_before:
                        lower.append((st.blocked[-1].b1, st.lag))
            if P is not None and until < math.inf and any(st.claimed for st in picked):
                # a repair for one loop only (the service's first): the repeating detours of the other
                # windows will take its neighbours, so it leaves them room rather than merging with them
                c1 = max(st.blocked[-1].b1 for st in picked if st.claimed)
                for st in [st for st in picked if not st.claimed]:
                    picked.remove(st)
                    if st.blocked[0].b0 >= c1:
                        upper.append((st.blocked[0].b0, st.lead))
                    else:
                        lower.append((st.blocked[-1].b1, st.lag))
            # drop the unclaimed far away (beyond a period of the window) and duplicates of claimed phases
            lo_w, hi_w = t0 - (P or 0.0) - 2.0 * E, t1 + (P or 0.0) + 2.0 * E
            stretches = [st for st in picked if st.claimed or (st.te >= lo_w and st.ts <= hi_w)]
            if P is not None:
                claimed = [st for st in stretches if st.claimed]
                if claimed:  # the claimed ones and their neighbours span less than a period
                    c0 = min(st.blocked[0].b0 for st in claimed)
                    c1 = max(st.blocked[-1].b1 for st in claimed)
                    stretches = [st for st in stretches if st.claimed
                                 or (st.blocked[0].b0 > c1 - 1e-9 and st.blocked[-1].b1 < c0 + P + 1e-9)
                                 or (st.blocked[-1].b1 < c0 + 1e-9 and st.blocked[0].b0 > c1 - P - 1e-9)]
                    lower.append(c1 - P)
                    upper.append(c0 + P)
            if not any(st.claimed for st in stretches):
                return [], []
        for st in stretches:
            self._bound(st, lower, upper)
        detours, failures = [], []
        while True:
            stretches = self._merge(stretches, circular, P, lower, upper)
            todo = [s for s in stretches if s.claimed and s.outcome is None]
            if not todo:
                break
            for st in todo:
                out = self._plan_stretch(traj, st, stats)
                st.outcome = out
                if isinstance(out, Detour):
                    if out.max_lateral_accel > p.max_lateral_accel:
                        if st.best is None or out.max_lateral_accel < st.best.max_lateral_accel:
                            st.best = out
                        factor = max(1.25, 1.1 * math.sqrt(out.max_lateral_accel / p.max_lateral_accel))
                        if self._grow(st, factor, P):
                            st.outcome = None
                elif self._grow(st, 1.5, P):
                    st.outcome = None
        for st in stretches:
            if not st.claimed:
                continue
            out = st.outcome
            if isinstance(out, Detour) and out.max_lateral_accel > p.max_lateral_accel and st.best is not None:
                out = st.best
            if isinstance(out, Detour):
                if out.max_lateral_accel > p.max_lateral_accel:
                    out = _with_note(out, f"lateral acceleration {out.max_lateral_accel:.1f} m/s² > "
                                          f"{p.max_lateral_accel:g}: the stretch could not be lengthened further")
                detours.append(out)
            elif st.best is not None:
                detours.append(_with_note(st.best, f"lateral acceleration {st.best.max_lateral_accel:.1f} m/s² > "
                                                   f"{p.max_lateral_accel:g} (a longer stretch failed: {out})"))
            else:
                failures.append(Failure(st.ts, st.te, tuple((iv.b0, iv.b1) for iv in st.blocked), str(out)))
        return detours, failures

    @staticmethod
    def _bound(st: _Stretch, lower, upper) -> None:
        b0, b1 = st.blocked[0].b0, st.blocked[-1].b1
        lo = -math.inf
        for x in lower:  # a number, or (time, room): x + room, but at most half-way to b0
            x, room = x if isinstance(x, tuple) else (x, 0.0)
            if x <= b0:
                lo = max(lo, x + min(room, 0.5 * (b0 - x)))
        st.lo = max(lo, getattr(lower, "floor", -math.inf))
        hi = math.inf
        for x in upper:  # likewise: x − room, but at most half-way back to b1
            x, room = x if isinstance(x, tuple) else (x, 0.0)
            if x >= b1:
                hi = min(hi, x - min(room, 0.5 * (x - b1)))
        st.hi = hi

    def _merge(self, stretches, circular, P, lower, upper):
        out = sorted(stretches, key=lambda s: s.blocked[0].b0)
        merged = True
        while merged:  # until stable: a claimed stretch absorbs every neighbour it overlaps
            merged = False
            for i in range(len(out) - 1):
                a, b = out[i], out[i + 1]
                if a.te >= b.ts and (a.claimed or b.claimed):
                    span = b.blocked[-1].b1 - a.blocked[0].b0
                    if not circular and P is not None and span >= P - 2 * self.params.sample_dt:
                        # joined they would span a loop: they meet in the middle of the gap instead
                        mid = 0.5 * (a.blocked[-1].b1 + b.blocked[0].b0)
                        lower.append(mid)
                        upper.append(mid)
                        self._bound(a, lower, upper)
                        self._bound(b, lower, upper)
                        continue
                    out[i:i + 2] = [self._join(a, b, lower, upper)]
                    merged = True
                    break
        if circular:
            while len(out) >= 2 and out[-1].te >= out[0].ts + P:
                first = out.pop(0)
                moved = _Stretch([_Interval(iv.b0 + P, iv.b1 + P, iv.depth) for iv in first.blocked], first.lead,
                                 first.lag, grown=first.grown)
                out[-1] = self._join(out[-1], moved, lower, upper)
            if len(out) == 1 and out[0].te - out[0].ts > P - 1e-9 and out[0].hi - out[0].lo > P + 1e-9:
                out[0] = self._split(out[0], P, lower, upper)
        return out

    def _split(self, st: _Stretch, P: float, lower, upper) -> _Stretch:
        """A stretch that wraps round the whole loop, cut at the middle of its longest free gap:
        the detour leaves and rejoins the reference there (one period apart)."""
        bl = st.blocked
        gaps = [y.b0 - x.b1 for x, y in zip(bl, bl[1:])] + [bl[0].b0 + P - bl[-1].b1]
        i = int(np.argmax(gaps))
        if i == len(bl) - 1:
            mid, rot = 0.5 * (bl[-1].b1 + bl[0].b0 + P) - P, bl
        else:
            mid = 0.5 * (bl[i].b1 + bl[i + 1].b0)
            rot = bl[i + 1:] + [_Interval(iv.b0 + P, iv.b1 + P, iv.depth) for iv in bl[:i + 1]]
        lower += [mid, mid - P, mid + P]
        upper += [mid, mid + P, mid + 2 * P]
        out = _Stretch(rot, st.lead, st.lag, grown=st.grown)
        self._bound(out, lower, upper)
        return out

    def _join(self, a: _Stretch, b: _Stretch, lower, upper) -> _Stretch:
        st = _Stretch(a.blocked + b.blocked, a.lead, b.lag, claimed=True, grown=max(a.grown, b.grown))
        self._bound(st, lower, upper)
        return st

    def _grow(self, st: _Stretch, factor: float, P: float | None) -> bool:
        """Lengthen the stretch's lead and lag by `factor` (at least 0.1 s, at most
        max_extension; for a periodic reference the stretch stays shorter than a period, so
        that its instances never overlap). False when it cannot grow any more."""
        p = self.params
        if st.grown >= p.growth_steps:
            return False
        ts, te = st.ts, st.te
        lead = min(p.max_extension, max(st.lead * factor, st.lead + 0.1))
        lag = min(p.max_extension, max(st.lag * factor, st.lag + 0.1))
        if P is not None:
            room = P - (st.blocked[-1].b1 - st.blocked[0].b0) - 2.0 * p.sample_dt
            if lead + lag > room:
                scale = max(room, 0.0) / (lead + lag)
                lead, lag = max(st.lead, lead * scale), max(st.lag, lag * scale)
        st.lead, st.lag = lead, lag
        st.grown += 1
        return st.ts < ts - 1e-9 or st.te > te + 1e-9

    # -- one stretch -----------------------------------------------------------------------
    def _plan_stretch(self, traj, st: _Stretch, stats: _Stats):
        """A Detour, or the reason (str) no acceptable curve was found."""
        p = self.params
        ts, te = st.ts, st.te
        if not te - ts > 2.0 * p.sample_dt:
            return "no room: the stretch is squeezed between neighbouring detours"
        # via points, so that the path follows the reference rather than cutting across: the
        # reference's position in the middle of each free gap of at least via_gap between two
        # blocked intervals, and wherever it turns back (its speed dips below a fifth of the
        # stretch's top speed) outside the blocked intervals
        vias = [0.5 * (x.b1 + y.b0) for x, y in zip(st.blocked, st.blocked[1:]) if y.b0 - x.b1 >= p.via_gap]
        tt = np.linspace(ts, te, max(3, int(math.ceil((te - ts) / p.sample_dt)) + 1))
        sp = np.linalg.norm(traj.flat(tt)[1], axis=1)
        for i in range(1, tt.size - 1):
            if sp[i] <= sp[i - 1] and sp[i] < sp[i + 1] and sp[i] < 0.2 * sp.max() \
                    and not any(iv.b0 <= tt[i] <= iv.b1 for iv in st.blocked) \
                    and not any(abs(tt[i] - v) < 2.0 * p.sample_dt for v in vias):
                vias.append(float(tt[i]))
        vias.sort()
        knots = [ts, *vias, te]
        blocked = tuple((iv.b0, iv.b1) for iv in st.blocked)
        ends = traj.flat(np.array(knots))[0]
        clr = self.scene.clearance(ends)
        if clr[0] < p.accept_fraction * p.clearance or clr[-1] < p.accept_fraction * p.clearance:
            return f"the reference is blocked at the stretch's end (clearance {min(clr[0], clr[-1]):.3f} m)"
        reason = "no attempt"
        attempts = 0
        # the ladder: the grid's clearance (× clearance) and margin (× margin); a leg without
        # a path is tried once more on a grid twice as wide, then more clearance cannot help
        ladder = [(1.0, 1.0), (1.3, 1.0), (1.6, 1.0)]
        while ladder:
            mult, wide = ladder.pop(0)
            legs = []
            for i in range(len(knots) - 1):
                leg = self._leg(traj, knots[i], knots[i + 1], ends[i], ends[i + 1], mult * p.clearance,
                                wide * p.margin, stats)
                if isinstance(leg, str):
                    legs = leg
                    break
                legs.append(leg)
            if isinstance(legs, str):
                reason = legs
                stats.log.append(f"[{ts:.3f}, {te:.3f}] clearance x{mult:g}, margin x{wide:g}: {legs}")
                if legs.startswith("no path"):
                    ladder = [(mult, 2.0)] if wide == 1.0 else []
                continue
            ramp = min(p.ramp, st.blocked[0].b0 - ts, te - st.blocked[-1].b1)
            target = self._target(traj, knots, legs, max(ramp, 0.0))
            for scale in (1.0, 0.5, 0.25):  # the smoothest curve that keeps clear
                attempts += 1
                det = self._fit(target, p.smoothing * scale, blocked, attempts)
                if isinstance(det, str):
                    reason = det
                    stats.log.append(f"[{ts:.3f}, {te:.3f}] clearance x{mult:g}, tau {p.smoothing * scale:g} s: {det}")
                    continue
                return det
        return reason

    def _leg(self, traj, ta, tb, pa, pb, c_req, margin, stats):
        """(polyline (m, 3), cell centres) of a collision-free path pa → pb, or a reason.

        The grid covers the bounding box of the reference over [ta, tb] grown by `margin`,
        with pa on a node. A cell may be entered where it lies within `margin` of the
        reference (a distance transform of the cells the reference passes through) and its
        clearance is ≥ c_req (evaluated, in one call, on those cells only); its edge cost
        factor is penalty·φ(clearance) + deviation_penalty·d², d [m] its distance from the
        reference."""
        p = self.params
        res = p.resolution
        n = max(2, int(math.ceil((tb - ta) / p.sample_dt)) + 1)
        ref = traj.flat(np.linspace(ta, tb, n))[0]
        lo = np.minimum(ref.min(axis=0), np.minimum(pa, pb)) - margin
        hi = np.maximum(ref.max(axis=0), np.maximum(pa, pb)) + margin
        below = np.ceil((pa - lo) / res).astype(np.int64)
        origin = pa - below * res  # pa is a grid node
        shape = tuple(int(x) for x in np.floor((hi - origin) / res).astype(np.int64) + 1)
        ncell = shape[0] * shape[1] * shape[2]
        if ncell > p.max_cells:
            return f"grid of {shape} = {ncell} cells > max_cells = {p.max_cells}"
        stats.cells += ncell
        seg = np.linalg.norm(np.diff(ref, axis=0), axis=1).sum()
        dense = traj.flat(np.linspace(ta, tb, max(n, int(math.ceil(2.0 * seg / res)) + 1)))[0]
        on = np.zeros(shape, dtype=bool)
        idx = np.rint((dense - origin) / res).astype(np.int64)
        inside = ((idx >= 0) & (idx < np.array(shape))).all(axis=1)
        on[tuple(idx[inside].T)] = True
        for q in (pa, pb):
            on[tuple(np.clip(np.rint((q - origin) / res).astype(np.int64), 0, np.array(shape) - 1))] = True
        dist = distance_transform_edt(~on, sampling=res)
        corridor = dist <= margin
        cells_in = np.stack(np.nonzero(corridor), axis=-1)
        clr = np.full(shape, -np.inf)
        clr[corridor] = self.scene.clearance(origin + res * cells_in)
        if p.floor is not None:  # the ground: clearance of the vehicle ball above it
            height = origin[2] + res * np.arange(shape[2]) - p.floor - self.scene.vehicle_radius
            clr = np.minimum(clr, height[None, None, :])
        free = clr >= c_req
        band = p.penalty_band * c_req
        cost = p.penalty * np.clip((band - clr) / (band - c_req), 0.0, 1.0) ** 2 + p.deviation_penalty * dist * dist
        start = tuple(int(x) for x in below)
        goal = tuple(int(x) for x in np.clip(np.rint((pb - origin) / res).astype(np.int64), 0, np.array(shape) - 1))
        for cell, q in ((start, pa), (goal, pb)):  # the ends are on the (free) reference: let A* leave / reach them
            if not free[cell]:
                if self.scene.clearance(q)[()] < p.accept_fraction * p.clearance:
                    return f"a leg end {np.round(q, 3).tolist()} is blocked"
                free[cell] = True
        t = time.perf_counter()
        path, _, expanded = astar(free, cost, start, goal, res)
        dt = time.perf_counter() - t
        stats.astar_time += dt
        stats.expansions += expanded
        stats.searches.append((ncell, int(expanded), dt))
        if path.size == 0:
            return f"no path on the grid (clearance {c_req:.3f} m, margin {margin:g} m)"
        cells = origin + res * np.stack(np.unravel_index(path, shape), axis=-1)
        poly = cells.copy()
        poly[0], poly[-1] = pa, pb
        keep = self._shortcut(poly, cost, origin, res, c_req)
        return poly[keep], cells

    def _shortcut(self, pts: np.ndarray, cost: np.ndarray, origin: np.ndarray, res: float, c_req: float) -> np.ndarray:
        """Indices of the vertices kept by greedy line-of-sight pruning: from each kept vertex
        the farthest one whose straight segment keeps clearance ≥ c_req (or its ends'
        clearance, if lower) and costs no more than the path it replaces (the grid's cost
        factor at the cell of each sample: the shortcut may not trade clearance or closeness
        to the reference for length)."""
        n = pts.shape[0]
        shape = np.array(cost.shape)
        step = res / 3.0

        def factor(x):
            i = np.clip(np.rint((x - origin) / res).astype(np.int64), 0, shape - 1)
            return 1.0 + cost[i[..., 0], i[..., 1], i[..., 2]]

        f = factor(pts)
        edge = np.linalg.norm(np.diff(pts, axis=0), axis=1) * 0.5 * (f[1:] + f[:-1])
        along = np.concatenate([[0.0], np.cumsum(edge)])  # the path's cost from vertex 0
        end_clr = self.scene.clearance(pts)
        out = [0]
        i = 0
        while i < n - 1:
            j = np.arange(i + 1, n)
            seg = pts[j] - pts[i]
            lens = np.linalg.norm(seg, axis=1)
            m = max(2, int(math.ceil(lens.max() / step)) + 1)
            u = np.linspace(0.0, 1.0, m)
            samples = pts[i] + seg[:, None, :] * u[None, :, None]  # m samples on each segment
            need = np.minimum(c_req, np.minimum(end_clr[i], end_clr[j])) - 1e-9
            clear = self.scene.clearance(samples).min(axis=1) >= need
            fs = factor(samples)
            seg_cost = lens * (0.5 * (fs[:, 1:] + fs[:, :-1])).mean(axis=1)
            cheap = seg_cost <= (along[j] - along[i]) * (1.0 + 1e-3) + 1e-9
            ok = clear & cheap
            ok[0] = True
            nxt = int(j[np.flatnonzero(ok).max()])
            while nxt > i + 1 and self.scene.segment_collides(pts[i], pts[nxt])[()]:
                nxt -= 1
            out.append(nxt)
            i = nxt
        return np.array(out)

    def _target(self, traj, knots, legs, ramp: float) -> dict:
        """The detour path re-timed on the reference's speed profile (package doc), sampled at
        most 0.01 s and 5 cm apart, with the reference there (for the end conditions, the
        penalty and the corridor's clearances)."""
        ts, te = knots[0], knots[-1]
        parts = []
        for a, b in zip(knots[:-1], knots[1:]):
            parts.append(np.linspace(a, b, max(3, int(math.ceil((b - a) / 0.002)) + 1))[:-1])
        T = np.concatenate(parts + [np.array([te])])  # a fine grid with every knot on it
        fl = traj.flat(T)
        speed = np.linalg.norm(fl[1], axis=1)
        s_ref = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(T))])
        # On each leg the detour covers L_leg while the reference covers L_ref,leg: its speed is
        # the reference's times a ratio that blends in over `ramp` from 1 at ts and te, so that
        # the curve can match the reference's velocity there.
        r = min(ramp, 0.45 * (te - ts))
        w = np.ones_like(T)
        if r > 0:
            w = _smoothstep(np.clip((T - ts) / r, 0, 1)) * _smoothstep(np.clip((te - T) / r, 0, 1))
        s_det = np.empty_like(T)
        poly, cells, leg_info = [], [], []
        S = 0.0
        for k, ((poly_k, cells_k), a, b) in enumerate(zip(legs, knots[:-1], knots[1:])):
            m = (T >= a) & (T <= b)
            L = float(np.linalg.norm(np.diff(poly_k, axis=0), axis=1).sum())
            sr = s_ref[m] - s_ref[m][0]
            Lr = float(sr[-1])
            leg_info.append(Leg(a, b, L, Lr))
            ws = np.concatenate([[0.0], np.cumsum(0.5 * (w[m][1:] * speed[m][1:] + w[m][:-1] * speed[m][:-1])
                                                  * np.diff(T[m]))])
            if Lr > 1e-6 and ws[-1] > 1e-9:
                s_det[m] = S + sr + (L - Lr) * ws / ws[-1]
            else:  # the reference stands still over the leg: a time-proportional pace
                s_det[m] = S + L * (T[m] - a) / (b - a)
            S += L
            poly.append(poly_k if k == 0 else poly_k[1:])
            cells.append(cells_k)
        s_det = np.maximum.accumulate(s_det)
        poly = np.concatenate(poly)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
        n = max(8, int(math.ceil((te - ts) / min(0.01, 0.05 / max(float(speed.max()), 1e-3)))) + 1)
        tf = np.linspace(ts, te, n)
        sf = np.interp(tf, T, s_det)
        yf = np.column_stack([np.interp(sf, arc, poly[:, d]) for d in range(3)])
        ref = traj.flat(tf)
        if r > 0:  # the target leaves the reference (and returns to it) smoothly over the ramp
            beta = np.interp(tf, T, w)[:, None]
            yf = beta * yf + (1.0 - beta) * ref[0]
        return dict(ts=ts, te=te, t=tf, y=yf, clr=self.scene.clearance(yf), ref=ref, legs=tuple(leg_info), poly=poly,
                    cells=np.concatenate(cells), length=float(arc[-1]), ref_length=float(s_ref[-1]),
                    vmax=float(speed.max()))

    def _fit(self, target: dict, tau: float, blocked, attempts):
        """The curve for `target` smoothed on the time scale tau [s], or the reason it fails.

        The spline is the penalised least-squares fit of `_SmoothSpline`, constrained to a
        corridor round the target: p(t_i) within the box of half-width
        (clearance(y_i) − c_fit)/√3 about y_i on every axis, c_fit = (1 + accept_fraction)/2
        × clearance. Clearance being 1-Lipschitz, the box lies in the ball where clearance ≥
        c_fit, so the curve keeps c_fit at every target time while free to cut corners where
        there is room (the check between target times is the fine clearance test after)."""
        p = self.params
        ts, te = target["ts"], target["te"]
        k = p.degree
        nder = (k - 1) // 2  # derivatives matched at each end: v, a (k = 5) and j (k = 7)
        c_fit = 0.5 * (1.0 + p.accept_fraction) * p.clearance
        half = np.clip((target["clr"] - c_fit) / math.sqrt(3.0), 0.005, 2.0)
        vmax = max(target["vmax"], 1e-3)
        try:
            h = min(0.05, tau / 2.0, 0.6 / vmax)  # knot spacing [s]: ≤ 0.6 m of path
            fitter = _SmoothSpline(target["t"], target["y"], target["ref"], k, nder, tau, h)
            curve = fitter.fit(half)
        except (np.linalg.LinAlgError, ValueError) as e:
            return f"spline fit failed: {type(e).__name__}: {e}"
        dtc = min(0.005, 0.03 / vmax)
        tc = np.linspace(ts, te, max(3, int(math.ceil((te - ts) / dtc)) + 1))
        pc = curve(tc)
        if not np.isfinite(pc).all():
            return "the fitted curve is not finite"
        cmin = float(self.scene.clearance(pc).min())
        if cmin < p.accept_fraction * p.clearance:
            return (f"the fitted curve comes within {cmin:.3f} m of an obstacle (< {p.accept_fraction:g} × "
                    f"{p.clearance:g} m)")
        vc = curve.derivative(1)(tc)
        ac = curve.derivative(2)(tc)
        jc = curve.derivative(3)(tc)
        sp = np.linalg.norm(vc, axis=1)
        lat = np.linalg.norm(np.cross(vc, ac), axis=1) / np.maximum(sp, 0.5)
        return Detour(ts, te, curve, target["legs"], target["poly"], target["cells"], blocked, target["length"],
                      target["ref_length"], cmin, float(lat.max()), float(np.linalg.norm(ac, axis=1).max()),
                      float(np.linalg.norm(jc, axis=1).max()), float(sp.max()), attempts)


class _SmoothSpline:
    """The degree-k spline p(t) on [t[0], t[-1]] minimising

        Σ_i Δt_i ‖p(t_i) − y_i‖² + τ⁶ ∫ ‖p‴(t) − j_ref(t)‖² dt

    subject to p and its first nder derivatives equal to the reference's at both ends, and
    |p_d(t_i) − y_i,d| ≤ half_i on each axis d: a penalised least-squares fit with smoothing
    time scale τ (deviations faster than ~1/τ rad/s are damped) inside a corridor round the
    target. With τ ≈ 0.5 s the penalty damps a detour's whole bump, so the corridor shapes
    the curve: it is the smoothest (least jerk added to the reference's) that stays in it.
    Jerk is the penalised derivative because an acceleration penalty leaves the curve free
    to change its acceleration right after the join (10³ m/s³ of jerk there), and a snap
    penalty makes the problem too ill-conditioned for the QP solver (condition ~10⁸).
    The end conditions fix the first and last nder + 1 coefficients of the clamped spline
    exactly (p⁽ʳ⁾ at an end depends on the r + 1 coefficients nearest it), so they hold to
    rounding; the other coefficients solve one small QP per axis (OSQP).
    """

    def __init__(self, t, y, ref, k, nder, tau, h) -> None:
        ts, te = float(t[0]), float(t[-1])
        dur = te - ts
        h = float(np.clip(h, 0.005, 0.08))  # knot spacing [s]
        nint = max(2, int(math.ceil(dur / h)))
        inner = np.linspace(ts, te, nint + 1)[1:-1]
        self.knots = knots = np.concatenate([np.full(k + 1, ts), inner, np.full(k + 1, te)])
        self.k = k
        self.n = n = knots.size - k - 1
        self.y = y
        eye = BSpline(knots, np.eye(n), k, extrapolate=False)
        wd = np.gradient(t)[:, None]
        self.B = B = BSpline.design_matrix(t, knots, k).tocsc()
        nq = 2 * nint + 1
        tq = np.linspace(ts, te, nq)
        dq = dur / (nq - 1)
        order = 3  # the derivative penalised: jerk
        Dm = eye.derivative(order)(tq)
        rq = np.column_stack([np.interp(tq, t, ref[order][:, d]) for d in range(3)])
        lam = tau ** (2 * order)
        H = (B.T @ B.multiply(wd)).toarray() + lam * dq * (Dm.T @ Dm)
        g = B.T @ (wd * y) + lam * dq * (Dm.T @ rq)  # (n, 3)
        # the end conditions: coefficients 0..nder from ts, n-1-nder..n-1 from te
        m = nder + 1
        fixed = np.zeros((n, 3))
        A0 = np.array([(eye if r == 0 else eye.derivative(r))(ts)[:m] for r in range(m)])
        A1 = np.array([(eye if r == 0 else eye.derivative(r))(te)[n - m:] for r in range(m)])
        fixed[:m] = np.linalg.solve(A0, np.array([ref[r][0] for r in range(m)]))
        fixed[n - m:] = np.linalg.solve(A1, np.array([ref[r][-1] for r in range(m)]))
        self.fixed = fixed
        self.free = free = np.arange(m, n - m)
        Hf = H[np.ix_(free, free)]
        self.Hf = Hf
        self.gf = g[free] - H[np.ix_(free, np.r_[0:m, n - m:n])] @ fixed[np.r_[0:m, n - m:n]]
        self.Bf = B[:, free]
        self.base = B @ fixed  # (N, 3): the fixed coefficients' part of p(t_i)

    def fit(self, half: np.ndarray) -> BSpline:
        import osqp
        from scipy import sparse

        P = sparse.triu(sparse.csc_matrix(self.Hf), format="csc")
        A = sparse.csc_matrix(self.Bf)
        coef = self.fixed.copy()
        solver = osqp.OSQP()
        for d in range(3):  # one factorisation, three right-hand sides (warm-started)
            lo = self.y[:, d] - half - self.base[:, d]
            hi = self.y[:, d] + half - self.base[:, d]
            if d == 0:
                solver.setup(P=P, q=-self.gf[:, d], A=A, l=lo, u=hi, verbose=False, eps_abs=1e-5, eps_rel=1e-5,
                             max_iter=20000, polishing=False)
            else:
                solver.update(q=-self.gf[:, d], l=lo, u=hi)
            res = solver.solve(raise_error=False)
            x = res.x
            if x is None or not np.isfinite(x).all() or "infeasible" in str(res.info.status):
                raise ValueError(f"the corridor fit failed on axis {'xyz'[d]} ({res.info.status})")
            coef[self.free, d] = x
        return BSpline(self.knots, coef, self.k, extrapolate=False)


class _Lower(list):
    """Lower bounds of the stretches' starts (see `_bound`); `floor` applies to every stretch."""

    floor = -math.inf


def _covered(iv: _Interval, spans) -> bool:
    return any(s0 < iv.b1 and iv.b0 < s1 for s0, s1 in spans)


def _shifted(st: _Stretch, dt: float) -> _Stretch:
    out = _Stretch([_Interval(iv.b0 + dt, iv.b1 + dt, iv.depth) for iv in st.blocked], st.lead, st.lag,
                   grown=st.grown, outcome=st.outcome, lo=st.lo + dt, hi=st.hi + dt)
    out.ts0 = st.ts0 + dt if math.isfinite(st.ts0) else st.ts + dt
    return out


def _uncovered_runs(st: _Stretch, spans, first_lead) -> list[_Stretch]:
    """The stretch without the intervals that kept detours cover: one stretch per run of
    uncovered intervals (the first keeps the stretch's lead and the last its lag, the others
    their intervals' first ones)."""
    runs, cur = [], []
    for iv in st.blocked:
        if _covered(iv, spans):
            if cur:
                runs.append(cur)
            cur = []
        else:
            cur.append(iv)
    if cur:
        runs.append(cur)
    out = []
    for run in runs:
        lead = st.lead if run[0] is st.blocked[0] else first_lead(run[0])[0]
        lag = st.lag if run[-1] is st.blocked[-1] else first_lead(run[-1])[1]
        out.append(_Stretch(run, lead, lag, grown=st.grown, outcome=st.outcome if len(runs) == 1 else None))
    return out


def _smoothstep(u: np.ndarray) -> np.ndarray:
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _shift_failure(f: Failure, dt: float) -> Failure:
    return Failure(f.ts + dt, f.te + dt, tuple((a + dt, b + dt) for a, b in f.blocked), f.reason)


def _with_note(d: Detour, note: str) -> Detour:
    return dataclasses.replace(d, note=note)
