"""MPPI parameters: the paper's Table II and the tuned default."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..planning.params import GuideParams
from ..validation import Params, choice, finite, flag, instance, integer, names, vector
from .observer import ObserverParams

QUAT_METRICS = ("approx", "angle")  # eq. 21, eq. 19
INPUT_COSTS = ("absolute", "hover", "reference")
TAILS = ("hold", "reference")
GUIDES = ("se3", "global", "brake")
COLLISION_CHECKS = ("field", "exact")
PRECISIONS = ("float64", "float32")


def _planner() -> GuideParams:
    """The global guide's settings for MPPI: `GuideParams()` with a stronger pull to the reference
    (deviation penalty 5 instead of 1), so that detours hug the obstacles."""
    return GuideParams(deviation_penalty=5.0)


@dataclass(frozen=True)
class MPPIConfig(Params):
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
    c_clear: float = 2000.0  # weight of the graded clearance term c_clear (1 − max(c, −m)/m)² per step (cost.obstacle_sum)
    clearance_margin: float = 0.3  # m, margin m of the graded clearance term (beyond obstacle_margin)
    collision_check: str = "field"  # the rollouts' obstacle queries: "field" (distance field, O(1)) or "exact"
    field_resolution: float = 0.1  # m, cell of the distance field (interpolation error ≤ (√3/2)·resolution)
    # Guide samples (mppi/guides.py) and the global guide (planning.py): used when there is a scene
    guides: tuple[str, ...] = ("se3", "global", "brake")  # ancillary policies whose rollouts join the sample set
    guide_rollouts: int = 64  # rollouts drawn around each guide's sequence (a multiple of 64 runs fastest)
    guide_correction: bool = True  # importance-sampling correction of the mixture (Biased-MPPI); False: cost only
    global_guide: bool = True  # repair the reference where it runs into obstacles (planning.GlobalGuide)
    guide_clearance: float = 0.15  # m, clearance of the repaired reference beyond obstacle_margin
    track_guide: bool = True  # the rollouts' cost tracks the repaired reference (False: only the "global" guide follows it)
    track_deviation: float = 1.5  # m, ... but only the detours that leave the reference by more than this (dead ends)
    planner: GuideParams = field(default_factory=_planner)  # the global guide's settings (its clearance is set from the two above)
    # Temperature
    adaptive_lambda: bool = False  # adapt λ every iteration to hold the ESS near ess_target·K
    ess_target: float = 0.02  # fraction of K, target effective sample size of adaptive λ
    lam_range: tuple[float, float] = (1.0, 1e5)  # bounds of adaptive λ, cost units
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
    # step's time budget [s]: when the iteration takes longer (a stalled core, a loaded machine) the previous
    # nominal advanced in time is returned (`planned`), the miss counted; the late result is the next plan.
    # None: no budget, so that a seeded run is the same on any machine (a deadline makes results timing-dependent).
    deadline: float | None = None
    # The CPU rollout kernel's floats: float32 puts twice the rollouts in a vector register (the
    # iteration ~15-25 % faster, tracking the same to 5 digits: benchmarks/RESULTS.md, issue #15); the
    # host (nominal, weights, update) stays float64; tests/test_precision.py bounds the difference.
    # The CUDA kernel runs float64 whatever this says (`MPPIController.precision` is what runs).
    precision: str = "float32"

    def __post_init__(self) -> None:
        def put(name, v):
            object.__setattr__(self, name, v)

        put("K", integer("K", self.K, 1, 1 << 24))
        put("N", integer("N", self.N, 1))
        for name in ("dt", "control_period", "lam"):
            put(name, finite(name, getattr(self, name), lo=0.0, strict=True, unit="" if name == "lam" else "s"))
        if self.control_period > self.dt:
            raise ValueError(f"control_period = {self.control_period}: must be <= dt = {self.dt}")
        for name in ("c_p", "c_v", "c_q", "c_w", "c_obs", "obstacle_margin", "c_clear", "clearance_margin",
                     "guide_clearance", "track_deviation"):
            put(name, finite(name, getattr(self, name), lo=0.0))
        for name in ("sigma", "R", "R_delta"):
            put(name, vector(name, getattr(self, name), 4, lo=0.0))
        put("field_resolution", finite("field_resolution", self.field_resolution, lo=0.01, hi=1.0, unit="m"))
        put("guides", names("guides", self.guides, GUIDES))
        put("guide_rollouts", integer("guide_rollouts", self.guide_rollouts, 1))
        for name in ("guide_correction", "global_guide", "track_guide", "adaptive_lambda", "disturbance_observer",
                     "delay_compensation"):
            flag(name, getattr(self, name))
        put("ess_target", finite("ess_target", self.ess_target, lo=0.0, hi=1.0, strict=True))
        put("lam_range", vector("lam_range", self.lam_range, 2, lo=0.0, strict=True))
        if self.lam_range[0] > self.lam_range[1]:
            raise ValueError(f"lam_range = {self.lam_range!r}: must be two numbers 0 < min <= max")
        for name, allowed in (("quat_metric", QUAT_METRICS), ("input_cost", INPUT_COSTS), ("tail", TAILS),
                              ("collision_check", COLLISION_CHECKS), ("precision", PRECISIONS)):
            choice(name, getattr(self, name), allowed)
        put("seed", integer("seed", self.seed, 0))
        instance("planner", self.planner, GuideParams)
        instance("observer", self.observer, ObserverParams)
        for name in ("command_delay", "estimate_delay"):
            put(name, finite(name, getattr(self, name), lo=0.0, hi=0.5, unit="s"))
        if self.deadline is not None:
            put("deadline", finite("deadline", self.deadline, lo=0.0, hi=1.0, strict=True, unit="s (or None: no budget)"))

    @classmethod
    def paper(cls) -> "MPPIConfig":
        """Table II exactly, with the paper's cost forms (eq. 16 absolute input cost, hold tail) and,
        as in the paper, no disturbance observer nor delay compensation, and eq. 22 alone for the
        obstacles (the indicator on the exact primitives, no guides, no global guide)."""
        return cls(dt=0.1, lam=1e-4, c_p=400.0, input_cost="absolute", tail="hold", disturbance_observer=False,
                   delay_compensation=False, c_clear=0.0, collision_check="exact", guides=(), global_guide=False)

    @property
    def horizon(self) -> float:
        """Prediction horizon N·dt [s]."""
        return self.N * self.dt
