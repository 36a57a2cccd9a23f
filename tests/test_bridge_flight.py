"""The bridge against the simulated vehicle over real UDP sockets: a lock-step MPPI flight, the
hand-back, PX4's offboard-loss failsafe when the bridge just stops, the estimate paths of the
link, the deadline fallback (`MPPIController.planned`), and MAVSDK as a client nobody here wrote."""
import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

import quadmppi as qm
from quadmppi.bridge import Airframe, BridgeConfig, MavlinkLink, OffboardBridge
from quadmppi.bridge.link import estimate_from_odometry
from quadmppi.sitl import Endpoint, SitlParams, SitlServer
from quadmppi.sitl import px4


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def mppi():
    return qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig())


def _pair(lockstep: bool, start=(10.17, 0.0, 0.0)):
    port = _free_port()
    link = MavlinkLink(f"udpin://127.0.0.1:{port}")
    sitl = SitlServer(SitlParams(start=start), links=(Endpoint(("127.0.0.1", 0), ("127.0.0.1", port)),),
                      lockstep=lockstep).start()
    return link, sitl


def test_bridge_flies_the_lockstep_sitl_for_3_s(mppi):
    traj = qm.trajectories.get("circle")
    link, sitl = _pair(lockstep=True)
    said = []
    try:
        bridge = OffboardBridge(link, Airframe.default(), BridgeConfig(lockstep=True), log=said.append)
        log = bridge.fly(mppi, traj, loops=1, duration=3.0)
        t_back = time.monotonic()
        assert log.outcome == "completed" and len(log) == 300
        # the lead-in climbs 3 m from the pad to the circle's height: the estimate follows the reference
        err = log.position_error
        assert err.mean() < 0.02 and err.max() < 0.1
        assert log.state[-1, 2] > 1.0  # it did climb
        # the vehicle's truth agrees with what the bridge logged (nominal plant: exact estimates)
        assert abs(sitl.vehicle.state[2] - log.state[-1, 2]) < 0.05
        # every period is accounted for: met, missed (and counted) or stale
        missed = np.nansum(log.deadline_missed)
        assert log.metrics()["deadline_misses"] == missed
        assert np.all(np.isin(log.deadline_missed[np.isfinite(log.deadline_missed)], (0.0, 1.0)))
        assert np.all(np.abs(log.command[:, 1:3]) <= mppi.vehicle.omega_xy_max + 1e-9)
        # hand-back: the vehicle holds (its own mode, as its heartbeat says) within 1 s of the bridge's exit
        assert link.wait(lambda l: px4.split_mode(l.heartbeat.custom_mode) == (px4.AUTO, px4.AUTO_LOITER), 1.0)
        assert time.monotonic() - t_back < 1.0
        assert sitl.vehicle.mode_name == "AUTO.LOITER"
        assert any("handed back" in s for s in said)
        # provenance: the controller flown and the bridge's settings, no plant (a real vehicle)
        prov = log.provenance_dict()
        assert prov["controller"]["config"]["K"] == mppi.config.K and prov["bridge"]["lockstep"] is True
        assert prov["plant"] is None and prov["airframe"]["vehicle"]["mass"] == mppi.vehicle.mass
    finally:
        sitl.stop()
        link.close()


def test_a_bridge_that_just_stops_leaves_the_vehicle_to_px4s_failsafe(mppi):
    traj = qm.trajectories.get("circle")
    link, sitl = _pair(lockstep=False)
    try:
        bridge = OffboardBridge(link, Airframe.default(), BridgeConfig(hand_back="none"), log=lambda s: None)
        bridge.fly(mppi, traj, loops=1, duration=1.0)
        t_stop = sitl.vehicle.t
        assert sitl.vehicle.mode_name == "OFFBOARD"
        deadline = time.monotonic() + 1.0  # the failsafe holds within 1 s: COM_OF_LOSS_T = 0.5 s
        while time.monotonic() < deadline and sitl.vehicle.mode_name == "OFFBOARD":
            time.sleep(0.01)
        assert sitl.vehicle.mode_name == "AUTO.LOITER"
        t_fail = [t for t, what in sitl.vehicle.events if what.startswith("failsafe")][-1]
        assert 0.45 <= t_fail - t_stop <= 0.56
    finally:
        sitl.stop()
        link.close()


