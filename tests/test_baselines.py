"""SE(3) and MRS-MPC baselines: hover, offset recovery, tracking, QP constraints, limits, validation."""
import math

import numpy as np
import pytest

import quadmppi as qm
from quadmppi.baselines import MPCController, MPCParams, SE3Controller, SE3Gains
from quadmppi.reference import HarmonicTrajectory, Trajectory, WaypointTrajectory
from quadmppi.sim import Plant

VEH = qm.VehicleParams.paper_sim()
HOVER = WaypointTrajectory([0, 20], [[0, 0, 3], [0, 0, 3]])


def slow_circle(radius: float = 2.0, speed: float = 1.0) -> HarmonicTrajectory:
    om = speed / radius
    return HarmonicTrajectory(
        name="slow_circle", period=2 * math.pi / om, centre=np.array([0.0, 0.0, 3.0]),
        amplitudes=np.array([[radius, 0, 0], [0, radius, 0]]), frequencies=np.array([om, om]),
        phases=np.array([math.pi / 2, 0.0]),
    )


@pytest.fixture(scope="module", params=["se3", "mpc"])
def ctrl(request):
    return SE3Controller(VEH) if request.param == "se3" else MPCController(VEH)


def assert_within_limits(cmd):
    assert np.isfinite(cmd.thrust) and np.all(np.isfinite(cmd.body_rates))
    assert VEH.thrust_min <= cmd.thrust <= VEH.thrust_max
    assert np.all(np.abs(cmd.body_rates[:2]) <= VEH.omega_xy_max)
    assert abs(cmd.body_rates[2]) <= VEH.omega_z_max


# ------------------------------------------------------------------ closed loop on the plant


def test_holds_hover(ctrl):
    log = qm.sim.fly(ctrl, HOVER, loops=0.25)  # 5 s
    m = log.metrics()
    assert not m["diverged"]
    assert m["error_max_m"] < 0.01
    assert np.allclose(log.command[:, 0], VEH.hover_thrust, rtol=0.01)


