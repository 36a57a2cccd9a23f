"""Reference trajectories and differential flatness, checked against physics (not recorded outputs)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadmppi.reference import (
    HarmonicTrajectory,
    ReferenceSample,
    WaypointTrajectory,
    flat_to_state,
    load_trajectory,
    quat_to_rot,
    rot_to_quat,
    trajectories,
)

M, G = 1.21, 9.81
EZ = np.array([0.0, 0.0, 1.0])

# Table III of the paper: ‖v‖max [m/s], ‖a‖max [m/s²]
TABLE_III = {
    "eight": (8.853, 7.571),
    "slanted_circle": (5.652, 5.289),
    "line": (12.271, 19.782),
    "circle": (8.459, 7.034),
}


# ---------------------------------------------------------------- helpers
def quat_mul(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Hamilton product q ⊗ r, scalar first, (..., 4)."""
    w1, v1 = q[..., :1], q[..., 1:]
    w2, v2 = r[..., :1], r[..., 1:]
    return np.concatenate([w1 * w2 - np.sum(v1 * v2, -1, keepdims=True), w1 * v2 + w2 * v1 + np.cross(v1, v2)], -1)


def yaw_trajectory() -> HarmonicTrajectory:
    """A tilted ellipse with a strongly varying heading (ψ̇ up to 2.4 rad/s)."""
    om = 2 * math.pi / 6.0
    return HarmonicTrajectory(
        name="yawing",
        period=6.0,
        centre=[0.0, 0.0, 3.0],
        amplitudes=[[6.0, 0.0, 1.0], [0.0, 4.0, 0.0]],
        frequencies=[om, om],
        phases=[math.pi / 2, 0.0],
        yaw0=0.3,
        yaw_amplitudes=[2.0, 0.5],
        yaw_frequencies=[om, 3 * om],
        yaw_phases=[0.0, 1.0],
    )


def waypoint_yaw_trajectory() -> WaypointTrajectory:
    return WaypointTrajectory(
        [0.0, 0.8, 1.6, 2.5],
        [[0.0, 0.0, 2.0], [2.0, 1.0, 2.5], [3.0, -1.0, 3.0], [1.0, 0.0, 2.0]],
        yaw=[0.0, 1.5, -1.0, 2.0],
        name="wp_yaw",
    )


GOOD_CSV = """# waypoints for a test
t, x, y, z, yaw

10.0, 0.0, 0.0, 2.0, 0.0
11.0, 2.0, 1.0, 2.5, 0.5   # second
12.5, 3.0, -1.0, 3.0, -0.5
14.0, 0.0, 0.0, 2.0, 0.0
"""


def csv_trajectory(tmp_path) -> WaypointTrajectory:
    path = tmp_path / "good.csv"
    path.write_text(GOOD_CSV)
    return WaypointTrajectory.from_csv(path)


def rk4_open_loop(traj, t_end: float, h: float = 1e-3):
    """Integrate ṗ = v, v̇ = R(q)[0,0,F]/m − g e_z, q̇ = ½ q ⊗ [0, ω] under the reference's F(t), ω(t)."""
    n = int(round(t_end / h))
    tt = np.arange(2 * n + 1) * (h / 2)  # every RK4 stage time
    ref = traj.sample(tt, mass=M, gravity=G)
    F, W = ref.thrust, ref.body_rates

    def f(x, i):
        q = x[3:7]
        acc = quat_to_rot(q[None])[0] @ np.array([0.0, 0.0, F[i] / M]) - G * EZ
        dq = 0.5 * quat_mul(q, np.concatenate([[0.0], W[i]]))
        return np.concatenate([x[7:10], dq, acc])

    x = ref.state[0, :10].copy()
    out = [x.copy()]
    for k in range(n):
        i = 2 * k
        k1 = f(x, i)
        k2 = f(x + 0.5 * h * k1, i + 1)
        k3 = f(x + 0.5 * h * k2, i + 1)
        k4 = f(x + h * k3, i + 2)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[3:7] /= np.linalg.norm(x[3:7])
        out.append(x.copy())
    return np.array(out), ref.state[::2, :10]


def all_trajectories(tmp_path):
    trs = [trajectories.get(n) for n in trajectories.NAMES]
    return trs + [yaw_trajectory(), waypoint_yaw_trajectory(), csv_trajectory(tmp_path)]


