"""MPPIController: interpolation of the nominal (Sec. IV-B), limits, bad input, reproducibility."""
import numba
import numpy as np
import pytest

import quadmppi as qm
from quadmppi.mppi.controller import MPPIState

VEH = qm.VehicleParams.paper_sim()


@pytest.fixture(scope="module")
def ctrl():
    return qm.MPPIController(VEH, qm.MPPIConfig().replace(K=256))


def _hover_state(p=(0.0, 0.0, 3.0)):
    x = np.zeros(13)
    x[:3] = p
    x[3] = 1.0
    return x


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_a_plan_whose_last_input_is_a_strided_view_still_steps(precision):
    """The kernel's float32 copies read their sources as flat runs: a state set from outside
    with a non-contiguous u_prev is copied first, not a compile error in the step."""
    ctrl = qm.MPPIController(VEH, qm.MPPIConfig(K=64, precision=precision))
    x = _hover_state()
    ctrl.reset(x, 0.0)
    wide = np.tile(ctrl._hover, (2, 1)).T.copy()  # (4, 2): its column 0 is u_prev, strided
    ctrl.state = MPPIState(ctrl.state.nominal, ctrl.state.t, wide[:, 0], 0)
    assert not ctrl.state.u_prev.flags.c_contiguous
    cmd = ctrl.step(0.0, x, _Still())
    assert np.all(np.isfinite(cmd.as_array()))


class _Still:
    """Hover at (0, 0, 3)."""

    name, period = "still", 1.0

    def sample(self, times, mass=None):
        t = np.atleast_1d(np.asarray(times, float))
        p, z, n = np.tile([0.0, 0.0, 3.0], (len(t), 1)), np.zeros((len(t), 3)), np.zeros(len(t))
        return qm.reference.ReferenceSample.from_flat(t, (p, z, z, z, z, n, n, n), mass or VEH.mass, VEH.gravity)


def test_resample_interpolates_linearly(ctrl):
    c = ctrl.config
    nominal = np.arange(c.N, dtype=float)[:, None] * np.array([1.0, 0.1, -0.1, 0.01]) + np.array([10, 0, 0, 0])
    s = MPPIState(nominal, 1.0, nominal[0], 0)
    ref_u = np.full((c.N, 4), 99.0)
    out = ctrl._resample(s, 1.0 + 0.3 * c.dt, ref_u)
    # Inside the old horizon: the straight line through the knots, at 0.3 of a step later.
    np.testing.assert_allclose(out[:-1], nominal[:-1] + 0.3 * (nominal[1:] - nominal[:-1]), atol=1e-12)
    # Re-sampling at the same time changes nothing.
    np.testing.assert_allclose(ctrl._resample(s, 1.0, ref_u), nominal)


def test_reset_starts_at_hover(ctrl):
    ctrl.reset(_hover_state(), 0.0)
    np.testing.assert_allclose(ctrl.state.nominal, np.tile([VEH.hover_thrust, 0, 0, 0], (ctrl.config.N, 1)))


def test_hover_reference_gives_hover_command():
    """The same hover state given 30 times (no vehicle answers the commands: the observer would
    read that as a disturbance, so it is off here; the closed loop below has it on)."""
    ctrl = qm.MPPIController(VEH, qm.MPPIConfig(K=256, disturbance_observer=False))
    traj = qm.reference.WaypointTrajectory([0.0, 10.0], [[0.0, 0.0, 3.0], [0.0, 0.0, 3.0]], name="hover")
    ctrl.reset(_hover_state(), 0.0)
    for i in range(30):
        cmd = ctrl.step(0.01 * i, _hover_state(), traj)
    assert cmd.thrust == pytest.approx(VEH.hover_thrust, rel=0.05)
    assert np.all(np.abs(cmd.body_rates) < 0.2)


