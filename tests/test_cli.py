"""The `quadmppi` command: outputs, JSON, and one-line errors with exit status 2."""
import json
import subprocess
import sys

import pytest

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
