"""The bridge's vehicle file: the controller's `VehicleParams` and the thrust map of one airframe.

    description = "450 mm quad, 4S, 10-inch props"   # optional
    preset = "paper_sim"          # optional: the VehicleParams to start from (paper_sim, paper_real)
    [vehicle]                     # VehicleParams fields: mass, inertia, t_min, t_max, …
    mass = 1.5
    [thrust_map]                  # ThrustMap fields, and one calibration:
    thr_mdl_fac = 0.3             #   rotor_thrust_max = 9.5            (N per rotor at throttle 1)
    hover_throttle = 0.42         #   or hover_throttle = 0.42          (with [vehicle] mass)
    battery_compensation = true   #   or rotor_constant + rotor_speed_max (N s²/rad², rad/s)
    voltage_reference = 16.8

Without a calibration the thrust map's T_max is the vehicle's t_max (Table I's rotor limit).
Loaded through the one TOML mechanism (`quadmppi.tomlfile`): an unknown key or a bad value is a
ValueError naming the file, the field, the value and what is allowed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .. import tomlfile
from ..io import atomic_path
from ..validation import Params
from ..vehicle import VehicleParams
from .thrust import ThrustMap

PRESETS = {"paper_sim": VehicleParams.paper_sim, "paper_real": VehicleParams.paper_real}
_CALIBRATION = ("hover_throttle", "rotor_constant", "rotor_speed_max")


@dataclass(frozen=True)
class Airframe(Params):
    """What the bridge needs to know of the vehicle it flies."""

    vehicle: VehicleParams = field(default_factory=VehicleParams.paper_sim)  # the controller's model and limits
    thrust_map: ThrustMap = field(default_factory=ThrustMap)  # collective N ↔ normalised thrust setpoint
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.vehicle, VehicleParams):
            raise ValueError(f"vehicle = {self.vehicle!r}: must be a VehicleParams")
        if not isinstance(self.thrust_map, ThrustMap):
            raise ValueError(f"thrust_map = {self.thrust_map!r}: must be a bridge.ThrustMap")
        if not isinstance(self.description, str):
            raise ValueError(f"description = {self.description!r}: must be a string")

    @classmethod
    def default(cls) -> "Airframe":
        """Table I's simulated vehicle, a linear map with T_max = t_max, no battery compensation."""
        v = VehicleParams.paper_sim()
        return cls(v, ThrustMap(rotor_thrust_max=v.t_max))

    @classmethod
    def from_dict(cls, spec: dict, source: str = "vehicle file") -> "Airframe":
        if not isinstance(spec, dict):
            raise ValueError(f"{source}: must be a table")
        for key in spec:
            if key not in ("description", "preset", "vehicle", "thrust_map"):
                raise ValueError(f"{source}: {key}: unknown table or key; expected one of description, preset, "
                                 "vehicle, thrust_map")
        preset = spec.get("preset", "paper_sim")
        if preset not in PRESETS:
            raise ValueError(f"{source}: preset = {preset!r}: expected one of {', '.join(PRESETS)}")
        vehicle = PRESETS[preset]()
        if "vehicle" in spec:
            vehicle = tomlfile.build(VehicleParams, spec["vehicle"], "vehicle", source, vehicle)
        table = spec.get("thrust_map", {})
        if not isinstance(table, dict):
            raise ValueError(f"{source}: thrust_map = {table!r}: must be a table")
        tomlfile.build(ThrustMap, {k: v for k, v in table.items() if k not in _CALIBRATION}, "thrust_map", source)
        cal = {k: table[k] for k in _CALIBRATION if k in table}
        rest = {k: tomlfile.toml_to_field(v) for k, v in table.items() if k not in _CALIBRATION}
        if cal and "rotor_thrust_max" in rest:
            raise ValueError(f"{source}: thrust_map: give rotor_thrust_max or {' / '.join(cal)}, not both")
        if not cal and "rotor_thrust_max" not in rest:
            rest["rotor_thrust_max"] = vehicle.t_max
        try:
            tmap = ThrustMap.calibrated(mass=vehicle.mass, gravity=vehicle.gravity, **cal, **rest)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: thrust_map.{exc}") from None
        desc = spec.get("description", "")
        if not isinstance(desc, str):
            raise ValueError(f"{source}: description = {desc!r}: must be a string")
        return cls(vehicle, tmap, desc)

    @classmethod
    def load(cls, path: str | Path) -> "Airframe":
        return cls.from_dict(tomlfile.read(path, "vehicle file"), source=str(path))

    def dumps(self) -> str:
        """The vehicle file of this airframe (every field written); `load` reads it back equal."""
        lines = [f"description = {tomlfile.value(self.description)}"] if self.description else []
        lines += tomlfile.table("vehicle", self.vehicle)
        lines += tomlfile.table("thrust_map", self.thrust_map)
        return "\n".join(lines).lstrip("\n") + "\n"

    def to_toml(self) -> str:
        return self.dumps()

    def to_dict(self) -> dict:
        import tomllib

        return tomllib.loads(self.dumps())

    def save(self, path: str | Path) -> None:
        with atomic_path(path) as tmp:
            tmp.write_text(self.dumps(), encoding="utf-8")
