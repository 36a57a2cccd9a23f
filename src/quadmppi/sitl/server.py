"""`SimVehicle` behind real UDP sockets, speaking the subset of PX4's MAVLink that offboard
programs and ground stations use.

Links (PX4 SITL's defaults): the vehicle sends from UDP 14580 to 127.0.0.1:14540 (offboard
programs: MAVSDK's and the bridge's default `udpin://0.0.0.0:14540`) and from 18570 to
127.0.0.1:14550 (ground stations). A link answers every address it hears from as well.

Out: HEARTBEAT (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, PX4 custom mode, armed flag) 1 Hz;
ODOMETRY (pose NED, twist body FRD), ATTITUDE_QUATERNION, ATTITUDE, LOCAL_POSITION_NED at
`telemetry_rate` (100 Hz default); GLOBAL_POSITION_INT (flat earth round `home`) 50 Hz;
EXTENDED_SYS_STATE 5 Hz; SYS_STATUS and BATTERY_STATUS 2 Hz; HOME_POSITION 1 Hz;
AUTOPILOT_VERSION on request. MAV_CMD_SET_MESSAGE_INTERVAL changes these rates.
In: COMMAND_LONG / COMMAND_INT (ARM_DISARM, DO_SET_MODE, NAV_TAKEOFF, NAV_LAND, REQUEST_MESSAGE,
SET_MESSAGE_INTERVAL, REQUEST_AUTOPILOT_CAPABILITIES; anything else is answered UNSUPPORTED),
every one answered by COMMAND_ACK; SET_ATTITUDE_TARGET; TIMESYNC; HEARTBEAT (counted).

Pacing: real time (the plant advances with the wall clock in `tick` steps), or lock-step: the
plant advances one `lockstep_period` per SET_ATTITUDE_TARGET and the fast telemetry goes out at
once; with no setpoint for 0.2 s (wall) it paces in real time, so that arming, mode changes and
the offboard-loss failsafe work as in real time.
"""
from __future__ import annotations

import math
import select
import socket
import threading
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from . import px4
from .vehicle import ACCEPTED, UNSUPPORTED, SimVehicle, SitlParams

HOME = (47.397742, 8.545594, 488.0)  # deg, deg, m AMSL: PX4 SITL's default home
EARTH_RADIUS = 6378137.0  # m
LOCKSTEP_IDLE = 0.2  # s of wall time without a setpoint before lock-step paces in real time


@dataclass(frozen=True)
class Endpoint:
    """One UDP link: bind `local` (port 0 = any free one), send to `remote`."""

    local: tuple[str, int]
    remote: tuple[str, int]


OFFBOARD_LINK = Endpoint(("0.0.0.0", 14580), ("127.0.0.1", 14540))
GCS_LINK = Endpoint(("0.0.0.0", 18570), ("127.0.0.1", 14550))


class _Link:
    def __init__(self, ep: Endpoint) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind(ep.local)
        except OSError as exc:
            self.sock.close()
            raise ValueError(f"cannot bind UDP {ep.local[0]}:{ep.local[1]} ({exc.strerror}); is another "
                             "vehicle running? choose other ports") from None
        self.sock.setblocking(False)
        self.peers = {ep.remote}
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def send(self, data: bytes) -> None:
        for peer in self.peers:
            try:
                self.sock.sendto(data, peer)
            except OSError:  # nobody listening yet (ICMP port unreachable): keep going
                pass


