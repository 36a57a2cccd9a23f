"""quadmppi.integrations.rotorpy: frame, state and parameter conversions against hand-worked
cases (no RotorPy needed), then the same conventions and a flight against RotorPy itself.

The RotorPy tests skip where RotorPy is absent: it is an optional extra (`pip install
.[rotorpy]`), and `make test` does not install it.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import quadmppi as qm
from quadmppi.integrations.rotorpy import (
    FlatOutputs,
    MPPIRotorPyController,
    RotorPyTrajectory,
    RotorPyVehicle,
    as_trajectory,
    control_dict,
    initial_state,
    quat_from_rotorpy,
    quat_to_rotorpy,
    rate_setpoint,
    state_from_rotorpy,
    state_to_rotorpy,
    suggested_config,
    vehicle_params,
)
from quadmppi.model.dynamics import quat_rate
from quadmppi.reference import quat_to_rot

G = 9.81
ROTORPY_REASON = "rotorpy is an optional extra (pip install .[rotorpy]); make test does not install it"


def hand_params(**changes) -> dict:
    """A RotorPy-style parameter dict with round numbers, so that every converted value is worked by hand:

    m g / (4 k_eta) = 0.4·9.81 / 3.924e-6 = 1e6 → hover rotor speed Ω_h = 1000 rad/s;
    t_max = k_eta·2000² = 3.924 N; t_min = k_eta·100² = 9.81e-3 N; c_tf = k_m/k_eta = 0.01 m;
    arm = 0.2 m; drag_linear = 4·k_d·Ω_h = 4·1e-4·1000 = 0.4 N s/m; drag_quadratic = (0.02 + 0.02)/2.
    """
    s = 0.2 / math.sqrt(2.0)
    p = {
        "mass": 0.4, "Ixx": 2e-3, "Iyy": 3e-3, "Izz": 5e-3, "Ixy": 0.0, "Iyz": 0.0, "Ixz": 0.0,
        "num_rotors": 4,
        "rotor_pos": {"r1": np.array([s, s, 0.0]), "r2": np.array([s, -s, 0.0]), "r3": np.array([-s, -s, 0.0]),
                      "r4": np.array([-s, s, 0.0])},
        "rotor_directions": np.array([1, -1, 1, -1]),
        "c_Dx": 0.02, "c_Dy": 0.02, "c_Dz": 0.05,
        "k_eta": 9.81e-7, "k_m": 9.81e-9, "k_d": 1e-4, "k_z": 2e-4, "k_h": 0.0, "k_flap": 0.0,
        "tau_m": 0.02, "rotor_speed_min": 100.0, "rotor_speed_max": 2000.0, "motor_noise_std": 0.0,
        "k_w": 2.0,
    }
    p.update(changes)
    return p


def random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# ------------------------------------------------------------------ quaternions and states


def test_quaternion_round_trip_is_exact():
    q = random_quats(200)
    assert np.array_equal(quat_from_rotorpy(quat_to_rotorpy(q)), q)
    assert np.array_equal(quat_to_rotorpy(quat_from_rotorpy(q)), q)


def test_quaternion_means_the_same_rotation_as_scipy_scalar_last():
    """RotorPy turns q into R with scipy's Rotation.from_quat (scalar last, body→world)."""
    q = random_quats(50, seed=1)
    r_scipy = Rotation.from_quat(quat_to_rotorpy(q)).as_matrix()
    assert np.allclose(r_scipy, quat_to_rot(q), atol=1e-12)


