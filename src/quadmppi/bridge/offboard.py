"""PX4 offboard control over MAVLink: any controller (`reset` / `step`) flying a vehicle.

The protocol, as PX4 wants it (and `quadmppi sitl` imitates):
1. wait for the vehicle's heartbeat and a state estimate;
2. stream setpoints (`pre_stream` s) before asking for OFFBOARD: PX4 refuses the switch
   without a live setpoint stream;
3. arm (MAV_CMD_COMPONENT_ARM_DISARM), then MAV_CMD_DO_SET_MODE to OFFBOARD (custom main
   mode 6); each is retried until its COMMAND_ACK, and the heartbeat must show OFFBOARD;
4. the loop at a fixed period (100 Hz): take the latest estimate; one that is older than
   `stale_after` (local clock) is not planned from — the step is skipped, counted and logged,
   and the last plan's command for this time is sent; `stale_abort` s without a fresh one ends
   the flight. Before planning, the estimate is carried forward by its age (`extrapolate`).
   `controller.step` runs on a worker thread with a deadline (the period less
   `send_margin`); a step that misses it is counted and logged and the previous nominal
   advanced in time (`controller.planned(t, state)`, or the last command for controllers
   without a plan) is sent instead; the late result is dropped. Commands go out as
   SET_ATTITUDE_TARGET: body rates FLU → FRD, collective thrust through the thrust map
   (with battery compensation from the vehicle's voltage);
5. hand-back on every exit — done, an error, Ctrl-C: AUTO.LOITER (hold) or AUTO.LAND, then
   the stream stops.
Lock-step (`BridgeConfig(lockstep=True)`, against `quadmppi sitl --lockstep`): the period's
tick is the arrival of the estimate one period later in the vehicle's time, not the wall clock.

The flight is logged as a `FlightLog`: the state column is the vehicle's estimate (a real
vehicle's truth is not known) and the reference column the reference at the time that estimate
describes (the period's start less the estimate's age), with `deadline_missed`, `estimate_age`
and `lead_in`.
"""
from __future__ import annotations

import concurrent.futures as cf
import math
import sys
import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..command import Command
from ..reference.leadin import LeadIn
from ..sim.flight import FlightLog, status_code
from ..validation import Params, finite, flag
from . import frames
from .airframe import Airframe
from .link import Estimate, MavlinkLink

OFFBOARD = 6  # PX4 custom main mode
AUTO, AUTO_LOITER, AUTO_LAND = 4, 3, 6
# SET_ATTITUDE_TARGET type_mask: rates and thrust given, attitude ignored
RATES_AND_THRUST = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


class BridgeError(ConnectionError):
    """The vehicle did not do what the protocol needs (no heartbeat, a refused command…)."""


@dataclass(frozen=True)
class BridgeConfig(Params):
    """How the bridge talks to the vehicle (module docstring)."""

    period: float = 0.01  # s, the control period (100 Hz)
    stale_after: float = 0.05  # s, an estimate older than this is not planned from
    stale_abort: float = 0.5  # s without a fresh estimate: the flight ends (hand-back)
    send_margin: float = 0.0005  # s, the step's deadline is the period less this
    pre_stream: float = 0.5  # s of setpoints before the switch to OFFBOARD
    hand_back: str = "hold"  # on exit: "hold" (AUTO.LOITER), "land" (AUTO.LAND) or "none" (PX4's failsafe)
    connect_timeout: float = 10.0  # s to wait for the heartbeat and the first estimate
    command_timeout: float = 1.0  # s per try of a command (3 tries)
    lockstep: bool = False  # tick on the vehicle's time (quadmppi sitl --lockstep)
    extrapolate: bool = True  # carry each estimate forward by its age before planning (`extrapolate`)
    odometry_rate: float = 250.0  # Hz asked of the vehicle for ODOMETRY (MAV_CMD_SET_MESSAGE_INTERVAL); 0 = its own
    transfer_speed: float = 2.0  # m/s, the lead-in's flight to the trajectory's start
    ramp_accel: float = 4.0  # m/s², the lead-in's spin-up to the trajectory's speed

    def __post_init__(self) -> None:
        finite("period", self.period, 0.001, 0.1, unit="s")
        finite("stale_after", self.stale_after, 0.0, 1.0, strict=True, unit="s")
        finite("stale_abort", self.stale_abort, self.stale_after, 10.0, unit="s")
        finite("send_margin", self.send_margin, 0.0, self.period, unit="s")
        finite("pre_stream", self.pre_stream, 0.0, 10.0, unit="s")
        if self.hand_back not in ("hold", "land", "none"):
            raise ValueError(f"hand_back = {self.hand_back!r}: expected one of hold, land, none")
        finite("connect_timeout", self.connect_timeout, 0.0, 600.0, strict=True, unit="s")
        finite("command_timeout", self.command_timeout, 0.0, 10.0, strict=True, unit="s")
        flag("lockstep", self.lockstep)
        flag("extrapolate", self.extrapolate)
        finite("odometry_rate", self.odometry_rate, 0.0, 1000.0, unit="Hz")
        finite("transfer_speed", self.transfer_speed, 0.0, 20.0, strict=True, unit="m/s")
        finite("ramp_accel", self.ramp_accel, 0.0, 50.0, strict=True, unit="m/s²")


