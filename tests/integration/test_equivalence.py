"""One law, two engines: from one seed, processes engine == batch engine."""

import numpy as np
import pytest

from world.batch import run_batch
from world.launch import run_processes
from world.scenario import load_scenario

pytestmark = pytest.mark.integration

# Both engines evaluate the same law functions on the same float64 inputs (positions travel
# as msgpack float64, exactly) and sum per-edge terms in the same (i, j) order, so the
# trajectories agree to the last bit; 1e-9 m leaves room only for a different summation order.
TOL_M = 1e-9


@pytest.mark.parametrize("law", ["multi_com", "single_com", "no_com"])
def test_processes_equal_batch(law):
    overrides = ["swarm.n=20", "sim.steps=300", "swarm.box_max_m=[30.0, 30.0]", f"control.law={law!r}",
                 "sim.record_every=50"]
    if law != "multi_com":
        overrides.append("sim.steps=100")
    sc = load_scenario("ch2_sine", overrides)
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=10)
    diff = np.abs(batch.final_q - proc.final_q).max()
    assert diff < TOL_M, f"max position difference {diff:.3g} m"
    assert np.abs(batch.final_p - proc.final_p).max() < TOL_M * 100
    assert proc.extra["deadline_drops"] == 0
    assert proc.extra["stats_from_agents"] == 20
    # the agents really exchanged states through Zenoh, one per agent per tick
    assert proc.extra["messages"]["sent"]["state"] == 20 * sc.sim.steps


def test_processes_engine_runs_the_papers_120_agents():
    """C2.2's 120 agents as 120 Zenoh nodes (4 OS processes of 30 actors), still exact."""
    sc = load_scenario("ch2_sine", ["sim.steps=40", "sim.record_every=20"])
    assert sc.swarm.n == 120
    proc = run_processes(sc, agents_per_process=30)
    assert proc.extra["stats_from_agents"] == 120
    assert proc.extra["deadline_drops"] == 0
    assert np.abs(run_batch(sc).final_q - proc.final_q).max() < TOL_M


@pytest.mark.parametrize("name,overrides", [
    ("ch2_single_sensor", ["sim.steps=20"]),
    ("ch2_sine", ["swarm.n=10", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=30", "control.law='idle'"]),
    ("ch2_sine", ["swarm.n=10", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=60", "sensing.target_range_m=12.0"]),
])
def test_every_law_and_relaying_match_across_engines(name, overrides):
    sc = load_scenario(name, overrides)
    proc = run_processes(sc, agents_per_process=5)
    assert np.abs(run_batch(sc).final_q - proc.final_q).max() < TOL_M


def test_three_dimensional_flock_matches_across_engines():
    sc = load_scenario("ch2_sine", [
        "sim.dim=3", "swarm.n=12", "swarm.box_min_m=[0.0, 0.0, 0.0]", "swarm.box_max_m=[20.0, 20.0, 20.0]",
        "sim.steps=60", "targets.0.offset_m=[50.0, 295.0, 10.0]", "targets.0.velocity_mps=[35.0, 0.0, 0.0]",
        "targets.0.amplitude_m=[0.0, -35.0, 0.0]", "obstacles.0.center_m=[20.0, 30.0, 10.0]",
        "obstacles.1.center_m=[220.0, 360.0, 0.0]"])
    proc = run_processes(sc, agents_per_process=6)
    assert np.abs(run_batch(sc).final_q - proc.final_q).max() < TOL_M


def test_adaptive_rounds_match_across_engines():
    """The adaptive law's agreement round (3.6) travels as Round messages on nbr/<cell>/<id>/adaptive."""
    sc = load_scenario("ch3_adaptive", ["swarm.n=10", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=120",
                                        "obstacles.0.center_m=[10.0, 23.0]", "obstacles.0.radius_m=6.0",
                                        "obstacles.1.center_m=[-12.0, 10.0]", "obstacles.1.radius_m=8.0",
                                        "sim.record_every=40"])
    batch = run_batch(sc)
    rows = [r for r in batch.recorder.rows if "d_alpha_min" in r]
    assert min(r["d_alpha_min"] for r in rows) < 0.8 * max(r["d_alpha_mean"] for r in rows)  # some shrank
    proc = run_processes(sc, agents_per_process=5)
    assert proc.extra["messages"]["sent"]["adaptive"] == 10 * 120
    assert np.abs(batch.final_q - proc.final_q).max() < TOL_M


@pytest.mark.parametrize("method", ["sggp", "rs"])
def test_partition_selects_the_same_agents_on_both_engines(method):
    """SGGP by message passing between Zenoh nodes selects exactly what the batch engine's
    reference run of the same protocol selects, and the trajectories stay identical."""
    sc = load_scenario("ch3_sggp", [
        "swarm.n=24", "swarm.box_max_m=[30.0, 30.0]", "sim.steps=1300", "sim.record_every=50",
        "targets.0.offset_m=[15.0, 15.0]", "targets.0.velocity_mps=[5.0, 0.0]", "targets.0.amplitude_m=[0.0, 0.0]",
        "targets.1.offset_m=[15.0, -60.0]", "targets.1.appear_s=2.2", f"partition.method={method!r}"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=12)
    b, p = batch.extra["partition"], proc.extra["partition"]
    assert len(b["selected"]) == 12
    assert p["selected"] == b["selected"]
    if method == "sggp":
        assert p["seed"] == b["seed"] and p["rounds"] == b["rounds"] and p["messages"] == b["messages"]
    assert np.abs(batch.final_q - proc.final_q).max() < TOL_M
    assert [g.tolist() for g in proc.groups] == [g.tolist() for g in batch.groups]


@pytest.mark.parametrize("law", ["multi_com_cohesion", "multi_com_shrink"])
def test_noise_and_loss_are_identical_on_both_engines(law):
    """Chapter 4: the world draws sensor noise and radio loss (pure in seed and tick), so the
    Zenoh nodes see exactly the batch engine's noisy estimates and lossy link sets."""
    sc = load_scenario("ch4_sine", ["swarm.n=16", "swarm.box_max_m=[40.0, 40.0]", "sim.steps=150",
                                    "sim.record_every=50", f"control.law={law!r}", "radio.loss=0.2",
                                    "radio.partitions=[{start_s = 0.1, end_s = 0.2, ids = [0, 1, 2, 3]}]"])
    assert sc.sensing.noise_pos_sigma_m == 1.0
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=8)
    assert proc.extra["deadline_drops"] == 0
    assert np.abs(batch.final_q - proc.final_q).max() < TOL_M
    assert np.abs(batch.final_p - proc.final_p).max() < TOL_M * 100
