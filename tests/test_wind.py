"""Dryden turbulence and 1−cos gusts (quadmppi.sim.wind), checked against MIL-F-8785C.

The statistical tests use fixed seeds, so they are deterministic; their tolerances are 5
standard errors from the asymptotic (Bartlett) variances of the sample variance and sample
autocorrelation of a Gaussian process of the model's autocorrelation ρ over a record of
length T (in distance): var(ŝ²)/σ⁴ ≈ (2/T) ∫ρ², var(ρ̂(h)) ≈ (1/T) ∫[ρ(s+h)² + ρ(s−h)ρ(s+h)
+ 2ρ(h)²ρ(s)² − 4ρ(h)ρ(s)ρ(s+h)] ds.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadmppi.sim.wind import (
    FOOT,
    INTENSITIES,
    KNOT,
    Dryden,
    Gust,
    dryden_scales,
    gust_velocity,
    initial_turbulence_state,
    pack_gusts,
    turbulence_key,
    turbulence_series,
    turbulence_step,
    wind_axes,
)

H20 = 20.0 * FOOT  # 6.096 m
MODERATE = Dryden()  # W20 = 30 kt


def f_long(xi, L):
    """Dryden longitudinal autocorrelation e^{−ξ/L}."""
    return np.exp(-np.abs(xi) / L)


def g_trans(xi, L):
    """Dryden transverse autocorrelation e^{−ξ/L}(1 − ξ/(2L))."""
    a = np.abs(xi) / L
    return np.exp(-a) * (1.0 - 0.5 * a)


def _grid(L, step):
    return np.arange(-40.0 * L, 40.0 * L + 0.5 * step, step)


def var_of_variance(rho, L, T):
    """Asymptotic variance of ŝ²/σ² from a record of length T: (2/T) ∫ρ(s)² ds."""
    s = _grid(L, L / 200.0)
    return 2.0 / T * np.trapezoid(rho(s) ** 2, s)


def acf_cov(rho, h, k, L, T, step=None):
    """Bartlett's asymptotic covariance of the sample autocorrelations at lags h, k (arrays)."""
    s = _grid(L, step if step is not None else L / 200.0)
    h = np.asarray(h, dtype=float)[..., None]
    k = np.asarray(k, dtype=float)[..., None]
    rs, rh, rk = rho(s), rho(h), rho(k)
    w = (rho(s + h) * rho(s + k) + rho(s - h) * rho(s + k) + 2.0 * rh * rk * rs * rs
         - 2.0 * rh * rs * rho(s + k) - 2.0 * rk * rs * rho(s + h))
    return np.trapezoid(w, s, axis=-1) / T


def sample_acf(y, lags):
    y0 = float(np.dot(y, y))
    return np.array([np.dot(y[:-m], y[m:]) / y0 if m else 1.0 for m in lags])


# A long series at fixed airspeed and height: ds = 0.5 m per step, 4·10⁶ steps = 2000 km of air.
N_LONG = 4_000_000
DT = 0.01
V_LONG = 50.0
DS = V_LONG * DT


@pytest.fixture(scope="module")
def long_series():
    return MODERATE.series(N_LONG, DT, V_LONG, H20, seed=11)


# ------------------------------------------------------------------------ scales


def test_intensities_are_15_30_45_knots():
    assert KNOT == pytest.approx(0.514444, rel=1e-6)
    assert INTENSITIES["light"] == pytest.approx(7.71667, rel=1e-5)
    assert INTENSITIES["moderate"] == pytest.approx(15.4333, rel=1e-5)
    assert INTENSITIES["severe"] == pytest.approx(23.1500, rel=1e-5)
    assert Dryden("severe").wind_at_6m == INTENSITIES["severe"]
    assert Dryden("severe", w20=3.0).wind_at_6m == 3.0


