"""The rollout model: scalar functions shared by the CPU and CUDA kernels."""
from .dynamics import derivative, feasible_input, rk4_step, P_SIZE

__all__ = ["derivative", "feasible_input", "rk4_step", "P_SIZE"]
