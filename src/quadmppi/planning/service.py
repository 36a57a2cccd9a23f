"""`GuideService`: the global guide planning ahead of the vehicle in a background thread.

Time is cut into windows [k L, (k + 1) L) (for a periodic reference L = period / n with n =
ceil(period / window), so that n windows make one loop). Window k is

- submitted to the worker thread when the vehicle's time t (given by `advance(t)`) reaches
  k L − ahead, and planned with

      guide.repair(base, k L, (k + 1) L, keep=<the repairs of the other windows>,
                   not_before=k L − adopt, since=<see below>, claim="start")

  i.e. the stretches of the reference's partition that start in the window (each is
  planned by exactly one window; one that grows into a later window's takes it along),
  clear of every detour already planned, and starting no earlier than the window is
  adopted, so the reference never changes at or before the vehicle's present time;
- adopted when t reaches k L − adopt: from then on `trajectory(t)` includes its detours.
  If its plan is not ready by then, `advance` waits for it when wait=True (off-line
  simulation: the run is reproducible, independent of thread timing) and otherwise flies
  the window unrepaired and counts a miss in `misses` (the late result is dropped; for a
  periodic reference the phase is planned again one loop later).

`start(t0)` plans the windows due at t0 at once, in the calling thread, then launches the
worker. The worker plans windows one at a time in increasing k, so each plan sees the
results of all earlier ones: with wait=True the adopted repairs are exactly those of the
direct calls above, in order, whatever the thread timing.

A periodic reference's detours are stored in phase: once each of the n phases has been
adopted the whole loop is repaired and no further planning happens, unless `invalidate()`
(e.g. after a map update) asks for the phases to be planned again. The first loop needs
one more plan: a window adopted at the start t0 may own a stretch whose instance began
before t0 (the one round the phase of t0); it is not flown then (its repair is gated
since=t0, so it applies from the next loop on), and [t0, that instance's end] is planned
once more with not_before=t0 for the first loop only (since=t0, until=t0 + period, claim
"meet"). A non-periodic reference gets not_before = max(k L − adopt, t0) instead.
"""
from __future__ import annotations

import math
import threading
import weakref
from collections import deque

from ..reference.trajectory import Trajectory
from ..validation import finite, flag
from .guide import Failure, GlobalGuide, Repair, is_periodic
from .repaired import RepairedTrajectory

__all__ = ["GuideService"]


