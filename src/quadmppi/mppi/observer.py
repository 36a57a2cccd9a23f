"""Disturbance estimation and delay compensation: the state the MPPI planner starts from.

**What the model gets wrong.** The rollout model (`model.dynamics.derivative`) has slots for
what a real vehicle adds: an external force f_ext (world), an external torque τ_ext (body),
a thrust scale η (the collective force is η f) and its drag coefficients. The observer
estimates them from the state estimates and the commands actually applied, so that the
rollouts predict the vehicle that flies, not the one on paper.

*Translation* — an extended Kalman filter on s = [v (3), d (3), η, κ]:

    v_{k+1} = v_k + h (η φ_k + d_k − κ v_k − D(v_k)/m − g e_z),     φ_k = F_k R_k e_z / m
    d, η, κ: random walks;         measured: v̂ = v + noise

with F_k the collective thrust in effect (the command sent `command_delay` earlier, through
a first-order lag `thrust_lag` for the rotors' spin-up), R_k e_z the mean body z axis over the
period and D the model's drag. d = f_ext/m is an external acceleration (wind, a tether, what the model's drag
misses at zero speed), η a thrust scale (a heavier vehicle, weak rotors, a sagging battery:
η = (m_model/m_true) × (thrust produced / commanded)), κ a drag the model lacks (1/s, so that
a linear-drag error does not look like a force that changes with every speed change). At a
hover, η and d_z are not separately observable (both move the same acceleration); the filter
splits them by its priors until the vehicle manoeuvres.

*Rotation* — per body axis, a Kalman filter on [ω, δ]:

    ω_{k+1} = ω_c + δ + (ω_k − ω_c − δ) e^{−h/τ_r},      δ: random walk,   measured ω̂

the rate loop as a first-order lag τ_r towards the commanded rate ω_c plus an offset δ: a
torque the rate loop cannot cancel (a weak rotor) leaves the rates δ off what was commanded.
The rollout model (eqs. 8–15) makes the commanded rate happen within one prediction step dt,
so τ_ext = J δ/dt in eq. 6 turns it by δ more than commanded, as the vehicle does: the
model's torque error, not a physical torque. δ learns only near the setpoint (`rate_gate`).

**Delay compensation.** The estimate that arrives at t describes the vehicle at t − L
(`estimate_delay`), and the command computed at t acts from t + d (`command_delay`). The
commands sent in [t − L − d, t) are already on their way: `predict_forward` flies the
rollout model (the same `feasible_input` and `rk4_step` as the rollouts, with the estimated
wrench) through them from x̂, and MPPI plans from the predicted x(t + d) on the reference
from t + d on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .._numba_cache import python_of
from ..model.dynamics import P_DRAG, P_ETA, P_FEXT, P_TEXT, feasible_input, rk4_step
from ..validation import Params, finite


@dataclass(frozen=True)
class ObserverParams(Params):
    """Tuning of the disturbance observer (module docstring): the filters' noise models and limits."""

    velocity_noise: float = 0.05  # m/s, std of the velocity estimate's noise that the filter assumes
    accel_noise: float = 0.5  # m/s², std of the unmodelled acceleration per control period
    force_walk: float = 1.0  # m/s² per √s, how fast the external acceleration d may change
    thrust_scale_walk: float = 0.05  # 1/√s, how fast η may change
    drag_walk: float = 0.02  # 1/s per √s, how fast κ may change (0: no drag estimate)
    thrust_lag: float = 0.03  # s, first-order lag from the commanded to the produced thrust (rotor spin-up)
    rate_noise: float = 0.05  # rad/s, std of the body-rate estimate's noise
    rate_time_constant: float = 0.03  # s, the rate loop's response as a first-order lag (PX4 tune: 90 % in ~65 ms)
    rate_process_noise: float = 0.05  # rad/s, std of the unmodelled rate change per control period
    rate_offset_walk: float = 0.1  # rad/s per √s, how fast the rate offset δ may change (0: no torque estimate)
    max_accel: float = 10.0  # m/s², |d| limit per axis
    thrust_scale_range: tuple[float, float] = (0.5, 1.5)  # limits of η
    max_drag: float = 2.0  # 1/s, |κ| limit
    max_rate_offset: float = 2.0  # rad/s, |δ| limit per axis
    rate_gate: float = 0.5  # rad/s, δ learns only while |ω_c + δ − ω| is below this (not in saturated transients)

    def __post_init__(self) -> None:
        for name, unit in (("velocity_noise", "m/s"), ("rate_noise", "rad/s")):
            object.__setattr__(self, name, finite(name, getattr(self, name), lo=0.0, strict=True, unit=unit))
        for name in ("accel_noise", "force_walk", "thrust_scale_walk", "drag_walk", "thrust_lag",
                     "rate_process_noise", "rate_offset_walk"):
            object.__setattr__(self, name, finite(name, getattr(self, name), lo=0.0))
        for name in ("max_accel", "max_drag", "max_rate_offset", "rate_time_constant", "rate_gate"):
            object.__setattr__(self, name, finite(name, getattr(self, name), lo=0.0, strict=True))
        lo, hi = (tuple(self.thrust_scale_range) + (None, None))[:2] if isinstance(
            self.thrust_scale_range, (tuple, list)) else (None, None)
        if not (isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and 0.0 < lo <= 1.0 <= hi < 10.0
                and len(self.thrust_scale_range) == 2):
            raise ValueError(f"thrust_scale_range = {self.thrust_scale_range!r}: must be (lo, hi) with 0 < lo <= 1 <= hi < 10")
        object.__setattr__(self, "thrust_scale_range", (float(lo), float(hi)))


