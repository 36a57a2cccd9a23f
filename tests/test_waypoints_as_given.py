"""Waypoints flown as given (issue #12): the reference stays near the polyline, passes every
waypoint at its time, is C⁴, respects the speed and acceleration it is timed for, refuses yaw in
degrees; and the feasibility check names what a reference asks beyond the vehicle."""

import numpy as np
import pytest

import quadmppi as qm
from quadmppi.reference import WaypointTrajectory, load_trajectory
from quadmppi.reference.feasibility import check


def polyline_distance(P: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance of each point of P (n, 3) to the polyline through pts (m, 3)."""
    out = np.full(P.shape[0], np.inf)
    for A, B in zip(pts[:-1], pts[1:]):
        AB = B - A
        u = np.clip(((P - A) @ AB) / max(AB @ AB, 1e-300), 0.0, 1.0)
        out = np.minimum(out, np.linalg.norm(P - (A + u[:, None] * AB), axis=1))
    return out


SQUARE = np.array([[0, 0, 2], [6, 0, 2], [6, 6, 2], [0, 6, 2], [0, 0, 2]], dtype=float)


def test_square_stays_within_half_a_metre_of_its_polyline(tmp_path):
    path = tmp_path / "square.csv"
    path.write_text("t,x,y,z\n" + "".join(f"{2 * i},{p[0]},{p[1]},{p[2]}\n" for i, p in enumerate(SQUARE)))
    traj = load_trajectory(str(path))
    t = np.linspace(0.0, traj.period, 4001)
    p = traj.flat(t)[0]
    assert polyline_distance(p, SQUARE).max() <= 0.5
    assert np.allclose(traj.flat(np.arange(5) * 2.0)[0], SQUARE, atol=1e-9)  # every corner at its time
    assert traj.closed and traj.period == 8.0


def test_reference_is_c4_across_the_waypoints():
    traj = WaypointTrajectory([0.0, 1.0, 2.5, 3.0, 4.5], [[0, 0, 1], [2, 1, 1.5], [3, 3, 2], [3.5, 3.2, 2], [5, 2, 1]],
                              yaw=[0.0, 0.5, 1.0, 0.8, 0.2])
    eps = 1e-9
    whole = traj.flat(np.linspace(0.0, traj.period, 2001))
    for tk in traj.times[1:-1]:
        left, right = traj.flat(np.array([tk - eps])), traj.flat(np.array([tk + eps]))
        for k in range(5):  # p, v, a, j, s: no jump at the knot (on the scale of the whole reference)
            assert np.allclose(left[k], right[k], atol=1e-6 * np.abs(whole[k]).max()), k


def test_straight_run_of_waypoints_keeps_its_speed():
    # a point every 1.5 m, 0.5 s apart: 3 m/s through the interior waypoints, no acceleration between them
    x = np.arange(0.0, 15.01, 1.5)
    traj = WaypointTrajectory(np.arange(x.size) * 0.5, np.column_stack([x, np.zeros_like(x), np.full_like(x, 2.0)]))
    inner = np.linspace(traj.times[1], traj.times[-2], 300)
    _, v, a, *_ = traj.flat(inner)
    assert np.allclose(v[:, 0], 3.0, atol=1e-9) and np.abs(a).max() < 1e-8
    assert polyline_distance(traj.flat(np.linspace(0, traj.period, 500))[0],
                             np.column_stack([x, 0 * x, 0 * x + 2])).max() < 1e-9


def test_timed_waypoints_respect_the_speed_and_acceleration_limits(tmp_path):
    path = tmp_path / "untimed.csv"
    path.write_text("x,y,z\n" + "".join(f"{p[0]},{p[1]},{p[2]}\n" for p in SQUARE))
    traj = WaypointTrajectory.from_csv(path, speed=3.0, accel=4.0)
    t = np.linspace(0.0, traj.period, 6001)
    p, v, a, *_ = traj.flat(t)
    assert np.linalg.norm(v, axis=1).max() <= 3.0 * 1.01
    assert np.linalg.norm(a, axis=1).max() <= 4.0 * 1.01
    assert polyline_distance(p, SQUARE).max() <= 0.5
    assert np.allclose(traj.flat(traj.times)[0], SQUARE, atol=1e-9)  # every waypoint, in order
    with pytest.raises(ValueError, match="speed = 0"):
        WaypointTrajectory.timed(SQUARE, speed=0.0)


def test_yaw_in_degrees_is_refused_and_a_wrap_is_not(tmp_path):
    path = tmp_path / "deg.csv"
    path.write_text("t,x,y,z,yaw\n0,0,0,1,0\n2,2,0,1,90\n4,2,2,1,180\n")
    with pytest.raises(ValueError, match="radians"):
        load_trajectory(str(path))
    with pytest.raises(ValueError, match="degrees"):
        WaypointTrajectory([0, 1, 2], [[0, 0, 1], [1, 0, 1], [2, 0, 1]], yaw=[0.0, 5.0, 1.0])  # +5 then −4 rad
    WaypointTrajectory([0.0, 1.0], [[0, 0, 1], [0, 0, 1]], yaw=[3.1, -3.1])  # a wrap: accepted


def test_repeated_passes_of_a_closed_path():
    one = WaypointTrajectory(np.arange(5) * 2.0, SQUARE)
    three = one.repeated(3)
    assert three.period == pytest.approx(3 * one.period)
    t = np.linspace(0.0, three.period, 3001)
    assert polyline_distance(three.flat(t)[0], SQUARE).max() <= 0.5
    # the passes join without stopping at the start corner (a 90° corner is flown through, slower)
    v_join = np.linalg.norm(three.flat(np.array([one.period]))[1][0])
    assert 0.0 < v_join
    open_path = WaypointTrajectory([0, 1, 2], [[0, 0, 1], [1, 0, 1], [2, 0, 1]])
    with pytest.raises(ValueError, match="flown once"):
        open_path.repeated(2)


def test_feasibility_names_the_limit_where_and_by_how_much():
    fast = WaypointTrajectory([0.0, 0.5], [[0, 0, 2], [10, 0, 2]])  # 10 m in 0.5 s from rest to rest
    f = check(fast, qm.VehicleParams.paper_sim())
    assert not f.ok
    thrust = [p for p in f.problems if "collective thrust" in p][0]
    v = qm.VehicleParams.paper_sim()
    assert "at most 76.00 N" in thrust and " at t = " in thrust
    # the thrust asked is m ‖a + g e_z‖ at the worst sample: recompute it independently
    t = np.arange(0.0, 0.5 + 1e-9, 0.005)
    a = fast.flat(t)[2]
    worst = (v.mass * np.linalg.norm(a + [0, 0, v.gravity], axis=1)).max()
    assert f"needs collective thrust {worst:.2f} N" in thrust
    assert f.max_speed > 40.0
    for name in qm.trajectories.NAMES:  # the paper's trajectories are flyable on Table I's vehicle
        assert check(qm.trajectories.get(name), v).ok, name


def test_fly_does_not_pad_a_waypoint_path_with_hover():
    path = WaypointTrajectory([0.0, 2.0], [[0, 0, 2], [2, 0, 2]])
    with pytest.raises(ValueError, match="one pass"):
        qm.sim.fly(qm.SE3Controller(qm.VehicleParams.paper_sim()), path, loops=3)
    log = qm.sim.fly(qm.SE3Controller(qm.VehicleParams.paper_sim()), path, loops=1)
    assert log.duration_s == pytest.approx(path.period)  # the error covers the path, not hover after it
