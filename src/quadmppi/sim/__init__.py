"""The simulated quadrotor and the closed loop: `Plant`, `PlantParams`, `fly`, `FlightLog`."""
from .flight import FlightLog, fly
from .plant import Plant, PlantParams

__all__ = ["PlantParams", "Plant", "fly", "FlightLog"]
