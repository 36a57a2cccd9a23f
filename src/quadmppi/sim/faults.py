"""Faults: plants that are wrong the way real vehicles are, as named presets and TOML files.

A fault is a `PlantParams`: the simulated vehicle with what a real flight adds — a true
vehicle that is not the controller's (mass, inertia), weak rotors, wind (mean, Dryden
turbulence, 1 − cos gusts) and drag, a battery whose voltage sags, an estimator with coloured
noise, bias and latency, command delay. Presets:

    from quadmppi.sim import faults
    faults.NAMES                      # ("none", "mass+20", …, "all")
    plant = faults.get("all")         # a PlantParams
    plant = faults.load("my.toml")    # the same from a file
    faults.describe("all")            # one line

A fault file has up to six tables; every key is a field of the type that table builds, and
a bad or unknown key is a ValueError naming it (`plant.wind[2] = nan: …`):

    description = "heavy, windy, late"   # optional
    base = "none"                         # optional: a preset to start from
    [vehicle]      # the true vehicle: VehicleParams fields, or mass_scale / inertia_scale
    mass_scale = 1.2
    [plant]        # PlantParams fields: rotor_efficiency, wind, drag_coefficient, command_delay, …
    wind = [5.0, 0.0, 0.0]
    [turbulence]   # sim.wind.Dryden: intensity = "light" | "moderate" | "severe", w20, altitude
    intensity = "moderate"
    [[gusts]]      # sim.wind.Gust: start, length, amplitude, hold
    start = 2.0
    length = 0.5
    amplitude = [4.0, 0.0, 0.0]
    [battery]      # sim.battery.Battery: state_of_charge, compensation, …
    [estimator]    # sim.estimator.EstimatorParams: position_std, …, latency
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from .. import tomlfile
from ..vehicle import VehicleParams
from .battery import Battery
from .estimator import EstimatorParams
from .plant import PlantParams
from .wind import Dryden, Gust

# Drag of a real 1.2 kg quadrotor: rotor drag ≈ 0.3 N s/m (Faessler et al., the paper's ref. [19],
# measured 0.3–0.5 on similar vehicles), about 8× what the controller's model assumes (0.04).
_DRAG = 0.3
_WIND = [5.0, 0.0, 0.0]  # m/s, a fresh breeze along x
_ESTIMATOR = {
    # an EKF fusing RTK GNSS and an IMU: coloured errors of a centimetre, a drift of another,
    # attitude and gyro noise, 10 ms from measurement to controller
    "position_std": 0.01, "position_tau": 0.2, "velocity_std": 0.03, "velocity_tau": 0.1,
    "position_bias_std": 0.01, "velocity_bias_std": 0.01, "bias_tau": 60.0, "latency": 0.01,
}
_WHITE = {"attitude_noise_std": 0.01, "rate_noise_std": 0.05}

PRESETS: dict[str, dict] = {
    "none": {"description": "the nominal plant: true vehicle = the controller's, calm air"},
    "mass+20": {"description": "true mass 20 % above the model's (a heavier battery, a payload)",
                "vehicle": {"mass_scale": 1.2}},
    "mass-15": {"description": "true mass 15 % below the model's", "vehicle": {"mass_scale": 0.85}},
    "rotors-85": {"description": "every rotor gives 85 % of its commanded thrust (worn props, hot motors)",
                  "plant": {"rotor_efficiency": [0.85, 0.85, 0.85, 0.85]}},
    "rotor1-70": {"description": "rotor 1 (front right) gives 70 % of its thrust: a chipped propeller",
                  "plant": {"rotor_efficiency": [0.7, 1.0, 1.0, 1.0]}},
    "drag": {"description": f"true drag {_DRAG} N s/m + 0.02 N s²/m² against the model's 0.04 N s/m",
             "plant": {"drag_coefficient": _DRAG, "drag_quadratic": 0.02}},
    "wind": {"description": f"5 m/s mean wind along x, drag {_DRAG} N s/m",
             "plant": {"wind": _WIND, "drag_coefficient": _DRAG}},
    "dryden-light": {"description": "5 m/s mean wind + light Dryden turbulence (W20 = 15 kt)",
                     "plant": {"wind": _WIND, "drag_coefficient": _DRAG}, "turbulence": {"intensity": "light"}},
    "dryden-moderate": {"description": "5 m/s mean wind + moderate Dryden turbulence (W20 = 30 kt)",
                        "plant": {"wind": _WIND, "drag_coefficient": _DRAG}, "turbulence": {"intensity": "moderate"}},
    "dryden-severe": {"description": "5 m/s mean wind + severe Dryden turbulence (W20 = 45 kt)",
                      "plant": {"wind": _WIND, "drag_coefficient": _DRAG}, "turbulence": {"intensity": "severe"}},
    "gusts": {"description": "1 − cos gusts of 5 m/s along x, 5 m/s along y, 2 m/s down, drag 0.3 N s/m",
              "plant": {"drag_coefficient": _DRAG},
              "gusts": [{"start": 2.0, "length": 0.5, "hold": 1.0, "amplitude": [5.0, 0.0, 0.0]},
                        {"start": 6.0, "length": 0.5, "hold": 1.0, "amplitude": [0.0, 5.0, 0.0]},
                        {"start": 10.0, "length": 0.5, "hold": 1.0, "amplitude": [0.0, 0.0, -2.0]}]},
    "battery": {"description": "a 4S pack at 40 % charge: thrust ∝ (V/V_full)² sags with load, no compensation",
                "battery": {"state_of_charge": 0.4}},
    "battery-comp": {"description": "the 40 % pack with PX4's voltage compensation (MC_BAT_SCALE_EN)",
                     "battery": {"state_of_charge": 0.4, "compensation": True, "compensation_resistance": 0.003}},
    "estimator": {"description": "RTK/EKF-like estimate: coloured noise 1 cm, 3 cm/s, 1 cm drift, 10 ms latency",
                  "plant": dict(_WHITE), "estimator": dict(_ESTIMATOR)},
    "delay": {"description": "20 ms transport delay of every command", "plant": {"command_delay": 0.02}},
    "all": {"description": "mass +20 %, 5 m/s wind + moderate Dryden, 0.85 rotors, the estimator's errors, "
                           "20 ms command delay",
            "vehicle": {"mass_scale": 1.2},
            "plant": {"wind": _WIND, "drag_coefficient": _DRAG, "rotor_efficiency": [0.85, 0.85, 0.85, 0.85],
                      "command_delay": 0.02, **_WHITE},
            "turbulence": {"intensity": "moderate"}, "estimator": dict(_ESTIMATOR)},
}
NAMES = tuple(PRESETS)

_SECTIONS = ("vehicle", "plant", "turbulence", "gusts", "battery", "estimator")
_TOP = ("description", "base") + _SECTIONS
_NESTED = ("vehicle", "turbulence", "gusts", "battery", "estimator")  # PlantParams fields that tables build


def get(name: str) -> PlantParams:
    """The preset `name` (one of NAMES) as a PlantParams."""
    if name not in PRESETS:
        raise ValueError(f"fault = {name!r}: expected one of {', '.join(NAMES)} or a .toml file")
    return from_dict(PRESETS[name], source=f"fault {name!r}")


def describe(name: str) -> str:
    """One line on what the preset or fault file does."""
    if name in PRESETS:
        return PRESETS[name]["description"]
    return str(_read(name).get("description", Path(name).stem))


def resolve(spec: str) -> tuple[str, PlantParams]:
    """(name, plant) for a preset name or the path of a fault TOML file."""
    if spec in PRESETS:
        return spec, get(spec)
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        return path.stem, load(path)
    raise ValueError(f"fault = {spec!r}: expected one of {', '.join(NAMES)} or a .toml file")


def load(path: str | Path) -> PlantParams:
    """A fault file (module docstring) as a PlantParams."""
    return from_dict(_read(path), source=str(path))


def _read(path: str | Path) -> dict:
    return tomlfile.read(path, "fault file")


def _build(cls, table, section: str, source: str, base=None, extra: tuple[str, ...] = ()):
    return tomlfile.build(cls, table, section, source, base, extra,
                          exclude=_NESTED if cls is PlantParams else ())


def from_dict(spec: dict, source: str = "fault", base: PlantParams | None = None) -> PlantParams:
    """A fault as a PlantParams from its tables (the TOML layout of the module docstring)."""
    if not isinstance(spec, dict):
        raise ValueError(f"{source}: must be a table")
    for key in spec:
        if key not in _TOP:
            raise ValueError(f"{source}: {key}: unknown table or key; expected one of {', '.join(_TOP)}")
    if base is None:
        b = spec.get("base", "none")
        if b == "none" or "base" not in spec:
            base = PlantParams()
        elif isinstance(b, str) and b in PRESETS and b != "none":
            base = get(b)
        else:
            raise ValueError(f"{source}: base = {b!r}: expected one of {', '.join(NAMES)}")
    if "description" in spec and not isinstance(spec["description"], str):
        raise ValueError(f"{source}: description = {spec['description']!r}: must be a string")
    changes = {}
    if "vehicle" in spec:
        table = dict(spec["vehicle"]) if isinstance(spec["vehicle"], dict) else spec["vehicle"]
        veh = _build(VehicleParams, table, "vehicle", source, base.vehicle, extra=("mass_scale", "inertia_scale"))
        for key, field in (("mass_scale", "mass"), ("inertia_scale", "inertia")):
            if key in table:
                s = table[key]
                if not (isinstance(s, (int, float)) and not isinstance(s, bool) and math.isfinite(s) and s > 0):
                    raise ValueError(f"{source}: vehicle.{key} = {s!r}: must be a finite number > 0")
                cur = getattr(veh, field)
                new = tuple(s * c for c in cur) if isinstance(cur, tuple) else s * cur
                veh = _build(VehicleParams, {field: new}, "vehicle", source, veh)
        changes["vehicle"] = veh
    if "turbulence" in spec:
        changes["turbulence"] = _build(Dryden, spec["turbulence"], "turbulence", source)
    if "gusts" in spec:
        g = spec["gusts"]
        if not isinstance(g, list):
            raise ValueError(f"{source}: gusts = {g!r}: must be an array of tables ([[gusts]])")
        changes["gusts"] = tuple(_build(Gust, t, f"gusts[{i}]", source) for i, t in enumerate(g))
    if "battery" in spec:
        changes["battery"] = _build(Battery, spec["battery"], "battery", source,
                                    base.battery if base.battery is not None else None)
    if "estimator" in spec:
        changes["estimator"] = _build(EstimatorParams, spec["estimator"], "estimator", source, base.estimator)
    plant = dataclasses.replace(base, **changes) if changes else base
    if "plant" in spec:
        plant = _build(PlantParams, spec["plant"], "plant", source, plant)
    return plant


def dumps(plant: PlantParams, description: str | None = None) -> str:
    """The fault file of `plant`: the fields that differ from `PlantParams()`; `load` reads it back equal."""
    ref = PlantParams()
    lines = [f"description = {tomlfile.value(description)}"] if description else []
    lines += tomlfile.table("vehicle", plant.vehicle, ref.vehicle)
    lines += tomlfile.table("plant", plant, ref, exclude=_NESTED)
    if plant.turbulence is not None:
        lines += tomlfile.table("turbulence", plant.turbulence)
    for g in plant.gusts:
        lines += ["", "[[gusts]]", *tomlfile.table("gusts", g)[2:]]
    if plant.battery is not None:
        lines += tomlfile.table("battery", plant.battery)
    lines += tomlfile.table("estimator", plant.estimator, ref.estimator)
    return "\n".join(lines).lstrip("\n") + "\n"