# ---------------------------------------------------------------- (a) Table III
@pytest.mark.parametrize("name", list(TABLE_III))
def test_table_iii_maxima(name):
    traj = trajectories.get(name)
    vmax, amax = TABLE_III[name]
    assert traj.name == name
    assert traj.max_speed() == pytest.approx(vmax, rel=5e-3)
    assert traj.max_accel() == pytest.approx(amax, rel=5e-3)
    # independently of the analytic derivatives: finite differences of position
    h = 1e-3
    t = np.arange(0.0, traj.period, h)
    p = traj.sample(np.concatenate([t - h, t, t + h])).p.reshape(3, -1, 3)
    v = (p[2] - p[0]) / (2 * h)
    a = (p[2] - 2 * p[1] + p[0]) / h**2
    assert np.linalg.norm(v, axis=1).max() == pytest.approx(vmax, rel=0.03)
    assert np.linalg.norm(a, axis=1).max() == pytest.approx(amax, rel=0.03)


@pytest.mark.parametrize("name", list(TABLE_III))
def test_builtin_periodic_and_flyable(name):
    traj = trajectories.get(name)
    t = np.linspace(0.0, traj.period, 50)
    r0, r1 = traj.sample(t), traj.sample(t + traj.period)
    np.testing.assert_allclose(r1.state, r0.state, atol=1e-9)
    assert r0.p[:, 2].min() > 1.0  # stays well above the ground
    assert np.all(r0.yaw == 0.0)
    assert np.linalg.norm(traj.sample(0.0).v) > 1.0  # starts moving at reference speed


def test_registry():
    assert trajectories.NAMES == ("eight", "slanted_circle", "line", "circle")
    with pytest.raises(ValueError) as e:
        trajectories.get("nosuch")
    assert str(e.value) == "unknown trajectory 'nosuch': expected one of eight, slanted_circle, line, circle, pillar_line"
    assert load_trajectory("line") is trajectories.get("line")
    with pytest.raises(ValueError, match="nosuch.txt"):
        load_trajectory("nosuch.txt")


def test_harmonic_rejects_non_periodic_frequency():
    with pytest.raises(ValueError, match="whole multiple"):
        HarmonicTrajectory("bad", 2.0, [0, 0, 3], [[1.0, 0, 0]], [1.0], [0.0])


# ---------------------------------------------------------------- sample() layout
def test_sample_layout_and_scalar():
    traj = trajectories.get("circle")
    one = traj.sample(0.3)
    assert isinstance(one, ReferenceSample) and len(one) == 1 and one.state.shape == (1, 13)
    ref = traj.sample(np.linspace(0, 1.5, 16))
    assert ref.state.shape == (16, 13) and ref.thrust.shape == (16,) and ref.s.shape == (16, 3)
    np.testing.assert_array_equal(ref.state[:, 0:3], ref.p)
    np.testing.assert_array_equal(ref.state[:, 7:10], ref.v)
    np.testing.assert_array_equal(ref.body_rates, ref.state[:, 10:13])
    np.testing.assert_allclose(np.linalg.norm(ref.state[:, 3:7], axis=1), 1.0, atol=1e-12)
    with pytest.raises(ValueError):
        traj.sample(np.zeros((2, 2)))
    with pytest.raises(ValueError):
        traj.sample([0.0, np.nan])


# ---------------------------------------------------------------- (b) flatness round trip
@pytest.mark.parametrize(
    "make",
    [lambda: trajectories.get(n) for n in trajectories.NAMES] + [yaw_trajectory, waypoint_yaw_trajectory],
    ids=list(trajectories.NAMES) + ["harmonic_yaw", "waypoint_yaw"],
)
def test_flatness_round_trip(make):
    traj = make()
    sim, ref = rk4_open_loop(traj, 2.0)
    assert np.abs(sim[:, 0:3] - ref[:, 0:3]).max() < 3e-3  # position within 3 mm
    assert np.abs(sim[:, 7:10] - ref[:, 7:10]).max() < 3e-3  # velocity
    assert np.abs(np.einsum("ij,ij->i", sim[:, 3:7], ref[:, 3:7])).min() > 1 - 1e-8  # same rotation
    if traj.name in ("harmonic_yaw", "yawing", "wp_yaw"):
        assert np.abs(traj.sample(np.linspace(0, 2, 201)).yaw_rate).max() > 1.0


