"""Provenance: every FlightLog says how it was made, and `fly` refuses or warns about what it cannot do."""
import hashlib
import json
import warnings

import numpy as np
import pytest

import quadmppi as qm
from quadmppi import provenance
from quadmppi.sim import SceneWarning, faults
from quadmppi.sim.flight import FlightLog

pytestmark = pytest.mark.filterwarnings("ignore::quadmppi.sim.SceneWarning")  # SE(3) through scenes, on purpose

VEH = qm.VehicleParams.paper_sim()
SHORT = 0.05  # loops: a few dozen control periods


def _se3_flight(**kw) -> FlightLog:
    return qm.sim.fly(qm.SE3Controller(VEH), qm.trajectories.get(kw.pop("trajectory", "circle")), loops=SHORT, **kw)


def _mppi(K: int = 64, seed: int = 0, scene=None) -> qm.MPPIController:
    cfg = qm.MPPIConfig(K=K, seed=seed, global_guide=False, collision_check="exact")
    return qm.MPPIController(VEH, cfg, scene=scene)


def test_log_round_trips_its_provenance(tmp_path):
    scene = qm.scenes.get("pillar")
    log = _se3_flight(trajectory="pillar_line", seed=3, scene=scene, plant=faults.get("mass+20"))
    rec = log.provenance_dict()
    assert rec["seed"] == 3 and rec["controller"]["name"] == "se3" and rec["scene"]["name"] == "pillar"
    back = FlightLog.load(log.save(tmp_path / "log.npz"))
    assert back.provenance == log.provenance and back.provenance_dict() == rec
    assert back == log
    # strict JSON, one line
    assert "\n" not in log.provenance and json.loads(log.provenance, parse_constant=pytest.fail) == rec


def test_a_log_without_provenance_still_loads(tmp_path):
    log = _se3_flight()
    path = log.save(tmp_path / "new.npz")
    with np.load(path) as z:
        old = {k: z[k] for k in z.files if k != "provenance"}
    np.savez(tmp_path / "old.npz", **old)
    back = FlightLog.load(tmp_path / "old.npz")
    assert back.provenance == "{}" and back.provenance_dict() == {}
    np.testing.assert_array_equal(back.state, log.state)


def test_provenance_follows_K_and_seed():
    a = qm.sim.fly(_mppi(K=64, seed=1), qm.trajectories.get("circle"), loops=SHORT, seed=1).provenance_dict()
    b = qm.sim.fly(_mppi(K=128, seed=2), qm.trajectories.get("circle"), loops=SHORT, seed=5).provenance_dict()
    assert (a["controller"]["config"]["K"], b["controller"]["config"]["K"]) == (64, 128)
    assert (a["controller"]["config"]["seed"], b["controller"]["config"]["seed"]) == (1, 2)
    assert (a["seed"], b["seed"]) == (1, 5)
    assert a["controller"]["config"]["N"] == qm.MPPIConfig().N
    assert a["controller"]["type"] == "MPPIController" and a["controller"]["backend"] == "cpu"
    assert a["controller"]["vehicle"]["mass"] == VEH.mass


def test_provenance_follows_the_scene():
    scene = qm.scenes.get("pillar")
    wider = scene.replace(vehicle_radius=0.4)
    a = _se3_flight(trajectory="pillar_line", scene=scene).provenance_dict()["scene"]
    b = _se3_flight(trajectory="pillar_line", scene=wider).provenance_dict()["scene"]
    same = _se3_flight(trajectory="pillar_line", scene=scene.replace()).provenance_dict()["scene"]
    assert a["name"] == b["name"] == "pillar" and (a["vehicle_radius"], b["vehicle_radius"]) == (0.25, 0.4)
    assert a["sha256"] != b["sha256"] and a["sha256"] == same["sha256"]
    assert a["sha256"] == hashlib.sha256(scene.to_toml().encode()).hexdigest()
    assert _se3_flight().provenance_dict()["scene"] is None


def test_provenance_follows_the_fault(tmp_path):
    nominal = _se3_flight().provenance_dict()["plant"]
    heavy = faults.get("mass+20")
    rec = _se3_flight(plant=heavy).provenance_dict()["plant"]
    assert nominal["fault_toml"] == ""
    assert rec["params"]["vehicle"]["mass"] == pytest.approx(1.2 * VEH.mass)
    assert nominal["params"]["vehicle"]["mass"] == pytest.approx(VEH.mass)
    f = tmp_path / "fault.toml"
    f.write_text(rec["fault_toml"])
    assert faults.load(f) == heavy  # the record rebuilds the plant flown


