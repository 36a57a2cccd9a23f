"""MPPI on the plant (not its own model) tracks the paper's trajectories (Table III bound)."""
import numpy as np
import pytest

import quadmppi as qm

# Table III, MPPI in simulation: mean position error [m]. Our bound: below the paper's result.
PAPER_MPPI_ERROR = {"eight": 0.633, "slanted_circle": 0.412, "line": 0.691, "circle": 0.646}


@pytest.fixture(scope="module")
def controller():
    return qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig())


@pytest.mark.parametrize("name", list(PAPER_MPPI_ERROR))
def test_default_config_tracks_below_paper_error(controller, name):
    traj = qm.trajectories.get(name)
    log = qm.sim.fly(controller, traj, loops=1, seed=0)
    m = log.metrics()
    assert not m["diverged"]
    assert len(log) == pytest.approx(traj.period / 0.01, abs=2)
    assert m["error_mean_m"] < PAPER_MPPI_ERROR[name]
    assert m["error_max_m"] < 2 * PAPER_MPPI_ERROR[name]
    # The commands the plant received respect the vehicle's limits.
    veh = controller.vehicle
    assert np.all(log.command[:, 0] >= veh.thrust_min) and np.all(log.command[:, 0] <= veh.thrust_max)
    assert np.all(np.abs(log.command[:, 1:3]) <= veh.omega_xy_max)
    assert np.all(np.abs(log.command[:, 3]) <= veh.omega_z_max)
