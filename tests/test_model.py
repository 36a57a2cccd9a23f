"""The rollout model (eqs. 6, 8–15) against the paper's equations and physics."""
import json
from pathlib import Path

import numpy as np
import pytest

from quadmppi.model.dynamics import derivative, feasible_input, rk4_step
from quadmppi.vehicle import VehicleParams

VEH = VehicleParams.paper_sim()
P = VEH.as_array()


def _vectors():
    shared = Path(__file__).resolve().parents[2] / "shared" / "testdata" / "rollout_model_vectors.json"
    path = shared if shared.exists() else Path(__file__).with_name("data") / "rollout_model_vectors.json"
    return json.loads(path.read_text())


VECTORS = _vectors()


def test_allocation_inverse_is_identity():
    for veh in (VehicleParams.paper_sim(), VehicleParams.paper_real(), VEH.replace(arm_length=0.3, c_tf=0.02)):
        np.testing.assert_allclose(veh.allocation @ veh.allocation_inv, np.eye(4), atol=1e-12)


def test_allocation_matches_reference_vectors():
    np.testing.assert_allclose(VEH.allocation, np.array(VECTORS["allocation_matrix"]), rtol=1e-12)


@pytest.mark.parametrize("case", range(len(VECTORS["cases"])))
def test_reference_vectors(case):
    c = VECTORS["cases"][case]
    x, u, dt = np.array(c["x"]), c["u"], c["dt"]
    fe = feasible_input(P, x[10], x[11], x[12], u[0], u[1], u[2], u[3], dt)
    np.testing.assert_allclose(fe[7:], c["rotor_thrusts"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fe[0], c["thrust"], rtol=1e-9)
    np.testing.assert_allclose(fe[1:4], c["torque"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fe[4:7], c["body_rates_sent"], rtol=1e-9, atol=1e-9)
    xn = np.array(rk4_step(P, tuple(x), fe[0], fe[1], fe[2], fe[3], dt))
    np.testing.assert_allclose(xn, c["x_next"], rtol=1e-9, atol=1e-9)


def test_feasible_input_is_identity_inside_limits():
    rng = np.random.default_rng(1)
    for _ in range(200):
        w = rng.normal(0, 1.0, 3)
        wd = w + rng.normal(0, 0.2, 3)
        f = rng.uniform(8, 30)
        fe = feasible_input(P, *w, f, *wd, 0.1)
        t = np.array(fe[7:])
        if np.all((t > VEH.t_min) & (t < VEH.t_max)):
            assert fe[0] == pytest.approx(f, rel=1e-12)
            np.testing.assert_allclose(fe[4:7], wd, atol=1e-10)


def test_feasible_input_keeps_rotors_in_limits():
    rng = np.random.default_rng(2)
    clipped = 0
    for _ in range(500):
        w = rng.normal(0, 4.0, 3)
        wd = rng.normal(0, 10.0, 3)
        f = rng.uniform(-10, 100)
        fe = feasible_input(P, *w, f, *wd, rng.choice([0.01, 0.1]))
        t = np.array(fe[7:])
        assert np.all(t >= VEH.t_min) and np.all(t <= VEH.t_max)
        # Eq. 13: the feasible thrust and torque are exactly Γ T_clip.
        np.testing.assert_allclose(fe[:4], VEH.allocation @ t, atol=1e-9)
        assert VEH.thrust_min - 1e-9 <= fe[0] <= VEH.thrust_max + 1e-9
        clipped += np.any(np.isclose(t, VEH.t_min) | np.isclose(t, VEH.t_max))
    assert clipped > 100  # the random inputs did exercise the clipping


def test_hover_is_equilibrium_of_model():
    x = (1.0, -2.0, 3.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    fe = feasible_input(P, 0.0, 0.0, 0.0, VEH.hover_thrust, 0.0, 0.0, 0.0, 0.1)
    assert fe[0] == pytest.approx(VEH.hover_thrust)
    np.testing.assert_allclose(derivative(P, x, fe[0], fe[1], fe[2], fe[3]), 0.0, atol=1e-12)
    y = x
    for _ in range(100):
        y = rk4_step(P, y, fe[0], fe[1], fe[2], fe[3], 0.1)
    np.testing.assert_allclose(y, x, atol=1e-12)


def _euler_fine(x, f, tau, T, n):
    """Reference integration: explicit midpoint at a step 1000× finer, no renormalisation."""
    h = T / n
    y = np.array(x)
    for _ in range(n):
        k1 = np.array(derivative(P, tuple(y), f, *tau))
        k2 = np.array(derivative(P, tuple(y + 0.5 * h * k1), f, *tau))
        y = y + h * k2
    return y


def test_rk4_agrees_with_fine_integration():
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        x = np.concatenate([rng.normal(size=3), q, rng.normal(0, 3, 3), rng.normal(0, 2, 3)])
        f, tau = rng.uniform(5, 40), rng.normal(0, 0.05, 3)
        coarse = np.array(x)
        for _ in range(10):
            coarse = np.array(rk4_step(P, tuple(coarse), f, *tau, 0.01))
        fine = _euler_fine(x, f, tau, 0.1, 10000)
        np.testing.assert_allclose(coarse, fine, atol=2e-6)
        assert np.linalg.norm(coarse[3:7]) == pytest.approx(1.0, abs=1e-14)
