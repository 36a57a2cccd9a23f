"""The figures show what matters (issue #12, Build 7): a top view and the error per axis beside
the 3-D view, the rollouts at the closest approach, Fig. 3's ticks at the K measured, the
effective sample size per iteration. Each check reads the drawn data back from Matplotlib's
artists and compares it with numbers computed here from the log, not with what the plotting
code recorded."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import quadmppi as qm
from quadmppi import plots

VEH = qm.VehicleParams.paper_sim()
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def figures(monkeypatch):
    """The Figure objects the plotting functions save, in order (they are closed after saving;
    their artists stay readable)."""
    got = []
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, path: (got.append(fig), save(fig, path)))
    return got


def _axes(fig, label):
    (ax,) = [a for a in fig.axes if a.get_label() == label]
    return ax


def _line(ax, gid):
    (ln,) = [ln for ln in ax.get_lines() if ln.get_gid() == gid]
    return ln


def _is_png(path):
    assert path.exists() and path.stat().st_size > 1000
    assert path.read_bytes()[:8] == PNG


@pytest.fixture(scope="module")
def off_log():
    """A short SE(3) flight of the circle with a 1.34 m bump added to y in its middle: an
    error the equal-axis 3-D view of a 20 m circle hides."""
    log = qm.sim.fly(qm.SE3Controller(VEH), qm.trajectories.get("circle"), loops=0.4)
    state = log.state.copy()
    t = log.t
    state[:, 1] += 1.34 * np.exp(-0.5 * ((t - t.mean()) / 0.1) ** 2)
    return dataclasses.replace(log, state=state)


@pytest.fixture(scope="module")
def mppi_log():
    cfg = qm.MPPIConfig().replace(K=128)
    return qm.sim.fly(qm.MPPIController(VEH, cfg), qm.trajectories.get("circle"), loops=0.2)


def test_path_figure_has_a_top_view_holding_the_path_and_the_obstacles(off_log, figures, tmp_path):
    scene = qm.scenes.get("pillar")
    out = tmp_path / "path.png"
    plots.plot_path_3d(off_log, out, scene=scene)
    _is_png(out)
    (fig,) = figures
    assert _axes(fig, "3d view").name == "3d"
    top = _axes(fig, "top view")
    assert top.name == "rectilinear"
    flown = _line(top, "flown")
    np.testing.assert_array_equal(flown.get_xdata(), off_log.state[:, 0])
    np.testing.assert_array_equal(flown.get_ydata(), off_log.state[:, 1])
    (x0, x1), (y0, y1) = top.get_xlim(), top.get_ylim()
    for p in (off_log.state[:, :3], off_log.reference[:, :3]):
        assert x0 <= p[:, 0].min() and p[:, 0].max() <= x1
        assert y0 <= p[:, 1].min() and p[:, 1].max() <= y1
    # equal axes: a metre is a metre both ways, so the 1.34 m bump reads as such
    bbox = top.get_window_extent()
    assert (bbox.width / (x1 - x0)) == pytest.approx(bbox.height / (y1 - y0), rel=0.02)
    # the pillar, seen from above: a disc of its radius at its centre
    (c,) = scene.cylinders
    discs = [p for p in top.patches if hasattr(p, "get_radius")]
    assert len(discs) == 1
    assert discs[0].get_radius() == pytest.approx(c.radius)
    np.testing.assert_allclose(discs[0].center, c.centre[:2])
    # the largest error is marked and named in the legend
    e = np.linalg.norm(off_log.state[:, :3] - off_log.reference[:, :3], axis=1)
    texts = [t.get_text() for t in top.get_legend().get_texts()]
    assert any(f"max error {e.max():.2f} m" in s for s in texts), texts
    assert e.max() > 1.3


def test_path_figure_without_a_scene_and_with_several_logs(off_log, mppi_log, figures, tmp_path):
    plots.plot_path_3d([off_log, mppi_log], tmp_path / "p.png")
    _is_png(tmp_path / "p.png")
    top = _axes(figures[0], "top view")
    assert not top.patches
    assert len([ln for ln in top.get_lines() if ln.get_gid() == "flown"]) == 2


def test_error_figure_draws_each_axis_and_the_norm_from_the_log(off_log, figures, tmp_path):
    out = tmp_path / "err.png"
    plots.plot_error(off_log, out)
    _is_png(out)
    (fig,) = figures
    e = off_log.state[:, :3] - off_log.reference[:, :3]
    for j, name in enumerate("xyz"):
        ln = _line(_axes(fig, f"e{name}"), f"e{name}")
        np.testing.assert_array_equal(ln.get_xdata(), off_log.t)
        np.testing.assert_allclose(ln.get_ydata(), e[:, j], rtol=0, atol=1e-12)
    ln = _line(_axes(fig, "norm"), "norm")
    np.testing.assert_allclose(ln.get_ydata(), np.linalg.norm(e, axis=1), rtol=0, atol=1e-12)
    # the y panel spans the bump: the 1.34 m error is on the scale, not squashed
    lo, hi = _axes(fig, "ey").get_ylim()
    assert hi >= e[:, 1].max() > 1.3 and hi - lo < 3.0
    # SE(3) has no effective sample size: no ESS panel
    assert not [a for a in fig.axes if a.get_label() == "ess"]


def test_error_figure_has_the_effective_sample_size_of_an_mppi_flight(mppi_log, figures, tmp_path):
    assert np.isfinite(mppi_log.ess).all()
    plots.plot_error(mppi_log, tmp_path / "err.png")
    _is_png(tmp_path / "err.png")
    ax = _axes(figures[0], "ess")
    ln = _line(ax, "ess")
    np.testing.assert_array_equal(ln.get_xdata(), mppi_log.t)
    np.testing.assert_array_equal(ln.get_ydata(), mppi_log.ess)
    assert ax.get_yscale() == "log"


def test_timing_plot_ticks_are_the_k_measured(figures, tmp_path):
    from quadmppi.experiments.timing import TimingResult, plot_sweep

    Ks = (128, 512, 896, 1024, 4096)
    res = [TimingResult(K, N, K * 1e-3, K * 2e-3, K * 3e-3) for N in (5, 15) for K in reversed(Ks)]
    out = tmp_path / "timing.png"
    plot_sweep(res, out, device="test")
    _is_png(out)
    ax = figures[0].axes[0]
    assert ax.get_xscale() == "log"
    np.testing.assert_array_equal(ax.get_xticks(), Ks)
    assert [t.get_text() for t in ax.get_xticklabels()] == [str(k) for k in Ks]
    assert not ax.xaxis.get_minorticklocs().size


class _Fake:
    """A controller stand-in for `_Snapshot`: a zero command, no internals."""

    name = "fake"

    def step(self, t, state, trajectory):
        return np.zeros(4)


@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_snapshot_keeps_the_iteration_of_least_clearance_of_the_true_path(noise, monkeypatch):
    # A straight pass beside the pillar; the controller sees the true state plus noise. With a
    # margin above twice the noise the picked capture is the true path's closest approach.
    from quadmppi.experiments.obstacles import _Snapshot

    scene = qm.scenes.get("pillar")
    t = np.arange(0.0, 4.0, 0.01)
    true = np.zeros((len(t), 13))
    true[:, 0] = -10.0 + 5.0 * t
    true[:, 1] = 1.2 + 0.02 * np.sin(7 * t)
    true[:, 2] = 2.0
    rng = np.random.default_rng(3)
    seen = true.copy()
    seen[:, :3] += rng.uniform(-noise, noise, size=(len(t), 3))
    monkeypatch.setattr(_Snapshot, "_capture", lambda self, tk: (tk, None, None, [], None))
    snap = _Snapshot(_Fake(), scene, margin=2.5 * noise)
    for k in range(len(t)):
        snap.step(t[k], seen[k], None)
    log = type("Log", (), {"t": t, "state": true})()
    want = t[int(np.argmin(scene.clearance(true[:, :3])))]
    assert snap.pick(log)[0] == want
    assert len(snap._captures) < 60  # captures near the minimum only, not the whole approach
    if noise:
        assert snap.taken[0] != want  # the estimate alone would have picked another iteration


def test_snapshot_is_none_away_from_obstacles(monkeypatch):
    from quadmppi.experiments.obstacles import _Snapshot

    monkeypatch.setattr(_Snapshot, "_capture", lambda self, tk: (tk, None, None, [], None))
    snap = _Snapshot(_Fake(), qm.scenes.get("pillar"))
    for k in range(50):
        snap.step(0.01 * k, np.r_[-10.0, 5.0, 2.0, np.zeros(10)], None)
    assert snap.pick() is None


def test_obstacle_run_pictures_its_rollouts_at_the_closest_approach(tmp_path, figures):
    from quadmppi.experiments import obstacles as ob

    cfg = ob.obstacle_config().replace(K=512)
    run, log, snap = ob.run_scene("pillar", loops=1, config=cfg)
    scene = qm.scenes.get("pillar")
    clearance = scene.clearance(log.state[:, :3], t=log.t)
    k = int(np.argmin(clearance))
    t, paths, costs, guides, guide_path = snap
    assert t == log.t[k] and t > 1.0  # not the first iteration within 2 m
    assert clearance[k] < 2.0
    # the rollouts start at the drone's state of that iteration
    np.testing.assert_allclose(paths[:, 0], np.broadcast_to(log.state[k, :3], paths[:, 0].shape), atol=1e-9)
    written = ob.write_figures(scene, log, snap, cfg.c_obs, tmp_path)
    assert {p.name for p in written} == {"pillar_rollouts.png", "pillar_loops.png", "pillar_error.png"}
    for p in written:
        _is_png(p)
    fig = figures[0]
    assert f"t = {t:.2f} s" in fig.axes[0].get_title() and "closest approach" in fig.axes[0].get_title()
    err = [f for f in figures if any(a.get_label() == "ess" for a in f.axes)]
    assert len(err) == 1
    np.testing.assert_array_equal(_line(_axes(err[0], "ess"), "ess").get_ydata(), log.ess)
