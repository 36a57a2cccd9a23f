"""The simulated PX4 vehicle: its modes, the offboard-loss failsafe, the hold, and its MAVLink
endpoint over real UDP sockets (spoken to with raw pymavlink, not with the bridge)."""
import math
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadmppi.sitl import Endpoint, MotorCurve, SimVehicle, SitlParams, SitlServer
from quadmppi.sitl import px4
from quadmppi.sitl.vehicle import ACCEPTED, DENIED, TEMPORARILY_REJECTED, UNSUPPORTED

HOVER = "hover"


def _hover_throttle(v: SimVehicle) -> float:
    return v.vehicle.mass * v.vehicle.gravity / (4 * v.params.motors.rotor_thrust_max)  # linear motor curve


def _airborne(start=(0.0, 0.0, 0.0)) -> SimVehicle:
    """Armed and climbed to 2.5 m above the pad, holding."""
    v = SimVehicle(SitlParams(start=start))
    assert v.arm(True) == ACCEPTED
    assert v.set_mode(px4.AUTO, px4.AUTO_TAKEOFF) == ACCEPTED
    v.advance(4.0)
    return v


def test_boots_disarmed_on_the_pad_and_does_not_move():
    v = SimVehicle(SitlParams(start=(1.0, 2.0, 0.5)))
    v.advance(0.5)
    assert not v.armed and v.landed and v.mode_name == "AUTO.LOITER"
    assert np.allclose(v.state[0:3], [1.0, 2.0, 0.5])
    v.arm(True)
    v.advance(0.5)  # armed in hold on the pad: rests there (the ground carries it)
    assert abs(v.state[2] - 0.5) < 0.01 and v.landed


def test_takeoff_climbs_to_the_takeoff_altitude_and_holds():
    v = _airborne()
    assert v.state[2] == pytest.approx(2.5, abs=0.1)
    assert np.linalg.norm(v.state[7:10]) < 0.1
    assert not v.landed


def test_offboard_needs_a_live_setpoint_stream():
    v = _airborne()
    assert v.set_mode(px4.OFFBOARD) == TEMPORARILY_REJECTED
    v.offboard_setpoint(mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE, [1, 0, 0, 0], [0, 0, 0], _hover_throttle(v))
    assert v.set_mode(px4.OFFBOARD) == ACCEPTED
    assert v.mode_name == "OFFBOARD"


