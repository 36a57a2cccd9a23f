"""Guide samples (mppi/guides.py), the mixture's importance correction and adaptive λ (mppi/kernels.py)."""
import math

import numpy as np
import pytest

import quadmppi as qm
from quadmppi.mppi.guides import (GUIDE_BRAKE, GUIDE_SE3, guide_sequences, mixture_shift, se3_input)
from quadmppi.mppi.kernels import adapt_temperature, softmin_weights
from quadmppi.model.dynamics import feasible_input, rk4_step

VEH = qm.VehicleParams.paper_sim()
LO = np.array([VEH.thrust_min, -VEH.omega_xy_max, -VEH.omega_xy_max, -VEH.omega_z_max])
HI = np.array([VEH.thrust_max, VEH.omega_xy_max, VEH.omega_xy_max, VEH.omega_z_max])


def _level(p=(0.0, 0.0, 3.0), v=(0.0, 0.0, 0.0)):
    x = np.zeros(13)
    x[0:3], x[3], x[7:10] = p, 1.0, v
    return x


def test_se3_guide_law_holds_hover_at_the_reference():
    P = VEH.as_array()
    x = tuple(_level())
    f, wx, wy, wz = se3_input(P, x, 0.0, 0.0, 3.0, 0, 0, 0, 0, 0, 0, 0.0, 12.0, 6.0, 15.0, 8.0)
    assert f == pytest.approx(VEH.mass * VEH.gravity, rel=1e-12)
    assert (wx, wy, wz) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_se3_guide_law_tilts_towards_the_error():
    """A reference 1 m ahead in +x: the law pitches the thrust towards +x (body rate ω_y > 0 in FLU)."""
    P = VEH.as_array()
    f, wx, wy, wz = se3_input(P, tuple(_level()), 1.0, 0.0, 3.0, 0, 0, 0, 0, 0, 0, 0.0, 12.0, 6.0, 15.0, 8.0)
    assert wy > 0.0 and abs(wx) < 1e-12
    assert f == pytest.approx(VEH.mass * VEH.gravity)  # F_d · z_b: the vertical part, body still level


def _fly(P, x0, seq, dt):
    x = tuple(x0)
    for u in seq:
        fe = feasible_input(P, x[10], x[11], x[12], u[0], u[1], u[2], u[3], dt)
        x = rk4_step(P, x, fe[0], fe[1], fe[2], fe[3], dt)
    return np.array(x)


def test_guide_sequences_track_and_brake_on_the_rollout_model():
    P, N, dt = VEH.as_array(), 30, 0.1
    ref = np.zeros((N + 1, 13))
    ref[:, 2], ref[:, 3] = 3.0, 1.0
    acc, yaw = np.zeros((N + 1, 3)), np.zeros(N + 1)
    x0 = _level(p=(0.5, -0.4, 2.6), v=(6.0, 0.0, 0.0))
    out = np.zeros((2, N, 4))
    guide_sequences(P, x0, np.array([GUIDE_SE3, GUIDE_BRAKE]), ref, acc, yaw, ref, acc, LO, HI, dt, out)
    assert np.all(out >= LO - 1e-12) and np.all(out <= HI + 1e-12)
    track = _fly(P, x0, out[0], dt)
    brake = _fly(P, x0, out[1], dt)
    # the tracking guide ends at the hover reference; the braking one at rest (somewhere ahead)
    assert np.linalg.norm(track[0:3] - ref[-1, 0:3]) < 0.05 and np.linalg.norm(track[7:10]) < 0.05
    assert np.linalg.norm(brake[7:10]) < 0.1 and brake[0] > x0[0] + 0.5
    assert abs(brake[2] - x0[2]) < 0.05  # and holds the height it started at


def test_mixture_shift_is_zero_for_one_component_and_matches_the_formula():
    rng = np.random.default_rng(0)
    maha = rng.uniform(0, 200, size=(50, 1))
    out = np.empty(50)
    mixture_shift(maha, np.array([1.0]), out)
    np.testing.assert_allclose(out, 0.0, atol=1e-12)
    maha = rng.uniform(0, 200, size=(50, 3))
    alpha = np.array([0.7, 0.2, 0.1])
    mixture_shift(maha, alpha, out)
    direct = 0.5 * maha[:, 0] + np.log(np.exp(-0.5 * maha) @ alpha)
    np.testing.assert_allclose(out, direct, rtol=1e-10, atol=1e-10)


