"""What a real flight adds to the plant (quadmppi.sim: faults, estimator errors), checked against physics."""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from quadmppi.sim import Plant, PlantParams, faults
from quadmppi.sim.battery import Battery
from quadmppi.sim.estimator import EstimateErrors, EstimatorParams
from quadmppi.sim.wind import Dryden, Gust
from quadmppi.vehicle import VehicleParams

VEH = VehicleParams.paper_sim()
MG = VEH.mass * VEH.gravity


def level(p=(0.0, 0.0, 5.0), v=(0.0, 0.0, 0.0)) -> np.ndarray:
    x = np.zeros(13)
    x[0:3] = p
    x[3] = 1.0
    x[7:10] = v
    return x


def hover(thrust=MG) -> np.ndarray:
    return np.array([thrust, 0.0, 0.0, 0.0])


# ------------------------------------------------------------------------ the plant's faults


def test_weak_rotors_need_thrust_over_efficiency():
    """Every rotor at η: m g/η holds the hover exactly; m g sinks at (η − 1) g."""
    eta = 0.85
    pl = Plant(PlantParams(rotor_efficiency=(eta,) * 4, drag_coefficient=0.0))
    x0 = level()
    pl.reset(x0, MG / eta)
    for _ in range(100):
        x = pl.step(hover(MG / eta), 0.01)
    assert np.max(np.abs(x - x0)) < 1e-9
    assert pl.thrust_efficiency == pytest.approx(eta, rel=1e-12)
    pl.reset(x0, MG)  # rotors at m g/4: they produce η of it from the first step
    x = pl.step(hover(MG), 0.01)
    assert x[9] / 0.01 == pytest.approx((eta - 1.0) * VEH.gravity, rel=1e-3)


def test_one_weak_rotor_rolls_and_pitches_as_the_allocation_says():
    """Rotor 1 (front right) at 0.7: the first plant step's angular acceleration is
    J⁻¹ Γ_τ ((η − 1) ⊙ T), a roll to the right (+x) and nose down (+y) in FLU."""
    eta = np.array([0.7, 1.0, 1.0, 1.0])
    params = PlantParams(rotor_efficiency=tuple(eta))
    pl = Plant(params)
    pl.reset(level(), MG)
    x = pl.step(hover(), 0.001)
    T = np.full(4, MG / 4)
    tau = (VEH.allocation @ ((eta - 1.0) * T))[1:]
    alpha = tau / np.array(VEH.inertia)
    np.testing.assert_allclose(x[10:13] / params.dt, alpha, rtol=0.05)
    assert alpha[0] > 0 and alpha[1] > 0


def test_external_force_and_torque():
    f = np.array([1.0, -2.0, 0.5])
    pl = Plant(PlantParams(external_force=tuple(f), drag_coefficient=0.0))
    pl.reset(level(), MG)
    x = pl.step(hover(), 0.1)
    np.testing.assert_allclose(x[7:10], f / VEH.mass * 0.1, rtol=1e-9)
    np.testing.assert_allclose(pl.aero_force, f, rtol=1e-12)
    tq = np.array([0.01, -0.02, 0.003])
    params = PlantParams(external_torque=tuple(tq))
    pl = Plant(params)
    pl.reset(level(), MG)
    x = pl.step(hover(), 0.001)  # before the rate loop reacts: ω ≈ J⁻¹ τ dt
    np.testing.assert_allclose(x[10:13] / params.dt, tq / np.array(VEH.inertia), rtol=0.05)


def test_quadratic_drag_on_the_air_relative_velocity():
    """A level vehicle in wind w: v̇ = (k₁ + k₂‖w − v‖)(w − v)/m at first, and v → w."""
    k1, k2, w = 0.3, 0.02, np.array([5.0, -2.0, 0.0])
    pl = Plant(PlantParams(drag_coefficient=k1, drag_quadratic=k2, wind=tuple(w)))
    pl.reset(level(), MG)
    x = pl.step(hover(), 0.001)
    a0 = (k1 + k2 * np.linalg.norm(w)) * w / VEH.mass
    np.testing.assert_allclose(x[7:9] / 0.001, a0[0:2], rtol=1e-3)
    for _ in range(3000):  # 30 s: the time constant m/k₁ is 4 s
        x = pl.step(hover(), 0.01)
    np.testing.assert_allclose(x[7:10], w, atol=1e-2)


