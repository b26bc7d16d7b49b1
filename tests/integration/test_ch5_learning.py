"""Chapter 5: cooperative Q-learning of predator avoidance (law predator_avoidance, swarm learn)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import agent.laws as registry
from world.engines.batch import run_batch
from world.cli.swarm import main as swarm_main
from world.engines.launch import run_processes
from world.runs.learn import run_episodes
from world.scenario import ScenarioError, load_scenario

pytestmark = pytest.mark.integration

METHODS = ["independent", "independent_maf", "cooperative_literal", "cooperative_sum", "cooperative_average"]


def _example(*extra):
    name, overrides = registry.get_law("predator_avoidance").example
    return load_scenario(name, [*overrides, *extra])


@pytest.mark.parametrize("method", METHODS)
def test_every_learning_method_is_identical_on_both_engines(method):
    """Alert flooding, Q values on channel q and MAF's sparse rounds with a local stop travel over
    Zenoh; the trajectories, and so every action and Q value behind them, match to the bit."""
    sc = _example(f"learning.method={method!r}")
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=5)
    assert np.abs(batch.final_q - proc.final_q).max() == 0.0
    assert proc.extra["deadline_drops"] == 0
    sent = proc.extra["messages"]["sent"]
    assert sent["alert"] == sc.swarm.n * sc.sim.steps           # one alert round every tick
    assert ("q" in sent) == method.startswith("cooperative")    # Q values leave an agent only on q
    assert ("maf" in sent) == (method != "independent")
    mem = batch.rows.memory["predator_avoidance"]
    assert (mem.stamp >= 0).all()                               # the alert reached every agent
    assert (mem.action >= 0).all() and mem.updates.sum() > 0


@pytest.mark.parametrize("method, schedule", [("cooperative_sum", "constant"), ("independent_maf", "constant"),
                                              ("cooperative_literal", "visits")])
def test_episodes_are_identical_on_both_engines(tmp_path, method, schedule):
    """`swarm learn --engine processes`: the agent processes live through all episodes (Q tables
    and visit counts carried over in their own memory, reported at each episode's handshake,
    written by --save-q at the stop); every episode row and every table equals the batch
    engine's, also with the decaying rate alpha / visits and the divergence flag."""
    over = ["swarm.n=8", "sim.steps=300", "sim.record_every=50", "predators.0.appear_s=0.1",
            "predators.0.spawn_distance_m=70.0", f"learning.alpha_schedule={schedule!r}"]
    sc = load_scenario("ch5_predator", [*over, f"learning.method={method!r}"])
    batch = run_episodes(sc, 3)
    out = tmp_path / "proc"
    assert swarm_main(["learn", "ch5_predator", "--engine", "processes", "--episodes", "3", "--quiet", "--no-plots",
                       "--method", method, "--out", str(out), *sum((["--set", o] for o in over), [])]) == 0
    with open(out / "episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3
    for b, r in zip(batch.rows, rows):
        for key in ("agreement", "connectivity_final", "connectivity_min", "topology_T", "reward_final", "dq_mean",
                    "q_abs_max", "maf_rounds"):
            assert float(r[key]) == float(getattr(b, key)), (key, b.episode)
        assert (r["diverged"] == "True") == b.diverged
    assert np.array_equal(np.stack([np.load(out / "q" / f"agent-{i}.npy") for i in range(8)]), batch.q)
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["engine"] == "processes" and meta["deadline_drops"] == 0
    assert len({r["topology_T"] for r in rows} | {r["dq_mean"] for r in rows}) > 2   # the episodes differ


def test_two_predators_enter_the_state_on_both_engines():
    """n_p of (5.2) counts the predators an agent senses: with two predators coming from
    opposite sides, agents reach states with n_p = 2, identically on both engines."""
    sc = _example("learning.max_predators=2", "sensing.predator_range_m=80.0",
                  "predators=[{speed_mps = 40.0, appear_s = 0.02, spawn_distance_m = 55.0, bearing_deg = 0.0}, "
                  "{speed_mps = 40.0, appear_s = 0.02, spawn_distance_m = 55.0, bearing_deg = 180.0}]")
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=5)
    assert np.abs(batch.final_q - proc.final_q).max() == 0.0
    mem = batch.rows.memory["predator_avoidance"]
    width = sc.learning.max_neighbours_for(sc.swarm.n) + 1
    assert mem.q.shape[1] == 3 * width
    visited = np.flatnonzero(np.abs(mem.q).sum(axis=(0, 2)) > 0)  # states some agent updated from
    assert (visited // width == 2).any() and (mem.state // width == 2).any()


def test_literal_write_back_grows_and_is_flagged_not_fatal():
    """(5.4) written back into Q_i is not a contraction: over 3 episodes its max |Q| outgrows the
    (5.3)-bounded variants' (measured on ch5_predator, 8 episodes: 8.0, 46.8, 207, 1089, 2478,
    23304, 59518, 119982 against <= 5.4 for cooperative_sum and <= 2.6 for cooperative_average), and the
    divergence detector flags it at the default bound 2 r_max / (1 - gamma) = 12.6, in the episode
    where |Q| first passes it."""
    lit = run_episodes(load_scenario("ch5_predator", ["learning.method='cooperative_literal'"]), 3)
    summ = run_episodes(load_scenario("ch5_predator", ["learning.method='cooperative_sum'"]), 3)
    bound = lit.scenario.learning.divergence_bound
    assert bound == pytest.approx(2 * 6 / 0.95)
    assert any(r.diverged for r in lit.rows) and np.isfinite(lit.q).all()
    first = next(r.episode for r in lit.rows if r.q_abs_max > bound)
    assert [r.diverged for r in lit.rows][first:] == [True] * (3 - first)   # from that episode on, every one
    assert not any(r.diverged for r in lit.rows[:first])
    assert not any(r.diverged for r in summ.rows)
    assert lit.rows[-1].q_abs_max > 4 * summ.rows[-1].q_abs_max
    assert summ.rows[-1].q_abs_max <= 6 / (1 - 0.05) + 1e-9    # bounded by max r / (1 - gamma)


def test_q_persists_across_episodes_and_episodes_differ():
    sc = load_scenario("ch5_predator", ["sim.steps=1500", "swarm.n=10"])
    res = run_episodes(sc, 2)
    assert [r.episode for r in res.rows] == [0, 1]
    assert res.q is not None and np.abs(res.q).max() > 0
    again = run_episodes(sc, 1, q0=res.q)
    assert again.rows[0].dq_mean != res.rows[0].dq_mean       # it started from the learned tables


def test_swarm_learn_writes_episodes_metrics_and_tables(tmp_path, capsys):
    out = tmp_path / "learn"
    code = swarm_main(["learn", "ch5_predator", "--episodes", "2", "--quiet", "--out", str(out),
                       "--set", "sim.steps=1500", "--set", "swarm.n=8", "--method", "independent_maf"])
    assert code == 0
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [r["episode"] for r in rows] == ["0", "1"]
    for key in ("agreement", "connectivity_final", "connectivity_min", "topology_T", "reward_final", "dq_mean",
                "q_abs_max", "episode_s"):
        assert key in rows[0]
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["method"] == "independent_maf"
    assert meta["provenance"]["overrides"] == ["sim.steps=1500", "swarm.n=8", "learning.method='independent_maf'"]
    for key in ("agreement_last10", "connectivity_final_last10", "episodes_to_agreement", "q_diverged",
                "q_diverged_episode"):
        assert key in meta["summary"]
    assert len(list((out / "q").glob("agent-*.npy"))) == 8
    code = swarm_main(["learn", "ch5_predator", "--episodes", "1", "--quiet", "--out", str(tmp_path / "again"),
                       "--set", "sim.steps=300", "--set", "swarm.n=8", "--load-q", str(out / "q")])
    assert code == 0
    assert swarm_main(["learn", "ch5_predator", "--quiet", "--set", "swarm.n=9", "--load-q", str(out / "q")]) == 2
    assert "holds 8 agent tables" in capsys.readouterr().err
    assert swarm_main(["learn", "ch2_sine", "--quiet"]) == 2


def test_predators_must_be_sensed_where_they_repel():
    with pytest.raises(ScenarioError, match="predator_range_m"):
        load_scenario("ch5_predator", ["sensing.predator_range_m=5.0"])


def test_a_robot_starts_from_a_learned_table(tmp_path):
    """swarm-agent --q-table: the node's learning memory starts from the table swarm learn wrote."""
    from agent.cli import load_q_table
    from agent.config import node_settings
    from agent.runtime.node import Node
    from world.to_agent import agent_config

    sc = load_scenario("ch5_predator", ["swarm.n=8"])
    cfg = agent_config(sc)
    table = np.arange(16 * 4, dtype=float).reshape(16, 4)     # (n_p in 0..1) x (|N| in 0..7) states
    np.save(tmp_path / "agent-3.npy", table)
    loaded = load_q_table(str(tmp_path), 3, cfg)
    assert np.array_equal(loaded, table)

    class _Host:
        tr = None

    from dataclasses import replace

    node = Node(_Host(), replace(node_settings(cfg, "r", 3), q_table=loaded))
    assert np.array_equal(node.rows.memory["predator_avoidance"].q[0], table)
    np.save(tmp_path / "agent-4.npy", table[:5])
    with pytest.raises(ValueError, match=r"needs \(16, 4\)"):
        load_q_table(str(tmp_path), 4, cfg)
    with pytest.raises(ValueError, match="not found"):
        load_q_table(str(tmp_path), 5, cfg)
