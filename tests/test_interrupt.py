"""Interrupted runs (issue #13, item 5): SIGINT / SIGTERM exit 130 / 143 with one line and no
partial file; `--resume` skips the finished runs and gives what an uninterrupted run gives;
no progress frames when stderr is not a terminal.

The commands run as subprocesses (`python -m quadmppi.cli`) with checkpoints under a temporary
XDG_CACHE_HOME; the signal is sent once the first run is checkpointed. SE(3) and MPC only: no
MPPI kernels, each run a fraction of a second."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadmppi import interrupt
from quadmppi.cli import build_parser, main

TABLE3 = ["table3", "--loops", "1", "--controllers", "se3,mpc"]  # 4 trajectories × 2 controllers = 8 runs
RUNS = 8


def _start(args, cache: Path):
    env = dict(os.environ, XDG_CACHE_HOME=str(cache))
    env.pop("NUMBA_DISABLE_JIT", None)
    return subprocess.Popen([sys.executable, "-m", "quadmppi.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # even if ignored here


def _run(args, cache: Path, timeout: float = 300.0):
    p = _start(args, cache)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def _checkpoints(cache: Path) -> list[Path]:
    """The finished runs' records (not a temporary file being written: pathlib's glob matches those)."""
    return sorted(p for p in (cache / "quadmppi" / "runs").glob("*/*.json") if not p.name.startswith("."))


def _interrupt_after_first_run(args, cache: Path, sig: int, timeout: float = 300.0):
    """Start the command, send `sig` once a run is checkpointed; (returncode, stderr)."""
    p = _start(args, cache)
    t0 = time.monotonic()
    while not _checkpoints(cache):
        if p.poll() is not None:
            pytest.fail(f"the command ended before a run was checkpointed: {p.returncode}\n{p.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            p.kill()
            pytest.fail("no run checkpointed in time")
        time.sleep(0.01)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    return p.returncode, err


def _lines(err: str) -> list[str]:
    """stderr's lines but the note of a first (cold-cache) compile."""
    return [ln for ln in err.splitlines() if not ln.startswith("quadmppi: note: compiling")]


def _comparable(doc: dict) -> dict:
    doc = json.loads(json.dumps(doc))
    doc.pop("wall_time_s", None)
    doc["provenance"].pop("command_line", None)
    return doc


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """An uninterrupted `table3` (with progress bars asked for: stderr is a pipe here)."""
    d = tmp_path_factory.mktemp("uninterrupted")
    rc, _, err = _run([*TABLE3, "--out", d / "out", "--json", d / "t3.json"], d / "cache")
    assert rc == 0, err
    assert not _checkpoints(d / "cache")  # removed once the results are written
    return d, err


def test_progress_bars_stay_off_when_stderr_is_not_a_terminal(uninterrupted):
    _, err = uninterrupted
    assert "\r" not in err and "it/s" not in err and "step/s" not in err, err


def test_table3_sigint_exits_130_leaves_nothing_and_resume_completes(uninterrupted, tmp_path):
    base, _ = uninterrupted
    out, js, cache = tmp_path / "out", tmp_path / "t3.json", tmp_path / "cache"
    args = [*TABLE3, "--out", out, "--json", js, "--no-progress"]
    rc, err = _interrupt_after_first_run(args, cache, signal.SIGINT)
    assert rc == 130, err
    assert _lines(err) == ["quadmppi: interrupted"], err
    assert not js.exists() and not out.exists()
    assert not list(tmp_path.glob(".*"))  # no temporary file left beside the outputs
    done = len(_checkpoints(cache))
    assert 1 <= done < RUNS

    rc, _, err = _run([*args, "--resume"], cache)
    assert rc == 0, err
    assert f"quadmppi: note: resuming: {done} of {RUNS} runs already done" in err.splitlines(), err
    assert not _checkpoints(cache)
    assert _comparable(json.loads(js.read_text())) == _comparable(json.loads((base / "t3.json").read_text()))
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in (base / "out").iterdir())
    assert (out / "table3.csv").read_bytes() == (base / "out" / "table3.csv").read_bytes()


def test_faults_sigterm_exits_143_and_resume_loads_the_finished_runs(tmp_path):
    out, js, cache = tmp_path / "out", tmp_path / "faults.json", tmp_path / "cache"
    args = ["faults", "--faults", "mass+20", "--controllers", "se3,se3-plain", "--loops", "1", "--out", out,
            "--json", js]  # 4 trajectories × 2 controllers
    rc, err = _interrupt_after_first_run(args, cache, signal.SIGTERM)
    assert rc == 143, err
    assert _lines(err) == ["quadmppi: terminated"], err
    assert not js.exists() and not out.exists()
    done = [json.loads(p.read_text()) for p in _checkpoints(cache)]
    assert 1 <= len(done) < 8

    rc, _, err = _run([*args, "--resume"], cache)
    assert rc == 0, err
    assert f"quadmppi: note: resuming: {len(done)} of 8 runs already done" in err.splitlines(), err
    runs = {(r["trajectory"], r["controller"]): r for r in json.loads(js.read_text())["runs"]}
    assert len(runs) == 8 and all(runs[r["trajectory"], r["controller"]] == r for r in done)
    assert sorted(p.name for p in out.iterdir()) == ["faults.csv", "faults.png"]
    assert not _checkpoints(cache)