class GuideService:
    """Background planner of `guide` for `trajectory` (module doc).

    window [s]: the planning window's length (rounded so that a loop holds a whole number of
    windows); ahead [s]: how long before a window's start it is submitted; adopt [s]: how
    long before its start it is adopted (must be < ahead, and should be ≥ the controller's
    horizon); wait: block `advance` for a late plan (True) or count a miss (False).
    """

    def __init__(self, guide: GlobalGuide, trajectory: Trajectory, *, window: float = 1.0, ahead: float = 3.0,
                 adopt: float = 2.0, wait: bool = True) -> None:
        if not isinstance(guide, GlobalGuide):
            raise ValueError(f"guide = {guide!r}: must be a GlobalGuide")
        if not isinstance(trajectory, Trajectory):
            raise ValueError(f"trajectory = {trajectory!r}: must be a quadmppi Trajectory")
        window = finite("window", window, 0.05, 60.0, unit="[s]")
        adopt = finite("adopt", adopt, 0.0, 60.0, unit="[s]")
        ahead = finite("ahead", ahead, adopt, 120.0, strict=True, unit="[s] (more than adopt)")
        self.guide = guide
        self.base = trajectory
        self.wait = flag("wait", wait)
        self.ahead, self.adopt = ahead, adopt
        self.periodic = is_periodic(trajectory)
        self.period = float(trajectory.period)
        if self.periodic:
            self.phases = max(1, int(math.ceil(self.period / window - 1e-9)))
            self.window = self.period / self.phases
        else:
            self.phases = None
            self.window = window
        self.misses = 0  # windows flown unrepaired because their plan was late (wait=False)
        self.planned = 0  # plans finished
        self.plan_time = 0.0  # [s] of planning, all windows together
        self.history: list[tuple[dict, Repair]] = []  # (the arguments of guide.repair but keep, result), in order
        self._cond = threading.Condition()
        self._queue: deque[tuple[int, int]] = deque()  # (generation, window)
        self._results: dict[int, Repair] = {}  # window -> plan, not yet adopted
        self._pending: dict[int, int] = {}  # phase -> window submitted for it, not yet adopted or missed
        self._adopted: dict[int, tuple[int, int, Repair]] = {}  # phase -> (generation, window, repair)
        self._gen = 0
        self._next_submit: int | None = None
        self._next_adopt: int | None = None
        self._t: float | None = None
        self._t0 = 0.0  # the first time the service was given
        self._first: Repair | None = None  # the first loop's repair (periodic reference)
        self._stop = False
        self._thread: threading.Thread | None = None
        self._traj = RepairedTrajectory(trajectory, ())

    # -- public -----------------------------------------------------------------------
    def window_span(self, k: int) -> tuple[float, float]:
        """Window k's [start, end) [s]."""
        return k * self.window, (k + 1) * self.window

    def start(self, t0: float = 0.0, prime: bool = True, plan_ahead: float = 0.0) -> "GuideService":
        """Plan at once (blocking, in this thread) the windows due by time t0 (with `prime`, or
        always when wait=True) and, for a periodic reference, the first loop's repair; with
        plan_ahead > 0 [s] also every window that will be submitted until t0 + plan_ahead
        (their plans are adopted at their usual times, so the reference flown is the same as
        without it); then launch the worker (a daemon thread) for the windows after. Returns
        self. Planning ahead before a flight (`MPPIController.prepare`) keeps the worker from
        taking a core during the control periods: after one loop of a periodic reference it has
        nothing left to plan."""
        with self._cond:
            if self._thread is not None and self._thread.is_alive():
                return self
        if self._t is None:
            sync = prime or self.wait or plan_ahead > 0.0
            self._advance(float(t0), wait=sync)  # no worker yet: due windows are planned here, in order
            if sync:
                with self._cond:
                    self._straddling()
                    self._first_loop()
                    self._rebuild()
                    self._plan_through(float(t0) + float(plan_ahead))
        with self._cond:
            self._stop = False
            self._thread = threading.Thread(target=_work, args=(weakref.ref(self), self._cond), name="quadmppi-guide",
                                            daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float | None = 5.0) -> None:
        """Stop the worker (a plan in progress finishes first); `advance` then plans in the caller."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
            th = self._thread
        if th is not None and th is not threading.current_thread():
            th.join(timeout)

    def __enter__(self) -> "GuideService":
        return self.start() if self._thread is None else self

    def __exit__(self, *exc) -> None:
        self.stop()

    def __del__(self) -> None:  # pragma: no cover - best effort at collection
        try:
            self.stop(timeout=0.0)
        except Exception:
            pass

    def advance(self, t: float) -> RepairedTrajectory:
        """Tell the service the time is t [s]: submit the windows starting by t + ahead, adopt
        those starting by t + adopt; returns the trajectory to use (never blocks with
        wait=False). Times may not go back by more than a window."""
        t = float(t)
        if self._thread is None:
            self.start(t)
        return self._advance(t, self.wait)

    def trajectory(self, t: float | None = None) -> RepairedTrajectory:
        """The reference to track at time t (`advance(t)` first when t is given)."""
        if t is not None:
            self.advance(t)
        return self._traj

    def invalidate(self, guide: GlobalGuide | None = None) -> None:
        """Plan again (with `guide` if given, e.g. for a new map) every window from the first
        one whose adoption time is still ahead of the last `advance` time, and for a periodic
        reference every phase of the loop as its windows come round; the repairs in effect
        stay until their phase's new plan is adopted (at its usual time)."""
        if guide is not None and not isinstance(guide, GlobalGuide):
            raise ValueError(f"guide = {guide!r}: must be a GlobalGuide")
        with self._cond:
            if guide is not None:
                self.guide = guide
            self._gen += 1
            self._queue.clear()
            self._results.clear()
            self._pending.clear()
            if self._t is not None:  # from the first window not yet due: those due keep their plans
                k = int(math.floor((self._t + self.adopt) / self.window)) + 1
                self._next_submit = self._next_adopt = k
            self._cond.notify_all()

    @property
    def done(self) -> bool:
        """Whether no further planning will happen: every phase of a periodic reference has
        an up-to-date repair, or a non-periodic one's last window has been adopted."""
        with self._cond:
            return self._done()

    @property
    def repairs(self) -> tuple[Repair, ...]:
        """The adopted repairs in effect, by phase (window for a non-periodic reference), then
        the first loop's repair if there is one."""
        with self._cond:
            return tuple(r for _, (_, _, r) in sorted(self._adopted.items())) + ((self._first,) if self._first else ())

    # -- internals --------------------------------------------------------------------
    def _phase(self, k: int) -> int:
        return k % self.phases if self.periodic else k

    def _last_window(self) -> int | None:
        """The last window of a non-periodic reference (the one holding its end)."""
        return None if self.periodic else int(math.floor(self.period / self.window))

    def _done(self) -> bool:
        if self.periodic:
            return all(self._adopted.get(ph, (-1,))[0] == self._gen for ph in range(self.phases))
        return self._next_adopt is not None and self._next_adopt > self._last_window()

    def _needs_plan(self, k: int) -> bool:
        ph = self._phase(k)
        if self.periodic:
            fresh = self._adopted.get(ph, (-1,))[0] == self._gen
            return not fresh and ph not in self._pending
        return k <= self._last_window() and (k + 1) * self.window > 0.0

    def _advance(self, t: float, wait: bool) -> RepairedTrajectory:
        with self._cond:
            if self._t is None:
                self._t0 = t
                k0 = int(math.floor(t / self.window))
                self._next_submit = self._next_adopt = k0
            self._t = t
            if self._done():
                return self._traj
            while self._next_submit * self.window <= t + self.ahead:
                k = self._next_submit
                self._next_submit += 1
                if self._needs_plan(k):
                    self._pending[self._phase(k)] = k
                    self._queue.append((self._gen, k))
                    self._cond.notify_all()
                if self._done() or (self._last_window() is not None and k > self._last_window()):
                    break
            changed = False
            while self._next_adopt < self._next_submit and self._next_adopt * self.window - self.adopt <= t:
                k = self._next_adopt
                self._next_adopt += 1
                ph = self._phase(k)
                if self._pending.get(ph) != k:
                    continue  # nothing was planned for this window (its phase is repaired)
                if k not in self._results:
                    if not wait:
                        self.misses += 1
                        del self._pending[ph]
                        continue
                    self._wait_for(k)
                repair = self._results.pop(k)
                del self._pending[ph]
                self._adopted[ph] = (self._gen, k, repair)
                changed = True
            if changed:
                self._rebuild()
            return self._traj

    def _plan_through(self, t: float) -> None:
        """Submit and plan here, in order, the windows `advance` would submit up to time t
        (with the condition held and no worker running), after those already queued: in
        increasing order, as the worker would; adoption stays with `advance`."""
        while self._queue:
            gen, j = self._queue.popleft()
            if gen == self._gen and j not in self._results:
                self._results[j] = self._plan(j)
        while self._next_submit * self.window <= t + self.ahead:
            k = self._next_submit
            if self._last_window() is not None and k > self._last_window():
                break
            self._next_submit += 1
            if self._needs_plan(k):
                self._pending[self._phase(k)] = k
                self._results[k] = self._plan(k)

    def _wait_for(self, k: int) -> None:
        """Wait (holding the condition) until window k's plan is in; plan it here if no worker runs."""
        while k not in self._results:
            alive = self._thread is not None and self._thread.is_alive() and not self._stop
            if alive:
                self._cond.wait(0.05)
                continue
            # no worker: plan the queued windows up to k in this thread, in order
            while self._queue and k not in self._results:
                gen, j = self._queue.popleft()
                if gen == self._gen:
                    self._results[j] = self._plan(j)
            if k not in self._results:
                self._results[k] = self._plan(k)

    def _keep(self, k: int) -> list:
        """What the plan of window k must leave alone (Repairs, gated): the other phases'
        repairs in effect (up-to-date ones or, after invalidate, the old ones), the plans
        finished but not yet adopted, and the first loop's repair."""
        ph = self._phase(k)
        out = []
        fresh_pending = {self._phase(j) for j in self._results}
        for p, (gen, _, r) in sorted(self._adopted.items()):
            if p != ph and not (gen != self._gen and p in fresh_pending):
                out.append(r)
        for j, r in sorted(self._results.items()):
            if self._phase(j) != ph:
                out.append(r)
        if self._first is not None:
            out.append(self._first)
        return out

    def _not_before(self, k: int) -> float:
        """When window k is adopted, k L − adopt; for a non-periodic reference at least the
        service's first time (a periodic one gates the first loop instead: `_since`)."""
        nb = k * self.window - self.adopt
        return nb if self.periodic else max(nb, self._t0)

    def _since(self) -> float:
        """A periodic window's repair applies from the service's first time on: an instance
        starting earlier is not flown (the first loop's stretch after it is `_first_loop`'s)."""
        return self._t0 if self.periodic else -math.inf

    def _args(self, k: int) -> dict:
        """The arguments of window k's plan, but for keep."""
        t0, t1 = self.window_span(k)
        return dict(t0=t0, t1=t1, not_before=self._not_before(k), since=self._since(), claim="start")

    def _done_plan(self, args: dict, r: Repair) -> None:
        self.planned += 1
        self.plan_time += r.wall_time
        self.history.append((args, r))

    def _plan(self, k: int) -> Repair:
        """Plan window k (with the condition held: no worker runs)."""
        args = self._args(k)
        r = self.guide.repair(self.base, keep=self._keep(k), **args)
        self._done_plan(args, r)
        return r

    def _straddling(self) -> None:
        """For a periodic reference at the start t0: plan (and adopt) now the windows of the
        previous loop whose stretch, lengthened as far as it may grow, reaches past t0, so
        that `_first_loop` sees every detour instance that would hold t0 (they would
        otherwise be planned only at the end of the first loop)."""
        if not self.periodic:
            return
        t0, P, E = self._t0, self.period, self.guide.params.max_extension
        for ts, te in self.guide.partition(self.base, t0):
            s0, s1 = ts - P, te - P  # the instance of the loop before
            if not s0 - E < t0 < s1 + E:
                continue
            k = int(math.floor(s0 / self.window + 1e-9))
            ph = self._phase(k)
            if self._adopted.get(ph, (-1,))[0] == self._gen:
                continue
            j = self._pending.get(ph)
            if j is None:  # not submitted yet: plan it as the previous loop's window, adopted now
                self._adopted[ph] = (self._gen, k, self._plan(k))
            elif j not in self._results:  # submitted (the worker has not started): plan it now
                self._queue.remove((self._gen, j))
                self._results[j] = self._plan(j)

    def _first_loop(self) -> None:
        """For a periodic reference, after the windows due at the first time t0 are adopted:
        where one of their detours started before t0 (so its first instance is not flown)
        and runs past t0, plan [t0, its end] again with not_before = t0 for the first loop
        only (until = t0 + period)."""
        if not self.periodic or self._first is not None:
            return
        t0 = self._t0
        end = -math.inf
        for r in [r for _, (_, _, r) in self._adopted.items()] + list(self._results.values()):
            for d in r.detours:
                m = math.floor((t0 - d.ts) / self.period)
                start = d.ts + m * self.period  # the instance holding t0 (if any) starts before it
                if start < t0 - 1e-9 and start + d.duration > t0:
                    end = max(end, start + d.duration)
        if end == -math.inf:
            self._first = Repair(t0, t0 + self.window, self.period).gated(t0, t0 + self.period)
            return
        keep = [r for _, (_, _, r) in sorted(self._adopted.items())] + list(self._results.values())
        args = dict(t0=t0, t1=end, not_before=t0, since=t0, until=t0 + self.period, claim="meet")
        r = self.guide.repair(self.base, keep=keep, **args)
        self._done_plan(args, r)
        self._first = r

    def _job(self):
        """(generation, window, arguments, keep, guide) of the next queued window, or None
        (called with the condition held)."""
        while self._queue:
            gen, k = self._queue.popleft()
            if gen == self._gen:
                return gen, k, self._args(k), self._keep(k), self.guide
        return None

    def _finish(self, gen: int, k: int, args: dict, r: Repair) -> None:
        """Store window k's plan (called with the condition held)."""
        self._done_plan(args, r)
        if gen == self._gen and self._pending.get(self._phase(k)) == k:
            self._results[k] = r
        self._cond.notify_all()

    def _rebuild(self) -> None:
        reps = [r for _, (_, _, r) in sorted(self._adopted.items())] + ([self._first] if self._first else [])
        try:
            self._traj = RepairedTrajectory(self.base, reps)
        except ValueError:  # an old repair (kept after invalidate) overlaps a new one: drop the old ones
            for p in [p for p, (gen, _, _) in self._adopted.items() if gen != self._gen]:
                del self._adopted[p]
            self._traj = RepairedTrajectory(self.base, [r for _, (_, _, r) in sorted(self._adopted.items())]
                                            + ([self._first] if self._first else []))

    def __repr__(self) -> str:
        return (f"GuideService({self.base.name!r}, window={self.window:.3g} s, ahead={self.ahead:g} s, "
                f"adopt={self.adopt:g} s, wait={self.wait}, misses={self.misses})")


def _work(ref: "weakref.ref[GuideService]", cond: threading.Condition) -> None:
    """The worker thread: plans the queued windows in order. It holds the service only
    through a weak reference while it waits, so a service nobody stops is still collected
    (and its worker then ends within a second)."""
    while True:
        with cond:
            svc = ref()
            if svc is None or svc._stop:
                return
            job = svc._job()
            if job is None:
                del svc
                cond.wait(1.0)
                continue
            gen, k, args, keep, guide = job
            base, period = svc.base, (svc.period if svc.periodic else None)
            del svc
        try:
            r = guide.repair(base, keep=keep, **args)
        except Exception as e:  # pragma: no cover - bad arguments only; never kill the worker silently
            fail = Failure(args["t0"], args["t1"], (), f"{type(e).__name__}: {e}")
            r = Repair(args["t0"], args["t1"], period, failures=(fail,))
        with cond:
            svc = ref()
            if svc is None:
                return
            svc._finish(gen, k, args, r)
            del svc