def test_stop_event_ends_the_flight_and_hands_back(mppi):
    link, sitl = _pair(lockstep=False)
    stop = threading.Event()
    try:
        bridge = OffboardBridge(link, Airframe.default(), BridgeConfig(), log=lambda s: None)
        threading.Thread(target=lambda: (link.wait(lambda l: l.heartbeat is not None and px4.split_mode(
            l.heartbeat.custom_mode)[0] == px4.OFFBOARD, 30.0), time.sleep(1.0), stop.set()), daemon=True).start()
        log = bridge.fly(mppi, qm.trajectories.get("circle"), loops=1, stop=stop)
        assert log.outcome == "stopped" and 0.5 < log.t[-1] < 3.0
        assert sitl.vehicle.mode_name == "AUTO.LOITER"
    finally:
        sitl.stop()
        link.close()


def test_no_vehicle_is_a_clear_error():
    with MavlinkLink(f"udpin://127.0.0.1:{_free_port()}") as link:
        with pytest.raises(ConnectionError, match="no vehicle heartbeat"):
            OffboardBridge(link, config=BridgeConfig(connect_timeout=0.3)).connect()


def test_link_combines_local_position_and_attitude_when_there_is_no_odometry():
    with MavlinkLink(f"udpin://127.0.0.1:{_free_port()}") as link:
        mav = mavlink.MAVLink(None, 1, 1)
        s = math.sqrt(0.5)
        # NED: 1 m north, 2 m east, 3 m up; moving east at 4 m/s; level facing east; yaw rate 0.5 rad/s (FRD)
        lp = mavlink.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.0, 4.0, 0.0)
        aq = mavlink.MAVLink_attitude_quaternion_message(1005, s, 0.0, 0.0, s, 0.0, 0.0, 0.5, [0, 0, 0, 0])
        with link._cond:
            link._handle(lp, 1.0)
            link._handle(aq, 1.0)
        e = link.estimate
        assert e.source.startswith("LOCAL_POSITION_NED") and e.vehicle_time == pytest.approx(1.0)
        assert np.allclose(e.state[0:3], [2.0, 1.0, 3.0])  # ENU
        assert np.allclose(e.state[3:7], [1.0, 0.0, 0.0, 0.0])  # level, facing east = ENU identity
        assert np.allclose(e.state[7:10], [4.0, 0.0, 0.0])
        assert np.allclose(e.state[10:13], [0.0, 0.0, -0.5])  # FRD yaw rate + = FLU −
        del mav


def test_odometry_twist_in_body_and_in_local_frames():
    s = math.sqrt(0.5)
    # facing east (NED yaw 90°) and flying forward at 3 m/s: body FRD twist (3, 0, 0) = NED (0, 3, 0)
    base = dict(time_usec=2_000_000, frame_id=mavlink.MAV_FRAME_LOCAL_NED, x=0.0, y=0.0, z=-1.0, q=[s, 0, 0, s],
                rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0, pose_covariance=[math.nan] * 21,
                velocity_covariance=[math.nan] * 21, reset_counter=0, estimator_type=0, quality=100)
    body = mavlink.MAVLink_odometry_message(child_frame_id=mavlink.MAV_FRAME_BODY_FRD, vx=3.0, vy=0.0, vz=0.0, **base)
    local = mavlink.MAVLink_odometry_message(child_frame_id=mavlink.MAV_FRAME_LOCAL_NED, vx=0.0, vy=3.0, vz=0.0, **base)
    for msg in (body, local):
        e = estimate_from_odometry(msg, 0.0)
        assert np.allclose(e.state[7:10], [3.0, 0.0, 0.0], atol=1e-6)  # ENU: east
        assert e.vehicle_time == pytest.approx(2.0)
    odd = mavlink.MAVLink_odometry_message(child_frame_id=mavlink.MAV_FRAME_MISSION, vx=0.0, vy=3.0, vz=0.0, **base)
    assert estimate_from_odometry(odd, 0.0) is None


