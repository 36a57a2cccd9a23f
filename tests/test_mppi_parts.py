"""MPPI pieces: quaternion metric (eqs. 19–21), weights (eq. 4), noise, configuration."""
import math

import numpy as np
import pytest
from numba import njit

from quadmppi.mppi.config import MPPIConfig
from quadmppi.mppi.cost import quat_distance
from quadmppi.mppi.kernels import EXP_MIN, FAST, exp_parts, weighted_update
from quadmppi.mppi.noise import NORMALS, iteration_key, normals4


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


@pytest.mark.parametrize("metric", [0, 1])
def test_quat_distance_zero_for_q_and_minus_q(metric):
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        assert quat_distance(*q, *q, metric) == pytest.approx(0.0, abs=1e-6)
        assert quat_distance(*q, *(-q), metric) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("metric", [0, 1])
def test_quat_distance_largest_at_180_degrees(metric):
    q0 = _axis_angle([0, 0, 1], 0.0)
    angles = np.linspace(0, 2 * np.pi, 721)
    d = np.array([quat_distance(*q0, *_axis_angle([0.3, -1, 0.5], a), metric) for a in angles])
    assert angles[np.argmax(d)] == pytest.approx(np.pi, abs=1e-9)
    assert d[0] == pytest.approx(0, abs=1e-7) and d[-1] == pytest.approx(0, abs=1e-6)
    if metric == 0:
        assert d.max() == pytest.approx(1.0)  # eq. 21: 1 − cos²(θ/2) = sin²(θ/2)
        np.testing.assert_allclose(d, np.sin(angles / 2) ** 2, atol=1e-12)
    else:
        assert d.max() == pytest.approx(np.pi)  # eq. 19 is the rotation angle
        np.testing.assert_allclose(d, np.minimum(angles, 2 * np.pi - angles), atol=1e-6)


@pytest.mark.parametrize("lam", [1e-4, 1.0, 1e3])
def test_weights_sum_to_one_and_stay_finite(lam):
    rng = np.random.default_rng(1)
    K, N = 896, 15
    costs = 1e6 + rng.uniform(0, 5e3, K)
    noise = rng.normal(size=(K, N, 4))
    w, delta = np.zeros(K), np.zeros((N, 4))
    ess = weighted_update(costs, noise, lam, w, delta)
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.isfinite(delta))
    np.testing.assert_allclose(delta, np.tensordot(w, noise, axes=1), atol=1e-12)
    assert 1.0 <= ess <= K
    if lam == 1e-4:  # best-of-K: all weight on the cheapest rollout
        assert w[np.argmin(costs)] == pytest.approx(1.0)
        np.testing.assert_allclose(delta, noise[np.argmin(costs)])


@pytest.mark.parametrize("fast", [False, True])
def test_exp_parts_is_exp_on_its_domain(fast):
    """`exp_parts` (the fused update's weights): 2^m e^r = e^x for EXP_MIN < x ≤ 0 to the bounds
    its docstring states (tighter near 0, where the weights that matter lie), 1 exactly at 0, m
    a whole number and e^r within e^(±ln 2 / 2), compiled as the kernel has it (fast math) and
    without."""
    @njit(fastmath=FAST if fast else False)
    def parts(xs, p, m):
        for i in range(xs.shape[0]):
            p[i], m[i] = exp_parts(xs[i])

    xs = np.concatenate([-np.geomspace(1e-300, -EXP_MIN * (1 - 1e-12), 20000), -np.linspace(0.0, 40.0, 4001)])
    p, m = np.empty_like(xs), np.empty_like(xs)
    parts(xs, p, m)
    assert np.all(m == np.round(m)) and np.all(m >= -1022) and np.all(m <= 0)
    assert np.all((p >= math.sqrt(0.5) * (1 - 1e-15)) & (p <= math.sqrt(2.0) * (1 + 1e-15)))
    got, want = np.ldexp(p, m.astype(np.int64)), np.exp(xs)
    rel = np.abs(got - want) / want
    assert rel[xs > -20.0].max() <= 2e-15 and rel.max() <= 5e-14
    parts(np.zeros(1), p, m)
    assert (p[0], m[0]) == (1.0, 0.0)


def test_weights_uniform_for_equal_costs():
    K = 100
    w, delta = np.zeros(K), np.zeros((3, 4))
    noise = np.ones((K, 3, 4))
    ess = weighted_update(np.full(K, 7.0), noise, 1.0, w, delta)
    np.testing.assert_allclose(w, 1.0 / K)
    assert ess == pytest.approx(K)


