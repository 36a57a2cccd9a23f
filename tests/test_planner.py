"""The global guide (quadmppi.planning): A*, repairs of the obstacle scenes' references, the service."""
import math
import threading
import time

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from quadmppi import trajectories
from quadmppi.planning import GlobalGuide, GuideParams, GuideService, RepairedTrajectory, astar
from quadmppi.planning.astar import neighbour_offsets
from quadmppi.world import Scene, Wall, load_scene

SCENES = ("pillar", "slanted_circle_pillars", "line_walls")


def _lateral(v, a):
    sp = np.linalg.norm(v, axis=1)
    return np.linalg.norm(np.cross(v, a), axis=1) / np.maximum(sp, 0.5)


@pytest.fixture(scope="module")
def repaired():
    """scene name -> (scene, base, guide, repair of one whole period, RepairedTrajectory)."""
    out = {}
    for name in SCENES:
        scene = load_scene(name)
        base = trajectories.get(scene.trajectory)
        guide = GlobalGuide(scene)
        r = guide.repair(base, 0.0, base.period)
        out[name] = (scene, base, guide, r, RepairedTrajectory(base, r))
    return out


def _inside(t, detours, period):
    """Times inside a detour, worked out from the detour spans alone (phase, mod period)."""
    m = np.zeros(t.shape, dtype=bool)
    for d in detours:
        u = np.mod(t - d.ts, period)
        m |= u <= d.te - d.ts
    return m


# ---------------------------------------------------------------- A*
def _graph(free, cost, res):
    """The same 26-connected graph as a sparse matrix, for scipy's Dijkstra."""
    shape = free.shape
    idx = np.arange(free.size).reshape(shape)
    rows, cols, w = [], [], []
    for di, dj, dk in neighbour_offsets():
        src = [slice(max(0, -d), n - max(0, d)) for d, n in zip((di, dj, dk), shape)]
        dst = [slice(max(0, d), n - max(0, -d)) for d, n in zip((di, dj, dk), shape)]
        ok = free[tuple(src)] & free[tuple(dst)]
        length = res * math.sqrt(di * di + dj * dj + dk * dk)
        rows.append(idx[tuple(src)][ok])
        cols.append(idx[tuple(dst)][ok])
        w.append(length * (1.0 + 0.5 * (cost[tuple(src)][ok] + cost[tuple(dst)][ok])))
    n = free.size
    return coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_astar_finds_the_shortest_path_of_a_brute_force_dijkstra(seed):
    rng = np.random.default_rng(seed)
    shape, res = (9, 7, 6), 0.2
    free = rng.random(shape) > 0.3
    cost = rng.random(shape) * 3.0
    start, goal = (0, 0, 0), (8, 6, 5)
    free[start] = free[goal] = True
    dist = dijkstra(_graph(free, cost, res), indices=np.ravel_multi_index(start, shape))
    best = dist[np.ravel_multi_index(goal, shape)]
    path, c, expanded = astar(free, cost, start, goal, res)
    if not np.isfinite(best):
        assert path.size == 0 and c == math.inf
        return
    assert c == pytest.approx(best, rel=1e-12)
    assert 0 < expanded <= free.sum()
    cells = np.stack(np.unravel_index(path, shape), axis=-1)
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    assert free[tuple(cells.T)].all()
    steps = np.diff(cells, axis=0)
    assert (np.abs(steps).max(axis=1) == 1).all()  # each step to one of the 26 neighbours
    lengths = res * np.linalg.norm(steps, axis=1)
    fac = 1.0 + 0.5 * (cost[tuple(cells[:-1].T)] + cost[tuple(cells[1:].T)])
    assert (lengths * fac).sum() == pytest.approx(best, rel=1e-12)  # the path costs what A* reports


def test_astar_reports_no_path_when_the_goal_is_enclosed():
    shape = (9, 9, 9)
    free = np.ones(shape, dtype=bool)
    free[3:8, 3:8, 3:8] = False
    free[4:7, 4:7, 4:7] = True  # a hollow shell round the goal: free inside, unreachable
    cost = np.zeros(shape)
    path, c, _ = astar(free, cost, (0, 0, 0), (5, 5, 5), 0.1)
    assert path.size == 0 and c == math.inf
    free[3, 5, 5] = True  # one hole in the shell: now there is a way
    path, c, _ = astar(free, cost, (0, 0, 0), (5, 5, 5), 0.1)
    assert path.size > 0 and np.isfinite(c)
    path, c, _ = astar(free, cost, (4, 4, 4), (0, 0, 0), 0.1)  # start inside, goal outside
    assert path.size > 0
    free[0, 0, 0] = False  # a start that is not free
    path, c, _ = astar(free, cost, (0, 0, 0), (5, 5, 5), 0.1)
    assert path.size == 0 and c == math.inf