def test_known_attitudes():
    # 90° yaw: quadmppi [cos 45°, 0, 0, sin 45°] is RotorPy [0, 0, sin 45°, cos 45°]; body x → world y.
    h = math.sqrt(0.5)
    assert np.allclose(quat_to_rotorpy([h, 0.0, 0.0, h]), [0.0, 0.0, h, h])
    assert np.allclose(Rotation.from_quat([0.0, 0.0, h, h]).apply([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])
    # 30° roll about body x: RotorPy [sin 15°, 0, 0, cos 15°]; body y → world (0, cos 30°, sin 30°),
    # thrust axis body z → world (0, −sin 30°, cos 30°).
    q_rp = np.array([math.sin(math.radians(15)), 0.0, 0.0, math.cos(math.radians(15))])
    q = quat_from_rotorpy(q_rp)
    assert np.allclose(q, [math.cos(math.radians(15)), math.sin(math.radians(15)), 0.0, 0.0])
    r = quat_to_rot(q)
    assert np.allclose(r @ [0.0, 1.0, 0.0], [0.0, math.cos(math.radians(30)), 0.5])
    assert np.allclose(r @ [0.0, 0.0, 1.0], [0.0, -0.5, math.cos(math.radians(30))])


def test_state_layout_and_round_trip():
    rp = {"x": np.array([1.0, 2.0, 3.0]), "v": np.array([4.0, 5.0, 6.0]), "q": np.array([0.0, 0.0, 0.6, 0.8]),
          "w": np.array([7.0, 8.0, 9.0]), "wind": np.zeros(3), "rotor_speeds": np.ones(4)}
    x = state_from_rotorpy(rp)
    assert x.shape == (13,)
    assert np.array_equal(x, [1, 2, 3, 0.8, 0.0, 0.0, 0.6, 4, 5, 6, 7, 8, 9])
    back = state_to_rotorpy(x)
    for k in ("x", "v", "q", "w"):
        assert np.array_equal(back[k], rp[k])
    # a quadmppi state survives the trip to RotorPy and back
    s = np.concatenate([[0.5, -1.0, 2.0], random_quats(1, seed=3)[0], [0.1, 0.2, -0.3], [1.0, -2.0, 0.5]])
    assert np.allclose(state_from_rotorpy(state_to_rotorpy(s)), s, rtol=0, atol=1e-15)


def test_state_is_renormalised_and_bad_states_are_named():
    rp = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.002]), "w": np.zeros(3)}
    assert np.allclose(state_from_rotorpy(rp)[3:7], [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"key 'w' missing"):
        state_from_rotorpy({k: v for k, v in rp.items() if k != "w"})
    with pytest.raises(ValueError, match=r"state\['v'\].*NaN"):
        state_from_rotorpy({**rp, "v": np.array([0.0, np.nan, 0.0])})
    with pytest.raises(ValueError, match=r"state\['q'\]: shape \(3,\)"):
        state_from_rotorpy({**rp, "q": np.zeros(3)})
    with pytest.raises(ValueError, match=r"not a rotation"):
        state_from_rotorpy({**rp, "q": np.zeros(4)})


# ------------------------------------------------------------------ the vehicle


def test_vehicle_params_hand_worked():
    v = vehicle_params(hand_params())
    assert v.mass == 0.4
    assert v.inertia == (2e-3, 3e-3, 5e-3)
    assert v.arm_length == pytest.approx(0.2, rel=1e-12)
    assert v.c_tf == pytest.approx(0.01, rel=1e-12)
    assert v.t_max == pytest.approx(3.924, rel=1e-12)
    assert v.t_min == pytest.approx(9.81e-3, rel=1e-12)
    assert v.drag_linear == pytest.approx(0.4, rel=1e-12)
    assert v.drag_quadratic == pytest.approx(0.02, rel=1e-12)
    assert (v.omega_xy_max, v.omega_z_max) == (10.0, 2.0)
    still = vehicle_params(hand_params(), aero=False, omega_xy_max=6.0, omega_z_max=1.0)
    assert (still.drag_linear, still.drag_quadratic) == (0.0, 0.0)
    assert (still.omega_xy_max, still.omega_z_max) == (6.0, 1.0)


def test_rotorpy_allocation_is_quadmppi_gamma_with_rotors_reordered():
    """RotorPy's rotors (front-left, front-right, rear-right, rear-left) are quadmppi's Γ
    columns 3, 1, 4, 2 (PX4 order FR, RL, FL, RR; eq. 11)."""
    p = hand_params()
    a = RotorPyVehicle.from_params(p).f_to_TM
    gamma = vehicle_params(p).allocation
    assert np.allclose(a, gamma[:, [2, 0, 3, 1]], rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"Ixy": 1e-4}, r"quad_params\['Ixy'\] = 0.0001: must be 0"),
        ({"num_rotors": 6}, r"quad_params\['num_rotors'\] = 6: must be 4"),
        ({"rotor_directions": np.array([-1, 1, -1, 1])}, r"quad_params\['rotor_directions'\].*\(\+x, \+y\)"),
        ({"rotor_pos": {"r1": np.array([0.2, 0, 0]), "r2": np.array([0, -0.2, 0]), "r3": np.array([-0.2, 0, 0]),
                        "r4": np.array([0, 0.2, 0])}}, r"must be an X quad"),
        ({"k_eta": -1.0}, r"quad_params\['k_eta'\] = -1.0: must be a finite number > 0"),
        ({"rotor_speed_min": 3000.0}, r"rotor_speed_min'\] = 3000.0: must be < rotor_speed_max"),
        ({"rotor_speed_max": 200.0, "rotor_speed_min": 0.0}, r"t_max = .*four rotors must lift"),
    ],
)
def test_vehicle_params_rejects_bad_fields(changes, match):
    with pytest.raises(ValueError, match=match):
        vehicle_params(hand_params(**changes))


