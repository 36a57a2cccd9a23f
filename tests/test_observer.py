"""The disturbance observer and delay compensation (quadmppi.mppi.observer), and MPPI flying with them."""
from __future__ import annotations

import numpy as np
import pytest

import quadmppi as qm
from quadmppi.model.dynamics import P_DRAG, P_ETA, P_FEXT, P_TEXT, feasible_input, rk4_step
from quadmppi.mppi.observer import CommandHistory, DisturbanceObserver, ObserverParams, predict_forward
from quadmppi.sim import Plant, PlantParams, faults

VEH = qm.VehicleParams.paper_sim()
HOVER = np.array([VEH.hover_thrust, 0.0, 0.0, 0.0])


def level(p=(0.0, 0.0, 5.0)) -> np.ndarray:
    x = np.zeros(13)
    x[0:3] = p
    x[3] = 1.0
    return x


class Hold:
    """A stationary reference at p (hover)."""

    name = "hold"
    period = 2.0

    def __init__(self, p=(0.0, 0.0, 5.0)) -> None:
        self.p = np.asarray(p, float)

    def sample(self, times, mass=VEH.mass, gravity=VEH.gravity):
        t = np.atleast_1d(np.asarray(times, float))
        flat = (np.tile(self.p, (len(t), 1)), *(np.zeros((len(t), 3)) for _ in range(4)),
                np.zeros(len(t)), np.zeros(len(t)), np.zeros(len(t)))
        return qm.reference.ReferenceSample.from_flat(t, flat, mass, gravity)


# ------------------------------------------------------------------------ the filter's algebra


