"""The float32 rollout kernel (`MPPIConfig(precision="float32")`): float32 all the way through,
and its costs, its update of the nominal and its closed loop within bounds of the float64 kernel."""
import numpy as np
import pytest

import quadmppi as qm
from quadmppi.model.dynamics import feasible_input, rk4_step
from quadmppi.mppi.cost import input_cost, tracking_cost

VEH = qm.VehicleParams.paper_sim()


def test_the_model_and_cost_functions_keep_float32_arguments_in_float32():
    """A float literal in them (Numba types it float64) would turn the float32 kernel's
    arithmetic into float64: their compiled signatures must return float32."""
    from numba import types

    f4 = np.float32
    P = tuple(VEH.as_array().astype(f4))
    x = tuple(f4(v) for v in (0, 0, 1, 1, 0, 0, 0, 0.5, 0, 0, 0.1, 0, 0))
    u = (f4(VEH.hover_thrust), f4(0.2), f4(-0.1), f4(0.05))
    fe = feasible_input(P, x[10], x[11], x[12], *u, f4(0.05))
    rk4_step(P, x, *(f4(v) for v in fe[:4]), f4(0.05))  # (a returned float32 comes back a Python float)
    C = tuple(qm.mppi.cost.pack_cost(qm.MPPIConfig()).astype(f4))
    tracking_cost(C, x, x)
    input_cost(C, *u, u, *u)
    for fn in (feasible_input, rk4_step, tracking_cost, input_cost):
        ret = fn.nopython_signatures[-1].return_type
        leaves = ret.types if isinstance(ret, types.BaseTuple) else (ret,)
        assert all(t == types.float32 for t in leaves), f"{fn.__name__} returns {ret}"


def _pair(K=512):
    cfg = qm.MPPIConfig().replace(K=K)
    return (qm.MPPIController(VEH, cfg.replace(precision="float64")),
            qm.MPPIController(VEH, cfg.replace(precision="float32")))


def test_float32_costs_and_update_are_within_rounding_of_float64():
    """Off the reference (so that the costs spread and the update is large), one iteration:
    costs within 1e-4 relative (float32's 6e-8 through 15 RK4 steps and the cost sums), and the
    update of the nominal within 1 % of its size (the weights exp(−S/λ) see those cost errors)."""
    traj = qm.trajectories.get("eight")
    s = traj.sample(np.array([0.4]), mass=VEH.mass)
    x = s.state[0] + np.r_[0.15, -0.1, 0.05, np.zeros(4), 0.3, 0.0, -0.2, 0.4, -0.3, 0.1]
    x[3:7] /= np.linalg.norm(x[3:7])
    out = []
    for ctrl in _pair():
        ctrl.reset(x, 0.4)
        before = ctrl._resample(ctrl.state, 0.4, np.tile(ctrl._hover, (ctrl.config.N, 1)))
        cmd = ctrl.step(0.4, x, traj)
        out.append((ctrl.costs, ctrl.state.nominal - before, cmd))
    (c64, d64, u64), (c32, d32, u32) = out
    assert np.ptp(c64) > 0.1 * np.median(c64)  # the costs do spread
    np.testing.assert_allclose(c32, c64, rtol=1e-4)
    size = np.abs(d64).max()
    assert size > 0.01  # an update to compare
    assert np.abs(d32 - d64).max() <= 0.01 * size
    assert u32.status == u64.status == "ok"
    assert u32.thrust == pytest.approx(u64.thrust, rel=1e-2, abs=1e-2)


@pytest.mark.parametrize("name", ["circle"])
def test_float32_closed_loop_tracks_as_float64(name):
    """The same seeded flight in both precisions: the tracking error within 5 %, every command
    finite and within the vehicle's limits."""
    traj = qm.trajectories.get(name)
    errs = []
    for ctrl in _pair(896):
        log = qm.fly(ctrl, traj, loops=1)
        u = log.command
        assert np.all(np.isfinite(u))
        assert np.all((u[:, 0] >= VEH.thrust_min - 1e-9) & (u[:, 0] <= VEH.thrust_max + 1e-9))
        errs.append(log.metrics()["error_mean_m"])
    assert errs[1] == pytest.approx(errs[0], rel=0.05)


def test_precision_is_checked_and_float32_is_the_default():
    with pytest.raises(ValueError, match=r"^precision = 'float16': expected one of float64, float32"):
        qm.MPPIConfig(precision="float16")
    ctrl = qm.MPPIController(VEH, qm.MPPIConfig(K=128))
    assert ctrl.precision == "float32" and ctrl._noise.dtype == np.float32