def test_vehicle_params_missing_key():
    p = hand_params()
    del p["k_m"]
    with pytest.raises(ValueError, match=r"key 'k_m' missing"):
        vehicle_params(p)


# ------------------------------------------------------------------ commands


def test_rate_setpoint_gives_the_requested_time_constant():
    w = np.array([0.5, -1.0, 0.0])
    w_mppi = np.array([1.5, 1.0, 0.2])
    # RotorPy's loop ω̇ = k_w (w_cmd − ω) with k_w = 2 1/s, asked for τ = 0.05 s: initial ω̇ = (w_mppi − ω)/τ
    w_cmd = rate_setpoint(w_mppi, w, k_w=2.0, time_constant=0.05)
    assert np.allclose(w_cmd, w + 10.0 * (w_mppi - w))
    assert np.allclose(2.0 * (w_cmd - w), (w_mppi - w) / 0.05)
    # a loop already that fast is left alone; a faster one is slowed to τ; None sends MPPI's rate
    assert np.allclose(rate_setpoint(w_mppi, w, k_w=20.0, time_constant=0.05), w_mppi)
    assert np.allclose(rate_setpoint(w_mppi, w, k_w=200.0, time_constant=0.05), w + 0.1 * (w_mppi - w))
    assert np.array_equal(rate_setpoint(w_mppi, w, k_w=2.0, time_constant=None), w_mppi)


def test_control_dict_at_hover_hand_worked():
    p = hand_params()
    rp = RotorPyVehicle.from_params(p)
    x = np.zeros(13)
    x[3] = 1.0
    out = control_dict(0.4 * G, np.zeros(3), x, rp, period=0.01)
    assert set(out) == {"cmd_motor_speeds", "cmd_motor_thrusts", "cmd_thrust", "cmd_moment", "cmd_q", "cmd_w",
                        "cmd_v", "cmd_acc"}
    assert np.allclose(out["cmd_motor_thrusts"], 0.981)  # m g / 4
    assert np.allclose(out["cmd_motor_speeds"], 1000.0)  # √(0.981 / 9.81e-7)
    assert np.allclose(out["cmd_moment"], 0.0)
    assert np.allclose(out["cmd_acc"], [0.0, 0.0, G])
    assert np.allclose(out["cmd_v"], 0.0)
    assert np.allclose(out["cmd_q"], [0.0, 0.0, 0.0, 1.0])


