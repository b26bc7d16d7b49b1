"""Chapter 4 under noise: what holds of C4.1 in a small configuration, and the sweep verb."""

import csv

import pytest

from world.engines.batch import run_batch
from world.sim.netstats import noisy_summary
from world.scenario import load_scenario
from world.runs.cluster import Where
from world.runs.sweep import SweepSpec, parse_grid, run_sweep

pytestmark = pytest.mark.integration

SMALL = ["swarm.n=20", "swarm.box_max_m=[60.0, 60.0]", "sim.steps=1500", "sim.record_every=10"]


def _run(law: str, extra=()):
    sc = load_scenario("ch4_sine", [*SMALL, f"control.law={law!r}", *extra], seed=0)
    return noisy_summary(run_batch(sc))


def test_cohesion_stays_connected_where_no_com_does_not():
    """N(0, 1) noise on every measurement, same seed and initial state."""
    no_com, cohesion, shrink = _run("no_com"), _run("multi_com_cohesion"), _run("multi_com_shrink")
    assert no_com["connected_from_step"] is None          # No-CoM is disconnected at the end
    assert no_com["connected_fraction"] < 0.2
    assert cohesion["connected_from_step"] is not None    # Cohesion connects and stays connected
    assert cohesion["connected_from_step"] <= 750          # ... for at least the second half
    assert shrink["connected_from_step"] is not None
    assert shrink["rms_radius_late"] < cohesion["rms_radius_late"]   # Shrink's network is smaller
    # "more neighbours" (Section 4.4) holds on the graph the agents estimate
    assert shrink["neighbours_est_late"] > cohesion["neighbours_est_late"]


def test_sweep_runs_a_tiny_grid_and_writes_its_table_and_heatmaps(tmp_path):
    spec = SweepSpec("ch4_sine", parse_grid(["noise.sigma=0,1", "radio.loss=0,0.3"]),
                     ("no_com", "multi_com_cohesion"), repeat=2,
                     overrides=("swarm.n=8", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=60"))
    rows, failed = run_sweep(spec, tmp_path, where=Where(serial=True), quiet=True)  # on Dask: test_sweep_cluster.py
    assert failed == []
    assert len(rows) == 2 * 2 * 2 and all(r["runs"] == 2 for r in rows)
    with (tmp_path / "runs.csv").open() as fh:
        runs = list(csv.DictReader(fh))
    assert len(runs) == 16 and {r["seed"] for r in runs} == {"1", "2"}
    table = (tmp_path / "table.md").read_text()
    assert "connected_fraction" in table and "multi_com_cohesion" in table
    for law in spec.laws:
        assert (tmp_path / f"heatmap_{law}.png").stat().st_size > 1000
    # the loss-free, noise-free cell of a law equals a plain run of it
    sc = load_scenario("ch4_sine", [*spec.overrides, "sensing.noise_pos_sigma_m=0.0", "sensing.noise_vel_sigma_mps=0.0",
                                    "sensing.noise_target_sigma_m=0.0", "sensing.noise_target_vel_sigma_mps=0.0",
                                    "control.law='no_com'"], seed=1)
    plain = noisy_summary(run_batch(sc))
    cell = next(r for r in runs if r["law"] == "no_com" and r["noise.sigma"] == "0" and r["radio.loss"] == "0"
                and r["seed"] == "1")
    assert float(cell["com_error_mean"]) == pytest.approx(plain["com_error_mean"])
