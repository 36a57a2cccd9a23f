"""quadmppi: real-time MPPI control of agile quadrotors (Minařík et al., IROS 2024).

    import quadmppi as qm
    veh = qm.VehicleParams.paper_sim()
    ctrl = qm.MPPIController(veh, qm.MPPIConfig())
    log = qm.sim.fly(ctrl, qm.trajectories.get("circle"), loops=3)
    print(log.metrics())
"""
from . import experiments, reference, sim, world
from .baselines import MPCController, SE3Controller
from .command import Command
from .mppi import MPPIConfig, MPPIController
from .reference import Trajectory, trajectories
from .sim import FlightLog, PlantParams, fly
from .vehicle import VehicleParams
from .world import Scene, scenes

__version__ = "0.1.0"

__all__ = [
    "Command", "FlightLog", "MPCController", "MPPIConfig", "MPPIController", "PlantParams", "SE3Controller",
    "Scene", "Trajectory", "VehicleParams", "experiments", "fly", "reference", "scenes", "sim", "trajectories",
    "world",
]