def test_control_dict_roll_command():
    """A roll-rate set point of 1 rad/s from rest: RotorPy's loop asks τ = J k_w (1, 0, 0) =
    (2e-3·2, 0, 0) N m, which the right rotors give by pushing harder than the left ones."""
    rp = RotorPyVehicle.from_params(hand_params())
    x = np.zeros(13)
    x[3] = 1.0
    out = control_dict(0.4 * G, np.array([1.0, 0.0, 0.0]), x, rp, period=0.01)
    assert np.allclose(out["cmd_moment"], [4e-3, 0.0, 0.0])
    t = out["cmd_motor_thrusts"]  # FL, FR, RR, RL
    assert np.isclose(t.sum(), 0.4 * G)
    # τx = Σ y_i T_i with y = ±0.2/√2: (T_FL + T_RL − T_FR − T_RR) 0.2/√2 = 4e-3
    assert np.isclose((t[0] + t[3] - t[1] - t[2]) * 0.2 / math.sqrt(2.0), 4e-3)
    # one period on, the attitude has turned 0.01 rad about x
    assert np.allclose(out["cmd_q"], [math.sin(0.005), 0.0, 0.0, math.cos(0.005)])


def test_suggested_config_keeps_relative_thrust_noise():
    p = hand_params()
    base = qm.MPPIConfig()
    cfg = suggested_config(p, base)
    # the thrust noise as a fraction of the hover thrust is the tuned default's (1.21 kg)
    assert math.sqrt(cfg.sigma[0]) / (0.4 * G) == pytest.approx(math.sqrt(base.sigma[0]) / (1.21 * G), rel=1e-12)
    # and so is the cost of a given fraction of hover thrust
    assert cfg.R[0] * (0.4 * G) ** 2 == pytest.approx(base.R[0] * (1.21 * G) ** 2, rel=1e-12)
    assert cfg.R_delta[0] * (0.4 * G) ** 2 == pytest.approx(base.R_delta[0] * (1.21 * G) ** 2, rel=1e-12)
    assert cfg.sigma[1:] == base.sigma[1:] and cfg.R[1:] == base.R[1:]
    assert cfg.observer.thrust_lag == 0.02  # τ_m
    assert cfg.observer.rate_time_constant == 0.03
    assert suggested_config(p, rate_time_constant=None).observer.rate_time_constant == 0.5  # 1/k_w


# ------------------------------------------------------------------ trajectories


class FlatCircle:
    """A RotorPy-style trajectory written here: a horizontal circle of radius r at height h,
    angular rate Ω, flat outputs as ``update(t)`` dicts (no yaw_ddot key, as some RotorPy
    trajectories)."""

    def __init__(self, r: float = 2.0, omega: float = 1.5, h: float = 1.0) -> None:
        self.r, self.om, self.h = r, omega, h
        self.freq = np.array([omega / (2 * math.pi), omega / (2 * math.pi), 0.0])

    def update(self, t: float) -> dict:
        r, w = self.r, self.om
        c, s = math.cos(w * t), math.sin(w * t)
        return {"x": np.array([r * c, r * s, self.h]), "x_dot": np.array([-r * w * s, r * w * c, 0.0]),
                "x_ddot": np.array([-r * w**2 * c, -r * w**2 * s, 0.0]),
                "x_dddot": np.array([r * w**3 * s, -r * w**3 * c, 0.0]),
                "x_ddddot": np.array([r * w**4 * c, r * w**4 * s, 0.0]), "yaw": 0.0, "yaw_dot": 0.0}


