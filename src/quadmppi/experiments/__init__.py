"""The paper's experiments as functions: Table III, the obstacle runs (Sec. IV-D), the timing sweep (Fig. 3)."""
from . import common, obstacles, table3, timing

__all__ = ["common", "obstacles", "table3", "timing"]
