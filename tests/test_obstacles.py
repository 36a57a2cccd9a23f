"""Obstacles in the MPPI cost (eq. 22) and in the simulator."""
import json
import math

import numpy as np
import pytest

import quadmppi as qm
from quadmppi.cli import main
from quadmppi.mppi.controller import MPPIController
from quadmppi.mppi.cost import pack_cost
from quadmppi.mppi.kernels import rollout_costs
from quadmppi.mppi.noise import NORMALS, iteration_key
from quadmppi.world.collision import empty_packed
from quadmppi.world.field import DistanceField, empty_field, field_segment_batch
from quadmppi.world.moving import empty_chords

VEH = qm.VehicleParams.paper_sim()


def _costs(scene, x0, nominal, K=16, N=10, dt=0.1, check="exact"):
    """Costs of K unperturbed rollouts of `nominal` from x0 through `scene` (None: no obstacles),
    with the rollouts' obstacle queries on the exact primitives or the distance field."""
    cfg = qm.MPPIConfig().replace(K=K, N=N, dt=dt, collision_check=check, c_clear=0.0, guides=())
    ref = np.tile(x0, (N + 1, 1))
    ref[:, 0:3] += np.arange(N + 1)[:, None] * dt * x0[7:10]  # the reference flies on at the drone's speed
    noise, costs, maha = np.zeros((K, N, 4)), np.zeros(K), np.zeros((K, 1))
    lo = np.array([VEH.thrust_min, -10, -10, -2.0])
    hi = np.array([VEH.thrust_max, 10, 10, 2.0])
    S = scene.packed() if scene is not None else empty_packed(0.1)
    F = DistanceField.from_scene(scene).packed if scene is not None and check == "field" else empty_field(0.1)
    rollout_costs(VEH.as_array(), pack_cost(cfg), S, F, empty_chords(), NORMALS, x0, nominal[None], np.array([0, K]),
                  np.zeros((N, 4)), nominal[0], ref, np.zeros(4), lo, hi, dt, iteration_key(0, 0), noise, costs, maha,
                  0.0, np.zeros(0), np.zeros((N, 4)))
    return costs, cfg.c_obs


@pytest.mark.parametrize("check", ["exact", "field"])
def test_rollout_through_an_obstacle_costs_at_least_c_obs(check):
    # A drone at 12 m/s along x, a 0.1 m thin wall 3 m ahead: every rollout (no noise) flies
    # through it between two prediction states 1.2 m apart, neither of them in the wall.
    wall = qm.Scene(boxes=(qm.world.Box(centre=(3.0, 0.0, 3.0), half_extents=(0.05, 5.0, 5.0)),), vehicle_radius=0.1)
    x0 = np.zeros(13)
    x0[[2, 3, 7]] = 3.0, 1.0, 12.0
    nominal = np.tile([VEH.hover_thrust, 0, 0, 0], (10, 1))
    free, c_obs = _costs(None, x0, nominal, check=check)
    hit, _ = _costs(wall, x0, nominal, check=check)
    # No prediction state lies in the wall …
    xs = 12.0 * 0.1 * np.arange(11)
    assert not wall.collides(np.column_stack([xs, np.zeros(11), np.full(11, 3.0)])).any()
    # … yet the motion crosses it, and the cost says so.
    assert np.all(hit - free >= c_obs - 1e-6)  # exactly one colliding motion per rollout
    assert np.all(free < c_obs)


def test_the_graded_term_rises_with_the_depth_inside_an_obstacle():
    """c_clear (1 − c/m)² for clearance c < m, as before for a free step (c > 0); for a colliding
    one (c ≤ 0) on top of c_obs, rising with the depth down to m (4 c_clear), flat below — so
    that where every rollout collides the shallower is the cheaper, and a non-finite c never makes
    the cost non-finite."""
    from quadmppi.mppi.cost import obstacle_sum

    cfg = qm.MPPIConfig()
    C, w, m = pack_cost(cfg), cfg.c_clear, cfg.clearance_margin
    for c in (0.01, 0.1, 0.29, 0.3, 1.0):
        assert obstacle_sum(C, False, c) == pytest.approx(w * max(1 - c / m, 0.0) ** 2, rel=1e-12, abs=1e-12)
    depth = np.array([0.0, -0.05, -0.15, -0.25, -m, -0.5, -2.0])
    inside = np.array([obstacle_sum(C, True, c) for c in depth]) - cfg.c_obs
    assert inside[0] == pytest.approx(w) and inside[4] == pytest.approx(4 * w)
    assert np.all(np.diff(inside[:5]) > 0) and np.all(inside[4:] == inside[4])  # deeper costs more, to m
    assert obstacle_sum(C, True, -math.inf) == pytest.approx(cfg.c_obs + 4 * w)
    assert obstacle_sum(C, True, math.nan) == cfg.c_obs  # no clearance known: the indicator alone


