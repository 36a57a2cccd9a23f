"""The simulated quadrotor and the closed loop: `Plant`, `PlantParams`, `fly`, `FlightLog`;
what a real flight adds (`faults`, `wind`, `battery`, `estimator`)."""
from . import battery, estimator, faults, wind
from .flight import FlightLog, fly
from .plant import Plant, PlantParams

__all__ = ["PlantParams", "Plant", "fly", "FlightLog", "faults", "wind", "battery", "estimator"]