# ---------------------------------------------------------------- repairs of the scenes
@pytest.mark.parametrize("name", SCENES)
def test_repaired_reference_keeps_clear_where_the_base_collides(repaired, name):
    scene, base, guide, r, rt = repaired[name]
    t = np.arange(0.0, base.period, 0.002)  # ≤ 2.6 cm apart at 13 m/s
    assert scene.clearance(base.flat(t)[0]).min() < 0.0  # the reference itself runs into obstacles
    assert r.ok, r.summary()
    assert r.detours
    c = scene.clearance(rt.flat(t)[0])
    assert c.min() >= 0.5 * guide.params.clearance, r.summary()
    assert not scene.collides(rt.flat(t)[0]).any()
    # the curves' own bound, recomputed from the repaired reference
    p, v, a = rt.flat(t)[:3]
    assert _lateral(v, a).max() <= guide.params.max_lateral_accel + 1e-6
    jerk = np.linalg.norm(rt.flat(t)[3], axis=1)
    assert jerk.max() < 400.0  # no sharp turn at a join (the body-rate reference follows the jerk)
    for d in r.detours:
        assert d.note == "" and d.max_lateral_accel <= guide.params.max_lateral_accel
        assert 0.0 <= d.ts < base.period  # stored in phase
    for p_plot, d in zip(guide.path_for_plot(r), r.detours):
        assert np.isfinite(p_plot).all() and p_plot.shape[1] == 3
        np.testing.assert_allclose(p_plot[[0, -1]], base.flat(np.array([d.ts, d.te]))[0], atol=1e-9)
    assert max(s for _, _, s in r.searches) < 0.5  # each A* search (a leg on a ~1e5-cell grid) takes ms


@pytest.mark.parametrize("name", SCENES)
def test_repaired_reference_is_the_base_outside_detours_and_differs_inside(repaired, name):
    scene, base, guide, r, rt = repaired[name]
    t = np.arange(-base.period, 2.0 * base.period, 0.003)
    inside = _inside(t, r.detours, base.period)
    assert inside.any() and not inside.all()
    got, want = rt.flat(t), base.flat(t)
    for x, y in zip(got, want):
        assert np.array_equal(x[~inside], y[~inside])
    for x, y in zip(got[5:], want[5:]):  # yaw, yaw rate, yaw acceleration follow the base everywhere
        assert np.array_equal(x, y)
    assert np.abs(got[0][inside] - want[0][inside]).max() > 0.3  # the detours do move the path


@pytest.mark.parametrize("name", SCENES)
def test_position_velocity_acceleration_are_continuous_at_the_detour_ends(repaired, name):
    scene, base, guide, r, rt = repaired[name]
    h = 1e-4
    for d in r.detours:
        for te in (d.ts, d.te, d.ts + base.period, d.te + 2 * base.period):
            t = te + np.array([-h, 0.0, h])
            p, v, a = rt.flat(t)[:3]
            # across the join the derivatives of p and v match v and a (central differences), and
            # one-sided differences agree: no jump in p, v or a
            np.testing.assert_allclose((p[2] - p[0]) / (2 * h), v[1], atol=2e-3)
            np.testing.assert_allclose((v[2] - v[0]) / (2 * h), a[1], atol=2e-2)
            np.testing.assert_allclose((p[1] - p[0]) / h, (p[2] - p[1]) / h, atol=0.05)
            np.testing.assert_allclose((v[1] - v[0]) / h, (v[2] - v[1]) / h, atol=0.5)
            eps = 1e-9
            q = rt.flat(te + np.array([-eps, eps]))
            for x, tol in zip(q[:3], (1e-6, 1e-6, 1e-5)):
                assert np.abs(x[1] - x[0]).max() < tol


