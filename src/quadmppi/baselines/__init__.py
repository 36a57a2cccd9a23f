"""Baseline controllers of the paper's comparison (Sec. IV-C): SE(3) and the MRS MPC."""
from .mpc import MPCController, MPCParams
from .se3 import SE3Controller, SE3Gains

__all__ = ["MPCController", "MPCParams", "SE3Controller", "SE3Gains"]