@dataclass(frozen=True)
class DisturbanceEstimate:
    """What the observer believes the model gets wrong (a snapshot)."""

    accel: np.ndarray  # (3,) d [m/s²], world: f_ext = m d
    thrust_scale: float  # η
    drag: float  # κ [1/s]: the extra drag force is −m κ v
    rate_offset: np.ndarray  # (3,) δ [rad/s], body: the rate the vehicle turns at beyond the commanded one

    def force(self, mass: float, velocity) -> np.ndarray:
        """The extra force the model adds at `velocity` [m/s], world [N]: m (d − κ v)."""
        return mass * (self.accel - self.drag * np.asarray(velocity, dtype=np.float64))


# ------------------------------------------------------------------ the filters (pure functions)


@njit(cache=True)
def inverse3(S):
    """S⁻¹ of a 3×3 matrix by its adjugate (S symmetric positive definite here); a singular S
    gives inf or NaN entries, which the observer's finiteness check then catches."""
    c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
    c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
    c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
    det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
    r = 1.0 / det if det != 0.0 else math.inf
    out = np.empty((3, 3))
    out[0, 0], out[1, 0], out[2, 0] = c00 * r, c01 * r, c02 * r
    out[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) * r
    out[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) * r
    out[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) * r
    out[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) * r
    out[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) * r
    out[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) * r
    return out


@njit(cache=True)
def rows_replaced(F, A):
    """F̄ A for the 8×8 F̄ that is the identity but for its rows 0–2, F (3, 8): A with those rows
    replaced by F A."""
    out = A.copy()
    for i in range(3):
        for j in range(8):
            a = 0.0
            for m in range(8):
                a += F[i, m] * A[m, j]
            out[i, j] = a
    return out