def test_scales_match_mil_f_8785c_at_20_ft():
    # Hand computation, h = 20 ft, W20 = 30 kt = 15.4333 m/s: 0.177 + 0.000823·20 = 0.19346,
    # σ_w = 1.54333 m/s, σ_u = σ_w / 0.19346^0.4 = 2.97730 m/s,
    # L_u = 20 / 0.19346^1.2 = 143.589 ft = 43.7659 m, L_w = 20 ft = 6.096 m.
    su, sv, sw, lu, lv, lw = MODERATE.scales(H20)
    assert sw == pytest.approx(1.54333, rel=1e-5)
    assert su == pytest.approx(2.97730, rel=1e-5) and sv == su
    assert lu == pytest.approx(43.7659, rel=1e-5) and lv == lu
    assert lw == pytest.approx(6.096, rel=1e-9)


def test_scales_clamp_to_10_and_1000_ft():
    w20 = 10.0
    assert dryden_scales(w20, 0.0) == dryden_scales(w20, 10.0 * FOOT)
    assert dryden_scales(w20, 1.0) == dryden_scales(w20, 10.0 * FOOT)
    top = dryden_scales(w20, 1000.0 * FOOT)
    assert dryden_scales(w20, 2000.0) == top
    # at 1000 ft, 0.177 + 0.823 = 1: all scales 1000 ft, all intensities 0.1 W20
    np.testing.assert_allclose(top, (1.0, 1.0, 1.0, 304.8, 304.8, 304.8), rtol=1e-12)
    assert dryden_scales(w20, 10.0 * FOOT)[5] == pytest.approx(3.048, rel=1e-12)


def test_fixed_altitude_overrides_height():
    d = Dryden(altitude=50.0)
    assert d.scales() == d.scales(3.0) == dryden_scales(d.wind_at_6m, 50.0)
    np.testing.assert_array_equal(d.series(100, DT, 5.0, h=3.0, seed=2), d.series(100, DT, 5.0, seed=2))
    with pytest.raises(ValueError, match=r"^h = None"):
        Dryden().scales()


# ------------------------------------------------------------------------ statistics


def test_variance_matches_sigma_squared(long_series):
    s = MODERATE.scales(H20)
    T = N_LONG * DS
    for axis, rho in ((0, f_long), (1, g_trans), (2, g_trans)):
        L = s[3 + axis]
        ratio = np.mean(long_series[:, axis] ** 2) / s[axis] ** 2
        se = math.sqrt(var_of_variance(lambda x: rho(x, L), L, T))
        assert abs(ratio - 1.0) < 5.0 * se, (axis, ratio, se)
        assert 5.0 * se < 0.05  # the test resolves a 2.5 % error in σ
    assert abs(np.mean(long_series[:, 2])) < 0.02 * s[2]


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_autocorrelation_matches_dryden(long_series, axis):
    s = MODERATE.scales(H20)
    L = s[3 + axis]
    rho = f_long if axis == 0 else g_trans
    rel = (0.25, 0.5, 1.0, 2.0) if axis == 0 else (0.25, 0.5, 1.0, 2.0, 3.0)
    lags = np.array([max(1, round(r * L / DS)) for r in rel])
    xi = lags * DS
    est = sample_acf(long_series[:, axis], lags)
    se = np.sqrt(acf_cov(lambda x: rho(x, L), xi, xi, L, N_LONG * DS))
    np.testing.assert_array_less(np.abs(est - rho(xi, L)), 5.0 * se)
    if axis > 0:  # the transverse form, not an exponential: negative beyond 2 L
        assert est[-1] < -0.01 and -np.exp(-3.0) / 2 == pytest.approx(g_trans(3.0 * L, L))
        assert np.all(np.abs(est[2:] - f_long(xi[2:], L)) > 5.0 * se[2:])


def test_integral_scale_of_u_is_L_u(long_series):
    s = MODERATE.scales(H20)
    L = s[3]
    X = 5.0 * L
    m = int(round(X / DS))
    y = long_series[:, 0]
    n = 1 << int(math.ceil(math.log2(2 * y.size)))
    F = np.fft.rfft(y, n)
    acf = np.fft.irfft(F * np.conj(F), n)[: m + 1]
    acf /= acf[0]
    est = np.trapezoid(acf, dx=DS)
    expected = L * (1.0 - math.exp(-m * DS / L))  # ∫₀^X e^{−ξ/L} dξ
    # variance of the trapezoid sum of ρ̂ over a coarse lag grid (Bartlett covariances)
    step = L / 10.0
    grid = np.arange(0.0, m * DS + 0.5 * step, step)
    w = np.full(grid.size, step)
    w[[0, -1]] *= 0.5
    C = acf_cov(lambda x: f_long(x, L), grid[:, None], grid[None, :], L, N_LONG * DS, step=L / 20.0)
    se = math.sqrt(w @ C @ w)
    assert abs(est - expected) < 5.0 * se, (est, expected, se)
    assert 5.0 * se < 0.1 * L


