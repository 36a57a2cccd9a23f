"""The LiPo battery (quadmppi.sim.battery), checked against the circuit and thrust physics."""
from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from quadmppi.sim.battery import (
    B_CELLS, B_COMP, B_OCV, B_OCV_N, B_R0, B_SIZE, B_TAU_F, B_V_FULL, BS_SOC, BS_V1, BS_VF,
    N_OCV, OCV_CELL, OCV_SOC, ROTOR_POWER_7IN, Battery, battery_step, compensation_scale,
    discharge, effective_thrust, ocv_cell,
)

HOVER = 1.21 * 9.81 / 4  # N per rotor, 1.21 kg quadrotor (2.97 N)
T_MAX = 19.0  # N per rotor (VehicleParams.paper_sim)


def power(b: Battery, thrusts) -> float:
    """Electrical power from momentum theory, computed independently of the kernel."""
    return b.base_power + b.rotor_power * sum(max(t, 0.0) ** 1.5 for t in thrusts)


def one_step(b: Battery, thrusts, state=None, dt=0.001):
    s = b.initial_state() if state is None else np.array(state, dtype=float)
    out = battery_step(b.as_array(), s, *[float(t) for t in thrusts], dt)
    return out, s


# ------------------------------------------------------------------------ open circuit


def test_ocv_table_is_piecewise_linear_and_clamped():
    b = Battery()
    assert np.allclose(b.ocv(np.array(OCV_SOC)), OCV_CELL)
    for j in range(N_OCV - 1):  # midpoints are the mean of the neighbours
        mid = 0.5 * (OCV_SOC[j] + OCV_SOC[j + 1])
        assert b.ocv(mid) == pytest.approx(0.5 * (OCV_CELL[j] + OCV_CELL[j + 1]), abs=1e-12)
    assert b.ocv(-0.3) == OCV_CELL[0] and b.ocv(1.4) == OCV_CELL[-1]
    assert np.all(np.diff(b.ocv(np.linspace(0, 1, 201))) > 0)  # monotone
    B = b.as_array()
    for soc in np.linspace(-0.1, 1.1, 97):  # the kernel's table agrees with the numpy one
        assert ocv_cell(B, soc) == pytest.approx(b.ocv(soc), abs=1e-12)


def test_zero_load_terminal_voltage_is_open_circuit():
    for soc in (1.0, 0.83, 0.5, 0.12, 0.03):
        b = Battery(state_of_charge=soc, base_power=0.0, cells=6)
        (gain, factor, v, i), s = one_step(b, (0, 0, 0, 0))
        assert i == 0.0
        assert v == pytest.approx(6 * b.ocv(soc), abs=1e-12)
        assert s[BS_SOC] == soc and s[BS_V1] == 0.0  # nothing drawn, nothing changes


def test_initial_state_and_layout():
    b = Battery(cells=3, state_of_charge=0.45, r0=0.006, compensation=True, compensation_time_constant=0.7)
    s = b.initial_state()
    assert s.dtype == np.float64 and s.shape == (3,)
    assert s[BS_SOC] == 0.45 and s[BS_V1] == 0.0 and s[BS_VF] == pytest.approx(b.ocv(0.45))
    B = b.as_array()
    assert B.dtype == np.float64 and B.shape == (B_SIZE,)
    assert B[B_CELLS] == 3 and B[B_R0] == 0.006 and B[B_COMP] == 1.0 and B[B_TAU_F] == 0.7
    assert B[B_V_FULL] == pytest.approx(b.full_voltage) and b.full_voltage == pytest.approx(3 * 4.2)
    assert B[B_OCV_N] == N_OCV
    assert np.array_equal(B[B_OCV:B_OCV + N_OCV], OCV_SOC)
    assert np.array_equal(B[B_OCV + N_OCV:B_OCV + 2 * N_OCV], OCV_CELL)


# ------------------------------------------------------------------------ load


def test_power_balance_voltage_times_current():
    b = Battery(state_of_charge=0.7)
    for thrusts in ((HOVER,) * 4, (1.0, 5.0, 9.0, 14.0), (T_MAX,) * 4, (0.0, 0.0, 0.0, 0.0)):
        (_, _, v, i), _ = one_step(b, thrusts)
        assert v * i == pytest.approx(power(b, thrusts), rel=1e-12)
    # negative thrust setpoints draw no rotor power
    (_, _, v, i), _ = one_step(b, (-1.0, -2.0, 0.0, 0.0))
    assert v * i == pytest.approx(b.base_power, rel=1e-12)


