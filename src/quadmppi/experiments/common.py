"""What the experiments share: controllers by name, a loop over runs with a progress bar."""
from __future__ import annotations

from typing import Callable, Iterable

CONTROLLERS = ("mppi", "mpc", "se3", "se3-plain")
TABLE3_CONTROLLERS = ("mppi", "mpc", "se3")  # the paper's three


def make_controller(name: str, vehicle=None, K: int | None = None, seed: int = 0, config="default", scene=None):
    """A controller by name: "mppi" (config "default", "paper" or an `MPPIConfig`, e.g. from a
    file), "mpc", "se3" (with MRS's integrators and mass estimator) or "se3-plain" (without them).

    MPPI's "default" with a scene is the obstacle configuration (`obstacles.obstacle_config`:
    the 1.5 s horizon and K = 8192), the one the obstacle experiments fly; a given `MPPIConfig`
    is flown as it is (with `seed`, and `K` when given)."""
    import quadmppi as qm

    veh = vehicle or qm.VehicleParams.paper_sim()
    if name == "mppi":
        if isinstance(config, qm.MPPIConfig):
            cfg = config
        elif config == "paper":
            cfg = qm.MPPIConfig.paper()
        elif scene is not None:
            from .obstacles import obstacle_config

            cfg = obstacle_config()
        else:
            cfg = qm.MPPIConfig()
        cfg = cfg.replace(seed=seed, **({"K": K} if K else {}))
        return qm.MPPIController(veh, cfg, scene=scene)
    if name == "mpc":
        return qm.MPCController(veh)
    if name == "se3":
        return qm.SE3Controller(veh)
    if name == "se3-plain":
        from ..baselines.se3 import SE3Gains

        ctrl = qm.SE3Controller(veh, SE3Gains.plain())
        ctrl.name = "se3-plain"
        return ctrl
    raise ValueError(f"controller = {name!r}: expected one of {', '.join(CONTROLLERS)}")


def run_each(items: Iterable, run: Callable, progress: bool, desc: str, unit: str = "run",
             label: Callable = str) -> list:
    """[run(item) for item in items], with a tqdm bar on stderr when `progress` (and stderr a
    terminal), its postfix naming the item under way."""
    items = list(items)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=len(items), file=sys.stderr, unit=unit, desc=desc, disable=None)
    out = []
    try:
        for item in items:
            if bar is not None:
                bar.set_postfix_str(label(item))
            out.append(run(item))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out