@njit(cache=True)
def translation_filter_step(s, cov, phi, drag_accel, v_meas, h, gravity, q, r, lim):
    """One predict (over h) + update (with v_meas) of the translation EKF, in place.

    s (8,) = [v, d, η, κ]; cov (8, 8); phi (3,) = F R e_z / m [m/s²]; drag_accel (3,) the
    model's own drag D(v)/m at the current estimate; q = (accel_noise, force_walk,
    thrust_scale_walk, drag_walk); r = velocity noise std; lim = (max |d|, η_lo, η_hi, max |κ|).
    """
    v0, v1, v2 = s[0], s[1], s[2]
    eta, kap = s[6], s[7]
    # predict: v⁺ = v + h (η φ + d − κ v − D/m − g e_z)
    s[0] = v0 + h * (eta * phi[0] + s[3] - kap * v0 - drag_accel[0])
    s[1] = v1 + h * (eta * phi[1] + s[4] - kap * v1 - drag_accel[1])
    s[2] = v2 + h * (eta * phi[2] + s[5] - kap * v2 - drag_accel[2] - gravity)
    # P = F cov Fᵀ + Q, F = I but for its rows 0–2: ∂v⁺/∂(v, d, η, κ) (plain loops: an 8×8
    # product through BLAS and a 3×3 inverse through LAPACK cost more in calls than in flops)
    F = np.zeros((3, 8))
    for i in range(3):
        F[i, i] = 1.0 - h * kap
        F[i, 3 + i] = h
        F[i, 6] = h * phi[i]
        F[i, 7] = -h * (v0, v1, v2)[i]
    # cov is symmetric (kept so below), so F cov Fᵀ = F (F cov)ᵀ: one product, twice
    P = rows_replaced(F, rows_replaced(F, cov).T)
    qa = (q[0] * h) ** 2
    for i in range(3):
        P[i, i] += qa
        P[3 + i, 3 + i] += q[1] * q[1] * h
    P[6, 6] += q[2] * q[2] * h
    P[7, 7] += q[3] * q[3] * h
    # update with v̂: H = [I 0], S = P[0:3, 0:3] + r² I, K = P[:, 0:3] S⁻¹
    S = P[0:3, 0:3].copy()
    for i in range(3):
        S[i, i] += r * r
    Si = inverse3(S)
    K = np.empty((8, 3))
    for i in range(8):
        for j in range(3):
            K[i, j] = P[i, 0] * Si[0, j] + P[i, 1] * Si[1, j] + P[i, 2] * Si[2, j]
    y0, y1, y2 = v_meas[0] - s[0], v_meas[1] - s[1], v_meas[2] - s[2]
    for i in range(8):
        s[i] += K[i, 0] * y0 + K[i, 1] * y1 + K[i, 2] * y2
    for i in range(8):  # cov = sym(P − K P[0:3, :])
        for j in range(i, 8):
            a = P[i, j] - (K[i, 0] * P[0, j] + K[i, 1] * P[1, j] + K[i, 2] * P[2, j])
            b = P[j, i] - (K[j, 0] * P[0, i] + K[j, 1] * P[1, i] + K[j, 2] * P[2, i])
            cov[i, j] = cov[j, i] = 0.5 * (a + b)
    for i in range(3, 6):
        s[i] = min(max(s[i], -lim[0]), lim[0])
    s[6] = min(max(s[6], lim[1]), lim[2])
    s[7] = min(max(s[7], -lim[3]), lim[3])