def test_plant_drag_defaults_to_the_vehicle():
    assert PlantParams().linear_drag == VEH.drag_linear
    veh = VEH.replace(drag_linear=0.2, drag_quadratic=0.01)
    assert PlantParams(vehicle=veh).linear_drag == 0.2 and PlantParams(vehicle=veh).quadratic_drag == 0.01
    assert PlantParams(vehicle=veh, drag_coefficient=0.5).linear_drag == 0.5


def test_turbulence_is_the_same_whatever_the_steps_per_call():
    params = PlantParams(wind=(5.0, 0.0, 0.0), drag_coefficient=0.3, turbulence=Dryden("severe"),
                         gusts=(Gust(0.05, 0.02, (0.0, 3.0, 0.0)),))
    runs = []
    for duration in (0.01, 0.005):
        pl = Plant(params)
        pl.reset(level(), MG, seed=3)
        xs = [pl.step(hover(), duration) for _ in range(int(round(0.2 / duration)))]
        runs.append((xs[-1], pl.wind))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    other = Plant(params)
    other.reset(level(), MG, seed=4)
    for _ in range(20):
        x = other.step(hover(), 0.01)
    assert not np.allclose(x, runs[0][0])


def test_turbulence_in_the_plant_has_the_dryden_intensity():
    """Hovering in a 5 m/s mean wind: the wind's spread about the mean is σ_u along the wind,
    σ_v across it and σ_w vertically, within sampling error (L_u/V ≈ 5 s: 200 s of samples)."""
    dry = Dryden("moderate", altitude=5.0)
    pl = Plant(PlantParams(wind=(0.0, 5.0, 0.0), drag_coefficient=0.0, turbulence=dry))  # wind along +y
    pl.reset(level(), MG, seed=1)
    winds = []
    for _ in range(4000):
        pl.step(hover(), 0.05)
        winds.append(pl.wind)
    w = np.array(winds) - np.array([0.0, 5.0, 0.0])
    su, sv, sw, Lu, Lv, Lw = dry.scales()
    V = 5.0
    for series, sigma, L in ((w[:, 1], su, Lu), (-w[:, 0], sv, Lv), (w[:, 2], sw, Lw)):  # u along +y, v = z × u = −x
        n_eff = len(series) * 0.05 * V / (2.0 * L)
        assert np.std(series) == pytest.approx(sigma, rel=5.0 / math.sqrt(2.0 * n_eff))


def test_battery_voltage_scales_the_thrust():
    """At 40 % charge a hover command sinks the vehicle at ((V/V_full)² − 1) g."""
    b = Battery(state_of_charge=0.4)
    pl = Plant(PlantParams(battery=b, drag_coefficient=0.0, motor_time_constant=0.0))
    pl.reset(level(), MG)
    x1 = pl.step(hover(), 0.01)  # (its first step still has the rotors as reset: at m g/4)
    x2 = pl.step(hover(), 0.01)
    state = pl.battery_state
    vfac = (state["voltage"] / b.full_voltage) ** 2
    assert 0.7 < vfac < 0.9
    assert (x2[9] - x1[9]) / 0.01 == pytest.approx((vfac - 1.0) * VEH.gravity, rel=0.01)
    assert pl.thrust_efficiency == pytest.approx(vfac, rel=1e-3)
    assert 5.0 < state["current"] < 20.0 and state["state_of_charge"] < 0.4


def test_battery_compensation_restores_most_of_the_thrust():
    b = Battery(state_of_charge=0.4, compensation=True, compensation_time_constant=0.0)
    pl = Plant(PlantParams(battery=b, drag_coefficient=0.0))
    pl.reset(level(), MG)
    for _ in range(10):
        pl.step(hover(), 0.01)
    assert pl.thrust_efficiency == pytest.approx(1.0, abs=0.01)


