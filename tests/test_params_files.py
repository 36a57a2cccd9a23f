"""One validation mechanism, TOML for every parameter type (issue #13, item 1): every
`validation.Params` type saves and loads back equal, and a bad file is a ValueError naming the
file, the table and the field."""
import math

import pytest

from quadmppi import validation
from quadmppi.baselines.mpc import MPCParams
from quadmppi.baselines.se3 import SE3Gains
from quadmppi.bridge.airframe import Airframe
from quadmppi.bridge.offboard import BridgeConfig
from quadmppi.bridge.thrust import ThrustMap
from quadmppi.experiments.spec import SearchParam, SweepSpec, TuneSpec, Variant
from quadmppi.mppi import MPPIConfig
from quadmppi.mppi.observer import ObserverParams
from quadmppi.planning.params import GuideParams
from quadmppi.sim import faults
from quadmppi.sim.battery import Battery
from quadmppi.sim.estimator import EstimatorParams
from quadmppi.sim.plant import PlantParams
from quadmppi.sim.wind import Dryden, Gust
from quadmppi.sitl.px4 import MotorCurve
from quadmppi.sitl.vehicle import SitlParams
from quadmppi.vehicle import VehicleParams
from quadmppi.validation import FieldError, Params

EXAMPLES = [
    MPPIConfig(), MPPIConfig.paper(), MPPIConfig(deadline=0.0095, guides=("brake",), K=4096, lam_range=(2.0, 3e4)),
    VehicleParams(), VehicleParams.paper_real(), ObserverParams(rate_gate=0.25), GuideParams(floor=None),
    *(faults.get(n) for n in faults.NAMES), Dryden(intensity="severe", altitude=3.0), Gust(1.0, 0.5, (1.0, -2.0, 0.5)),
    Battery(cells=6, compensation=True), EstimatorParams(latency=0.02), SE3Gains.plain(), MPCParams(horizon=10),
    SitlParams(plant=faults.get("all"), start=(1.0, 2.0, 0.0)), MotorCurve(thr_mdl_fac=0.3), Airframe.default(),
    ThrustMap(thr_mdl_fac=0.25), BridgeConfig(lockstep=True),
    SweepSpec(name="s", seeds=(0, 3), faults=("none", "all"), config=(
        Variant(name="a", base="paper", changes={"lam": 50.0, "sigma": (0.5, 0.1, 0.1, 0.1)}), Variant(name="b", base="a")),
        tune=TuneSpec(sampler="cmaes", param=(SearchParam("K", 256, 2048, log=True), SearchParam("sigma", 0.5, 2.0)))),
    Variant(changes={"observer": {"force_walk": 2.0}}), SearchParam("c_p", 100.0, 1e4, log=True),
    TuneSpec(param=(SearchParam(),)),
]


def _all_subclasses(cls):
    out = set()
    for c in cls.__subclasses__():
        out |= {c} | _all_subclasses(c)
    return out


def test_every_parameter_type_is_covered_here():
    assert {type(x) for x in EXAMPLES} == _all_subclasses(Params)


@pytest.mark.parametrize("obj", EXAMPLES, ids=lambda o: type(o).__name__)
def test_save_then_load_gives_the_same_parameters(obj, tmp_path):
    path = tmp_path / "p.toml"
    obj.save(path)
    assert type(obj).load(path) == obj
    assert type(obj).from_toml(obj.to_toml()) == obj
    assert not [p for p in tmp_path.iterdir() if p.name != "p.toml"]  # no temporary left


def test_a_partial_file_fills_the_rest_with_defaults():
    cfg = MPPIConfig.from_toml("K = 2048\n[observer]\nforce_walk = 2.0\n")
    assert cfg == MPPIConfig(K=2048, observer=ObserverParams(force_walk=2.0))


@pytest.mark.parametrize("text, message", [
    ("K = 0", r"^c\.toml: K = 0: must be an integer >= 1"),
    ("K = 1.5", r"^c\.toml: K = 1\.5: must be an integer"),
    ("lam = nan", r"^c\.toml: lam = nan: must be a finite number > 0"),
    ("sigma = [1.0, 2.0]", r"^c\.toml: sigma = \(1\.0, 2\.0\): must be 4 numbers"),
    ("R = [0.1, 0.1, 0.1, -1.0]", r"^c\.toml: R\[3\] = -1\.0: must be a finite number >= 0"),
    ("guides = ['se3', 'gps']", r"^c\.toml: guides = .*unknown name 'gps'"),
    ("tail = 1", r"^c\.toml: tail = 1: expected one of hold, reference"),
    ("rollouts = 5", r"^c\.toml: rollouts: unknown field of MPPIConfig"),
    ("[observer]\nvelocity_noise = -1.0", r"^c\.toml: observer\.velocity_noise = -1\.0: must be a finite number > 0"),
    ("[observer]\nspeed = 1", r"^c\.toml: observer\.speed: unknown field of ObserverParams"),
    ("observer = 3", r"^c\.toml: observer = 3: must be a ObserverParams|^c\.toml: observer = 3: must be an? "),
    ("[planner]\nclearance = inf", r"^c\.toml: planner\.clearance = inf"),
    ("control_period = 0.2", r"^c\.toml: control_period = 0\.2: must be <= dt"),
    ("K = ", r"^c\.toml: not valid TOML"),
    ("\x00\x01\x02", r"^c\.toml: not valid TOML"),
])
def test_a_bad_configuration_names_the_file_the_table_and_the_field(text, message):
    with pytest.raises(ValueError, match=message):
        MPPIConfig.from_toml(text, "c.toml")