def test_initial_state_is_stationary():
    """Over many keys, the initial state has the stationary covariances and the output σ² at once."""
    n_keys, n_steps = 20000, 21
    d = Dryden(w20=10.0)
    s = d.scales(H20)
    Z = np.empty((n_keys, 5))
    Y = np.empty((n_keys, n_steps, 3))
    va, hh = np.full(n_steps, 10.0), np.full(n_steps, H20)
    for j in range(n_keys):
        key = turbulence_key(1000 + j)
        z = initial_turbulence_state(key)
        Z[j] = z
        turbulence_series(z, key, 0, d.wind_at_6m, va, hh, DT, Y[j])
    C = Z.T @ Z / n_keys
    expect = np.array([[1, 0, 0, 0, 0], [0, 1, .5, 0, 0], [0, .5, .5, 0, 0],
                       [0, 0, 0, 1, .5], [0, 0, 0, .5, .5]])
    np.testing.assert_allclose(C, expect, atol=5.0 * math.sqrt(2.0 / n_keys))
    tol = 5.0 * math.sqrt(2.0 / n_keys)  # independent keys: var(ŝ²)/σ⁴ = 2/n
    for k in (0, n_steps - 1):
        np.testing.assert_allclose(np.mean(Y[:, k] ** 2, axis=0) / np.array(s[:3]) ** 2, 1.0, atol=tol)


