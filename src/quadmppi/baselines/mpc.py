"""The MRS UAV system's MPC controller (Baca et al. 2021, `mrs_uav_controllers/MpcController`).

Per world axis (x, y, z) a linear MPC on s = [p, v, a] with the desired acceleration u as
input, over N = 26 steps of length h_0 = 0.01 s, then h_k = 0.2 s (k ≥ 1):

    p⁺ = p + v h + ½ a h²        (position_model "taylor"; "euler" drops ½ a h² as MRS's CVXGEN model does)
    v⁺ = v + a h
    a⁺ = λ a + (1 − λ) u         λ = 0 horizontally (a⁺ = u), λ = 0.5 vertically (MRS p1 = p2 = 0.5)

    min  Σ_{k=1}^{N−1} ‖s_k − r_k‖²_Q + ‖s_N − r_N‖²_S
    s.t. s_{k+1} = A_k s_k + B_k u_k,  s_0 = current [p, v, â],
         |u_k| ≤ u_max,  |u_0 − u_prev| ≤ j_max h_0,  |u_k − u_{k−1}| ≤ j_max h_k,
         |v_k| ≤ v_max,  |a_k| ≤ a_max                                (k = 1..N)

with r_k = [p, v, a] of the reference at t + h_0 + … + h_{k−1} (MRS: the tracker's full-state
prediction). Each axis is one OSQP problem in u_0..u_{N−1} (states eliminated, `AxisQP`), set
up once; every period only q (reference, initial state) and l/u (initial state, u_prev)
change, and OSQP warm-starts from the previous solution. The first input u_0 of each axis is
the commanded acceleration:

    F_d = m (u_0 + g e_z),   then thrust and body rates by `se3.attitude_command`
    (the SE(3) attitude law with the reference jerk feed-forward).

â, the initial acceleration, is the measured one, the velocity difference over the last
period (MRS: the estimator's acceleration); v and â beyond 1.5× their limits are replaced by
the reference's, as MRS does. An OSQP iterate at the iteration limit is used as it is (MRS
uses CVXGEN's after its max_iterations); u_0 is always clipped to its bound and rate bound,
so the applied input meets them exactly, the rest of the plan to OSQP's tolerance. If OSQP finds the QP
infeasible (the state bounds cannot hold from s_0), it is solved again without the state
(v, a) bounds, which is always feasible; if that fails too, or anything is non-finite, the
command falls back to the SE(3) position loop. Departures from MRS: docs/baselines.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..command import FALLBACK, INVALID_STATE, Command, check_time, sample_reference, screen_state, worse
from ..vehicle import VehicleParams
from ..validation import Params, choice, finite, flag, integer, vector
from .se3 import SE3Controller, attitude_command, hover_command

__all__ = ["MPCParams", "MPCController", "AxisQP"]

_E_Z = np.array([0.0, 0.0, 1.0])
_POSITION_MODELS = ("taylor", "euler")
_ACCEPTED = frozenset((1, 2, 7))  # OSQP_SOLVED, _SOLVED_INACCURATE, _MAX_ITER_REACHED
_SIGINT = 10  # OSQP_SIGINT: OSQP catches a Ctrl-C that lands inside its solve and returns this instead
_REFERENCE_COLUMNS = ("p", "v", "a", "j", "yaw", "yaw_rate")  # what the QPs and the attitude law read



@dataclass(frozen=True)
class MPCParams(Params):
    """MRS MPC controller parameters (mrs_uav_controllers config/private/mpc_controller.yaml).

    Limits: 1.5× what the paper's trajectories need (MRS takes 1.5× the tracker's
    constraints), within what the vehicle of Table I can do; reasons in docs/baselines.md.
    """

    horizon: int = 26  # -, prediction steps N
    dt_first: float = 0.01  # s, first step h_0 (= the control period)
    dt: float = 0.2  # s, every later step h_k
    q_xy: tuple[float, float, float] = (500.0, 100.0, 100.0)  # weights on [p, v, a] errors, steps 1..N−1
    s_xy: tuple[float, float, float] = (1000.0, 300.0, 300.0)  # terminal weights, step N
    q_z: tuple[float, float, float] = (100.0, 10.0, 10.0)
    s_z: tuple[float, float, float] = (100.0, 10.0, 10.0)
    lag_xy: float = 0.0  # -, λ in a⁺ = λ a + (1 − λ) u, horizontal
    lag_z: float = 0.5  # -, λ vertical
    v_max_xy: float = 20.0  # m/s, |v_k| per horizontal axis
    a_max_xy: float = 30.0  # m/s², |u_k| per horizontal axis (= |a_k|, as a⁺ = u)
    j_max_xy: float = 50.0  # m/s³, |u_k − u_{k−1}| / h_k per horizontal axis
    v_max_z: float = 5.0  # m/s, |v_z|
    a_max_z: float = 5.0  # m/s², |a_z| (state)
    u_max_z: float = 50.0  # m/s², |u_z| (MRS max_u)
    kq_xy: float = 5.0  # 1/s, roll/pitch attitude gain (MRS mpc_controller.yaml so3 attitude)
    kq_z: float = 1.0  # 1/s, yaw attitude gain (MRS mpc_controller.yaml)
    max_tilt: float = math.radians(80.0)  # rad, tilt saturation of the desired thrust axis
    position_model: str = "taylor"  # "taylor": p⁺ = p + v h + ½ a h²; "euler": p⁺ = p + v h (MRS CVXGEN)
    first_knot_position_only: bool = False  # True: r_1 = [p, 0, 0] as MRS fills it (docs/baselines.md)
    initial_margin: float = 1.5  # -, v or â beyond margin × limit is replaced by the reference's (MRS)
    eps_abs: float = 1e-4  # OSQP absolute tolerance
    eps_rel: float = 1e-4  # OSQP relative tolerance
    rho: float = 1.0  # OSQP initial ADMM step (then adapted every 25 iterations)
    max_iter: int = 1000  # OSQP iteration limit per solve (its iterate is used when reached, as MRS uses CVXGEN's)

    def __post_init__(self) -> None:
        def put(name, v):
            object.__setattr__(self, name, v)

        put("horizon", integer("horizon", self.horizon, 2))
        put("max_iter", integer("max_iter", self.max_iter, 1))
        for name in ("dt_first", "dt", "v_max_xy", "a_max_xy", "j_max_xy", "v_max_z", "a_max_z", "u_max_z",
                     "eps_abs", "eps_rel", "rho"):
            put(name, finite(name, getattr(self, name), lo=0.0, strict=True))
        for name in ("lag_xy", "lag_z"):
            put(name, finite(name, getattr(self, name), 0.0, 0.99))
        for name in ("kq_xy", "kq_z"):
            put(name, finite(name, getattr(self, name), lo=0.0))
        put("max_tilt", finite("max_tilt", self.max_tilt, 0.0, math.radians(89.0), strict=True, unit="rad (< 89°)"))
        put("initial_margin", finite("initial_margin", self.initial_margin, lo=1.0))
        for name in ("q_xy", "s_xy", "q_z", "s_z"):
            put(name, vector(name, getattr(self, name), 3, lo=0.0, unit="weights on p, v, a"))
        flag("first_knot_position_only", self.first_knot_position_only)
        choice("position_model", self.position_model, _POSITION_MODELS)

    @property
    def steps(self) -> np.ndarray:
        """h_k (N,) [s]."""
        h = np.full(self.horizon, self.dt)
        h[0] = self.dt_first
        return h

    @property
    def times(self) -> np.ndarray:
        """Offsets of s_1..s_N from now, Σ_{i<k} h_i (N,) [s]."""
        return np.cumsum(self.steps)


class AxisQP:
    """One axis of the MPC as an OSQP problem in the inputs only (condensed form).

    The states are eliminated by the dynamics, S = Φ s_0 + G u with S = [s_1..s_N] (3N,),
    so the QP is  min ½ uᵀ (Gᵀ W G) u + ((Φ s_0 − r)ᵀ W G) u  subject to the rows
    [I; D; G_v; G_a] u ∈ [l, u]: |u_k| ≤ u_max, input rate (D: u_0, u_k − u_{k−1}; u_prev
    enters the bounds), v_k and a_k (Φ s_0 enters the bounds). Only q, l and u change
    between periods. (The sparse form with the states as variables needs 3–10× more ADMM
    iterations when the bounds bind.)
    """

    def __init__(self, steps: np.ndarray, lag: float, q, s, v_max: float, a_max: float, u_max: float,
                 du_max: float, taylor: bool, settings: dict) -> None:
        import osqp  # lazily: only the MPC baseline needs it

        n = steps.shape[0]
        self.n = n
        self.u_max = u_max
        A = np.zeros((n, 3, 3))
        A[:, 0, 0] = A[:, 1, 1] = 1.0
        A[:, 0, 1] = A[:, 1, 2] = steps
        if taylor:
            A[:, 0, 2] = 0.5 * steps * steps
        A[:, 2, 2] = lag
        b = np.array([0.0, 0.0, 1.0 - lag])
        self.A = A
        # Φ (N, 3, 3), G (N, 3, N): s_{k+1} = Φ_k s_0 + G_k u (setup only)
        phi = np.empty((n, 3, 3))
        g = np.zeros((n, 3, n))
        m, gk = np.eye(3), np.zeros((3, n))
        for k in range(n):
            m, gk = A[k] @ m, A[k] @ gk
            gk[:, k] += b
            phi[k], g[k] = m, gk
        self.phi = phi.reshape(3 * n, 3)
        self.G = g.reshape(3 * n, n)
        w = np.tile(np.asarray(q, dtype=np.float64), n)
        w[-3:] = s
        self.wG = w[:, None] * self.G  # W G
        H = self.G.T @ self.wG
        D = np.eye(n) - np.eye(n, k=-1)
        C = np.vstack([np.eye(n), D, self.G[1::3], self.G[2::3]])
        du = du_max * steps
        self._lo = np.concatenate([np.full(n, -u_max), -du, np.full(n, -v_max), np.full(n, -a_max)])
        self._hi = -self._lo
        self.l, self.u = self._lo.copy(), self._hi.copy()
        self._du0 = du[0]
        self._rate0 = n  # row of u_0 − u_prev
        self._state = slice(2 * n, 4 * n)  # rows of v_k, a_k
        self.solver = osqp.OSQP()
        self.solver.setup(sp.triu(sp.csc_matrix(H), format="csc"), np.zeros(n), sp.csc_matrix(C),
                          self.l, self.u, **settings)
        self.z = np.zeros(n)
        self._base = np.zeros(3 * n)
        self._u0_bounds = (-u_max, u_max)
        self.status = 0
        self.relaxed = False

    def solve(self, s0: np.ndarray, ref: np.ndarray, u_prev: float) -> bool:
        """Solve for initial state s0 (3,), reference r_1..r_N (N, 3) and previous input.

        Returns True when OSQP solved, possibly inaccurately or at its iteration limit (then
        its last iterate is used, as MRS uses CVXGEN's after max_iterations), and possibly only
        without the state bounds (`relaxed`); the solution is in `z` (`inputs`, `states`,
        `first_input`). False leaves `z` as it was.
        """
        base = self.phi @ s0
        q = self.wG.T @ (base - ref.ravel())
        up = min(max(u_prev, -self.u_max), self.u_max)
        self._u0_bounds = (max(-self.u_max, up - self._du0), min(self.u_max, up + self._du0))
        l, u = self.l, self.u
        l[:] = self._lo
        u[:] = self._hi
        l[self._rate0] += up
        u[self._rate0] += up
        sv = np.concatenate([base[1::3], base[2::3]])
        l[self._state] -= sv
        u[self._state] -= sv
        self._base = base
        self.relaxed = False
        self.solver.update(q=q, l=l, u=u)
        if self._run():
            return True
        self.relaxed = True  # the state bounds cannot hold from s_0: retry without them (always feasible)
        l[self._state] = -np.inf
        u[self._state] = np.inf
        self.solver.update(l=l, u=u)
        return self._run()

    def _run(self) -> bool:
        res = self.solver.solve(raise_error=False)
        self.status = int(res.info.status_val)
        if self.status == _SIGINT:  # the Ctrl-C was the user's, not the solver's: pass it on
            raise KeyboardInterrupt
        if self.status in _ACCEPTED and res.x is not None and np.all(np.isfinite(res.x)):
            self.z = np.array(res.x, dtype=np.float64)
            return True
        return False

    def reset(self) -> None:
        """Forget the warm start."""
        self.z = np.zeros(self.n)
        self.solver.warm_start(x=self.z, y=np.zeros(self.l.shape[0]))

    @property
    def first_input(self) -> float:
        """u_0 of the last solution, clipped to its bound and rate bound (exact even if ADMM was not)."""
        return float(np.clip(self.z[0], *self._u0_bounds))

    @property
    def inputs(self) -> np.ndarray:
        """u_0..u_{N−1} (N,) of the last solution [m/s² for λ = 0]."""
        return self.z.copy()

    @property
    def states(self) -> np.ndarray:
        """s_1..s_N (N, 3) = [p, v, a] of the last solution (Φ s_0 + G u)."""
        return (self._base + self.G @ self.z).reshape(self.n, 3)


class MPCController:
    """The MRS linear MPC controller (module docstring), same interface as the other controllers.

    After each `step`: `last_inputs` (3, N) and `last_states` (3, N, 3) per axis x, y, z,
    `last_status` (3,) OSQP status values, `last_relaxed` (3,) bool, `fallbacks` (count of
    periods that used the SE(3) fallback; their commands have status "fallback").

    Hostile input (docs/decisions.md, "Hostile input"): without `safe_mode` a state that is not
    13 finite numbers with a unit quaternion, a non-finite t, or a reference that gives NaN/inf
    over the horizon is a ValueError naming it. With `safe_mode` the command's `status` says
    what flew: "invalid_state" (hover thrust, zero rates), "repaired" (a non-unit nonzero
    quaternion normalised, then flown as usual), "invalid_reference" (`SE3Controller.hold`:
    the PD position loop to where the reference was lost; the QPs start again from the
    reference when it is finite again), "fallback" (a QP unsolved: the SE(3) position loop).
    """

    name = "mpc"

    def __init__(self, vehicle: VehicleParams | None = None, params: MPCParams | None = None,
                 safe_mode: bool = False) -> None:
        self.vehicle = vehicle or VehicleParams.paper_sim()
        self.params = params or MPCParams()
        if not isinstance(self.params, MPCParams):
            raise ValueError(f"params = {self.params!r}: must be an MPCParams")
        self.safe_mode = safe_mode
        p = self.params
        steps = p.steps
        settings = dict(verbose=False, eps_abs=p.eps_abs, eps_rel=p.eps_rel, rho=p.rho, max_iter=p.max_iter,
                        polishing=False, warm_starting=True, adaptive_rho_interval=25)
        taylor = p.position_model == "taylor"
        xy = dict(lag=p.lag_xy, q=p.q_xy, s=p.s_xy, v_max=p.v_max_xy, a_max=math.inf, u_max=p.a_max_xy,
                  du_max=p.j_max_xy)
        z = dict(lag=p.lag_z, q=p.q_z, s=p.s_z, v_max=p.v_max_z, a_max=p.a_max_z, u_max=p.u_max_z,
                 du_max=math.inf)
        self.axes = tuple(AxisQP(steps, taylor=taylor, settings=settings, **kw) for kw in (xy, xy, z))
        self._offsets = np.concatenate([[0.0], p.times])
        self._v_lim = np.array([p.v_max_xy, p.v_max_xy, p.v_max_z])
        self._a_lim = np.array([p.a_max_xy, p.a_max_xy, p.a_max_z])
        self._kq = np.array([p.kq_xy, p.kq_xy, p.kq_z])
        self._max_tilt = p.max_tilt
        self._fallback = SE3Controller(self.vehicle)
        self.fallbacks = 0
        self.reset()

    def reset(self, state: np.ndarray | None = None, t: float = 0.0) -> None:
        """Forget the previous inputs, velocity and warm starts; the first step starts from the reference."""
        for ax in self.axes:
            ax.reset()
        self._fallback.reset()
        self._u_prev: np.ndarray | None = None
        self._v_prev: np.ndarray | None = None
        self._t_prev = 0.0
        n = self.params.horizon
        self.last_inputs = np.zeros((3, n))
        self.last_states = np.zeros((3, n, 3))
        self.last_status = np.zeros(3, dtype=np.int64)
        self.last_relaxed = np.zeros(3, dtype=bool)

    def step(self, t: float, state: np.ndarray, trajectory) -> Command:
        """One control period at time t [s]: three QPs, then the SE(3) attitude law (hostile
        input and the command's status: the class docstring)."""
        t = check_time(t, self.safe_mode)
        x, status = screen_state(state, self.safe_mode)
        if t is None or x is None:
            return hover_command(self.vehicle, INVALID_STATE)
        veh = self.vehicle
        ref = sample_reference(trajectory, t + self._offsets, _REFERENCE_COLUMNS, self.safe_mode, mass=veh.mass,
                               gravity=veh.gravity)
        if ref is None:  # the QPs start again from the reference when it is back (as after a reset)
            for ax in self.axes:
                ax.reset()
            self._u_prev = None
            return self._fallback.hold(x)
        self._fallback._hold = None  # the reference is back: the next loss holds where that happens
        s0 = self._initial_state(x, t, ref)
        u_prev = ref.a[0] if self._u_prev is None else self._u_prev
        r = np.stack([ref.p[1:], ref.v[1:], ref.a[1:]], axis=2)  # (N, 3 axes, [p, v, a])
        if self.params.first_knot_position_only:
            r[0, :, 1:] = 0.0
        u0 = np.empty(3)
        ok = True
        for i, ax in enumerate(self.axes):
            solved = ax.solve(s0[i], r[:, i, :], float(u_prev[i]))
            self.last_status[i] = ax.status
            self.last_relaxed[i] = ax.relaxed
            ok = ok and solved
            u0[i] = ax.first_input
            self.last_inputs[i] = ax.inputs
            self.last_states[i] = ax.states
        if ok and np.all(np.isfinite(u0)):
            acc = u0
            self._u_prev = u0.copy()
        else:  # safe fallback: the SE(3) position loop on this reference
            self.fallbacks += 1
            status = worse(status, FALLBACK)
            acc = self._fallback.desired_acceleration(x, ref)
            self._u_prev = np.clip(acc, -self._a_lim, self._a_lim)
            for ax in self.axes:
                ax.reset()
        force = veh.mass * (acc + veh.gravity * _E_Z)
        cmd = attitude_command(veh, x, force, float(ref.yaw[0]), float(ref.yaw_rate[0]), ref.j[0],
                               self._kq, self._max_tilt)
        return cmd.with_status(worse(cmd.status, status))

    def _initial_state(self, x: np.ndarray, t: float, ref) -> np.ndarray:
        """s_0 per axis (3 axes, [p, v, â]); MRS's rule: v or â beyond margin × limit → reference's.

        â is the measured acceleration over the last period, (v − v_prev)/(t − t_prev) (MRS:
        the estimator's acceleration); at the first step, or after a gap of more than 0.1 s,
        the reference's acceleration.
        """
        m = self.params.initial_margin
        vel = x[7:10].copy()
        dt = t - self._t_prev if self._v_prev is not None else 0.0
        if 0.0 < dt <= 0.1:
            acc = (vel - self._v_prev) / dt
        else:
            acc = ref.a[0].copy()
        self._v_prev, self._t_prev = vel.copy(), t
        bad_v = np.abs(vel) >= m * self._v_lim
        vel[bad_v] = ref.v[0][bad_v]
        bad_a = np.abs(acc) >= m * self._a_lim
        acc[bad_a] = ref.a[0][bad_a]
        return np.column_stack([x[0:3], vel, acc])
