"""MPPI: configuration, controller, cost terms and rollout kernels."""
from .config import MPPIConfig
from .controller import MPPIController, MPPIState

__all__ = ["MPPIConfig", "MPPIController", "MPPIState"]