@njit(cache=True)
def rotation_filter_step(s, cov, w_cmd, w_meas, h, tau, q, r, lim, gate):
    """One predict (over h) + update (with w_meas) of the three per-axis [ω, δ] filters, in place.

    ω⁺ = ω_c + δ + (ω − ω_c − δ) e^{−h/τ}: the rate loop as a first-order lag of time constant τ
    towards the commanded rate ω_c plus an offset δ (a random walk). s (2, 3) = rows ω, δ;
    cov (3, 2, 2); w_cmd (3,) the mean commanded rates over h; q = (process noise on ω per
    step [rad/s], random walk of δ [rad/s/√s]); r = rate noise std; lim = max |δ|. δ learns only
    while the measured rate is within `gate` [rad/s] of the commanded one: a first-order lag
    describes the rate loop near its setpoint, not in a saturated transient, and an offset
    learnt there would be the transient's.
    """
    a = 1.0 - math.exp(-h / tau)
    for i in range(3):
        w, d = s[0, i], s[1, i]
        s[0, i] = w + a * (w_cmd[i] + d - w)
        f00, f01 = 1.0 - a, a
        p00, p01, p11 = cov[i, 0, 0], cov[i, 0, 1], cov[i, 1, 1]
        n00 = f00 * f00 * p00 + 2.0 * f00 * f01 * p01 + f01 * f01 * p11 + q[0] * q[0]
        n01 = f00 * p01 + f01 * p11
        n11 = p11 + q[1] * q[1] * h
        sv = n00 + r * r
        k0, k1 = n00 / sv, n01 / sv
        e = w_meas[i] - s[0, i]
        if abs(w_cmd[i] + d - w_meas[i]) > gate:
            k1 = 0.0
        s[0, i] += k0 * e
        s[1, i] = min(max(s[1, i] + k1 * e, -lim), lim)
        cov[i, 0, 0] = (1.0 - k0) * n00
        cov[i, 0, 1] = (1.0 - k0) * n01
        cov[i, 1, 1] = n11 - k1 * n01


@njit(cache=True)
def predict_forward(P, x0, commands, durations, dt):
    """The rollout model flown from x0 through `commands` (m, 4), each held for `durations[i]` s.

    Each segment makes the command feasible from the present rates over the prediction step
    dt (eqs. 8–15, as every rollout step does) and advances one RK4 step of eq. 6 (with the
    estimated wrench in P) over the segment. Returns the predicted state (13,).
    """
    x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6], x0[7], x0[8], x0[9], x0[10], x0[11], x0[12])
    for i in range(commands.shape[0]):
        d = durations[i]
        if d <= 0.0:
            continue
        u = commands[i]
        fe = feasible_input(P, x[10], x[11], x[12], u[0], u[1], u[2], u[3], dt)
        x = rk4_step(P, x, fe[0], fe[1], fe[2], fe[3], d)
    out = np.empty(13)
    for i in range(13):
        out[i] = x[i]
    return out


# ------------------------------------------------------------------ the stage


@njit(cache=True)
def command_segments(times, commands, n, initial, a, b, delay, out_u, out_d):
    """The commands in effect over [a, b) when each acts `delay` s after it was sent.

    times (cap,), commands (cap, 4): a ring holding the last min(n, cap) commands sent (entry
    i % cap is the i-th); before the first command `initial` acts (a ring that has forgotten
    older commands lets its oldest one stand for them). Writes the segments, in time order,
    into out_u (m, 4) and out_d (m,) [s]; returns m.
    """
    eps = 1e-9
    cap = times.shape[0]
    kept = min(n, cap)
    stop = kept  # back index of the command in effect at a (kept: none kept started by a)
    for back in range(kept):
        if times[(n - 1 - back) % cap] + delay <= a + eps:
            stop = back
            break
    if stop < kept:
        current = (n - 1 - stop) % cap
    elif n > cap:
        current = (n - kept) % cap
    else:
        current = -1
    for j in range(4):
        out_u[0, j] = initial[j] if current < 0 else commands[current, j]
    m = 1
    seg = a
    for back in range(stop - 1, -1, -1):  # the later commands, oldest first
        i = (n - 1 - back) % cap
        start = times[i] + delay
        if start <= a + eps or start >= b - eps or m >= out_u.shape[0]:
            continue
        out_d[m - 1] = start - seg
        for j in range(4):
            out_u[m, j] = commands[i, j]
        seg = start
        m += 1
    out_d[m - 1] = b - seg
    return m


@njit(cache=True)
def predict_through(times, commands, n, initial, a, b, delay, out_u, out_d, P, x0, dt, out):
    """`predict_forward` from x0 (at a) through the commands in effect over [a, b)
    (`command_segments`) into out (13,), in one call; returns whether out is finite."""
    m = command_segments(times, commands, n, initial, a, b, delay, out_u, out_d)
    y = predict_forward(P, x0, out_u[:m], out_d[:m], dt)
    ok = True
    for i in range(13):
        out[i] = y[i]
        ok = ok and math.isfinite(y[i])
    return ok