# ------------------------------------------------------------------------ the estimate


def test_estimate_latency_returns_the_state_of_then():
    params = PlantParams(estimator=EstimatorParams(latency=0.03), external_force=(1.0, 0.0, 0.0))
    pl = Plant(params)
    x0 = level()
    pl.reset(x0, MG)
    states = [pl.state]
    assert np.array_equal(pl.measure(), x0)
    for _ in range(10):
        states.append(pl.step(hover(), 0.01))
        np.testing.assert_array_equal(pl.measure(), states[max(0, len(states) - 4)])


def test_gauss_markov_noise_and_bias_statistics():
    """Stationary σ and autocorrelation e^{−Δt/τ} of the coloured noise; the bias's σ over many runs."""
    p = EstimatorParams(position_std=0.02, position_tau=0.2, velocity_std=0.05, velocity_tau=0.05)
    e = EstimateErrors(p, seed=1)
    h = 0.01
    xs = np.array([e.sample(k * h)[0][0] for k in range(60000)])
    n_eff = len(xs) * h / (2.0 * p.position_tau)
    assert np.std(xs) == pytest.approx(0.02, rel=5.0 / math.sqrt(2.0 * n_eff))
    lag = int(round(p.position_tau / h))
    rho = np.corrcoef(xs[:-lag], xs[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1.0), abs=5.0 / math.sqrt(n_eff))
    pb = EstimatorParams(position_bias_std=0.01, bias_tau=60.0)
    biases = np.array([EstimateErrors(pb, seed=s).sample(0.0)[0] for s in range(400)]).ravel()
    assert np.std(biases) == pytest.approx(0.01, rel=0.1)  # starts stationary: 1200 draws
    one = EstimateErrors(pb, seed=7)
    b0 = one.sample(0.0)[0].copy()
    b1 = one.sample(1.0)[0]
    assert np.linalg.norm(b1 - b0) < 0.01  # drifts slowly: σ √(2 h/τ) ≈ 1.8 mm over 1 s


def test_estimator_errors_reach_the_controller_seeded():
    params = faults.get("estimator")
    a, b = Plant(params), Plant(params)
    a.reset(level(), MG, seed=2)
    b.reset(level(), MG, seed=2)
    ra, rb = np.random.default_rng(2), np.random.default_rng(2)
    ma, mb = a.measure(ra), b.measure(rb)
    np.testing.assert_array_equal(ma, mb)
    assert np.linalg.norm(ma[0:3] - a.state[0:3]) > 0


# ------------------------------------------------------------------------ presets and files


def test_every_preset_builds_and_round_trips_through_toml():
    assert faults.NAMES[0] == "none" and "all" in faults.NAMES
    for name in faults.NAMES:
        p = faults.get(name)
        assert isinstance(p, PlantParams) and faults.describe(name)
        assert faults.from_dict(tomllib.loads(faults.dumps(p))) == p
    assert faults.get("none") == PlantParams()


def test_preset_all_combines_what_the_issue_lists():
    p = faults.get("all")
    assert p.vehicle.mass == pytest.approx(1.2 * VEH.mass)
    assert p.rotor_efficiency == (0.85,) * 4 and p.command_delay == 0.02
    assert p.turbulence.intensity == "moderate" and p.wind == (5.0, 0.0, 0.0)
    assert p.estimator.latency > 0 and p.estimator.active


def test_fault_file_loads(tmp_path):
    path = tmp_path / "f.toml"
    path.write_text('description = "heavy"\nbase = "wind"\n[vehicle]\nmass_scale = 1.1\n'
                    '[plant]\ncommand_delay = 0.01\n[[gusts]]\nstart = 1.0\nlength = 0.5\namplitude = [1, 2, 3]\n')
    p = faults.load(path)
    assert p.vehicle.mass == pytest.approx(1.1 * VEH.mass) and p.wind == (5.0, 0.0, 0.0)
    assert p.command_delay == 0.01 and p.gusts[0].amplitude == (1.0, 2.0, 3.0)
    assert faults.resolve(str(path)) == ("f", p) and faults.describe(str(path)) == "heavy"


