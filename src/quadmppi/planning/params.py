"""`GuideParams`: the global guide's settings, validated when made."""
from __future__ import annotations

from dataclasses import dataclass

from ..validation import Params, finite

__all__ = ["GuideParams"]


@dataclass(frozen=True)
class GuideParams(Params):
    """Settings of `GlobalGuide` (units in brackets; docs/planning.md gives the reasons).

    clearance [m]: the vehicle-ball clearance the repaired path keeps: grid cells are free
        where scene.clearance ≥ clearance (the scene's vehicle radius is already in it).
    resolution [m]: the A* grid's cell edge.
    lead, lag [s]: how long before / after a blocked interval a detour starts / ends, at
        least. They are times, so at speed v the detour starts v·lead metres ahead: a fast
        reference starts earlier. Each is raised to the time a smoothstep shift of the
        blocked depth takes at max_lateral_accel.
    max_extension [s]: the most that lead or lag may reach when a stretch is lengthened.
    max_lateral_accel [m/s²]: bound on the curve's acceleration normal to its velocity;
        a stretch whose curve exceeds it is lengthened, up to `growth_steps` times.
    growth_steps: how many times a stretch may be lengthened.
    margin [m]: how far the grid reaches beyond the bounding box of a leg's reference, and
        how far from the reference a path may go (the grid's corridor).
    penalty: weight of the clearance penalty in the A* edge cost.
    penalty_band: the penalty is 0 above penalty_band × clearance and grows quadratically
        to `penalty` at clearance.
    deviation_penalty [1/m²]: the A* edge cost factor grows by deviation_penalty × d² for
        a cell d metres from the reference, so the path leaves it only where it must.
    accept_fraction: a curve is accepted when its clearance, sampled every ≤ 3 cm, is at
        least accept_fraction × clearance everywhere.
    sample_dt [s]: step of the reference samples that find the blocked intervals.
    via_gap [s]: a free gap at least this long between two blocked intervals of a merged
        stretch puts a via point (the reference's position in its middle) on the path.
    smoothing [s]: the curve's smoothing time scale τ: it minimises ∫‖p − y‖² +
        τ⁶ ∫‖p‴ − j_ref‖² inside the clearance corridor (retried with τ/2 and τ/4).
    ramp [s]: how long the detour's speed ratio (L_det / L_ref) and its departure from the
        reference take to blend in at the stretch's ends.
    degree: the curve's spline degree: 7 (C⁶; p, v, a and jerk match the reference at both
        ends, so the body-rate reference is continuous too) or 5 (C⁴; p, v, a match).
    max_cells: the largest A* grid allowed (cells).
    floor [m]: the ground height: the path keeps the vehicle ball `clearance` above it
        (the scenes have no ground obstacle); None: no ground.
    """

    clearance: float = 0.35
    resolution: float = 0.15
    lead: float = 0.4
    lag: float = 0.4
    max_extension: float = 1.0
    max_lateral_accel: float = 25.0
    growth_steps: int = 4
    margin: float = 2.0
    penalty: float = 2.0
    penalty_band: float = 2.0
    deviation_penalty: float = 1.0
    accept_fraction: float = 0.5
    sample_dt: float = 0.02
    via_gap: float = 1.0
    smoothing: float = 0.5
    ramp: float = 0.4
    degree: int = 7
    max_cells: int = 3_000_000
    floor: float | None = 0.0

    def __post_init__(self) -> None:
        f = self._set
        f("clearance", finite("clearance", self.clearance, 0.0, 5.0, strict=True, unit="[m]"))
        f("resolution", finite("resolution", self.resolution, 0.01, 2.0, unit="[m]"))
        f("lead", finite("lead", self.lead, 0.0, 10.0, unit="[s]"))
        f("lag", finite("lag", self.lag, 0.0, 10.0, unit="[s]"))
        f("max_extension", finite("max_extension", self.max_extension, max(self.lead, self.lag), 20.0, unit="[s]"))
        f("max_lateral_accel", finite("max_lateral_accel", self.max_lateral_accel, 0.0, 1e3, strict=True,
                                      unit="[m/s²]"))
        f("growth_steps", _integer("growth_steps", self.growth_steps, 0, 20))
        f("margin", finite("margin", self.margin, 0.1, 50.0, unit="[m]"))
        f("penalty", finite("penalty", self.penalty, 0.0, 100.0))
        f("deviation_penalty", finite("deviation_penalty", self.deviation_penalty, 0.0, 1e3, unit="[1/m²]"))
        f("penalty_band", finite("penalty_band", self.penalty_band, 1.0, 10.0, strict=True))
        f("accept_fraction", finite("accept_fraction", self.accept_fraction, 0.0, 1.0, strict=True))
        f("sample_dt", finite("sample_dt", self.sample_dt, 1e-3, 0.2, unit="[s]"))
        f("smoothing", finite("smoothing", self.smoothing, 0.01, 5.0, unit="[s]"))
        f("via_gap", finite("via_gap", self.via_gap, 0.0, 100.0, unit="[s]"))
        f("ramp", finite("ramp", self.ramp, 0.0, 10.0, unit="[s]"))
        if self.degree not in (5, 7) or isinstance(self.degree, bool):
            raise ValueError(f"degree = {self.degree!r}: must be 5 or 7")
        f("max_cells", _integer("max_cells", self.max_cells, 1000, 10**9))
        if self.floor is not None:
            f("floor", finite("floor", self.floor, -1e4, 1e4, unit="[m]"))

    def _set(self, name: str, value) -> None:
        object.__setattr__(self, name, value)



def _integer(name: str, value, lo: int, hi: int) -> int:
    ok = isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi
    if not ok:
        raise ValueError(f"{name} = {value!r}: must be an integer >= {lo} and <= {hi}")
    return int(value)