class CommandHistory:
    """The last commands sent, with their times, to ask which command acts when.

    A command sent at t acts from t + delay until the next one acts; before the first one,
    the `initial` command acts (what the vehicle held when the controller started).
    """

    def __init__(self, initial: np.ndarray, capacity: int = 64) -> None:
        self._buf = np.zeros(history_floats(capacity))  # every array below, for the compiled update (`history_views`)
        self._t, self._u, self._initial, self._out_u, self._out_d = python_of(history_views)(self._buf)
        self.reset(initial)

    def reset(self, initial: np.ndarray) -> None:
        self._initial[:] = np.asarray(initial, dtype=np.float64).reshape(4)  # (in place: a view of the buffer)
        self._t[:] = -np.inf
        self._n = 0

    def push(self, t: float, u: np.ndarray) -> None:
        self._slot(t)[:] = u

    def push_command(self, t: float, cmd) -> None:
        """`push(t, cmd.as_array())` without building the array (once per control period)."""
        u = self._slot(t)
        u[0] = cmd.thrust
        u[1:] = cmd.body_rates

    def _slot(self, t: float) -> np.ndarray:
        """The ring's next row, taken for a command sent at t (its 4 entries to fill)."""
        i = self._n % self._t.shape[0]
        self._t[i] = t
        self._n += 1
        return self._u[i]

    def segments(self, a: float, b: float, delay: float) -> tuple[np.ndarray, np.ndarray]:
        """The commands in effect over [a, b): (commands (m, 4), durations (m,)), in time order
        (views of work arrays, valid until the next call)."""
        m = command_segments(self._t, self._u, self._n, self._initial, float(a), float(b), float(delay),
                             self._out_u, self._out_d)
        return self._out_u[:m], self._out_d[:m]

    def predict(self, P: np.ndarray, x0: np.ndarray, a: float, b: float, delay: float, dt: float,
                out: np.ndarray) -> bool:
        """`predict_forward(P, x0, *segments(a, b, delay), dt)` into out (13,), in one compiled
        call (`predict_through`); whether out is finite."""
        return predict_through(self._t, self._u, self._n, self._initial, a, b, delay, self._out_u, self._out_d,
                               P, x0, dt, out)


@njit(cache=True)
def observer_step(s, cov, r, rcov, lag, ez, cmds, durs, x, h, tau_r, mass, k1, k2, gravity, tau, qt, rv, limt, qr,
                  rr, limr, gate):
    """One update of both filters over [t − h, t) with the commands in effect `cmds`/`durs`
    and the estimate x at t (module docstring). lag (1,): the produced thrust (first-order
    lag `tau` behind the commands); ez (3,): the body z axis at t − h. Both advanced in place
    like the filter states. The thrust acts along the mean of the body z axes at t − h and t:
    the attitude turns by up to ω h ≈ 0.08 rad in a period of an agile flight, and the axis at
    one end alone would show a thrust of 20 N as a sideways force of 0.8 N."""
    fl = lag[0]
    f_mean = 0.0
    w0 = w1 = w2 = 0.0
    for i in range(cmds.shape[0]):
        d = durs[i]
        u = cmds[i]
        if tau > 0.0:
            e = math.exp(-d / tau)
            f_mean += u[0] * d + (fl - u[0]) * tau * (1.0 - e)
            fl = u[0] + (fl - u[0]) * e
        else:
            f_mean += u[0] * d
            fl = u[0]
        w0 += u[1] * d
        w1 += u[2] * d
        w2 += u[3] * d
    lag[0] = fl
    f_mean /= h
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    e0 = 2.0 * (qx * qz + qw * qy)
    e1 = 2.0 * (qy * qz - qw * qx)
    e2 = 1.0 - 2.0 * (qx * qx + qy * qy)
    c = 0.5 * f_mean / mass
    phi = np.array([c * (e0 + ez[0]), c * (e1 + ez[1]), c * (e2 + ez[2])])
    ez[0], ez[1], ez[2] = e0, e1, e2
    kd = (k1 + k2 * math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])) / mass
    drag = np.array([kd * s[0], kd * s[1], kd * s[2]])
    translation_filter_step(s, cov, phi, drag, x[7:10], h, gravity, qt, rv, limt)
    rotation_filter_step(r, rcov, np.array([w0 / h, w1 / h, w2 / h]), x[10:13], h, tau_r, qr, rr, limr, gate)