def test_rotorpy_trajectory_through_quadmppi_flatness():
    src = FlatCircle()
    traj = RotorPyTrajectory(src)
    assert traj.period == pytest.approx(2 * math.pi / 1.5)
    t = np.linspace(0.0, 4.0, 9)
    ref = traj.sample(t, mass=0.4)
    assert ref.state.shape == (9, 13)
    for i, ti in enumerate(t):
        f = src.update(ti)
        assert np.allclose(ref.p[i], f["x"]) and np.allclose(ref.v[i], f["x_dot"]) and np.allclose(ref.a[i], f["x_ddot"])
    # constant-speed circle: F = m √(g² + (r Ω²)²), thrust axis along a + g e_z, yaw rate 0 → ω_z = 0
    a_c = 2.0 * 1.5**2
    assert np.allclose(ref.thrust, 0.4 * math.hypot(G, a_c))
    zb = quat_to_rot(ref.q)[:, :, 2]
    tv = ref.a + [0.0, 0.0, G]
    assert np.allclose(zb, tv / np.linalg.norm(tv, axis=1, keepdims=True))
    assert RotorPyTrajectory(src, period=3.0).period == 3.0


def test_rotorpy_trajectory_bad_input():
    with pytest.raises(ValueError, match=r"must have RotorPy's update"):
        RotorPyTrajectory(object())
    with pytest.raises(ValueError, match=r"period = -1.0"):
        RotorPyTrajectory(FlatCircle(), period=-1.0)

    class Broken(FlatCircle):
        def update(self, t):
            return {**super().update(t), "x_ddot": np.array([0.0, np.inf, 0.0])}

    with pytest.raises(ValueError, match=r"flat_output\['x_ddot'\].*t = 0.0"):
        RotorPyTrajectory(Broken()).sample(0.0)


def test_quadmppi_trajectory_through_rotorpy_flat_outputs_and_back():
    circle = qm.trajectories.get("circle")
    fo = FlatOutputs(circle)
    assert as_trajectory(fo) is circle and as_trajectory(circle) is circle
    t = np.linspace(0.0, circle.period, 7)
    back = RotorPyTrajectory(fo, period=circle.period).sample(t, mass=0.5)
    ref = circle.sample(t, mass=0.5)
    assert np.allclose(back.state, ref.state, rtol=0, atol=1e-12)
    assert np.allclose(back.thrust, ref.thrust, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=r"must be a quadmppi Trajectory"):
        FlatOutputs(FlatCircle())

    class Partial(FlatCircle):
        def update(self, t):
            return {k: v for k, v in super().update(t).items() if k != "x_ddddot"}

    with pytest.raises(ValueError, match=r"key 'x_ddddot' missing"):
        RotorPyTrajectory(Partial()).sample(0.0)


def test_initial_state_sits_on_the_reference():
    p = hand_params()
    s = initial_state(FlatCircle(), p)
    assert np.allclose(s["x"], [2.0, 0.0, 1.0]) and np.allclose(s["v"], [0.0, 3.0, 0.0])
    # rotors at the speed that gives the reference thrust: 4 k_eta Ω² = m √(g² + a²)
    assert np.allclose(4 * p["k_eta"] * s["rotor_speeds"] ** 2, 0.4 * math.hypot(G, 4.5))
    assert np.allclose(Rotation.from_quat(s["q"]).apply([0, 0, 1]) @ [1.0, 0.0, 0.0], -4.5 / math.hypot(G, 4.5))


# ------------------------------------------------------------------ against RotorPy itself


@pytest.fixture(scope="module")
def rotorpy():
    return pytest.importorskip("rotorpy", reason=ROTORPY_REASON)


def test_rotorpy_frames_agree(rotorpy):
    """RotorPy's own kinematics and wrench, fed through the conversions, are quadmppi's."""
    from rotorpy.vehicles.multirotor import Multirotor, quat_dot

    rng = np.random.default_rng(4)
    for q in random_quats(20, seed=5):
        w = rng.normal(size=3)
        ours = np.array(quat_rate(*q, *w))
        theirs = quat_from_rotorpy(quat_dot(quat_to_rotorpy(q), w))
        assert np.allclose(theirs, ours, atol=1e-12)
    # RotorPy's weight points along −z and its rotors push along body +z: at the hover rotor speed,
    # level, without aerodynamics, the vehicle does not accelerate.
    p = hand_params()
    veh = Multirotor(p, aero=False)
    st = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
          "wind": np.zeros(3), "rotor_speeds": np.full(4, 1000.0)}
    sdot = veh._s_dot_fn(0.0, Multirotor._pack_state(st), np.full(4, 1000.0))
    assert np.allclose(sdot[3:6], 0.0, atol=1e-12)
    assert np.allclose(veh.f_to_TM, RotorPyVehicle.from_params(p).f_to_TM)