def test_offboard_setpoint_goes_through_the_motor_curve_and_frd_rates():
    v = _airborne()
    u = _hover_throttle(v)
    # FRD yaw rate +0.5 rad/s (clockwise seen from above) is FLU −0.5 rad/s
    v.offboard_setpoint(mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE, [1, 0, 0, 0], [0.0, 0.0, 0.5], u)
    v.set_mode(px4.OFFBOARD)
    f, w, q = v.setpoint
    assert f == pytest.approx(v.vehicle.mass * v.vehicle.gravity) and q is None
    assert np.allclose(w, [0.0, 0.0, -0.5])
    yaw0 = math.atan2(2 * v.state[3] * v.state[6], 1 - 2 * v.state[6] ** 2)
    z0 = v.state[2]
    for _ in range(40):  # 0.4 s with the stream alive
        v.offboard_setpoint(mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE, [1, 0, 0, 0], [0.0, 0.0, 0.5], u)
        v.advance(0.01)
    yaw1 = math.atan2(2 * v.state[3] * v.state[6], 1 - 2 * v.state[6] ** 2)
    dyaw = (yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi
    assert dyaw == pytest.approx(-0.5 * 0.4, abs=0.05)  # turned right, at the commanded rate less the loop's lag
    assert abs(v.state[2] - z0) < 0.05  # hover throttle holds the altitude


def test_offboard_loss_fails_safe_to_hold_after_the_timeout():
    v = _airborne()
    u = _hover_throttle(v)
    v.offboard_setpoint(mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE, [1, 0, 0, 0], [0.0, 0.0, 0.0], u)
    v.set_mode(px4.OFFBOARD)
    t_last = v.t
    v.advance(0.49)
    assert v.mode_name == "OFFBOARD"
    v.advance(0.03)
    assert v.mode_name == "AUTO.LOITER"
    t_fail = [t for t, what in v.events if what.startswith("failsafe")][0]
    assert t_fail - t_last == pytest.approx(v.params.offboard_loss_timeout, abs=0.002)


def test_hold_brakes_to_rest_and_stays_where_it_stopped():
    v = _airborne()
    u = _hover_throttle(v)
    # tilt forward through attitude setpoints: accelerate for 1 s in OFFBOARD
    q_tilt = px4.quaternion(px4.P_WORLD @ px4.rotation([math.cos(0.15), 0.0, math.sin(0.15), 0.0]) @ px4.P_BODY)
    for _ in range(100):
        v.offboard_setpoint(0b111, q_tilt, [0, 0, 0], u * 1.05)
        if v.mode_name != "OFFBOARD":
            assert v.set_mode(px4.OFFBOARD) == ACCEPTED
        v.advance(0.01)
    speed = np.linalg.norm(v.state[7:10])
    assert speed > 1.0
    assert v.set_mode(px4.AUTO, px4.AUTO_LOITER) == ACCEPTED
    v.advance(3.0)
    assert np.linalg.norm(v.state[7:10]) < 0.1
    p = v.state[0:3].copy()
    v.advance(2.0)
    assert np.linalg.norm(v.state[0:3] - p) < 0.05


def test_disarm_refused_in_the_air_unless_forced_and_land_disarms():
    v = _airborne()
    assert v.arm(False) == DENIED and v.armed
    assert v.set_mode(px4.AUTO, px4.AUTO_LAND) == ACCEPTED
    v.advance(6.0)
    assert v.landed and not v.armed
    assert v.state[2] == pytest.approx(0.0, abs=0.01)
    assert v.set_mode(px4.AUTO, px4.AUTO_MISSION) == UNSUPPORTED


def test_motor_curve():
    m = MotorCurve(rotor_thrust_max=10.0, thr_mdl_fac=0.5)
    assert m.thrust(0.5) == pytest.approx(4 * 10 * (0.5 * 0.25 + 0.5 * 0.5))
    assert m.thrust(2.0) == m.thrust(1.0) == 40.0
    with pytest.raises(ValueError, match="thr_mdl_fac"):
        MotorCurve(thr_mdl_fac=-0.1)


def test_custom_mode_encoding():
    assert px4.custom_mode(px4.OFFBOARD) == 6 << 16
    assert px4.split_mode(px4.custom_mode(px4.AUTO, px4.AUTO_LOITER)) == (4, 3)


# -- over UDP ----------------------------------------------------------------------------------

def _socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    return s


def _read(s, mav, seconds):
    out, peer, t0 = [], None, time.monotonic()
    while time.monotonic() - t0 < seconds:
        try:
            data, peer = s.recvfrom(65535)
        except socket.timeout:
            continue
        out += [m for m in (mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
    return out, peer


def test_endpoint_speaks_px4s_protocol_over_udp():
    s = _socket()
    mav = mavlink.MAVLink(None, 255, 190)
    mav.robust_parsing = True
    server = SitlServer(SitlParams(start=(0.0, 0.0, 0.0)),
                        links=(Endpoint(("127.0.0.1", 0), ("127.0.0.1", s.getsockname()[1])),)).start()
    try:
        msgs, peer = _read(s, mav, 1.2)
        kinds = [m.get_type() for m in msgs]
        hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
        assert hb and hb[0].autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb[0].type == mavlink.MAV_TYPE_QUADROTOR
        assert px4.split_mode(hb[0].custom_mode) == (px4.AUTO, px4.AUTO_LOITER)
        odo = [m for m in msgs if m.get_type() == "ODOMETRY"]
        times = [m.time_usec * 1e-6 for m in odo]
        assert len(odo) >= 0.9 * 100 * (times[-1] - times[0])  # ≥ 100 Hz telemetry (a few lost at start)
        assert odo[-1].frame_id == mavlink.MAV_FRAME_LOCAL_NED and odo[-1].child_frame_id == mavlink.MAV_FRAME_BODY_FRD
        for kind in ("GLOBAL_POSITION_INT", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE",
                     "SYS_STATUS"):
            assert kind in kinds

        def command(cmd, *p, nan_unused=True):
            p = list(p) + [math.nan if nan_unused else 0.0] * (7 - len(p))  # MAVSDK sends unused params as NaN
            s.sendto(mav.command_long_encode(1, 1, cmd, 0, *p).pack(mav), peer)
            for m in _read(s, mav, 0.5)[0]:
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    return m.result
            return None

        assert command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        assert command(mavlink.MAV_CMD_DO_SET_MODE, 1, px4.OFFBOARD) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert command(mavlink.MAV_CMD_DO_SET_MODE, 1, px4.AUTO, px4.AUTO_TAKEOFF) == mavlink.MAV_RESULT_ACCEPTED
        assert command(mavlink.MAV_CMD_DO_REPOSITION) == mavlink.MAV_RESULT_UNSUPPORTED
        assert command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ODOMETRY, 4000) == ACCEPTED
        msgs, _ = _read(s, mav, 0.6)
        odo = [m.time_usec for m in msgs if m.get_type() == "ODOMETRY"]
        assert (odo[-1] - odo[0]) * 1e-6 * 250 * 0.8 <= len(odo)  # now at 250 Hz
        hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
        assert hb and hb[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert px4.split_mode(hb[-1].custom_mode) == (px4.AUTO, px4.AUTO_TAKEOFF)
    finally:
        server.stop()
        s.close()


def test_endpoint_port_in_use_is_a_clear_error():
    s = _socket()
    try:
        with pytest.raises(ValueError, match="cannot bind UDP"):
            SitlServer(links=(Endpoint(("127.0.0.1", s.getsockname()[1]), ("127.0.0.1", 9)),))
    finally:
        s.close()
