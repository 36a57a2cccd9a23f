"""What the experiments share: controllers by name."""
from __future__ import annotations

CONTROLLERS = ("mppi", "mpc", "se3")


def make_controller(name: str, vehicle=None, K: int | None = None, seed: int = 0, config: str = "default", scene=None):
    """A controller by name: "mppi" (config "default" or "paper"), "mpc" or "se3".

    MPPI's "default" with a scene is the obstacle configuration (`obstacles.obstacle_config`:
    the 1.5 s horizon and K = 8192), the one the obstacle experiments fly."""
    import quadmppi as qm

    veh = vehicle or qm.VehicleParams.paper_sim()
    if name == "mppi":
        if config == "paper":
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
    raise ValueError(f"controller = {name!r}: expected one of {', '.join(CONTROLLERS)}")
