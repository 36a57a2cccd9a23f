"""Moving obstacles: motions against their analytic positions, the TOML form and its errors,
the time-aware queries against independent geometry (the segment test against a dense
sampling of the true motion), the simulator's time-aware collision count, the FlightLog's
ess/temperature arrays, the animation and the three new built-in scenes."""
from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from quadmppi.reference import trajectories
from quadmppi.sim.flight import FlightLog, count_entries, fly
from quadmppi.world import (
    Cylinder, FieldError, PathMotion, PendulumMotion, Scene, SinusoidMotion, Sphere, VelocityMotion, moving,
    moving_centre, moving_clearance, moving_count, moving_segment_hit, scenes,
)

R = 0.25  # vehicle radius [m]
ROOT = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------- independent motion
def true_offset(m, t: float) -> np.ndarray:
    """o(t) from the definitions in docs/scenes.md, written out afresh."""
    if isinstance(m, VelocityMotion):
        return np.asarray(m.velocity) * t
    if isinstance(m, SinusoidMotion):
        return np.array([m.amplitude[i] * math.sin(2 * math.pi * m.frequency[i] * t + m.phase[i]) for i in range(3)])
    if isinstance(m, PendulumMotion):
        def q(tt):
            th = m.amplitude * math.sin(2 * math.pi * tt / m.period + m.phase)
            return np.asarray(m.pivot) + m.length * np.array(
                [math.sin(th) * math.cos(m.azimuth), math.sin(th) * math.sin(m.azimuth), -math.cos(th)])
        return q(t) - q(0.0)
    T = float(m.times[-1])
    if m.repeat == "loop":
        u = t % T
    elif m.repeat == "reverse":
        w = t % (2 * T)
        u = w if w <= T else 2 * T - w
    else:
        u = min(max(t, 0.0), T)
    return np.array([np.interp(u, m.times, m.points[:, i]) for i in range(3)])


def true_sd(o, t: float, p: np.ndarray) -> float:
    """Signed distance from p to obstacle o at time t."""
    off = true_offset(o.motion, t) if o.motion is not None else np.zeros(3)
    if isinstance(o, Sphere):
        return float(np.linalg.norm(p - (o.centre + off))) - o.radius
    a = math.hypot(p[0] - o.centre[0] - off[0], p[1] - o.centre[1] - off[1]) - o.radius
    z0, z1 = o.z_min + off[2], o.z_max + off[2]
    b = abs(p[2] - 0.5 * (z0 + z1)) - 0.5 * (z1 - z0)
    return math.hypot(max(a, 0.0), max(b, 0.0)) + min(max(a, b), 0.0)


@njit(cache=True)
def _kernel_queries(Mp, r, ts, pts, q1, centres, clr, seg):
    """The scalar functions compiled inside another kernel."""
    for i in range(pts.shape[0]):
        for j in range(moving_count(Mp)):
            x, y, z = moving_centre(Mp, j, ts[i])
            centres[i, j, 0], centres[i, j, 1], centres[i, j, 2] = x, y, z
        clr[i] = moving_clearance(Mp, r, ts[i], pts[i, 0], pts[i, 1], pts[i, 2])
        seg[i] = moving_segment_hit(Mp, r, ts[i], ts[i] + 0.1, pts[i, 0], pts[i, 1], pts[i, 2], q1[i, 0], q1[i, 1],
                                    q1[i, 2])


def kernel_centres(scene: Scene, t) -> np.ndarray:
    ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
    n, m = len(ts), len(scene.moving())
    out = np.empty((n, m, 3))
    _kernel_queries(scene.moving_packed(), scene.vehicle_radius, ts, np.zeros((n, 3)), np.zeros((n, 3)), out,
                    np.empty(n), np.empty(n, np.bool_))
    return out


