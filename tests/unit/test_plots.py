"""world/viz/plots.py: figures of a finished run are written, are PNGs, and are not blank."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from world.sim.record import RunResult
from world.engines.batch import run_batch
from world.viz.plots import compare_plot, make_plots, snapshot_indices
from world.scenario import load_scenario

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def tiny() -> RunResult:
    sc = load_scenario("ch2_sine", ["swarm.n=12", "sim.steps=200", "sim.record_every=20"])
    return run_batch(sc)


def _check_png(path: Path) -> np.ndarray:
    assert path.is_file(), path
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert 5_000 < path.stat().st_size < 2_000_000
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
    return img


def _distinct_colours(img: np.ndarray) -> int:
    rgb = np.round(img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    return len(np.unique(rgb, axis=0))


def test_make_plots_writes_figures(tiny: RunResult, tmp_path: Path) -> None:
    paths = make_plots(tiny, tmp_path / "plots")
    names = {p.name for p in paths}
    assert {"snapshots.png", "com_error.png", "connectivity.png"} <= names
    for p in paths:
        _check_png(p)
    snap = _check_png(tmp_path / "plots" / "snapshots.png")
    assert float(snap[..., :3].var()) > 1e-3
    assert _distinct_colours(snap) > 20  # agents, links, obstacles, target, text


def test_snapshot_panels_are_ordered(tiny: RunResult) -> None:
    idx = snapshot_indices(tiny)
    last = len(tiny.positions) - 1
    assert len(idx) == 4 and idx[0] == 0 and idx[-1] == last
    assert 0 <= idx[1] <= last and 0 <= idx[2] <= last


def test_single_sensor_plots(tmp_path: Path) -> None:
    res = run_batch(load_scenario("ch2_single_sensor"))
    names = {p.name for p in make_plots(res, tmp_path)}
    assert names == {"tracking.png", "com_error.png"}
    assert _distinct_colours(_check_png(tmp_path / "tracking.png")) > 10


def test_compare_plot(tiny: RunResult, tmp_path: Path) -> None:
    other = run_batch(load_scenario("ch2_sine", ["swarm.n=12", "sim.steps=200", "sim.record_every=20",
                                                 'control.law="no_com"']))
    out = compare_plot({"multi_com": tiny, "no_com": other}, tmp_path / "cmp" / "com_error.png")
    assert _distinct_colours(_check_png(out)) > 10


def test_snapshots_of_120_agents_are_drawn(tmp_path: Path) -> None:
    """The plots of a 120-agent run (how long they take is `swarm bench`'s business: a timed
    assertion failed here while both cores were busy)."""
    sc = load_scenario("ch2_sine", ["sim.steps=300", "sim.record_every=100"])
    res = run_batch(sc)
    paths = make_plots(res, tmp_path / "plots")
    assert paths and all(_distinct_colours(_check_png(p)) > 3 for p in paths if p.suffix == ".png")


def _legend_texts(fig) -> list[str]:
    """The snapshot figure's one legend (below the panels)."""
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


@pytest.fixture(scope="module")
def demo_small() -> RunResult:
    """The demo's path target (it stops at t = 3 s) and obstacles, with 8 agents."""
    return run_batch(load_scenario("demo", ["swarm.n=8", "sim.record_every=50"]))


def test_snapshots_draw_the_centre_of_mass_and_the_targets_stop_and_little_margin(demo_small, tmp_path) -> None:
    import matplotlib.pyplot as plt

    from world.viz.plots import snapshots_figure, target_stops

    (k_stop, t_stop, pos), = target_stops(demo_small)
    assert t_stop == pytest.approx(3.0) and pos.tolist() == pytest.approx([130.0, 50.0])
    fig = snapshots_figure(demo_small)
    texts = _legend_texts(fig)
    assert {"centre of mass", "target stopped (t = 3.00 s)"} <= set(texts)
    for ax in fig.axes[:4]:
        assert len([ln for ln in ax.get_lines() if ln.get_label() == "centre of mass"]) == 1
    first = next(ln for ln in fig.axes[0].get_lines() if ln.get_label() == "centre of mass")
    assert np.r_[first.get_xdata(), first.get_ydata()] == pytest.approx(demo_small.positions[0][:, :2].mean(axis=0))
    assert not [ln for ln in fig.axes[0].get_lines() if ln.get_label().startswith("target stopped")]  # t = 0
    assert [ln for ln in fig.axes[3].get_lines() if ln.get_label().startswith("target stopped")]
    fig.savefig(tmp_path / "s.png", dpi=110)
    plt.close(fig)
    white = (plt.imread(tmp_path / "s.png")[..., :3] > 0.99).all(axis=2)
    assert white.all(axis=1).mean() < 0.25  # blank rows: 38 % before the figure was sized to the scene
    assert target_stops(run_batch(load_scenario("ch2_sine", ["swarm.n=4", "sim.steps=40"]))) == []  # moves on


