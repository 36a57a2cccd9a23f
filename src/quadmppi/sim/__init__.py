"""The simulated quadrotor and the closed loop: `Plant`, `PlantParams`, `fly`, `FlightLog`;
what a real flight adds (`faults`, `wind`, `battery`, `estimator`)."""
from . import battery, estimator, faults, wind
from .flight import FlightLog, SceneWarning, check_start, fly
from .plant import Plant, PlantParams

__all__ = ["PlantParams", "Plant", "fly", "FlightLog", "SceneWarning", "check_start", "faults", "wind", "battery", "estimator"]