# ---------------------------------------------------------------- motions
def test_every_motion_is_at_its_analytic_position():
    s = Scene(spheres=(
        Sphere([1.0, 2.0, 3.0], 0.4, motion=VelocityMotion([1.0, -2.0, 0.5])),
        Sphere([0.0, 0.0, 3.0], 0.4, motion=SinusoidMotion([1.0, 0.0, 2.0], [0.5, 1.0, 0.25], [0.0, 0.0, math.pi / 2])),
        Sphere(None, 0.4, motion=PendulumMotion([0.0, 0.0, 5.0], 2.0, 0.4, 2.0, azimuth=math.pi / 2)),
        Sphere([0.0, 0.0, 0.0], 0.4, motion=PathMotion([0, 1, 3], [[0, 0, 0], [2, 0, 0], [2, 2, 0]])),
    ), cylinders=(Cylinder([1.0, 1.0], 0.3, z_max=4.0, z_min=1.0, motion=VelocityMotion([0.0, 1.0, -0.5])),))
    th = 0.4
    expect = {  # t -> rows: velocity, sinusoid, pendulum, path (hold), cylinder (axis, mid-height)
        0.5: [[1.5, 1.0, 3.25], [1.0, 0.0, 3.0 + 2 * math.cos(math.pi / 4)],
              [0, 2 * math.sin(th), 5 - 2 * math.cos(th)], [1.0, 0.0, 0.0], [1.0, 1.5, 2.25]],
        1.0: [[2.0, 0.0, 3.5], [0.0, 0.0, 3.0], [0.0, 0.0, 3.0], [2.0, 0.0, 0.0], [1.0, 2.0, 2.0]],
        1.5: [[2.5, -1.0, 3.75], [-1.0, 0.0, 3.0 - 2 * math.cos(math.pi / 4)],
              [0, -2 * math.sin(th), 5 - 2 * math.cos(th)], [2.0, 0.5, 0.0], [1.0, 2.5, 1.75]],
        2.0: [[3.0, -2.0, 4.0], [0.0, 0.0, 3.0 - 2.0], [0.0, 0.0, 3.0], [2.0, 1.0, 0.0], [1.0, 3.0, 1.5]],
        7.0: [[8.0, -12.0, 6.5], [0.0, 0.0, 3.0 + 2.0 * math.sin(7 * math.pi / 2 + math.pi / 2)], [0.0, 0.0, 3.0],
              [2.0, 2.0, 0.0], [1.0, 8.0, -1.0]],
    }
    assert s.spheres[2].centre.tolist() == pytest.approx([0.0, 0.0, 3.0])  # the bob at t = 0, derived
    for t, rows in expect.items():
        rows = np.array(rows, dtype=float)
        np.testing.assert_allclose(kernel_centres(s, t)[0], rows, atol=1e-12)
        host = [o.centre_at(t) for o in s.spheres] + [np.array([*s.cylinders[0].at(t).centre, 2.5 - 0.5 * t])]
        np.testing.assert_allclose(host, rows, atol=1e-12)
        snap = s.obstacles_at(t)
        assert not snap.has_moving
        np.testing.assert_allclose([o.centre for o in snap.spheres], rows[:4], atol=1e-12)
        c = snap.cylinders[0]
        assert (c.z_min, c.z_max) == pytest.approx((1.0 - 0.5 * t, 4.0 - 0.5 * t))


@pytest.mark.parametrize("repeat, cases", [
    ("loop", {0.5: 0.5, 3.5: 0.5, 7.25: 1.25, -0.5: 2.5, 3.0: 0.0}),
    ("reverse", {0.5: 0.5, 3.5: 2.5, 4.0: 2.0, 5.5: 0.5, 6.0: 0.0, 6.75: 0.75, -0.5: 0.5}),
    ("hold", {0.5: 0.5, 2.5: 2.5, 3.0: 3.0, 10.0: 3.0, -4.0: 0.0}),
])
def test_path_repeat_modes(repeat, cases):
    # a closed triangle 0 → (1,0,0) → (1,1,0) → 0 over T = 3 s; cases: t -> the time on it
    pts = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0]]
    on = {0.0: [0, 0, 0], 0.5: [0.5, 0, 0], 1.25: [1, 0.25, 0], 2.0: [1, 1, 0], 2.5: [0.5, 0.5, 0], 3.0: [0, 0, 0],
          0.75: [0.75, 0, 0]}
    s = Scene(spheres=(Sphere([0, 0, 3], 0.3, motion=PathMotion([0, 1, 2, 3], pts, repeat)),))
    for t, u in cases.items():
        want = np.array(on[u]) + [0, 0, 3]
        np.testing.assert_allclose(s.spheres[0].centre_at(t), want, atol=1e-12)
        np.testing.assert_allclose(kernel_centres(s, t)[0, 0], want, atol=1e-12)


# ---------------------------------------------------------------- TOML
EVERY = """
name = "every"
trajectory = "line"
vehicle_radius = 0.3

[[obstacles.sphere]]
centre = [1, 2, 3]
radius = 0.5
motion = { type = "velocity", velocity = [1, 0, -0.5] }

[[obstacles.sphere]]
centre = [0, 0, 3]
radius = 0.4

[[obstacles.sphere]]
radius = 0.4
motion = { type = "pendulum", pivot = [0, 0, 6], length = 3, amplitude = 0.5, period = 3.5, azimuth = 0.3, phase = 0.1 }

[[obstacles.sphere]]
centre = [0, 2, 3]
radius = 0.45
motion = { type = "sinusoid", amplitude = [1, 0, 0.5], frequency = 0.5 }

[[obstacles.cylinder]]
centre = [2, 2]
radius = 0.3
z_max = 6
motion = { type = "path", times = [0, 1, 2.5], points = [[0, 0, 0], [1, 0, 0.5], [0, 0, 0]], repeat = "loop" }

[[obstacles.cylinder]]
centre = [-2, 2]
radius = 0.3
z_max = 6
motion = { type = "sinusoid", amplitude = [0, 1, 0], frequency = [0.2, 0.3, 0.4], phase = [0.1, 0.2, 0.3] }

[[obstacles.cylinder]]
centre = [5, 5]
radius = 0.35
z_max = 6

[[obstacles.box]]
centre = [0, -3, 1]
half_extents = [1, 0.5, 1]
"""


