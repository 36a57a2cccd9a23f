"""What of PX4 the simulated vehicle imitates: its custom modes, its frames, its motor curve.

Written apart from `quadmppi.bridge` on purpose (DESIGN.md: the two share only the MAVLink
protocol), so that a test between them checks one against the other: the frames here go
through rotation matrices, the bridge's through quaternion products.

PX4's custom mode (the heartbeat's `custom_mode`, and params 2–3 of MAV_CMD_DO_SET_MODE) is the
union {uint16 reserved; uint8 main_mode; uint8 sub_mode}: custom_mode = main << 16 | sub << 24.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..validation import Params, finite, integer

if TYPE_CHECKING:
    from ..vehicle import VehicleParams

# px4_custom_main_mode / px4_custom_sub_mode_auto (PX4 src/modules/commander/px4_custom_mode.h)
MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED = 1, 2, 3, 4, 5, 6, 7
AUTO_READY, AUTO_TAKEOFF, AUTO_LOITER, AUTO_MISSION, AUTO_RTL, AUTO_LAND = 1, 2, 3, 4, 5, 6
MODE_NAMES = {(MANUAL, 0): "MANUAL", (ALTCTL, 0): "ALTCTL", (POSCTL, 0): "POSCTL", (ACRO, 0): "ACRO",
              (OFFBOARD, 0): "OFFBOARD", (STABILIZED, 0): "STABILIZED", (AUTO, AUTO_READY): "AUTO.READY",
              (AUTO, AUTO_TAKEOFF): "AUTO.TAKEOFF", (AUTO, AUTO_LOITER): "AUTO.LOITER",
              (AUTO, AUTO_MISSION): "AUTO.MISSION", (AUTO, AUTO_RTL): "AUTO.RTL", (AUTO, AUTO_LAND): "AUTO.LAND"}


def custom_mode(main: int, sub: int = 0) -> int:
    return (int(main) << 16) | (int(sub) << 24)


def split_mode(value: int) -> tuple[int, int]:
    return (int(value) >> 16) & 0xFF, (int(value) >> 24) & 0xFF


# ENU ↔ NED (world) and FLU ↔ FRD (body) as matrices; each is its own inverse.
P_WORLD = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
P_BODY = np.diag([1.0, -1.0, -1.0])


def rotation(q) -> np.ndarray:
    """Body→world rotation matrix of a scalar-first unit quaternion."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def quaternion(R) -> np.ndarray:
    """Scalar-first unit quaternion (w ≥ 0) of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def to_ned(state) -> dict:
    """PX4's view of a quadmppi state: position/velocity NED, attitude FRD→NED, rates FRD, and the
    velocity in body FRD (ODOMETRY's twist frame)."""
    x = np.asarray(state, dtype=np.float64)
    R = P_WORLD @ rotation(x[3:7]) @ P_BODY
    v = P_WORLD @ x[7:10]
    return {"position": P_WORLD @ x[0:3], "q": quaternion(R), "R": R, "velocity": v,
            "velocity_body": R.T @ v, "rates": P_BODY @ x[10:13]}


@dataclass(frozen=True)
class MotorCurve(Params):
    """The simulated vehicle's response to PX4's normalised thrust setpoint u ∈ [0, 1]:
    collective thrust F = n T_max (f u² + (1 − f) u) at full battery (a battery in the plant then
    scales it by (V/V_full)²). Read from the `[thrust_map]` table of a vehicle file."""

    rotor_thrust_max: float = 19.0  # N, one rotor at u = 1
    thr_mdl_fac: float = 0.0  # -, f
    rotors: int = 4

    def __post_init__(self) -> None:
        finite("rotor_thrust_max", self.rotor_thrust_max, 0.0, strict=True, unit="N")
        finite("thr_mdl_fac", self.thr_mdl_fac, 0.0, 1.0)
        if not (isinstance(self.rotors, int) and not isinstance(self.rotors, bool) and self.rotors >= 1):
            raise ValueError(f"rotors = {self.rotors!r}: must be an integer >= 1")

    def thrust(self, u: float) -> float:
        """Collective thrust [N] at the setpoint u (clipped to [0, 1])."""
        u = min(max(float(u), 0.0), 1.0)
        f = self.thr_mdl_fac
        return self.rotors * self.rotor_thrust_max * (f * u * u + (1.0 - f) * u)


def read_vehicle_file(path) -> tuple["VehicleParams", MotorCurve, list[str]]:
    """The simulated vehicle of a bridge vehicle file (the same TOML, read here on its own): the
    `[vehicle]` table (from `preset`) and the motor curve of `[thrust_map]` (rotor_thrust_max, or
    hover_throttle with the mass, or rotor_constant × rotor_speed_max²; thr_mdl_fac; rotors).
    Returns the keys that concern the flight controller's side only (battery compensation), which
    the vehicle does not use, so that the caller can say so."""
    from .. import tomlfile
    from ..vehicle import VehicleParams

    spec = tomlfile.read(path, "vehicle file")
    source = str(path)
    for key in spec:
        if key not in ("description", "preset", "vehicle", "thrust_map"):
            raise ValueError(f"{source}: {key}: unknown table or key; expected one of description, preset, vehicle, "
                             "thrust_map")
    if not isinstance(spec.get("description", ""), str):
        raise ValueError(f"{source}: description = {spec['description']!r}: must be a string")
    presets = {"paper_sim": VehicleParams.paper_sim, "paper_real": VehicleParams.paper_real}
    preset = spec.get("preset", "paper_sim")
    if preset not in presets:
        raise ValueError(f"{source}: preset = {preset!r}: expected one of {', '.join(presets)}")
    vehicle = presets[preset]()
    if "vehicle" in spec:
        vehicle = tomlfile.build(VehicleParams, spec["vehicle"], "vehicle", source, vehicle)
    table = spec.get("thrust_map", {})
    if not isinstance(table, dict):
        raise ValueError(f"{source}: thrust_map = {table!r}: must be a table")
    controller_side = ("battery_compensation", "voltage_reference", "max_compensation")
    calibration = ("hover_throttle", "rotor_constant", "rotor_speed_max")
    curve = {k: v for k, v in table.items() if k not in controller_side + calibration}
    f = curve.get("thr_mdl_fac", 0.0)
    n = curve.get("rotors", 4)
    try:
        if "hover_throttle" in table:
            u = finite("hover_throttle", table["hover_throttle"], 0.0, 1.0, strict=True)
            f = finite("thr_mdl_fac", f, 0.0, 1.0)
            n = integer("rotors", n, lo=1)
            curve["rotor_thrust_max"] = vehicle.mass * vehicle.gravity / (n * (f * u * u + (1 - f) * u))
        elif "rotor_constant" in table:
            k = finite("rotor_constant", table["rotor_constant"], 0.0, strict=True, unit="N s²/rad²")
            w = finite("rotor_speed_max", table.get("rotor_speed_max"), 0.0, strict=True, unit="rad/s")
            curve["rotor_thrust_max"] = k * w * w
        elif "rotor_thrust_max" not in curve:
            curve["rotor_thrust_max"] = vehicle.t_max
    except ValueError as exc:
        raise ValueError(f"{source}: thrust_map.{exc}") from None
    motors = tomlfile.build(MotorCurve, curve, "thrust_map", source)
    return vehicle, motors, [k for k in controller_side if k in table]
