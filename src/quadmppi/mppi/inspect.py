"""Looking inside an iteration: the rollouts' paths, for figures (Fig. 1, Fig. 9)."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..model.dynamics import feasible_input, rk4_step


@njit(cache=True)
def rollout_paths(P, x0, nominal, noise, index, dt, out):
    """Positions x_0 … x_N of the rollouts `index` under u = nominal + noise[k] (eq. 2), (m, N+1, 3)."""
    N = nominal.shape[0]
    for r in range(index.shape[0]):
        k = index[r]
        x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6], x0[7], x0[8], x0[9], x0[10], x0[11], x0[12])
        out[r, 0, 0], out[r, 0, 1], out[r, 0, 2] = x[0], x[1], x[2]
        for j in range(N):
            u0 = nominal[j, 0] + noise[k, j, 0]
            u1 = nominal[j, 1] + noise[k, j, 1]
            u2 = nominal[j, 2] + noise[k, j, 2]
            u3 = nominal[j, 3] + noise[k, j, 3]
            fe = feasible_input(P, x[10], x[11], x[12], u0, u1, u2, u3, dt)
            x = rk4_step(P, x, fe[0], fe[1], fe[2], fe[3], dt)
            out[r, j + 1, 0], out[r, j + 1, 1], out[r, j + 1, 2] = x[0], x[1], x[2]


def last_rollouts(ctrl, count: int = 100, seed: int = 0):
    """The paths (count, N+1, 3) and costs (count,) of a sample of the last iteration's rollouts.

    The rollouts are re-simulated from the state, nominal and noise of the last `step`, so
    they are exactly the ones that were weighted.
    """
    x0, nominal = ctrl.last_inputs
    noise = ctrl.last_noise()
    K = ctrl.config.K
    rng = np.random.default_rng(seed)
    index = np.sort(rng.choice(K, size=min(count, K), replace=False)).astype(np.int64)
    out = np.empty((len(index), ctrl.config.N + 1, 3))
    rollout_paths(ctrl._P, x0, nominal, noise, index, ctrl.config.dt, out)
    return out, ctrl.costs[index]


def guide_rollouts(ctrl) -> list[tuple[str, np.ndarray]]:
    """[(policy name, positions (N+1, 3))] of the last iteration's unperturbed guide rollouts
    (the first rollout of each guide block, `mppi/guides.py`), re-simulated like `last_rollouts`."""
    from .guides import GUIDE_NAMES

    if ctrl.last_inputs is None or ctrl._policies.shape[0] == 0:
        return []
    x0, nominal = ctrl.last_inputs
    names = {v: k for k, v in GUIDE_NAMES.items()}
    index = ctrl._bounds[1:-1].astype(np.int64)
    out = np.empty((len(index), ctrl.config.N + 1, 3))
    rollout_paths(ctrl._P, x0, nominal, ctrl.last_noise(), index, ctrl.config.dt, out)
    return [(names[int(p)], out[i]) for i, p in enumerate(ctrl._policies)]