@pytest.fixture(scope="module")
def pillar_run():
    from quadmppi.experiments.obstacles import run_scene

    return run_scene("pillar", loops=1)


def test_mppi_passes_the_pillar_without_collision(pillar_run):
    run, log, snap = pillar_run
    scene = qm.scenes.get("pillar")
    assert run.collisions == 0 and not run.diverged
    assert run.min_clearance_m > 0.0
    # It did pass the pillar: from one side of x = 0 to the other, the pillar in between.
    assert log.state[0, 0] < -9 and log.state[:, 0].max() > 9
    assert np.all(scene.clearance(log.state[:, :3]) > 0)
    # The picture's rollouts: some collide (cost ≥ c_obs), some don't.
    t, paths, costs, guides, guide_path = snap
    # the guide rollouts and the global guide's repaired reference are in the picture's data
    assert [n for n, _ in guides] == ['se3', 'global', 'brake'] and guide_path.shape[1] == 3
    assert paths.shape[1:] == (qm.experiments.obstacles.obstacle_config().N + 1, 3)
    assert (costs < 1e6).any()
    _assert_flags_sound_and_tight(scene, paths, costs)


def _assert_flags_sound_and_tight(scene, paths, costs):
    """The field's verdicts on rollouts (paths (K, N+1, 3), costs (K,)) of the obstacle
    configuration against the exact primitives."""
    cfg = qm.experiments.obstacles.obstacle_config()
    seen = scene.replace(vehicle_radius=scene.vehicle_radius + cfg.obstacle_margin)  # what the rollouts check against
    field = DistanceField.from_scene(seen, resolution=cfg.field_resolution)
    a, b = paths[:, :-1].reshape(-1, 3), paths[:, 1:].reshape(-1, 3)
    flagged = costs >= cfg.c_obs
    # Sound: a rollout whose motion (straight between its steps) touches the obstacle with the
    # real vehicle radius is flagged, whatever its speed …
    real = scene.segment_collides(a, b).reshape(len(costs), -1).any(axis=1)
    assert not np.any(real & ~flagged)
    # … and tight: a flagged rollout comes within 2·err (each point's verdict err, and the
    # nearest sample's offset) of the grown ball somewhere along its motion (dense exact check).
    s = np.linspace(0.0, 1.0, 101)[:, None, None]
    dense = (a[None] + s * (b - a)[None]).reshape(-1, 3)
    least = seen.clearance(dense).reshape(len(s), len(costs), -1).min(axis=(0, 2))
    assert np.all(least[flagged] <= 2.0 * field.error + 0.01)
    # a motion the exact primitives find colliding with the grown ball is never cleared by the
    # sphere tracer (the host query) by more than the field's error
    found = np.empty(len(a))
    field_segment_batch(field.packed, a, b, 0.0, found)
    assert not np.any(seen.segment_collides(a, b) & (found > field.error))
    return flagged


