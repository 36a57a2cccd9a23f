"""The plant (quadmppi.sim.plant) and the closed loop (quadmppi.sim.flight), checked against physics."""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from quadmppi.command import Command
from quadmppi.sim import FlightLog, Plant, PlantParams, fly
from quadmppi.sim.flight import count_entries
from quadmppi.sim.plant import mix
from quadmppi.vehicle import VehicleParams

VEH = VehicleParams.paper_sim()
MG = VEH.mass * VEH.gravity


def level_state(p=(0.0, 0.0, 10.0), v=(0.0, 0.0, 0.0), yaw=0.0) -> np.ndarray:
    x = np.zeros(13)
    x[0:3] = p
    x[3] = math.cos(yaw / 2)
    x[6] = math.sin(yaw / 2)
    x[7:10] = v
    return x


def hover_cmd(thrust=MG, rates=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.array([thrust, *rates], dtype=np.float64)


# ------------------------------------------------------------------------ stand-ins


@dataclass
class _Sample:
    state: np.ndarray
    thrust: np.ndarray


class LineRef:
    """Level flight at constant velocity (hover when v = 0): p = p0 + v t, F = m g."""

    def __init__(self, p0=(1.0, 2.0, 3.0), v=(0.0, 0.0, 0.0), yaw=0.3, period=2.0, name="line_standin"):
        self.p0 = np.asarray(p0, float)
        self.v = np.asarray(v, float)
        self.yaw = yaw
        self.period = period
        self.name = name

    def sample(self, times, mass=1.21):
        t = np.atleast_1d(np.asarray(times, float))
        s = np.tile(level_state(self.p0, self.v, self.yaw), (len(t), 1))
        s[:, 0:3] = self.p0 + t[:, None] * self.v
        return _Sample(state=s, thrust=np.full(len(t), mass * 9.81))


class ConstController:
    def __init__(self, thrust=MG, rates=(0.0, 0.0, 0.0), name="const"):
        self.cmd = Command(float(thrust), np.asarray(rates, float))
        self.name = name
        self.seen: list[np.ndarray] = []
        self.reset_state = None

    def reset(self, state, t=0.0):
        self.reset_state = np.array(state)

    def step(self, t, state, trajectory):
        self.seen.append(np.array(state))
        return self.cmd


# ------------------------------------------------------------------------ parameters


def test_params_validation_names_field():
    with pytest.raises(ValueError, match="motor_time_constant"):
        PlantParams(motor_time_constant=-0.01)
    with pytest.raises(ValueError, match=r"rate_p"):
        PlantParams(rate_p=(1.0, 2.0))
    with pytest.raises(ValueError, match=r"wind\[2\]"):
        PlantParams(wind=(0.0, 0.0, float("nan")))
    with pytest.raises(ValueError, match="dt"):
        PlantParams(dt=0.0)
    p = PlantParams().replace(drag_coefficient=0.1)
    assert p.drag_coefficient == 0.1 and p.dt == 0.001
    assert PlantParams().vehicle == VEH


# ------------------------------------------------------------------------ physics


def test_hover_is_equilibrium():
    pl = Plant()
    x0 = level_state((1.0, -2.0, 5.0), yaw=0.7)
    pl.reset(x0, MG)
    for _ in range(200):  # 2 s
        x = pl.step(hover_cmd(), 0.01)
    assert np.max(np.abs(x - x0)) < 1e-9
    assert np.allclose(pl.rotor_thrusts, MG / 4, atol=1e-12)


def test_zero_thrust_falls_with_four_t_min():
    """Rotors cannot go below t_min: a_z = 4 t_min / m − g, reached through the motor lag."""
    params = PlantParams(drag_coefficient=0.0)
    tau = params.motor_time_constant
    pl = Plant(params)
    pl.reset(level_state(), MG)
    t, vz = [], []
    for k in range(1, 101):  # 1 s
        x = pl.step(hover_cmd(0.0), 0.01)
        t.append(0.01 * k)
        vz.append(x[9])
    t = np.array(t)
    a_inf = 4 * VEH.t_min / VEH.mass - VEH.gravity
    # v_z(t) = a∞ t + 4 (T0 − t_min) τ (1 − e^{−t/τ}) / m   (exact solution with the lag)
    expected = a_inf * t + 4 * (MG / 4 - VEH.t_min) * tau * (1 - np.exp(-t / tau)) / VEH.mass
    assert np.max(np.abs(np.array(vz) - expected)) < 1e-8
    accel = (vz[-1] - vz[-51]) / 0.5
    assert accel == pytest.approx(a_inf, abs=1e-6)
    assert np.allclose(pl.rotor_thrusts, VEH.t_min, atol=1e-6)
    assert np.max(np.abs(x[[0, 1, 4, 5, 6, 10, 11, 12]])) < 1e-12  # no lateral motion, stays level


def test_motor_lag_is_first_order():
    params = PlantParams()
    tau = params.motor_time_constant
    pl = Plant(params)
    pl.reset(level_state(), MG)
    f1 = 1.6 * MG
    frac = []
    for _ in range(150):
        pl.step(hover_cmd(f1), 0.001)
        frac.append((pl.rotor_thrusts - MG / 4) / (f1 / 4 - MG / 4))
    frac = np.array(frac)
    t = np.arange(1, 151) * 1e-3
    assert np.max(np.abs(frac - (1 - np.exp(-t / tau))[:, None])) < 1e-10
    # 63 % at one time constant
    assert frac[29, 0] == pytest.approx(1 - math.exp(-1), abs=1e-10)


@pytest.mark.parametrize("axis,amp", [(0, 2.0), (1, -3.0), (2, 0.5)])
def test_rate_step_is_tracked(axis, amp):
    pl = Plant()
    pl.reset(level_state(), MG)
    rates = [0.0, 0.0, 0.0]
    rates[axis] = amp
    w = np.array([pl.step(hover_cmd(MG, rates), 0.001)[10 + axis] for _ in range(300)]) / amp
    t = np.arange(1, 301) * 1e-3
    t90 = t[np.argmax(w >= 0.9)]
    assert 0.03 < t90 < (0.08 if axis < 2 else 0.12)
    assert w.max() < 1.05  # small overshoot
    assert np.all(np.abs(w[t >= 0.15] - 1.0) < 0.03)  # settled within 3 % by 0.15 s
    other = [i for i in range(3) if i != axis]
    assert np.max(np.abs(pl.state[10 + np.array(other)])) < 1e-3 * abs(amp)


def test_mixer_unsaturated_is_exact_inverse():
    P = PlantParams().as_array()
    out = np.empty(4)
    wrench = np.array([MG, 0.2, -0.15, 0.02])
    mix(P, *wrench, out)
    assert np.allclose(VEH.allocation @ out, wrench, atol=1e-12)


def test_mixer_priorities():
    P = PlantParams().as_array()
    G = VEH.allocation
    out = np.empty(4)
    # near full collective with roll: roll kept exactly, collective reduced
    mix(P, 0.95 * 4 * VEH.t_max, 1.0, 0.0, 0.0, out)
    w = G @ out
    assert np.all(out <= VEH.t_max + 1e-12) and w[1] == pytest.approx(1.0, abs=1e-9)
    assert w[0] < 0.95 * 4 * VEH.t_max - 1.0
    # hover with roll and an impossible yaw: roll and collective kept, yaw reduced
    mix(P, MG, 0.3, 0.0, 0.5, out)
    w = G @ out
    assert w[0] == pytest.approx(MG, abs=1e-9) and w[1] == pytest.approx(0.3, abs=1e-9)
    assert 0.0 < w[3] < 0.5
    assert np.all(out >= VEH.t_min - 1e-12)
    # zero collective with roll: airmode raises the collective to keep the roll torque
    mix(P, 0.0, 0.5, 0.0, 0.0, out)
    w = G @ out
    assert w[1] == pytest.approx(0.5, abs=1e-9) and np.all(out >= VEH.t_min - 1e-12)


def test_saturation_keeps_rotors_in_limits():
    rng = np.random.default_rng(1)
    P = PlantParams().as_array()
    out = np.empty(4)
    for _ in range(2000):
        mix(P, rng.uniform(-10, 100), *rng.uniform(-8, 8, 2), rng.uniform(-2, 2), out)
        assert np.all(out >= VEH.t_min - 1e-12) and np.all(out <= VEH.t_max + 1e-12)
    pl = Plant()
    pl.reset(level_state(), MG)
    for _ in range(40):  # aggressive random commands, checked every plant step
        cmd = hover_cmd(rng.uniform(0, 90), rng.uniform(-30, 30, 3))
        for _ in range(10):
            pl.step(cmd, 0.001)
            T = pl.rotor_thrusts
            assert np.all(T >= VEH.t_min - 1e-12) and np.all(T <= VEH.t_max + 1e-12)
    assert np.all(np.isfinite(pl.state))


def test_drag_decays_velocity_exponentially():
    k = 0.5
    pl = Plant(PlantParams(drag_coefficient=k))
    v0 = np.array([3.0, -2.0, 0.0])
    pl.reset(level_state(v=v0), MG)
    for _ in range(200):
        x = pl.step(hover_cmd(), 0.01)
    decay = math.exp(-k * 2.0 / VEH.mass)
    assert np.allclose(x[7:10], v0 * decay, atol=1e-9)
    assert np.allclose(x[0:3], level_state()[0:3] + v0 * VEH.mass / k * (1 - decay), atol=1e-9)
    assert np.max(np.abs(x[10:13])) < 1e-12  # drag through the centre of mass: no torque


def test_wind_drags_towards_wind_velocity():
    k, wind = 0.5, np.array([2.0, 1.0, 0.0])
    pl = Plant(PlantParams(drag_coefficient=k, wind=tuple(wind)))
    pl.reset(level_state(), MG)
    for _ in range(100):
        x = pl.step(hover_cmd(), 0.01)
    assert np.allclose(x[7:10], wind * (1 - math.exp(-k * 1.0 / VEH.mass)), atol=1e-9)


@pytest.mark.parametrize("delay", [0.02, 0.015])
def test_command_delay(delay):
    tau = 0.03
    pl = Plant(PlantParams(command_delay=delay))
    pl.reset(level_state(), MG)
    f1 = 1.5 * MG
    T = []
    for _ in range(8):
        pl.step(hover_cmd(f1), 0.01)
        T.append(pl.rotor_thrusts[0])
    t = np.arange(1, 9) * 0.01
    s = np.clip(t - delay, 0.0, None)
    expected = f1 / 4 + (MG / 4 - f1 / 4) * np.exp(-s / tau)
    assert np.allclose(T, expected, atol=1e-10)


def test_measurement_noise():
    params = PlantParams(position_noise_std=0.1, velocity_noise_std=0.05, attitude_noise_std=0.02,
                         rate_noise_std=0.01)
    pl = Plant(params)
    x0 = level_state()
    pl.reset(x0, MG)
    rng = np.random.default_rng(3)
    m = np.array([pl.measure(rng) for _ in range(4000)])
    assert np.std(m[:, 0:3] - x0[0:3]) == pytest.approx(0.1, rel=0.05)
    assert np.std(m[:, 7:10]) == pytest.approx(0.05, rel=0.05)
    assert np.std(m[:, 10:13]) == pytest.approx(0.01, rel=0.05)
    assert np.std(2 * m[:, 4:7]) == pytest.approx(0.02, rel=0.05)  # small-angle: δθ ≈ 2 q_vec
    assert np.allclose(np.linalg.norm(m[:, 3:7], axis=1), 1.0, atol=1e-12)
    assert np.array_equal(Plant().measure(rng), Plant().state)  # no noise configured


# ------------------------------------------------------------------------ closed loop


def test_fly_hover_has_zero_error():
    ref = LineRef()
    ctrl = ConstController()
    log = fly(ctrl, ref, loops=1)
    assert len(log) == 200 and not log.diverged and log.collisions == 0
    assert np.allclose(np.diff(log.t), 0.01)
    assert np.array_equal(ctrl.reset_state, ref.sample([0.0]).state[0])
    m = log.metrics()
    assert set(m) == {"error_mean_m", "error_std_m", "error_max_m", "iteration_ms", "realtime_factor",
                      "diverged", "collisions", "min_clearance_m", "duration_s", "deadline_misses"}
    assert m["deadline_misses"] == 0  # a simulated flight has no deadlines (the bridge's do)
    assert set(m["iteration_ms"]) == {"p50", "p99", "max"}
    assert m["error_max_m"] < 1e-9
    assert m["duration_s"] == pytest.approx(2.0)
    assert m["realtime_factor"] > 0 and not m["diverged"]
    assert log.trajectory == "line_standin" and log.controller == "const"
    assert np.allclose(log.command, [MG, 0, 0, 0])


def test_fly_logs_reference_at_each_time():
    """Constant-velocity level flight without drag is exact under the hover command."""
    ref = LineRef(v=(1.0, -0.5, 0.2), period=1.5)
    log = fly(ConstController(), ref, loops=2, plant=PlantParams(drag_coefficient=0.0))
    assert len(log) == 300
    assert np.allclose(log.reference, ref.sample(log.t).state)
    assert log.metrics()["error_max_m"] < 1e-9


def test_fly_noise_is_seeded_and_reaches_controller():
    params = PlantParams(position_noise_std=0.05)
    runs = []
    for seed in (7, 7, 8):
        ctrl = ConstController()
        log = fly(ctrl, LineRef(period=0.5), seed=seed, plant=params)
        runs.append(np.array(ctrl.seen))
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])
    assert np.std(runs[0][:, 0:3] - log.state[:, 0:3]) == pytest.approx(0.05, rel=0.2)