def history_floats(capacity: int) -> int:
    """The size of `history_views`' buffer for a ring of `capacity` commands."""
    return 10 * capacity + 9


@njit(cache=True, inline="always")
def history_views(buf):
    """`CommandHistory`'s arrays, views of its one float64 buffer of 10 c + 9 floats (c: the
    capacity): the send times (c,), the commands (c, 4), the initial command (4,), and the work
    arrays of `command_segments` (c + 1, 4) and (c + 1,). (One buffer is one argument of a
    compiled call: each array argument costs ~0.15 µs to pass, more than the update computes.)"""
    c = (buf.shape[0] - 9) // 10
    return (buf[0:c], buf[c:5 * c].reshape((c, 4)), buf[5 * c:5 * c + 4], buf[5 * c + 4:9 * c + 8].reshape((c + 1, 4)),
            buf[9 * c + 8:10 * c + 9])


OBSERVER_FLOATS = 118  # `observer_views`' buffer


@njit(cache=True, inline="always")
def observer_views(buf):
    """`DisturbanceObserver`'s arrays, views of its one float64 buffer (OBSERVER_FLOATS): the
    translation filter's state (8,) and covariance (8, 8), the rate filter's state (2, 3) and
    covariances (3, 2, 2), the produced thrust (1,), the last body z axis (3,), the scalar
    parameters k (11,: K_*), and q_t (4,), lim_t (4,), q_r (2,), the inertia (3,)."""
    return (buf[0:8], buf[8:72].reshape((8, 8)), buf[72:78].reshape((2, 3)), buf[78:90].reshape((3, 2, 2)),
            buf[90:91], buf[91:94], buf[94:105], buf[105:109], buf[109:113], buf[113:115], buf[115:118])


@njit(cache=True)
def observer_update(a, b, n, x, obs, hist, delay, P):
    """`DisturbanceObserver.advance` in one compiled call: the commands in effect over [a, b)
    (`command_segments`), `observer_step` with them and the estimate x at b, then
    `write_estimates` into P (its result). obs, hist: the observer's and the history's buffers
    (`observer_views`, `history_views`); n: the history's count of commands sent."""
    s, cov, r, rcov, lag, ez, k, qt, limt, qr, inertia = observer_views(obs)
    times, commands, initial, out_u, out_d = history_views(hist)
    m = command_segments(times, commands, n, initial, a, b, delay, out_u, out_d)
    observer_step(s, cov, r, rcov, lag, ez, out_u[:m], out_d[:m], x, b - a, k[K_TAU_R], k[K_MASS], k[K_DRAG1],
                  k[K_DRAG2], k[K_GRAVITY], k[K_LAG], qt, k[K_VNOISE], limt, qr, k[K_RNOISE], k[K_MAX_OFFSET],
                  k[K_GATE])
    return write_estimates(P, s, r, inertia, k[K_MASS], k[K_DRAG1], k[K_DT])


# the scalar parameters of `observer_update`, packed in one array (one argument, not eleven)
K_TAU_R, K_MASS, K_DRAG1, K_DRAG2, K_GRAVITY, K_LAG, K_VNOISE, K_RNOISE, K_MAX_OFFSET, K_GATE, K_DT = range(11)
# `DisturbanceObserver.advance`'s results: the estimates left P not finite; P is finite (and a
# prediction asked for is not); P and the prediction are finite
ADVANCE_FAILED, ADVANCED, PREDICTED = 0, 1, 2