def test_changing_airspeed_keeps_the_spatial_statistics():
    """Airspeed switching between 5 and 20 m/s in random blocks: over a fixed distance D the
    correlation is f(D) (u) or g(D) (w), and the variance σ², whether the vehicle is slow or
    fast there. (A filter run in time instead of distance fails this by tens of σ.)"""
    rng = np.random.default_rng(5)
    n = 4_000_000
    blocks = rng.integers(50, 2000, size=n // 50)
    fast = (np.repeat(np.arange(blocks.size) % 2, blocks)[:n]).astype(bool)
    assert fast.size == n and 0.4 < fast.mean() < 0.6
    va = np.where(fast, 20.0, 5.0)
    d = Dryden()
    y = d.series(n, DT, va, H20, seed=3)
    s = d.scales(H20)
    unit = 5.0 * DT  # 0.05 m, the slow step; the fast one is 4 units
    units = np.where(fast, 4, 1)
    pos = np.cumsum(units)  # distance flown up to output k, in units
    for axis, rho in ((0, f_long), (2, g_trans)):
        L = s[3 + axis]
        for sel in (fast, ~fast):
            T = float(np.sum(units[sel])) * unit
            var = np.mean(y[sel, axis] ** 2) / s[axis] ** 2
            assert abs(var - 1.0) < 5.0 * math.sqrt(var_of_variance(lambda x: rho(x, L), L, T)), (axis, var)
        for D_over_L in (0.5, 1.0):
            m = 4 * int(round(D_over_L * L / (4 * unit)))  # on the grids of both step sizes
            D = m * unit
            j = np.searchsorted(pos, pos + m)
            ok = j < n
            ok[ok] &= pos[j[ok]] == pos[ok] + m
            for sel in (fast, ~fast):
                a = np.flatnonzero(ok & sel)  # pairs (a, b) exactly D apart, starting slow / fast
                b = j[a]
                ya, yb = y[a, axis], y[b, axis]
                r = np.dot(ya, yb) / math.sqrt(np.dot(ya, ya) * np.dot(yb, yb))
                T = float(np.sum(units[a])) * unit  # distance the start points cover
                se = math.sqrt(acf_cov(lambda x: rho(x, L), D, D, L, T))
                assert abs(r - rho(D, L)) < 5.0 * se, (axis, D_over_L, bool(fast[a[0]]), r, rho(D, L), se)


# ------------------------------------------------------------------------ determinism


def _loop(z, key, k0, n, w20, va, h, dt):
    return np.array([turbulence_step(z, key, k0 + i, w20, va, h, dt) for i in range(n)])


def test_series_independent_of_chunking():
    key = turbulence_key(7)
    w20 = INTENSITIES["moderate"]
    z = initial_turbulence_state(key)
    whole = _loop(z, key, 0, 1000, w20, 8.0, 3.0, 0.001)
    z = initial_turbulence_state(key)
    parts = np.vstack([_loop(z, key, 0, 300, w20, 8.0, 3.0, 0.001), _loop(z, key, 300, 700, w20, 8.0, 3.0, 0.001)])
    np.testing.assert_array_equal(whole, parts)
    # the same numbers from inside a compiled loop, in two calls
    z = initial_turbulence_state(key)
    out = np.empty((1000, 3))
    va, hh = np.full(1000, 8.0), np.full(1000, 3.0)
    turbulence_series(z, key, 0, w20, va[:300], hh[:300], 0.001, out[:300])
    turbulence_series(z, key, 300, w20, va[300:], hh[300:], 0.001, out[300:])
    np.testing.assert_array_equal(whole, out)
    np.testing.assert_array_equal(whole, Dryden().series(1000, 0.001, 8.0, 3.0, seed=7))


def test_reproducible_by_seed():
    d = Dryden("light")
    a = d.series(2000, 0.001, 3.0, 2.0, seed=4)
    np.testing.assert_array_equal(a, d.series(2000, 0.001, 3.0, 2.0, seed=4))
    b = d.series(2000, 0.001, 3.0, 2.0, seed=5)
    assert np.all(np.abs(a - b).max(axis=0) > 0.1 * np.array(d.scales(2.0)[:3]))
    assert turbulence_key(4) != turbulence_key(5)
    assert isinstance(turbulence_key(4), np.uint64)
    assert turbulence_key(-1) == turbulence_key(2**64 - 1)


def test_min_airspeed_floor():
    d = Dryden(min_airspeed=2.0)
    np.testing.assert_array_equal(d.series(500, 0.001, 0.0, 5.0, seed=1), d.series(500, 0.001, 2.0, 5.0, seed=1))
    assert not np.array_equal(d.series(500, 0.001, 3.0, 5.0, seed=1), d.series(500, 0.001, 2.0, 5.0, seed=1))


def test_series_depends_on_distance_only():
    """ds = airspeed·dt: halving dt and doubling the airspeed gives the same series."""
    d = Dryden()
    np.testing.assert_allclose(d.series(3000, 0.002, 4.0, 5.0, seed=9), d.series(3000, 0.001, 8.0, 5.0, seed=9),
                               rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------------ axes


def test_wind_axes():
    R = wind_axes((3.0, 4.0, 2.0))
    np.testing.assert_allclose(R[:, 0], (0.6, 0.8, 0.0))
    np.testing.assert_allclose(R[:, 1], (-0.8, 0.6, 0.0))  # z × u
    np.testing.assert_allclose(R[:, 2], (0.0, 0.0, 1.0))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(R[:, 0], R[:, 1]), R[:, 2], atol=1e-15)
    np.testing.assert_array_equal(wind_axes((0.05, -0.05, 3.0)), np.eye(3))
    np.testing.assert_allclose(wind_axes((0.0, -2.0, 0.0))[:, 0], (0.0, -1.0, 0.0))


# ------------------------------------------------------------------------ gusts


def test_gust_shape():
    A = np.array([2.0, -1.0, 0.5])
    G = pack_gusts([Gust(start=1.0, length=0.4, amplitude=tuple(A), hold=0.3)])
    assert G.shape == (1, 6)
    np.testing.assert_array_equal(G[0], [1.0, 0.4, 0.3, 2.0, -1.0, 0.5])
    v = lambda t: np.array(gust_velocity(G, t))  # noqa: E731
    for t in (0.0, 0.999, 1.0, 2.1, 2.5, 10.0):
        np.testing.assert_array_equal(v(t), 0.0)
    np.testing.assert_allclose(v(1.2), A / 2, rtol=1e-12)  # start + length/2
    np.testing.assert_allclose(v(1.1), A * (1 - math.cos(math.pi * 0.25)) / 2, rtol=1e-12)
    for t in np.linspace(1.4, 1.7, 13):  # hold
        np.testing.assert_allclose(v(t), A, rtol=1e-12)
    for tau in (0.05, 0.1, 0.2, 0.33):  # mirror-image fall
        np.testing.assert_allclose(v(2.1 - tau), v(1.0 + tau), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v(1.9), A / 2, rtol=1e-12)
    assert Gust(0.0, 0.4, (1, 0, 0), 0.3).duration == pytest.approx(1.1)


def test_gusts_sum():
    g1 = Gust(0.0, 1.0, (1.0, 0.0, 0.0))
    g2 = Gust(0.5, 0.5, (0.0, 2.0, -1.0), hold=1.0)
    G = pack_gusts([g1, g2])
    for t in np.linspace(-0.5, 3.5, 41):
        a = np.array(gust_velocity(pack_gusts([g1]), t))
        b = np.array(gust_velocity(pack_gusts([g2]), t))
        np.testing.assert_allclose(gust_velocity(G, t), a + b, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gust_velocity(G, 1.0), (1.0, 2.0, -1.0), atol=1e-12)  # g1 peak, g2 hold
    E = pack_gusts([])
    assert E.shape == (0, 6) and E.dtype == np.float64
    assert gust_velocity(E, 1.0) == (0.0, 0.0, 0.0)


# ------------------------------------------------------------------------ validation


@pytest.mark.parametrize("kwargs, message", [
    ({"intensity": "medium"}, r"^intensity = 'medium': expected one of light, moderate, severe$"),
    ({"intensity": 3}, r"^intensity = 3: expected one of"),
    ({"w20": -1.0}, r"^w20 = -1\.0: must be a finite number >= 0"),
    ({"w20": "5"}, r"^w20 = '5'"),
    ({"altitude": float("nan")}, r"^altitude = nan"),
    ({"min_airspeed": 0.0}, r"^min_airspeed = 0\.0: must be a finite number > 0"),
    ({"min_airspeed": True}, r"^min_airspeed = True"),
])
def test_dryden_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Dryden(**kwargs)


@pytest.mark.parametrize("kwargs, message", [
    ({"start": -0.1}, r"^start = -0\.1: must be a finite number >= 0"),
    ({"length": 0.0}, r"^length = 0\.0: must be a finite number > 0"),
    ({"length": float("inf")}, r"^length = inf"),
    ({"hold": -1.0}, r"^hold = -1\.0: must be a finite number >= 0"),
    ({"amplitude": (1.0, 2.0)}, r"^amplitude = \(1\.0, 2\.0\): must be 3 numbers"),
    ({"amplitude": (1.0, float("nan"), 0.0)}, r"^amplitude\[1\] = nan: must be a finite number"),
    ({"amplitude": 3.0}, r"^amplitude = 3\.0: must be 3 numbers"),
])
def test_gust_validation(kwargs, message):
    base = {"start": 1.0, "length": 0.5, "amplitude": (1.0, 0.0, 0.0)}
    with pytest.raises(ValueError, match=message):
        Gust(**{**base, **kwargs})


def test_other_validation():
    with pytest.raises(ValueError, match=r"^gusts\[1\] = 3: must be a Gust"):
        pack_gusts([Gust(0.0, 1.0, (0, 0, 0)), 3])
    with pytest.raises(ValueError, match=r"^seed = 1\.5: must be an integer"):
        turbulence_key(1.5)
    with pytest.raises(ValueError, match=r"^mean_wind = \(1, 2\): must be 3 numbers"):
        wind_axes((1, 2))
    with pytest.raises(ValueError, match=r"^dt = 0: must be a finite number > 0"):
        Dryden().series(10, 0, 5.0, 2.0)
    with pytest.raises(ValueError, match=r"^n = -1"):
        Dryden().series(-1, 0.001, 5.0, 2.0)
    with pytest.raises(ValueError, match=r"^airspeed: expected a number or an array of shape \(10,\)"):
        Dryden().series(10, 0.001, np.ones(3), 2.0)