@pytest.mark.parametrize("name", ["every", "crossing", "swinging"])
def test_toml_round_trip_with_motion(name, tmp_path):
    s = Scene.from_toml(EVERY, "every.toml") if name == "every" else scenes.get(name)
    s.save(tmp_path / "s.toml")
    t = Scene.load(tmp_path / "s.toml")
    assert t.to_toml() == s.to_toml()
    assert t.has_moving and len(t.moving()) == len(s.moving())
    for a, b in zip((*s.packed(), *s.moving_packed()), (*t.packed(), *t.moving_packed())):
        np.testing.assert_array_equal(a, b)
    times = np.linspace(-3, 20, 97)
    np.testing.assert_array_equal(kernel_centres(s, times), kernel_centres(t, times))
    # replace keeps the motions and validates again
    u = s.replace(vehicle_radius=0.4)
    np.testing.assert_array_equal(u.moving_packed()[0], s.moving_packed()[0])
    p = [0.0, 0.0, 3.0]
    assert u.clearance(p, 1.0) == pytest.approx(s.clearance(p, 1.0) - (0.4 - s.vehicle_radius))


def test_moving_packed_layout():
    s = Scene.from_toml(EVERY)
    M, K = s.moving_packed()
    assert M.shape == (5, moving.MOVING_COLS) and K.shape == (3, moving.KNOT_COLS)
    assert all(a.dtype == np.float64 and a.flags.c_contiguous and not a.flags.writeable for a in (M, K))
    assert M[:, moving.M_KIND].tolist() == [0, 0, 0, 1, 1]  # moving spheres, then moving cylinders
    assert M[:, moving.M_TYPE].tolist() == [moving.VELOCITY, moving.PENDULUM, moving.SINUSOID, moving.PATH,
                                            moving.SINUSOID]
    assert M[3, moving.M_HALF] == 3.0 and M[3, moving.M_CENTRE:moving.M_CENTRE + 3].tolist() == [2, 2, 3]
    assert M[3, moving.M_PARAM:moving.M_PARAM + 4].tolist() == [0, 3, moving.LOOP, 2.5]
    np.testing.assert_array_equal(K, [[0, 0, 0, 0], [1, 1, 0, 0.5], [2.5, 0, 0, 0]])
    # the static obstacles alone in packed(): one sphere, one cylinder, one box
    assert [a.shape[0] for a in s.packed()[1:4]] == [1, 1, 1]
    for a, b in zip(s.packed(), s.static().packed()):
        np.testing.assert_array_equal(a, b)
    for name in ("pillar", "line_walls", "forest"):
        M0, K0 = scenes.get(name).moving_packed()
        assert M0.shape == (0, moving.MOVING_COLS) and K0.shape == (0, moving.KNOT_COLS)