@njit(cache=True)
def observer_predict(a, b, n, x, obs, hist, delay, P, b2, out):
    """`observer_update` over [a, b), then, where it leaves P finite, the estimate x predicted
    from b to b2 through the commands in effect (`predict_through`, the model's prediction step
    k[K_DT]) into out: ADVANCE_FAILED, ADVANCED (out not finite) or PREDICTED."""
    if not observer_update(a, b, n, x, obs, hist, delay, P):
        return ADVANCE_FAILED
    times, commands, initial, out_u, out_d = history_views(hist)
    k = observer_views(obs)[6]  # the scalar parameters (K_*)
    return PREDICTED if predict_through(times, commands, n, initial, b, b2, delay, out_u, out_d, P, x, k[K_DT],
                                        out) else ADVANCED


@njit(cache=True)
def write_estimates(P, s, r, inertia, mass, drag_linear, dt):
    """The filters' estimates into the rollout model's packed vector P: the force m d, the
    thrust scale η, the drag (never below 0) and the torque J δ/dt (`DisturbanceObserver.write`).
    Returns whether every entry of P is finite."""
    for i in range(3):
        P[P_FEXT + i] = mass * s[3 + i]
    P[P_ETA] = s[6]
    d = drag_linear + mass * s[7]
    P[P_DRAG] = d if d > 0.0 else 0.0  # as Python's max(0.0, d), NaN included
    # eq. 6 with τ_ext = J δ/dt turns δ more than commanded over one prediction step dt, as
    # the offset δ does on the vehicle (eqs. 8–15 reach the commanded rate within dt)
    for i in range(3):
        P[P_TEXT + i] = inertia[i] * r[1, i] / dt
    for i in range(P.shape[0]):
        if not math.isfinite(P[i]):
            return False
    return True