def test_importance_weights_of_the_mixture_average_to_one():
    """E_q[p/q] = 1: samples from the mixture q = Σ α_c N(μ_c, I), weighted by exp(−shift) = p/q,
    estimate the mass of p = N(μ_0, I) — the identity the correction rests on."""
    rng = np.random.default_rng(1)
    d, n = 6, 400_000
    mus = np.array([np.zeros(d), np.full(d, 0.8), np.r_[1.5, np.zeros(d - 1)]])
    alpha = np.array([0.6, 0.25, 0.15])
    comp = rng.choice(3, size=n, p=alpha)
    u = mus[comp] + rng.standard_normal((n, d))
    maha = ((u[:, None, :] - mus[None, :, :]) ** 2).sum(axis=2)
    shift = np.empty(n)
    mixture_shift(maha, alpha, shift)
    w = np.exp(-shift)
    assert w.mean() == pytest.approx(1.0, abs=0.01)
    # and the weighted mean of u is p's mean (0), though most samples came from elsewhere
    np.testing.assert_allclose((w[:, None] * u).mean(axis=0), 0.0, atol=0.02)


def test_softmin_weights_without_shift_is_eq4():
    rng = np.random.default_rng(2)
    costs = rng.uniform(0, 500, 200)
    w = np.empty(200)
    ess = softmin_weights(costs, np.zeros(200), 50.0, w)
    e = np.exp(-(costs - costs.min()) / 50.0)
    np.testing.assert_allclose(w, e / e.sum(), rtol=1e-12)
    assert ess == pytest.approx(1.0 / np.sum(w * w))
    costs[7] = np.nan
    softmin_weights(costs, np.zeros(200), 50.0, w)
    assert w[7] == 0.0 and math.isclose(w.sum(), 1.0)


@pytest.mark.parametrize("target", [5.0, 40.0, 160.0])
def test_adaptive_temperature_reaches_the_target_ess(target):
    rng = np.random.default_rng(3)
    costs = rng.gamma(2.0, 300.0, 1024)
    costs[:500] += 1e6  # half the rollouts collide
    w = np.empty(1024)
    for lam0 in (1.0, 100.0, 1e4):
        lam, ess = adapt_temperature(costs, np.zeros(1024), lam0, target, 0.01, 1e6, w)
        assert 0.8 * target <= ess <= 1.25 * target
        assert ess == pytest.approx(1.0 / np.sum(w * w))  # the weights left are those of λ returned
        assert 0.01 <= lam <= 1e6


def test_adaptive_temperature_stops_at_its_bounds():
    costs = np.arange(100.0) * 1000.0
    w = np.empty(100)
    lam, ess = adapt_temperature(costs, np.zeros(100), 1.0, 90.0, 0.5, 2.0, w)
    assert lam == 2.0 and ess < 2.0  # the target needs a λ far above the bound: held at it


@pytest.mark.parametrize("dmin", [0.0, 1.5, 1e3])
def test_the_tracking_cost_follows_only_the_detours_far_off_the_reference(dmin):
    """track_deviation: inside a global-guide detour that leaves the reference by more than
    dmin (the largest distance, sampled densely here, independently of the controller's 64
    samples) the tracked reference is the detour; inside any other, the reference itself."""
    from quadmppi.experiments.obstacles import obstacle_config

    scene = qm.scenes.get("slanted_circle_pillars")
    base = qm.trajectories.get(scene.trajectory)
    ctrl = qm.MPPIController(VEH, obstacle_config().replace(K=256, track_deviation=dmin), scene=scene)
    try:
        ctrl.prepare(base, 0.0)
        svc = ctrl.guide_service
        for t in np.arange(0.0, 1.2 * base.period, 0.25):
            repaired = svc.advance(float(t))
        tracked = ctrl._dead_ends(base, repaired)
        assert len(repaired.detours) >= 2
        kinds = set()
        for d, _, _ in repaired.detours:
            tt = np.linspace(d.ts, d.te, 2001)
            off = np.linalg.norm(d.curve(tt) - base.sample(tt).p, axis=1).max()
            inner = tt[200:-200]  # away from the joins, where detour and reference agree anyway
            got = tracked.sample(inner).p
            if off > dmin + 0.01:
                np.testing.assert_allclose(got, repaired.sample(inner).p, atol=1e-9)
                kinds.add("kept")
            elif off < dmin - 0.01:
                np.testing.assert_allclose(got, base.sample(inner).p, atol=1e-9)
                kinds.add("dropped")
        # slanted_circle_pillars has one detour round its dead end (≈ 1.8 m off) and one ≈ 1 m off
        assert kinds == ({"kept"} if dmin == 0.0 else {"kept", "dropped"} if dmin == 1.5 else {"dropped"})
    finally:
        ctrl.close()