@pytest.mark.parametrize("name", ["pillar", "line_walls", "voxel_demo"])
def test_field_verdicts_are_sound_and_tight_at_speed(name):
    """Rollouts at 12 m/s (1.2 m per step) grazing an obstacle of each kind (cylinder, walls,
    voxels), some through it, some past it, through the controller's own packed scene, field
    and point spacing: every real collision flagged, no flag farther than 2·err from the grown
    obstacle."""
    from quadmppi.mppi.inspect import rollout_paths

    scene = qm.scenes.get(name)
    cfg = qm.experiments.obstacles.obstacle_config().replace(K=1024, guides=(), global_guide=False,
                                                            sigma=(4.0, 3.0, 3.0, 1.0))  # a wide fan of motions
    ctrl = MPPIController(VEH, cfg, scene=scene)
    # (obstacle point grazed, run-up along x [m]): the rollouts fly at 12 m/s in the run-up's direction
    target, run_up = {"pillar": ((0.0, 1.0, 3.0), 6.0), "line_walls": ((-1.5, -0.45, 3.8), -3.0),  # window's edge
                      "voxel_demo": ((5.6, 0.85, 3.0), 6.0)}[name]
    K, N, dt = cfg.K, cfg.N, cfg.dt
    x0 = np.zeros(13)
    x0[0:3] = np.asarray(target) - (run_up, 0.0, 0.0)
    x0[3], x0[7] = 1.0, math.copysign(12.0, run_up)
    ref = np.tile(x0, (N + 1, 1))
    ref[:, 0:3] += np.arange(N + 1)[:, None] * dt * x0[7:10]  # straight on at the drone's speed
    nominal = np.tile(ctrl._hover, (N, 1))
    noise, costs, maha = np.zeros((K, N, 4)), np.zeros(K), np.zeros((K, 1))
    free = np.zeros(K)
    for S, F, Q, out in ((ctrl._S, ctrl._F, ctrl._Q, costs), (empty_packed(0.4), empty_field(), empty_chords(), free)):
        rollout_costs(ctrl._P, ctrl._C, S, F, Q, NORMALS, x0, nominal[None], np.array([0, K]), nominal, nominal[0],
                      ref, ctrl._std, ctrl._lo, ctrl._hi, dt, iteration_key(1, 2), noise, out, maha, 0.0, np.zeros(0),
                      np.zeros((N, 4)))
    paths = np.empty((K, N + 1, 3))
    rollout_paths(ctrl._P, x0, nominal, noise, np.arange(K), dt, paths)
    # the obstacle terms alone (same keys): c_obs per colliding step + the graded term (≤ c_clear per
    # free step, ≤ 4 c_clear per colliding one)
    obstacle = costs - free
    assert obstacle.min() >= -1e-6 and N * 4 * cfg.c_clear < cfg.c_obs
    flagged = _assert_flags_sound_and_tight(scene, paths, obstacle)
    assert flagged.any() and not flagged.all()


@pytest.mark.filterwarnings("ignore::quadmppi.sim.flight.SceneWarning")  # blind on purpose: the warning is tested in test_provenance
def test_a_controller_blind_to_obstacles_collides(pillar_run):
    scene = qm.scenes.get("pillar")
    log = qm.sim.fly(qm.SE3Controller(VEH), qm.trajectories.get("pillar_line"), loops=1, scene=scene)
    assert log.collisions >= 1 and log.min_clearance < 0


def test_obstacles_command_json(tmp_path, capsys):
    js = tmp_path / "obs.json"
    assert main(["obstacles", "--scene", "pillar", "--loops", "2", "--json", str(js), "--out", str(tmp_path),
                 "--no-progress"]) == 0
    (run,) = json.loads(js.read_text())["runs"]
    assert run["scene"] == "pillar" and run["trajectory"] == "pillar_line" and run["collisions"] == 0
    prov = json.loads(js.read_text())["provenance"]
    assert prov["command_line"].startswith("quadmppi obstacles --scene pillar") and prov["config"]["K"] == 8192
    assert [sc["name"] for sc in prov["scenes"]] == ["pillar"] and len(prov["scenes"][0]["sha256"]) == 64
    assert run["min_clearance_m"] > 0 and run["error_mean_m"] > 0
    assert (tmp_path / "pillar_rollouts.png").exists() and (tmp_path / "pillar_loops.png").exists()
    assert "pillar" in capsys.readouterr().out