def test_planned_is_the_nominal_advanced_in_time(mppi):
    traj = qm.trajectories.get("circle")
    x = traj.sample(np.zeros(1)).state[0]
    mppi.reset(x, 0.0)
    cmd = mppi.step(0.0, x, traj)
    again = mppi.planned(0.0, x)
    assert again.thrust == pytest.approx(cmd.thrust) and np.allclose(again.body_rates, cmd.body_rates)
    dt = mppi.config.dt
    later = mppi.planned(dt, x)
    u1 = mppi.state.nominal[1]
    want = mppi._output(x, u1)
    assert later.thrust == pytest.approx(want.thrust) and np.allclose(later.body_rates, want.body_rates)
    beyond = mppi.planned(10.0, x)  # past the horizon: the last input, still within limits
    v = mppi.vehicle
    assert v.thrust_min <= beyond.thrust <= v.thrust_max
    bad = x.copy()
    bad[0] = math.nan
    assert math.isfinite(mppi.planned(0.0, bad).thrust)  # a NaN state gives the safe command, never NaN


def test_flight_log_keeps_the_bridge_columns(tmp_path):
    n = 5
    log = qm.sim.FlightLog(t=np.arange(n) * 0.01, state=np.zeros((n, 13)), reference=np.zeros((n, 13)),
                           command=np.zeros((n, 4)), compute_time=np.zeros(n), trajectory="x", controller="y",
                           loops=1, period=1.0, diverged=False, wall_time=1.0, collisions=0,
                           deadline_missed=[0, 1, 0, np.nan, 0], estimate_age=np.full(n, 0.002), lead_in=0.02,
                           outcome="stopped")
    assert log.metrics()["deadline_misses"] == 1
    back = qm.sim.FlightLog.load(log.save(tmp_path / "log.npz"))
    assert back == log and back.lead_in == 0.02 and back.outcome == "stopped"
    assert len(log.since(0.02)) == 3
    # a log written before these columns existed still loads
    data = dict(np.load(tmp_path / "log.npz"))
    for k in ("deadline_missed", "estimate_age", "estimated", "lead_in", "outcome"):
        data.pop(k)
    np.savez(tmp_path / "old.npz", **data)
    old = qm.sim.FlightLog.load(tmp_path / "old.npz")
    assert old.outcome == "completed" and np.all(np.isnan(old.deadline_missed))


def test_mavsdk_arms_the_sitl_and_flies_attitude_rates():
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python (pip install mavsdk>=4.1, in the test extra) "
                                                  "is not installed")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import AttitudeRate, Offboard
    from mavsdk.plugins.telemetry import Telemetry

    port = _free_port()
    sitl = SitlServer(SitlParams(start=(0.0, 0.0, 0.0)),
                      links=(Endpoint(("127.0.0.1", 0), ("127.0.0.1", port)),)).start()
    m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    try:
        assert m.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
        system = m.first_autopilot(10.0)
        assert system is not None
        action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)
        deadline = time.monotonic() + 5.0
        while telemetry.position().latitude_deg != pytest.approx(47.397742, abs=1e-6) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert telemetry.position().relative_altitude_m == pytest.approx(0.0, abs=0.01)
        action.arm()
        assert sitl.vehicle.armed
        v = sitl.vehicle.vehicle
        hover = v.mass * v.gravity / (4 * sitl.vehicle.params.motors.rotor_thrust_max)
        # climb at 1.25 × hover throttle while yawing right at 30°/s
        offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, 1.25 * hover))
        offboard.start()
        assert sitl.vehicle.mode_name == "OFFBOARD"
        yaw0 = telemetry.attitude_euler().yaw_deg
        t0 = sitl.vehicle.t
        time.sleep(3.0)
        assert sitl.vehicle.mode_name == "OFFBOARD"  # MAVSDK kept streaming: the heartbeat showed OFFBOARD
        dt = sitl.vehicle.t - t0
        yaw1 = telemetry.attitude_euler().yaw_deg
        turned = (yaw1 - yaw0) % 360.0
        assert turned == pytest.approx(30.0 * dt, abs=12.0)  # as commanded (NED yaw grows clockwise)
        # net upward 0.25 g from rest: z ≈ ½ (0.25 g) t², less the motor lag and drag
        z = sitl.vehicle.state[2]
        assert 0.5 * 0.25 * 9.81 * (dt - 0.3) ** 2 * 0.8 < z < 0.5 * 0.25 * 9.81 * dt ** 2
        assert telemetry.position().relative_altitude_m == pytest.approx(z, abs=0.3)
        offboard.stop()  # DO_SET_MODE to hold, acknowledged
        assert sitl.vehicle.mode_name == "AUTO.LOITER"
    finally:
        m.destroy()
        sitl.stop()
