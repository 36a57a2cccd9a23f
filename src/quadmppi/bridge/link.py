"""The bridge's MAVLink link: a UDP socket, a receive thread that keeps the latest vehicle state
with its time, and a heartbeat.

URLs (MAVSDK's forms): `udpin://HOST:PORT` listens on HOST:PORT and answers whoever sends
(PX4 SITL sends to 14540: the default `udpin://0.0.0.0:14540`); `udpout://HOST:PORT` sends to
HOST:PORT from a free local port; `udp://:PORT` is the old spelling of udpin. Serial links are
not supported (a radio or a companion computer's UART needs a serial port; use
mavlink-router to put it on UDP).

State in, converted NED/FRD → ENU/FLU (`bridge.frames`): ODOMETRY (pose in MAV_FRAME_LOCAL_NED,
twist in MAV_FRAME_BODY_FRD or LOCAL_NED), or else LOCAL_POSITION_NED + ATTITUDE_QUATERNION
(whose rates are the body rates). Each estimate keeps the vehicle's timestamp and the local
monotonic time it arrived (`Estimate`); its age is measured on the local clock.
"""
from __future__ import annotations

import math
import re
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from . import frames

_URL = re.compile(r"^(udpin|udpout|udp):(?://)?([^:/]*):(\d+)$")


def parse_url(url: str) -> tuple[str, str, int]:
    """('in' | 'out', host, port) of a MAVLink UDP URL; a ValueError names what is allowed."""
    m = _URL.match(str(url).strip())
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ValueError(f"connect = {url!r}: expected udpin://HOST:PORT (listen), udpout://HOST:PORT (send) "
                         "or udp://:PORT, PORT in 1–65535")
    scheme, host, port = m.group(1), m.group(2), int(m.group(3))
    if scheme == "udpout" and host in ("", "0.0.0.0"):
        raise ValueError(f"connect = {url!r}: udpout needs the vehicle's address (udpout://127.0.0.1:14580)")
    return ("out" if scheme == "udpout" else "in"), (host or "0.0.0.0"), port


@dataclass(frozen=True)
class Estimate:
    """One state estimate from the vehicle."""

    state: np.ndarray  # (13,) ENU/FLU, quadmppi's layout
    vehicle_time: float  # s, the vehicle's timestamp (time since its boot)
    received: float  # s, local time.monotonic() when it arrived
    source: str  # "ODOMETRY" or "LOCAL_POSITION_NED+ATTITUDE_QUATERNION"