def test_noise_is_standard_normal_and_independent():
    key = iteration_key(5, 17)
    x = np.array([normals4(NORMALS, key, k, j, 15) for k in range(2000) for j in range(15)])
    assert abs(x.mean()) < 0.01
    assert x.std() == pytest.approx(1.0, abs=0.01)
    c = np.corrcoef(x.T)
    assert np.abs(c - np.eye(4)).max() < 0.02
    # Successive steps of a rollout and neighbouring rollouts are uncorrelated too.
    y = x.reshape(2000, 15, 4)
    assert abs(np.corrcoef(y[:, :-1].ravel(), y[:, 1:].ravel())[0, 1]) < 0.02
    assert abs(np.corrcoef(y[:-1].ravel(), y[1:].ravel())[0, 1]) < 0.02
    # The empirical distribution is the normal one (Kolmogorov–Smirnov distance).
    s = np.sort(x.ravel())
    cdf = 0.5 * (1 + np.vectorize(math.erf)(s / math.sqrt(2)))
    assert np.max(np.abs(cdf - np.arange(1, len(s) + 1) / len(s))) < 0.01
    # A different iteration gives different numbers; the same key gives the same ones.
    z = np.array(normals4(NORMALS, iteration_key(5, 18), 0, 0, 15))
    assert not np.allclose(z, x[0])
    np.testing.assert_array_equal(np.array(normals4(NORMALS, key, 0, 0, 15)), x[0])


def test_iteration_key_is_the_uint64_hash_over_the_whole_seed_range():
    """`iteration_key` hands the hash Python ints (int64 of the same bits beyond int64's range):
    the keys are those of the hash on uint64 arguments, across the int64/uint64 boundary."""
    from quadmppi.mppi.noise import _key

    for seed in (0, 1, 12345, 2**63 - 1, 2**63, 2**64 - 1):
        for it in (0, 1, 2**31, 2**63 + 3):
            assert iteration_key(seed, it) == np.uint64(_key(np.uint64(seed), np.uint64(it))), (seed, it)
            assert isinstance(iteration_key(seed, it), np.uint64)
    assert iteration_key(0, 1) != iteration_key(0, 2) != iteration_key(1, 2)


def test_a_table_of_keys_is_the_keys_one_by_one():
    """`iteration_keys` (the controller's table, `MPPIController._key`) across the uint64 wrap
    and the int64/uint64 boundary; the controller's keys are these, across its table's ends."""
    import quadmppi as qm
    from quadmppi.mppi.noise import iteration_keys

    for seed, first in ((0, 0), (7, 2**63 - 2), (2**64 - 1, 2**64 - 3)):
        keys = iteration_keys(seed, first, 6)
        assert keys.dtype == np.uint64
        assert [int(k) for k in keys] == [int(iteration_key(seed, (first + i) % 2**64)) for i in range(6)]
    ctrl = qm.MPPIController(config=MPPIConfig(K=64, seed=3))
    assert [ctrl._key(i) for i in (0, 255, 256, 3, 1000)] == [iteration_key(3, i) for i in (0, 255, 256, 3, 1000)]


def test_normal_table_is_standard():
    assert len(NORMALS) == 1 << 16
    assert NORMALS.mean() == pytest.approx(0.0, abs=1e-15)
    assert np.mean(NORMALS**2) == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(NORMALS) > 0)  # quantiles, increasing
    np.testing.assert_allclose(NORMALS, -NORMALS[::-1], atol=1e-15)  # symmetric


def test_config_paper_is_table_ii():
    c = MPPIConfig.paper()
    assert (c.K, c.N, c.dt, c.lam) == (896, 15, 0.1, 1e-4)
    assert c.sigma == (0.60, 0.15, 0.15, 0.05)
    assert c.R == (0.01, 0.05, 0.05, 0.10) and c.R_delta == (0.05, 0.10, 0.10, 0.30)
    assert (c.c_p, c.c_v, c.c_q, c.c_w) == (400.0, 40.0, 20.0, 20.0)
    assert c.control_period == 0.01 and c.quat_metric == "approx" and c.input_cost == "absolute"