class SitlServer:
    """Run `SimVehicle` as a MAVLink vehicle over UDP (module docstring)."""

    def __init__(self, params: SitlParams | None = None, links: tuple[Endpoint, ...] = (OFFBOARD_LINK, GCS_LINK),
                 lockstep: bool = False, lockstep_period: float = 0.01, telemetry_rate: float = 100.0,
                 tick: float = 0.002, system_id: int = 1, home: tuple[float, float, float] = HOME,
                 on_event=None) -> None:
        if not (isinstance(telemetry_rate, (int, float)) and 1.0 <= telemetry_rate <= 1000.0):
            raise ValueError(f"telemetry_rate = {telemetry_rate!r}: must be a number in [1, 1000] Hz")
        self.vehicle = SimVehicle(params)
        dt = self.vehicle.params.plant.dt
        for name, v in (("lockstep_period", lockstep_period), ("tick", tick)):
            if not (isinstance(v, (int, float)) and v >= dt and abs(v / dt - round(v / dt)) < 1e-9):
                raise ValueError(f"{name} = {v!r}: must be a whole number (>= 1) of plant steps of {dt} s")
        self.lockstep = bool(lockstep)
        self.lockstep_period = float(lockstep_period)
        self.tick = float(tick)
        self.home = home
        self.on_event = on_event
        self._links = [_Link(ep) for ep in links]
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        fast = 1.0 / telemetry_rate
        self.intervals = {  # msg id → period [s]; <= 0 off
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
            mavlink.MAVLINK_MSG_ID_ODOMETRY: fast, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: fast,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: fast, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: fast,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.02, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.2,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: 0.5, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
        }
        self._defaults = dict(self.intervals)
        self._next = {k: 0.0 for k in self.intervals}
        self.heartbeats_heard = 0
        self.commands_heard: list[int] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()
        self._last_setpoint_wall = -math.inf
        self._events_told = 0

    # -- life cycle ---------------------------------------------------------------------
    @property
    def ports(self) -> list[int]:
        """The local UDP ports the links are bound to."""
        return [link.sock.getsockname()[1] for link in self._links]

    def start(self) -> "SitlServer":
        self._thread = threading.Thread(target=self.serve, name="quadmppi-sitl", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for link in self._links:
            link.sock.close()

    def __enter__(self) -> "SitlServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def serve(self) -> None:
        """The loop: receive, advance the plant, send what is due; until `stop`."""
        wall0 = time.monotonic()
        sim0 = self.vehicle.t
        socks = [link.sock for link in self._links]
        while not self._stop.is_set():
            now = time.monotonic()
            paced = not self.lockstep or now - self._last_setpoint_wall > LOCKSTEP_IDLE
            if paced:
                due = wall0 + (self.vehicle.t - sim0) + self.tick
                timeout = max(0.0, due - now)
            else:
                timeout = 0.02
            ready, _, _ = select.select(socks, [], [], timeout)
            for sock in ready:
                self._receive(self._links[socks.index(sock)])
            now = time.monotonic()
            paced = not self.lockstep or now - self._last_setpoint_wall > LOCKSTEP_IDLE
            if paced:
                behind = now - wall0 - (self.vehicle.t - sim0)
                if behind > 0.25:  # the machine stalled: do not race to catch up
                    wall0 += behind - self.tick
                    behind = self.tick
                while behind >= self.tick:
                    with self._lock:
                        self.vehicle.advance(self.tick)
                    behind -= self.tick
                    self._send_due(fast_now=False)
            else:  # lock-step: keep the wall clock's offset current for when it paces again
                wall0 = now - (self.vehicle.t - sim0)
            self._send_due(fast_now=False)
            self._tell_events()

    # -- in ----------------------------------------------------------------------------
    def _receive(self, link: _Link) -> None:
        while True:
            try:
                data, addr = link.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            link.peers.add(addr)
            msgs = link.parser.parse_buffer(data) or []
            for msg in msgs:
                self._handle(msg, link)

    def _handle(self, msg, link: _Link) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if kind == "HEARTBEAT":
            self.heartbeats_heard += 1
        elif kind == "SET_ATTITUDE_TARGET":
            with self._lock:
                self.vehicle.offboard_setpoint(msg.type_mask, msg.q, (msg.body_roll_rate, msg.body_pitch_rate,
                                                                      msg.body_yaw_rate), msg.thrust)
                self._last_setpoint_wall = time.monotonic()
                if self.lockstep:
                    self.vehicle.advance(self.lockstep_period)
            if self.lockstep:
                self._send_due(fast_now=True)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            params = ([msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
                      if kind == "COMMAND_LONG" else
                      [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z])
            with self._lock:
                result = self._command(msg.command, params, link)
            self.commands_heard.append(msg.command)
            link.send(self.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                  msg.get_srcComponent()).pack(self.mav))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            link.send(self.mav.timesync_encode(int(time.monotonic() * 1e9), msg.ts1).pack(self.mav))

    def _command(self, command: int, p: list[float], link: _Link) -> int:
        v = self.vehicle
        num = [float(x) if x is not None and math.isfinite(float(x)) else math.nan for x in p]
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return v.arm(num[0] >= 0.5, force=abs(num[1] - 21196.0) < 0.5)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            custom = math.isfinite(num[0]) and int(num[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if not custom:
                return UNSUPPORTED  # only PX4's custom modes are known here
            main = int(num[1]) if math.isfinite(num[1]) else 0
            sub = int(num[2]) if math.isfinite(num[2]) else 0
            return v.set_mode(main, sub)
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return v.set_mode(px4.AUTO, px4.AUTO_TAKEOFF)
        if command == mavlink.MAV_CMD_NAV_LAND:
            return v.set_mode(px4.AUTO, px4.AUTO_LAND)
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = int(num[0]) if math.isfinite(num[0]) else -1
            if mid not in self.intervals:
                return UNSUPPORTED
            us = num[1]
            self.intervals[mid] = self._defaults[mid] if us == 0 or not math.isfinite(us) else (
                -1.0 if us < 0 else us * 1e-6)
            return ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = int(num[0]) if math.isfinite(num[0]) else -1
            msg = self._message(mid)
            if msg is None:
                return UNSUPPORTED
            link.send(msg.pack(self.mav))
            return ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            link.send(self._message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).pack(self.mav))
            return ACCEPTED
        return UNSUPPORTED

    # -- out ---------------------------------------------------------------------------
    def _send_due(self, fast_now: bool) -> None:
        t = self.vehicle.t
        for mid, period in self.intervals.items():
            if period <= 0:
                continue
            fast = period < 0.015
            if (fast_now and fast) or t >= self._next[mid] or (mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT and
                                                                 self._heartbeat_due()):
                if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                    self._last_heartbeat_wall = time.monotonic()
                nxt = self._next[mid] + period  # keep the phase: the rate holds on average
                self._next[mid] = nxt if nxt > t - period else t + period
                msg = self._message(mid)
                if msg is not None:
                    data = msg.pack(self.mav)
                    for link in self._links:
                        link.send(data)

    def _heartbeat_due(self) -> bool:
        # heartbeats follow the wall clock: a lock-step vehicle waiting for setpoints is still alive
        return time.monotonic() - getattr(self, "_last_heartbeat_wall", -math.inf) >= 1.0

    def _message(self, mid: int):
        v = self.vehicle
        m = self.mav
        t_us = int(v.t * 1e6)
        t_ms = int(v.t * 1e3) & 0xFFFFFFFF
        with self._lock:
            x = v.estimate()
        ned = px4.to_ned(x)
        pos, q, vel, rates = ned["position"], ned["q"], ned["velocity"], ned["rates"]
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0)
            status = mavlink.MAV_STATE_ACTIVE if v.armed else mavlink.MAV_STATE_STANDBY
            return m.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                      px4.custom_mode(*v.mode), status)
        if mid == mavlink.MAVLINK_MSG_ID_ODOMETRY:
            vb = ned["velocity_body"]
            nan21 = [math.nan] + [0.0] * 20
            return m.odometry_encode(t_us, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, *pos, list(q),
                                     *vb, *rates, nan21, nan21, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)
        if mid == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return m.attitude_quaternion_encode(t_ms, *q, *rates)
        if mid == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            R = ned["R"]
            roll = math.atan2(R[2, 1], R[2, 2])
            pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
            yaw = math.atan2(R[1, 0], R[0, 0])
            return m.attitude_encode(t_ms, roll, pitch, yaw, *rates)
        if mid == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return m.local_position_ned_encode(t_ms, *pos, *vel)
        if mid == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat0, lon0, alt0 = self.home
            lat = lat0 + math.degrees(pos[0] / EARTH_RADIUS)
            lon = lon0 + math.degrees(pos[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
            hdg = int(round(math.degrees(math.atan2(ned["R"][1, 0], ned["R"][0, 0])) % 360 * 100)) % 36000
            rel = -pos[2]  # m up from the local origin
            return m.global_position_int_encode(t_ms, int(lat * 1e7), int(lon * 1e7), int((alt0 + rel) * 1e3),
                                                int(rel * 1e3), *(int(round(c * 100)) for c in vel), hdg)
        if mid == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND if v.landed else (
                mavlink.MAV_LANDED_STATE_LANDING if v.mode == (px4.AUTO, px4.AUTO_LAND) else
                mavlink.MAV_LANDED_STATE_IN_AIR)
            return m.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)
        if mid == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            volt = v.battery_voltage()
            sensors = 0
            return m.sys_status_encode(sensors, sensors, sensors, 0, 65535 if volt is None else int(volt * 1e3), -1,
                                       -1, 0, 0, 0, 0, 0, 0)
        if mid == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
            volt = v.battery_voltage()
            b = v.plant.battery_state
            cells = [65535] * 10
            if volt is not None:
                cells[0] = min(int(volt * 1e3), 65534)  # one pack voltage in cell 0 (PX4 does the same)
            current = -1 if b is None else int(b["current"] * 100)
            remaining = -1 if b is None else int(round(100 * b["state_of_charge"]))
            return m.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                           32767, cells, current, -1, -1, remaining)
        if mid == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            lat0, lon0, alt0 = self.home
            return m.home_position_encode(int(lat0 * 1e7), int(lon0 * 1e7), int(alt0 * 1e3), 0.0, 0.0, 0.0,
                                          [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
            return m.autopilot_version_encode(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)
        return None

    def _tell_events(self) -> None:
        ev = self.vehicle.events
        if self._events_told < len(ev):  # a mode or arming change: say so at once, as PX4 does
            self._last_heartbeat_wall = -math.inf
            self._send_due(fast_now=False)
        while self._events_told < len(ev):
            if self.on_event is not None:
                self.on_event(*ev[self._events_told])
            self._events_told += 1
