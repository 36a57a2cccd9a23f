"""Global guide: repairs a reference trajectory where it runs into obstacles (docs/planning.md).

    guide = GlobalGuide(scene)                      # GuideParams fields as keywords
    repair = guide.repair(trajectory, 0.0, trajectory.period)
    ref = RepairedTrajectory(trajectory, repair)    # a Trajectory: the base outside the detours
    with GuideService(guide, trajectory) as svc:    # or: the same, planned ahead in a thread
        ref = svc.trajectory(t)                     # each control period

Design (the decisions; docs/planning.md gives the reasons and the measured numbers):

- Blocked: the reference's positions, sampled every `sample_dt` = 0.02 s, where the
  scene's clearance (vehicle ball to nearest obstacle) is < `clearance` = 0.35 m.
- Stretches: a blocked interval [b0, b1] is repaired over [b0 − lead, b1 + lag]. Lead and
  lag are times (0.4 s): at speed v the detour starts v·lead metres ahead, so a fast
  reference starts earlier. Each is raised to the time a smoothstep sideways shift of the
  blocked depth d (clearance − the lowest clearance in the interval) takes at the
  lateral-acceleration bound, √(5.77 d / max_lateral_accel); and when the fitted curve's
  lateral acceleration ‖v × a‖ / ‖v‖ exceeds max_lateral_accel = 25 m/s², the stretch is
  lengthened (lead and lag × max(1.25, 1.1 √(a / a_max)), at most max_extension = 1 s,
  `growth_steps` = 4 times) and planned again; if it still exceeds the bound the least
  aggressive curve is kept with a note. Stretches that overlap merge; for a periodic
  reference they merge round the end of the loop, and a chain that would close the loop
  is cut in the middle of its longest free gap.
- Legs: a merged stretch's path passes through via points (the reference's position in
  the middle of a free gap ≥ via_gap = 1 s, and where the reference turns back), so A*
  follows the reference instead of cutting across it (a turn-around, a circle).
- A* (`astar`, Numba, nogil): 26-connected, Euclidean heuristic, binary heap with
  decrease-key over flat indices, on a grid of `resolution` = 0.15 m over the bounding
  box of the leg's reference grown by `margin` = 2 m, with the leg's start on a node.
  A cell is free where it lies within `margin` of the reference and its clearance (one
  vectorised scene.clearance call) is ≥ the clearance asked for. The edge cost is its
  length × (1 + penalty·φ(clearance) + deviation_penalty·d²), φ = 0 above 2 × clearance
  rising quadratically to 1 at clearance, d the cell's distance to the reference: the
  path keeps away from obstacles when it can and leaves the reference only where it must.
- Shortcut: from each kept vertex, the farthest later vertex whose straight segment keeps
  the clearance asked for (sampled every resolution/3) and costs no more than the path it
  replaces; scene.segment_collides confirms it.
- Re-timing: on each leg [τ_k, τ_k+1] the detour covers its length L_k while the reference
  covers L_ref,k: s_det(t) = S_k + Δs_ref(t) + (L_k − L_ref,k) W(t) / W(τ_k+1), W(t) =
  ∫ w |v_ref|, so its speed is the reference's times L_k / L_ref,k (the brief's
  L_det (s_ref(t) − s_ref(ts)) / L_ref) where the weight w = 1, and w blends in from 0
  over `ramp` = 0.4 s at the stretch's ends, where the curve must match the reference's
  velocity. The target y(t) = path(s_det(t)) is blended from the reference over the same
  ramp.
- Curve: a clamped B-spline of degree 7 (C⁶; degree 5 selectable), knots every
  min(τ/2, 0.15 m / v_max) s, minimising ∫‖p − y‖² + τ⁴ ∫‖p'' − a_ref‖² with p, v, a, j
  equal to the reference's at both ends (fixed exactly: the first and last four
  coefficients), inside a corridor |p_i − y_i| ≤ (clearance(y_i) − c_fit)/√3 per axis
  (c_fit = 0.75 × clearance; clearance is 1-Lipschitz, so the box lies where clearance ≥
  c_fit): one small QP per axis (OSQP). τ = smoothing = 0.5 s, then 0.25, 0.125 s.
- Checks and retries: the curve is accepted when its clearance, sampled every ≤ 3 cm, is
  ≥ accept_fraction × clearance = 0.175 m everywhere; otherwise less smoothing, then the
  grid with 1.3 and 1.6 × clearance, a grid twice as wide when no path exists, then a
  longer stretch. A stretch no retry repairs stays unrepaired, with the reason, in
  `Repair.failures`: `repair` never raises for a planning problem.
- Storage: a periodic reference's detours are stored in phase [0, period): a repair of
  one whole period applies to every loop, so a run of any length costs one plan. A
  repair's since/until gate limits it to the detour instances that start in that span
  (the service's first loop).
- `RepairedTrajectory(base, repairs)`: base.flat outside the detours, exactly; inside, the
  curve's p, v, a, j, s and the base's yaw, yaw rate and yaw acceleration.
- `GuideService`: plans windows (≈ 1 s; a loop holds a whole number) 3 s ahead of the
  time given to `advance(t)` in a daemon thread, adopts each at window start − 2 s,
  waiting for a late plan when wait=True (reproducible) or flying it unrepaired and
  counting `misses` when wait=False; a periodic reference is planned once per loop phase
  (service.py has the details).
"""
from __future__ import annotations

from .astar import astar
from .guide import Detour, Failure, GlobalGuide, Leg, Repair, is_periodic
from .params import GuideParams
from .repaired import RepairedTrajectory
from .service import GuideService

__all__ = ["Detour", "Failure", "GlobalGuide", "GuideParams", "GuideService", "Leg", "Repair", "RepairedTrajectory",
           "astar", "is_periodic"]
