"""The rollout model (eqs. 6, 8–15) against the paper's equations and physics."""
import json
from pathlib import Path

import numpy as np
import pytest

from quadmppi.model.dynamics import derivative, feasible_input, rk4_step
from quadmppi.vehicle import VehicleParams

# The reference vectors are eq. 6 as printed: no drag, no external wrench, η = 1.
VEH = VehicleParams.paper_sim().replace(drag_linear=0.0)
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


# ------------------------------------------------------- drag and the disturbance slots


def _packed(veh=VEH, force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0), eta=1.0):
    from quadmppi.model.dynamics import P_ETA, P_FEXT, P_TEXT

    P = veh.as_array()
    P[P_FEXT:P_FEXT + 3] = force
    P[P_TEXT:P_TEXT + 3] = torque
    P[P_ETA] = eta
    return P


def _level(v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)):
    x = np.zeros(13)
    x[3] = 1.0
    x[7:10] = v
    x[10:13] = w
    return x


def test_default_disturbance_slots_leave_eq6_unchanged():
    """η = 1, no wrench: the packed vector's new slots change nothing of eq. 6."""
    rng = np.random.default_rng(5)
    veh = VEH.replace(drag_linear=0.3, drag_quadratic=0.02)
    for _ in range(20):
        x = _level(rng.normal(0, 3, 3), rng.normal(0, 1, 3))
        x[3:7] = rng.normal(size=4)
        x[3:7] /= np.linalg.norm(x[3:7])
        f, tau = rng.uniform(5, 40), rng.normal(0, 0.1, 3)
        d0 = np.array(derivative(VEH.as_array(), tuple(x), f, *tau))
        d1 = np.array(derivative(veh.as_array(), tuple(x), f, *tau))
        v = x[7:10]
        drag = (0.3 + 0.02 * np.linalg.norm(v)) * v / VEH.mass
        np.testing.assert_allclose(d1[7:10], d0[7:10] - drag, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.delete(d1, [7, 8, 9]), np.delete(d0, [7, 8, 9]), rtol=0, atol=0)


def test_drag_gives_the_terminal_velocity():
    """Thrust tilted to push with horizontal force F against k₁ v + k₂ v²: the model settles at
    the speed where drag balances it (vertical balance by the thrust's z component)."""
    k1, k2 = 0.3, 0.02
    veh = VEH.replace(drag_linear=k1, drag_quadratic=k2)
    P = veh.as_array()
    tilt = 0.2  # rad, about the body y axis: thrust leans towards +x
    x = _level()
    x[3], x[5] = np.cos(tilt / 2), np.sin(tilt / 2)
    f = veh.hover_thrust / np.cos(tilt)
    push = f * np.sin(tilt)
    v_term = (-k1 + np.sqrt(k1 * k1 + 4 * k2 * push)) / (2 * k2)
    xt = tuple(x)
    for _ in range(6000):  # 60 s at 10 ms
        xt = rk4_step(P, xt, f, 0.0, 0.0, 0.0, 0.01)
    assert xt[7] == pytest.approx(v_term, rel=1e-6)
    assert abs(xt[9]) < 1e-9


def test_external_force_torque_and_thrust_scale_enter_newton_euler():
    """v̇ = (η f R e_z + f_ext)/m − g e_z and ω̇ = J⁻¹(τ + τ_ext − ω × Jω), checked at a hover state."""
    f_ext, t_ext, eta = np.array([1.0, -2.0, 0.5]), np.array([0.02, -0.01, 0.005]), 0.8
    P = _packed(force=f_ext, torque=t_ext, eta=eta)
    x = _level()
    f, tau = 15.0, np.array([0.01, 0.02, -0.003])
    d = np.array(derivative(P, tuple(x), f, *tau))
    expected_a = (np.array([0.0, 0.0, eta * f]) + f_ext) / VEH.mass - np.array([0.0, 0.0, VEH.gravity])
    np.testing.assert_allclose(d[7:10], expected_a, rtol=1e-12)
    np.testing.assert_allclose(d[10:13], (tau + t_ext) / np.array(VEH.inertia), rtol=1e-12)
    # the hover thrust of a vehicle that produces η of its command: m g / η holds it
    P = _packed(eta=eta)
    d = derivative(P, tuple(x), VEH.hover_thrust / eta, 0.0, 0.0, 0.0)
    assert d[9] == pytest.approx(0.0, abs=1e-12)


def test_drag_coefficients_are_validated():
    with pytest.raises(ValueError, match="drag_linear"):
        VEH.replace(drag_linear=-0.1)
    with pytest.raises(ValueError, match="drag_quadratic"):
        VEH.replace(drag_quadratic=float("nan"))
