"""quadmppi: real-time MPPI control of agile quadrotors (Minařík et al., IROS 2024).

    import quadmppi as qm
    veh = qm.VehicleParams.paper_sim()
    ctrl = qm.MPPIController(veh, qm.MPPIConfig())
    log = qm.sim.fly(ctrl, qm.trajectories.get("circle"), loops=3)
    print(log.metrics())
"""
from ._numba_cache import configure as _configure_numba_cache
from ._numba_cache import prefer_wide_vectors as _prefer_wide_vectors

_configure_numba_cache()  # before any kernel is defined: a cache keyed on the package's source
_prefer_wide_vectors()  # and before any is compiled: 512-bit vectors where the CPU has them

from . import experiments, reference, sim, world  # noqa: E402
from .baselines import MPCController, SE3Controller  # noqa: E402
from .command import Command  # noqa: E402
from .mppi import MPPIConfig, MPPIController  # noqa: E402
from .reference import Trajectory, trajectories  # noqa: E402
from .sim import FlightLog, PlantParams, fly  # noqa: E402
from .vehicle import VehicleParams  # noqa: E402
from .world import Scene, scenes  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Command", "FlightLog", "MPCController", "MPPIConfig", "MPPIController", "PlantParams", "SE3Controller",
    "Scene", "Trajectory", "VehicleParams", "experiments", "fly", "reference", "scenes", "sim", "trajectories",
    "world",
]
