"""The bridge's conversions against hand-worked cases and exact round trips: frames (NED/FRD ↔
ENU/FLU), the thrust map, the vehicle file, the estimate's extrapolation, the lead-in."""
import math

import numpy as np
import pytest

import quadmppi as qm
from quadmppi.bridge import Airframe, ThrustMap, frames, parse_url
from quadmppi.bridge.offboard import BridgeConfig, extrapolate
from quadmppi.reference.leadin import LeadIn
from quadmppi.sitl import px4

S = math.sqrt(0.5)


def _q_axis(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * axis)])


def _same_attitude(a, b, tol=1e-12):
    return min(np.abs(a - b).max(), np.abs(a + b).max()) < tol


def _random_unit(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_vectors_swap_axes_and_are_their_own_inverse():
    assert np.array_equal(frames.world_vector([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])  # east, north, up → N, E, D
    assert np.array_equal(frames.body_vector([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])  # forward, left, up → F, R, D
    v = np.random.default_rng(0).normal(size=(50, 3))
    assert np.array_equal(frames.world_vector(frames.world_vector(v)), v)
    assert np.array_equal(frames.body_vector(frames.body_vector(v)), v)


def test_level_vehicle_facing_east_is_yaw_90_in_ned():
    # ENU identity: body x along east. In NED that is a yaw of +90° (east of north), body z down.
    assert _same_attitude(frames.attitude([1.0, 0.0, 0.0, 0.0]), np.array([S, 0.0, 0.0, S]))


def test_a_90_degree_yaw():
    # ENU yaw +90° (nose north) is NED's identity attitude
    assert _same_attitude(frames.attitude(_q_axis([0, 0, 1], math.pi / 2)), np.array([1.0, 0.0, 0.0, 0.0]))
    assert frames.yaw(math.pi / 2) == pytest.approx(0.0)
    assert frames.yaw(0.0) == pytest.approx(math.pi / 2)
    assert frames.yaw(math.pi) == pytest.approx(-math.pi / 2)


def test_a_30_degree_roll():
    # FLU roll +30° (about forward x: the left side up, the right side down) facing east is, in
    # FRD, a roll of +30° (right wing down) after NED yaw 90°: q = q_z(90°) ⊗ q_x(30°).
    c45, s45, c15, s15 = math.cos(math.pi / 4), math.sin(math.pi / 4), math.cos(math.pi / 12), math.sin(math.pi / 12)
    expected = np.array([c45 * c15, c45 * s15, s45 * s15, s45 * c15])
    assert _same_attitude(frames.attitude(_q_axis([1, 0, 0], math.pi / 6)), expected)
    # the same vehicle's right wing (FLU −y, FRD +y) points down-south-ish: R' e_y has a positive down part
    R = px4.rotation(expected)
    assert R[2, 1] == pytest.approx(math.sin(math.pi / 6))


def test_attitude_round_trip_and_the_two_implementations_agree():
    rng = np.random.default_rng(1)
    for q in _random_unit(rng, 200):
        q_ned = frames.attitude(q)
        assert _same_attitude(frames.attitude(q_ned), q / np.linalg.norm(q), 1e-12)
        # the simulated vehicle converts through matrices, written apart: they must agree
        R_ned = px4.P_WORLD @ px4.rotation(q) @ px4.P_BODY
        assert _same_attitude(px4.quaternion(R_ned), q_ned, 1e-12)
        assert np.allclose(frames.rotate(q_ned, [1.0, 2.0, 3.0]), R_ned @ [1.0, 2.0, 3.0], atol=1e-12)


def test_state_round_trip():
    rng = np.random.default_rng(2)
    for _ in range(50):
        x = np.concatenate([rng.normal(size=3), _random_unit(rng, 1)[0], rng.normal(size=6)])
        if x[3] < 0:
            x[3:7] *= -1
        back = frames.state_from_ned(*frames.state_to_ned(x))
        assert np.allclose(back, x, atol=1e-12)
        ned = px4.to_ned(x)  # the vehicle's view: body-frame twist as ODOMETRY carries it
        assert np.allclose(px4.rotation(ned["q"]) @ ned["velocity_body"], ned["velocity"], atol=1e-12)


def test_yaw_wraps_into_half_open_interval():
    for psi in np.linspace(-10, 10, 101):
        out = frames.yaw(psi)
        assert -math.pi < out <= math.pi
        assert math.isclose(math.cos(out), math.cos(math.pi / 2 - psi), abs_tol=1e-12)
        assert math.isclose(math.sin(out), math.sin(math.pi / 2 - psi), abs_tol=1e-12)


# -- thrust map ------------------------------------------------------------------------------

def test_hover_throttle_hand_worked():
    # 1.5 kg, 4 rotors of 10 N, f = 0.5: r = 1.5·9.81/40 = 0.367875, u = −0.5 + √(0.25 + 2r) = 0.492849
    m = ThrustMap(rotor_thrust_max=10.0, thr_mdl_fac=0.5)
    assert m.throttle(1.5 * 9.81) == pytest.approx(-0.5 + math.sqrt(0.25 + 2 * 0.367875), abs=1e-12)
    assert m.throttle(1.5 * 9.81) == pytest.approx(0.492849, abs=1e-6)
    lin = ThrustMap(rotor_thrust_max=10.0, thr_mdl_fac=0.0)
    assert lin.throttle(1.5 * 9.81) == pytest.approx(0.367875)
    quad = ThrustMap(rotor_thrust_max=10.0, thr_mdl_fac=1.0)
    assert quad.throttle(1.5 * 9.81) == pytest.approx(math.sqrt(0.367875))


@pytest.mark.parametrize("f", [0.0, 1e-9, 0.3, 0.7, 1.0])
def test_thrust_map_round_trip(f):
    m = ThrustMap(rotor_thrust_max=9.0, thr_mdl_fac=f)
    for F in np.linspace(0.0, m.thrust_limit, 41):
        assert m.thrust(m.throttle(F)) == pytest.approx(F, abs=1e-9)
    for u in np.linspace(0.0, 1.0, 41):
        assert m.throttle(m.thrust(u)) == pytest.approx(u, abs=1e-9)
    assert m.throttle(2 * m.thrust_limit) == 1.0 and m.throttle(-1.0) == 0.0  # clipped, never out of [0, 1]


def test_calibrations():
    assert ThrustMap.calibrated(rotor_constant=1e-5, rotor_speed_max=1000.0).rotor_thrust_max == pytest.approx(10.0)
    m = ThrustMap.calibrated(hover_throttle=0.4, mass=1.5, thr_mdl_fac=0.3)
    assert m.throttle(1.5 * 9.81) == pytest.approx(0.4, abs=1e-12)  # calibrated: hover is at the hover throttle
    with pytest.raises(ValueError, match="hover_throttle = 1.2"):
        ThrustMap.calibrated(hover_throttle=1.2, mass=1.0)
    with pytest.raises(ValueError, match="not both"):
        ThrustMap.calibrated(hover_throttle=0.4, mass=1.0, rotor_constant=1e-5, rotor_speed_max=1e3)


def test_battery_compensation_restores_the_thrust_of_a_sagging_pack():
    # with f = 1 (thrust ∝ (throttle · V)², the plant battery's law) the compensated throttle gives
    # the calibrated thrust at any voltage within the clamp
    m = ThrustMap(rotor_thrust_max=10.0, thr_mdl_fac=1.0, battery_compensation=True, voltage_reference=16.8)
    F = 15.0
    for V in (16.8, 15.5, 14.0, 13.0):
        u = m.throttle(F, V)
        actual = 4 * 10.0 * (u * V / 16.8) ** 2  # the rotors at this throttle and voltage
        assert actual == pytest.approx(F, rel=1e-12)
        assert m.thrust(u, V) == pytest.approx(F, rel=1e-12)
    assert m.throttle(F, 20.0) == pytest.approx(m.throttle(F))  # above V_ref: no negative compensation
    assert m.throttle(F, 5.0) == pytest.approx(m.throttle(F) * 1.3)  # clamped at 1.3 like PX4
    assert ThrustMap(battery_compensation=False).throttle(F, 12.0) == ThrustMap().throttle(F)


def test_thrust_map_rejects_bad_fields():
    with pytest.raises(ValueError, match="thr_mdl_fac = 1.5"):
        ThrustMap(thr_mdl_fac=1.5)
    with pytest.raises(ValueError, match="rotor_thrust_max = -1"):
        ThrustMap(rotor_thrust_max=-1)
    with pytest.raises(ValueError, match="rotors = 0"):
        ThrustMap(rotors=0)


# -- the vehicle file ------------------------------------------------------------------------

def test_vehicle_file_round_trip_and_both_readers_agree(tmp_path):
    path = tmp_path / "quad.toml"
    path.write_text('description = "test quad"\npreset = "paper_real"\n[vehicle]\nmass = 1.5\n'
                    '[thrust_map]\nthr_mdl_fac = 0.3\nhover_throttle = 0.42\nbattery_compensation = true\n')
    a = Airframe.load(path)
    assert a.vehicle.mass == 1.5 and a.thrust_map.battery_compensation
    assert a.thrust_map.throttle(1.5 * a.vehicle.gravity) == pytest.approx(0.42)
    a.save(tmp_path / "again.toml")
    assert Airframe.load(tmp_path / "again.toml") == a
    # the simulated vehicle reads the same file on its own and finds the same rotors
    vehicle, motors, unused = px4.read_vehicle_file(path)
    assert vehicle == a.vehicle
    assert motors.rotor_thrust_max == pytest.approx(a.thrust_map.rotor_thrust_max)
    assert unused == ["battery_compensation"]
    assert motors.thrust(0.42) == pytest.approx(1.5 * a.vehicle.gravity)


@pytest.mark.parametrize("text, match", [
    ("[thrust_map]\nbogus = 1\n", "thrust_map.bogus: unknown field"),
    ("[thrust_map]\nthr_mdl_fac = 2.0\n", r"thrust_map.thr_mdl_fac = 2.0"),
    ("[vehicle]\nmass = -1\n", r"vehicle.mass = -1"),
    ("preset = \"huge\"\n", "preset = 'huge'"),
    ("[thrust_map]\nrotor_thrust_max = 5.0\nhover_throttle = 0.3\n", "not both"),
    ("[motors]\n", "motors: unknown table"),
    ("this is = not toml\n", "not valid TOML"),
])
def test_vehicle_file_errors_name_the_field(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        Airframe.load(path)


def test_default_airframe_maps_hover_to_the_hover_share_of_t_max():
    a = Airframe.default()
    v = a.vehicle
    assert a.thrust_map.throttle(v.hover_thrust) == pytest.approx(v.hover_thrust / (4 * v.t_max))


# -- link URLs, the config ---------------------------------------------------------------------

@pytest.mark.parametrize("url, out", [
    ("udpin://0.0.0.0:14540", ("in", "0.0.0.0", 14540)), ("udpin:127.0.0.1:14541", ("in", "127.0.0.1", 14541)),
    ("udp://:14540", ("in", "0.0.0.0", 14540)), ("udpout://127.0.0.1:14580", ("out", "127.0.0.1", 14580)),
])
def test_parse_url(url, out):
    assert parse_url(url) == out


@pytest.mark.parametrize("url", ["tcp://1.2.3.4:5760", "udpin://0.0.0.0", "udpin://0.0.0.0:0", "serial:/dev/ttyUSB0",
                                 "udpout://:14580", "udpin://0.0.0.0:70000"])
def test_parse_url_rejects(url):
    with pytest.raises(ValueError, match="connect = "):
        parse_url(url)


def test_bridge_config_validation():
    with pytest.raises(ValueError, match="hand_back = 'park'"):
        BridgeConfig(hand_back="park")
    with pytest.raises(ValueError, match="stale_after = 0"):
        BridgeConfig(stale_after=0)
    with pytest.raises(ValueError, match="stale_abort"):
        BridgeConfig(stale_after=0.2, stale_abort=0.1)


# -- extrapolation of an estimate ------------------------------------------------------------

def test_extrapolate_is_exact_for_free_fall_and_hover():
    veh = qm.VehicleParams.paper_sim()
    x = np.zeros(13)
    x[3] = 1.0
    x[7:10] = [3.0, 0.0, 0.0]
    dt = 0.004
    # no thrust: a = −g e_z − (k₁/m) v, exact to second order
    out = extrapolate(x, dt, 0.0, veh)
    a = np.array([-veh.drag_linear / veh.mass * 3.0, 0.0, -veh.gravity])
    assert np.allclose(out[0:3], x[0:3] + x[7:10] * dt + 0.5 * a * dt * dt, atol=1e-15)
    assert np.allclose(out[7:10], x[7:10] + a * dt, atol=1e-15)
    # hover thrust at rest: stays where it is
    x[7:10] = 0.0
    assert np.allclose(extrapolate(x, dt, veh.hover_thrust, veh)[0:10], x[0:10], atol=1e-15)
    # a yaw rate of 1 rad/s for 0.1 s: yawed 0.1 rad
    x[10:13] = [0.0, 0.0, 1.0]
    q = extrapolate(x, 0.1, veh.hover_thrust, veh)[3:7]
    assert _same_attitude(q, _q_axis([0, 0, 1], 0.1), 1e-12)
    assert np.array_equal(extrapolate(x, 0.0, 0.0, veh), x)


# -- the lead-in -----------------------------------------------------------------------------

def test_lead_in_starts_at_rest_and_joins_the_base_exactly():
    base = qm.trajectories.get("circle")
    start = np.array([8.0, -1.0, 0.0])
    L = LeadIn(base, start, start_yaw=1.0, loops=1.0)
    p, v, a, j, s, yaw, yr, ya = L.flat(np.array([0.0]))
    assert np.allclose(p[0], start) and np.allclose(v[0], 0) and np.allclose(a[0], 0) and np.allclose(j[0], 0)
    assert yaw[0] == pytest.approx(1.0) and yr[0] == 0.0
    # after the lead the base runs at its own speed, shifted by τ(lead) = T_r / 2
    t = L.lead + np.linspace(0.0, 3.0, 7)
    got, want = L.flat(t), base.flat(t - L.lead + 0.5 * L.ramp)
    for g, w in zip(got, want):
        assert np.allclose(g, w, atol=1e-12)
    # the joins are smooth: v, a, j are the derivatives of p, v, a everywhere (no jump)
    tt = np.arange(0.0, L.lead + 1.0, 1e-4)
    f = L.flat(tt)
    for k in (1, 2, 3):
        num = np.gradient(f[k - 1], tt, axis=0)
        scale = max(1.0, np.abs(f[k]).max())
        assert np.abs(num - f[k])[2:-2].max() < 1e-3 * scale
    assert L.period == pytest.approx(L.lead + base.period)
    # the ramp's tangential acceleration stays near its limit (4 m/s² by default)
    assert np.linalg.norm(f[2], axis=1).max() < 4.0 + base.max_accel()


def test_lead_in_without_transfer_when_already_at_the_start():
    base = qm.trajectories.get("circle")
    p0 = base.flat(np.zeros(1))[0][0]
    L = LeadIn(base, p0, start_yaw=float(base.flat(np.zeros(1))[5][0]))
    assert L.transfer == 0.0 and L.lead == L.ramp