@pytest.mark.parametrize("name", SCENES)
def test_detour_speed_follows_the_reference_speed_times_the_length_ratio(repaired, name):
    scene, base, guide, r, rt = repaired[name]
    for d in r.detours:
        assert d.legs and d.legs[0].t0 == d.ts and d.legs[-1].t1 == d.te
        assert sum(g.length for g in d.legs) == pytest.approx(d.length)
        assert 0.7 < d.length / d.ref_length < 1.5
        t = np.linspace(d.ts, d.te, 3000)
        vd = np.linalg.norm(d.flat(t)[1], axis=1)
        vr = np.linalg.norm(base.flat(t)[1], axis=1)
        for g in d.legs:
            m = (t >= g.t0) & (t <= g.t1) & (vr > 1.0)
            ratio = vd[m] / (g.ratio * vr[m])
            assert ratio.min() > 0.65 and ratio.max() < 1.35, (g, ratio.min(), ratio.max())


@pytest.mark.parametrize("name", SCENES)
def test_a_periodic_repair_repeats_every_period(repaired, name):
    scene, base, guide, r, rt = repaired[name]
    t = np.linspace(0.0, base.period, 2001)
    one = rt.flat(t)
    for k in (1, 3):
        other = rt.flat(t + k * base.period)
        for x, y in zip(one, other):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-8 * (1 + np.abs(x).max()))
    assert rt.period == base.period and rt.name == base.name + "+guide"


def test_repaired_trajectory_rejects_overlapping_detours(repaired):
    scene, base, guide, r, rt = repaired["pillar"]
    with pytest.raises(ValueError, match="overlap"):
        RepairedTrajectory(base, [r, r])
    shifted = r.gated(since=base.period)  # the same detours from the second loop on: still overlapping
    with pytest.raises(ValueError, match="overlap"):
        RepairedTrajectory(base, [r.gated(until=2 * base.period), shifted])
    ok = RepairedTrajectory(base, [r.gated(until=base.period), r.gated(since=base.period)])  # loop 1, then the rest
    t = np.linspace(0.0, 3 * base.period, 3001)
    for x, y in zip(ok.flat(t), rt.flat(t)):
        assert np.array_equal(x, y)


def test_a_stretch_that_cannot_be_repaired_is_recorded_not_raised():
    # A wall with no window right across the pillar line, far wider and higher than the grid's margin.
    scene = Scene(walls=(Wall(start=(2.0, -40.0), end=(2.0, 40.0), z_max=60.0),), name="closed")
    base = trajectories.get("pillar_line")
    r = GlobalGuide(scene).repair(base, 0.0, base.period)
    assert not r.ok and not r.detours
    assert len(r.failures) == 2 and all("no path" in f.reason for f in r.failures)
    rt = RepairedTrajectory(base, r)  # flies the base there
    t = np.linspace(0, base.period, 501)
    for x, y in zip(rt.flat(t), base.flat(t)):
        assert np.array_equal(x, y)


# ---------------------------------------------------------------- the service
def _run(svc, times):
    svc.start(float(times[0]))
    for t in times:
        svc.advance(float(t))
    svc.stop()
    return svc.trajectory()


@pytest.mark.parametrize("name, t0", [("slanted_circle_pillars", 0.0), ("line_walls", 2.5)])
def test_service_gives_the_direct_repair_over_the_same_windows(name, t0):
    scene = load_scene(name)
    base = trajectories.get(scene.trajectory)
    guide = GlobalGuide(scene)
    svc = GuideService(guide, base)
    got = _run(svc, np.arange(t0, t0 + 2.2 * base.period, 0.01))
    assert svc.done and svc.misses == 0
    L, n = svc.window, svc.phases
    windows = [a for a, _ in svc.history if a["claim"] == "start"]
    assert len(windows) == n  # one plan per phase of the loop, each window [k L, (k + 1) L)
    assert sorted(round(a["t0"] / L) % n for a in windows) == list(range(n))
    for a in windows:
        k = round(a["t0"] / L)
        assert a["t1"] == pytest.approx((k + 1) * L) and a["not_before"] == pytest.approx(k * L - 2.0)
        assert a["since"] == t0 and a.get("until", math.inf) == math.inf
    # the same calls made directly, in the same order, each keeping clear of the ones before
    reps = []
    for a, r in svc.history:
        reps.append(guide.repair(base, keep=reps, **a))
    want = RepairedTrajectory(base, reps)
    t = np.arange(t0 - 1.0, t0 + 3.0 * base.period, 0.003)
    for x, y in zip(got.flat(t), want.flat(t)):
        assert np.array_equal(x, y)
    assert sum(len(r.detours) for r in reps) >= 2
    # once a whole loop is planned nothing more is: a later time plans nothing
    k = svc.planned
    svc.advance(t0 + 5.0 * base.period)
    assert svc.planned == k and svc.done