@pytest.mark.parametrize(
    "change, field",
    [({"K": 0}, "K"), ({"lam": -1.0}, "lam"), ({"sigma": (1, 2)}, "sigma"), ({"quat_metric": "euclid"}, "quat_metric"),
     ({"dt": float("nan")}, "dt"), ({"R": (1, 1, 1, -1)}, "R")],
)
def test_config_rejects_bad_values_naming_the_field(change, field):
    with pytest.raises(ValueError, match=rf"^{field}(\[\d\])? = "):
        MPPIConfig().replace(**change)


def test_non_finite_rollouts_get_no_weight_and_all_of_them_still_give_finite_weights():
    """A rollout whose state overflows costs COST_CAP, so it gets no weight, and with every
    rollout non-finite the weights and the update stay finite. (The fast-math kernel against
    exact IEEE arithmetic is tests/test_cuda_sim.py's: the CUDA simulator runs the same rollout
    body interpreted, and the costs agree to 1e-12 in free space and among obstacles.)"""
    import quadmppi as qm
    from quadmppi.mppi.cost import pack_cost
    from quadmppi.mppi.kernels import rollout_costs
    from quadmppi.world.collision import empty_packed
    from quadmppi.world.field import empty_field
    from quadmppi.world.moving import empty_chords

    veh, cfg = qm.VehicleParams.paper_sim(), MPPIConfig().replace(K=128)
    traj = qm.trajectories.get("line")
    ref = traj.sample(0.3 + np.arange(cfg.N + 1) * cfg.dt)
    x0 = ref.state[0] + np.r_[0.2, -0.1, 0.1, np.zeros(10)]
    nominal = np.column_stack([ref.thrust, ref.body_rates])[: cfg.N]
    lo = np.array([veh.thrust_min, -10, -10, -2.0])
    hi = np.array([veh.thrust_max, 10, 10, 2.0])
    # Non-finite rollouts get no weight, and all of them non-finite still give finite weights.
    noise, costs = np.zeros((cfg.K, cfg.N, 4)), np.zeros(cfg.K)
    bad = x0.copy()
    bad[7] = 1e308
    rollout_costs(veh.as_array(), pack_cost(cfg), empty_packed(0.25), empty_field(), empty_chords(), NORMALS, bad,
                  nominal[None], np.array([0, cfg.K]), nominal, nominal[0], ref.state, np.sqrt(cfg.sigma), lo, hi,
                  cfg.dt, iteration_key(1, 2), noise, costs, np.zeros((cfg.K, 1)), 0.0, np.zeros(0),
                  np.zeros((cfg.N, 4)))
    assert not np.any(costs < 1e300)
    w, delta = np.zeros(cfg.K), np.zeros((cfg.N, 4))
    weighted_update(costs, noise, 100.0, w, delta)
    assert np.all(np.isfinite(w)) and w.sum() == pytest.approx(1.0) and np.all(np.isfinite(delta))
    costs[5] = 3.0
    weighted_update(costs, noise, 100.0, w, delta)
    assert w[5] == pytest.approx(1.0)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_iteration_inputs_are_the_reference_inputs_the_resampled_nominal_and_their_casts(dtype):
    """`iteration_inputs` (one call before the rollouts) gives what its three parts give, in the
    views of its two buffers (`host_views`, `kernel_views`)."""
    from quadmppi.model.dynamics import P_ETA, P_SIZE
    from quadmppi.mppi.controller import (host_floats, host_views, iteration_inputs, kernel_floats, kernel_views,
                                          reference_inputs, resample_nominal)

    rng = np.random.default_rng(5)
    N, G1 = 15, 3
    thrust, ref, old = rng.uniform(5, 15, N + 1), rng.normal(size=(N + 1, 13)), rng.normal(size=(N, 4))
    hover, P, x0, u_prev = rng.normal(size=4), rng.normal(size=P_SIZE), rng.normal(size=13), rng.normal(size=4)
    means = rng.normal(size=(G1, N, 4))
    for kind in range(3):
        for tail in (False, True):
            want_u, want_base, want_nom = np.zeros((N, 4)), np.zeros((N, 4)), np.zeros((N, 4))
            reference_inputs(thrust, ref, P[P_ETA], kind, hover, want_u, want_base)
            resample_nominal(old, 1.3, want_u, tail, want_nom)
            want_means = means.copy()
            want_means[0] = want_nom
            host = np.zeros(host_floats(N, G1))
            hP, h_hover, ref_u, base, m = host_views.py_func(host, N)
            assert m.shape == (G1, N, 4) and np.shares_memory(m, host)
            hP[:], h_hover[:], m[:] = P, hover, means
            kern = np.zeros(kernel_floats(N, G1), dtype)
            outs = kernel_views.py_func(kern, N)  # P, x0, u_prev, means, base, ref
            assert [a.shape for a in outs] == [(P_SIZE,), (13,), (4,), (G1, N, 4), (N, 4), (N + 1, 13)]
            nom = np.zeros((N, 4))
            iteration_inputs(thrust, ref, old, 1.3, nom, x0, u_prev, host, kern, kind, tail)
            for got, want in ((ref_u, want_u), (base, want_base), (nom, want_nom), (m, want_means), (hP, P)):
                np.testing.assert_array_equal(got, want)
            for got, want in zip(outs, (P, x0, u_prev, want_means, want_base, ref)):
                np.testing.assert_array_equal(got, want.astype(dtype))


