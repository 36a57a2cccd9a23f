"""SE(3) and MRS-MPC baselines: hover, offset recovery, tracking, QP constraints, limits, validation."""
import math

import numpy as np
import pytest

import quadmppi as qm
from quadmppi.baselines import MPCController, MPCParams, SE3Controller, SE3Gains
from quadmppi.baselines.se3 import SE3Integrals, attitude_command
from quadmppi.reference import HarmonicTrajectory, Trajectory, WaypointTrajectory
from quadmppi.reference.flatness import quat_to_rot
from quadmppi.sim import Plant, PlantParams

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
    if name == "se3":  # 100 m errors for 0.4 s: the integrals hit their limits, the mass stays > 0
        assert_integrals_within_limits(ctrl)
        assert ctrl.mass_estimate >= 0.5 * VEH.mass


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


# ------------------------------------------------------------------ SE(3) integrators and mass estimator


def hover_at(duration: float, yaw: float = 0.0) -> WaypointTrajectory:
    return WaypointTrajectory([0, duration], [[0, 0, 3], [0, 0, 3]], yaw=[yaw, yaw])


def rot_z(psi: float) -> np.ndarray:
    return np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])


def assert_integrals_within_limits(ctrl: SE3Controller) -> None:
    g, i = ctrl.gains, ctrl.integrals
    assert np.all(np.isfinite(i.world)) and np.all(np.isfinite(i.body)) and math.isfinite(i.mass_difference)
    assert np.all(np.abs(i.world) <= g.kiw_lim) and np.all(np.abs(i.body) <= g.kib_lim)
    assert abs(i.mass_difference) <= g.km_lim


def pre_change_command(x: np.ndarray, t: float, traj) -> qm.Command:
    """The SE(3) law before the integrators: F_d = m (a_ref + K_p e_p + K_v e_v + g e_z)."""
    g = SE3Gains()
    ref = traj.sample(t, mass=VEH.mass, gravity=VEH.gravity)
    acc = ref.a[0] + g.kp * (ref.p[0] - x[0:3]) + g.kv * (ref.v[0] - x[7:10])
    force = VEH.mass * (acc + VEH.gravity * np.array([0.0, 0.0, 1.0]))
    return attitude_command(VEH, x, force, float(ref.yaw[0]), float(ref.yaw_rate[0]), ref.j[0], g.kq, g.max_tilt)


def test_se3_plain_gains_are_the_controller_without_integrators():
    """Along a flight with tracking errors, plain() = integrator gains 0 = the pre-change law, exactly."""
    assert SE3Gains.plain() == SE3Gains(kiw_xy=0.0, kib_xy=0.0, km=0.0)
    assert SE3Gains.plain(kq_z=1.0).kq_z == 1.0 and not SE3Gains.plain().has_integrators
    traj = slow_circle()
    plain = SE3Controller(VEH, SE3Gains.plain())
    explicit = SE3Controller(VEH, SE3Gains(kiw_xy=0.0, kib_xy=0.0, km=0.0))
    default = SE3Controller(VEH)
    plant = Plant()
    x0 = traj.sample([0.0]).state[0].copy()
    x0[0:3] += [0.6, -0.4, 0.3]  # start off the reference: e_p ≠ 0 for the whole run
    plant.reset(x0, VEH.hover_thrust)
    for c in (plain, explicit, default):
        c.reset(x0, 0.0)
    differs = 0
    for k in range(300):
        t, x = 0.01 * k, plant.state
        cmd = plain.step(t, x, traj)
        for other in (explicit.step(t, x, traj), pre_change_command(x, t, traj)):
            assert other.thrust == cmd.thrust and np.array_equal(other.body_rates, cmd.body_rates)
        d = default.step(t, x, traj)
        differs += d.thrust != cmd.thrust or not np.array_equal(d.body_rates, cmd.body_rates)
        plant.step(cmd, 0.01)
    assert plain.integrals == SE3Integrals(t=2.99) and plain.mass_estimate == VEH.mass
    assert differs >= 298  # the default (integrating) law does differ on the same states, from step 2 on
    assert np.linalg.norm(default.integrals.world) > 0.0 and default.integrals.mass_difference != 0.0