@pytest.mark.parametrize("t0", [0.0, 2.5])
def test_service_repairs_the_first_loop_and_every_later_one(t0):
    # line_walls: at t = 0 the run starts between two passes that share one detour; at t = 2.5 s
    # inside that detour, whose window (of the loop before) no due window would plan
    scene = load_scene("line_walls")
    base = trajectories.get(scene.trajectory)
    guide = GlobalGuide(scene)
    svc = GuideService(guide, base).start(t0)
    with svc:
        for t in np.arange(t0, t0 + 2.5 * base.period, 0.01):
            ref = svc.trajectory(t)
    t = np.arange(t0, t0 + 2.5 * base.period, 0.002)
    assert scene.clearance(base.flat(t)[0]).min() < 0.0
    assert scene.clearance(ref.flat(t)[0]).min() >= 0.5 * guide.params.clearance
    for x, y in zip(ref.flat(np.array([t0]))[:4], base.flat(np.array([t0]))[:4]):  # it starts on the base
        assert np.abs(x - y).max() <= 1e-8 * (1.0 + np.abs(y).max())
    assert all(r.ok for r in svc.repairs) and svc.done


def test_service_with_wait_is_deterministic_whatever_the_thread_timing(monkeypatch):
    scene = load_scene("pillar")
    base = trajectories.get(scene.trajectory)
    guide = GlobalGuide(scene)
    a = _run(GuideService(guide, base), np.arange(0.0, 12.0, 0.01))
    slow = GlobalGuide(scene)
    plain = slow.repair

    def late(*args, **kw):  # a planner slower than the control loop: advance must wait for it
        time.sleep(0.03)
        return plain(*args, **kw)

    monkeypatch.setattr(slow, "repair", late)
    rng = np.random.default_rng(0)
    times = np.cumsum(np.r_[0.0, rng.uniform(0.001, 0.3, 200)])  # irregular control periods
    b = _run(GuideService(slow, base), times[times < 12.0])
    t = np.arange(0.0, 2 * base.period, 0.005)
    for x, y in zip(a.flat(t), b.flat(t)):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("name, t0", [("slanted_circle_pillars", 0.0), ("line_walls", 2.5), ("pillar", 0.0)])
def test_planning_a_period_ahead_gives_the_same_reference_and_leaves_nothing_to_plan(name, t0):
    """start(plan_ahead=period), as MPPIController.prepare calls it before a flight: every plan
    made in the calling thread, none while flying, and the reference flown the same at every
    time as with the plans made by the worker as the windows come due."""
    scene = load_scene(name)
    base = trajectories.get(scene.trajectory)
    times = np.arange(t0, t0 + 2.2 * base.period, 0.01)
    want = GuideService(GlobalGuide(scene), base)
    wanted = [want.advance(float(t)).flat(np.array([t + 0.5, t + 1.5])) for t in times]
    want.stop()
    ahead = GuideService(GlobalGuide(scene), base)
    ahead.start(t0, plan_ahead=base.period)
    ahead.stop()  # no worker: anything left to plan would be planned in advance()
    k = ahead.planned
    assert k >= 1 and (ahead.periodic or ahead.planned == want.planned)
    for t, w in zip(times, wanted):
        got = ahead.advance(float(t)).flat(np.array([t + 0.5, t + 1.5]))
        for x, y in zip(got, w):
            assert np.array_equal(x, y)
    assert ahead.planned == k and ahead.misses == 0  # nothing planned during the flight