def test_finish_iteration_says_which_result_is_not_finite():
    import quadmppi as qm
    from quadmppi.mppi.controller import COMMAND_NOT_FINITE, UPDATE_NOT_FINITE, finish_iteration, limited_command

    v = qm.VehicleParams.paper_sim()
    P, lo = v.as_array(), np.array([v.thrust_min, -v.omega_xy_max, -v.omega_xy_max, -v.omega_z_max])
    hi = np.array([v.thrust_max, v.omega_xy_max, v.omega_xy_max, v.omega_z_max])
    x = np.zeros(13)
    x[3] = 1.0
    nominal, delta, out = np.tile([v.hover_thrust, 0.0, 0.0, 0.0], (15, 1)), np.full((15, 4), 0.1), np.empty(8)
    want_nominal = np.clip(nominal + delta, lo, hi)
    assert finish_iteration(nominal, x, out, delta, lo, hi, P, 0.05) == 0
    np.testing.assert_array_equal(nominal, want_nominal)  # the update, in place
    want = np.empty(4)
    assert limited_command(P, x, nominal[0], 0.05, lo, hi, want)
    np.testing.assert_array_equal(out[0:4], want)
    np.testing.assert_array_equal(out[4:8], nominal[0])  # the next iteration's u_prev, as it is
    assert np.all(out[0:4] >= lo) and np.all(out[0:4] <= hi)
    delta[3, 2] = np.nan
    assert finish_iteration(nominal, x, out, delta, lo, hi, P, 0.05) == UPDATE_NOT_FINITE
    x[10] = np.inf  # the rates the command is made feasible at
    nominal[:] = [v.hover_thrust, 0.0, 0.0, 0.0]
    assert finish_iteration(nominal, x, out, np.zeros((15, 4)), lo, hi, P, 0.05) == COMMAND_NOT_FINITE


@pytest.mark.parametrize("layout", ["history", "observer", "host", "kernel"])
def test_each_buffer_layout_gives_every_float_to_exactly_one_view(layout):
    """The views of the step's buffers (`observer.history_views`, `observer_views`,
    `controller.host_views`, `kernel_views`) partition their buffer: each float in one view only,
    none left over, with the shapes the compiled calls read."""
    from quadmppi.model.dynamics import P_SIZE
    from quadmppi.mppi.controller import host_floats, host_views, kernel_floats, kernel_views
    from quadmppi.mppi.observer import OBSERVER_FLOATS, history_floats, history_views, observer_views

    N, G1, cap = 15, 3, 11
    size, views = {
        "history": (history_floats(cap), lambda b: history_views.py_func(b)),
        "observer": (OBSERVER_FLOATS, lambda b: observer_views.py_func(b)),
        "host": (host_floats(N, G1), lambda b: host_views.py_func(b, N)),
        "kernel": (kernel_floats(N, G1), lambda b: kernel_views.py_func(b, N)),
    }[layout]
    buf = np.arange(size, dtype=np.float64)
    parts = views(buf)
    assert all(np.shares_memory(v, buf) for v in parts)
    np.testing.assert_array_equal(np.sort(np.concatenate([v.ravel() for v in parts])), buf)
    shapes = {"history": [(cap,), (cap, 4), (4,), (cap + 1, 4), (cap + 1,)],
              "observer": [(8,), (8, 8), (2, 3), (3, 2, 2), (1,), (3,), (11,), (4,), (4,), (2,), (3,)],
              "host": [(P_SIZE,), (4,), (N, 4), (N, 4), (G1, N, 4)],
              "kernel": [(P_SIZE,), (13,), (4,), (G1, N, 4), (N, 4), (N + 1, 13)]}[layout]
    assert [v.shape for v in parts] == shapes
