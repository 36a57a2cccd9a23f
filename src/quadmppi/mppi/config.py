"""MPPI parameters: the paper's Table II and the tuned default."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from ..validation import finite, flag
from .observer import ObserverParams

QUAT_METRICS = ("approx", "angle")  # eq. 21, eq. 19
INPUT_COSTS = ("absolute", "hover", "reference")
TAILS = ("hold", "reference")


def _vec(name: str, value, n: int, positive: bool = False) -> tuple[float, ...]:
    try:
        v = tuple(float(x) for x in value)
    except TypeError:
        raise ValueError(f"{name} = {value!r}: must be a sequence of {n} numbers") from None
    if len(v) != n or not all(math.isfinite(x) for x in v):
        raise ValueError(f"{name} = {value!r}: must be {n} finite numbers")
    if any(x < 0 or (positive and x == 0) for x in v):
        raise ValueError(f"{name} = {value!r}: entries must be {'> 0' if positive else '>= 0'}")
    return v


@dataclass(frozen=True)
class MPPIConfig:
    """Parameters of the MPPI controller (Alg. 1, eqs. 1–5, 16–22, Sec. IV-B).

    `MPPIConfig.paper()` is Table II exactly; `MPPIConfig()` is the configuration that
    tracks best on the plant (README, "Tuning"). Vary with `cfg.replace(K=4096)`.
    """

    K: int = 896  # rollouts
    N: int = 15  # prediction steps
    dt: float = 0.05  # s, prediction step (n = 5 control periods; Table II: 0.1, Sec. IV-B)
    control_period: float = 0.01  # s, 100 Hz
    lam: float = 100.0  # temperature λ of eq. 4, in cost units (Table II: 1e-4)
    sigma: tuple[float, float, float, float] = (0.60, 0.15, 0.15, 0.05)  # Σ diag: N², (rad/s)²
    R: tuple[float, float, float, float] = (0.01, 0.05, 0.05, 0.10)  # input weight, eq. 16
    R_delta: tuple[float, float, float, float] = (0.05, 0.10, 0.10, 0.30)  # input-change weight, eq. 16
    c_p: float = 3200.0  # position weight, eq. 18 [1/m²] (Table II: 400)
    c_v: float = 40.0  # velocity weight [s²/m²]
    c_q: float = 20.0  # attitude weight (on d_q²)
    c_w: float = 20.0  # body-rate weight [s²/rad²]
    c_obs: float = 1e6  # collision cost per colliding state, eq. 22
    obstacle_margin: float = 0.15  # m, added to the scene's vehicle radius in the rollouts' collision check
    quat_metric: str = "approx"  # "approx" = eq. 21, "angle" = eq. 19
    input_cost: str = "reference"  # ‖u − u_b‖²_R with u_b = 0 ("absolute", eq. 16), hover, or the flat reference input
    tail: str = "reference"  # how the re-sampled nominal is extended past its end: "hold" or the reference input
    seed: int = 0  # noise key
    # What the model gets wrong and when things happen (mppi/observer.py):
    disturbance_observer: bool = True  # estimate the external wrench and thrust scale and fly the rollouts with them
    observer: ObserverParams = field(default_factory=ObserverParams)  # the observer's tuning
    delay_compensation: bool = True  # plan from the state predicted through the commands still in flight
    command_delay: float = 0.0  # s, known delay from `step` returning to the command acting on the vehicle
    estimate_delay: float = 0.0  # s, known age of the state estimate when `step` receives it

    def __post_init__(self) -> None:
        for name, lo in (("K", 1), ("N", 1)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise ValueError(f"{name} = {v!r}: must be an integer >= {lo}")
        if self.K > 1 << 24:
            raise ValueError(f"K = {self.K}: must be <= {1 << 24}")
        for name in ("dt", "control_period", "lam"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r}: must be a finite number > 0")
        if self.control_period > self.dt:
            raise ValueError(f"control_period = {self.control_period}: must be <= dt = {self.dt}")
        for name in ("c_p", "c_v", "c_q", "c_w", "c_obs", "obstacle_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v!r}: must be a finite number >= 0")
        object.__setattr__(self, "sigma", _vec("sigma", self.sigma, 4))
        object.__setattr__(self, "R", _vec("R", self.R, 4))
        object.__setattr__(self, "R_delta", _vec("R_delta", self.R_delta, 4))
        for name, allowed in (("quat_metric", QUAT_METRICS), ("input_cost", INPUT_COSTS), ("tail", TAILS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected one of {', '.join(allowed)}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed = {self.seed!r}: must be an integer >= 0")
        flag("disturbance_observer", self.disturbance_observer)
        flag("delay_compensation", self.delay_compensation)
        if not isinstance(self.observer, ObserverParams):
            raise ValueError(f"observer = {self.observer!r}: must be an ObserverParams")
        for name in ("command_delay", "estimate_delay"):
            object.__setattr__(self, name, finite(name, getattr(self, name), lo=0.0, hi=0.5, unit="s"))

    @classmethod
    def paper(cls) -> "MPPIConfig":
        """Table II exactly, with the paper's cost forms (eq. 16 absolute input cost, hold tail) and,
        as in the paper, no disturbance observer nor delay compensation."""
        return cls(dt=0.1, lam=1e-4, c_p=400.0, input_cost="absolute", tail="hold", disturbance_observer=False,
                   delay_compensation=False)

    def replace(self, **changes) -> "MPPIConfig":
        return dataclasses.replace(self, **changes)

    @property
    def horizon(self) -> float:
        """Prediction horizon N·dt [s]."""
        return self.N * self.dt