def test_fly_with_a_bad_scene_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[obstacles.cylinder]]\ncentre = [0, 0]\nradius = -1\nz_min = 0\nz_max = 3\n')
    assert main(["fly", "circle", "--scene", str(bad)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "radius" in err


def test_fly_with_a_scene_uses_the_obstacle_configuration():
    # `quadmppi fly T --scene S` flies what `quadmppi obstacles` flies; without a scene the
    # free-space default; "paper" stays Table II either way.
    from quadmppi.experiments.common import make_controller
    from quadmppi.experiments.obstacles import obstacle_config

    scene = qm.scenes.get("pillar")
    cfg = make_controller("mppi", scene=scene).config
    assert cfg == obstacle_config() and cfg.horizon == pytest.approx(1.5)
    assert make_controller("mppi").config == qm.MPPIConfig()
    assert make_controller("mppi", scene=scene, config="paper").config == qm.MPPIConfig.paper()


def test_kernel_broad_phase_gives_the_lane_by_lane_costs():
    """The CPU kernel's obstacle terms — the broad phase that leaves out a block of rollouts'
    step where the field's coarse bound or `chord_apart` proves it adds nothing, and the
    term-by-term loops after it — give the costs of its reference path (C[C_BROAD] = 0:
    `cost.obstacle_cost` lane by lane, what the CUDA kernel's body computes) on
    scenes with static obstacles, moving ones and both, in both precisions, with block-steps
    left out and kept, and rollouts colliding and not."""
    from quadmppi.world import moving
    from quadmppi.model.dynamics import P_ETA
    from quadmppi.mppi import MPPIConfig
    from quadmppi.mppi.cost import C_BROAD
    from quadmppi.mppi.inspect import rollout_paths
    from quadmppi.mppi.kernels import CUT_BLOCKS, CUT_SLACK, LANES
    from quadmppi.mppi.noise import NORMALS32
    from quadmppi.world.collision import META_RADIUS, obstacle_count
    from quadmppi.world.field import FM_ERR, FM_RADIUS, field_box_bound

    for name, t_plan, dy in (("pillar", 2.35, 1.15), ("crossing", 2.4, 0.0), ("swinging", 0.8, 0.0)):
        scene = qm.scenes.get(name)
        traj = qm.trajectories.get(scene.trajectory)
        K, N = 1024, 15
        cfg = MPPIConfig(K=K, N=N, dt=0.1, sigma=(4.0, 1.5, 1.5, 0.8), guides=(), global_guide=False,
                         precision="float64")
        ctrl = MPPIController(qm.VehicleParams.paper_sim(), cfg, scene=scene)
        ref = traj.sample(t_plan + np.arange(N + 1) * cfg.dt, mass=ctrl.vehicle.mass)
        x0 = ref.state[0].copy()
        x0[1] += dy
        nominal = np.clip(np.column_stack([ref.thrust / ctrl._P[P_ETA], ref.body_rates])[:N], ctrl._lo, ctrl._hi)
        if ctrl._Q.shape[1]:
            moving.moving_chords(ctrl._M, t_plan, cfg.dt, N, ctrl._Q)
        lane = ctrl._C.copy()
        lane[C_BROAD] = 0.0
        for dtype, Z in ((np.float64, NORMALS), (np.float32, NORMALS32)):
            cv = lambda a: np.ascontiguousarray(a, dtype=dtype)  # noqa: E731
            out = [(np.zeros((K, N, 4), dtype), np.zeros(K), np.zeros((K, 1))) for _ in range(2)]
            for C, o in ((ctrl._C, out[0]), (lane, out[1])):
                rollout_costs(cv(ctrl._P), cv(C), ctrl._S, ctrl._F, ctrl._Q, Z, cv(x0), cv(nominal[None]), ctrl._bounds,
                              cv(nominal), cv(ctrl._hover), cv(ref.state), cv(ctrl._std), cv(ctrl._lo), cv(ctrl._hi),
                              dtype(cfg.dt), iteration_key(1, 2), *o, 0.0, np.zeros(0), np.zeros((N, 4)))
            # the reference path is compiled apart (`kernels.obstacle_lanes`): LLVM may fuse its
            # multiply-adds otherwise, so equal to rounding (measured 1.7e-16), verdicts exactly
            np.testing.assert_allclose(out[0][1], out[1][1], rtol=1e-12, atol=0, err_msg=f"{name} {dtype}")
            hit = out[0][1] >= cfg.c_obs
            assert np.array_equal(hit, out[1][1] >= cfg.c_obs), (name, dtype)
            assert hit.any() and not hit.all(), (name, dtype)
        # both kinds of block-steps occur: boxes of LANES rollouts' motions proved clear and not
        paths = np.empty((K, N + 1, 3))
        rollout_paths(ctrl._P, x0, nominal, out[0][0].astype(np.float64), np.arange(K), cfg.dt, paths)
        F, fm = ctrl._F, ctrl._F[0]
        cut = kept = 0
        for b in range(0, K, LANES):
            for j in range(N):
                seg = paths[b:b + LANES, j:j + 2].reshape(-1, 3)
                lo, hi = seg.min(0), seg.max(0)
                d = ctrl._S[0][META_RADIUS] + cfg.clearance_margin + CUT_SLACK
                moving_far = all(moving.chord_apart(ctrl._Q, j, q, d, *lo, *hi) for q in range(ctrl._Q.shape[1]))
                static_far = field_box_bound(F, *lo, *hi, CUT_BLOCKS) - fm[FM_RADIUS] > (
                    cfg.clearance_margin + 2 * fm[FM_ERR] + CUT_SLACK)
                far = moving_far and (static_far or obstacle_count(ctrl._S) == 0)
                cut += far
                kept += not far
        assert cut > 0 and kept > 0, (name, cut, kept)
        ctrl.close()
