"""Target information by sensing or multi-hop relaying (Section 2.2.2's assumption)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.exchange import answer_batch
from agent.tick import Rows, Sensing, plan, run_sync
from agent.core.graph import Edges
from agent.control.flocking import alpha_term, beta_term
from agent.control.target_info import NO_STAMP, TargetBeliefs, relay_update
from world.to_agent import decide_config
from world.engines.batch import run_batch
from world.sim.physics import target_paths
from world.sim.sensors import Sensors
from world.sim.physics import integrate, obstacle_arrays
from world.sim.radio import link_edges
from world.scenario import load_scenario

# --- relay_update ----------------------------------------------------------------------------


def _beliefs(stamps, sources, dim=2) -> TargetBeliefs:
    n = len(stamps)
    pos = np.arange(n * dim, dtype=float).reshape(n, dim)
    return TargetBeliefs(pos, -pos, np.asarray(stamps, dtype=np.int64), np.asarray(sources, dtype=np.int64))


def test_relay_picks_the_freshest_stamp():
    # row 0 controlled; neighbours 1..3 offer stamps 4, 9, 7
    sent = _beliefs([5, 4, 9, 7], [0, 1, 2, 3])
    out = relay_update(sent, Edges.star(3), 1)
    assert out.stamp.tolist() == [9] and out.source.tolist() == [2]
    np.testing.assert_array_equal(out.pos_m[0], sent.pos_m[2])
    np.testing.assert_array_equal(out.vel_mps[0], sent.vel_mps[2])


def test_relay_ties_go_to_the_smaller_source_id():
    sent = _beliefs([3, 8, 8, 8], [0, 12, 5, 9])
    out = relay_update(sent, Edges.star(3), 1)
    assert (out.stamp[0], out.source[0]) == (8, 5)
    np.testing.assert_array_equal(out.pos_m[0], sent.pos_m[2])


def test_own_fresh_measurement_is_kept_and_no_estimate_stays_unknown():
    sent = _beliefs([10, 9, NO_STAMP], [0, 4, -1])
    out = relay_update(sent, Edges.star(2), 1)
    assert (out.stamp[0], out.source[0]) == (10, 0)
    alone = relay_update(_beliefs([NO_STAMP], [-1]), Edges.star(0), 1)
    assert not alone.known[0]
    assert TargetBeliefs.empty(3, 2).known.tolist() == [False, False, False]


@settings(max_examples=150, deadline=None)
@given(data=st.data(), n=st.integers(1, 12))
def test_relay_matches_brute_force_on_random_graphs(data, n):
    stamps = data.draw(st.lists(st.integers(NO_STAMP, 5), min_size=n, max_size=n), label="stamps")
    sources = [s if s == NO_STAMP else data.draw(st.integers(0, 20)) for s in stamps]
    sources = [-1 if stamp == NO_STAMP else s for stamp, s in zip(stamps, sources)]
    pairs = data.draw(st.sets(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1))), label="edges")
    pairs = sorted((i, j) for i, j in pairs if i != j)
    edges = Edges(np.array([i for i, _ in pairs], dtype=np.intp), np.array([j for _, j in pairs], dtype=np.intp))
    sent = _beliefs(stamps, sources)
    out = relay_update(sent, edges, n)
    for i in range(n):
        cands = [i, *[j for a, j in pairs if a == i]]
        best = max(cands, key=lambda c: (stamps[c], -sources[c]))
        assert (out.stamp[i], out.source[i]) == (stamps[best], sources[best])
        # the adopted estimate is one of the candidates carrying that (stamp, source)
        assert any(
            np.array_equal(out.pos_m[i], sent.pos_m[c]) for c in cands if (stamps[c], sources[c]) == (stamps[best], sources[best])
        )


def test_relayed_estimate_is_extrapolated_over_its_age():
    b = TargetBeliefs(np.array([[1.0, 2.0], [0.0, 0.0]]), np.array([[3.0, -1.0], [5.0, 5.0]]),
                      np.array([4, NO_STAMP]), np.array([7, -1]))
    q, p = b.at(tick=14, dt_s=0.5)
    np.testing.assert_allclose(q[0], [1.0 + 3.0 * 5.0, 2.0 - 1.0 * 5.0])
    np.testing.assert_array_equal(q[1], [0.0, 0.0])  # unknown: no extrapolation
    np.testing.assert_array_equal(p, b.vel_mps)


# --- multi-hop spreading in a batch run ------------------------------------------------------

N_CHAIN = 7
SPACING = 7.5  # = d, inside the radio range r = 9 and beyond two hops (15 > 9)


def _chain_scenario(law: str = "multi_com", steps: int = 12):
    return load_scenario("ch2_sine", [
        f"swarm.n={N_CHAIN + 1}",
        f"sim.steps={steps}",
        "sim.record_every=1",
        f"control.law={law}",
        'targets.0.kind="static"',
        "targets.0.pos_m=[-2.0, 0.0]",
        "sensing.target_range_m=3.0",
        # pinned here so that edits of the shipped file cannot break the geometry of the test
        "control.d_m=7.5", "control.k=1.2", "radio.range_m=9.0",
        "obstacles.0.center_m=[500.0, 500.0]", "obstacles.1.center_m=[500.0, 600.0]",
    ])


def _chain_state():
    q = np.zeros((N_CHAIN + 1, 2))
    q[:N_CHAIN, 0] = SPACING * np.arange(N_CHAIN)
    q[N_CHAIN] = [0.0, -60.0]  # an isolated agent, far from everyone and from the target
    return q, np.zeros_like(q)


def _step_by_step(sc, q, p):
    """run_batch's loop, keeping the beliefs and commands of every tick."""
    cfg = decide_config(sc)
    paths = target_paths(sc)
    centers, radii = obstacle_arrays(sc)
    n, dim = q.shape
    rows = Rows.start(np.arange(n), dim)
    sensors = Sensors(sc, paths)
    history = []
    for k in range(sc.sim.steps):
        obs = sensors.observe(q, p, k * sc.sim.dt_s)
        sensing = Sensing(k, obs.q, obs.p, obs.sensed, centers, radii)
        u = run_sync(plan(cfg, rows, sensing), lambda ex: answer_batch(ex, obs.edges)).u
        history.append((obs, u, rows.beliefs, q.copy(), p.copy()))
        q, p = integrate(q, p, u, sc.sim.dt_s)
    return history, q, p


