"""The `quadmppi` command: outputs, JSON, and one-line errors with exit status 2."""
import json
import subprocess
import sys
import time

import pytest

import quadmppi as qm
from quadmppi.cli import main


def _one_line_error(capsys, argv, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err
    assert "Traceback" not in err


def test_unknown_trajectory_exits_2_with_one_line(capsys):
    _one_line_error(capsys, ["fly", "nosuch"], "nosuch", "circle")


def test_malformed_csv_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z\n0,0,0,1\n1,1,oops,1\n")
    _one_line_error(capsys, ["fly", str(bad)], "bad.csv", "line 3")
    _one_line_error(capsys, ["fly", str(tmp_path / "missing.csv")], "missing.csv")


@pytest.mark.parametrize("argv, word", [(["fly", "circle", "--loops", "0"], "--loops"),
                                         (["fly", "circle", "--config", "fast"], "--config"),
                                         (["fly"], "trajectory")])
def test_bad_arguments_exit_2_with_one_line(capsys, argv, word):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and word in err


def test_fly_writes_json_plots_and_log(tmp_path, capsys):
    out, js = tmp_path / "out", tmp_path / "r.json"
    assert main(["fly", "circle", "--loops", "1", "--K", "256", "--out", str(out), "--json", str(js), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "error mean" in text and "iteration" in text
    r = json.loads(js.read_text())
    for key in ("trajectory", "controller", "config", "loops", "error_mean_m", "error_std_m", "error_max_m"):
        assert key in r
    assert r["trajectory"] == "circle" and r["controller"] == "mppi" and r["loops"] == 1
    assert set(r["iteration_ms"]) >= {"p50", "p99", "max"}
    assert 0 <= r["error_mean_m"] <= r["error_max_m"] < 1.0
    assert {p.name for p in out.iterdir()} == {"circle_path.png", "circle_error.png", "circle_log.npz"}
    from quadmppi.sim import FlightLog

    log = FlightLog.load(out / "circle_log.npz")
    assert log.metrics()["error_mean_m"] == pytest.approx(r["error_mean_m"])


def test_console_script_entry_point_runs():
    r = subprocess.run([sys.executable, "-m", "quadmppi.cli", "fly", "nosuch"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1


def test_table3_on_one_short_loop_gives_complete_json(tmp_path, capsys):
    js, out = tmp_path / "t3.json", tmp_path / "t3"
    argv = ["table3", "--loops", "1", "--trajectories", "slanted_circle", "--json", str(js), "--out", str(out),
            "--no-progress"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "0.412 ± 0.068" in text  # the paper's MPPI entry printed beside ours
    rows = json.loads(js.read_text())["rows"]
    assert [r["trajectory"] for r in rows] == ["slanted_circle"]
    r = rows[0]
    assert r["v_max"] == pytest.approx(5.652, rel=0.03) and r["a_max"] == pytest.approx(5.289, rel=0.03)
    assert set(r["results"]) == {"mppi", "mpc", "se3"}
    for res in r["results"].values():
        assert set(res) == {"mean", "std", "max"}
        assert 0 <= res["mean"] <= res["max"] < 2.0 and res["std"] >= 0
    assert (out / "table3.csv").read_text().count("\n") == 4  # header + 3 controllers
    prov = json.loads(js.read_text())["provenance"]
    assert prov["command_line"].startswith("quadmppi table3 --loops 1") and prov["seed"] == 0
    assert set(prov["controllers"]) == {"mppi", "mpc", "se3"}
    assert prov["controllers"]["mppi"]["config"]["K"] == 896 and "horizon" in prov["controllers"]["mpc"]["params"]
    assert (out / "fig6_slanted_circle.png").stat().st_size > 10_000


def test_table3_rejects_unknown_controller(capsys):
    with pytest.raises(SystemExit) as e:
        main(["table3", "--controllers", "mppi,pid"])
    assert e.value.code == 2 and "pid" in capsys.readouterr().err


@pytest.mark.parametrize("controller", ["se3", "mpc"])
def test_fly_with_baseline_controller(controller, tmp_path, capsys):
    js = tmp_path / "r.json"
    assert main(["fly", "slanted_circle", "--loops", "1", "--controller", controller, "--json", str(js), "--no-progress"]) == 0
    r = json.loads(js.read_text())
    assert r["controller"] == controller and r["error_mean_m"] < 1.0


def test_timing_command_json_and_plot(tmp_path, capsys):
    js = tmp_path / "t.json"
    assert main(["timing", "--K", "64", "128", "--N", "5", "--iterations", "5", "--json", str(js),
                 "--out", str(tmp_path), "--no-progress"]) == 0
    r = json.loads(js.read_text())
    assert r["backend"] == "cpu" and r["threads"] >= 1 and r["device"]
    assert [(x["K"], x["N"]) for x in r["results"]] == [(64, 5), (128, 5)]
    for x in r["results"]:
        assert 0 < x["median_ms"] <= x["p99_ms"] <= x["max_ms"]
    assert (tmp_path / "timing_cpu.png").exists()
    assert "median ms" in capsys.readouterr().out
    prov = r["provenance"]
    assert prov["command_line"].startswith("quadmppi timing --K 64 128") and prov["quadmppi_version"]
    assert prov["K"] == [64, 128] and prov["N"] == [5] and prov["iterations"] == 5


def test_timing_paced_says_so_and_records_it(tmp_path, capsys):
    js = tmp_path / "t.json"
    t0 = time.monotonic()
    assert main(["timing", "--K", "64", "--N", "5", "--iterations", "3", "--paced", "--json", str(js),
                 "--no-progress"]) == 0
    # 20 warm-up and 3 timed iterations, each started on its own 10 ms tick
    assert time.monotonic() - t0 >= 23 * qm.MPPIConfig().control_period
    r = json.loads(js.read_text())
    assert r["paced"] is True and r["provenance"]["paced"] is True
    assert "paced at 100 Hz" in capsys.readouterr().out.splitlines()[0]


def test_faults_command_table_json_and_figure(tmp_path, capsys):
    js, out = tmp_path / "f.json", tmp_path / "f"
    fault_file = tmp_path / "heavy.toml"
    fault_file.write_text('[vehicle]\nmass_scale = 1.3\n')
    argv = ["faults", "--faults", "mass+20", str(fault_file), "--trajectories", "circle", "--loops", "1",
            "--controllers", "mppi,mppi-plain,se3", "--json", str(js), "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "mass+20" in text and "heavy" in text and "η̂ / η" in text
    runs = json.loads(js.read_text())["runs"]
    assert [(r["fault"], r["controller"]) for r in runs] == [
        (f, c) for f in ("mass+20", "heavy") for c in ("mppi", "mppi-plain", "se3")]
    for r in runs:
        assert {"fault", "trajectory", "controller", "error_mean_m", "error_max_m", "diverged"} <= set(r)
        assert 0 <= r["error_mean_m"] <= r["error_max_m"] and r["diverged"] is False
    by = {(r["fault"], r["controller"]): r for r in runs}
    for f, m in (("mass+20", 1.2), ("heavy", 1.3)):
        assert by[(f, "mppi")]["thrust_scale_true"] == pytest.approx(1 / m, rel=1e-6)
        assert by[(f, "mppi")]["thrust_scale_est"] == pytest.approx(1 / m, rel=0.03)
        assert by[(f, "mppi")]["error_mean_m"] < by[(f, "mppi-plain")]["error_mean_m"]
    assert (out / "faults.png").stat().st_size > 10_000
    assert (out / "faults.csv").read_text().count("\n") == 7
    prov = json.loads(js.read_text())["provenance"]
    assert prov["command_line"].startswith("quadmppi faults") and prov["seed"] == 0
    assert set(prov["faults"]) == {"mass+20", "heavy"} and "mass = 1.573" in prov["faults"]["heavy"]


@pytest.mark.parametrize("argv, word", [
    (["faults", "--faults", "windy"], "windy"),
    (["faults", "--controllers", "mppi,pid"], "pid"),
])
def test_faults_rejects_bad_names(capsys, argv, word):
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and word in err and "Traceback" not in err


def test_fly_under_a_fault(tmp_path, capsys):
    js = tmp_path / "r.json"
    assert main(["fly", "circle", "--fault", "mass+20", "--loops", "1", "--json", str(js), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "fault" in text and "mass+20" in text and "η̂ / η" in text
    r = json.loads(js.read_text())
    assert r["fault"] == "mass+20" and r["error_mean_m"] < 0.05  # without the observer: 0.13 m


def test_px4_bad_url_exits_2_with_one_line(capsys):
    _one_line_error(capsys, ["px4", "circle", "--connect", "tcp://1.2.3.4:5760", "--K", "64"], "connect", "udpin")


def test_px4_bad_vehicle_file_exits_2_with_one_line(tmp_path, capsys):
    f = tmp_path / "quad.toml"
    f.write_text("[thrust_map]\nthr_mdl_fac = 3\n")
    _one_line_error(capsys, ["px4", "circle", "--vehicle", str(f)], "thr_mdl_fac", "3")


def test_px4_without_a_vehicle_exits_2_with_one_line(capsys):
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    _one_line_error(capsys, ["px4", "circle", "--K", "64", "--timeout", "0.3", "--connect", f"udpin://127.0.0.1:{port}"],
                    "heartbeat")


@pytest.mark.parametrize("argv, word", [(["sitl", "--at", "1,2"], "X,Y,Z"), (["sitl", "--offboard", "nowhere"],
                                                                           "HOST:PORT")])
def test_sitl_bad_arguments_exit_2_with_one_line(capsys, argv, word):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and word in err


def test_sitl_bad_rate_exits_2_with_one_line(capsys):
    _one_line_error(capsys, ["sitl", "--rate", "0"], "rate")


def test_version_is_the_installed_one(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"quadmppi {version('quadmppi')}"


@pytest.mark.parametrize("argv, words", [
    (["fly", "circle", "--controller", "se3", "--K", "256"], ("--K 256", "se3", "mppi")),
    (["fly", "circle", "--controller", "se3-plain", "--N", "30"], ("--N 30", "se3-plain")),
    (["fly", "circle", "--controller", "mpc", "--N", "30"], ("--N 30", "mpc", "horizon")),
    (["fly", "circle", "--controller", "mpc", "--K", "64"], ("--K 64", "mpc")),
    (["fly", "circle", "--controller", "se3", "--config", "paper"], ("--config paper", "se3")),
    (["px4", "circle", "--controller", "se3", "--K", "64", "--timeout", "0.1"], ("--K 64", "se3")),
])
def test_mppi_options_with_another_controller_are_refused(capsys, argv, words):
    _one_line_error(capsys, argv, *words)


ON_START = 'name = "onstart"\ntrajectory = "pillar_line"\n[[obstacles.sphere]]\ncentre = [-10.0, 0.0, 3.2]\nradius = 0.5\n'


@pytest.mark.parametrize("command", [["fly", "pillar_line", "--controller", "se3"], ["obstacles"]])
def test_a_start_in_collision_exits_2_with_a_reason(tmp_path, capsys, command):
    scene = tmp_path / "onstart.toml"
    scene.write_text(ON_START)
    _one_line_error(capsys, [*command, "--scene", str(scene), "--no-progress"], "starts in collision",
                    "(-10.000, 0.000, 3.000) m", "onstart", "clearance -0.550 m")


def test_timing_cuda_without_a_gpu_exits_2_with_one_line(capsys):
    from quadmppi.mppi import cuda

    if cuda.unavailable_reason() is None:
        pytest.skip("a GPU is present: this test checks the one-line refusal on a machine without one")
    _one_line_error(capsys, ["timing", "--backend", "cuda", "--K", "64", "--N", "5", "--iterations", "1",
                             "--no-progress"], "backend='cuda' is not available")


def test_fly_json_and_log_carry_the_provenance(tmp_path, capsys):
    import shlex

    from quadmppi.sim import FlightLog

    js, out = tmp_path / "r.json", tmp_path / "out"
    argv = ["fly", "circle", "--controller", "se3", "--loops", "1", "--seed", "7", "--fault", "mass+20",
            "--json", str(js), "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    r = json.loads(js.read_text())
    prov = r["provenance"]
    assert prov["command_line"] == shlex.join(["quadmppi", *argv])
    assert prov["seed"] == 7 and prov["fault"] == "mass+20" and prov["controller"]["name"] == "se3"
    assert prov["plant"]["params"]["vehicle"]["mass"] == pytest.approx(1.2 * 1.21)
    assert "kp_xy" in prov["controller"]["gains"] and prov["quadmppi_version"]
    assert FlightLog.load(out / "circle_log.npz").provenance_dict() == prov
    assert r["over_budget"] is False and r["control_period_s"] == 0.01


def test_baseline_through_a_scene_notes_it_ignores_obstacles_and_draws_them(tmp_path, capsys, monkeypatch):
    import quadmppi.plots as plots

    drawn = []
    draw = plots._draw_scene
    monkeypatch.setattr(plots, "_draw_scene", lambda ax, scene, *a, **k: (drawn.append(scene.name), draw(ax, scene, *a, **k)))
    js, out = tmp_path / "r.json", tmp_path / "out"
    assert main(["fly", "pillar_line", "--controller", "se3", "--loops", "1", "--scene", "pillar", "--json", str(js),
                 "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "se3 ignores obstacles" in err and "'pillar'" in err
    assert "Warning" not in err  # the library's SceneWarning is said once, as that note
    r = json.loads(js.read_text())
    assert r["collisions"] >= 1 and r["provenance"]["scene"]["name"] == "pillar"
    assert drawn == ["pillar"] and (out / "pillar_line_path.png").exists()


@pytest.mark.parametrize("trajectory, noted", [("eight", True), ("circle", False)])
def test_fly_through_a_scene_laid_out_for_another_reference_says_so(trajectory, noted, capsys):
    # swinging names circle: a note for another reference, none for its own
    assert main(["fly", trajectory, "--controller", "se3", "--loops", "1", "--scene", "swinging", "--no-progress"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "laid out for" in line]
    assert err == ([f"quadmppi: note: scene 'swinging' is laid out for trajectory 'circle'; flying '{trajectory}' "
                    "through it"] if noted else [])


def test_fly_over_the_control_period_warns_and_says_so_in_the_json(tmp_path, capsys, monkeypatch):
    import numpy as np

    import quadmppi.sim as sim

    real = sim.fly

    def slow(*a, **k):  # every iteration took 23 ms (the control period is 10 ms)
        log = real(*a, **k)
        return log.replace(compute_time=np.full(len(log), 0.023))

    monkeypatch.setattr(sim, "fly", slow)
    js = tmp_path / "r.json"
    assert main(["fly", "circle", "--controller", "se3", "--loops", "1", "--json", str(js), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "warning" in err and "23.00 ms" in err and "10 ms" in err
    r = json.loads(js.read_text())
    assert r["over_budget"] is True and r["control_period_s"] == 0.01


# -- issue #12: waypoints flown as given, feasibility, passes ----------------------------------

def _csv(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_fly_warns_of_an_infeasible_csv_and_refuses_it_with_strict(tmp_path, capsys):
    path = _csv(tmp_path, "fast.csv", "t,x,y,z\n0,0,0,2\n0.5,10,0,2\n")  # 10 m in 0.5 s
    _one_line_error(capsys, ["fly", path, "--strict"], "collective thrust", "--strict")
    assert main(["fly", path, "--K", "256", "--no-progress"]) in (0, 1)
    out = capsys.readouterr()
    assert "cannot fly this reference" in out.err and "collective thrust" in out.err
    assert "‖v‖max" in out.out and "1 pass" in out.out


def test_fly_refuses_degrees_and_misplaced_options(tmp_path, capsys):
    deg = _csv(tmp_path, "deg.csv", "t,x,y,z,yaw\n0,0,0,1,0\n2,2,0,1,90\n4,2,2,1,180\n")
    _one_line_error(capsys, ["fly", deg], "radians")
    timed = _csv(tmp_path, "timed.csv", "t,x,y,z\n0,0,0,1\n2,2,0,1\n")
    _one_line_error(capsys, ["fly", timed, "--speed", "3"], "--speed", "gives its times")
    _one_line_error(capsys, ["fly", "circle", "--accel", "3"], "--speed/--accel")
    _one_line_error(capsys, ["fly", timed, "--loops", "2"], "flown once", "closed path")


def test_fly_a_closed_csv_twice_and_an_untimed_one(tmp_path, capsys):
    square = "".join(f"{x},{y},2\n" for x, y in ((0, 0), (4, 0), (4, 4), (0, 4), (0, 0)))
    untimed = _csv(tmp_path, "sq.csv", "x,y,z\n" + square)
    js = tmp_path / "m.json"
    assert main(["fly", untimed, "--loops", "2", "--speed", "2", "--accel", "2", "--K", "256", "--no-progress",
                 "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "2 passes of the waypoints" in out
    d = json.loads(js.read_text())
    assert d["provenance"]["trajectory"]["allocation"] == {"speed": 2.0, "accel": 2.0}


def test_a_slow_controller_build_says_it_is_compiling(capsys):
    import time as _time

    from quadmppi import cli

    with cli._CompilingNote(delay=0.1):
        _time.sleep(0.4)  # a slow build (a cold Numba cache)
    err = capsys.readouterr().err
    assert err.count("compiling the kernels") == 1 and len(err.strip().splitlines()) == 1
    with cli._CompilingNote(delay=0.1):
        pass  # a fast build says nothing
    _time.sleep(0.3)
    assert capsys.readouterr().err == ""


def test_fly_under_cpu_load_counts_and_prints_its_deadline_misses(tmp_path, capsys):
    js = tmp_path / "m.json"
    # How many steps miss, and what that costs, depends on the machine and what else runs on it
    # (benchmarks/RESULTS.md has the measured figures); the injected stalls of test_deadline.py
    # test the behaviour. Here: the run completes, and the misses are counted, logged and printed.
    code = main(["fly", "circle", "--loops", "1", "--K", "2048", "--cpu-load", "2", "--no-progress", "--json", str(js)])
    out = capsys.readouterr().out
    d = json.loads(js.read_text())
    assert code == (1 if d["diverged"] else 0)
    assert d["deadline_s"] == pytest.approx(0.0095) and d["cpu_load"] == 2
    assert f"deadline misses            {d['deadline_misses']} of" in out
    _one_line_error(capsys, ["fly", "circle", "--controller", "se3", "--deadline", "5"], "--deadline", "mppi")