class MavlinkLink:
    """UDP MAVLink to one vehicle (module docstring). Thread-safe readers of the latest values."""

    def __init__(self, url: str = "udpin://0.0.0.0:14540", system_id: int = 255, component_id: int = 191,
                 heartbeat_rate: float = 1.0) -> None:
        direction, host, port = parse_url(url)
        self.url = url
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.peer: tuple[str, int] | None = None
        try:
            if direction == "in":
                self.sock.bind((host, port))
            else:
                self.sock.bind(("0.0.0.0", 0))
                self.peer = (socket.gethostbyname(host), port)
        except OSError as exc:
            self.sock.close()
            raise ValueError(f"connect = {url!r}: cannot open the UDP socket ({exc.strerror or exc})") from None
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self.estimate: Estimate | None = None
        self.estimates = 0  # received in all
        self.heartbeat = None  # the vehicle's last HEARTBEAT message
        self.heartbeat_time = -math.inf  # s, local monotonic
        self.target = (1, 1)  # (system, component) of the vehicle
        self.voltage: float | None = None  # V, the pack voltage (SYS_STATUS / BATTERY_STATUS)
        self.acks: dict[int, tuple[int, float]] = {}  # command → (MAV_RESULT, local time)
        self.statustexts: list[str] = []
        self._lp = None  # latest LOCAL_POSITION_NED (msg, received)
        self._aq = None  # latest ATTITUDE_QUATERNION (msg, received)
        self._has_odometry = False
        self._stop = threading.Event()
        self._rx = threading.Thread(target=self._receive_loop, name="quadmppi-mavlink-rx", daemon=True)
        self._rx.start()
        self._hb_period = 1.0 / heartbeat_rate
        self._hb = threading.Thread(target=self._heartbeat_loop, name="quadmppi-mavlink-hb", daemon=True)
        self._hb.start()

    def close(self) -> None:
        self._stop.set()
        self._rx.join(timeout=1.0)
        self._hb.join(timeout=2.0)
        self.sock.close()

    def __enter__(self) -> "MavlinkLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- out ---------------------------------------------------------------------------
    def send(self, msg) -> bool:
        """Send a pymavlink message to the vehicle; False while its address is not known yet."""
        if self.peer is None:
            return False
        with self._send_lock:
            try:
                self.sock.sendto(msg.pack(self.mav), self.peer)
            except OSError:
                return False
        return True

    def command(self, command: int, *params: float, timeout: float = 1.0, retries: int = 3) -> int | None:
        """COMMAND_LONG with up to 7 params (unused ones NaN-free zeros); the MAV_RESULT of its
        COMMAND_ACK, or None if none came after `retries` tries of `timeout` s."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        for attempt in range(retries):
            sent = time.monotonic()
            self.send(self.mav.command_long_encode(*self.target, command, attempt, *p))
            with self._cond:
                ok = self._cond.wait_for(lambda: command in self.acks and self.acks[command][1] >= sent, timeout)
                if ok:
                    return self.acks[command][0]
        return None

    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(self._hb_period):
            self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                                0, 0, mavlink.MAV_STATE_ACTIVE))

    # -- in ----------------------------------------------------------------------------
    def wait(self, predicate, timeout: float) -> bool:
        """Block until `predicate(self)` holds (checked on every message) or `timeout` s pass."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self), timeout)

    def wait_estimate(self, newer_than: float, timeout: float) -> Estimate | None:
        """The first estimate whose vehicle time is later than `newer_than` [s], or None after `timeout`."""
        with self._cond:
            ok = self._cond.wait_for(lambda: self.estimate is not None and self.estimate.vehicle_time > newer_than,
                                     timeout)
            return self.estimate if ok else None

    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                return
            now = time.monotonic()
            msgs = self._parser.parse_buffer(data) or []
            with self._cond:
                for msg in msgs:
                    self._handle(msg, now, addr)
                self._cond.notify_all()

    def _handle(self, msg, now: float, addr=None) -> None:
        """Fold one message into the latest values (called under the lock)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if kind == "HEARTBEAT":
            if msg.type in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
                return  # another ground program, not the vehicle
            self.heartbeat = msg
            self.heartbeat_time = now
            self.target = (msg.get_srcSystem(), msg.get_srcComponent())
            if self.peer is None and addr is not None:
                self.peer = addr
            return
        if self.peer is None and addr is not None and kind in ("ODOMETRY", "ATTITUDE_QUATERNION"):
            self.peer = addr
        if kind == "COMMAND_ACK":
            self.acks[msg.command] = (msg.result, now)
        elif kind == "ODOMETRY":
            self._has_odometry = True
            self._set(estimate_from_odometry(msg, now))
        elif kind == "LOCAL_POSITION_NED":
            self._lp = (msg, now)
            self._combine()
        elif kind == "ATTITUDE_QUATERNION":
            self._aq = (msg, now)
            self._combine()
        elif kind == "SYS_STATUS":
            if msg.voltage_battery not in (0, 65535):
                self.voltage = msg.voltage_battery * 1e-3
        elif kind == "BATTERY_STATUS":
            if self.voltage is None and msg.voltages[0] not in (0, 65535):
                self.voltage = sum(v for v in msg.voltages if v not in (0, 65535)) * 1e-3
        elif kind == "STATUSTEXT":
            self.statustexts.append(str(msg.text))

    def _combine(self) -> None:
        if self._has_odometry or self._lp is None or self._aq is None:
            return
        lp, t_lp = self._lp
        aq, t_aq = self._aq
        if abs(lp.time_boot_ms - aq.time_boot_ms) > 20:
            return  # not from the same estimator cycle (20 ms): wait for the pair
        x = frames.state_from_ned((lp.x, lp.y, lp.z), (aq.q1, aq.q2, aq.q3, aq.q4), (lp.vx, lp.vy, lp.vz),
                                  (aq.rollspeed, aq.pitchspeed, aq.yawspeed))
        self._set(Estimate(x, min(lp.time_boot_ms, aq.time_boot_ms) * 1e-3, max(t_lp, t_aq),
                           "LOCAL_POSITION_NED+ATTITUDE_QUATERNION"))

    def _set(self, est: Estimate | None) -> None:
        if est is not None and np.all(np.isfinite(est.state)):
            self.estimate = est
            self.estimates += 1


def estimate_from_odometry(msg, received: float) -> Estimate | None:
    """ODOMETRY → Estimate; None for a frame pair this bridge does not know (pose must be LOCAL_NED)."""
    if msg.frame_id not in (mavlink.MAV_FRAME_LOCAL_NED,):
        return None
    q_ned = np.array(msg.q, dtype=np.float64)
    if not np.all(np.isfinite(q_ned)) or np.linalg.norm(q_ned) < 0.5:
        return None
    twist = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
    if msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:
        v_ned = frames.rotate(q_ned / np.linalg.norm(q_ned), twist)
    elif msg.child_frame_id == mavlink.MAV_FRAME_LOCAL_NED:
        v_ned = twist
    else:
        return None
    x = frames.state_from_ned((msg.x, msg.y, msg.z), q_ned, v_ned, (msg.rollspeed, msg.pitchspeed, msg.yawspeed))
    return Estimate(x, msg.time_usec * 1e-6, received, "ODOMETRY")