SPHERE = "[[obstacles.sphere]]\ncentre = [0, 0, 3]\nradius = 0.5\n"
BAD = {
    "velocity shape": ("motion = { type = \"velocity\", velocity = [1, 2] }",
                       r"obstacles\.sphere\[1\]\.motion\.velocity = \[1, 2\]: "
                       r"must be 3 finite numbers \[vx, vy, vz\] \[m/s\]"),
    "unknown type": ("motion = { type = \"spin\" }", r"obstacles\.sphere\[1\]\.motion\.type = 'spin': must be one of"),
    "missing type": ("motion = { velocity = [1, 2, 3] }", r"obstacles\.sphere\[1\]\.motion\.type: missing"),
    "unknown key": ("motion = { type = \"velocity\", velocity = [1, 2, 3], speed = 2 }",
                    r"obstacles\.sphere\[1\]\.motion\.speed: unknown field; expected one of type, velocity"),
    "missing key": ("motion = { type = \"sinusoid\", amplitude = [1, 0, 0] }",
                    r"obstacles\.sphere\[1\]\.motion\.frequency: missing"),
    "not a table": ("motion = 3", r"obstacles\.sphere\[1\]\.motion = 3: must be a table"),
    "times start": ("motion = { type = \"path\", times = [1, 2], points = [[0, 0, 0], [1, 0, 0]] }",
                    r"motion\.times = \[1, 2\]: must be 2 or more finite numbers, the first 0, strictly increasing"),
    "times order": ("motion = { type = \"path\", times = [0, 2, 2], points = [[0, 0, 0], [1, 0, 0], [0, 0, 0]] }",
                    r"motion\.times = \[0, 2, 2\]"),
    "points count": ("motion = { type = \"path\", times = [0, 1, 2], points = [[0, 0, 0], [1, 0, 0]] }",
                     r"motion\.points = .*: must be 3 offsets"),
    "point shape": ("motion = { type = \"path\", times = [0, 1], points = [[0, 0, 0], [1, 0]] }",
                    r"motion\.points\[1\] = \[1, 0\]: must be 3 finite numbers"),
    "repeat": ("motion = { type = \"path\", times = [0, 1], points = [[0, 0, 0], [1, 0, 0]], repeat = \"bounce\" }",
               r"motion\.repeat = 'bounce': must be \"loop\", \"reverse\" or \"hold\""),
    "open loop": ("motion = { type = \"path\", times = [0, 1], points = [[0, 0, 0], [1, 0, 0]], repeat = \"loop\" }",
                  r"motion\.points\[1\] = \[1\.0, 0\.0, 0\.0\]: must equal points\[0\]"),
    "frequency": ("motion = { type = \"sinusoid\", amplitude = [1, 0, 0], frequency = -1 }",
                  r"motion\.frequency = -1: must be a finite number or 3 finite numbers \[fx, fy, fz\] >= 0 \[Hz\]"),
    "phase shape": ("motion = { type = \"sinusoid\", amplitude = [1, 0, 0], frequency = 1, phase = [1, 2] }",
                    r"motion\.phase = \[1, 2\]: must be a finite number or 3"),
    "pendulum length": ("motion = { type = \"pendulum\", pivot = [0, 0, 5], length = 0, amplitude = 0.5, period = 2 }",
                        r"motion\.length = 0: must be a finite number > 0 \[m\]"),
    "pendulum amplitude": ("motion = { type = \"pendulum\", pivot = [0, 0, 5], length = 2, amplitude = 4, period = 2 }",
                           r"motion\.amplitude = 4: must be a finite number in \[0, π\] \[rad\]"),
    "pendulum centre": ("motion = { type = \"pendulum\", pivot = [0, 0, 5], length = 2, amplitude = 0.5, period = 2 }",
                        r"obstacles\.sphere\[1\]\.centre = \[0\.0, 0\.0, 2\.5\]: must be the pendulum's bob at t = 0, "
                        r"\[0\.0, 0\.0, 3\.0\]"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_motion_names_the_field(case, tmp_path):
    line, pattern = BAD[case]
    sphere = SPHERE.replace("[0, 0, 3]", "[0, 0, 2.5]") if case == "pendulum centre" else SPHERE
    path = tmp_path / "bad.toml"
    path.write_text(SPHERE + "\n" + sphere + line + "\n")
    with pytest.raises(ValueError) as e:
        Scene.load(path)
    msg = str(e.value)
    assert msg.startswith(f"scene {str(path)!r}: "), msg
    assert re.search(pattern, msg), msg


def test_centre_required_unless_pendulum_and_python_validation():
    with pytest.raises(ValueError, match=r"obstacles\.sphere\[0\]\.centre: missing"):
        Scene.from_toml("[[obstacles.sphere]]\nradius = 1\nmotion = { type = \"velocity\", velocity = [1, 0, 0] }\n")
    with pytest.raises(FieldError, match=r"motion = 'fast': must be a VelocityMotion"):
        Sphere([0, 0, 0], 1.0, motion="fast")
    with pytest.raises(FieldError, match=r"velocity = \[1, 2\]"):
        VelocityMotion([1, 2])
    with pytest.raises(FieldError, match=r"cylinder\[0\]\.motion\.amplitude"):
        Scene.from_toml("[[obstacles.cylinder]]\ncentre = [0, 0]\nradius = 1\nz_max = 2\n"
                        "motion = { type = \"sinusoid\", amplitude = 1, frequency = 1 }\n")
    # a pendulum sphere given its centre stores the exact bob position
    m = PendulumMotion([0, 0, 5], 2.0, 0.5, 2.0, phase=0.3)
    assert np.array_equal(Sphere(m.bob0 + 1e-8, 0.3, motion=m).centre, m.bob0)


# ---------------------------------------------------------------- host queries
def random_scene(rng, n=6) -> Scene:
    """n moving obstacles of random kinds (every kind of motion on spheres and cylinders)."""
    sph, cyl = [], []
    for k in range(n):
        kind = int(rng.integers(4)) if n < 4 else k % 4
        if kind == 0:
            m = VelocityMotion(rng.uniform(-3, 3, 3))
        elif kind == 1:
            m = SinusoidMotion(rng.uniform(-2, 2, 3), rng.uniform(0.1, 1.0, 3), rng.uniform(-3, 3, 3))
        elif kind == 2:
            m = PendulumMotion(rng.uniform(-2, 2, 3) + [0, 0, 5], rng.uniform(1, 4), rng.uniform(0.1, 1.2),
                               rng.uniform(1, 4), azimuth=rng.uniform(-3, 3), phase=rng.uniform(-3, 3))
        else:
            times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 1.0, 3))])
            pts = rng.uniform(-2, 2, (4, 3))
            rep = ("loop", "reverse", "hold")[int(rng.integers(3))]
            if rep == "loop":
                pts[-1] = pts[0]
            m = PathMotion(times, pts, rep)
        if rng.uniform() < 0.5:
            c = None if isinstance(m, PendulumMotion) else rng.uniform(-2, 2, 3) + [0, 0, 3]
            sph.append(Sphere(c, rng.uniform(0.2, 0.8), motion=m))
        else:
            z0 = rng.uniform(0, 3)
            cyl.append(Cylinder(rng.uniform(-2, 2, 2), rng.uniform(0.2, 0.8), z_max=z0 + rng.uniform(0.5, 4), z_min=z0,
                                motion=m))
    return Scene(spheres=tuple(sph), cylinders=tuple(cyl), vehicle_radius=R)