class DisturbanceObserver:
    """The two filters of the module docstring, fed with estimates and the commands that acted.

        obs = DisturbanceObserver(vehicle, params, dt, command_delay)
        obs.reset(x, t_est)                  # at the controller's reset
        obs.update(t_est, x, history)        # each period: x describes the vehicle at t_est
        obs.write(P)                         # the estimates into the rollout model's packed vector
        obs.estimate                         # DisturbanceEstimate
    """

    def __init__(self, vehicle, params: ObserverParams, dt: float, command_delay: float = 0.0) -> None:
        self.vehicle = vehicle
        self.params = params
        self.dt = float(dt)  # the rollout model's prediction step (its rate dynamics)
        self.command_delay = float(command_delay)
        p = params
        # every array, views of one buffer (the compiled update's one argument: `observer_views`)
        self._buf = np.zeros(OBSERVER_FLOATS)
        (self._s, self._cov, self._r, self._rcov, self._lag, self._ez, self._k, self._q_t, self._lim_t, self._q_r,
         self._inertia) = python_of(observer_views)(self._buf)
        self._q_t[:] = (p.accel_noise, p.force_walk, p.thrust_scale_walk, p.drag_walk)
        self._q_r[:] = (p.rate_process_noise, p.rate_offset_walk)
        self._lim_t[:] = (p.max_accel, p.thrust_scale_range[0], p.thrust_scale_range[1], p.max_drag)
        self._inertia[:] = np.asarray(vehicle.inertia, dtype=np.float64)
        self._k[:] = (p.rate_time_constant, vehicle.mass, vehicle.drag_linear, vehicle.drag_quadratic,
                      vehicle.gravity, p.thrust_lag, p.velocity_noise, p.rate_noise, p.max_rate_offset,
                      p.rate_gate, self.dt)  # (observer_update's K_* order)
        self._t: float | None = None
        self._lag[0] = vehicle.hover_thrust  # the produced thrust (after the rotors' lag)
        self._ez[:] = (0.0, 0.0, 1.0)  # the body z axis of the last estimate

    def reset(self, x: np.ndarray, t: float | None = None) -> None:
        """Neutral estimates (no wrench, η = 1, no extra drag); velocity and rates from x."""
        p, v = self.params, self.vehicle
        self._s[:] = 0.0
        self._s[0:3] = x[7:10]
        self._s[6] = 1.0
        # priors: |d| ~ 0.5 m/s², η ~ 1 ± 0.2, κ ~ ± 0.05 1/s (a drag error of ± 0.06 N s/m). At a
        # hover only η g + d_z is seen; the wider η prior puts a vertical surprise mostly into η,
        # which is what a heavier vehicle, weak rotors or a sagging battery are.
        self._cov[:, :] = np.diag([p.velocity_noise ** 2] * 3 + [0.25] * 3 + [0.04, 0.0025 if p.drag_walk > 0 else 0.0])
        self._r[:] = 0.0
        self._r[0] = x[10:13]
        for i in range(3):
            self._rcov[i] = np.diag([p.rate_noise ** 2, 0.04 if p.rate_offset_walk > 0 else 0.0])  # δ ~ ± 0.2 rad/s
        self._t = t
        self._lag[0] = v.hover_thrust
        q = x[3:7]
        self._ez[:] = (2.0 * (q[1] * q[3] + q[0] * q[2]), 2.0 * (q[2] * q[3] - q[0] * q[1]),
                       1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))

    def update(self, t: float, x: np.ndarray, history: CommandHistory) -> None:
        """Fold in the estimate x of the vehicle at time t, given the commands sent (`history`)."""
        if self._t is None:
            self.reset(x, t)
            return
        if not t > self._t:
            return
        p, veh = self.params, self.vehicle
        cmds, durs = history.segments(self._t, t, self.command_delay)
        observer_step(self._s, self._cov, self._r, self._rcov, self._lag, self._ez, cmds, durs, x, t - self._t,
                      p.rate_time_constant, veh.mass, veh.drag_linear, veh.drag_quadratic, veh.gravity, p.thrust_lag,
                      self._q_t, p.velocity_noise, self._lim_t, self._q_r, p.rate_noise, p.max_rate_offset,
                      p.rate_gate)
        self._t = t

    def advance(self, t: float, x: np.ndarray, history: CommandHistory, P: np.ndarray, t_end: float | None = None,
                out: np.ndarray | None = None) -> int:
        """`update(t, x, history)` then `write(P)`, and with t_end the delay compensation's
        prediction of x from t to t_end into out (13,) (`history.predict` with this observer's
        command delay and prediction step): ADVANCE_FAILED (P not finite: nothing predicted),
        ADVANCED or PREDICTED (out finite). The usual case is one compiled call
        (`observer_update` or `observer_predict`)."""
        h = history
        if self._t is None or not t > self._t:
            self.update(t, x, h)
            if not self.write(P):
                return ADVANCE_FAILED
            ok = t_end is not None and h.predict(P, x, t, t_end, self.command_delay, self.dt, out)
            return PREDICTED if ok else ADVANCED
        if t_end is None:
            done = ADVANCED if observer_update(self._t, t, h._n, x, self._buf, h._buf, self.command_delay, P) else (
                ADVANCE_FAILED)
        else:
            done = observer_predict(self._t, t, h._n, x, self._buf, h._buf, self.command_delay, P, t_end, out)
        self._t = t
        return done

    def write(self, P: np.ndarray) -> bool:
        """The estimates into the slots of the packed rollout-model vector P (in place); whether
        all of P is then finite."""
        return write_estimates(P, self._s, self._r, self._inertia, self.vehicle.mass, self.vehicle.drag_linear, self.dt)

    @property
    def estimate(self) -> DisturbanceEstimate:
        return DisturbanceEstimate(self._s[3:6].copy(), float(self._s[6]), float(self._s[7]), self._r[1].copy())