def test_instantaneous_sag_is_ohmic():
    b = Battery(state_of_charge=0.8)
    soc0 = b.state_of_charge
    # a load step from rest: V1 = 0, so the sag is the ohmic part only
    (_, _, v, i), s = one_step(b, (8.0,) * 4)
    assert i > 20.0
    assert b.cells * b.ocv(soc0) - v == pytest.approx(b.cells * b.r0 * i, rel=1e-9)
    # the next step already sees V1 > 0 (the RC pair starts charging)
    assert s[BS_V1] > 0.0


def test_sag_settles_to_r0_plus_r1_with_tau1():
    b = Battery(state_of_charge=0.9, capacity=50.0)  # a big pack: the SoC (and I) barely drift
    n, r0, r1 = b.cells, b.r0, b.r1
    d = discharge(b, (8.0,) * 4, 6 * b.tau1, dt=0.01)
    sag = n * b.ocv(d["soc"]) - d["voltage"]
    i = d["current"]
    k1 = int(round(b.tau1 / 0.01))
    # after one τ1 the polarisation has reached ≈ 1 − 1/e of n r1 I
    frac = (sag[k1] - n * r0 * i[k1]) / (n * r1 * i[k1])
    assert frac == pytest.approx(1.0 - math.exp(-1.0), abs=0.02)
    # after six τ1 the sag is (r0 + r1) per cell
    assert sag[-1] == pytest.approx(n * (r0 + r1) * i[-1], rel=0.01 * r1 / (r0 + r1))
    assert np.all(np.diff(sag) > 0)  # monotone towards the settled sag


def test_rc_discretisation_is_exact_not_euler():
    """V1 after 40 s agrees between dt = 5 ms and dt = 2 s (forward Euler would be ~5 % off)."""
    b = Battery(state_of_charge=0.9)
    fine = discharge(b, (8.0,) * 4, 40.0, dt=0.005)["state"]
    coarse = discharge(b, (8.0,) * 4, 40.0, dt=2.0)["state"]
    assert coarse[BS_V1] == pytest.approx(fine[BS_V1], rel=2e-3)
    drop = b.state_of_charge - fine[BS_SOC]  # zero-order hold on I: O(dt) in the charge only
    assert b.state_of_charge - coarse[BS_SOC] == pytest.approx(drop, rel=3e-3)


def test_charge_drawn_equals_integral_of_current():
    b = Battery(capacity=2.2, state_of_charge=0.95)
    thrusts = np.tile([3.0, 4.0, 5.0, 6.0], (3000, 1))
    thrusts[1000:2000] = 12.0  # a load step up and back down
    dt = 0.01
    d = discharge(b, thrusts, 30.0, dt=dt)
    drop = b.state_of_charge - d["state"][BS_SOC]
    amp_hours = np.sum(d["current"]) * dt / 3600.0  # zero-order hold: exact
    assert drop == pytest.approx(amp_hours / 2.2, rel=1e-10)
    # and the trapezoid rule agrees to the step resolution
    trap = np.trapezoid(d["current"], d["t"]) + d["current"][-1] * dt
    assert drop == pytest.approx(trap / 3600.0 / 2.2, rel=1e-3)
    assert np.all(np.diff(d["soc"]) < 0)


def test_power_beyond_maximum_runs_at_maximum_power_point():
    b = Battery(r0=0.2)  # a ruined pack: P_max = E²/(4 n r0) = 16.8² / 3.2 = 88 W
    e = b.cells * b.ocv(1.0)
    (_, _, v, i), _ = one_step(b, (HOVER,) * 4)
    assert power(b, (HOVER,) * 4) > e * e / (4 * b.cells * b.r0)
    assert v == pytest.approx(e / 2, rel=1e-12)
    assert i == pytest.approx(e / (2 * b.cells * b.r0), rel=1e-12)
    assert v * i < power(b, (HOVER,) * 4)


# ------------------------------------------------------------------------ thrust law