def test_recovers_from_1m_offset(ctrl):
    plant = Plant()
    x0 = np.array([0, 0, 3, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=float)
    x0[0:3] += np.array([1.0, -1.0, 1.0]) / math.sqrt(3.0)  # 1 m off, horizontal and vertical
    plant.reset(x0, VEH.hover_thrust)
    ctrl.reset(x0, 0.0)
    err = np.empty(500)
    for k in range(500):
        t = 0.01 * k
        plant.step(ctrl.step(t, plant.state, HOVER), 0.01)
        err[k] = np.linalg.norm(plant.state[0:3] - [0, 0, 3])
    assert err[-1] < 0.05  # back within 5 cm after 5 s
    assert err.max() < 1.2  # no wild excursion on the way
    assert np.all(err[-50:] < 0.05)  # and staying there


@pytest.mark.parametrize("bound", [{"se3": 0.02, "mpc": 0.06}])  # measured: 0.005, 0.031
def test_tracks_slow_circle(ctrl, bound):
    log = qm.sim.fly(ctrl, slow_circle(), loops=1)
    m = log.metrics()
    assert not m["diverged"]
    assert m["error_mean_m"] < bound[ctrl.name]
    assert m["error_max_m"] < 2 * bound[ctrl.name]


def test_commands_in_limits_along_paper_line(ctrl):
    """The most aggressive paper trajectory (12 m/s, 20 m/s²): every command within the limits."""
    log = qm.sim.fly(ctrl, qm.trajectories.get("line"), loops=0.5)
    assert not log.metrics()["diverged"]
    c = log.command
    assert np.all((c[:, 0] >= VEH.thrust_min) & (c[:, 0] <= VEH.thrust_max))
    assert np.all(np.abs(c[:, 1:3]) <= VEH.omega_xy_max) and np.all(np.abs(c[:, 3]) <= VEH.omega_z_max)


# ------------------------------------------------------------------ one step, physics of the law


def test_se3_on_reference_reproduces_flat_inputs():
    """On the reference state, e = 0 and R = R_d: thrust and rates are the flatness inputs."""
    traj = qm.trajectories.get("slanted_circle")
    ref = traj.sample([1.3], mass=VEH.mass)
    cmd = SE3Controller(VEH).step(1.3, ref.state[0], traj)
    assert cmd.thrust == pytest.approx(ref.thrust[0], rel=1e-9)
    assert np.allclose(cmd.body_rates, ref.body_rates[0], atol=1e-9)
    assert np.linalg.norm(ref.body_rates[0]) > 0.1  # the feed-forward is not trivially zero


@pytest.mark.parametrize("offset, axis, sign", [((1, 0, 0), 1, +1), ((0, 1, 0), 0, -1)])
def test_se3_tilts_towards_the_target(offset, axis, sign):
    """Level at rest with the target 1 m along +x (+y): pitch (roll) rate > 0 (< 0), thrust m g."""
    x = np.array([0, 0, 3, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=float)
    x[0:3] -= offset
    cmd = SE3Controller(VEH).step(0.0, x, HOVER)
    assert sign * cmd.body_rates[axis] > 0.1
    assert abs(cmd.body_rates[1 - axis]) < 1e-9 and abs(cmd.body_rates[2]) < 1e-9
    assert cmd.thrust == pytest.approx(VEH.hover_thrust, rel=1e-9)  # F_d · z_b with z_b = e_z


def wild_states(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 13))
    x[:, 0:3] = rng.uniform(-100, 100, (n, 3))
    q = rng.standard_normal((n, 4))
    x[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 7:10] = rng.uniform(-40, 40, (n, 3))
    x[:, 10:13] = rng.uniform(-30, 30, (n, 3))
    x[0, 3:7] = [0, 1, 0, 0]  # upside down, at rest on the reference
    x[0, [0, 1, 2, 7, 8, 9, 10, 11, 12]] = [0, 0, 3, 0, 0, 0, 0, 0, 0]
    return x


@pytest.mark.parametrize("name", ["se3", "mpc"])
def test_commands_finite_and_in_limits_for_wild_states(name):
    ctrl = SE3Controller(VEH) if name == "se3" else MPCController(VEH)
    traj = qm.trajectories.get("line")
    for k, x in enumerate(wild_states(40)):
        assert_within_limits(ctrl.step(0.01 * k, x, traj))


def test_invalid_state_raises_or_gives_hover_in_safe_mode():
    x = np.zeros(13)
    x[3] = 1.0
    x[0] = np.nan
    for cls in (SE3Controller, MPCController):
        with pytest.raises(ValueError, match="NaN"):
            cls(VEH).step(0.0, x, HOVER)
        cmd = cls(VEH, safe_mode=True).step(0.0, x, HOVER)
        assert cmd.thrust == pytest.approx(VEH.hover_thrust) and np.all(cmd.body_rates == 0)


# ------------------------------------------------------------------ the MPC's QP


def aggressive_reference() -> HarmonicTrajectory:
    """Beyond every MPC limit: x 40 m/s (slow and wide), y 160 m/s² and 640 m/s³ (fast), z 10 m/s, 20 m/s²."""
    om = 0.4
    return HarmonicTrajectory(
        name="aggressive", period=2 * math.pi / om, centre=np.array([0.0, 0.0, 3.0]),
        amplitudes=np.array([[100.0, 0, 0], [0, 10.0, 0], [0, 0, 5.0]]), frequencies=np.array([om, 10 * om, 5 * om]),
        phases=np.zeros(3),
    )


def test_mpc_solution_respects_constraints_on_aggressive_reference():
    p = MPCParams()
    ctrl = MPCController(VEH, p)
    traj = aggressive_reference()
    x = traj.sample([0.0]).state[0].copy()
    x[7:10] = 0.0  # at rest on the start point, reference leaving at 40 m/s
    x[3:7] = [1, 0, 0, 0]
    h = p.steps
    tol = lambda limit: 1e-3 * limit + 5e-3  # noqa: E731  (ADMM meets the bounds to its tolerance)
    u_prev = applied_prev = None
    for k in range(3):
        ctrl.step(0.01 * k, x, traj)
        assert np.all(np.isin(ctrl.last_status, (1, 2, 7))) and not ctrl.last_relaxed.any()
        assert ctrl.fallbacks == 0
        u, s = ctrl.last_inputs, ctrl.last_states  # (3, N), (3, N, [p, v, a])
        ref = traj.sample(0.01 * k + p.times)
        assert np.abs(ref.v[:, 0]).max() > 1.5 * p.v_max_xy  # the reference does violate them
        assert np.abs(ref.j[:, 1]).max() > 1.5 * p.j_max_xy and np.abs(ref.a[:, 1]).max() > 1.5 * p.a_max_xy
        assert np.abs(ref.a[:, 2]).max() > 1.5 * p.a_max_z and np.abs(ref.v[:, 2]).max() > 1.5 * p.v_max_z
        # horizontal: |v| <= v_max, |u| = |a| <= a_max, |Δu| <= j_max h
        assert np.all(np.abs(s[:2, :, 1]) <= p.v_max_xy + tol(p.v_max_xy))
        assert np.all(np.abs(u[:2]) <= p.a_max_xy + tol(p.a_max_xy))
        assert np.all(np.abs(np.diff(u[:2], axis=1)) <= p.j_max_xy * h[1:] + tol(p.j_max_xy * h[1]))
        applied = np.array([ax.first_input for ax in ctrl.axes])  # what the command is built from
        assert np.all(np.abs(applied[:2]) <= p.a_max_xy) and abs(applied[2]) <= p.u_max_z
        if u_prev is not None:
            assert np.all(np.abs(u[:2, 0] - u_prev[:2]) <= p.j_max_xy * h[0] + tol(p.j_max_xy * h[0]))
            assert np.all(np.abs(applied[:2] - applied_prev[:2]) <= p.j_max_xy * h[0] * (1 + 1e-12))
        # vertical: |v| <= v_max_z, |a| <= a_max_z, |u| <= u_max_z
        assert np.all(np.abs(s[2, :, 1]) <= p.v_max_z + tol(p.v_max_z))
        assert np.all(np.abs(s[2, :, 2]) <= p.a_max_z + tol(p.a_max_z))
        assert np.all(np.abs(u[2]) <= p.u_max_z + tol(p.u_max_z))
        # the limits bind (the solution is not the unconstrained one): v on x, Δu on y, a on z
        assert np.abs(s[0, :, 1]).max() > 0.99 * p.v_max_xy
        assert np.abs(np.diff(u[1])).max() > 0.99 * p.j_max_xy * h[1]
        assert np.abs(s[2, :, 2]).max() > 0.99 * p.a_max_z
        # and the states obey the model: s_{k+1} = A_k s_k + B_k u_k (λ = 0 / 0.5)
        for i, lag in ((0, p.lag_xy), (2, p.lag_z)):
            a_next = lag * s[i, :-1, 2] + (1 - lag) * u[i, 1:]
            assert np.allclose(s[i, 1:, 2], a_next, atol=1e-3)
            v_next = s[i, :-1, 1] + s[i, :-1, 2] * h[1:]
            assert np.allclose(s[i, 1:, 1], v_next, atol=1e-3)
            p_next = s[i, :-1, 0] + s[i, :-1, 1] * h[1:] + 0.5 * s[i, :-1, 2] * h[1:] ** 2  # "taylor"
            assert np.allclose(s[i, 1:, 0], p_next, atol=1e-3)
        u_prev, applied_prev = u[:, 0].copy(), applied


class ConstantAcceleration(Trajectory):
    """p = p0 + ½ a t²: exactly representable by the MPC's model (zero-order-hold acceleration)."""

    name, period = "constant_acceleration", 10.0

    def __init__(self, a) -> None:
        self.a = np.asarray(a, dtype=float)

    def flat(self, times):
        t = np.asarray(times, dtype=float).reshape(-1)
        z = np.zeros((t.size, 3))
        p = np.array([0.0, 0.0, 3.0]) + 0.5 * np.outer(t * t, self.a)
        zero = np.zeros(t.size)
        return p, np.outer(t, self.a), np.tile(self.a, (t.size, 1)), z, z, zero, zero, zero


def test_mpc_plan_is_the_reference_when_the_model_can_fly_it():
    """On a reference its model flies exactly, the plan is the reference at t + h_0 + … (grid and model)."""
    traj = ConstantAcceleration([1.0, -0.5, 0.3])
    ctrl = MPCController(VEH)
    ctrl.step(0.0, traj.sample([0.0]).state[0], traj)
    ref = traj.sample(MPCParams().times)
    assert np.allclose(ctrl.last_inputs, traj.a[:, None], atol=1e-4)
    for i in range(3):
        assert np.allclose(ctrl.last_states[i], np.column_stack([ref.p[:, i], ref.v[:, i], ref.a[:, i]]), atol=1e-4)


def test_mpc_mrs_first_knot_option_pulls_the_first_input_to_zero():
    """MRS fills r_1 with the position only (v = a = 0): the weight on a_1 = u_0 then pulls u_0 to 0."""
    traj = ConstantAcceleration([2.0, 0.0, 0.0])
    x = traj.sample([0.0]).state[0]
    quirk = MPCController(VEH, MPCParams(first_knot_position_only=True))
    quirk.step(0.0, x, traj)
    assert 0.0 < quirk.last_inputs[0, 0] < 0.9 * 2.0


def test_mpc_infeasible_state_bounds_are_relaxed_not_fatal():
    """25 m/s along x > v_max = 20: v_1 cannot meet its bound; the QP is re-solved without state bounds."""
    ctrl = MPCController(VEH)
    traj = qm.trajectories.get("circle")
    x = traj.sample([0.0]).state[0].copy()
    x[7] = 25.0
    for k in range(3):
        cmd = ctrl.step(0.01 * k, x, traj)
        assert_within_limits(cmd)
        assert ctrl.last_relaxed[0] and not ctrl.last_relaxed[1:].any() and ctrl.fallbacks == 0
    assert ctrl.last_inputs[0, 0] < -1.0  # it brakes along x


def test_mpc_falls_back_to_se3_when_osqp_fails(monkeypatch):
    from quadmppi.baselines.mpc import AxisQP

    monkeypatch.setattr(AxisQP, "_run", lambda self: False)
    traj = qm.trajectories.get("eight")
    x = traj.sample([0.5]).state[0].copy()
    x[0:3] += [0.3, -0.2, 0.1]
    ctrl = MPCController(VEH)
    cmd = ctrl.step(0.5, x, traj)
    assert ctrl.fallbacks == 1
    ref_cmd = SE3Controller(VEH, SE3Gains(kq_z=MPCParams().kq_z)).step(0.5, x, traj)
    assert cmd.thrust == pytest.approx(ref_cmd.thrust) and np.allclose(cmd.body_rates, ref_cmd.body_rates)


def test_mpc_initial_acceleration_is_the_measured_one():
    """â: the reference's at the first step, then the velocity change over the last period."""
    ctrl = MPCController(VEH)
    traj = qm.trajectories.get("circle")  # a(0) = −7.03 m/s² e_x
    ref0 = traj.sample([0.0])
    x = ref0.state[0].copy()
    s0 = ctrl._initial_state(x, 0.0, ref0)
    assert np.allclose(s0[:, 2], ref0.a[0])
    x2 = x.copy()
    x2[7:10] += [0.05, -0.02, 0.01]
    s0 = ctrl._initial_state(x2, 0.01, traj.sample([0.01]))
    assert np.allclose(s0[:, 2], [5.0, -2.0, 1.0])
    assert np.allclose(s0[:, 0], x2[0:3]) and np.allclose(s0[:, 1], x2[7:10])


# ------------------------------------------------------------------ parameter validation


@pytest.mark.parametrize("field, value", [("kp_xy", -1.0), ("kv_z", float("nan")), ("kq_xy", "5"),
                                          ("max_tilt", 2.0), ("max_tilt", 0.0)])
def test_se3_gains_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SE3Gains(**{field: value})


@pytest.mark.parametrize("field, value", [("horizon", 1), ("horizon", 2.5), ("dt", 0.0), ("q_xy", (1.0, 2.0)),
                                          ("s_z", (1.0, -1.0, 0.0)), ("lag_z", 1.0), ("v_max_xy", -3.0),
                                          ("position_model", "rk4"), ("initial_margin", 0.5), ("max_iter", 0),
                                          ("rho", 0.0), ("kq_z", -1.0), ("max_tilt", 1.6),
                                          ("first_knot_position_only", 1)])
def test_mpc_params_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        MPCParams(**{field: value})


def test_defaults_are_the_mrs_values():
    g = SE3Gains()
    assert (g.kp_xy, g.kv_xy, g.kp_z, g.kv_z, g.kq_xy) == (6.0, 4.0, 15.0, 8.0, 5.0)
    p = MPCParams()
    assert (p.horizon, p.dt_first, p.dt) == (26, 0.01, 0.2)
    assert p.q_xy == (500.0, 100.0, 100.0) and p.s_xy == (1000.0, 300.0, 300.0)
    assert p.q_z == p.s_z == (100.0, 10.0, 10.0)
    assert p.times[-1] == pytest.approx(5.01)