def test_a_nested_list_of_types_names_the_entry():
    with pytest.raises(ValueError, match=r"^s\.toml: plant: gusts\[1\]\.length = -1"):
        SitlParams.from_toml("[plant]\n[[plant.gusts]]\nstart = 1.0\nlength = 0.5\namplitude = [1.0, 0.0, 0.0]\n"
                             "[[plant.gusts]]\nstart = 2.0\nlength = -1\namplitude = [1.0, 0.0, 0.0]\n", "s.toml")
    with pytest.raises(ValueError, match=r"length: missing"):
        Gust.from_toml("start = 1.0\namplitude = [1.0, 0.0, 0.0]\n", "g.toml")


def test_load_refuses_missing_huge_and_binary_files(tmp_path):
    with pytest.raises(ValueError, match="no such MPPIConfig file"):
        MPPIConfig.load(tmp_path / "none.toml")
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.truncate(100 * 2**20)  # 100 MB, sparse: refused on its size before it is read
    with pytest.raises(ValueError, match="must be at most"):
        MPPIConfig.load(big)
    junk = tmp_path / "junk.toml"
    junk.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ValueError, match="junk.toml"):
        MPPIConfig.load(junk)


def test_every_check_raises_a_field_error_with_the_value_shortened():
    with pytest.raises(FieldError) as info:
        validation.finite("x", "a" * 10_000)
    assert info.value.field == "x" and len(str(info.value)) < 200
    assert str(info.value.within("table")).startswith("table.x = ")
    for check, args in ((validation.integer, (True,)), (validation.vector, ([1.0, math.nan], 2)),
                        (validation.choice, ("c", ("a", "b"))), (validation.flag, (1,)),
                        (validation.names, (["a", "a"], ("a",))), (validation.instance, (1, str))):
        with pytest.raises(FieldError, match=r"^f(\[\d\])? = "):
            check("f", *args)


def test_the_plant_file_is_the_fault_file(tmp_path):
    plant = faults.get("dryden-moderate")
    (tmp_path / "w.toml").write_text(faults.dumps(plant))
    assert PlantParams.load(tmp_path / "w.toml") == faults.load(tmp_path / "w.toml") == plant


def test_the_commands_fly_a_configuration_file_and_its_seed(tmp_path, capsys):
    import json

    from quadmppi.cli import main

    path = tmp_path / "small.toml"
    MPPIConfig(K=64, N=8, seed=7).save(path)
    out = tmp_path / "t3.json"
    assert main(["table3", "--loops", "1", "--controllers", "mppi", "--trajectories", "line", "--config", str(path),
                 "--json", str(out), "--no-progress"]) == 0
    flown = json.loads(out.read_text())["provenance"]["controllers"]["mppi"]["config"]
    assert (flown["K"], flown["N"], flown["seed"]) == (64, 8, 7)


@pytest.mark.parametrize("argv, message", [
    (["fly", "circle", "--config", "{bad}"], "bad.toml: K = -3: must be an integer >= 1"),
    (["faults", "--config", "{bad}"], "bad.toml: K = -3"),
    (["table3", "--config", "paper", "--controllers", "se3"], "applies to MPPI only"),
    (["obstacles", "--config", "fast"], "expected default, paper or an MPPIConfig TOML file"),
    (["fly", "circle", "--controller", "se3", "--config", "{bad}"], "applies to --controller mppi only"),
])
def test_a_bad_configuration_file_is_one_line_and_exit_2(argv, message, tmp_path, capsys):
    from quadmppi.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("K = -3\n")
    try:
        code = main([a.replace("{bad}", str(bad)) for a in argv])
    except SystemExit as e:  # a usage error, from argparse
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("name", ["default", "paper", "obstacles"])
def test_the_committed_configuration_files_are_the_built_in_ones(name):
    from pathlib import Path

    from quadmppi.experiments.obstacles import obstacle_config

    built_in = {"default": MPPIConfig(), "paper": MPPIConfig.paper(), "obstacles": obstacle_config()}[name]
    path = Path(__file__).resolve().parents[1] / "configs" / f"{name}.toml"
    assert MPPIConfig.load(path) == built_in