def test_control_dict_is_what_rotorpy_computes_for_ctbr(rotorpy):
    from rotorpy.vehicles.multirotor import Multirotor

    p = hand_params()
    veh = Multirotor(p, control_abstraction="cmd_ctbr")
    rp = RotorPyVehicle.from_params(p)
    q = random_quats(1, seed=7)[0]
    x = np.concatenate([[0.0, 0.0, 1.0], q, [0.3, -0.2, 0.1], [0.4, -0.5, 0.2]])
    out = control_dict(4.5, np.array([1.0, 0.5, -0.3]), x, rp, period=0.01)
    speeds = veh.get_cmd_motor_speeds(state_to_rotorpy(x), out)
    assert np.allclose(speeds, out["cmd_motor_speeds"], rtol=1e-12)


RADIUS = 1.0


@pytest.fixture(scope="module")
def flight(rotorpy):
    """MPPI (K = 1024) flying RotorPy's circle on RotorPy's Hummingbird for 4 s, aerodynamics on."""
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    traj = ThreeDCircularTraj(center=np.array([0.0, 0.0, 1.0]), radius=np.array([RADIUS, RADIUS, 0.0]),
                              freq=np.array([0.3, 0.3, 0.0]))
    ctrl = MPPIRotorPyController(quad_params, traj, suggested_config(quad_params).replace(K=1024))
    commands = []
    update = ctrl.update

    def recording(t, state, flat):
        out = update(t, state, flat)
        commands.append((ctrl.last_command.thrust, ctrl.last_command.body_rates.copy()))
        return out

    ctrl.update = recording
    vehicle = Multirotor(quad_params, initial_state=initial_state(traj, quad_params),
                         control_abstraction="cmd_ctbr", aero=True)
    res = Environment(vehicle=vehicle, controller=ctrl, trajectory=traj, sim_rate=100).run(t_final=4.0,
                                                                                           terminate=False)
    return ctrl, res, commands


def test_mppi_flies_rotorpy_circle(flight):
    ctrl, res, commands = flight
    assert res["exit"].name == "TIMEOUT"  # ran to the end: no fly-away, over-speed or NaN exit
    x = res["state"]["x"]
    assert res["time"][-1] >= 4.0 - 1e-6 and np.all(np.isfinite(x))
    err = np.linalg.norm(x - res["flat"]["x"], axis=1)
    assert err.mean() < 0.1 * RADIUS, f"mean error {err.mean():.3f} m"
    assert err.max() < 0.25 * RADIUS, f"max error {err.max():.3f} m"
    v = ctrl.vehicle
    thrust = np.array([c[0] for c in commands])
    rates = np.array([c[1] for c in commands])
    assert np.all((thrust >= v.thrust_min) & (thrust <= v.thrust_max))
    assert np.all(np.abs(rates[:, :2]) <= v.omega_xy_max) and np.all(np.abs(rates[:, 2]) <= v.omega_z_max)
    assert np.allclose(res["control"]["cmd_thrust"], thrust)


def test_reference_mismatch_is_refused(flight):
    ctrl, res, _ = flight
    st = {k: res["state"][k][0] for k in ("x", "v", "q", "w")}
    with pytest.raises(ValueError, match=r"flat_output\['x'\] at t = 0 s is 5 m from"):
        ctrl.update(0.0, st, {"x": res["flat"]["x"][0] + [5.0, 0.0, 0.0]})
