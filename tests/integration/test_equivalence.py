"""One law, two engines: from one seed, processes engine == batch engine."""

import numpy as np
import pytest

import agent.laws as registry
from world.engines.batch import run_batch
from world.engines.launch import run_processes
from world.scenario import load_scenario

pytestmark = pytest.mark.integration

# Both engines evaluate the same law functions on the same float64 inputs (positions travel
# as msgpack float64, exactly) and sum per-edge terms in the same (i, j) order, so the
# trajectories agree to the last bit; 1e-9 m leaves room only for a different summation order.
TOL_M = 1e-9


def _assert_same(batch, proc):
    diff = np.abs(batch.final_q - proc.final_q).max()
    assert diff < TOL_M, f"max position difference {diff:.3g} m"
    assert np.abs(batch.final_p - proc.final_p).max() < TOL_M * 100


@pytest.mark.parametrize("law", registry.LAW_NAMES)
def test_every_registered_law_matches_across_engines(law):
    """The registry drives this test: every law, on the scenario it declares (``example``)."""
    name, overrides = registry.get_law(law).example
    sc = load_scenario(name, [*overrides, f"control.law={law!r}"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=max(1, sc.swarm.n // 2))
    _assert_same(batch, proc)
    assert proc.extra["deadline_drops"] == 0
    assert not [k for k in proc.extra["dropped"] if "undecodable" in k], proc.extra["dropped"]
    assert proc.extra["stats_from_agents"] == sc.swarm.n
    # the agents really exchanged states through Zenoh, one per agent per tick
    assert proc.extra["messages"]["sent"]["state"] == sc.swarm.n * sc.sim.steps
    for channel in registry.get_law(law).channels:  # every declared round channel really carried messages
        assert proc.extra["messages"]["sent"].get(channel, 0) > 0, channel


@pytest.mark.parametrize("rounds", [1, 5, 40])
def test_multi_round_consensus_matches_across_engines(rounds):
    """l rounds of average consensus per tick, each round a message per agent on
    nbr/<cell>/<id>/consensus, gathered per round: both engines agree to the last bit."""
    name, overrides = registry.get_law("consensus_rendezvous").example
    sc = load_scenario(name, [*overrides, f"control.consensus_rounds={rounds}"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=5)
    _assert_same(batch, proc)
    assert proc.extra["deadline_drops"] == 0
    assert proc.extra["messages"]["sent"]["consensus"] == sc.swarm.n * sc.sim.steps * rounds


def test_more_consensus_rounds_agree_more_closely():
    """On the connected start (C = 1 at step 10) the spread of the agreed points max_i ||x_i^l - mean||
    shrinks with l: 7.9 m (l = 1), 3.7 m (l = 5), 0.002 m (l = 40) in this layout."""
    name, overrides = registry.get_law("consensus_rendezvous").example
    spread = {}
    for rounds in (1, 5, 40):
        res = run_batch(load_scenario(name, [*overrides, f"control.consensus_rounds={rounds}"]))
        row = next(r for r in res.recorder.rows if r["step"] == 10)
        assert row["connectivity"] == 1.0
        spread[rounds] = row["consensus_spread"]
    assert spread[1] > 2.0 * spread[5] > 2.0 * 100.0 * spread[40]
    assert spread[40] < 0.01


def test_processes_engine_runs_the_papers_120_agents():
    """C2.2's 120 agents as 120 Zenoh nodes (4 OS processes of 30 actors), still exact."""
    sc = load_scenario("ch2_sine", ["sim.steps=40", "sim.record_every=20"])
    assert sc.swarm.n == 120
    proc = run_processes(sc, agents_per_process=30)
    assert proc.extra["stats_from_agents"] == 120
    assert proc.extra["deadline_drops"] == 0
    assert np.abs(run_batch(sc).final_q - proc.final_q).max() < TOL_M


@pytest.mark.parametrize("per, args", [(1, []), (5, ["--compiled-kernels"])])
def test_interpreted_and_compiled_nodes_give_the_batch_engines_bits(per, args):
    """The batch engine runs the kernels compiled; nodes run them interpreted (by default: one
    agent per process here) or compiled (``swarm-agent --compiled-kernels``): both reproduce the
    batch engine to the last bit (agent/control/kernel.py)."""
    sc = load_scenario("ch2_sine", ["swarm.n=10", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=40",
                                    "sim.record_every=20", "control.law='multi_com'"])
    proc = run_processes(sc, agents_per_process=per, extra_agent_args=args)
    batch = run_batch(sc)
    assert np.array_equal(batch.final_q, proc.final_q)
    assert np.array_equal(batch.final_p, proc.final_p)


@pytest.mark.parametrize("law", ["single_com", "consensus_rendezvous"])
def test_one_plan_per_process_and_one_per_actor_give_the_batch_engines_bits(law):
    """A packed process decides its actors as the rows of one tick plan (agent/runtime/hostplan.py; every
    multi-actor case above runs that way) or, with ``swarm-agent --per-actor-plan``, one plan per
    actor: the same bits either way, and the same messages sent per channel (what each actor
    receives also counts messages of cells it listens to beyond its links, which depends on
    when it subscribed: timing, not the plan)."""
    name, overrides = registry.get_law(law).example
    sc = load_scenario(name, [*overrides, f"control.law={law!r}", "sim.steps=30"])
    batch = run_batch(sc)
    shared = run_processes(sc, agents_per_process=4)
    alone = run_processes(sc, agents_per_process=4, extra_agent_args=["--per-actor-plan"])
    for proc in (shared, alone):
        assert np.array_equal(batch.final_q, proc.final_q) and np.array_equal(batch.final_p, proc.final_p)
        assert proc.extra["deadline_drops"] == 0
    assert shared.extra["messages"]["sent"] == alone.extra["messages"]["sent"]


def test_relayed_target_information_matches_across_engines():
    sc = load_scenario("ch2_sine", ["swarm.n=10", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=60",
                                    "sensing.target_range_m=12.0"])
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


def test_adaptive_agreement_round_shrinks_the_lattice():
    """The adaptive law's agreement round (3.6) travels as AdaptiveValues on nbr/<cell>/<id>/adaptive;
    the registry test checks the engines agree, this one that the round changes something."""
    name, overrides = registry.get_law("adaptive").example
    batch = run_batch(load_scenario(name, list(overrides)))
    rows = [r for r in batch.recorder.rows if "d_alpha_min" in r]
    assert min(r["d_alpha_min"] for r in rows) < 0.8 * max(r["d_alpha_mean"] for r in rows)  # some shrank


@pytest.mark.parametrize("method", ["sggp", "sggp_wait", "sggp_connected", "rs"])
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
    if method.startswith("sggp"):
        assert p["seed"] == b["seed"] and p["rounds"] == b["rounds"] and p["messages"] == b["messages"]
        assert p["seeds"] == b["seeds"] == [b["seed"]]  # one seed: the protocol graph was connected
    assert np.abs(batch.final_q - proc.final_q).max() < TOL_M
    assert [g.tolist() for g in proc.groups] == [g.tolist() for g in batch.groups]


@pytest.mark.parametrize("method", ["sggp", "sggp_wait", "sggp_connected"])
def test_stragglers_of_each_sggp_variant_are_identical_on_both_engines(method):
    """Target 2 appears at t = 0.05 s, before the random deployment has gathered: the protocol graph
    is in pieces. As written 3 components elect a seed each and 14 of 24 join (Theta_S = 12);
    sggp_wait selects 12 with one seed; sggp_connected 4 (the sparse main piece has few agents
    whose leaving keeps the rest whole). Both engines agree on the selection, the groups at every
    recorded step (waiting agents joining a neighbour's group included) and the trajectories, to
    the bit."""
    sc = load_scenario("ch3_sggp", [
        "swarm.n=24", "swarm.box_max_m=[30.0, 30.0]", "sim.steps=1300", "sim.record_every=50",
        "targets.0.offset_m=[15.0, 15.0]", "targets.0.velocity_mps=[5.0, 0.0]", "targets.0.amplitude_m=[0.0, 0.0]",
        "targets.1.offset_m=[15.0, -60.0]", "targets.1.appear_s=0.05", f"partition.method={method!r}"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=12)
    b, p = batch.extra["partition"], proc.extra["partition"]
    assert p["selected"] == b["selected"] and p["seeds"] == b["seeds"]
    assert np.array_equal(batch.final_q, proc.final_q)
    assert [g.tolist() for g in proc.groups] == [g.tolist() for g in batch.groups]
    if method == "sggp":
        assert len(b["seeds"]) > 1 and len(b["selected"]) > 12
    else:
        assert len(b["seeds"]) == 1 and len(b["selected"]) <= 12


@pytest.mark.parametrize("law", ["no_com", "single_com", "adaptive", "consensus_rendezvous", "predator_avoidance"])
def test_radio_delay_with_jitter_is_identical_on_both_engines(law):
    """radio.delay_ticks: each neighbour state is delivered 3-5 ticks late (jitter drawn per
    receiver, sender and tick); the batch view and each node's gathers of older ticks deliver
    the same states, also with the extrapolation on: bit-identical, and not the undelayed run."""
    name, overrides = registry.get_law(law).example
    base = [*overrides, f"control.law={law!r}"]
    sc = load_scenario(name, [*base, "radio.delay_ticks=3", "radio.delay_jitter_ticks=2", "control.extrapolate_states=true"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=max(1, sc.swarm.n // 2))
    assert np.abs(batch.final_q - proc.final_q).max() == 0.0
    assert proc.extra["deadline_drops"] == 0
    assert np.abs(batch.final_q - run_batch(load_scenario(name, base)).final_q).max() > 1e-3


@pytest.mark.parametrize("law", ["mapping_multi_com", "mapping_mia"])
@pytest.mark.parametrize("filt", ["wd2", "ratio"])
def test_every_agents_map_is_bit_identical_across_engines(law, filt):
    """Chapter 6: the maps do not steer mapping_multi_com / mapping_mia, so equal trajectories
    prove nothing about them; each node's final map and confidence map (CRC32 of the float64
    bytes, sent with its stats) equal the batch engine's rows exactly."""
    from agent.mapping.law import map_digest

    name, overrides = registry.get_law(law).example
    sc = load_scenario(name, [*overrides, f"control.law={law!r}", f"sensing.filter={filt!r}"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=max(1, sc.swarm.n // 2))
    _assert_same(batch, proc)
    mem = batch.rows.memory[law]
    got = proc.extra["law_final"]
    assert sorted(got) == list(range(sc.swarm.n))
    assert min(map_digest(mem, i)["cells_seen"] for i in range(sc.swarm.n)) > 0
    for i in range(sc.swarm.n):
        assert got[i] == map_digest(mem, i), i
    rounds = sc.sensing.cf_rounds + 1
    from world.to_agent import decide_config

    cfg = decide_config(sc)
    steps = sum(1 for k in range(0, sc.sim.steps, sc.sensing.measure_every) if cfg.law_at(k) == law)
    assert proc.extra["messages"]["sent"]["cf"] == sc.swarm.n * steps * rounds


@pytest.mark.parametrize("method", ["cooperative_sum", "cooperative_literal"])
def test_decaying_learning_rate_is_identical_on_both_engines(method):
    """learning.alpha_schedule = 'visits' (C5.2's corrected variant): each node counts its own
    visits; the Q tables, the divergence flag and the trajectories equal the batch engine's, and
    differ from the constant rate's run."""
    name, overrides = registry.get_law("predator_avoidance").example
    base = [*overrides, f"learning.method={method!r}", "sim.steps=800"]  # long enough to revisit an entry
    sc = load_scenario(name, [*base, "learning.alpha_schedule='visits'"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=5)
    assert np.array_equal(batch.final_q, proc.final_q) and proc.extra["deadline_drops"] == 0
    mem = batch.rows.memory["predator_avoidance"]
    got = proc.extra["law_final"]
    assert all(got[i]["q_abs_max"] == float(np.abs(mem.q[i]).max()) for i in range(sc.swarm.n))
    assert mem.visits.sum() == mem.updates.sum() > 0 and mem.visits.max() >= 2   # one visit per (5.3) update
    const = run_batch(load_scenario(name, base)).rows.memory["predator_avoidance"]
    assert not np.array_equal(const.q, mem.q)


@pytest.mark.parametrize("law", ["active_distance", "active_attract_repulse"])
def test_active_sensing_in_the_runs_own_confidence_scale_is_identical_on_both_engines(law):
    """sensing.confidence_scale = 'mean' (C6.4's corrected variant): W_d^L / W_d^H follow each
    agent's own mean confidence. Both engines: the same trajectories and every agent's map and
    confidence map bit for bit; and not the absolute bounds' run (the bounds act)."""
    from agent.mapping.law import map_digest

    name, overrides = registry.get_law(law).example
    base = [*overrides, f"control.law={law!r}"]
    sc = load_scenario(name, [*base, "sensing.confidence_scale='mean'"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=max(1, sc.swarm.n // 2))
    assert np.array_equal(batch.final_q, proc.final_q)
    mem = batch.rows.memory[law]
    assert all(proc.extra["law_final"][i] == map_digest(mem, i) for i in range(sc.swarm.n))
    assert np.abs(batch.final_q - run_batch(load_scenario(name, base)).final_q).max() > 1e-6


def test_estimated_radio_gate_is_identical_on_both_engines():
    """radio.gate = 'estimated' (C4.1's Figure 4.1 baseline) widens the radio to r + 6 sqrt(2) sigma on
    both engines; the agents' own estimated-distance gate does the rest: bit-identical, and not the
    default gate's run (some pair beyond r by true distance is within r by its estimate)."""
    name, overrides = registry.get_law("multi_com_cohesion").example
    base = [*overrides, "control.law='no_com'"]
    sc = load_scenario(name, [*base, "radio.gate='estimated'"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=8)
    assert np.abs(batch.final_q - proc.final_q).max() == 0.0
    assert proc.extra["deadline_drops"] == 0
    assert np.abs(batch.final_q - run_batch(load_scenario(name, base)).final_q).max() > 1e-6


def test_exact_velocity_command_is_identical_on_both_engines():
    name, overrides = registry.get_law("potential_field").example
    sc = load_scenario(name, [*overrides, "control.velocity_command='exact'"])
    batch = run_batch(sc)
    _assert_same(batch, run_processes(sc, agents_per_process=1))
    assert np.abs(batch.final_q - run_batch(load_scenario(name, list(overrides))).final_q).max() > 1e-3