def test_voltage_factor_is_square_of_voltage_ratio():
    b = Battery(base_power=0.0)
    (gain, factor, v, _), _ = one_step(b, (0, 0, 0, 0))
    assert gain == 1.0 and factor == pytest.approx(1.0, abs=1e-12)  # full charge, no load
    b = Battery(state_of_charge=0.6)
    for thrusts in ((HOVER,) * 4, (15.0,) * 4):
        (gain, factor, v, _), _ = one_step(b, thrusts)
        assert gain == 1.0
        assert factor == pytest.approx((v / b.full_voltage) ** 2, rel=1e-12)
        assert factor < 1.0


def test_thrust_halves_at_full_voltage_over_sqrt2():
    b = Battery(base_power=0.0)
    # no load, V1 chosen so that V = E = V_full/√2
    v1 = b.cells * b.ocv(1.0) - b.full_voltage / math.sqrt(2.0)
    (gain, factor, v, i), _ = one_step(b, (0, 0, 0, 0), state=[1.0, v1, 4.2])
    assert v == pytest.approx(b.full_voltage / math.sqrt(2.0), rel=1e-12)
    assert factor == pytest.approx(0.5, rel=1e-12)
    assert effective_thrust(6.0, gain, factor, T_MAX) == pytest.approx(3.0, rel=1e-12)


def test_compensation_restores_thrust_at_steady_sag():
    for soc in (0.9, 0.5, 0.25):
        b = Battery(state_of_charge=soc, compensation=True)
        d = discharge(b, (HOVER,) * 4, 8 * b.tau1, dt=0.01)  # V1 and the filter settled
        gain, factor = d["gain"][-1], d["factor"][-1]
        scale = math.sqrt(gain)
        assert 1.0 < scale < 1.3
        assert scale == pytest.approx(b.v_charged / (d["voltage"][-1] / b.cells), rel=1e-3)
        assert effective_thrust(HOVER, gain, factor, T_MAX) == pytest.approx(HOVER, rel=1e-3)
        # without compensation the same pack loses thrust
        d0 = discharge(b.replace(compensation=False), (HOVER,) * 4, 8 * b.tau1, dt=0.01)
        assert d0["gain"][-1] == 1.0
        assert effective_thrust(HOVER, d0["gain"][-1], d0["factor"][-1], T_MAX) < 0.97 * HOVER
        # the setpoint cannot exceed t_max: near saturation the compensation runs out
        assert effective_thrust(0.95 * T_MAX, gain, factor, T_MAX) == pytest.approx(T_MAX * factor)


def test_compensation_follows_the_filter_time_constant():
    # no RC pair and a huge capacity: the loaded voltage is constant after the load step
    b = Battery(compensation=True, state_of_charge=0.5, compensation_time_constant=0.8, r1=0.0,
                capacity=1e4)
    d = discharge(b, (12.0,) * 4, 4.0, dt=0.001)
    v_cell = d["voltage"] / b.cells
    lag = d["v_filtered"] - v_cell  # the filter starts at OCV, above the loaded voltage
    assert lag[0] > 0.2
    for k in (800, 2400):  # one and three time constants
        assert lag[k] / lag[0] == pytest.approx(math.exp(-k * 0.001 / 0.8), rel=1e-3)
    scale = np.sqrt(d["gain"])
    assert scale[1:] == pytest.approx(b.v_charged / d["v_filtered"][1:], rel=1e-12)
    assert np.all(np.diff(scale) > 0)  # the compensation grows in as the filter follows the sag


def test_compensation_clamps_at_30_percent_and_never_below_one():
    # deep sag: a high-resistance pack at low charge, heavy load
    b = Battery(state_of_charge=0.1, r0=0.03, compensation=True)
    d = discharge(b, (9.0,) * 4, 10.0, dt=0.002)
    v_cell = d["voltage"][-1] / b.cells
    assert b.v_charged / v_cell > 1.3
    gain, factor = d["gain"][-1], d["factor"][-1]
    assert gain == pytest.approx(1.69, rel=1e-12)
    t_eff = effective_thrust(5.0, gain, factor, T_MAX)
    assert t_eff == pytest.approx((1.3 * d["voltage"][-1] / b.full_voltage) ** 2 * 5.0, rel=1e-12)
    assert t_eff < 5.0
    # above v_charged (rested full pack, or a lower calibration voltage) the scale is 1, not below
    assert compensation_scale(4.2, 4.2) == 1.0
    assert compensation_scale(4.2, 4.35) == 1.0
    (gain, _, _, _), _ = one_step(Battery(compensation=True, v_charged=4.0), (HOVER,) * 4)
    assert gain == 1.0
    # non-finite → 1 (PX4)
    assert compensation_scale(4.2, 0.0) == 1.0
    assert compensation_scale(4.2, float("nan")) == 1.0
    assert compensation_scale(4.2, 3.5) == pytest.approx(1.2)


