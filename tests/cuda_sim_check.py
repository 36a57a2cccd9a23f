"""Helper of test_cuda_sim.py: runs the CUDA backend in a process of its own.

    python tests/cuda_sim_check.py INPUT.npz OUTPUT.npz

INPUT holds the cases that the test built and computed with the CPU kernels in its own
process; this process runs the same inputs through `quadmppi.mppi.cuda` and writes what
came out. The test starts it with NUMBA_ENABLE_CUDASIM=1 (Numba's CUDA simulator: it must
be set before numba.cuda is imported, hence a process of its own) and NUMBA_DISABLE_JIT=1
(the simulator hands kernels its own array objects, which compiled CPU functions cannot
take, so the shared model, cost, noise and collision functions run from their Python
source, as the CUDA compiler reads them). It also works on a real GPU without those
variables. Exit status 77 with a line 'SKIP: reason' means numba.cuda cannot run here.
"""
from __future__ import annotations

import sys
import warnings

import numpy as np

SKIP = 77


def _cases(data):
    names = sorted({k.split("/")[0] for k in data.files if k.startswith("case")})
    for name in names:
        yield name, {k.split("/", 1)[1]: data[k] for k in data.files if k.startswith(name + "/")}


def main(inp: str, out: str) -> int:
    # Without JIT the counter-based noise's uint64 products wrap (as intended) with a warning.
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    try:
        from quadmppi.mppi import cuda as qcuda
    except Exception as exc:  # pragma: no cover - depends on the installation
        print(f"SKIP: importing quadmppi.mppi.cuda failed: {exc!r}")
        return SKIP
    why = qcuda.unavailable_reason()
    if why is not None:
        print(f"SKIP: {why}")
        return SKIP
    from numba import cuda

    data = np.load(inp)
    res = {"implementation": np.array(str(getattr(cuda, "implementation", "?")))}
    for name, c in _cases(data):
        K, N = c["noise_shape"][0], c["noise_shape"][1]
        S = tuple(c[f"S{i}"] for i in range(6))
        F = (c["F0"], c["F1"], c["F2"])
        r = qcuda.CudaRollouts(c["P"], c["C"], S, c["std"], c["lo"], c["hi"], float(c["dt"]), int(K), int(N), F=F,
                               bounds=c["bounds"], moving=c["Q"].shape[1])
        costs, maha = np.zeros(K), np.zeros((K, c["means"].shape[0]))
        r.rollouts(c["x0"], c["nominal"], c["base"], c["u_prev"], c["ref"], np.uint64(c["key"]), costs,
                   means=c["means"], Q=c["Q"], maha=maha)
        shift = np.zeros(K)
        if maha.shape[1] > 1:
            from quadmppi.mppi.guides import mixture_shift

            mixture_shift(maha, np.diff(c["bounds"]) / K, shift)
        weights, delta = np.zeros(K), np.zeros((N, 4))
        ess = r.update(costs, float(c["lam"]), weights, delta, shift)
        res[f"{name}/maha"] = maha
        res[f"{name}/costs"] = costs
        res[f"{name}/noise"] = r.noise()
        res[f"{name}/weights"] = weights
        res[f"{name}/delta"] = delta
        res[f"{name}/ess"] = np.array(ess)

    if "ctrl/times" in data.files:
        import quadmppi as qm
        from quadmppi.mppi.config import MPPIConfig

        cfg = MPPIConfig(**{k: (v.item() if v.ndim == 0 else tuple(v.tolist()))
                            for k, v in ((k.split("/", 2)[2], data[k]) for k in data.files
                                         if k.startswith("ctrl/cfg/"))})
        scene = qm.scenes.get(str(data["ctrl/scene"]))
        ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), cfg, scene=scene, backend="cuda")
        traj = qm.trajectories.get(str(data["ctrl/trajectory"]))
        ctrl.reset(data["ctrl/states"][0], t=float(data["ctrl/times"][0]))
        cmds, costs, nominals = [], [], []
        for t, x in zip(data["ctrl/times"], data["ctrl/states"]):
            cmd = ctrl.step(float(t), x, traj)
            cmds.append(np.concatenate([[cmd.thrust], cmd.body_rates]))
            costs.append(ctrl.costs)
            nominals.append(ctrl.state.nominal.copy())
        res["ctrl/commands"] = np.array(cmds)
        res["ctrl/costs"] = np.array(costs)
        res["ctrl/nominals"] = np.array(nominals)
    np.savez(out, **res)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