def test_hover_reference_on_the_plant_holds_hover(ctrl):
    traj = qm.reference.WaypointTrajectory([0.0, 10.0], [[0.0, 0.0, 3.0], [0.0, 0.0, 3.0]], name="hover")
    log = qm.sim.fly(ctrl, traj, loops=0.3)
    assert np.max(log.position_error) < 0.01
    np.testing.assert_allclose(log.command[-50:, 0], VEH.hover_thrust, rtol=0.05)
    assert np.all(np.abs(log.command[-50:, 1:]) < 0.2)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_state_raises_or_gives_safe_command(bad):
    traj = qm.trajectories.get("circle")
    x = traj.sample(np.array([0.0])).state[0].copy()
    x[7] = bad
    c = qm.MPPIController(VEH, qm.MPPIConfig().replace(K=64))
    c.reset(x, 0.0)
    with pytest.raises(ValueError, match="NaN or inf"):
        c.step(0.0, x, traj)
    safe = qm.MPPIController(VEH, qm.MPPIConfig().replace(K=64), safe_mode=True)
    cmd = safe.step(0.0, x, traj)
    assert np.isfinite(cmd.thrust) and np.all(np.isfinite(cmd.body_rates))


def test_non_unit_quaternion_raises():
    traj = qm.trajectories.get("circle")
    x = traj.sample(np.array([0.0])).state[0].copy()
    x[3:7] *= 1.1
    c = qm.MPPIController(VEH, qm.MPPIConfig().replace(K=64))
    with pytest.raises(ValueError, match="quaternion"):
        c.step(0.0, x, traj)


def test_commands_stay_within_limits_from_wild_states():
    rng = np.random.default_rng(4)
    traj = qm.trajectories.get("line")
    veh = qm.VehicleParams.paper_real()  # tighter limits
    c = qm.MPPIController(veh, qm.MPPIConfig().replace(K=128))
    for i in range(40):
        q = rng.normal(size=4)
        x = np.concatenate([rng.normal(0, 5, 3), q / np.linalg.norm(q), rng.normal(0, 8, 3), rng.normal(0, 6, 3)])
        cmd = c.step(0.01 * i, x, traj)
        assert veh.thrust_min <= cmd.thrust <= veh.thrust_max
        assert np.all(np.abs(cmd.body_rates[:2]) <= veh.omega_xy_max)
        assert abs(cmd.body_rates[2]) <= veh.omega_z_max
        assert np.all(np.isfinite(cmd.body_rates))


def _run(threads, seed):
    numba.set_num_threads(threads)
    try:
        traj = qm.trajectories.get("eight")
        c = qm.MPPIController(VEH, qm.MPPIConfig().replace(K=512, seed=seed))
        log = qm.sim.fly(c, traj, loops=1, seed=seed)
        return log
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def test_seeded_run_repeats_exactly_with_1_and_2_threads():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 Numba threads to compare thread counts")
    a = _run(1, 7)
    b = _run(2, 7)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.command, b.command)
    c = _run(2, 8)  # and the seed matters
    assert not np.array_equal(a.command, c.command)


def test_the_first_control_step_compiles_and_loads_nothing(tmp_path):
    """The constructor's warm-up runs every kernel a step needs, in the types a flight gives them,
    so the first control period is as fast as the rest: along a waypoint CSV (whose samples are
    column slices) the first `step` neither compiles nor loads a Numba specialisation. A first
    use there cost 0.5 s (a compile) or 20–35 ms (a load from the disk cache)."""
    import sys

    csv = tmp_path / "wp.csv"
    csv.write_text("t,x,y,z\n0,-3,0,3\n2,3,0,3\n4,3,3,3\n6,-3,3,3\n")
    traj = qm.reference.WaypointTrajectory.from_csv(csv).repeated(1)  # as `quadmppi fly wp.csv`
    # with a scene and its global guide, planned before the flight as `sim.fly` does
    ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig(K=256), scene=qm.scenes.get("pillar"))
    s = traj.sample(np.array([0.0]), mass=ctrl.vehicle.mass).state[0]
    ctrl.reset(s, 0.0)
    ctrl.prepare(traj, 0.0)

    def specialisations():
        return {(m, n, sig) for m, mod in list(sys.modules.items()) if m.startswith("quadmppi")
                for n, f in vars(mod).items() if isinstance(f, numba.core.registry.CPUDispatcher)
                for sig in f.overloads}

    before = specialisations()
    for k in range(3):
        cmd = ctrl.step(0.01 * k, s, traj)
    ctrl.close()
    compiled = sorted(f"{m}.{n}{sig}" for m, n, sig in specialisations() - before)
    assert compiled == [] and cmd.status == "ok", compiled