def test_service_without_wait_counts_a_miss_instead_of_blocking(monkeypatch):
    scene = load_scene("pillar")
    base = trajectories.get(scene.trajectory)
    guide = GlobalGuide(scene)
    release = threading.Event()
    plain = guide.repair

    def stuck(*args, **kw):  # a planner that will not finish until released
        release.wait(10.0)
        return plain(*args, **kw)

    monkeypatch.setattr(guide, "repair", stuck)
    svc = GuideService(guide, base, wait=False)
    svc.start(0.0, prime=False)
    t0 = time.perf_counter()
    for t in np.arange(0.0, 3.0, 0.01):  # windows 0..4 fall due; none is planned
        ref = svc.advance(t)
    took = time.perf_counter() - t0
    release.set()
    svc.stop()
    assert took < 1.0  # the loop never waited for the planner
    assert svc.misses >= 3
    tt = np.linspace(0.0, 3.0, 301)  # flown unrepaired: the base
    for x, y in zip(ref.flat(tt), base.flat(tt)):
        assert np.array_equal(x, y)


# ---------------------------------------------------------------- parameters
@pytest.mark.parametrize("field, value", [
    ("clearance", -1.0), ("clearance", 0.0), ("resolution", 0.0), ("resolution", math.nan), ("lead", -0.1),
    ("max_extension", 0.1), ("max_lateral_accel", 0.0), ("growth_steps", 1.5), ("growth_steps", True),
    ("accept_fraction", 1.5), ("penalty_band", 1.0), ("sample_dt", 0.0), ("degree", 6), ("max_cells", 10),
])
def test_bad_params_raise_value_error_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"^{field} = "):
        GuideParams(**{field: value})
    with pytest.raises(ValueError, match=rf"^{field} = "):
        GlobalGuide(load_scene("pillar"), **{field: value})


def test_bad_arguments_raise_value_error():
    scene = load_scene("pillar")
    base = trajectories.get(scene.trajectory)
    with pytest.raises(ValueError, match="clearence"):
        GlobalGuide(scene, clearence=0.3)
    guide = GlobalGuide(scene)
    with pytest.raises(ValueError, match="t0, t1"):
        guide.repair(base, 2.0, 1.0)
    with pytest.raises(ValueError, match="claim"):
        guide.repair(base, 0.0, 1.0, claim="all")
    for kw, name in (({"window": 0.0}, "window"), ({"adopt": 3.0, "ahead": 2.0}, "ahead"), ({"wait": 1}, "wait")):
        with pytest.raises(ValueError, match=name):
            GuideService(guide, base, **kw)


def test_service_plans_again_after_invalidate():
    scene = load_scene("pillar")
    base = trajectories.get(scene.trajectory)
    svc = GuideService(GlobalGuide(scene), base).start()
    for t in np.arange(0.0, 12.0, 0.02):
        svc.advance(t)
    assert svc.done and sum(len(r.detours) for r in svc.repairs) == 2
    n = svc.planned
    svc.invalidate(GlobalGuide(Scene(name="cleared")))  # the map update: the pillar is gone
    assert not svc.done
    mid = svc.trajectory(12.0)
    assert len(mid.detours) == 2  # the repairs in effect stay until their phase is planned again
    for t in np.arange(12.0, 12.0 + 1.2 * base.period, 0.02):
        ref = svc.advance(t)
    svc.stop()
    assert svc.done and svc.planned == n + svc.phases
    assert not ref.detours
    t = np.linspace(12.0, 12.0 + 2 * base.period, 1001)
    for x, y in zip(ref.flat(t), base.flat(t)):
        assert np.array_equal(x, y)


def test_service_on_a_non_periodic_reference():
    from quadmppi.reference import WaypointTrajectory

    scene = load_scene("pillar")
    base = WaypointTrajectory([0.0, 2.0, 4.0, 6.0], [[-10, 0, 3], [-4, 0, 3], [4, 0, 3], [10, 0, 3]])
    guide = GlobalGuide(scene)
    svc = GuideService(guide, base)
    ref = _run(svc, np.arange(0.0, 8.0, 0.01))
    assert svc.done and not svc.periodic
    t = np.arange(-1.0, 8.0, 0.002)
    assert scene.clearance(base.flat(t)[0]).min() < 0.0
    assert scene.clearance(ref.flat(t)[0]).min() >= 0.5 * guide.params.clearance
    direct = RepairedTrajectory(base, guide.repair(base, 0.0, base.period))
    assert scene.clearance(direct.flat(t)[0]).min() >= 0.5 * guide.params.clearance