def test_se3_integrator_update_law_and_order():
    """One period by hand: the force uses the integrals so far, then they integrate e_p (heading frame)."""
    gains = SE3Gains(kiw_xy=0.3, kib_xy=0.7, km=0.5)  # distinct, so a swapped gain or frame shows
    ctrl, plain = SE3Controller(VEH, gains), SE3Controller(VEH, SE3Gains.plain())
    psi, roll = 0.6, 0.2  # the body is yawed and rolled: its heading is still ψ
    q_yaw = np.array([math.cos(psi / 2), 0, 0, math.sin(psi / 2)])
    q_roll = np.array([math.cos(roll / 2), math.sin(roll / 2), 0, 0])
    q = np.array([q_yaw[0] * q_roll[0], q_yaw[0] * q_roll[1], q_yaw[3] * q_roll[1], q_yaw[3] * q_roll[0]])
    x = np.concatenate([[0.5, -0.2, 2.9], q, [0.1, 0.0, -0.1], [0.0, 0.0, 0.0]])
    e_p = np.array([0.0, 0.0, 3.0]) - x[0:3]

    def same(a, b):
        return a.thrust == pytest.approx(b.thrust, rel=1e-12) and np.allclose(a.body_rates, b.body_rates, atol=1e-12)

    assert same(ctrl.step(1.0, x, HOVER), plain.step(1.0, x, HOVER))  # first step: nothing to use
    assert ctrl.integrals == SE3Integrals(t=1.0)  # ... and no integration (no dt yet)
    assert same(ctrl.step(1.02, x, HOVER), plain.step(1.02, x, HOVER))  # uses the integrals before the update
    i = ctrl.integrals
    dt = 0.02
    assert np.allclose(i.world, 0.3 * e_p[0:2] * dt, rtol=1e-12)
    assert np.allclose(i.body, 0.7 * rot_z(-psi) @ e_p[0:2] * dt, rtol=1e-12)
    assert i.mass_difference == pytest.approx(0.5 * e_p[2] * dt, rel=1e-12) and i.t == 1.02
    # the same time again (dt = 0) and a step back in time (dt < 0): no integration
    cmd = ctrl.step(1.02, x, HOVER)
    assert np.array_equal(ctrl.integrals.world, i.world) and ctrl.integrals.mass_difference == i.mass_difference
    ctrl.step(1.01, x, HOVER)
    assert np.array_equal(ctrl.integrals.body, i.body) and ctrl.integrals.t == 1.01
    # the command with these integrals: F_d = M (a_d + g e_z) + [I_w + R_z(ψ) I_b, 0], c = ‖F_d‖/M
    m_tot = VEH.mass + i.mass_difference
    ref = HOVER.sample(1.02, mass=VEH.mass)
    acc = gains.kp * e_p + gains.kv * (ref.v[0] - x[7:10])
    force = m_tot * (acc + [0.0, 0.0, VEH.gravity])
    force[0:2] += i.world + rot_z(psi) @ i.body
    expected = attitude_command(VEH, x, force, 0.0, 0.0, np.zeros(3), gains.kq, gains.max_tilt, mass=m_tot)
    assert same(cmd, expected) and not same(cmd, plain.step(1.02, x, HOVER))
    assert ctrl.mass_estimate == pytest.approx(m_tot, rel=1e-12)


def test_se3_attitude_command_jerk_feed_forward_uses_the_given_mass():
    """For a heavier vehicle on its own reference, c = ‖F_d‖/M with the true M reproduces the flat rates."""
    heavy = 1.3 * VEH.mass
    traj = qm.trajectories.get("slanted_circle")
    ref = traj.sample([1.3], mass=heavy)
    x = ref.state[0]
    force = ref.thrust[0] * quat_to_rot(x[3:7])[:, 2]
    kq, tilt = SE3Gains().kq, SE3Gains().max_tilt
    good = attitude_command(VEH, x, force, ref.yaw[0], ref.yaw_rate[0], ref.j[0], kq, tilt, mass=heavy)
    assert np.allclose(good.body_rates, ref.body_rates[0], atol=1e-9)
    nominal = attitude_command(VEH, x, force, ref.yaw[0], ref.yaw_rate[0], ref.j[0], kq, tilt)
    assert np.abs(nominal.body_rates - ref.body_rates[0]).max() > 0.01  # the default (m) would be wrong