def test_clearance_and_collision_are_exact_at_time_t():
    rng = np.random.default_rng(3)
    s = random_scene(rng)
    p = rng.uniform([-5, -5, 0], [5, 5, 7], (400, 3))
    t = rng.uniform(-2, 12, 400)
    want = np.array([min(true_sd(o, ti, pi) for o in s.moving()) - R for pi, ti in zip(p, t)])
    got = s.clearance(p, t)
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert np.array_equal(s.collides(p, t), want <= 0)
    assert (want <= 0).any() and (want > 0).any()
    clr = np.empty(400)
    _kernel_queries(s.moving_packed(), R, t, p, p, np.empty((400, len(s.moving()), 3)), clr, np.empty(400, np.bool_))
    np.testing.assert_allclose(clr, want, atol=1e-9)
    # the snapshot at one time answers the same as the moving scene at that time
    np.testing.assert_allclose(s.obstacles_at(1.7).clearance(p), s.clearance(p, 1.7), atol=1e-12)


def test_time_is_required_broadcast_and_ignored_when_static():
    s = Scene(spheres=(Sphere([0, -3, 3], 0.3, motion=VelocityMotion([0, 3, 0])), Sphere([5, 0, 3], 0.3)), name="m")
    for call in (lambda: s.collides([0, 0, 3]), lambda: s.clearance([[0, 0, 3]]),
                 lambda: s.segment_collides([0, 0, 3], [1, 0, 3], t0=0.0)):
        with pytest.raises(ValueError, match=r"scene 'm' has moving obstacles: pass the time t"):
            call()
    # one point at many times: the ball passes (0, 0, 3) at t = 1 s
    t = np.linspace(0, 2, 201)
    hit = s.collides([0.0, 0.0, 3.0], t)
    assert hit.shape == (201,) and count_entries(hit) == 1
    np.testing.assert_allclose(t[hit][[0, -1]], [1 - 0.55 / 3, 1 + 0.55 / 3], atol=0.011)
    assert s.clearance([[0, 0, 3], [5, 0, 3]], 1.0).tolist() == pytest.approx([-0.55, -0.55])
    assert s.clearance(np.zeros((2, 4, 3)), np.zeros(4)).shape == (2, 4)
    # a segment across the ball's way: free before it arrives, hit while it passes
    seg = s.segment_collides([[-1, 0, 3]] * 3, [[1, 0, 3]] * 3, [0.0, 0.9, 2.0], [0.1, 1.0, 2.1])
    assert seg.tolist() == [False, True, False]
    # static scenes ignore t
    st = scenes.get("line_walls")
    p = np.random.default_rng(0).uniform(-6, 6, (100, 3))
    assert np.array_equal(st.collides(p, t=5.0), st.collides(p)) and not st.has_moving
    assert st.static() is st and st.obstacles_at(3.0) is st
    np.testing.assert_array_equal(st.segment_collides(p, p[::-1], 0.0, 1.0), st.segment_collides(p, p[::-1]))


def test_non_finite_input_is_a_hit():
    s = Scene(spheres=(Sphere([0, 0, 3], 0.3, motion=VelocityMotion([1, 0, 0])),))
    assert s.collides([np.nan, 0, 0], 0.0) and s.collides([0, 0, 0], np.inf)
    assert np.isnan(s.clearance([0, 0, np.inf], 0.0))
    assert s.segment_collides([0, 0, 0], [1, 0, 0], 0.0, np.nan)
    assert not s.segment_collides([10, 10, 0], [11, 10, 0], 0.0, 0.1)