def extrapolate(state: np.ndarray, dt: float, thrust: float, vehicle) -> np.ndarray:
    """The estimate carried forward by its age dt [s] (0 ≤ dt ≲ 20 ms), so that the controller plans from
    the vehicle as it is now: with a = (F/m) R(q) e_z − g e_z − (k₁/m) v (the last thrust F, the
    model's linear drag), p ← p + v dt + ½ a dt², v ← v + a dt, q ← q ⊗ exp(½ ω dt) (ω held).
    At 8.5 m/s a 2 ms old estimate is 17 mm behind; the error of the extrapolation is ~⅙ j dt³."""
    x = np.array(state, dtype=np.float64)
    if not dt > 0.0:
        return x
    q, v, w = x[3:7], x[7:10], x[10:13]
    a = (thrust / vehicle.mass) * frames.rotate(q, (0.0, 0.0, 1.0)) - (vehicle.drag_linear / vehicle.mass) * v
    a[2] -= vehicle.gravity
    x[0:3] += v * dt + 0.5 * a * dt * dt
    x[7:10] += a * dt
    n = float(np.linalg.norm(w))
    if n > 0.0:
        h = 0.5 * n * dt
        dq = np.array([math.cos(h), *(math.sin(h) * w / n)])
        x[3:7] = frames.quat_multiply(q, dq)
        x[3:7] /= np.linalg.norm(x[3:7])
    return x


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class OffboardBridge:
    """Fly a controller on a PX4 vehicle through `link` (module docstring)."""

    def __init__(self, link: MavlinkLink, airframe: Airframe | None = None, config: BridgeConfig | None = None,
                 log=None) -> None:
        self.link = link
        self.airframe = airframe or Airframe.default()
        self.config = config or BridgeConfig()
        self._say = log or (lambda msg: print(msg, file=sys.stderr))
        self._last_sent: Command | None = None

    # -- protocol ----------------------------------------------------------------------
    def connect(self) -> Estimate:
        """Wait for the vehicle's heartbeat and a first estimate."""
        c, link = self.config, self.link
        if not link.wait(lambda l: l.heartbeat is not None, c.connect_timeout):
            raise BridgeError(f"no vehicle heartbeat on {link.url} within {c.connect_timeout:g} s "
                              "(is the vehicle sending to this address? PX4 SITL and quadmppi sitl send to 14540)")
        hb = link.heartbeat
        if hb.autopilot != mavlink.MAV_AUTOPILOT_PX4:
            self._say(f"warning: the vehicle's autopilot is {hb.autopilot}, not PX4 (12): its modes may differ")
        if c.odometry_rate > 0:  # fresher estimates: PX4 streams ODOMETRY at 30–100 Hz unless asked
            res = link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ODOMETRY,
                               1e6 / c.odometry_rate, timeout=c.command_timeout)
            if res != mavlink.MAV_RESULT_ACCEPTED:
                self._say(f"warning: the vehicle did not accept ODOMETRY at {c.odometry_rate:g} Hz "
                          f"({'no answer' if res is None else f'MAV_RESULT {res}'}); flying on its own rate")
        est = link.wait_estimate(-math.inf, c.connect_timeout)
        if est is None:
            raise BridgeError(f"no state estimate (ODOMETRY, or LOCAL_POSITION_NED + ATTITUDE_QUATERNION) within "
                              f"{c.connect_timeout:g} s")
        return est

    def send(self, cmd: Command) -> None:
        """SET_ATTITUDE_TARGET of a command: rates FLU → FRD, thrust [N] → normalised throttle."""
        rates = frames.body_vector(cmd.body_rates)
        u = self.airframe.thrust_map.throttle(cmd.thrust, self.link.voltage)
        t_ms = int(time.monotonic() * 1e3) & 0xFFFFFFFF
        self.link.send(self.link.mav.set_attitude_target_encode(
            t_ms, *self.link.target, RATES_AND_THRUST, [1.0, 0.0, 0.0, 0.0], *rates, u))
        self._last_sent = cmd

    def _mode(self) -> tuple[int, int] | None:
        hb = self.link.heartbeat
        if hb is None:
            return None
        return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF

    def _armed(self) -> bool:
        hb = self.link.heartbeat
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def _command(self, what: str, command: int, *params: float) -> None:
        res = self.link.command(command, *params, timeout=self.config.command_timeout)
        if res is None:
            raise BridgeError(f"{what}: no COMMAND_ACK from the vehicle")
        if res != mavlink.MAV_RESULT_ACCEPTED:
            name = mavlink.enums["MAV_RESULT"][res].name if res in mavlink.enums["MAV_RESULT"] else str(res)
            raise BridgeError(f"{what}: the vehicle answered {name}")

    def hand_back(self) -> None:
        """Leave OFFBOARD as configured (hold or land); then the caller stops streaming."""
        how = self.config.hand_back
        if how == "none":
            return
        try:
            if how == "hold":
                self._command("hold", mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO,
                              AUTO_LOITER)
            else:
                self._command("land", mavlink.MAV_CMD_NAV_LAND)
            self._say(f"handed back: {'AUTO.LOITER (hold)' if how == 'hold' else 'AUTO.LAND'}")
        except BridgeError as exc:
            self._say(f"warning: hand-back failed ({exc}); PX4's offboard-loss failsafe takes over")

    # -- the flight ---------------------------------------------------------------------
    def fly(self, controller, trajectory, loops: float = 1.0, progress: bool | str = False,
            stop=None, duration: float | None = None) -> FlightLog:
        """Fly `trajectory` (from rest, through a `LeadIn`) for `loops` loops; the log of the flight.
        `stop`: a threading.Event that ends the flight early (as Ctrl-C does); `duration` [s]: end
        the flight after this much of it (lead-in included)."""
        c = self.config
        est = self.connect()
        x0 = est.state
        ref = LeadIn(trajectory, x0[0:3], _yaw(x0[3:7]), loops, c.transfer_speed, c.ramp_accel)
        n = max(1, int(round(ref.period / c.period)))
        if duration is not None:
            finite("duration", duration, 0.0, strict=True, unit="s")
            n = min(n, max(1, int(round(duration / c.period))))
        times = np.arange(n) * c.period
        mass = self.airframe.vehicle.mass
        controller.reset(x0.copy(), 0.0)
        prepare = getattr(controller, "prepare", None)
        if callable(prepare):
            prepare(ref, 0.0)
        planned = getattr(controller, "planned", None)
        hover = Command(self.airframe.vehicle.hover_thrust, np.zeros(3))

        rows = {k: np.full(s, np.nan) for k, s in (("state", (n, 13)), ("command", (n, 4)), ("compute", n),
                                                   ("missed", n), ("age", n), ("ess", n), ("lam", n),
                                                   ("status", n))}
        count, outcome, misses, stale = 0, "completed", 0, 0
        wall0 = time.perf_counter()
        bar = None
        pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="quadmppi-step")
        pending: cf.Future | None = None
        try:
            self._stream(hover, c.pre_stream)
            if not self._armed():
                self._command("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self._command("OFFBOARD", mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                          OFFBOARD)
            # the stream goes on while the heartbeat catches up (PX4 drops OFFBOARD 0.5 s after the last setpoint)
            if not self._stream(hover, 1.5, until=lambda: self._mode() == (OFFBOARD, 0)):
                raise BridgeError("the vehicle acknowledged OFFBOARD but its heartbeat does not show it")
            self._say(f"OFFBOARD: flying {ref.name} ({loops:g} loop{'' if loops == 1 else 's'}, "
                      f"lead-in {ref.lead:.1f} s)")
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=n, file=sys.stderr, unit="step", desc=progress if isinstance(progress, str) else
                           "px4")
            tick0 = time.monotonic()
            fresh_time = tick0
            vt0 = self.link.estimate.vehicle_time
            for k in range(n):
                t = float(times[k])
                if stop is not None and stop.is_set():
                    outcome = "stopped"
                    break
                if c.lockstep:  # the tick: the estimate one period on in the vehicle's time
                    e = self.link.wait_estimate(vt0 + t - 0.5 * c.period, c.stale_abort) if k else self.link.estimate
                    tick = time.monotonic()
                else:
                    tick = tick0 + t
                    delay = tick - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    e = self.link.estimate
                now = time.monotonic()
                age = now - e.received if e is not None else math.inf
                rows["age"][k] = age
                deadline = tick + c.period - c.send_margin
                if e is None or age > c.stale_after:
                    stale += 1
                    if now - fresh_time > c.stale_abort:
                        outcome = f"no fresh estimate for {now - fresh_time:.2f} s"
                        break
                    cmd = self._fallback(planned, t, e.state if e is not None else x0)
                else:
                    fresh_time = now
                    if pending is not None and not pending.done():
                        cmd, missed = self._fallback(planned, t, e.state), True  # the last step still runs
                    else:
                        c0 = time.perf_counter()
                        x = e.state
                        if c.extrapolate and not c.lockstep:
                            last = self._last_sent.thrust if self._last_sent is not None else hover.thrust
                            x = extrapolate(x, time.monotonic() - e.received, last, self.airframe.vehicle)
                        pending = pool.submit(controller.step, t, x, ref)
                        try:
                            cmd = pending.result(timeout=max(0.0, deadline - time.monotonic()))
                            missed = False
                            pending = None
                        except cf.TimeoutError:
                            cmd, missed = self._fallback(planned, t, e.state), True
                        rows["compute"][k] = time.perf_counter() - c0
                    misses += missed
                    rows["missed"][k] = float(missed)
                    rows["state"][k] = e.state
                self.send(cmd)
                rows["command"][k] = cmd.as_array()
                rows["status"][k] = status_code(cmd)
                rows["ess"][k] = _scalar(getattr(controller, "last_ess", None))
                rows["lam"][k] = _scalar(getattr(controller, "last_lambda", None))
                count = k + 1
                if bar is not None:
                    bar.update(1)
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM under the CLI (`interrupt.Terminated`)
            from ..interrupt import Terminated

            outcome = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted (Ctrl-C)"
        finally:
            if bar is not None:
                bar.close()
            if pending is not None:
                pending.cancel()
            self.hand_back()
            pool.shutdown(wait=True)
        if outcome != "completed":
            self._say(f"flight ended: {outcome}")
        if stale:
            self._say(f"{stale} periods without a fresh estimate (older than {c.stale_after * 1e3:.0f} ms): "
                      "not planned from, the last plan's command sent")
        if misses:
            self._say(f"{misses} missed deadlines: the previous nominal advanced in time sent")
        k = count
        st = rows["state"][:k]
        known = np.all(np.isfinite(st), axis=1)
        # the reference at the time each estimate describes (t − its age), so that the error is the
        # vehicle's and not the estimate's age times the speed
        age = np.where(known & np.isfinite(rows["age"][:k]), rows["age"][:k], 0.0)
        ref_state = ref.sample(times[:k] - age, mass=mass).state if k else np.zeros((0, 13))
        st = np.where(known[:, None], st, ref_state)  # periods without an estimate: logged at the reference
        return FlightLog(
            t=times[:k].copy(), state=st, reference=ref_state, command=rows["command"][:k],
            compute_time=np.nan_to_num(rows["compute"][:k], nan=0.0), trajectory=ref.name,
            controller=str(getattr(controller, "name", type(controller).__name__)), loops=loops,
            period=float(trajectory.period), diverged=False, wall_time=time.perf_counter() - wall0, collisions=0,
            control_period=c.period, ess=rows["ess"][:k], temperature=rows["lam"][:k],
            deadline_missed=rows["missed"][:k], estimate_age=rows["age"][:k], lead_in=ref.lead, outcome=outcome,
            status=rows["status"][:k],
            estimated=np.asarray(known, dtype=np.float64), provenance=self._provenance(controller, trajectory, loops),
        )

    def _provenance(self, controller, trajectory, loops: float) -> str:
        """The flight's provenance record (`quadmppi.provenance`): no plant (a real vehicle); the bridge's
        settings and the airframe instead."""
        from ..provenance import dumps, record

        return dumps(record(controller, trajectory, seed=None, loops=loops, bridge=self.config,
                            airframe=self.airframe))

    def _fallback(self, planned, t: float, state) -> Command:
        if callable(planned):
            return planned(t, state)
        return self._last_sent if self._last_sent is not None else Command(self.airframe.vehicle.hover_thrust,
                                                                            np.zeros(3))

    def _stream(self, cmd: Command, duration: float, until=None) -> bool:
        """Send `cmd` every period for `duration` s (in lock-step, every period of the vehicle's time),
        or until `until()` holds; whether it did (True without `until`)."""
        c = self.config
        for _ in range(int(round(duration / c.period))):
            if until is not None and until():
                return True
            vt = self.link.estimate.vehicle_time if self.link.estimate is not None else -math.inf
            self.send(cmd)
            if c.lockstep:
                self.link.wait_estimate(vt + 0.5 * c.period, 0.05)
            else:
                time.sleep(c.period)
        return until is None or until()


def _scalar(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan
