"""Sweeps and tuning (issue #14): specs as files, runs on a local pool or Ray with the same
numbers, rows written whole and resumed, a seeded search that the number of workers does not
change, and the README's tuning table generated from its spec."""
import json
import math
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import quadmppi as qm
from quadmppi.cli import main
from quadmppi.experiments import sweep as sw
from quadmppi.experiments.backends import LocalPool

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "configs"


def _spec(tmp_path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _science(rows):
    """The rows without their timing columns (which depend on the machine), as exact reprs."""
    return [{k: repr(v) for k, v in r.items() if k not in sw.TIMING_FIELDS} for r in rows]


# ------------------------------------------------------------------------------------ specs


def test_table3_seeds_is_table3_times_ten_seeds():
    spec = sw.SweepSpec.named(CONFIGS / "table3_seeds.toml")
    runs = sw.expand(spec, CONFIGS)
    assert len(runs) == 3 * 4 * 10 and len({r.run_id for r in runs}) == len(runs)
    assert {(r.controller, r.trajectory) for r in runs} == {(c, t) for c in ("mppi", "mpc", "se3")
                                                           for t in qm.trajectories.NAMES}
    assert all((r.mppi is None) == (r.controller != "mppi") for r in runs)
    assert {r.mppi for r in runs if r.mppi is not None} == {qm.MPPIConfig(seed=s) for s in range(10)}
    assert {r.loops for r in runs} == {20.0}


def test_the_tuning_spec_changes_one_thing_per_row_and_ends_at_the_default():
    spec = sw.SweepSpec.named(CONFIGS / "tuning.toml")
    cfgs = list(sw.configs(spec, CONFIGS).values())
    assert cfgs[0] == qm.MPPIConfig.paper()
    assert cfgs[-1] == qm.MPPIConfig()
    for v, before, after in zip(spec.config[1:], cfgs, cfgs[1:]):
        assert v.base == spec.config[spec.config.index(v) - 1].name  # each row builds on the one above
        changed = {f for f in qm.MPPIConfig.__dataclass_fields__ if getattr(before, f) != getattr(after, f)}
        assert changed and changed <= set(v.changes)


def test_the_readme_tuning_table_is_the_spec_s():
    """The README's table sits between the markers that `benchmarks/readme_tuning.py` rewrites,
    with one row per configuration of configs/tuning.toml and one column per trajectory."""
    text = (REPO / "README.md").read_text()
    m = re.search(r"<!-- sweep: configs/tuning.toml -->\n(.*?)\n<!-- /sweep -->", text, re.S)
    assert m, "the README's tuning table has lost its markers"
    lines = m.group(1).strip().splitlines()
    spec = sw.SweepSpec.named(CONFIGS / "tuning.toml")
    assert [c.strip() for c in lines[0].strip("|").split("|")] == ["configuration", *spec.trajectories]
    assert [ln.strip("|").split("|")[0].strip() for ln in lines[2:]] == [v.name for v in spec.config]
    for ln in lines[2:]:
        vals = [float(c.strip().strip("*")) for c in ln.strip("|").split("|")[1:]]
        assert len(vals) == len(spec.trajectories) and all(0 < v < 1 for v in vals)


@pytest.mark.parametrize("text, message", [
    ('controllers = ["mppi", "lqr"]', "controllers = "),
    ("seeds = [0, 0]", "seeds = (0, 0): a seed is given twice"),
    ("seeds = [-1]", "seeds[0] = -1"),
    ("loops = 0", "loops = 0"),
    ('trajectories = ["circle"]\nscenes = ["pillar"]', "trajectories = ('circle',): must be empty with scenes"),
    ('scenes = ["pillar"]\ncontrollers = ["se3"]', "must be [\"mppi\"] with scenes"),
    ('scenes = ["pillar"]\nfaults = ["wind"]', "faults = ('wind',)"),
    ('faults = ["windy"]', "unknown name 'windy'"),
    ("[[config]]\nchanges = { lam = -1.0 }", "config[0].changes.lam = -1.0"),
    ("[[config]]\nchanges = { lamda = 1.0 }", "config[0].changes.lamda: unknown field of MPPIConfig"),
    ("[[config]]\nchanges = { seed = 3 }", "config[0].changes.seed: the spec's seeds set it"),
    ('[[config]]\nname = "a"\n[[config]]\nname = "a"', "two configs have the same name"),
    ('[tune]\n[[tune.param]]\nname = "colour"', "tune.param[0].name = 'colour'"),
    ('[tune]\n[[tune.param]]\nname = "lam"\nlow = 10.0\nhigh = 1.0', "tune.param[0].high = 1.0: must be > low"),
    ('[tune]\n[[tune.param]]\nname = "K"\nlow = 0.5\nhigh = 8.0', "tune.param[0].low = 0.5: K is an integer"),
    ("[tune]\ntrials = 0\n[[tune.param]]\nname = 'lam'", "tune.trials = 0"),
    ("[tune]", "tune.param = (): must be one or more"),
])
def test_a_bad_spec_names_the_file_and_the_field(tmp_path, text, message):
    p = _spec(tmp_path, text)
    with pytest.raises(ValueError) as exc:
        sw.SweepSpec.named(p)
    assert str(p) in str(exc.value) and message in str(exc.value)


@pytest.mark.parametrize("text, message", [
    ('[[config]]\nbase = "nosuch"', "config[0].base = 'nosuch': expected default, paper, obstacles, an earlier"),
    ('[[config]]\nbase = "missing.toml"', "missing.toml"),
    ('[[config]]\nchanges = { dt = 0.005 }', "control_period = 0.01: must be <= dt = 0.005"),
    ('faults = ["nosuch.toml"]', "nosuch.toml"),
])
def test_what_only_the_runs_can_check_is_refused_before_any_flight(tmp_path, text, message, capsys):
    p = _spec(tmp_path, text)
    spec = sw.SweepSpec.named(p)
    with pytest.raises((ValueError, OSError), match=re.escape(message)):
        sw.expand(spec, tmp_path)
    assert main(["sweep", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("quadmppi: error:") and message in err[0]


def test_a_spec_file_s_paths_are_relative_to_the_spec(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "base.toml").write_text(qm.MPPIConfig(lam=42.0).to_toml())
    (tmp_path / "sub" / "windy.toml").write_text(qm.sim.faults.dumps(qm.sim.faults.get("wind"), "windy"))
    p = _spec(tmp_path / "sub", 'controllers = ["mppi"]\ntrajectories = ["circle"]\nfaults = ["windy.toml"]\n'
              '[[config]]\nbase = "base.toml"\nchanges = { c_p = 100.0 }\n')
    (run,) = sw.expand(sw.SweepSpec.named(p), p.parent)
    assert run.mppi == qm.MPPIConfig(lam=42.0, c_p=100.0)
    assert run.plant == qm.sim.faults.get("wind")


# ------------------------------------------------------------------------------------- runs


def test_a_row_is_the_flight_it_names():
    """fly_run flies what the row says: the same numbers as the flight made by hand, and on a
    plant 20 % heavier the thrust scale the model lacks is m_model / m_true = 1/1.2."""
    spec = sw.SweepSpec(controllers=("mppi", "se3"), trajectories=("circle",), faults=("none", "mass+20"),
                        seeds=(3,), loops=0.3)
    runs = {r.run_id: r for r in sw.expand(spec)}
    row = sw.fly_run(runs["mppi:default/none/circle/s3"])
    log = qm.sim.fly(qm.MPPIController(qm.VehicleParams.paper_sim(), qm.MPPIConfig(seed=3)),
                     qm.trajectories.get("circle"), loops=0.3, seed=3)
    assert row["error_mean_m"] == log.metrics()["error_mean_m"]
    assert row["error_max_m"] == log.metrics()["error_max_m"]
    heavy = sw.fly_run(runs["mppi:default/mass+20/circle/s3"])
    assert heavy["thrust_scale_true"] == pytest.approx(1 / 1.2, rel=1e-9)
    assert 0.7 < heavy["thrust_scale_est"] < 1.0  # the observer has found most of it
    se3 = sw.fly_run(runs["se3/none/circle/s3"])
    assert math.isnan(se3["thrust_scale_est"]) and se3["config"] == "" and not se3["diverged"]


def test_rows_read_back_exactly(tmp_path):
    rows = [dict(zip(sw.ROW_FIELDS, ["a/b", "c", "mppi", "circle", "", "none", 3, 0.5, 0.1 + 0.2, 1e-17, math.inf,
                                     math.nan, True, 2, 0.25, 1.0, 1 / 3, 0.3, 0.9, 1.5]))]
    sw.write_rows(rows, tmp_path / "runs.csv")
    back = sw.read_rows(tmp_path / "runs.csv")
    assert _science(back) == _science(rows) and back[0]["seed"] == 3 and back[0]["diverged"] is True
    assert [p.name for p in tmp_path.iterdir()] == ["runs.csv"]  # no temporary left
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="other.csv: not a file of sweep rows"):
        sw.read_rows(tmp_path / "other.csv")


def test_rows_as_parquet(tmp_path):
    pytest.importorskip("pyarrow", reason="--format parquet needs pyarrow (pip install 'quadmppi[ray]')")
    rows = [dict(zip(sw.ROW_FIELDS, ["a", "c", "mppi", "circle", "", "none", 3, 0.5, 0.1 + 0.2, 1e-17, math.inf,
                                     math.nan, False, 0, 0.25, 1.0, 1 / 3, 0.3, 0.9, 1.5]))]
    sw.write_rows(rows, tmp_path / "runs.parquet", "parquet")
    assert _science(sw.read_rows(tmp_path / "runs.parquet")) == _science(rows)


def test_the_summary_is_the_arithmetic_of_the_rows():
    def row(c, t, s, e, mx, div=False):
        return {"config": c, "controller": "mppi", "trajectory": t, "scene": "", "fault": "none", "seed": s,
                "error_mean_m": e, "error_max_m": mx, "diverged": div, "collisions": 0}

    rows = [row("a", "eight", 0, 0.1, 0.3), row("a", "eight", 1, 0.3, 0.5), row("a", "line", 0, 0.2, 0.9, True),
            row("b", "eight", 0, 0.05, 0.1)]
    s = {(x["configuration"], x["factor"], x["level"]): x for x in sw.summary(rows)}
    a = s[("mppi:a", "all", "all")]
    assert a["runs"] == 3 and a["mean_m"] == pytest.approx(0.2) and a["worst_mean_m"] == 0.3
    assert a["max_m"] == 0.9 and a["diverged"] == 1 and a["std_m"] == pytest.approx(math.sqrt(2 / 3) / 10)
    assert s[("mppi:a", "trajectory", "eight")]["mean_m"] == pytest.approx(0.2)
    table = sw.markdown_table(rows, "trajectory").splitlines()
    assert table[0] == "| configuration | eight | line |"
    assert table[2] == "| a | 0.200 | 0.200 |" and table[3] == "| b | 0.050 | — |"


SMALL = """controllers = ["mppi", "se3"]
trajectories = ["circle"]
seeds = [0, 1]
loops = 0.2
[[config]]
name = "default"
[[config]]
name = "lam300"
changes = { lam = 300.0 }
"""


def test_one_worker_and_two_give_the_same_rows_in_run_order(tmp_path):
    spec = sw.SweepSpec.from_toml(SMALL)
    runs = sw.expand(spec)
    sw.warm_up(runs)
    with LocalPool(1) as one:
        a = sw.run_sweep(runs, one)
    with LocalPool(2) as two:
        b = sw.run_sweep(runs, two)
    assert [r["run_id"] for r in a] == [r.run_id for r in runs]
    assert _science(a) == _science(b)
    assert a[0]["error_mean_m"] != a[1]["error_mean_m"]  # the seed does change MPPI's run
    assert a[4]["error_mean_m"] == a[5]["error_mean_m"]  # SE(3) on the nominal plant: no noise to seed


def test_a_failing_run_is_named(tmp_path):
    spec = sw.SweepSpec(controllers=("se3",), trajectories=("circle",), loops=0.1)
    (run,) = sw.expand(spec)
    bad = run.__class__(**{**run.__dict__, "trajectory": "nosuch"})
    with LocalPool(1) as pool, pytest.raises(ValueError, match="run se3/none/circle/s0: ValueError: .*nosuch"):
        sw.run_sweep([bad], pool)


# ------------------------------------------------------------------------------- the command


FAST = """controllers = ["se3"]
trajectories = ["circle", "line"]
seeds = [0, 1, 2]
loops = 0.5
"""


def test_the_command_writes_rows_summary_and_plots(tmp_path, capsys):
    p = _spec(tmp_path, FAST)
    out = tmp_path / "o"
    assert main(["sweep", str(p), "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "6 runs (6 to fly), local pool" in printed and "on 2 workers" in printed
    rows = sw.read_rows(out / "runs.csv")
    assert len(rows) == 6 and {r["trajectory"] for r in rows} == {"circle", "line"}
    assert {p.name for p in out.iterdir()} == {"runs.csv", "summary.md", "summary.txt", "sweep.json",
                                               "box_trajectory.png"}
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["complete"] and meta["flown"] == 6 and meta["provenance"]["spec"].startswith("name = \"s\"")
    assert "| se3 |" in (out / "summary.md").read_text()


def test_resume_flies_only_the_missing_runs(tmp_path, capsys):
    p = _spec(tmp_path, FAST)
    out = tmp_path / "o"
    assert main(["sweep", str(p), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    rows = sw.read_rows(out / "runs.csv")
    sw.write_rows(rows[:2] + rows[4:], out / "runs.csv")  # two runs lost, as after an interrupt
    capsys.readouterr()
    assert main(["sweep", str(p), "--out", str(out), "--workers", "1", "--no-progress", "--resume"]) == 0
    io = capsys.readouterr()
    assert "resuming: 4 of 6 runs already done" in io.err and "6 runs (2 to fly)" in io.out
    again = sw.read_rows(out / "runs.csv")
    assert [r["run_id"] for r in again] == [r["run_id"] for r in rows]
    kept = [0, 1, 4, 5]
    assert [again[i]["wall_s"] for i in kept] == [rows[i]["wall_s"] for i in kept]  # not flown again
    assert _science(again) == _science(rows)  # and the two flown again are the same runs
    assert json.loads((out / "sweep.json").read_text())["flown"] == 2


def test_resume_refuses_the_rows_of_another_spec(tmp_path, capsys):
    p = _spec(tmp_path, FAST)
    out = tmp_path / "o"
    assert main(["sweep", str(p), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    p.write_text(FAST.replace("loops = 0.5", "loops = 0.4"))
    capsys.readouterr()
    assert main(["sweep", str(p), "--out", str(out), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds the runs of another spec" in err[0]


def test_an_interrupted_sweep_keeps_its_finished_rows_and_resumes(tmp_path):
    """SIGINT in the middle: exit 130 with one line, the finished runs' rows on disk; --resume
    then flies only the others."""
    p = _spec(tmp_path, FAST.replace("seeds = [0, 1, 2]", "seeds = [0, 1, 2, 3]").replace("0.5", "1.0"))
    out = tmp_path / "o"
    argv = [sys.executable, "-m", "quadmppi.cli", "sweep", str(p), "--out", str(out), "--workers", "1"]
    # SIGINT as a terminal delivers it, even where this test runs with it ignored (a background job)
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "runs.csv").is_file() and len(sw.read_rows(out / "runs.csv")) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip().splitlines() == ["quadmppi: interrupted"]
    done = len(sw.read_rows(out / "runs.csv"))
    assert 2 <= done < 8
    res = subprocess.run(argv + ["--resume"], capture_output=True, text=True, cwd=tmp_path, timeout=180)
    assert res.returncode == 0, res.stderr
    assert f"resuming: {done} of 8 runs already done" in res.stderr
    assert json.loads((out / "sweep.json").read_text())["flown"] == 8 - done
    assert len(sw.read_rows(out / "runs.csv")) == 8


def test_bad_command_lines_are_one_line_and_exit_2(tmp_path, capsys):
    nothing = _spec(tmp_path, FAST, "plain.toml")
    for argv, message in [(["sweep", str(tmp_path / "no.toml")], "no such file"),
                          (["sweep", str(tmp_path / "x.csv")], "expected a .toml file"),
                          (["tune", str(nothing)], "has no [tune] table"),
                          (["sweep", str(nothing), "--workers", "0"], "must be >= 1")]:
        try:
            status = main(argv)
        except SystemExit as exc:  # argparse's errors exit from the parser
            status = exc.code
        assert status == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (argv, err)


# --------------------------------------------------------------------------------------- Ray


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head(tmp_path_factory):
    """`ray start --head` on this machine (2 CPUs), stopped after the module's tests."""
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install 'quadmppi[ray]'); its path is not "
                                      "tested without it")
    ray_bin = Path(sys.executable).with_name("ray")
    port = _free_port()
    temp = Path(f"/tmp/qmray{os.getpid()}")  # Ray's socket paths must stay short
    # Ray >= 2.61 authenticates every cluster with a token (RAY_AUTH_MODE=token by default) and
    # refuses to start a head without one: the head and this process (the client) share one.
    token = os.environ.get("RAY_AUTH_TOKEN") or secrets.token_hex(16)
    mp = pytest.MonkeyPatch()
    mp.setenv("RAY_AUTH_TOKEN", token)
    proc = subprocess.Popen([str(ray_bin), "start", "--head", "--block", f"--port={port}", "--num-cpus=2",
                             "--include-dashboard=false", f"--temp-dir={temp}", "--disable-usage-stats"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    yield f"127.0.0.1:{port}"
    mp.undo()
    proc.send_signal(signal.SIGTERM)  # --block: stopping it stops the head's processes
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
    subprocess.run(["rm", "-rf", str(temp)], check=False)


def test_ray_gives_the_rows_of_the_local_pool(tmp_path, capsys, ray_head):
    p = _spec(tmp_path, SMALL)
    assert main(["sweep", str(p), "--out", str(tmp_path / "local"), "--no-progress"]) == 0
    for _ in range(60):  # the head takes a few seconds to come up
        if main(["sweep", str(p), "--out", str(tmp_path / "ray"), "--no-progress", "--ray", ray_head]) == 0:
            break
        time.sleep(1.0)
    assert "Ray" in capsys.readouterr().out
    assert _science(sw.read_rows(tmp_path / "ray" / "runs.csv")) == \
        _science(sw.read_rows(tmp_path / "local" / "runs.csv"))


def test_ray_without_a_cluster_at_the_address_is_one_line(tmp_path, capsys):
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install 'quadmppi[ray]')")
    p = _spec(tmp_path, FAST)
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--ray", f"127.0.0.1:{_free_port()}",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no Ray cluster there" in err[0]


# -------------------------------------------------------------------------------------- tune


TUNE = """controllers = ["mppi"]
trajectories = ["circle"]
faults = ["wind"]
seeds = [0]
loops = 0.3
[tune]
sampler = "{sampler}"
trials = 4
batch = 2
heldout_seeds = [7]
finalists = 2
[[tune.param]]
name = "lam"
low = 20.0
high = 500.0
log = true
[[tune.param]]
name = "sigma"
low = 0.5
high = 2.0
[[tune.param]]
name = "N"
low = 8
high = 20
"""


def _tune(tmp_path, sampler: str, workers: int):
    from quadmppi.experiments import tune as tn

    spec = sw.SweepSpec.from_toml(TUNE.format(sampler=sampler))
    with LocalPool(workers) as pool:
        return tn.tune(spec, pool, tmp_path)


def test_tune_is_seeded_whatever_the_workers_and_judged_on_held_out_seeds(tmp_path):
    pytest.importorskip("optuna", reason="quadmppi tune needs Optuna (pip install 'quadmppi[tune]')")
    from quadmppi.experiments import tune as tn

    a, b = _tune(tmp_path, "tpe", 1), _tune(tmp_path, "tpe", 2)
    assert a["trials"] == b["trials"] and a["best"] == b["best"]
    assert a["trials"][0]["values"] == {"lam": 100.0, "sigma_scale": 1.0, "N": 15}  # the base is trial 0
    assert all(20.0 <= t["values"]["lam"] <= 500.0 and 8 <= t["values"]["N"] <= 20 for t in a["trials"])
    # each trial's value is the mean over its training runs; the held-out ones are other seeds
    train = [r for r in a["rows"] if r["config"] == "trial0"]
    assert len(train) == 1 and train[0]["seed"] == 0
    assert a["trials"][0]["value"] == pytest.approx(train[0]["error_mean_m"])
    held = {f["name"]: f for f in a["finalists"]}
    assert list(held)[0] == "base" and len(held) == 3
    base_rows = [r for r in a["rows"] if r["config"] == "base"]
    assert [r["seed"] for r in base_rows] == [7] and held["base"]["heldout"] == base_rows[0]["error_mean_m"]
    assert held[a["best"]]["heldout"] == min(f["heldout"] for f in a["finalists"])
    best = a["best_config"]
    if a["best"] == "base":
        assert best == qm.MPPIConfig()
    else:
        v = held[a["best"]]["values"]
        assert best.lam == v["lam"] and best.N == v["N"]
        assert best.sigma == pytest.approx(tuple(s * v["sigma_scale"] for s in qm.MPPIConfig().sigma))
    text = tn.format_report(a)
    assert "verdict:" in text and "held-out seeds [7]" in text


def test_tune_writes_a_configuration_every_command_loads(tmp_path, capsys):
    pytest.importorskip("optuna", reason="quadmppi tune needs Optuna (pip install 'quadmppi[tune]')")
    p = _spec(tmp_path, TUNE.format(sampler="tpe").replace("trials = 4", "trials = 2"))
    out = tmp_path / "t"
    assert main(["tune", str(p), "--out", str(out), "--workers", "2", "--no-progress", "--trials", "3"]) == 0
    assert "3 trials (tpe, seed 0, batch 2)" in capsys.readouterr().out
    cfg = qm.MPPIConfig.load(out / "best.toml")
    report = json.loads((out / "report.json").read_text())
    assert len(report["trials"]) == 3 and qm.MPPIConfig.from_toml(report["best_config"]) == cfg
    for f in ("report.md", "history.png", "importance.png", "runs.csv"):
        assert (out / f).is_file()
    assert main(["fly", "circle", "--config", str(out / "best.toml"), "--loops", "1", "--no-progress"]) == 0


def test_tune_with_cma_es_stays_in_its_bounds(tmp_path):
    pytest.importorskip("optuna", reason="quadmppi tune needs Optuna (pip install 'quadmppi[tune]')")
    pytest.importorskip("cmaes", reason="the CMA-ES sampler needs cmaes (pip install 'quadmppi[tune]')")
    r = _tune(tmp_path, "cmaes", 2)
    assert len(r["trials"]) == 4
    assert all(0.5 <= t["values"]["sigma_scale"] <= 2.0 and 8 <= t["values"]["N"] <= 20 for t in r["trials"])


def test_tune_refuses_held_out_seeds_it_trains_on(tmp_path):
    pytest.importorskip("optuna", reason="quadmppi tune needs Optuna (pip install 'quadmppi[tune]')")
    from quadmppi.experiments import tune as tn

    spec = sw.SweepSpec.from_toml(TUNE.format(sampler="tpe").replace("heldout_seeds = [7]", "heldout_seeds = [0, 9]"))
    with pytest.raises(ValueError, match=re.escape("tune.heldout_seeds: [0] are training seeds too")):
        tn.tune(spec, None, tmp_path)


def test_tune_refuses_what_it_cannot_search(tmp_path):
    pytest.importorskip("optuna", reason="quadmppi tune needs Optuna (pip install 'quadmppi[tune]')")
    from quadmppi.experiments import tune as tn

    two = sw.SweepSpec.from_toml(TUNE.format(sampler="tpe") + '[[config]]\nname = "a"\n[[config]]\nname = "b"\n')
    with pytest.raises(ValueError, match="tune starts from one configuration"):
        tn.tune(two, None, tmp_path)
    se3 = sw.SweepSpec.from_toml(TUNE.format(sampler="tpe").replace('["mppi"]', '["mppi", "se3"]'))
    with pytest.raises(ValueError, match="tune searches MPPI's parameters"):
        tn.tune(se3, None, tmp_path)


def test_a_scene_sweep_flies_mppi_through_each_scene_along_its_own_trajectory():
    spec = sw.SweepSpec.from_toml('scenes = ["pillar"]\nloops = 0.5\n[[config]]\nname = "small"\nbase = "obstacles"\n'
                                  'changes = { K = 512 }\n')
    (run,) = sw.expand(spec)
    scene = qm.world.load_scene("pillar")
    assert run.trajectory == scene.trajectory and run.scene == "pillar" and run.mppi.K == 512
    row = sw.fly_run(run)
    assert row["scene"] == "pillar" and row["collisions"] >= 0 and not row["diverged"]
    assert row["min_clearance_m"] < math.inf  # the clearance was measured along the flown path