# in-process: the signal handling and the checkpoint key


def test_sigterm_in_main_exits_143_with_one_line_and_restores_the_handler(monkeypatch, capsys, tmp_path):
    from quadmppi.experiments import table3

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))

    def flying(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises before this ends
        raise AssertionError("SIGTERM did not stop the run")

    monkeypatch.setattr(table3, "run_table3", flying)
    before = signal.getsignal(signal.SIGTERM)
    assert main(["table3", "--loops", "1", "--json", str(tmp_path / "t.json")]) == 143
    assert capsys.readouterr().err == "quadmppi: terminated\n"
    assert signal.getsignal(signal.SIGTERM) is before
    assert not (tmp_path / "t.json").exists()


@pytest.fixture
def sigint_as_at_start():
    """SIGINT as a command starts with it: the default handler, not blocked in the main thread
    (whatever the earlier tests of this worker left: under xdist this test once saw the signal
    go unhandled in 2 of 6 full runs, never alone), restored after."""
    handler = signal.getsignal(signal.SIGINT)
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, handler)
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def test_a_signal_while_the_results_are_written_waits_for_them(tmp_path, sigint_as_at_start):
    with pytest.raises(KeyboardInterrupt, match="after the results were written"):
        with interrupt.holding():
            interrupt.hold()
            signal.raise_signal(signal.SIGINT)  # delivered to this thread, now (os.kill may pick another)
            (tmp_path / "a").write_text("whole")
    assert (tmp_path / "a").read_text() == "whole"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with pytest.raises(interrupt.Terminated):  # a second signal: at once
        with interrupt.sigterm_raises(), interrupt.holding():
            interrupt.hold()
            signal.raise_signal(signal.SIGTERM)
            signal.raise_signal(signal.SIGTERM)
            raise AssertionError("the second SIGTERM did not stop the block")


def test_the_checkpoint_key_covers_what_determines_the_results(monkeypatch, tmp_path):
    from quadmppi.cli import _run_store

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))

    def key(*argv):
        store = _run_store(build_parser().parse_args(list(argv)))
        assert store.directory.parent == tmp_path / "quadmppi" / "runs"
        return store.directory.name

    k = key("faults", "--loops", "1")
    assert key("faults", "--loops", "1", "--resume", "--no-progress", "--out", "x", "--json", "y.json") == k
    assert key("faults", "--loops", "2") != k
    assert key("table3", "--loops", "1") != k
    fault = tmp_path / "f.toml"
    fault.write_text("[vehicle]\nmass = 1.1\n")
    kf = key("faults", "--faults", str(fault))
    fault.write_text("[vehicle]\nmass = 1.2\n")
    assert key("faults", "--faults", str(fault)) != kf  # a file's content, not only its name


def test_an_obstacle_run_checkpoint_round_trips(tmp_path):
    import numpy as np

    import quadmppi as qm
    from quadmppi.experiments import obstacles as ob
    from quadmppi.experiments.checkpoint import RunStore

    log = qm.sim.fly(qm.SE3Controller(qm.VehicleParams.paper_sim()), qm.trajectories.get("circle"), loops=0.05)
    rng = np.random.default_rng(0)
    snap = (0.25, rng.normal(size=(4, 16, 3)), rng.normal(size=4), [("se3", rng.normal(size=(16, 3)))],
            rng.normal(size=(31, 3)))
    store = RunStore(tmp_path / "k", resume=True)
    store.put("0--pillar", {"loops": 1, "error_away_m": float("nan")}, log=log, arrays=ob.snapshot_arrays(snap))
    store.put("1--none", {"loops": 1.5}, log=log, arrays=ob.snapshot_arrays(None))
    rec, lg, arrays = store.get("0--pillar", log=True, arrays=True)
    back = ob.snapshot_from_arrays(arrays)
    assert rec["loops"] == 1 and np.isnan(rec["error_away_m"])
    assert back[0] == snap[0] and back[3][0][0] == "se3"
    for a, b in [(back[1], snap[1]), (back[2], snap[2]), (back[3][0][1], snap[3][0][1]), (back[4], snap[4])]:
        assert np.array_equal(a, b)
    assert np.array_equal(lg.state, log.state) and lg.provenance == log.provenance and lg.wall_time == log.wall_time
    assert not store.has_arrays("1--none") and store.get("1--none")[0] == {"loops": 1.5}
    assert store.done("0--pillar") and not RunStore(tmp_path / "k").done("0--pillar")  # without resume: never read
    store.remove()
    assert not (tmp_path / "k").exists()