@pytest.mark.parametrize("text, message", [
    ("[plant]\nwind = [0, 0, nan]\n", r"plant\.wind\[2\] = nan"),
    ("[plant]\nrotor_efficiency = [1, 1, 1]\n", r"plant\.rotor_efficiency = \(1, 1, 1\): must be 4 numbers"),
    ("[plant]\nrotor_efficiency = [1, 1, 1, 0]\n", r"plant\.rotor_efficiency\[3\] = 0: must be a finite number > 0"),
    ("[plant]\ncommand_delay = -0.1\n", r"plant\.command_delay = -0\.1"),
    ("[plant]\ndrag_quadratic = -1\n", r"plant\.drag_quadratic = -1"),
    ("[plant]\nexternal_force = [1, 2]\n", r"plant\.external_force"),
    ("[plant]\nspeed = 3\n", r"plant\.speed: unknown field"),
    ("[plant]\nvehicle = 3\n", r"plant\.vehicle: unknown field"),
    ("[vehicle]\nmass = -1.0\n", r"vehicle\.mass = -1\.0"),
    ("[vehicle]\nmass_scale = 0\n", r"vehicle\.mass_scale = 0"),
    ("[turbulence]\nintensity = \"medium\"\n", r"turbulence\.intensity = 'medium': expected one of light"),
    ("[[gusts]]\nstart = 1.0\nlength = 0\namplitude = [1, 0, 0]\n", r"gusts\[0\]\.length = 0"),
    ("[battery]\nstate_of_charge = 1.5\n", r"battery\.state_of_charge = 1\.5"),
    ("[estimator]\nlatency = -0.01\n", r"estimator\.latency = -0\.01"),
    ("[estimator]\nposition_tau = 0\n", r"estimator\.position_tau = 0"),
    ("[wind]\nspeed = 3\n", r"wind: unknown table"),
    ("base = \"windy\"\n", r"base = 'windy'"),
    ("[plant\n", r"not valid TOML"),
])
def test_fault_file_errors_name_the_field(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        faults.load(path)


def test_unknown_preset_and_missing_file():
    with pytest.raises(ValueError, match="fault = 'windy': expected one of none, mass"):
        faults.get("windy")
    with pytest.raises(ValueError, match="no such fault file"):
        faults.resolve("nowhere.toml")


@pytest.mark.parametrize("field, value, message", [
    ("rotor_efficiency", (1.0, 1.0, 2.5, 1.0), r"rotor_efficiency\[2\] = 2\.5: must be a finite number > 0 and <= 2"),
    ("external_torque", (0.0, math.inf, 0.0), r"external_torque\[1\] = inf"),
    ("turbulence", "moderate", r"turbulence = 'moderate': must be None or a sim\.wind\.Dryden"),
    ("gusts", (3,), r"gusts = \(3,\): must be a sequence of sim\.wind\.Gust"),
    ("battery", 1, r"battery = 1: must be None or a sim\.battery\.Battery"),
    ("estimator", None, r"estimator = None: must be a sim\.estimator\.EstimatorParams"),
    ("command_delay", 2.0, r"command_delay = 2\.0: must be a finite number >= 0 and <= 1 s"),
    ("drag_coefficient", -0.1, r"drag_coefficient = -0\.1"),
])
def test_plant_fault_fields_reject_bad_values(field, value, message):
    with pytest.raises(ValueError, match=message):
        PlantParams(**{field: value})


@pytest.mark.parametrize("field, value", [
    ("position_std", -1.0), ("velocity_tau", 0.0), ("bias_tau", float("nan")), ("latency", 2.0), ("latency", "x"),
])
def test_estimator_fields_reject_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        EstimatorParams(**{field: value})