def test_se3_mass_estimator_finds_a_heavier_vehicle():
    """True mass 1.2 m: plain SE(3) sags by Δm g/(m kp_z); the estimator converges to Δm and the sag goes."""
    true_diff = 0.2 * VEH.mass  # 0.242 kg
    plant_params = PlantParams(vehicle=VEH.replace(mass=VEH.mass + true_diff))
    traj = hover_at(20.0)
    sag = {}
    for label, gains in (("plain", SE3Gains.plain()), ("mrs", SE3Gains())):
        plant, ctrl = Plant(plant_params), SE3Controller(VEH, gains)  # the controller believes m = 1.21 kg
        x0 = traj.sample([0.0]).state[0]
        plant.reset(x0, (VEH.mass + true_diff) * VEH.gravity)
        ctrl.reset(x0, 0.0)
        dm = np.empty(2000)
        for k in range(2000):  # 20 s
            plant.step(ctrl.step(0.01 * k, plant.state, traj), 0.01)
            dm[k] = ctrl.integrals.mass_difference
        sag[label] = 3.0 - plant.state[2]
        assert_integrals_within_limits(ctrl)
        if label == "mrs":
            assert dm[-1] == pytest.approx(true_diff, abs=0.005)
            gap = np.abs(dm - true_diff)
            assert np.all(np.diff(gap[::100]) < 0)  # closer every second
            assert dm.max() <= 1.05 * true_diff  # no large overshoot
    # plain steady state: m (g + kp_z e_z) = (m + Δm) g
    assert sag["plain"] == pytest.approx(true_diff * VEH.gravity / (VEH.mass * SE3Gains().kp_z), rel=0.01)
    assert abs(sag["mrs"]) < 0.02 * sag["plain"]


def test_se3_integrators_remove_a_steady_wind_force():
    """5 m/s wind on 0.3 N s/m drag: 1.5 N along +x. Plain: e_x = −1.5 N/(m kp_xy) forever; the
    integrators (0.1 + 0.1 N per m s) remove it with time constant τ = m kp_xy/(kiw + kib) ≈ 36 s."""
    yaw = math.pi / 2  # yawed: the body ("fcu_untilted") and world axes differ
    wind = PlantParams(wind=(5.0, 0.0, 0.0), drag_coefficient=0.3)
    duration = 60.0
    force = 0.3 * 5.0
    g = SE3Gains()
    e_plain = -force / (VEH.mass * g.kp_xy)
    tau = VEH.mass * g.kp_xy / (g.kiw_xy + g.kib_xy)
    errors = {}
    for label, gains in (("plain", SE3Gains.plain()), ("mrs", g)):
        ctrl = SE3Controller(VEH, gains)
        log = qm.sim.fly(ctrl, hover_at(duration, yaw), plant=wind, loops=1)
        assert not log.metrics()["diverged"]
        e = log.reference[-1, 0:3] - log.state[-1, 0:3]
        errors[label] = e
        assert abs(e[1]) < 1e-6 and abs(e[2]) < 1e-6  # only x is disturbed
        assert_integrals_within_limits(ctrl)
    assert errors["plain"][0] == pytest.approx(e_plain, rel=0.01)
    # quasi-static: m kp_xy e_x + 1.5 N + I = 0, İ = (kiw + kib) e_x  →  e_x(t) = e_plain exp(−t/τ)
    assert errors["mrs"][0] == pytest.approx(e_plain * math.exp(-duration / tau), rel=0.05)
    assert abs(errors["mrs"][0]) < 0.25 * abs(errors["plain"][0])
    i = ctrl.integrals  # half the force in each integral; the body one in the heading frame
    expected = -force * (1 - math.exp(-duration / tau)) / 2
    assert np.allclose(i.world, [expected, 0.0], rtol=0.05, atol=1e-9)
    assert np.allclose(i.body, rot_z(-yaw) @ [expected, 0.0], rtol=0.05, atol=1e-9)
    assert abs(i.mass_difference) < 1e-6


def test_se3_integrators_saturate_at_their_limits():
    """Fast integrators limited to 0.3 N each (body one yawed by 90°): they give 0.6 of the 1.5 N,
    and the rest is the steady error (1.5 − 0.6) N/(m kp_xy)."""
    gains = SE3Gains(kiw_xy=2.0, kib_xy=2.0, kiw_lim=0.3, kib_lim=0.3)
    ctrl = SE3Controller(VEH, gains)
    log = qm.sim.fly(ctrl, hover_at(10.0, math.pi / 2), plant=PlantParams(wind=(5.0, 0.0, 0.0), drag_coefficient=0.3))
    i = ctrl.integrals
    assert np.allclose(i.world, [-0.3, 0.0], atol=1e-9)  # at the limit, pushing against +x
    assert np.allclose(i.body, [0.0, 0.3], atol=1e-9)  # world −x is body +y at ψ = 90°
    e_x = log.reference[-1, 0] - log.state[-1, 0]
    assert e_x == pytest.approx(-(1.5 - 0.6) / (VEH.mass * gains.kp_xy), rel=0.01)