def test_a_csv_trajectory_is_recorded_by_its_file_hash(tmp_path):
    path = tmp_path / "hop.csv"
    path.write_text("t,x,y,z\n0,0,0,2\n2,1,0,2\n")
    rec = qm.sim.fly(qm.SE3Controller(VEH), qm.reference.load_trajectory(str(path)), loops=0.2).provenance_dict()
    assert rec["trajectory"]["source"] == str(path)
    assert rec["trajectory"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    path.write_text("t,x,y,z\n0,0,0,2\n2,2,0,2\n")
    again = qm.sim.fly(qm.SE3Controller(VEH), qm.reference.load_trajectory(str(path)), loops=0.2).provenance_dict()
    assert again["trajectory"]["sha256"] != rec["trajectory"]["sha256"]
    builtin = _se3_flight().provenance_dict()["trajectory"]
    assert builtin["name"] == "circle" and builtin["source"] is None and builtin["sha256"] is None


def test_command_line_and_version():
    assert _se3_flight().provenance_dict()["command_line"] is None  # library use
    with provenance.command_line(["fly", "my path.csv", "--K", "64"]) as text:
        rec = _se3_flight().provenance_dict()
    assert text == "quadmppi fly 'my path.csv' --K 64" and rec["command_line"] == text
    assert provenance.current_command_line() is None
    from importlib.metadata import version

    assert rec["quadmppi_version"] == version("quadmppi")


def test_plain_gives_strict_json():
    data = provenance.plain({"a": (1.0, float("inf")), "b": np.array([1, 2]), "c": np.float64("nan"),
                             "d": VEH})
    assert data == {"a": [1.0, "inf"], "b": [1, 2], "c": "nan", "d": provenance.plain(VEH)}
    assert data["d"]["inertia"] == list(VEH.inertia)
    json.dumps(data, allow_nan=False)


def test_with_provenance_adds_entries():
    log = _se3_flight().with_provenance(fault="gusty", note=(1, 2))
    rec = log.provenance_dict()
    assert rec["fault"] == "gusty" and rec["note"] == [1, 2] and rec["controller"]["name"] == "se3"


def _scene_warnings(controller, scene, trajectory="pillar_line") -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        qm.sim.fly(controller, qm.trajectories.get(trajectory), loops=0.02, scene=scene)
    return [str(w.message) for w in caught if issubclass(w.category, SceneWarning)]


def test_a_scene_the_controller_does_not_know_is_warned_about():
    scene = qm.scenes.get("pillar")
    (msg,) = _scene_warnings(_mppi(), scene)  # MPPI built without the scene
    assert "'pillar'" in msg and "will not avoid" in msg and "scene=" in msg
    (msg,) = _scene_warnings(qm.SE3Controller(VEH), scene)
    assert "takes no scene" in msg and "'se3'" in msg
    other = scene.replace(vehicle_radius=0.4)
    (msg,) = _scene_warnings(_mppi(K=256, scene=other), scene)
    assert "the same scene=" in msg


def test_a_scene_the_controller_knows_is_not_warned_about():
    scene = qm.scenes.get("pillar")
    ctrl = _mppi(K=256, scene=scene)
    assert _scene_warnings(ctrl, scene) == []
    assert _scene_warnings(ctrl, scene.replace()) == []  # equal content, another object
    assert _scene_warnings(qm.SE3Controller(VEH), None) == []


def test_a_start_in_collision_is_refused():
    scene = qm.Scene.from_toml('name = "onstart"\n[[obstacles.sphere]]\ncentre = [-10.0, 0.0, 3.2]\nradius = 0.5\n')
    with pytest.raises(ValueError, match=r"starts in collision.*\(-10\.000, 0\.000, 3\.000\) m.*'onstart'"
                                         r".*clearance -0\.550 m"):
        _se3_flight(trajectory="pillar_line", scene=scene)
    from quadmppi.world.scene import Sphere

    clear = scene.replace(spheres=(Sphere([-10.0, 0.0, 4.0], 0.5),))
    assert _se3_flight(trajectory="pillar_line", scene=clear).collisions == 0


def test_a_moving_obstacle_on_the_start_is_asked_at_t_0():
    from quadmppi.world.scene import Sphere, VelocityMotion

    start = qm.trajectories.get("pillar_line").sample(np.zeros(1)).state[0, :3]
    arrives = Sphere(start - [0.0, 3.0, 0.0], 0.3, motion=VelocityMotion([0.0, 3.0, 0.0]))  # there at t = 1 s
    there = Sphere(start, 0.3, motion=VelocityMotion([0.0, 3.0, 0.0]))  # there at t = 0, gone at once
    assert _se3_flight(trajectory="pillar_line", scene=qm.Scene(spheres=(arrives,))).duration_s > 0
    with pytest.raises(ValueError, match="starts in collision"):
        _se3_flight(trajectory="pillar_line", scene=qm.Scene(spheres=(there,)))


def test_cuda_backend_without_a_gpu_is_a_value_error():
    from quadmppi.experiments import timing
    from quadmppi.mppi import cuda

    if cuda.unavailable_reason() is None:
        pytest.skip("a GPU is present: this test checks the one-line refusal on a machine without one")
    with pytest.raises(ValueError, match="backend='cuda' is not available"):
        timing.check_backend("cuda")
    with pytest.raises(RuntimeError):  # what it always was
        timing.sweep([64], [5], iterations=1, backend="cuda", progress=False)
    timing.check_backend("cpu")
    with pytest.raises(ValueError, match="backend = 'gpu'"):
        timing.check_backend("gpu")


def test_log_exports_to_csv_whole_with_its_provenance(tmp_path):
    import numpy as np

    import quadmppi as qm

    traj = qm.reference.WaypointTrajectory([0.0, 1.0], [[0, 0, 2], [1, 0, 2]])
    log = qm.sim.fly(qm.SE3Controller(qm.VehicleParams.paper_sim()), traj, loops=1, seed=3)
    path = log.to_csv(tmp_path / "log.csv")
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# quadmppi flight log") and lines[1].startswith("# provenance: {")
    header = lines[2].split(",")
    data = np.loadtxt(path, delimiter=",", comments="#", skiprows=3)
    assert data.shape == (len(log), len(header)) == (100, 1 + 13 + 13 + 4 + 1 + 4)
    assert np.allclose(data[:, 0], log.t) and np.allclose(data[:, 1:14], log.state, rtol=1e-8, atol=1e-9)
    assert np.allclose(data[:, 27:31], log.command, rtol=1e-8, atol=1e-9)
    assert header[0] == "t [s]" and header[27] == "cmd_thrust [N]"
    assert [p.name for p in tmp_path.iterdir()] == ["log.csv"]  # no temporary file left
