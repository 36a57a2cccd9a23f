"""The paper's experiments as functions: Table III, the obstacle runs (Sec. IV-D), the timing sweep (Fig. 3),
and the fault suite."""
from . import common, faults, obstacles, table3, timing

__all__ = ["common", "faults", "obstacles", "table3", "timing"]