def test_segment_never_misses_a_contact_of_the_true_motion():
    rng = np.random.default_rng(11)
    n_cases, misses, contacts, hits, loose = 300, 0, 0, 0, 0
    s_dense = np.linspace(0.0, 1.0, 1201)
    for case in range(n_cases):
        s = random_scene(rng, n=1)
        (o,) = s.moving()
        t0 = rng.uniform(-1, 8)
        dt = rng.choice([0.02, 0.1, 0.3, 1.0, 3.0])
        mid = t0 + dt * rng.uniform(0, 1)
        c = o.centre_at(mid) if isinstance(o, Sphere) else np.array([*o.at(mid).centre, 0.5 * (o.z_min + o.z_max)])
        p0 = c + rng.normal(scale=1.2, size=3)
        p1 = c + rng.normal(scale=1.2, size=3)
        hit = bool(s.segment_collides(p0, p1, t0, t0 + dt))
        vehicle = p0 + np.multiply.outer(s_dense, p1 - p0)
        dense = min(true_sd(o, t0 + u * dt, q) for u, q in zip(s_dense, vehicle)) - R
        if dense <= 0:
            contacts += 1
            misses += not hit
        hits += hit
        # not blindly conservative: a hit needs the dense path within the stated slack
        m = o.motion
        slack = min(m.accel_bound() * dt * dt / 8, m.span()) + (math.sqrt(2) - 1) * R + 1e-6
        rel = vehicle - np.array([true_offset(m, t0 + u * dt) for u in s_dense])
        step = np.linalg.norm(np.diff(rel, axis=0), axis=1).max()  # the dense check's resolution
        loose += hit and dense > slack + step
    assert misses == 0, f"{misses} of {contacts} contacts missed"
    assert contacts > 60 and hits < n_cases - 60 and loose == 0


# ---------------------------------------------------------------- simulator
class _Diagnostics:
    """A hover controller with MPPI's diagnostics."""

    name = "hover-diag"

    def __init__(self):
        from quadmppi.baselines.se3 import SE3Controller

        self.inner = SE3Controller()
        self.last_ess, self.last_lambda = math.nan, math.nan

    def reset(self, state=None, t=0.0):
        self.inner.reset(state, t)

    def step(self, t, state, trajectory):
        self.last_ess, self.last_lambda = 100.0 + t, 0.5 * t
        return self.inner.step(t, state, trajectory)


@pytest.mark.filterwarnings("ignore::quadmppi.sim.flight.SceneWarning")  # blind on purpose: the warning is tested in test_provenance
def test_simulator_counts_a_ball_crossing_a_hovering_drone():
    from quadmppi.baselines.se3 import SE3Controller
    from quadmppi.reference.waypoints import WaypointTrajectory

    hover = WaypointTrajectory([0.0, 2.0], [[0, 0, 3], [0, 0, 3]], name="hover")
    ball = Sphere([0.0, -3.0, 3.0], 0.3, motion=VelocityMotion([0.0, 3.0, 0.0]))  # over (0, 0, 3) at t = 1 s
    scene = Scene(spheres=(ball,), name="ball")
    log = fly(SE3Controller(), hover, loops=1, scene=scene)
    assert np.abs(log.state[:, :3] - [0, 0, 3]).max() < 0.01  # it hovered
    assert log.collisions == 1 and log.min_clearance == pytest.approx(-0.55, abs=2e-3)
    # counted at the true times: the ball where it is at t = 0 or at the end misses the drone
    assert not scene.obstacles_at(0.0).collides(log.state[:, :3]).any()
    assert not scene.obstacles_at(2.0).collides(log.state[:, :3]).any()
    # a ball that arrives after the flight: no collision, clearance at its closest (the end)
    late = scene.replace(spheres=(Sphere([0.0, -9.0, 3.0], 0.3, motion=VelocityMotion([0.0, 3.0, 0.0])),))
    log2 = fly(_Diagnostics(), hover, loops=1, scene=late)
    assert log2.collisions == 0 and log2.min_clearance == pytest.approx(3.0 - 0.55, abs=1e-2)
    # diagnostics: NaN without them, the controller's values after each step with them
    assert np.isnan(log.ess).all() and np.isnan(log.temperature).all() and log.ess.shape == (200,)
    np.testing.assert_allclose(log2.ess, 100.0 + log2.t)
    np.testing.assert_allclose(log2.temperature, 0.5 * log2.t)
    # a static scene is checked as before; a start inside one of its obstacles is refused
    st = fly(SE3Controller(), hover, loops=1, scene=scene.obstacles_at(0.0))
    assert st.collisions == 0 and st.min_clearance == pytest.approx(3.0 - 0.55, abs=2e-3)
    with pytest.raises(ValueError, match="starts in collision"):
        fly(SE3Controller(), hover, loops=1, scene=scene.obstacles_at(1.0))


class _Recorder:
    """A scene that records what the simulator asks."""

    has_moving = True

    def __init__(self, scene):
        self.scene, self.calls = scene, []

    def collides(self, points, t=None):
        self.calls.append(("collides", np.array(points), np.array(t)))
        return self.scene.collides(points, t)

    def clearance(self, points, t=None):
        self.calls.append(("clearance", np.array(points), np.array(t)))
        return self.scene.clearance(points, t)


