"""The simulated vehicle behind the MAVLink endpoint: the plant (`quadmppi.sim`) with what PX4
adds around it — arming, flight modes, offboard setpoints through the motor curve into the
plant's rate loop, a position hold, the offboard-loss failsafe and a landing pad.

Modes (PX4's names): AUTO.LOITER (hold: brake, then hold where it stopped), AUTO.TAKEOFF (climb
to `takeoff_altitude` above the pad, then hold), AUTO.LAND (descend at `land_speed`, disarm on
the pad), OFFBOARD (the latest SET_ATTITUDE_TARGET: body rates FRD → FLU, thrust through the
motor curve; attitude targets go through a P attitude loop). POSCTL, ALTCTL, STABILIZED and
MANUAL without a stick hold position too. The vehicle boots disarmed in AUTO.LOITER, resting on
a pad at `start` (the ground under it is at the pad's height); disarmed, the plant is not
integrated.

Offboard loss (PX4's COM_OF_LOSS_T): in OFFBOARD, a setpoint older than
`offboard_loss_timeout` (sim time) switches to AUTO.LOITER; entering OFFBOARD needs a setpoint
younger than that. All times are the plant's simulated time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..command import Command
from ..sim.plant import Plant, PlantParams
from ..validation import Params, finite, vector
from . import px4
from .px4 import MotorCurve

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class SitlParams(Params):
    """The simulated vehicle and the PX4 behaviour around it."""

    plant: PlantParams = field(default_factory=PlantParams)  # the true vehicle and what a flight adds (sim.faults)
    motors: MotorCurve = field(default_factory=MotorCurve)  # PX4's thrust setpoint → newtons
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, ENU, the pad the vehicle boots on
    start_yaw: float = 0.0  # rad, ENU heading at boot
    offboard_loss_timeout: float = 0.5  # s, PX4's COM_OF_LOSS_T
    takeoff_altitude: float = 2.5  # m above the pad, PX4's MIS_TAKEOFF_ALT
    land_speed: float = 0.7  # m/s, PX4's MPC_LAND_SPEED
    hold_accel_max: float = 8.0  # m/s², braking and hold acceleration limit
    seed: int = 0  # the plant's turbulence and estimate errors

    def __post_init__(self) -> None:
        if not isinstance(self.plant, PlantParams):
            raise ValueError(f"plant = {self.plant!r}: must be a sim.PlantParams")
        if not isinstance(self.motors, MotorCurve):
            raise ValueError(f"motors = {self.motors!r}: must be a sitl.MotorCurve")
        object.__setattr__(self, "start", vector("start", self.start, 3, unit="m"))
        finite("start_yaw", self.start_yaw, unit="rad")
        finite("offboard_loss_timeout", self.offboard_loss_timeout, 0.0, 10.0, strict=True, unit="s")
        finite("takeoff_altitude", self.takeoff_altitude, 0.0, 100.0, strict=True, unit="m")
        finite("land_speed", self.land_speed, 0.0, 5.0, strict=True, unit="m/s")
        finite("hold_accel_max", self.hold_accel_max, 0.0, 30.0, strict=True, unit="m/s²")
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0):
            raise ValueError(f"seed = {self.seed!r}: must be an integer >= 0")


def _yaw_quaternion(psi: float) -> np.ndarray:
    return np.array([math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)])


def _yaw_of(q) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class SimVehicle:
    """The vehicle's state machine around the plant; no sockets (`sitl.server` adds them)."""

    def __init__(self, params: SitlParams | None = None) -> None:
        self.params = params or SitlParams()
        p = self.params
        self.plant = Plant(p.plant)
        self.vehicle = p.plant.vehicle
        self._rng = np.random.default_rng(p.seed)
        pad = np.zeros(13)
        pad[0:3] = p.start
        pad[3:7] = _yaw_quaternion(p.start_yaw)
        self._pad = pad
        self.ground = float(p.start[2])
        self.plant.reset(pad, 0.0, seed=p.seed)
        self.t = 0.0  # s, simulated time since boot
        self.armed = False
        self.landed = True
        self.mode = (px4.AUTO, px4.AUTO_LOITER)
        self.setpoint: tuple[float, np.ndarray, np.ndarray | None] | None = None  # (thrust N, rates FLU, q target)
        self.setpoint_time = -math.inf  # s, sim time of the last setpoint
        self.setpoints = 0  # received in all
        self.events: list[tuple[float, str]] = []  # (sim time, what happened): mode changes, failsafes
        self._hold: np.ndarray | None = None  # hold target (ENU); None while braking
        self._hold_yaw = float(p.start_yaw)
        self._braking = False

    # -- what a ground station sees --------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """The true state (13,), ENU/FLU."""
        return self.plant.state

    def estimate(self) -> np.ndarray:
        """The state estimate the flight controller would publish (the plant's estimator errors)."""
        return self.plant.measure(self._rng) if self.armed else self.plant.state

    @property
    def mode_name(self) -> str:
        return px4.MODE_NAMES.get(self.mode, f"{self.mode}")

    def battery_voltage(self) -> float | None:
        b = self.plant.battery_state
        return None if b is None else b["voltage"]

    # -- commands ----------------------------------------------------------------------
    def arm(self, arm: bool, force: bool = False) -> int:
        if arm:
            if not self.armed:
                self.armed = True
                self._event("armed")
                if self.mode != (px4.OFFBOARD, 0):
                    self._start_hold()
            return ACCEPTED
        if self.armed and not self.landed and not force:
            return DENIED  # PX4 refuses to disarm in the air unless forced
        if self.armed:
            self.armed = False
            self._event("disarmed")
        return ACCEPTED

    def set_mode(self, main: int, sub: int = 0) -> int:
        mode = (int(main), int(sub) if int(main) == px4.AUTO else 0)
        if mode not in px4.MODE_NAMES or mode in ((px4.AUTO, px4.AUTO_MISSION), (px4.AUTO, px4.AUTO_RTL),
                                                  (px4.AUTO, px4.AUTO_READY)):
            return UNSUPPORTED
        if mode == (px4.OFFBOARD, 0) and self.t - self.setpoint_time > self.params.offboard_loss_timeout:
            return TEMPORARILY_REJECTED  # PX4: no offboard signal, no switch
        if mode == (px4.AUTO, px4.AUTO_TAKEOFF):
            if not self.armed:
                return TEMPORARILY_REJECTED
            self._hold = self.plant.state[0:3].copy()
            self._hold[2] = self.ground + self.params.takeoff_altitude
            self._braking = False
        elif mode != (px4.OFFBOARD, 0) and mode != (px4.AUTO, px4.AUTO_LAND) and mode != self.mode:
            self._start_hold()
        if mode != self.mode:
            self.mode = mode
            self._event(f"mode {self.mode_name}")
        return ACCEPTED

    def offboard_setpoint(self, type_mask: int, q_frd, rates_frd, thrust: float) -> None:
        """SET_ATTITUDE_TARGET: `type_mask` bits 1/2/4 ignore the roll/pitch/yaw rate, 64 the thrust,
        128 the attitude; body rates FRD [rad/s], q body FRD → NED, thrust normalised [0, 1]."""
        old_f, old_w, _ = self.setpoint if self.setpoint is not None else (
            self.vehicle.mass * self.vehicle.gravity, np.zeros(3), None)
        w = px4.P_BODY @ np.nan_to_num(np.asarray(rates_frd, dtype=np.float64))
        for i, bit in enumerate((1, 2, 4)):
            if type_mask & bit:
                w[i] = 0.0
        f = old_f if (type_mask & 64) or not math.isfinite(thrust) else self.params.motors.thrust(thrust)
        q_target = None
        if not type_mask & 128:
            qn = np.asarray(q_frd, dtype=np.float64)
            if np.all(np.isfinite(qn)) and np.linalg.norm(qn) > 0.5:
                q_target = px4.quaternion(px4.P_WORLD @ px4.rotation(qn / np.linalg.norm(qn)) @ px4.P_BODY)
        self.setpoint = (f, w, q_target)
        self.setpoint_time = self.t
        self.setpoints += 1

    # -- time ----------------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        """Advance the simulation by `duration` s (a whole number of plant steps, 1 ms by default)."""
        dt = self.params.plant.dt
        n = int(round(duration / dt))
        for _ in range(max(n, 0)):
            self._step(dt)

    def _step(self, dt: float) -> None:
        if self.mode == (px4.OFFBOARD, 0) and self.t - self.setpoint_time > self.params.offboard_loss_timeout:
            self.mode = (px4.AUTO, px4.AUTO_LOITER)
            self._event("failsafe: offboard lost, AUTO.LOITER")
            self._start_hold()
        if not self.armed:
            self.t += dt
            return
        x = self.plant.step(self._command(), dt)
        self.t += dt
        if x[2] <= self.ground and x[9] <= 0.0:  # on the ground: it carries what the rotors do not
            rest = self._pad.copy()
            rest[0:2] = x[0:2]
            rest[3:7] = _yaw_quaternion(_yaw_of(x[3:7]))
            self.plant.set_state(rest, reset_rate_loop=True)
            if not self.landed:
                self.landed = True
                if self.mode == (px4.AUTO, px4.AUTO_LAND):
                    self.armed = False
                    self._event("landed, disarmed")
        elif x[2] > self.ground + 0.05:
            self.landed = False

    def _command(self) -> Command:
        x = self.plant.state
        if self.mode == (px4.OFFBOARD, 0) and self.setpoint is not None:
            f, w, q_target = self.setpoint
            if q_target is not None:
                w = self._attitude_rates(x[3:7], q_target, w)
            return Command(f, w)
        if self.mode == (px4.AUTO, px4.AUTO_LAND):
            target = np.array([x[0], x[1], self.ground - 1.0])
            return self._position_command(x, target, np.array([0.0, 0.0, -self.params.land_speed]), descend=True)
        if (self.mode == (px4.AUTO, px4.AUTO_TAKEOFF) and self._hold is not None and abs(x[2] - self._hold[2]) < 0.1
                and np.linalg.norm(x[7:10]) < 0.3):
            self.mode = (px4.AUTO, px4.AUTO_LOITER)  # PX4: takeoff done, hold there
            self._event("takeoff done, mode AUTO.LOITER")
        if self._braking and np.linalg.norm(x[7:10]) < 0.3:
            self._braking = False
            self._hold = x[0:3].copy()
        target = x[0:3] if self._braking or self._hold is None else self._hold
        return self._position_command(x, target, np.zeros(3), braking=self._braking)

    def _start_hold(self) -> None:
        """Brake to rest, then hold where the vehicle stopped (PX4's hold)."""
        x = self.plant.state
        self._hold_yaw = _yaw_of(x[3:7])
        self._braking = bool(np.linalg.norm(x[7:10]) >= 0.3)
        self._hold = None if self._braking else x[0:3].copy()

    def _position_command(self, x, target, v_target, braking: bool = False, descend: bool = False) -> Command:
        """A PD position loop to an acceleration, thrust along it, a P attitude loop to body rates."""
        v = self.vehicle
        kp, kd = (0.0, 4.0) if braking else (4.0, 4.0)  # critically damped, poles at −2 /s
        e = target - x[0:3]
        if descend:
            e[2] = 0.0  # the land descent is a velocity target
        a = kp * e + kd * (v_target - x[7:10])
        n = np.linalg.norm(a)
        if n > self.params.hold_accel_max:
            a *= self.params.hold_accel_max / n
        f_vec = v.mass * (a + np.array([0.0, 0.0, v.gravity]))
        R = px4.rotation(x[3:7])
        thrust = float(np.clip(f_vec @ R[:, 2], v.thrust_min, v.thrust_max))
        z_b = f_vec / np.linalg.norm(f_vec)
        x_c = np.array([math.cos(self._hold_yaw), math.sin(self._hold_yaw), 0.0])
        y_b = np.cross(z_b, x_c)
        y_b /= np.linalg.norm(y_b)
        R_d = np.column_stack([np.cross(y_b, z_b), y_b, z_b])
        return Command(thrust, self._attitude_rates(x[3:7], px4.quaternion(R_d), np.zeros(3)))

    def _attitude_rates(self, q, q_target, feedforward) -> np.ndarray:
        """ω = 6 · 2 sign(e_w) e_xyz + ω_ff with e = q⁻¹ ⊗ q_target (body frame), clipped to the limits."""
        R_e = px4.rotation(q).T @ px4.rotation(q_target)
        e = px4.quaternion(R_e)
        w = 12.0 * e[1:4] + np.asarray(feedforward, dtype=np.float64)
        v = self.vehicle
        lim = np.array([v.omega_xy_max, v.omega_xy_max, v.omega_z_max])
        return np.clip(w, -lim, lim)

    def _event(self, what: str) -> None:
        self.events.append((round(self.t, 6), what))