def test_divergence_guard_stops_run():
    crazy = ConstController(thrust=4 * VEH.t_max, rates=(10.0, 0.0, 0.0), name="crazy")
    log = fly(crazy, LineRef(period=20.0), loops=1)
    assert log.diverged and log.metrics()["diverged"]
    assert 0 < len(log) < 2000
    assert np.all(np.isfinite(log.state))

    class NaNController(ConstController):
        def step(self, t, state, trajectory):
            return Command(float("nan"), np.zeros(3))

    log = fly(NaNController(), LineRef(), loops=1)
    assert log.diverged and len(log) == 1


@pytest.mark.filterwarnings("ignore::quadmppi.sim.flight.SceneWarning")  # blind on purpose: the warning is tested in test_provenance
def test_collisions_counted_with_scene():
    class Floor:  # "obstacle": everything below z = 2.9
        def collides(self, points):
            return points[:, 2] < 2.9

    sink = ConstController(thrust=0.95 * MG)
    log = fly(sink, LineRef(period=2.0), scene=Floor())
    assert log.collisions == 1 and log.metrics()["collisions"] == 1
    assert fly(sink, LineRef(period=0.5), scene=object()).collisions == 0
    assert count_entries(np.array([True, True, False, True, False, False, True])) == 3


def test_flightlog_save_load_roundtrip(tmp_path):
    log = fly(ConstController(), LineRef(period=0.3), loops=2)
    path = log.save(tmp_path / "run.npz")
    assert os.listdir(tmp_path) == ["run.npz"]
    back = FlightLog.load(path)
    assert back == log
    assert back.metrics() == log.metrics()
    assert back.loops == 2 and isinstance(back.diverged, bool)


def test_flightlog_save_is_atomic(tmp_path, monkeypatch):
    log = fly(ConstController(), LineRef(period=0.3))
    path = tmp_path / "run.npz"
    log.save(path)
    before = path.read_bytes()

    def broken(fh, **kw):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError):
        log.replace(collisions=5).save(path)
    assert os.listdir(tmp_path) == ["run.npz"] and path.read_bytes() == before


def test_fly_progress_bar_on_stderr_only_when_it_is_a_terminal(capsys, monkeypatch):
    fly(ConstController(), LineRef(period=0.2), progress=True)
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""  # captured stderr is no terminal: no \r frames in logs
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    fly(ConstController(), LineRef(period=0.2), progress=True)
    captured = capsys.readouterr()
    assert captured.out == "" and "20/20" in captured.err