@pytest.mark.filterwarnings("ignore::quadmppi.sim.flight.SceneWarning")  # blind on purpose: the warning is tested in test_provenance
def test_simulator_asks_at_the_true_time_of_every_plant_step():
    from quadmppi.baselines.se3 import SE3Controller
    from quadmppi.reference.waypoints import WaypointTrajectory
    from quadmppi.sim.plant import PlantParams

    line = WaypointTrajectory([0.0, 0.5], [[0, 0, 3], [1, 0, 3]], name="short")
    rec = _Recorder(Scene(spheres=(Sphere([0.0, -3.0, 3.0], 0.3, motion=VelocityMotion([0.0, 3.0, 0.0])),)))
    log = fly(SE3Controller(), line, loops=1, scene=rec, plant=PlantParams(dt=0.002))
    assert [c[0] for c in rec.calls] == ["collides", "collides", "clearance"]  # the start (t = 0), then the path
    np.testing.assert_allclose(rec.calls[0][1], [[0, 0, 3]], atol=1e-12)
    np.testing.assert_array_equal(rec.calls[0][2], [0.0])
    _, pts, t = rec.calls[1]
    np.testing.assert_allclose(t, 0.002 * np.arange(1, 251), rtol=0, atol=1e-12)  # t_k + (i + 1) plant dt
    np.testing.assert_array_equal(rec.calls[2][2], t)
    np.testing.assert_allclose(pts[4::5], np.r_[log.state[1:, :3], [pts[-1]]], atol=1e-12)  # period ends: the log


def test_ess_and_temperature_round_trip(tmp_path):
    n = 7
    rng = np.random.default_rng(1)
    kw = dict(t=np.arange(n) * 0.01, state=rng.normal(size=(n, 13)), reference=rng.normal(size=(n, 13)),
              command=rng.normal(size=(n, 4)), compute_time=rng.uniform(size=n), trajectory="line", controller="mppi",
              loops=1, period=3.9, diverged=False, wall_time=0.5, collisions=2, min_clearance=-0.1)
    log = FlightLog(**kw, ess=rng.uniform(1, 900, n), temperature=np.r_[np.full(n - 1, 0.1), np.nan])
    back = FlightLog.load(log.save(tmp_path / "log.npz"))
    assert back == log
    np.testing.assert_array_equal(back.ess, log.ess)
    np.testing.assert_array_equal(back.temperature, log.temperature)
    assert back != log.replace(ess=log.ess + 1)
    # a log written before the arrays existed loads with NaN
    with np.load(tmp_path / "log.npz") as z:
        old = {k: z[k] for k in z.files if k not in ("ess", "temperature")}
    np.savez(tmp_path / "old.npz", **old)
    prev = FlightLog.load(tmp_path / "old.npz")
    assert prev.ess.shape == (n,) and np.isnan(prev.ess).all() and np.isnan(prev.temperature).all()
    with pytest.raises(ValueError, match=r"ess: shape"):
        FlightLog(**kw, ess=np.zeros(n + 1))


# ---------------------------------------------------------------- animation
@pytest.mark.parametrize("view", ["top", "3d"])
def test_animate_scene_writes_a_gif(view, tmp_path):
    from PIL import Image

    from quadmppi.plots import animate_scene

    s = scenes.get("crossing")
    tr = trajectories.get(s.trajectory)
    t = np.arange(0, 1.0, 0.01)
    ref = tr.sample(t).state
    log = FlightLog(t=t, state=ref, reference=ref, command=np.zeros((len(t), 4)), compute_time=np.zeros(len(t)),
                    trajectory="line", controller="x", loops=1, period=tr.period, diverged=False, wall_time=1.0,
                    collisions=0)
    out = tmp_path / "sub" / "a.gif"
    animate_scene(s, log, out, t0=0.2, t1=0.6, fps=10, view=view)
    assert out.read_bytes()[:4] == b"GIF8" and out.stat().st_size > 1000
    with Image.open(out) as im:
        assert im.n_frames == 5
    assert [p.name for p in out.parent.iterdir()] == ["a.gif"]  # no temporary left behind


# ---------------------------------------------------------------- built-in scenes
def reference(s: Scene, periods: float = 2.0, dt: float = 1e-3):
    tr = trajectories.get(s.trajectory)
    t = np.arange(0.0, periods * tr.period, dt)
    return tr, t, tr.flat(t)[0]


def alone(o, r=R) -> Scene:
    return Scene(spheres=(o,) if isinstance(o, Sphere) else (), cylinders=(o,) if isinstance(o, Cylinder) else (),
                 vehicle_radius=r)


def test_crossing_balls_cross_the_reference_when_it_passes():
    s = scenes.get("crossing")
    tr, t, ref = reference(s)
    balls = s.moving()
    assert len(balls) >= 4 and len(s.moving()) == len(s.spheres) and all(0.3 <= b.radius <= 0.5 for b in balls)
    first = t < tr.period
    for b in balls:
        c = alone(b).clearance(ref, t)
        assert count_entries(c[first] <= 0) >= 1 and count_entries(c[~first] <= 0) >= 1  # every period
        # it moves across the line (along y or z), at 3-5 m/s where it crosses
        ct = b.centre_at(t)
        v = np.linalg.norm(np.gradient(ct, t, axis=0), axis=1)
        on = np.hypot(ct[:, 1], ct[:, 2] - 3.0) < 0.05
        assert on.any() and np.all((v[on] > 3.0) & (v[on] < 5.0))
        assert np.ptp(ct[:, 0]) == 0.0
    # no two balls within 2 m of each other (surface to surface) while one of them is on the path
    C = np.stack([b.centre_at(t) for b in balls])
    for i, b in enumerate(balls):
        on = np.hypot(C[i, :, 1], C[i, :, 2] - 3.0) <= b.radius + R
        for j, o in enumerate(balls):
            if j != i:
                assert (np.linalg.norm(C[i, on] - C[j, on], axis=1) - b.radius - o.radius).min() >= 2.0
    assert s.clearance(ref[0], 0.0) > 1.0