def test_translation_filter_step_is_the_ekf_in_matrix_form():
    """The filter's loops compute the EKF of its docstring: P = F cov Fᵀ + Q, S = H P Hᵀ + r² I,
    K = P Hᵀ S⁻¹, s += K (v̂ − s_v), cov = sym(P − K H P) with H = [I 0] (NumPy's matrix
    products and inverse as the reference), over random states and covariances."""
    from quadmppi.mppi.observer import inverse3, translation_filter_step

    rng = np.random.default_rng(7)
    q, r, h, g = np.array([0.5, 0.2, 0.05, 0.01]), 0.05, 0.01, 9.81
    lim = np.array([1e3, -1e3, 1e3, 1e3])  # wide: the clamps are not what is checked here
    for _ in range(20):
        s = rng.normal(size=8)
        A = rng.normal(size=(8, 8))
        cov = A @ A.T + 0.1 * np.eye(8)
        phi, drag, v = rng.normal(size=3), rng.normal(size=3) * 0.1, rng.normal(size=3)
        F = np.eye(8)
        F[0:3, 0:3] *= 1.0 - h * s[7]
        F[0:3, 3:6] = h * np.eye(3)
        F[0:3, 6] = h * phi
        F[0:3, 7] = -h * s[0:3]
        P = F @ cov @ F.T + np.diag([(q[0] * h) ** 2] * 3 + [q[1] ** 2 * h] * 3 + [q[2] ** 2 * h, q[3] ** 2 * h])
        sv = s[0:3] + h * (s[6] * phi + s[3:6] - s[7] * s[0:3] - drag - [0.0, 0.0, g])
        S = P[0:3, 0:3] + r * r * np.eye(3)
        np.testing.assert_allclose(inverse3(S), np.linalg.inv(S), rtol=1e-12, atol=1e-12)
        K = P[:, 0:3] @ np.linalg.inv(S)
        want = s.copy()
        want[0:3] = sv
        want = want + K @ (v - sv)
        Pn = P - K @ P[0:3, :]
        s2, cov2 = s.copy(), cov.copy()
        translation_filter_step(s2, cov2, phi, drag, v, h, g, q, r, lim)
        np.testing.assert_allclose(s2, want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cov2, 0.5 * (Pn + Pn.T), rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(cov2, cov2.T)


# ------------------------------------------------------------------------ command history


def test_command_history_segments():
    h = CommandHistory(HOVER)
    u = [HOVER + i for i in range(1, 5)]
    for i, ui in enumerate(u):
        h.push(0.01 * i, ui)  # sent at 0, 0.01, 0.02, 0.03
    # with a 0.015 s delay they act from 0.015, 0.025, 0.035, 0.045
    cmds, durs = h.segments(0.0, 0.04, 0.015)
    np.testing.assert_array_equal(cmds, [HOVER, u[0], u[1], u[2]])
    np.testing.assert_allclose(durs, [0.015, 0.01, 0.01, 0.005])
    cmds, durs = h.segments(0.03, 0.05, 0.015)
    np.testing.assert_array_equal(cmds, [u[1], u[2], u[3]])
    np.testing.assert_allclose(durs, [0.005, 0.01, 0.005])
    cmds, durs = h.segments(0.1, 0.12, 0.0)  # long after: the last command holds
    np.testing.assert_array_equal(cmds, [u[3]])
    np.testing.assert_allclose(durs, [0.02])


def test_command_history_ring_keeps_the_recent_past():
    h = CommandHistory(HOVER, capacity=4)
    for i in range(10):
        h.push(0.01 * i, HOVER + i)
    cmds, durs = h.segments(0.075, 0.095, 0.0)
    np.testing.assert_array_equal(cmds, [HOVER + 7, HOVER + 8, HOVER + 9])
    np.testing.assert_allclose(durs, [0.005, 0.01, 0.005])


# ------------------------------------------------------------------------ the observer


def _observe(params: PlantParams, seconds: float, rng_seed: int = 0, command=HOVER, obs_params=None):
    """Fly the plant under a fixed command, feeding the observer its estimates and that command."""
    pl = Plant(params)
    x0 = level()
    pl.reset(x0, float(command[0]), seed=rng_seed)
    obs = DisturbanceObserver(VEH, obs_params or ObserverParams(), dt=0.05)
    hist = CommandHistory(command)
    obs.reset(x0, 0.0)
    rng = np.random.default_rng(rng_seed)
    out = []
    for k in range(1, int(round(seconds / 0.01)) + 1):
        hist.push((k - 1) * 0.01, command)
        pl.step(command, 0.01)
        x = pl.measure(rng)
        obs.update(k * 0.01, x, hist)
        out.append((k * 0.01, obs.estimate, pl.state))
    return out


@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_a_constant_external_force_is_estimated_within_10_percent_in_under_a_second(noise):
    """2.5 N pushing a hovering vehicle sideways (the commands stay at hover): the estimated
    force m (d − κ v) is within 10 % of it before 1 s. Without noise it stays there; with
    the 5 cm/s velocity noise the filter assumes, its mean over the next second does."""
    f = np.array([2.0, -1.5, 0.0])
    params = PlantParams(external_force=tuple(f), velocity_noise_std=noise, position_noise_std=noise / 5)
    out = _observe(params, 2.0)
    est = np.array([e.force(VEH.mass, x[7:10]) for t, e, x in out])
    err = np.linalg.norm(est - f, axis=1) / np.linalg.norm(f)
    first = int(np.argmax(err < 0.1))
    assert err[first] < 0.1 and out[first][0] < 1.0
    if noise == 0.0:
        assert err[first:].max() < 0.1
    else:
        window = est[100:200]  # 1 s … 2 s
        assert np.linalg.norm(window.mean(axis=0) - f) / np.linalg.norm(f) < 0.1
    assert abs(out[-1][1].thrust_scale - 1.0) < 0.02  # nothing vertical: η stays at 1


def test_a_heavier_vehicle_is_a_thrust_scale():
    """Mass +20 % flown by MPPI: η̂ → m_model/m_true = 1/1.2 (within 1 %) and no force."""
    heavy = PlantParams(vehicle=VEH.replace(mass=1.2 * VEH.mass))
    ctrl = qm.MPPIController(VEH, qm.MPPIConfig())
    log = qm.sim.fly(ctrl, qm.trajectories.get("circle"), loops=2, plant=heavy)
    assert ctrl.disturbance.thrust_scale == pytest.approx(1 / 1.2, rel=0.01)
    assert np.linalg.norm(ctrl.disturbance.accel) < 0.1
    assert log.metrics()["error_mean_m"] < 0.02  # the plain controller: 0.13 m (README)
    np.testing.assert_allclose(log.estimate[-1, 3], ctrl.disturbance.thrust_scale)


def test_observer_writes_its_estimates_into_the_rollout_model():
    out = _observe(PlantParams(external_force=(1.0, 0.0, 0.0), external_torque=(0.0, 0.005, 0.0)), 1.0)
    obs = DisturbanceObserver(VEH, ObserverParams(), dt=0.05)
    obs._s[:] = [0, 0, 0, 0.5, -0.2, 0.1, 0.9, 0.05]
    obs._r[1] = [0.1, 0.2, 0.3]  # rate offsets δ [rad/s]
    P = VEH.as_array()
    obs.write(P)
    np.testing.assert_allclose(P[P_FEXT:P_FEXT + 3], VEH.mass * np.array([0.5, -0.2, 0.1]))
    assert P[P_ETA] == 0.9 and P[P_DRAG] == pytest.approx(VEH.drag_linear + VEH.mass * 0.05)
    np.testing.assert_allclose(P[P_TEXT:P_TEXT + 3], np.array(VEH.inertia) * [0.1, 0.2, 0.3] / 0.05)
    # a torque the rate loop cannot cancel shows as a rate offset: b has its sign
    assert out[-1][1].rate_offset[1] > 0


def test_observer_estimates_stay_within_their_limits_on_garbage():
    p = ObserverParams()
    obs = DisturbanceObserver(VEH, p, dt=0.05)
    hist = CommandHistory(HOVER)
    rng = np.random.default_rng(0)
    x = level()
    obs.reset(x, 0.0)
    for k in range(1, 300):
        hist.push(k * 0.01, HOVER * rng.uniform(0, 3))
        x = level()
        x[7:10] = rng.normal(0, 30, 3)
        x[10:13] = rng.normal(0, 20, 3)
        obs.update(k * 0.01, x, hist)
        e = obs.estimate
        assert np.all(np.abs(e.accel) <= p.max_accel) and p.thrust_scale_range[0] <= e.thrust_scale <= p.thrust_scale_range[1]
        assert abs(e.drag) <= p.max_drag and np.all(np.abs(e.rate_offset) <= p.max_rate_offset)
        assert np.all(np.isfinite(obs._cov))


# ------------------------------------------------------------------------ delay compensation


def test_delay_compensated_start_is_the_rollout_models_forward_simulation():
    """With a 30 ms command delay and a 10 ms old estimate, the state MPPI plans from is the
    rollout model flown from the estimate through the commands that act in between, step by
    step with the model's own feasible_input and rk4_step."""
    cd, ed = 0.03, 0.01
    cfg = qm.MPPIConfig(command_delay=cd, estimate_delay=ed, disturbance_observer=False)
    ctrl = qm.MPPIController(VEH, cfg)
    traj = qm.trajectories.get("circle")
    plant = Plant(PlantParams(command_delay=cd, estimator=qm.sim.estimator.EstimatorParams(latency=ed)))
    s0 = traj.sample([0.0])
    plant.reset(s0.state[0], float(s0.thrust[0]))
    ctrl.reset(s0.state[0], 0.0)
    sent = []
    for k in range(12):
        t = 0.01 * k
        x = plant.measure()
        cmd = ctrl.step(t, x, traj)
        sent.append((t, cmd.as_array()))
        plant.step(cmd, 0.01)
    # the last step: the estimate describes t − ed; the commands act from t_sent + cd
    a, b = t - ed, t + cd
    acting = [(ts + cd, u) for ts, u in sent[:-1]]
    edges = [a] + [s for s, _ in acting if a < s < b] + [b]
    P = VEH.as_array()
    xs = tuple(x)
    for lo, hi in zip(edges[:-1], edges[1:]):
        u = [u for s, u in acting if s <= lo + 1e-12][-1]
        fe = feasible_input(P, xs[10], xs[11], xs[12], u[0], u[1], u[2], u[3], cfg.dt)
        xs = rk4_step(P, xs, fe[0], fe[1], fe[2], fe[3], hi - lo)
    np.testing.assert_allclose(ctrl.last_inputs[0], xs, rtol=0, atol=1e-12)
    assert ctrl.state.t == pytest.approx(t + cd)  # the plan starts when its first command acts


def test_predict_forward_with_no_time_is_the_identity():
    x = level()
    x[7:10] = [1.0, 2.0, 3.0]
    out = predict_forward(VEH.as_array(), x, np.zeros((1, 4)), np.zeros(1), 0.05)
    np.testing.assert_array_equal(out, x)


def test_without_observer_and_delays_the_controller_plans_from_the_estimate():
    ctrl = qm.MPPIController(VEH, qm.MPPIConfig(disturbance_observer=False, delay_compensation=False))
    traj = qm.trajectories.get("line")
    log = qm.sim.fly(ctrl, traj, loops=0.3, plant=faults.get("wind"))
    x = log.state[-1]
    ctrl.step(float(log.t[-1]) + 0.01, x, traj)
    np.testing.assert_array_equal(ctrl.last_inputs[0], x)
    np.testing.assert_array_equal(ctrl._P, VEH.as_array())
    assert ctrl.disturbance is None and np.all(np.isnan(log.estimate))


# ------------------------------------------------------------------------ in the loop


def test_observer_removes_the_steady_error_of_a_wind_at_hover():
    """5 m/s wind on a 0.3 N s/m drag (1.5 N) at a hover: without the observer MPPI hangs
    downwind (its model has no wind); with it the offset is gone after a few seconds."""
    wind = faults.get("wind")
    ref = Hold()
    errs = {}
    for on in (False, True):
        ctrl = qm.MPPIController(VEH, qm.MPPIConfig(disturbance_observer=on))
        log = qm.sim.fly(ctrl, ref, loops=3.0, plant=wind)
        errs[on] = float(np.mean(log.position_error[-100:]))
    assert errs[False] > 0.05
    assert errs[True] < 0.1 * errs[False]


def test_commands_stay_finite_and_in_limits_under_every_fault():
    lo = np.array([VEH.thrust_min, -VEH.omega_xy_max, -VEH.omega_xy_max, -VEH.omega_z_max])
    hi = -lo
    hi[0] = VEH.thrust_max
    for name in ("all", "dryden-severe", "rotor1-70", "battery"):
        p = faults.get(name)
        ctrl = qm.MPPIController(VEH, qm.MPPIConfig(command_delay=p.command_delay,
                                                    estimate_delay=p.estimator.latency))
        log = qm.sim.fly(ctrl, qm.trajectories.get("line"), loops=0.5, plant=p)
        assert not log.diverged
        assert np.all(np.isfinite(log.command))
        assert np.all(log.command >= lo - 1e-9) and np.all(log.command <= hi + 1e-9)


def test_advance_leaves_the_filters_and_the_model_as_update_then_write():
    """The controller's one compiled call per period (`advance`) is `update` followed by
    `write`, bit for bit, repeated times (no update) included."""
    rng = np.random.default_rng(3)
    a, b = (DisturbanceObserver(VEH, ObserverParams(), dt=0.05, command_delay=0.02) for _ in range(2))
    hist = CommandHistory(HOVER)
    x = level()
    a.reset(x, 0.0)
    b.reset(x, 0.0)
    Pa, Pb = VEH.as_array(), VEH.as_array()
    t = 0.0
    for k in range(1, 120):
        hist.push(k * 0.01, HOVER * rng.uniform(0.5, 1.5) + np.r_[0.0, rng.normal(0, 1, 3)])
        x = level()
        x[7:10], x[10:13] = rng.normal(0, 2, 3), rng.normal(0, 1, 3)
        t = t if k % 10 == 0 else k * 0.01 - 0.004  # every tenth period the same time again
        b.update(t, x, hist)
        ok = b.write(Pb)
        assert a.advance(t, x, hist, Pa) == ok
        np.testing.assert_array_equal(Pa, Pb)
        for name in ("_s", "_cov", "_r", "_rcov", "_lag", "_ez"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a._t == b._t and np.any(Pa != VEH.as_array())


def test_history_predict_is_predict_forward_through_its_segments():
    rng = np.random.default_rng(4)
    hist = CommandHistory(HOVER)
    for k in range(6):
        hist.push(k * 0.01, HOVER + np.r_[rng.normal(0, 1), rng.normal(0, 2, 3)])
    x = level()
    x[7:13] = rng.normal(0, 1, 6)
    P = VEH.as_array()
    out = np.empty(13)
    assert hist.predict(P, x, 0.035, 0.08, 0.03, 0.05, out)
    np.testing.assert_array_equal(out, predict_forward(P, x, *hist.segments(0.035, 0.08, 0.03), 0.05))
    x[7] = 1e308  # a state the model cannot fly forward: said so
    assert not hist.predict(P, x, 0.035, 0.08, 0.03, 0.05, out)
