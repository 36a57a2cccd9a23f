"""The reference window (mppi/window.py): the rows an iteration reads, from a longer sampled stretch."""
import numpy as np
import pytest

import quadmppi as qm
from quadmppi.mppi.window import ReferenceWindow

H, DT, N = 0.01, 0.05, 15


class Counting:
    """A trajectory that counts its samplings (and can turn NaN beyond a time)."""

    def __init__(self, base, nan_after=np.inf):
        self.base, self.nan_after, self.calls = base, nan_after, 0
        self.name, self.period = base.name, base.period

    def sample(self, times, mass=None):
        self.calls += 1
        s = self.base.sample(times, mass=mass)
        s.state[np.asarray(times) > self.nan_after] = np.nan
        return s


def _times(t):
    return t + np.arange(N + 1) * DT


def _horizon(t):
    """`ReferenceWindow.sample`'s (t0, span, n) for the times `_times(t)`."""
    return t, N * DT, N + 1


def test_rows_are_the_trajectorys_samples_at_the_times_asked_for():
    traj = Counting(qm.trajectories.get("eight"))
    w = ReferenceWindow(H, int(round(N * DT / H)) + 100)
    for i in range(0, 120, 3):  # every third period: still on the grid
        times = _times(0.37 + i * H)
        rows = w.sample(traj, *_horizon(0.37 + i * H), 0.8)
        direct = traj.base.sample(times, mass=0.8)
        np.testing.assert_allclose(rows.state, direct.state, rtol=0, atol=1e-9)
        np.testing.assert_allclose(rows.thrust, direct.thrust, rtol=0, atol=1e-9)
        np.testing.assert_allclose(rows.a, direct.a, rtol=0, atol=1e-9)
        np.testing.assert_allclose(rows.body_rates, direct.body_rates, rtol=0, atol=1e-9)
    assert traj.calls == 2  # 40 iterations from two stretches (each reaches 100 periods ahead)


def test_a_stretch_that_runs_out_is_followed_by_one_twice_as_long():
    """While one trajectory is flown on the grid, each stretch that runs out is followed by one
    twice as long, up to max_rows; another trajectory starts again at rows. Every row is still
    the trajectory's sample at the time asked for."""
    lengths = []

    class Recording(Counting):
        def sample(self, times, mass=None):
            lengths.append(len(times))
            return super().sample(times, mass)

    traj = Recording(qm.trajectories.get("eight"))
    w = ReferenceWindow(H, 175, 175 + 1600)
    for i in range(3000):
        times = _times(0.2 + i * H)
        rows = w.sample(traj, *_horizon(0.2 + i * H), 1.0)
        if i % 97 == 0:
            np.testing.assert_allclose(rows.state, traj.base.sample(times, mass=1.0).state, rtol=0, atol=1e-9)
    assert lengths == [175, 350, 700, 1400, 1775]  # served 101, 276, 626, 1326, then the rest
    other = Recording(qm.trajectories.get("eight"))
    assert w.sample(other, *_horizon(0.2 + 3000 * H), 1.0) is not None
    assert lengths[-1] == 175
    no_growth = ReferenceWindow(H, 175)
    lengths.clear()
    for i in range(300):
        no_growth.sample(traj, *_horizon(0.2 + i * H), 1.0)
    assert lengths == [175, 175, 175]


def test_off_the_grid_another_trajectory_or_mass_samples_anew():
    a, b = Counting(qm.trajectories.get("circle")), Counting(qm.trajectories.get("circle"))
    w = ReferenceWindow(H, 175)
    for t, traj, mass, calls in ((0.0, a, 1.0, 1), (0.01, a, 1.0, 1),
                                 (0.02, b, 1.0, 1), (0.03, b, 1.0, 1),  # another object
                                 (0.04, b, 1.2, 2), (0.05, b, 1.2, 2),  # another mass
                                 (0.0645, b, 1.2, 3), (0.0745, b, 1.2, 3)):  # off the grid: a stretch there
        assert w.sample(traj, *_horizon(t), mass) is not None
        assert traj.calls == calls


def test_irregular_steps_fall_back_to_direct_sampling():
    traj = Counting(qm.trajectories.get("line"))
    w = ReferenceWindow(H, 175)
    t = 0.0
    served = []
    for k in range(30):
        t += H * (1.0 + 0.37 * (k % 3))  # never on the last stretch's grid
        served.append(w.sample(traj, *_horizon(t), 1.0) is not None)
    # a stretch that served only its own iteration: the next BACKOFF iterations are the caller's
    # (the window samples nothing for them), then it tries a stretch again
    b = ReferenceWindow.BACKOFF
    assert served[0] and not any(served[1:1 + b]) and served[1 + b]
    assert traj.calls == 2


def test_a_stretch_that_is_not_finite_is_not_kept():
    traj = Counting(qm.trajectories.get("circle"), nan_after=1.0)  # NaN beyond 1 s: within the stretch
    w = ReferenceWindow(H, 175)
    assert w.sample(traj, *_horizon(0.0), 1.0) is None  # the caller samples its own (finite) times


def test_the_controller_flies_the_same_with_and_without_the_window():
    cfg = qm.MPPIConfig().replace(K=256)
    traj = qm.trajectories.get("slanted_circle")
    logs = []
    for window in (True, False):
        ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), cfg)
        if not window:
            ctrl._windows = []
        logs.append(qm.fly(ctrl, traj, loops=0.3))
    # the reference rows differ by rounding only (grid times t0 + m h against t + j dt)
    np.testing.assert_allclose(logs[0].command, logs[1].command, rtol=0, atol=1e-6)
    assert logs[0].metrics()["error_mean_m"] == pytest.approx(logs[1].metrics()["error_mean_m"], rel=1e-6)
