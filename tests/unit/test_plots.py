"""world/plots.py: figures of a finished run are written, are PNGs, and are not blank."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from world.batch import RunResult, run_batch
from world.plots import compare_plot, make_plots, snapshot_indices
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
