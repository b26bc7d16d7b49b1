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


def _legend_texts(ax) -> list[str]:
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg is not None else []


def test_snapshot_legend_names_every_group_any_panel_shows_numbered_from_one(tiny: RunResult) -> None:
    """Groups appear after the first panel: the one legend still names both, from 1 (group_label)."""
    import dataclasses

    import matplotlib.pyplot as plt

    from world.viz.plots import group_label, snapshots_figure

    n = tiny.positions[0].shape[0]
    split = np.r_[np.zeros(n // 2, int), np.ones(n - n // 2, int)]
    groups = [np.zeros(n, int)] + [split] * (len(tiny.positions) - 1)
    fig = snapshots_figure(dataclasses.replace(tiny, groups=groups))
    texts = _legend_texts(fig.axes[0])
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