def test_swinging_pendulums_meet_the_reference_every_loop():
    s = scenes.get("swinging")
    tr, t, ref = reference(s, periods=3.0)
    assert s.trajectory == "circle" and 1 <= len(s.moving()) <= 2
    for b in s.moving():
        assert isinstance(b.motion, PendulumMotion) and 0.4 <= b.radius <= 0.6
        c = alone(b).clearance(ref, t)
        for k in range(3):
            loop = (t >= k * tr.period) & (t < (k + 1) * tr.period)
            assert count_entries(c[loop] <= 0) >= 1
        # the bob swings through the path's height, below its pivot
        q = b.centre_at(t)
        assert q[:, 2].min() == pytest.approx(3.0, abs=1e-5) and (q[:, 2] < b.motion.pivot[2]).all()


def _make_forest():
    spec = importlib.util.spec_from_file_location("make_forest", ROOT / "benchmarks" / "make_forest.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_forest_is_flyable_and_regenerates():
    s = scenes.get("forest")
    tr, t, ref = reference(s, periods=1.0)
    cyl = s.cylinders
    assert s.trajectory == "eight" and len(cyl) >= 120 and not s.has_moving and not s.spheres
    assert all(0.2 <= c.radius <= 0.4 and c.z_min <= 0.0 and c.z_max >= 8.0 for c in cyl)
    clr = np.array([alone(c).clearance(ref).min() for c in cyl])
    on = np.flatnonzero(clr <= 0)
    assert 4 <= len(on) <= 6 and np.all(clr[clr > 0] >= 0.45)
    xy = np.array([c.centre for c in cyl])
    rad = np.array([c.radius for c in cyl])
    for i in on:
        gap = np.linalg.norm(xy - xy[i], axis=1) - rad - rad[i]
        gap[i] = np.inf
        assert gap.min() >= 2.5
        assert np.min(np.linalg.norm(ref[:, :2] - xy[i], axis=1)) < 0.01  # right on the path
    # both sides of the path: pillars to the left and to the right of the direction of flight
    v = tr.flat(t)[1][:, :2]
    near = np.array([np.argmin(np.linalg.norm(ref[:, :2] - q, axis=1)) for q in xy])
    d = xy - ref[near, :2]
    side = np.sign(v[near, 0] * d[:, 1] - v[near, 1] * d[:, 0])
    assert (side > 0).sum() >= 40 and (side < 0).sum() >= 40
    mf = _make_forest()
    pillars = mf.generate(mf.SEED)
    assert mf.to_toml(pillars, mf.SEED, tr.period) == scenes.path("forest").read_text(encoding="utf-8")


def test_chord_apart_proves_no_hit_and_clearance_beyond_the_distance():
    """The CPU kernel's broad phase (`moving.chord_apart`): where it says a chord is apart from a
    box at distance d, no motion inside the box hits the obstacle (`chord_hit`) and the clearance
    at any point of the box (`chord_clearance`) exceeds d − r; and it does say so for far boxes."""
    from quadmppi.world.moving import QCOLS, chord_apart, chord_clearance, chord_hit, moving_chords

    rng = np.random.default_rng(5)
    apart = near = 0
    for case in range(60):
        s = random_scene(rng, n=3)
        Mp = s.moving_packed()
        N, dt = 6, float(rng.choice([0.02, 0.1, 0.3]))
        Q = np.zeros((N, Mp[0].shape[0], QCOLS))
        moving_chords(Mp, rng.uniform(-1, 5), dt, N, Q)
        for _ in range(20):
            lo = rng.uniform(-4, 4, 3) + [0, 0, 2]
            hi = lo + rng.uniform(0, 2.5, 3)
            j, i = int(rng.integers(N)), int(rng.integers(Q.shape[1]))
            d = R + rng.uniform(0, 0.5)
            if not chord_apart(Q, j, i, d, *lo, *hi):
                near += 1
                continue
            apart += 1
            one = np.ascontiguousarray(Q[:, i:i + 1])
            for p0, p1 in zip(rng.uniform(lo, hi, (30, 3)), rng.uniform(lo, hi, (30, 3))):
                assert not chord_hit(one, j, R, *p0, *p1)
                assert chord_clearance(one, j, R, *p1) > d - R
    assert apart > 100 and near > 100