# ------------------------------------------------------------------------ plausibility


def test_default_rotor_power_from_momentum_theory():
    area = math.pi * 0.089 ** 2
    assert ROTOR_POWER_7IN == pytest.approx(1.0 / (0.48 * math.sqrt(2 * 1.225 * area)), rel=1e-12)
    assert Battery().rotor_power == ROTOR_POWER_7IN
    assert 8.3 < ROTOR_POWER_7IN < 8.5


def test_hover_current_is_plausible():
    """1.21 kg at 2.97 N per rotor on 4S: ~178 W, 10.7 A full, 11.7 A at half charge."""
    for soc in (1.0, 0.5, 0.2):
        (_, _, v, i), _ = one_step(Battery(state_of_charge=soc), (HOVER,) * 4)
        assert 9.0 < i < 15.0
        assert 14.0 < v < 16.8
    # full throttle (4 × 19 N) on a 4000 mAh pack: a ~47C burst, within a 50C rating
    (_, _, v, i), _ = one_step(Battery(), (T_MAX,) * 4)
    assert 120.0 < i < 220.0
    assert 0.3 < (16.8 - v) / 4 < 1.0  # sag per cell under full load


def test_hover_endurance_is_plausible():
    """Hover from full to 20 % charge: roughly a quarter of an hour for a 7-inch 4S 4 Ah quad."""
    d = discharge(Battery(), (HOVER,) * 4, 1800.0, dt=1.0)
    t20 = d["t"][np.argmax(d["soc"] < 0.2)]
    assert 12 * 60 < t20 < 22 * 60


# ------------------------------------------------------------------------ kernel use


@njit
def _kernel_like_caller(B, s, t_sp, t_max, n, dt):
    """What the plant kernel does: actual thrust follows the setpoint, battery in the loop."""
    t = 0.0
    for _ in range(n):
        g, f, v, i = battery_step(B, s, t, t, t, t, dt)
        t = effective_thrust(t_sp, g, f, t_max)
    return t


def test_battery_step_callable_from_a_numba_kernel():
    b = Battery(state_of_charge=0.5, compensation=True)
    s = b.initial_state()
    t = _kernel_like_caller(b.as_array(), s, HOVER, T_MAX, 20000, 0.001)
    assert s[BS_SOC] < 0.5
    assert t == pytest.approx(HOVER, rel=2e-3)  # compensated after 20 τ_f
    s0 = b.initial_state()
    t0 = _kernel_like_caller(b.replace(compensation=False).as_array(), s0, HOVER, T_MAX, 20000, 0.001)
    assert t0 < 0.9 * HOVER


# ------------------------------------------------------------------------ validation


@pytest.mark.parametrize("field,value", [
    ("cells", 0), ("cells", 2.0), ("cells", True), ("capacity", 0.0), ("capacity", float("nan")),
    ("state_of_charge", 0.0), ("state_of_charge", 1.2), ("state_of_charge", float("nan")),
    ("r0", -0.001), ("r1", -1e-3), ("r1", float("inf")), ("tau1", 0.0), ("rotor_power", -1.0),
    ("base_power", float("nan")), ("compensation", 1), ("compensation", "yes"),
    ("compensation_time_constant", -1.0), ("v_charged", 0.0), ("compensation_resistance", -0.01),
])
def test_validation_names_field(field, value):
    with pytest.raises(ValueError, match=rf"^{field} = "):
        Battery(**{field: value})


def test_discharge_checks_its_arguments():
    with pytest.raises(ValueError, match="thrusts"):
        discharge(Battery(), (1.0, 2.0, 3.0), 1.0)
    with pytest.raises(ValueError, match="dt"):
        discharge(Battery(), (1.0,) * 4, 1.0, dt=0.0)
    with pytest.raises(ValueError, match="state"):
        discharge(Battery(), (1.0,) * 4, 1.0, state=[1.0, 0.0])
