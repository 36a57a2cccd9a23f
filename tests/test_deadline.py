"""A time budget for `MPPIController.step` (issue #13, item 4): a late iteration's result is
dropped, the previous nominal advanced in time flies the period, and the miss is counted and logged."""
import time

import numpy as np
import pytest

import quadmppi as qm
from quadmppi.mppi import controller as controller_module


@pytest.fixture(scope="module")
def traj():
    return qm.trajectories.get("circle")


def _stalling(monkeypatch, stall_on: set[int]):
    """Make the rollout kernel stall 250 ms on the given call numbers (a stalled core, injected):
    far beyond the 100 ms budget of these tests, which an unstalled K = 256 iteration meets with
    a wide margin even on a loaded machine (so the misses are the injected ones only)."""
    real = controller_module.rollout_costs
    calls = {"n": 0}

    def stalled(*args):
        real(*args)
        if calls["n"] in stall_on:
            time.sleep(0.25)
        calls["n"] += 1

    monkeypatch.setattr(controller_module, "rollout_costs", stalled)


def test_a_late_step_returns_the_previous_nominal_advanced_in_time(monkeypatch, traj):
    ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig(K=256, deadline=0.1))
    x = traj.sample(np.zeros(1)).state[0]
    ctrl.reset(x, 0.0)
    _stalling(monkeypatch, {1})
    ctrl.step(0.0, x, traj)  # call 0: on time
    assert not ctrl.last_missed and ctrl.deadline_misses == 0
    before = ctrl.state
    expect = ctrl.planned(0.01, x)
    cmd = ctrl.step(0.01, x, traj)  # call 1: stalls past the budget
    assert ctrl.last_missed and ctrl.deadline_misses == 1
    assert cmd.thrust == pytest.approx(expect.thrust) and np.allclose(cmd.body_rates, expect.body_rates)
    # the late result is the plan from the next step on (the command was the old plan's)
    assert ctrl.state is not before and ctrl.state.iteration == before.iteration + 1
    assert np.allclose(ctrl.state.u_prev, ctrl._plan_input(before, 0.01))  # the input applied: the old plan's
    ctrl.step(0.02, x, traj)  # call 2: on time again
    assert not ctrl.last_missed and ctrl.deadline_misses == 1


def test_fly_logs_the_misses_and_without_a_budget_there_are_none(monkeypatch, traj):
    ctrl = qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig(K=256, deadline=0.1))
    _stalling(monkeypatch, {10, 11, 50})
    log = qm.sim.fly(ctrl, traj, loops=0.1)
    missed = log.deadline_missed
    assert np.isfinite(missed).all()
    assert set(np.flatnonzero(missed == 1.0)) == {10, 11, 50} and log.metrics()["deadline_misses"] == 3
    assert log.position_error.max() < 0.1  # three stale periods in 75 do not lose the circle
    free = qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig(K=256))
    log2 = qm.sim.fly(free, traj, loops=0.1)
    assert np.isnan(log2.deadline_missed).all() and log2.metrics()["deadline_misses"] == 0


def test_deadline_validated():
    with pytest.raises(ValueError, match="deadline = 0"):
        qm.MPPIConfig(deadline=0.0)
    with pytest.raises(ValueError, match="deadline = 'soon'"):
        qm.MPPIConfig(deadline="soon")
