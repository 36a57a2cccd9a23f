"""The CUDA backend (quadmppi.mppi.cuda) against the CPU kernels, without a GPU.

1. Under Numba's CUDA simulator: the CUDA rollout kernel, its host class and a whole
   `MPPIController(..., backend="cuda").step` give the CPU kernels' costs, noise, weights,
   nominal update and commands for the same inputs and keys, in free space and among
   obstacles with some rollouts colliding. The simulator needs NUMBA_ENABLE_CUDASIM=1
   before numba.cuda is imported, so it runs in a process of its own
   (tests/cuda_sim_check.py), fed with the inputs and compared here with the CPU results
   computed in this process by the compiled CPU kernels.
2. Where libNVVM is found (the CUDA toolkit or the nvidia-nvvm wheel; no GPU needed): the
   kernels compile to PTX, i.e. the shared model, cost, noise and collision functions are
   valid CUDA device code. Skipped, with the reason, elsewhere.

On a GPU, benchmarks/gpu.sh runs the same comparison on the device (K = 1024, N = 15).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import quadmppi as qm
from quadmppi.mppi.config import MPPIConfig
from quadmppi.mppi.controller import MPPIController
from quadmppi.mppi.guides import mixture_shift
from quadmppi.mppi.kernels import rollout_costs, softmin_weights, weighted_sum
from quadmppi.mppi.noise import NORMALS, iteration_key

HELPER = Path(__file__).with_name("cuda_sim_check.py")
SIGMA = (4.0, 1.0, 1.0, 0.5)  # wide noise, so that the rollouts spread across the obstacle's edge
RTOL = 1e-12


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    src = str(Path(qm.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else src
    env.update(extra)
    return env


def _case(scene_name, K, N, pos, vel, seed, quat_metric="approx"):
    """Inputs of one kernel call, built from a controller's own packed arrays (with a scene: its
    distance field, and two guide blocks of 4 rollouts around perturbed copies of the nominal)."""
    cfg = MPPIConfig(K=K, N=N, sigma=SIGMA, guide_rollouts=4, global_guide=False, precision="float64",
                     quat_metric=quat_metric)
    scene = qm.scenes.get(scene_name) if scene_name else None
    ctrl = MPPIController(qm.VehicleParams.paper_sim(), cfg, scene=scene)
    rng = np.random.default_rng(seed)
    x0 = np.zeros(13)
    x0[0:3], x0[7:10] = pos, vel
    q = np.array([1.0, *rng.normal(0, 0.05, 3)])
    x0[3:7] = q / np.linalg.norm(q)
    x0[10:13] = rng.normal(0, 0.2, 3)
    nominal = np.clip(ctrl._hover + rng.normal(0, 0.3, (N, 4)) * [3, 1, 1, 0.3], ctrl._lo, ctrl._hi)
    base = ctrl._hover + rng.normal(0, 0.1, (N, 4))
    ref = np.tile(x0, (N + 1, 1))
    ref[:, 0:3] += np.arange(N + 1)[:, None] * cfg.dt * np.asarray(vel)
    G1 = ctrl._bounds.shape[0] - 1
    means = np.clip(nominal[None] + rng.normal(0, 0.5, (G1, N, 4)) * (np.arange(G1) > 0)[:, None, None],
                    ctrl._lo, ctrl._hi)
    c = dict(P=ctrl._P, C=ctrl._C, x0=x0, nominal=nominal, base=base, u_prev=ctrl._hover.copy(), ref=ref,
             std=ctrl._std, lo=ctrl._lo, hi=ctrl._hi, dt=np.array(cfg.dt), key=np.array(iteration_key(3, 7)),
             lam=np.array(cfg.lam), noise_shape=np.array([K, N, 4]), means=means, bounds=ctrl._bounds)
    for i, a in enumerate(ctrl._S):
        c[f"S{i}"] = a
    for i, a in enumerate(ctrl._F):
        c[f"F{i}"] = a
    c["Q"] = ctrl._Q
    # The CPU kernels, compiled, in this process.
    noise, costs, maha = np.zeros((K, N, 4)), np.zeros(K), np.zeros((K, G1))
    rollout_costs(ctrl._P, ctrl._C, ctrl._S, ctrl._F, ctrl._Q, NORMALS, x0, means, ctrl._bounds, base, c["u_prev"],
                  ref, ctrl._std, ctrl._lo, ctrl._hi, cfg.dt, iteration_key(3, 7), noise, costs, maha, 0.0, np.zeros(0),
                  np.zeros((N, 4)))
    shift = np.zeros(K)
    if G1 > 1:
        mixture_shift(maha, np.diff(ctrl._bounds) / K, shift)
    weights, delta = np.zeros(K), np.zeros((N, 4))
    ess = softmin_weights(costs, shift, cfg.lam, weights)
    weighted_sum(weights, noise, delta)
    return c, dict(costs=costs, noise=noise, weights=weights, delta=delta, ess=ess, maha=maha)


# name: (scene, K, N, position, velocity); the obstacle cases are placed so that some rollouts collide.
CASES = {
    "case_free": (None, 32, 5, (0.0, 0.0, 2.0), (3.0, 1.0, 0.0)),
    "case_pillar": ("pillar", 32, 5, (-1.6, 1.13, 3.0), (6.0, 0.0, 0.0)),  # cylinder
    "case_walls": ("line_walls", 16, 4, (-2.3, 2.0, 6.38), (6.0, 0.0, 0.0)),  # boxes: skims a wall's top
    "case_voxels": ("voxel_demo", 16, 4, (4.5, 0.0, 4.18), (6.0, 0.0, 0.0)),  # occupancy grid: over the block
    "case_angle": (None, 32, 5, (0.0, 0.0, 2.0), (-2.0, 3.0, 0.5)),  # eq. 19's metric (the kernel's other lane loop)
}
METRIC = {"case_angle": "angle"}  # the quaternion metric where not eq. 21's
CTRL = dict(scene="pillar", trajectory="pillar_line", t0=2.35, y=1.15, steps=3, K=32, N=5, guide_rollouts=4)


def _controller_case():
    """A few `step`s of a CPU controller beside the pillar, from states near the reference."""
    cfg = MPPIConfig(K=CTRL["K"], N=CTRL["N"], sigma=SIGMA, guide_rollouts=CTRL["guide_rollouts"], global_guide=False,
                     precision="float64")  # the CUDA kernel's precision: the CPU controller it is compared with
    traj = qm.trajectories.get(CTRL["trajectory"])
    times = CTRL["t0"] + 0.01 * np.arange(CTRL["steps"])
    states = traj.sample(times, mass=qm.VehicleParams.paper_sim().mass).state.copy()
    states[:, 1] += CTRL["y"]
    ctrl = MPPIController(qm.VehicleParams.paper_sim(), cfg, scene=qm.scenes.get(CTRL["scene"]))
    ctrl.reset(states[0], t=float(times[0]))
    cmds, costs, nominals = [], [], []
    for t, x in zip(times, states):
        cmd = ctrl.step(float(t), x, traj)
        cmds.append(np.concatenate([[cmd.thrust], cmd.body_rates]))
        costs.append(ctrl.costs)
        nominals.append(ctrl.state.nominal.copy())
    inp = {"ctrl/times": times, "ctrl/states": states, "ctrl/scene": np.array(CTRL["scene"]),
           "ctrl/trajectory": np.array(CTRL["trajectory"]), "ctrl/cfg/K": np.array(CTRL["K"]),
           "ctrl/cfg/N": np.array(CTRL["N"]), "ctrl/cfg/sigma": np.array(SIGMA),
           "ctrl/cfg/guide_rollouts": np.array(CTRL["guide_rollouts"]), "ctrl/cfg/global_guide": np.array(False)}
    return inp, dict(commands=np.array(cmds), costs=np.array(costs), nominals=np.array(nominals))


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """(CPU results, simulator results) for every case and the controller run."""
    inp, cpu = {}, {}
    for name, (scene, K, N, pos, vel) in CASES.items():
        c, r = _case(scene, K, N, pos, vel, seed=len(name), quat_metric=METRIC.get(name, "approx"))
        inp.update({f"{name}/{k}": v for k, v in c.items()})
        cpu[name] = r
    ci, cr = _controller_case()
    inp.update(ci)
    cpu["ctrl"] = cr
    d = tmp_path_factory.mktemp("cudasim")
    np.savez(d / "in.npz", **inp)
    proc = subprocess.run(
        [sys.executable, str(HELPER), str(d / "in.npz"), str(d / "out.npz")],
        env=_env(NUMBA_ENABLE_CUDASIM="1", NUMBA_DISABLE_JIT="1"),
        capture_output=True, text=True, timeout=600,
    )
    if proc.returncode == 77:
        pytest.skip(f"CUDA simulator unavailable: {proc.stdout.strip()[5:].strip()}")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = np.load(d / "out.npz")
    return cpu, {k: out[k] for k in out.files}


@pytest.mark.parametrize("name", list(CASES))
def test_cuda_kernel_equals_cpu_kernel(simulated, name):
    cpu, sim = simulated
    c = cpu[name]
    np.testing.assert_allclose(sim[f"{name}/costs"], c["costs"], rtol=RTOL, atol=0)
    np.testing.assert_allclose(sim[f"{name}/maha"], c["maha"], rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(sim[f"{name}/noise"], c["noise"], rtol=RTOL, atol=1e-15)
    # ω ∝ exp(−S/λ): a relative error ε of the costs is one of ε·S/λ in the weights
    finite = c["costs"][c["costs"] < 1e300]
    w_rtol = RTOL * (1.0 + float(finite.max()) / MPPIConfig().lam)
    np.testing.assert_allclose(sim[f"{name}/weights"], c["weights"], rtol=w_rtol, atol=1e-300)
    # eq. 5 sums in another (fixed) order on the device: equal up to rounding.
    np.testing.assert_allclose(sim[f"{name}/delta"], c["delta"], rtol=w_rtol, atol=1e-14)
    assert float(sim[f"{name}/ess"]) == pytest.approx(c["ess"], rel=w_rtol)
    if name in METRIC:  # the other metric does change the costs (its lane loop is the one run)
        scene, K, N, pos, vel = CASES[name]
        approx = _case(scene, K, N, pos, vel, seed=len(name))[1]["costs"]
        assert np.max(np.abs(approx - c["costs"]) / c["costs"]) > 1e-6
    if CASES[name][0] is not None:  # the obstacle cases do exercise the collision term both ways
        scene = CASES[name][0]
        collided = c["costs"] >= MPPIConfig().c_obs
        assert 0 < collided.sum() < len(collided), (scene, collided.sum())


def test_cuda_controller_step_equals_cpu(simulated):
    cpu, sim = simulated
    c = cpu["ctrl"]
    np.testing.assert_allclose(sim["ctrl/costs"], c["costs"], rtol=1e-11, atol=0)
    np.testing.assert_allclose(sim["ctrl/nominals"], c["nominals"], rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(sim["ctrl/commands"], c["commands"], rtol=1e-11, atol=1e-12)
    collided = c["costs"] >= MPPIConfig().c_obs
    assert collided.any() and not collided.all()


@pytest.mark.parametrize("scene_name, K, guide_rollouts", [(None, 300, 4), ("pillar", 200, 70), ("pillar", 64, 4)])
def test_fused_update_equals_the_weights_then_the_sum(scene_name, K, guide_rollouts):
    """Eqs. 4–5 fused into the kernel's blocks (lam > 0: each block's log-sum-exp share, joined
    in block order) give the delta and effective sample size of `softmin_weights` (with the
    mixture's correction) then `weighted_sum`, to rounding: over several blocks per component,
    partial last blocks, guide components, and colliding rollouts. The blocks' shares are
    rescaled by e^(z_b − max z), so the identity holds for any spread of costs."""
    N = 6
    cfg = MPPIConfig(K=K, N=N, sigma=SIGMA, guide_rollouts=guide_rollouts, global_guide=False, precision="float64")
    scene = qm.scenes.get(scene_name) if scene_name else None
    ctrl = MPPIController(qm.VehicleParams.paper_sim(), cfg, scene=scene)
    G1 = ctrl._bounds.shape[0] - 1
    assert (G1 > 1) == (scene is not None)
    rng = np.random.default_rng(K)
    x0 = np.zeros(13)
    x0[0:3], x0[3], x0[7:10] = (-1.6, 1.13, 3.0), 1.0, (6.0, 0.0, 0.0)
    nominal = np.clip(ctrl._hover + rng.normal(0, 0.3, (N, 4)) * [3, 1, 1, 0.3], ctrl._lo, ctrl._hi)
    means = np.clip(nominal[None] + rng.normal(0, 0.5, (G1, N, 4)) * (np.arange(G1) > 0)[:, None, None],
                    ctrl._lo, ctrl._hi)
    ref = np.tile(x0, (N + 1, 1))
    ref[:, 0] += np.arange(N + 1) * cfg.dt * 6.0
    args = (ctrl._P, ctrl._C, ctrl._S, ctrl._F, ctrl._Q, NORMALS, x0, means, ctrl._bounds, nominal.copy(),
            ctrl._hover.copy(), ref, ctrl._std, ctrl._lo, ctrl._hi, cfg.dt, iteration_key(5, 9))
    la = np.log(np.diff(ctrl._bounds) / K) if G1 > 1 else np.zeros(0)
    for lam in (cfg.lam, 1e-3 * cfg.lam):  # the second: the weights spread over many orders of magnitude
        noise, costs, maha = np.zeros((K, N, 4)), np.zeros(K), np.zeros((K, G1))
        assert math.isnan(rollout_costs(*args, noise, costs, maha, 0.0, la, np.zeros((N, 4))))
        shift = np.zeros(K)
        if G1 > 1:
            mixture_shift(maha, np.diff(ctrl._bounds) / K, shift)
        weights, delta = np.zeros(K), np.zeros((N, 4))
        ess = softmin_weights(costs, shift, lam, weights)
        weighted_sum(weights, noise, delta)
        fused = np.full((N, 4), np.nan)
        noise2, costs2, maha2 = np.zeros_like(noise), np.zeros_like(costs), np.zeros_like(maha)
        ess2 = rollout_costs(*args, noise2, costs2, maha2, lam, la, fused)
        np.testing.assert_array_equal(costs2, costs)  # the same rollouts
        np.testing.assert_array_equal(noise2, noise)
        if scene is not None:
            collided = costs >= cfg.c_obs
            assert 0 < collided.sum() < K
        np.testing.assert_allclose(fused, delta, rtol=1e-12, atol=1e-14 * np.abs(noise).max())
        assert ess2 == pytest.approx(ess, rel=1e-12)
        assert 1.0 <= ess2 <= K


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_a_fused_step_updates_by_the_weighted_noise_that_last_noise_draws_again(precision):
    """A controller step with the fused update stores no noise; `last_noise` draws it again from
    the step's inputs and key, and it is the noise that was weighted: the new nominal is
    clip(old + Σ ω_k δu^k) with ω from the step's costs (eq. 4) and δu from `last_noise` (eq. 5)."""
    cfg = MPPIConfig(K=200, precision=precision)
    ctrl = MPPIController(qm.VehicleParams.paper_sim(), cfg)
    traj = qm.trajectories.get("circle")
    x = traj.sample(np.array([0.5]), mass=ctrl.vehicle.mass).state[0].copy()
    x[0:3] += (0.2, -0.1, 0.1)
    ctrl.reset(x, 0.5)
    ctrl.step(0.5, x, traj)
    ctrl.step(0.51, x, traj)
    old = ctrl.last_inputs[1]
    noise = ctrl.last_noise()
    assert noise.dtype == np.dtype(precision) and np.abs(noise).max() > 0.1
    weights, delta = np.zeros(cfg.K), np.zeros((cfg.N, 4))
    ess = softmin_weights(ctrl.costs, np.zeros(cfg.K), cfg.lam, weights)
    weighted_sum(weights, noise, delta)
    assert ctrl.last_ess == pytest.approx(ess, rel=1e-9)
    np.testing.assert_allclose(ctrl.state.nominal, np.clip(old + delta, ctrl._lo, ctrl._hi), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(ctrl.last_noise(), noise)  # drawn again: the same numbers


def test_fused_update_of_all_non_finite_rollouts_is_uniform():
    """All rollouts non-finite (cost COST_CAP): every weight is 1/K, so the fused update is the mean
    noise and the effective sample size is K."""
    K, N = 200, 5
    cfg = MPPIConfig(K=K, N=N, precision="float64")
    ctrl = MPPIController(qm.VehicleParams.paper_sim(), cfg)
    x0 = np.zeros(13)
    x0[3], x0[7] = 1.0, 1e308
    nominal = np.tile(ctrl._hover, (N, 1))
    noise, costs, delta = np.zeros((K, N, 4)), np.zeros(K), np.zeros((N, 4))
    ess = rollout_costs(ctrl._P, ctrl._C, ctrl._S, ctrl._F, ctrl._Q, NORMALS, x0, nominal[None], ctrl._bounds,
                        nominal, ctrl._hover.copy(), np.tile(x0, (N + 1, 1)), ctrl._std, ctrl._lo, ctrl._hi, cfg.dt,
                        iteration_key(1, 2), noise, costs, np.zeros((K, 1)), cfg.lam, np.zeros(0), delta)
    assert np.all(costs >= 1e300)
    assert ess == pytest.approx(K, rel=1e-12)
    np.testing.assert_allclose(delta, noise.mean(axis=0), rtol=1e-12, atol=1e-15)


def test_backend_argument_is_checked():
    with pytest.raises(ValueError, match="backend = 'gpu'"):
        MPPIController(backend="gpu")


def test_cuda_backend_without_gpu_names_what_is_missing():
    code = (
        "import quadmppi as qm\n"
        "from quadmppi.mppi import cuda\n"
        "why = cuda.unavailable_reason()\n"
        "if why is None: print('AVAILABLE'); raise SystemExit(0)\n"
        "try:\n    qm.MPPIController(backend='cuda')\n"
        "except RuntimeError as e: print('ERR', e)\n"
    )
    env = _env()
    env.pop("NUMBA_ENABLE_CUDASIM", None)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    if proc.stdout.startswith("AVAILABLE"):
        pytest.skip("a CUDA GPU is available here")
    assert proc.stdout.startswith("ERR backend='cuda' is not available:"), proc.stdout
    assert "numba" in proc.stdout


PTX_CHECK = r"""
import sys
import numpy as np
from numba import cuda, typeof
from quadmppi.mppi import cuda as qcuda
from quadmppi.world.collision import empty_packed
import quadmppi as qm

from quadmppi.model.dynamics import P_SIZE
from quadmppi.mppi.cost import C_SIZE
from quadmppi.mppi.noise import NORMALS
from quadmppi.world.field import DistanceField
from quadmppi.world.moving import QCOLS

N, K, G1 = 15, 64, 4
scene = qm.scenes.get("voxel_demo")
S = scene.packed()  # every obstacle type's arrays, with a grid
F = DistanceField.from_scene(scene).packed
f8 = lambda *s: typeof(np.zeros(s))
arr = lambda a: typeof(np.ascontiguousarray(a).copy())
sig = (f8(P_SIZE), f8(C_SIZE), *(arr(a) for a in S), *(arr(a) for a in F), f8(N, 2, QCOLS), arr(NORMALS), f8(13),
       f8(G1, N, 4), typeof(np.zeros(G1 + 1, np.int64)), f8(N, 4), f8(4), f8(N + 1, 13), f8(4), f8(4), f8(4),
       typeof(0.05), typeof(np.uint64(1)), f8(K, N, 4), f8(K), f8(K, G1))
ptx, _ = cuda.compile_ptx(qcuda.rollout_kernel.py_func, sig, cc=(9, 0))
n1 = len(ptx)
ptx2, _ = cuda.compile_ptx(qcuda._partial_sums.py_func, (f8(K), f8(K, N, 4), typeof(8), f8(8, N, 4)), cc=(9, 0))
ptx3, _ = cuda.compile_ptx(qcuda._sum_chunks.py_func, (f8(8, N, 4), f8(N, 4)), cc=(9, 0))
print("PTX", n1, ptx.count("call.uni"), ".f64" in ptx)
"""


def test_cuda_kernels_compile_to_ptx():
    """Real CUDA compilation (typing, lowering, NVVM) of the kernels, no GPU needed."""
    env = _env()
    env.pop("NUMBA_ENABLE_CUDASIM", None)
    probe = subprocess.run(
        [sys.executable, "-c",
         "from numba.cuda.cudadrv.nvvm import NVVM\nfrom numba.cuda.cudadrv import nvrtc\n"
         "NVVM()\nnvrtc.get_supported_ccs()\n"],
        env=env, capture_output=True, text=True, timeout=120,
    )
    if probe.returncode != 0:
        lines = probe.stderr.strip().splitlines() or ["?"]
        last = next((ln for ln in reversed(lines) if "Error" in ln or "rror:" in ln), lines[-1]).strip()
        pytest.skip(f"libNVVM/NVRTC not found (CUDA toolkit or the nvidia-nvvm and nvidia-cuda-nvrtc wheels): "
                    f"{last[:160]}")
    proc = subprocess.run([sys.executable, "-c", PTX_CHECK], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith("PTX"), proc.stdout