def test_flatness_physics_random():
    """F R e_z / m − g e_z = a, heading convention y_b ⟂ x_c, and q agrees with Shepperd's R → q."""
    rng = np.random.default_rng(1)
    n = 500
    a, j = rng.normal(0, 12, (n, 3)), rng.normal(0, 30, (n, 3))
    yaw, yr = rng.uniform(-7, 7, n), rng.normal(0, 2, n)
    q, w, F = flat_to_state(None, None, a, j, yaw, yr, M, G)
    R = quat_to_rot(q)
    np.testing.assert_allclose(R[:, :, 2] * (F / M)[:, None] - G * EZ, a, atol=1e-10)
    xc = np.stack([np.cos(yaw), np.sin(yaw), np.zeros(n)], 1)
    np.testing.assert_allclose(np.einsum("ij,ij->i", R[:, :, 1], xc), 0.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", R[:, :, 0], xc) > 0)  # x_b points along the heading
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", rot_to_quat(R), q)), 1.0, atol=1e-12)


def test_zero_thrust_raises():
    with pytest.raises(ValueError, match="zero thrust"):
        flat_to_state(None, None, [[0.0, 0.0, -G]], [[0.0, 0.0, 0.0]], [0.0], [0.0], M, G)


def test_rot_quat_round_trip_including_half_turns():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(400, 4))
    axes = np.eye(3)[rng.integers(0, 3, 100)] + 1e-9 * rng.normal(size=(100, 3))
    q[:100] = np.column_stack([np.zeros(100), axes])  # 180° rotations: Shepperd pivot on x, y or z
    q /= np.linalg.norm(q, axis=1)[:, None]
    R = quat_to_rot(q)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    q2 = rot_to_quat(R)
    assert np.all(q2[:, 0] >= 0)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", q, q2)), 1.0, atol=1e-12)
    # R e_x of a +90° yaw is +y (body → world)
    np.testing.assert_allclose(quat_to_rot(np.array([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)]))[:, 0], [0, 1, 0], atol=1e-15)


# ---------------------------------------------------------------- (c) body rates vs q̇
def test_body_rates_match_quaternion_derivative(tmp_path):
    h = 1e-5
    for traj in all_trajectories(tmp_path):
        t = np.linspace(0.05, min(traj.period, 6.0) - 0.05, 40)
        ref = traj.sample(np.concatenate([t - h, t, t + h]))
        q = ref.q.reshape(3, -1, 4).copy()
        for k in (0, 2):  # q and −q are one attitude: difference the neighbours on q[1]'s side
            q[k] *= np.sign(np.einsum("ij,ij->i", q[k], q[1]))[:, None]
        dq = (q[2] - q[0]) / (2 * h)
        qc = q[1] * np.array([1, -1, -1, -1])
        w_num = 2 * quat_mul(qc, dq)[:, 1:]  # ω_body = 2 Im(q* ⊗ q̇)
        w = ref.body_rates.reshape(3, -1, 3)[1]
        np.testing.assert_allclose(w_num, w, atol=1e-6 * (1 + np.abs(w).max()), err_msg=traj.name)
        # consecutive quaternions stay in one hemisphere
        qs = traj.sample(np.arange(0.0, traj.period, 0.01)).q
        assert np.einsum("ij,ij->i", qs[1:], qs[:-1]).min() > 0.9, traj.name


# ---------------------------------------------------------------- (d) stationary
@pytest.mark.parametrize("mass", [M, 2.5])
def test_stationary_is_hover(mass):
    for traj in (
        WaypointTrajectory([0.0, 5.0], [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]),
        HarmonicTrajectory("hover", 1.0, [1.0, 2.0, 3.0], np.zeros((0, 3)), [], []),
    ):
        ref = traj.sample(np.linspace(-1.0, 6.0, 15), mass=mass)
        np.testing.assert_allclose(ref.p, np.broadcast_to([1.0, 2.0, 3.0], (15, 3)), atol=1e-12)
        np.testing.assert_allclose(ref.q, np.broadcast_to([1.0, 0, 0, 0], (15, 4)), atol=1e-12)
        np.testing.assert_allclose(ref.body_rates, 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.thrust, mass * G, rtol=1e-12)


# ---------------------------------------------------------------- (e) derivative consistency
def test_derivatives_consistent(tmp_path):
    h = 1e-4
    for traj in all_trajectories(tmp_path):
        t = np.linspace(0.01, traj.period - 0.01, 60)
        fm, f0, fp = (traj.flat(t + d) for d in (-h, 0.0, h))
        for k, label in ((0, "v"), (1, "a"), (2, "j"), (3, "s"), (5, "yaw_rate"), (6, "yaw_acc")):
            num = (fp[k] - fm[k]) / (2 * h)
            ana = f0[k + 1]
            np.testing.assert_allclose(num, ana, atol=1e-5 * (1 + np.abs(ana).max()), err_msg=f"{traj.name} {label}")