@pytest.mark.parametrize("law", ["no_com", "single_com", "multi_com"])
def test_information_spreads_one_hop_per_tick(law):
    sc = _chain_scenario(law)
    q0, p0 = _chain_state()
    history, q_end, p_end = _step_by_step(sc, q0, p0)
    for obs, *_ in history:
        assert obs.sensed.mask[:, 0].tolist() == [True] + [False] * N_CHAIN  # only the agent near the target
    known = np.array([b.known for _, _, b, _, _ in history])  # (ticks, n): held after tick k's decision
    for agent in range(N_CHAIN):
        first = int(np.argmax(known[:, agent]))
        assert known[first, agent]
        # agent k holds the estimate after exactly k ticks (k decisions); agent 0 from its own sensing
        assert first + 1 == max(agent, 1), f"agent {agent} first knew after {first + 1} ticks"
        assert history[first][2].source[agent] == 0
        assert history[first][2].stamp[agent] == 0  # the very first measurement
        # later on agent k holds the measurement taken k - 1 ticks earlier (agent 1 gets it in the
        # tick it was sensed, because a sensing row broadcasts its fresh measurement)
        last = len(history) - 1
        assert history[last][2].stamp[agent] == last - max(agent - 1, 0)
    assert not known[:, N_CHAIN].any()

    # rows that have not heard of the target get exactly the flocking terms, no tracking force
    prm = decide_config(sc).params
    centers, radii = obstacle_arrays(sc)
    for obs, u, beliefs, q, p in history:
        pure = alpha_term(obs.q, obs.p, obs.edges, len(q), prm) + beta_term(obs.q, obs.p, centers, radii, prm)
        unaware = ~beliefs.known
        np.testing.assert_array_equal(u[unaware], pure[unaware])
        aware = beliefs.known
        assert np.all(u[aware, 0] != pure[aware, 0])  # the target lies along -x

    # run_batch does the same: the isolated agent never moves; the chain's agents do
    res = run_batch(sc, q0=q0, p0=p0)
    np.testing.assert_array_equal(res.final_q, q_end)
    np.testing.assert_array_equal(res.final_p, p_end)
    np.testing.assert_array_equal(res.final_q[N_CHAIN], q0[N_CHAIN])
    np.testing.assert_array_equal(res.final_p[N_CHAIN], 0.0)
    assert np.all(res.final_p[:N_CHAIN, 0] < 0.0)  # pulled towards the target at x = -2


def test_infinite_range_everyone_senses():
    sc = load_scenario("ch2_sine", ["swarm.n=5", "sim.steps=1", "sensing.target_range_m=inf", "radio.range_m=9.0"])
    q, p = _chain_state()
    q, p = q[:5], p[:5]
    obs = Sensors(sc, target_paths(sc)).observe(q, p, 0.0)
    assert obs.sensed.mask.all()
    assert link_edges(q, sc.radio_range_m).i.tolist() == [0, 1, 1, 2, 2, 3, 3, 4]