def test_the_obstacle_window_is_one_band_when_agents_leave_r_prime_for_moments(demo_small, tmp_path) -> None:
    import matplotlib.pyplot as plt

    from world.viz.plots import merge_spans, obstacle_spans

    assert merge_spans([(0.0, 1.0), (1.2, 2.0), (4.0, 5.0)], 0.5) == [(0.0, 2.0), (4.0, 5.0)]
    rows = demo_small.recorder.rows
    t = np.array([r["t"] for r in rows])
    near = np.array([r["near_obstacle"] > 0 for r in rows])
    starts = np.flatnonzero(near & ~np.r_[False, near[:-1]])
    spans = obstacle_spans(demo_small, t)
    assert len(starts) > 1 and len(spans) == 1  # the passage through the gap, as one band
    assert spans[0] == (t[near][0], t[near][-1])
    make_plots(demo_small, tmp_path)
    plt.close("all")


def test_snapshot_legend_names_every_group_any_panel_shows_numbered_from_one(tiny: RunResult) -> None:
    """Groups appear after the first panel: the one legend still names both, from 1 (group_label)."""
    import dataclasses

    import matplotlib.pyplot as plt

    from world.viz.plots import group_label, snapshots_figure

    n = tiny.positions[0].shape[0]
    split = np.r_[np.zeros(n // 2, int), np.ones(n - n // 2, int)]
    groups = [np.zeros(n, int)] + [split] * (len(tiny.positions) - 1)
    fig = snapshots_figure(dataclasses.replace(tiny, groups=groups))
    texts = _legend_texts(fig)
    plt.close(fig)
    assert "group 1 (target 1)" in texts and "group 2 (target 2)" in texts
    assert "agents" not in texts and "group 0 (target 1)" not in texts
    assert group_label(0) == "group 1 (target 1)"


def test_snapshot_titled_obstacle_window_only_when_an_agent_reached_an_obstacle(tiny: RunResult) -> None:
    import matplotlib.pyplot as plt

    from world.viz.plots import snapshot_titles, snapshots_figure

    # the tiny ch2_sine run stops (0.2 s) long before the swarm reaches the gap
    assert snapshot_titles(tiny)[2] == "middle (no agent reached an obstacle)"
    fig = snapshots_figure(tiny)
    assert fig.axes[2].get_title().startswith("middle (no agent reached an obstacle), t = ")
    plt.close(fig)
    reach = run_batch(load_scenario("demo", ["sim.steps=1000", "sim.record_every=50"]))  # the gap at 1.6 s
    assert snapshot_titles(reach)[2] == "obstacle window"
    free = run_batch(load_scenario("ch2_free_space", ["swarm.n=6", "sim.steps=20", "sim.record_every=10"]))
    assert snapshot_titles(free)[2] == "middle"


def test_map_figures_give_the_rmse_of_metrics_json_and_name_unobserved_cells() -> None:
    import matplotlib.pyplot as plt

    from world.viz.map_plots import error_cells_figure, heat_figure

    res = run_batch(load_scenario("ch6_mapping", ["sim.steps=600", "sim.record_every=100"]))
    s, a = res.extra["map_summary"], res.extra["map_arrays"]
    assert 0 < s["cells_unobserved"] < s["cells"]  # a short run leaves cells unobserved
    fig = error_cells_figure(res)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == [f"normal average: RMSE {s['map_rmse_normal_average']:.3g}",
                      f"centralized: RMSE {s['map_rmse_centralized']:.3g}",
                      f"Algorithm 6 (weighted): RMSE {s['map_rmse']:.3g}"]
    assert fig.get_suptitle() == (f"ch6_mapping: error per cell, built - true ({s['cells_unobserved']} of "
                                        f"{s['cells']} cells unobserved, left out as gaps)")
    plt.close(fig)
    fig = heat_figure(np.where(a["observed"], a["estimate"], np.nan), a, "built", "Ebar")
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [
        f"unobserved ({s['cells_unobserved']} of {s['cells']} cells)"]
    plt.close(fig)
    fig = heat_figure(a["truth"], a, "true", "F")
    assert fig.axes[0].get_legend() is None  # every cell has a value
    plt.close(fig)


def test_the_escape_figure_says_no_prey_was_caught_and_how_near_the_predator_came() -> None:
    import matplotlib.pyplot as plt

    from world.runs.learn import run_episodes
    from world.viz.learn_plots import closest_approach, escape_figure

    res = run_episodes(load_scenario("ch5_predator", ["sim.steps=1200", "swarm.n=6"]), 1)
    last = res.last
    d, t = closest_approach(last)
    brute = min((float(np.min(np.linalg.norm(q[:, :2] - np.asarray(p[0][:2]), axis=1))), float(ts))
                for q, p, ts in zip(last.positions, last.predators, last.t_s) if p and p[0] is not None)
    assert (d, t) == pytest.approx(brute)
    fig = escape_figure(last, last.scenario, 0, res.last_reports)
    ax = fig.axes[0]
    assert ax.get_title() == ("episode 0: the escape\nno prey caught (the model has no capture)\n"
                              f"the predator's closest approach to a prey: {d:.1f} m at t = {t:.2f} s")
    labels = [tx.get_text() for tx in ax.get_legend().get_texts()]
    assert {"prey paths", "predator path", "predator at the end"} <= set(labels)
    plt.close(fig)