# ---------------------------------------------------------------- (f) CSV waypoints
def test_csv_good_file(tmp_path):
    traj = csv_trajectory(tmp_path)
    assert traj.name == "good" and traj.period == pytest.approx(4.0) and traj.t_offset == 10.0
    wt = np.array([0.0, 1.0, 2.5, 4.0])
    pts = np.array([[0.0, 0.0, 2.0], [2.0, 1.0, 2.5], [3.0, -1.0, 3.0], [0.0, 0.0, 2.0]])
    ref = traj.sample(wt)
    np.testing.assert_allclose(ref.p, pts, atol=1e-10)
    np.testing.assert_allclose(ref.yaw, [0.0, 0.5, -0.5, 0.0], atol=1e-10)
    for i in (0, -1):  # at rest, level, hovering at both ends
        np.testing.assert_allclose(ref.v[i], 0.0, atol=1e-10)
        np.testing.assert_allclose(ref.a[i], 0.0, atol=1e-9)
        np.testing.assert_allclose(ref.body_rates[i], 0.0, atol=1e-8)
    after = traj.sample([4.5, 100.0])
    np.testing.assert_allclose(after.p, np.broadcast_to(pts[-1], (2, 3)), atol=1e-10)
    for d in (after.v, after.a, after.j, after.s, after.body_rates):
        np.testing.assert_array_equal(d, 0.0)
    np.testing.assert_array_equal(after.yaw, 0.0)
    before = traj.sample(-3.0)
    np.testing.assert_allclose(before.p[0], pts[0], atol=1e-12)
    np.testing.assert_array_equal(before.s, 0.0)
    # moves in between, and no wild overshoot
    assert traj.max_speed() > 1.0
    mid = traj.sample(np.linspace(0, 4, 401)).p
    assert mid[:, 2].min() > 1.5 and mid[:, 2].max() < 3.5
    assert load_trajectory(str(tmp_path / "good.csv")).period == pytest.approx(4.0)


def test_csv_two_waypoints_no_header(tmp_path):
    path = tmp_path / "two.csv"
    path.write_text("0,0,0,1\n2,4,0,1\n")
    traj = load_trajectory(path)
    ref = traj.sample([0.0, 1.0, 2.0])
    np.testing.assert_allclose(ref.p, [[0, 0, 1], [2, 0, 1], [4, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(ref.v[[0, 2]], 0.0, atol=1e-12)
    assert ref.v[1, 0] > 2.0  # rest-to-rest: peak speed above the mean 2 m/s


def test_waypoint_yaw_unwrapped():
    traj = WaypointTrajectory([0.0, 1.0], [[0, 0, 1], [0, 0, 1]], yaw=[3.1, -3.1])
    yaw = traj.sample(np.linspace(0, 1, 11)).yaw
    assert np.ptp(yaw) < 0.1  # turns through ±π (0.08 rad), not the long way round


@pytest.mark.parametrize(
    "text, line, phrase",
    [
        ("# only comments\n\n", 2, "no waypoint rows"),
        ("t,x,y,z\n0,0,0,1\n", 2, "only 1 waypoint"),
        ("0,0,0,1\n1,0,0\n", 2, "3 columns"),
        ("0,0,0,1,0,7\n1,0,0,1,0,7\n", 1, "6 columns"),
        ("0,0,0,1,0\n1,0,0,1\n", 2, "expected 5"),
        ("0,0,0,1\n1,abc,0,1\n", 2, "x = 'abc' is not a number"),
        ("0,0,0,1\n1,0,,1\n", 2, "y = '' is not a number"),
        ("0,0,0,1\n1,0,nan,1\n", 2, "y = 'nan' is not finite"),
        ("0,0,0,1\n1,0,0,inf\n", 2, "z = 'inf' is not finite"),
        ("0,0,0,1\n1,0,0,1\n1,1,0,1\n", 3, "strictly increasing"),
        ("0,0,0,1\n2,0,0,1\n1,1,0,1\n", 3, "strictly increasing"),
        ("time,east,north,up\n0,0,0,1\n1,0,0,1\n", 1, "header"),
    ],
)
def test_csv_bad_files(tmp_path, text, line, phrase):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError) as e:
        WaypointTrajectory.from_csv(path)
    msg = str(e.value)
    assert "\n" not in msg
    assert str(path) in msg and f"line {line}:" in msg and phrase in msg, msg


def test_csv_missing_file(tmp_path):
    path = tmp_path / "missing.csv"
    with pytest.raises(ValueError) as e:
        load_trajectory(path)
    assert str(path) in str(e.value) and "not found" in str(e.value)


def test_waypoint_arrays_validated():
    with pytest.raises(ValueError, match="strictly increasing"):
        WaypointTrajectory([0.0, 0.0], [[0, 0, 1], [1, 0, 1]])
    with pytest.raises(ValueError, match="at least 2"):
        WaypointTrajectory([0.0], [[0, 0, 1]])
    with pytest.raises(ValueError, match="points has shape"):
        WaypointTrajectory([0.0, 1.0], [[0, 0, 1]])
