"""The MPPI controller of the paper (Alg. 1 with the interpolated nominal of Sec. IV-B)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import math
import time
from typing import NamedTuple

import numpy as np
from numba import njit

from .._numba_cache import compile_once, python_of
from ..command import (DEADLINE, FALLBACK, INVALID_REFERENCE, INVALID_STATE, OK, Command, check_time,
                       sample_reference, screen_state, worse)
from ..model.dynamics import P_ETA, P_SIZE, feasible_input
from ..reference.flatness import flat_to_state
from ..vehicle import VehicleParams
from .config import INPUT_COSTS, MPPIConfig
from .cost import C_SPACING, pack_cost
from .guides import guide_sequences, mixture_shift, policy_codes
from .kernels import adapt_temperature, apply_update, rollout_costs, softmin_weights, weighted_sum
from .noise import NORMALS, NORMALS32, iteration_keys
from .observer import ADVANCE_FAILED, PREDICTED, CommandHistory, DisturbanceEstimate, DisturbanceObserver
from .window import ReferenceWindow
from ..world.collision import empty_packed
from ..world.field import DistanceField, empty_field, sample_spacing
from ..world.moving import QCOLS, empty_moving, moving_chords


WINDOW_AHEAD = 100  # control periods a reference window reaches beyond the horizon (mppi/window.py)
KERNEL_INPUTS = 17  # `rollout_costs`'s arguments before its outputs (noise, costs, maha, …)
WINDOW_GROWTH = 16  # and at most this many times as far, while one trajectory is flown
KEYS_AHEAD = 256  # noise keys made at once (`MPPIController._key`: a table read instead of a hash call)
PLAIN_COLUMNS = ("state", "thrust", "body_rates")  # the reference's columns the rollouts read (+ a, yaw: guides)


class MPPIState(NamedTuple):
    """What changes between iterations: the nominal sequence, its time, the last input, the key.
    (A named tuple: one is made every iteration, in a third of a frozen dataclass's time.)"""

    nominal: np.ndarray  # (N, 4), u_j^nom applied over [t + j dt, t + (j+1) dt)
    t: float  # s, time of nominal[0] (when the command computed with it acts: step time + command delay)
    u_prev: np.ndarray  # (4,), the input applied last
    iteration: int  # counter of the noise key


class MPPIController:
    """Model Predictive Path Integral control (paper Alg. 1, eqs. 1–5, 16–22).

    Every `step` is a short pipeline:
    1. start state (`mppi/observer.py`): fold the estimate into the disturbance observer, write
       its wrench and thrust scale into the rollout model, and predict the state through the
       commands still in flight (the known command and estimate delays);
    2. re-sample the nominal at the new prediction times t + j·dt by linear interpolation
       (Sec. IV-B), and read the reference there (from a sampled stretch: `mppi/window.py`);
    3. roll out K perturbed sequences through the rollout model, in `config.precision`, and
       weight them (eq. 4): at a fixed λ inside the kernel's blocks, which also sum eq. 5's
       Σ ω δu (`kernels.rollout_costs`); with an adaptive λ (or on CUDA) afterwards;
    4. update the nominal (eq. 5) and return its first input made feasible (eqs. 13–15) and
       limited to the vehicle's thrust and rate limits.
    `MPPIConfig(disturbance_observer=False, delay_compensation=False)` leaves out stage 1.

    Hostile input (docs/decisions.md, "Hostile input"): without `safe_mode` a state that is not
    13 finite numbers with a unit quaternion, a non-finite t, or a reference that gives NaN/inf
    is a ValueError naming it. With `safe_mode` `step` never raises for them and its command's
    `status` says what flew: "invalid_state" (the state or t unusable: the last plan at t while
    its horizon lasts, made feasible without the state's rates, else hover thrust with zero
    rates), "repaired" (a non-unit nonzero quaternion normalised, then flown as usual),
    "invalid_reference" (the last plan while its horizon lasts, then the optimiser flies a hold
    at the position and heading where the reference was lost, until it is finite again),
    "deadline" (a late iteration: `planned`), "fallback" (a non-finite result: hover). Every
    command is finite and within the thrust and rate limits, whatever the state.
    """

    name = "mppi"

    def __init__(
        self,
        vehicle: VehicleParams | None = None,
        config: MPPIConfig | None = None,
        scene=None,
        safe_mode: bool = False,
        backend: str = "cpu",
    ) -> None:
        if backend not in ("cpu", "cuda"):
            raise ValueError(f"backend = {backend!r}: expected one of cpu, cuda")
        self.backend = backend
        self.vehicle = vehicle or VehicleParams.paper_sim()
        self.config = config or MPPIConfig()
        self.scene = scene
        c = self.config
        # The rollouts see every obstacle grown by a safety margin: the plant is not the model.
        inflated = scene.replace(vehicle_radius=scene.vehicle_radius + c.obstacle_margin) if scene is not None else None
        self._S = inflated.packed() if inflated is not None else empty_packed(0.25)
        self._M = scene.moving_packed() if scene is not None else empty_moving()
        self.field = None  # the distance field of the static obstacles the rollouts query (world/field.py)
        if inflated is not None and c.collision_check == "field" and not inflated.static().is_empty:
            self.field = DistanceField.from_scene(inflated.static(), resolution=c.field_resolution)
        if self.field is not None and c.obstacle_margin <= self.field.error:
            raise ValueError(f"obstacle_margin = {c.obstacle_margin} m: must be > the distance field's interpolation "
                             f"error {self.field.error:.3f} m (field_resolution = {c.field_resolution} m), so that a "
                             "motion the field passes stays clear of the real obstacles; lower field_resolution or use "
                             "collision_check='exact'")
        self._F = self.field.packed if self.field is not None else empty_field()
        # The global guide: repairs the reference where it runs into the static obstacles.
        self._guide = None
        if scene is not None and c.global_guide and not scene.static().is_empty:
            from ..planning import GlobalGuide

            # the repaired path keeps guide_clearance from the real obstacles' vehicle ball: beyond
            # the rollouts' margin, so that MPPI can track it without its graded cost pushing off it
            self._guide = GlobalGuide(scene.static(), dataclasses.replace(
                c.planner, clearance=c.obstacle_margin + c.guide_clearance))
        self._service = None  # (trajectory, GuideService) once a trajectory is flown
        self._dead_end_cache = None  # (repaired reference, what the tracking cost follows): `_dead_ends`
        self._deviation: dict = {}  # id(detour) -> (detour, its largest distance from the reference [m])
        # Guides join the sample set in obstacle flight only: in free space the nominal's own
        # neighbourhood holds the optimum and a guide block would only take sample share and time.
        flies_scene = scene is not None and not scene.is_empty
        names = [g for g in c.guides if flies_scene and (g != "global" or self._guide is not None)]
        self._policies = policy_codes(names)
        G = len(names)
        if G and c.K - G * c.guide_rollouts < 2:
            raise ValueError(f"guide_rollouts = {c.guide_rollouts}: {G} guides ({', '.join(names)}) × "
                             f"{c.guide_rollouts} leave fewer than 2 of K = {c.K} rollouts around the nominal")
        self._bounds = np.array([0, *(c.K - (G - i) * c.guide_rollouts for i in range(G)), c.K], dtype=np.int64)
        self._alpha = np.diff(self._bounds).astype(np.float64) / c.K
        # log α where the weights take the mixture's correction (`guides.mixture_shift`), else empty
        self._la = np.log(self._alpha) if G and c.guide_correction else np.zeros(0)
        self._lam = float(c.lam)
        self.safe_mode = safe_mode
        v = self.vehicle
        # what `iteration_inputs` reads and fills on the host: views of one buffer (`host_views`)
        self._host = np.zeros(host_floats(c.N, G + 1))
        self._P, self._hover, self._ref_u, self._base, self._means = python_of(host_views)(self._host, c.N)
        self._P[:] = v.as_array()
        self._hover[:] = (v.hover_thrust, 0.0, 0.0, 0.0)
        self._C = pack_cost(c)
        if self.field is not None:  # point tests along a step close enough to keep the real vehicle clear
            self._C[C_SPACING] = sample_spacing(self._F, scene.vehicle_radius)
        self._std = np.sqrt(np.asarray(c.sigma, dtype=np.float64))
        self._lo = np.array([v.thrust_min, -v.omega_xy_max, -v.omega_xy_max, -v.omega_z_max])
        self._hi = np.array([v.thrust_max, v.omega_xy_max, v.omega_xy_max, v.omega_z_max])
        self._offsets = np.arange(c.N + 1) * c.dt
        self._span, self._n_ref = float(self._offsets[-1]), c.N + 1  # the horizon's length [s] and times
        self._base_kind = INPUT_COSTS.index(c.input_cost)  # (`reference_inputs`)
        self._tail_reference = c.tail == "reference"
        # the reference windows of what the cost tracks, the reference and its repair (guides), where
        # the horizon's times fall on the control periods' grid (dt a whole number of periods)
        per = c.dt / c.control_period
        rows = int(round(c.N * per)) + WINDOW_AHEAD
        self._windows = ([ReferenceWindow(c.control_period, rows, rows + WINDOW_GROWTH * WINDOW_AHEAD) for _ in range(3)]
                         if abs(per - round(per)) < 1e-9 else [])
        self._P0 = self._P.copy()  # the vehicle without estimates
        self._observer = (DisturbanceObserver(v, c.observer, c.dt, c.command_delay)
                          if c.disturbance_observer else None)
        in_flight = c.command_delay + c.estimate_delay
        self._history = CommandHistory(self._hover, capacity=int(math.ceil(in_flight / c.control_period)) + 8)
        # Work arrays reused every iteration (no allocation in the loop).
        self._nominal_in = self._means[0]  # (a view: `last_inputs`' nominal)
        self._maha = np.zeros((c.K, G + 1))
        self._shift = np.zeros(c.K)
        self._Q = np.zeros((c.N, self._M[0].shape[0], QCOLS))  # the moving obstacles' chords over the horizon
        self._costs = np.zeros(c.K)
        self._weights = np.zeros(c.K)
        self._delta = np.zeros((c.N, 4))
        # the rollouts' floats: the config's on the CPU; the CUDA kernel is float64 (its results are
        # checked against the CPU's float64 kernel, tests/test_cuda_sim.py)
        self.precision = c.precision if backend == "cpu" else "float64"
        self._kernel = _KernelInputs(self.precision, self._C, self._std, self._lo, self._hi, c.dt, c.N, c.K, G + 1)
        # eqs. 4–5 fused into the kernel's blocks at a fixed λ, without storing the noise; an
        # adaptive λ weights afterwards, from the noise (`_weigh`)
        lam, noise = (0.0, self._kernel.noise) if c.adaptive_lambda else (self._lam, self._kernel.no_noise)
        self._kernel.bind(self._host, self._base_kind, self._tail_reference, self._S, self._F, self._Q, self._bounds,
                          noise, self._costs, self._maha, lam, self._la, self._delta)
        self._noise = self._kernel.noise
        self._finish_fixed = (self._delta, self._lo, self._hi, self._P, c.dt)  # `finish_iteration`'s fixed arguments
        self.last_ess = float("nan")
        self.last_lambda = float("nan")
        self.last_missed = False  # the last step overran `config.deadline` (it returned `planned`)
        self.deadline_misses = 0  # steps that did, since the last `reset`
        self._hold: _Hover | None = None  # the hold flown while the reference gives NaN/inf (safe_mode)
        self._keys, self._keys_first = np.zeros(0, np.uint64), 0  # the noise keys of the coming iterations (`_key`)
        self.last_inputs: tuple[np.ndarray, np.ndarray] | None = None
        self._last_args: tuple | None = None  # the last kernel call's arguments (`last_noise`)
        self.state = self._initial_state(0.0)
        self._cuda = None  # backend "cuda": the rollouts and eq. 5 on the GPU (mppi/cuda.py)
        if backend == "cuda":
            from .cuda import CudaRollouts  # imports numba.cuda: only when asked for

            self._cuda = CudaRollouts(self._P, self._C, self._S, self._std, self._lo, self._hi, c.dt, c.K, c.N,
                                      F=self._F, bounds=self._bounds, moving=self._M[0].shape[0])
        self._warm_up()

    # -- public interface -------------------------------------------------------------
    def reset(self, state: np.ndarray | None = None, t: float = 0.0) -> None:
        """Start again at hover input (Alg. 1 lines 1–2) with the noise key at its seed, the
        observer at neutral estimates and no command in flight (the vehicle holds hover)."""
        self.state = self._initial_state(float(t) + self._lead)
        self.last_missed = False
        self.deadline_misses = 0
        self._hold = None
        self._lam = float(self.config.lam)
        self._P[:] = self._P0
        self._history.reset(self._hover)
        for w in self._windows:
            w.clear()
        if self._observer is not None:
            self._observer.reset(np.asarray(state, dtype=np.float64) if state is not None else self._level(),
                                 None)

    def step(self, t: float, state: np.ndarray, trajectory) -> Command:
        """One control period: Alg. 1 lines 4–19 at time t [s] from the state estimate (hostile
        input and the command's status: the class docstring)."""
        started = time.perf_counter()
        self.last_missed = False
        t = check_time(t, self.safe_mode)
        x, status = screen_state(state, self.safe_mode)
        if t is None or x is None:
            return self._sent(t, self._lost_state(t))
        estimate = x
        x, t_plan = self._start_state(t, x)
        refs = self._references(trajectory, t, t_plan)
        if refs is None:  # safe_mode: the reference gave NaN/inf
            if self._hold is None and self._plan_covers(t):
                return self._sent(t, self.planned(t, estimate).with_status(INVALID_REFERENCE))
            if self._hold is None:
                self._hold = _Hover(self.vehicle.hover_thrust, estimate[0:3], _heading(estimate[3:7]))
            refs = self._references(self._hold, t, t_plan)
            status = INVALID_REFERENCE
        else:
            self._hold = None
        return self._sent(t, self._iterate(started, t, x, estimate, t_plan, refs, status))

    def _iterate(self, started: float, t: float, x: np.ndarray, estimate: np.ndarray, t_plan: float,
                 refs: tuple, status: str) -> Command:
        """Alg. 1 lines 5–19 from the start state x at t_plan on the sampled references
        (`_references`); the command, with `status` or a worse one."""
        c = self.config
        ref, orig, guide = refs
        s = self.state
        key = self._key(s.iteration)
        if self._Q.shape[1]:
            moving_chords(self._M, t_plan, c.dt, c.N, self._Q)
        means = self._means
        if self._policies.shape[0]:
            guide_sequences(self._P, x, self._policies, orig.state, orig.a, orig.yaw, guide.state, guide.a,
                            self._lo, self._hi, c.dt, means[1:])
        # the reference's inputs and the input cost's base, the nominal re-sampled at t_plan
        # (Sec. IV-B) into means[0], and what the kernel reads copied in its precision: one call
        nominal = np.empty_like(s.nominal)
        kn = self._kernel
        c_ = np.ascontiguousarray  # (the copies read their sources as one flat run)
        ref_x, u_prev = c_(ref.state), c_(s.u_prev)
        iteration_inputs(ref.thrust, ref_x, s.nominal, (t_plan - s.t) / c.dt, nominal, x, u_prev, *kn.fixed_inputs)
        if self._cuda is not None:
            self._cuda.rollouts(x, nominal, self._base, u_prev, ref_x, key, self._costs, self._P,
                                means=means, Q=self._Q, maha=self._maha)
        else:
            args = (*kn.head, key, *kn.tail)  # (`_KernelInputs.bind`: every argument but the key is fixed)
            self._last_args = args
            if not kn.compiled:  # the first call: compiled (or loaded) once among the processes
                compile_once(rollout_costs, *args)
                kn.compiled = True
            ess = rollout_costs(*args)
        if self._cuda is not None or c.adaptive_lambda:
            self.last_ess = self._weigh()
        else:
            self.last_ess = ess
        self.last_lambda = self._lam
        # for inspect.last_rollouts: the start state and the nominal before the update, which
        # `iteration_inputs` copied into means[0] (valid until the next step, as the kernel's inputs)
        self.last_inputs = (x, self._nominal_in)
        late = c.deadline is not None and time.perf_counter() - started > c.deadline
        out = np.empty(8)  # the command, and the updated nominal's first input (the next u_prev)
        done = finish_iteration(nominal, x, out, *self._finish_fixed)
        if done == UPDATE_NOT_FINITE:  # a non-finite update is dropped: the last plan flies
            return self.planned(t, estimate).with_status(worse(status, FALLBACK, DEADLINE if late else OK))
        if late:
            # The command was due at the deadline, before this result: the previous nominal advanced
            # in time flies this period (what a real-time loop sends then). The late result is still
            # the newest plan (its times are absolute), so it replaces the old one from the next step
            # on: under a sustained overload the plan keeps advancing instead of going stale.
            self.last_missed = True
            self.deadline_misses += 1
            cmd = self.planned(t, estimate)
            self.state = MPPIState(nominal, t_plan, self._plan_input(s, t), s.iteration + 1)
            return cmd.with_status(worse(cmd.status, status))
        self.state = MPPIState(nominal, t_plan, out[4:], s.iteration + 1)
        if done == COMMAND_NOT_FINITE:
            return self._safe_command(worse(status, FALLBACK))
        return Command.unchecked(float(out[0]), out[1:4], status)  # `_output(x, nominal[0], status)`, computed above

    def last_noise(self) -> np.ndarray:
        """The noise δu^k (K, N, 4) of the last iteration's rollouts, relative to its nominal
        (`inspect.last_rollouts`): copied from the device (CUDA), or drawn again by the kernel
        from the same inputs and key where the fused update did not store it. The noise is a
        pure function of those (`mppi/noise.py`), so these are exactly the rollouts weighted."""
        if self._cuda is not None:
            self._cuda.noise(self._noise)
        elif self._last_args is not None and self._last_args[KERNEL_INPUTS] is self._kernel.no_noise:
            c = self.config
            rollout_costs(*self._last_args[:KERNEL_INPUTS], self._noise, np.empty(c.K), np.empty_like(self._maha), 0.0, self._la,
                          np.empty((c.N, 4)))
        return self._noise

    def _weigh(self) -> float:
        """Eqs. 4–5 after the rollouts (the CUDA backend, an adaptive λ): the weights, with the
        mixture's correction, then delta; returns the effective sample size."""
        c = self.config
        if self._la.shape[0]:
            mixture_shift(self._maha, self._alpha, self._shift)
        if c.adaptive_lambda:
            lo, hi = c.lam_range
            self._lam, ess = adapt_temperature(self._costs, self._shift, self._lam, c.ess_target * c.K, lo, hi,
                                               self._weights)
        else:
            ess = softmin_weights(self._costs, self._shift, self._lam, self._weights)
        if self._cuda is not None:
            self._cuda.sum(self._weights, self._delta)
        else:
            weighted_sum(self._weights, self._noise, self._delta)
        return ess

    def planned(self, t: float, state: np.ndarray) -> Command:
        """The command the last nominal sequence plans for time t [s] (a missed deadline's
        command, status "deadline"): u_nom interpolated at t + lead (Sec. IV-B, held beyond its
        end), made feasible at `state`'s body rates and limited. An unusable state or t gives
        `_lost_state` (status "invalid_state"). Reads only the last `MPPIState`, so it may be
        called while `step` runs on another thread."""
        t = check_time(t, True)
        x, status = screen_state(state, True)
        if t is None or x is None:
            return self._lost_state(t)
        return self._output(x, self._plan_input(self.state, t), worse(status, DEADLINE))

    def prepare(self, trajectory, t: float = 0.0) -> None:
        """Before a flight along `trajectory` from time t [s]: let the global guide plan the
        detours of one period (the whole reference if it is not periodic) now, in this thread,
        rather than in the background during the first loop's control periods, where its
        thread competes with the rollouts for the cores. Optional (`step` starts the planner
        itself); `sim.fly` calls it, as a flight program would before takeoff. The reference
        flown is the same either way: plans are adopted at their usual times."""
        if self._guide is None or isinstance(trajectory, _Hover):
            return
        from ..planning import GuideService

        self.close()
        self._service = (trajectory, GuideService(self._guide, trajectory))
        self._service[1].start(float(t), plan_ahead=float(trajectory.period))

    @property
    def disturbance(self) -> DisturbanceEstimate | None:
        """The observer's present estimate (None with `disturbance_observer=False`)."""
        return None if self._observer is None else self._observer.estimate

    @property
    def costs(self) -> np.ndarray:
        """Costs S_k of the last iteration's rollouts (copy)."""
        return self._costs.copy()

    @property
    def guide_service(self):
        """The global guide's background planner for the trajectory being flown (None without one)."""
        return None if self._service is None else self._service[1]

    def close(self) -> None:
        """Stop the global guide's planner thread (also done when the controller is collected)."""
        if self._service is not None:
            self._service[1].stop()
            self._service = None

    # -- internals --------------------------------------------------------------------
    def _references(self, trajectory, t: float, t_plan: float) -> tuple | None:
        """(ref, orig, guide): the samples at the horizon's times t_plan + j dt of what the tracking cost follows, of the
        reference and of its repair (the guides'; None without guides), checked finite. None in
        `safe_mode` when one is not (or the trajectory raises); without it, the ValueError."""
        if self._guide is None and self._policies.shape[0] == 0:  # free flight: the trajectory, its state and thrust
            ref = self._sampled(0, trajectory, t_plan, PLAIN_COLUMNS)
            return None if ref is None else (ref, None, None)
        c, safe = self.config, self.safe_mode
        try:
            repaired = self._tracked(trajectory, t)
            tracked = self._dead_ends(trajectory, repaired) if c.track_guide else trajectory
        except Exception:
            if safe:
                return None
            raise
        guides = self._policies.shape[0] > 0  # the guides also read a and yaw
        cols = PLAIN_COLUMNS + (("a", "yaw") if guides else ())
        ref = self._sampled(0, tracked, t_plan, cols)
        if ref is None or not guides:
            return None if ref is None else (ref, None, None)
        cols = ("state", "a", "yaw")
        orig = ref if tracked is trajectory else self._sampled(1, trajectory, t_plan, cols)
        guide = ref if repaired is tracked else self._sampled(2, repaired, t_plan, cols)
        return None if orig is None or guide is None else (ref, orig, guide)

    def _sampled(self, i: int, trajectory, t_plan: float, cols: tuple[str, ...]):
        """`trajectory` at t_plan + j dt (j = 0..N) from reference window i (`mppi/window.py`),
        else sampled here and checked (`sample_reference`: None in safe_mode when it is not finite)."""
        m = self.vehicle.mass
        rows = self._windows[i].sample(trajectory, t_plan, self._span, self._n_ref, m) if self._windows else None
        if rows is not None:
            return rows
        return sample_reference(trajectory, t_plan + self._offsets, cols, self.safe_mode, mass=m)

    def _sent(self, t: float | None, cmd: Command) -> Command:
        """`cmd`, recorded as sent at t (the delay compensation's history) when t is known."""
        if t is not None:
            self._history.push_command(float(t), cmd)
        return cmd

    def _key(self, iteration: int) -> np.uint64:
        """`noise.iteration_key(seed, iteration)`, from a table of KEYS_AHEAD keys made at once."""
        i = iteration - self._keys_first
        if not 0 <= i < self._keys.shape[0]:
            self._keys_first, i = iteration, 0
            self._keys = iteration_keys(self.config.seed, iteration, KEYS_AHEAD)
        return self._keys[i]

    def _plan_input(self, s: MPPIState, t: float) -> np.ndarray:
        """u_nom of plan s at t + lead, linearly interpolated (held beyond its end)."""
        N = self.config.N
        j = (t + self._lead - s.t) / self.config.dt
        i = int(min(max(math.floor(j), 0), N - 1))
        w = min(max(j - i, 0.0), 1.0) if i + 1 < N else 0.0
        return s.nominal[i] * (1.0 - w) + s.nominal[min(i + 1, N - 1)] * w

    def _plan_covers(self, t: float | None) -> bool:
        """Whether t + lead lies within the last plan's horizon [s.t, s.t + N dt)."""
        if t is None:
            return False
        j = (t + self._lead - self.state.t) / self.config.dt
        return 0.0 <= j < self.config.N

    def _lost_state(self, t: float | None) -> Command:
        """The command without a usable state (status "invalid_state"): the last plan's input at
        t (limited; not made feasible, which needs the state's rates) while its horizon covers
        t, else hover thrust with zero rates."""
        if not self._plan_covers(t):
            return self._safe_command(INVALID_STATE)
        u = np.clip(self._plan_input(self.state, t), self._lo, self._hi)
        if not np.all(np.isfinite(u)):
            return self._safe_command(INVALID_STATE)
        return Command(float(u[0]), u[1:].copy(), INVALID_STATE)

    def _tracked(self, trajectory, t: float):
        """The reference the rollouts track: the global guide's repair of `trajectory`, if any."""
        if self._guide is None or isinstance(trajectory, _Hover):
            return trajectory
        if self._service is None or self._service[0] is not trajectory:
            from ..planning import GuideService

            self.close()
            self._service = (trajectory, GuideService(self._guide, trajectory))
            self._service[1].start(t)
        return self._service[1].advance(t)

    def _dead_ends(self, trajectory, repaired):
        """What the tracking cost follows: `repaired` with only its detours that leave the
        reference by more than `track_deviation` (m, the largest distance between the two over
        the detour), the base elsewhere. A detour that far off is a way round a dead end, which
        the rollouts around the nominal do not find (the drone stalls); a smaller one is a dodge
        they find themselves, closer to the reference than the planner's smooth detour, so it is
        left to them (the "global" guide samples still fly it). 0: every detour."""
        dmin = self.config.track_deviation
        if repaired is trajectory or dmin <= 0.0 or not getattr(repaired, "detours", ()):
            return repaired
        if self._dead_end_cache is not None and self._dead_end_cache[0] is repaired:
            return self._dead_end_cache[1]
        from ..planning import RepairedTrajectory

        def far(d) -> bool:
            if id(d) not in self._deviation:  # (the detour is kept with it: its id stays its own)
                tt = np.linspace(d.ts, d.te, 64)  # phase times; the base is sampled at the same
                off = np.linalg.norm(d.curve(tt) - repaired.base.sample(tt, mass=self.vehicle.mass).p, axis=1)
                self._deviation[id(d)] = (d, float(off.max()))
            return self._deviation[id(d)][1] > dmin

        repairs = [dataclasses.replace(r, detours=tuple(d for d in r.detours if far(d))) for r in repaired.repairs]
        out = RepairedTrajectory(repaired.base, repairs)
        self._dead_end_cache = (repaired, out)
        return out

    @property
    def _lead(self) -> float:
        """How far ahead of the step time the plan starts: the command delay, when compensated."""
        return self.config.command_delay if self.config.delay_compensation else 0.0

    def _start_state(self, t: float, x: np.ndarray) -> tuple[np.ndarray, float]:
        """Stage 1: the observer update, then the state and time the plan starts from.

        x describes the vehicle at t − estimate_delay; the command computed now acts at
        t + command_delay. With delay compensation the rollout model (with the estimated
        wrench) flies x through the commands that act in between (`predict_forward`)."""
        c = self.config
        t_est = t - c.estimate_delay
        if not c.delay_compensation or c.command_delay + c.estimate_delay <= 0.0:
            if self._observer is not None:
                self._observe(t_est, x)
            return x, t + self._lead
        t_end = t + c.command_delay
        predicted = np.empty(13)
        if self._observer is not None:
            ok = self._observe(t_est, x, t_end, predicted)
        else:
            ok = self._history.predict(self._P, x, t_est, t_end, c.command_delay, c.dt, predicted)
        # a wild state the model cannot fly forward (overflow) is planned from as it is
        return (predicted if ok else x), t_end

    def _observe(self, t_est: float, x: np.ndarray, t_end: float | None = None, out: np.ndarray | None = None) -> bool:
        """Fold x into the disturbance observer and its estimates into the rollout model; with
        t_end, also predict x forward to t_end into out (`_start_state`): whether that is finite. A
        state it cannot fold in (a wild one: its filter overflows) restarts it at x, neutral estimates."""
        try:
            done = self._observer.advance(t_est, x, self._history, self._P, t_end, out)
        except (np.linalg.LinAlgError, ArithmeticError):
            done = ADVANCE_FAILED
        if done != ADVANCE_FAILED:
            return done == PREDICTED
        self._observer.reset(x, t_est)
        self._observer.write(self._P)
        c = self.config
        return t_end is not None and self._history.predict(self._P, x, t_est, t_end, c.command_delay, c.dt, out)

    @staticmethod
    def _level() -> np.ndarray:
        x = np.zeros(13)
        x[3] = 1.0
        return x

    def _initial_state(self, t: float) -> MPPIState:
        nominal = np.tile(self._hover, (self.config.N, 1))
        return MPPIState(nominal, t, self._hover.copy(), 0)

    def _resample(self, s: MPPIState, t: float, ref_u: np.ndarray) -> np.ndarray:
        """Linear interpolation of the nominal at t + j dt (Sec. IV-B), not a shift by one step
        (`resample_nominal`)."""
        out = np.empty_like(s.nominal)
        resample_nominal(s.nominal, (t - s.t) / self.config.dt, ref_u, self._tail_reference, out)
        return out

    def _output(self, x: np.ndarray, u: np.ndarray, status: str = OK) -> Command:
        """The first nominal input made feasible (eqs. 13–15) and limited (Table I), with
        `status`; a non-finite result is the hover command, status "fallback" (or worse)."""
        out = np.empty(4)
        if not limited_command(self._P, x, u, self.config.dt, self._lo, self._hi, out):
            return self._safe_command(worse(status, FALLBACK))
        return Command(float(out[0]), out[1:], status)

    def _safe_command(self, status: str = FALLBACK) -> Command:
        """Hover thrust m g (within the thrust limits) and zero rates."""
        thrust = float(np.clip(self.vehicle.hover_thrust, self.vehicle.thrust_min, self.vehicle.thrust_max))
        return Command(thrust, np.zeros(3), status)

    def _warm_up(self) -> None:
        """Compile (or load from the cache) and run one whole `step` at hover, then reset, so
        that the first real control period is as fast as the rest."""
        x = self._level()
        self.reset(x, 0.0)
        for k in range(2):  # the second step runs the observer's update too
            self.step(k * self.config.control_period, x, _Hover(self.vehicle.hover_thrust))
        z = np.zeros((1, 3))  # the hover skips the flatness map that every other reference's samples run
        flat_to_state(z, z, z, z, np.zeros(1), np.zeros(1))
        self.reset(x, 0.0)
        self.last_inputs = self._last_args = None


@njit(cache=True)
def copy_into(out, a):
    """out = a element by element, converted to out's type (C-contiguous arrays of one size);
    unlike NumPy's cast, a float64 beyond float32's range becomes ±inf without a warning."""
    o = out.reshape(out.size)
    s = a.reshape(a.size)
    for i in range(o.size):
        o[i] = s[i]


@njit(cache=True)
def copy_inputs(P, x0, means, base, u_prev, ref, P_out, x0_out, means_out, base_out, u_prev_out, ref_out):
    """`copy_into` for each of the kernel's per-iteration inputs (`kernel_views`)."""
    copy_into(P_out, P)
    copy_into(x0_out, x0)
    copy_into(means_out, means)
    copy_into(base_out, base)
    copy_into(u_prev_out, u_prev)
    copy_into(ref_out, ref)


@njit(cache=True)
def limited_command(P, x, u, dt, lo, hi, out):
    """The input u made feasible at the state x's rates (eqs. 13–15) and limited to [lo, hi]
    (thrust, rates): out = [F, ω_x, ω_y, ω_z]. False when a result is not finite."""
    fe = feasible_input(P, x[10], x[11], x[12], u[0], u[1], u[2], u[3], dt)
    out[0] = min(max(fe[0], lo[0]), hi[0])
    for i in range(3):
        out[1 + i] = min(max(fe[4 + i], lo[1 + i]), hi[1 + i])
    return math.isfinite(fe[0]) and math.isfinite(fe[4]) and math.isfinite(fe[5]) and math.isfinite(fe[6])


UPDATE_NOT_FINITE, COMMAND_NOT_FINITE = 1, 2  # `finish_iteration`'s results (0: both finite)


@njit(cache=True)
def finish_iteration(nominal, x, out, delta, lo, hi, P, dt):
    """`apply_update(nominal, delta, lo, hi)`, then the new nominal's first input made feasible
    at x and limited into out[0:4] (`limited_command`), and that input as it is into out[4:8]
    (the next iteration's u_prev): 0, or UPDATE_NOT_FINITE (nominal is not to be used), or
    COMMAND_NOT_FINITE (out[0:4] is not)."""
    if not apply_update(nominal, delta, lo, hi):
        return UPDATE_NOT_FINITE
    for m in range(4):
        out[4 + m] = nominal[0, m]
    return 0 if limited_command(P, x, nominal[0], dt, lo, hi, out[0:4]) else COMMAND_NOT_FINITE


def host_floats(N: int, G1: int) -> int:
    """The size of `host_views`' buffer for a horizon of N and G1 mixture components."""
    return P_SIZE + 4 + 4 * N * (G1 + 2)


def kernel_floats(N: int, G1: int) -> int:
    """The size of `kernel_views`' buffer for a horizon of N and G1 mixture components."""
    return P_SIZE + 17 + 4 * N * (G1 + 1) + 13 * (N + 1)


@njit(cache=True, inline="always")
def host_views(buf, N):
    """The host arrays of `iteration_inputs`, views of one float64 buffer of P_SIZE + 4 + 4N(G1 + 2)
    floats: the packed model P (P_SIZE,), the hover input (4,), the reference's inputs ref_u (N, 4),
    the input cost's base (N, 4) and the mixture's means (G1, N, 4). (One buffer is one argument of
    a compiled call: each array argument costs ~0.15 µs to pass.)"""
    G1 = (buf.shape[0] - P_SIZE - 4 - 8 * N) // (4 * N)
    o = P_SIZE + 4 + 8 * N
    return (buf[0:P_SIZE], buf[P_SIZE:P_SIZE + 4], buf[P_SIZE + 4:P_SIZE + 4 + 4 * N].reshape((N, 4)),
            buf[P_SIZE + 4 + 4 * N:o].reshape((N, 4)), buf[o:o + 4 * N * G1].reshape((G1, N, 4)))


@njit(cache=True, inline="always")
def kernel_views(buf, N):
    """The rollout kernel's per-iteration inputs in its precision, views of one buffer of
    P_SIZE + 17 + 4N(G1 + 1) + 13(N + 1) floats: P (P_SIZE,), x0 (13,), u_prev (4,), the means
    (G1, N, 4), the base (N, 4) and the reference rows (N + 1, 13) (`_KernelInputs`)."""
    G1 = (buf.shape[0] - P_SIZE - 17 - 4 * N - 13 * (N + 1)) // (4 * N)
    o = P_SIZE + 17
    m = o + 4 * N * G1
    return (buf[0:P_SIZE], buf[P_SIZE:P_SIZE + 13], buf[P_SIZE + 13:o], buf[o:m].reshape((G1, N, 4)),
            buf[m:m + 4 * N].reshape((N, 4)), buf[m + 4 * N:m + 4 * N + 13 * (N + 1)].reshape((N + 1, 13)))


@njit(cache=True)
def iteration_inputs(thrust, ref_state, old, shift, nominal, x0, u_prev, host, kern, base_kind, tail_reference):
    """An iteration's inputs before the rollouts, in one call: `reference_inputs` (ref_u, base;
    the thrust scale from the model P), `resample_nominal` of `old` into nominal and means[0], and
    what the kernel reads copied into its own arrays, in its precision (`copy_inputs`). host,
    kern: the buffers of `host_views` and `kernel_views`."""
    P, hover, ref_u, base, means = host_views(host, old.shape[0])
    P_out, x0_out, u_prev_out, means_out, base_out, ref_out = kernel_views(kern, old.shape[0])
    reference_inputs(thrust, ref_state, P[P_ETA], base_kind, hover, ref_u, base)
    resample_nominal(old, shift, ref_u, tail_reference, nominal)
    means[0] = nominal
    copy_inputs(P, x0, means, base, u_prev, ref_state, P_out, x0_out, means_out, base_out, u_prev_out, ref_out)


@njit(cache=True)
def reference_inputs(thrust, ref_state, eta, base_kind, hover, ref_u, base):
    """The reference's inputs over the horizon, ref_u[j] = [thrust_j / η, ω_ref,j] (j < N: the
    nominal's tail), and the input cost's base = 0, hover or ref_u (base_kind: the index of
    `MPPIConfig.input_cost` in INPUT_COSTS: absolute, hover, reference), in place."""
    for j in range(ref_u.shape[0]):
        ref_u[j, 0] = thrust[j] / eta
        ref_u[j, 1], ref_u[j, 2], ref_u[j, 3] = ref_state[j, 10], ref_state[j, 11], ref_state[j, 12]
        for m in range(4):
            base[j, m] = 0.0 if base_kind == 0 else (hover[m] if base_kind == 1 else ref_u[j, m])


@njit(cache=True)
def resample_nominal(old, shift, ref_u, tail_reference, out):
    """The nominal re-sampled `shift` knots later (shift = elapsed time / dt, Sec. IV-B).

    Knot j of `old` sits at j; new knot j at q = shift + j takes (1 − f) old[i] + f old[i+1]
    with i = ⌊q⌋, f = q − i. Past the last old knot the sequence is extended by holding its
    last input (Alg. 1 line 20) or, with `tail_reference`, by the reference input ref_u[j].
    """
    N = old.shape[0]
    for j in range(N):
        q = shift + j
        i = min(max(int(math.floor(q)), 0), N - 1)
        f = min(max(q - i, 0.0), 1.0)
        for m in range(old.shape[1]):
            if q >= N:  # entirely past the old horizon
                out[j, m] = ref_u[j, m] if tail_reference else old[N - 1, m]
                continue
            right = old[i + 1, m] if i + 1 <= N - 1 else (ref_u[j, m] if tail_reference else old[N - 1, m])
            out[j, m] = (1.0 - f) * old[i, m] + f * right


class _KernelInputs:
    """The CPU kernel's inputs in its precision (`MPPIConfig.precision`), and its arguments.

    What changes every iteration is copied by `iteration_inputs` into arrays of the kernel's own,
    views of one buffer (`kernel_views`; in float32 a float64 beyond float32's range becomes ±inf,
    which the kernel's cost cap takes as it takes a float64 overflow); the rest is cast once here
    (float32: the noise table too). So every argument of the kernel is a fixed array but the key:
    `bind` builds them once, and an iteration passes `(*head, key, *tail)`. (A float64 kernel
    reads copies too: the same numbers, 400 floats copied in a fraction of a microsecond, against a
    tuple of 23 attributes built every iteration.) The noise δu comes back in the kernel's precision."""

    def __init__(self, precision: str, C, std, lo, hi, dt: float, N: int, K: int, G1: int) -> None:
        self.dtype = np.dtype(precision)
        same = self.dtype == np.float64
        self.Z = NORMALS if same else NORMALS32
        self.C, self.std, self.lo, self.hi = (a if same else a.astype(self.dtype) for a in (C, std, lo, hi))
        self.dt = dt if same else self.dtype.type(dt)
        # the copies of what changes every iteration, filled by `copy_inputs`
        self.buf = np.zeros(kernel_floats(N, G1), self.dtype)
        self.P, self.x0, self.u_prev, self.means, self.base, self.ref = python_of(kernel_views)(self.buf, N)
        self.noise = np.zeros((K, N, 4), self.dtype)
        self.no_noise = np.zeros((0, N, 4), self.dtype)  # the fused update's: the kernel stores no noise
        self.compiled = False  # the kernel's specialisation for these inputs is loaded in this process

    def bind(self, host, base_kind, tail_reference, S, F, Q, bounds, noise, costs, maha, lam, la, delta) -> None:
        """Fix the arguments: `iteration_inputs`'s after its per-iteration ones (`fixed_inputs`),
        and the kernel's before the key (`head`) and after it (`tail`), the controller's arrays
        (filled in place every iteration) and this object's copies."""
        self.fixed_inputs = (host, self.buf, base_kind, tail_reference)
        self.head = (self.P, self.C, S, F, Q, self.Z, self.x0, self.means, bounds, self.base, self.u_prev, self.ref,
                     self.std, self.lo, self.hi, self.dt)
        self.tail = (noise, costs, maha, lam, la, delta)


def _heading(q: np.ndarray) -> float:
    """Yaw ψ [rad] of the body x axis in the world (unit quaternion wxyz, body→world)."""
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class _Hover:
    """A stationary reference at `position` (default the origin) with heading `yaw`, level, at
    hover thrust: what the warm-up step tracks and the hold flown without a finite reference."""

    name = "hover"
    period = 1.0

    def __init__(self, thrust: float, position=(0.0, 0.0, 0.0), yaw: float = 0.0) -> None:
        self._thrust = thrust
        self._row = np.zeros(13)
        self._row[0:3] = position
        self._row[3], self._row[6] = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        self._yaw = float(yaw)

    def sample(self, times, mass=None):
        n = len(np.atleast_1d(times))
        state = np.tile(self._row, (n, 1))
        return _HoverSample(state, np.full(n, self._thrust), np.zeros((n, 3)), np.zeros((n, 3)),
                            np.full(n, self._yaw))


@dataclass(frozen=True)
class _HoverSample:
    state: np.ndarray
    thrust: np.ndarray
    body_rates: np.ndarray
    a: np.ndarray
    yaw: np.ndarray