def test_se3_reset_zeroes_the_integrals():
    ctrl = SE3Controller(VEH)
    x = HOVER.sample([0.0]).state[0].copy()
    x[0:3] += [0.5, 0.5, -0.5]
    for k in range(50):
        ctrl.step(0.01 * k, x, HOVER)
    before = ctrl.integrals
    assert np.all(before.world != 0) and np.all(before.body != 0) and before.mass_difference > 0
    with pytest.raises(AttributeError):
        ctrl.integrals = SE3Integrals()  # read-only property
    with pytest.raises(ValueError):
        before.world[0] = 1.0  # read-only arrays in a frozen dataclass
    ctrl.reset(x, 0.0)
    assert ctrl.integrals == SE3Integrals() and ctrl.integrals.t is None
    assert np.all(ctrl.integrals.world == 0) and np.all(ctrl.integrals.body == 0)
    assert ctrl.mass_estimate == VEH.mass
    cmd = ctrl.step(0.3, x, HOVER)  # first step after the reset: the plain law, no integration
    ref_cmd = SE3Controller(VEH, SE3Gains.plain()).step(0.3, x, HOVER)
    assert cmd.thrust == ref_cmd.thrust and np.array_equal(cmd.body_rates, ref_cmd.body_rates)
    assert ctrl.integrals == SE3Integrals(t=0.3)


def test_se3_safe_mode_leaves_the_integrals_alone():
    ctrl = SE3Controller(VEH, safe_mode=True)
    x = HOVER.sample([0.0]).state[0].copy()
    x[2] -= 0.5
    ctrl.step(0.0, x, HOVER)
    ctrl.step(0.01, x, HOVER)
    before = ctrl.integrals
    bad = x.copy()
    bad[0] = np.nan
    cmd = ctrl.step(0.02, bad, HOVER)
    assert cmd.thrust == pytest.approx(VEH.hover_thrust) and np.all(cmd.body_rates == 0)
    assert ctrl.integrals is before


# ------------------------------------------------------------------ parameter validation


@pytest.mark.parametrize("field, value", [("kp_xy", -1.0), ("kv_z", float("nan")), ("kq_xy", "5"),
                                          ("max_tilt", 2.0), ("max_tilt", 0.0)])
def test_se3_gains_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SE3Gains(**{field: value})


@pytest.mark.parametrize("field", ["kiw_xy", "kiw_lim", "kib_xy", "kib_lim", "km", "km_lim"])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf"), None])
def test_se3_integrator_gains_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=rf"^{field} = .*must be a finite number >= 0"):
        SE3Gains(**{field: value})
    with pytest.raises(ValueError, match=field):
        SE3Gains.plain(**{field: value})
    assert getattr(SE3Gains(**{field: 0}), field) == 0.0  # zero is allowed (and made a float)


def test_se3_integrals_validation_names_the_field():
    for kw, field in (({"world": (1.0, np.nan)}, "world"), ({"body": (1.0, 2.0, 3.0)}, "body"),
                      ({"mass_difference": np.inf}, "mass_difference"), ({"t": float("nan")}, "t")):
        with pytest.raises(ValueError, match=field):
            SE3Integrals(**kw)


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
    assert (g.kib_xy, g.kib_lim, g.kiw_xy, g.kiw_lim, g.km, g.km_lim) == (0.1, 10.0, 0.1, 10.0, 0.5, 20.0)
    p = MPCParams()
    assert (p.horizon, p.dt_first, p.dt) == (26, 0.01, 0.2)
    assert p.q_xy == (500.0, 100.0, 100.0) and p.s_xy == (1000.0, 300.0, 300.0)
    assert p.q_z == p.s_z == (100.0, 10.0, 10.0)
    assert p.times[-1] == pytest.approx(5.01)


def test_a_ctrl_c_that_osqp_catches_inside_its_solve_is_passed_on():
    """OSQP installs its own SIGINT handler while it solves and returns OSQP_SIGINT instead: the
    MPC raises KeyboardInterrupt then, so that Ctrl-C during an MPC flight is never lost."""
    import osqp

    from quadmppi.baselines import mpc

    assert mpc._SIGINT == int(osqp.SolverStatus.OSQP_SIGINT.value)
    ax = MPCController(qm.VehicleParams.paper_sim()).axes[0]

    class _Interrupted:
        def solve(self, raise_error=False):
            class R:
                x = None

                class info:
                    status_val = mpc._SIGINT
            return R()

    ax.solver = _Interrupted()
    with pytest.raises(KeyboardInterrupt):
        ax._run()
