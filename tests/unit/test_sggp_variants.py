"""SGGP's corrected variants (docs/claims.md C3.3): ``sggp_wait`` (stragglers select nobody and
wait) and ``sggp_connected`` (the group grows only by agents whose leaving keeps the rest
connected). Each against its central reference (agent/partition/reference.py), on the wire, and
on the graphs where the method as written fails."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from agent import protocol as proto
from agent.partition.messages import Pick, SggpRound, Topo, well_formed
from agent.partition.reference import articulation_points, components, connected_growth
from agent.partition.runtime import PartitionConfig, Partitioner
from agent.partition.sggp import SggpAgent, round_bound, run_sggp, sggp_order, target_distances
from test_sggp import connected, diameter, graphs, lattice

VARIANTS = ("sggp_wait", "sggp_connected")


def geometric(seed: int, n: int = 60, box_m: float = 60.0, r_m: float = 13.0):
    """n agents uniform in a box, linked within r: less regular than a lattice (a flock in motion)."""
    p = np.random.default_rng(seed).uniform(0.0, box_m, (n, 2))
    tree = cKDTree(p)
    nbrs = {k: sorted(j for j in tree.query_ball_point(p[k], r_m) if j != k) for k in range(n)}
    return {k: p[k] for k in range(n)}, nbrs


def with_stragglers(seed: int):
    """A 60-agent lattice plus three lone agents and one pair, far away: 4 extra components."""
    positions, nbrs = lattice(60, np.random.default_rng(seed))
    extra = {60: [], 61: [], 62: [], 63: [64], 64: [63]}
    for k, i in enumerate(extra):
        positions[i] = np.array([500.0 + 50.0 * k, 0.0])
    return positions, {**nbrs, **extra}


# --------------------------------------------------------------------------- the references' rules


def test_articulation_points_by_hand():
    path = {0: [1], 1: [0, 2], 2: [1, 3], 3: [2]}
    assert articulation_points(path, {0, 1, 2, 3}) == {1, 2}
    assert articulation_points(path, {1, 2, 3}) == {2}
    ring = {i: [(i - 1) % 5, (i + 1) % 5] for i in range(5)}
    assert articulation_points(ring, set(range(5))) == set()
    bowtie = {0: [1, 2], 1: [0, 2], 2: [0, 1, 3, 4], 3: [2, 4], 4: [2, 3]}
    assert articulation_points(bowtie, set(bowtie)) == {2}


def test_connected_growth_by_hand():
    """A T: 0-1-2-3 with 4 hanging on 1. As written the 3 first in SGGP order from seed 0 are
    {0, 1, 2} and 4 is cut off; the corrected growth may not take 1 while 4 hangs on it alone."""
    t = {0: [1], 1: [0, 2, 4], 2: [1, 3], 3: [2], 4: [1]}
    d = {0: 0.0, 1: 1.0, 2: 2.0, 3: 3.0, 4: 1.5}
    as_written = sggp_order(t, d, 3)
    assert as_written.selected == {0, 1, 2} and not connected({3, 4}, t)
    assert connected_growth(t, sorted(t), 0, 3) == [0]       # stuck: 1 is a cut vertex of the rest
    assert sggp_order(t, d, 3, method="sggp_connected").short
    # with 4 also linked to 2 the rest stays whole: 0, 1, then 2 would cut 3 off; 4 is fine
    t2 = {0: [1], 1: [0, 2, 4], 2: [1, 3, 4], 3: [2], 4: [1, 2]}
    assert connected_growth(t2, sorted(t2), 0, 3) == [0, 1, 4]
    assert connected({2, 3}, t2)


# --------------------------------------------------------------------------- distributed == central


@settings(max_examples=200, deadline=None)
@given(g=graphs(), theta=st.integers(0, 16), method=st.sampled_from(VARIANTS))
def test_any_graph_the_variants_equal_their_reference(g, theta, method):
    nbrs, dists = g
    res = run_sggp(nbrs, dists, theta, method=method)
    ref = sggp_order(nbrs, dists, theta, method=method)
    assert res.selected == ref.selected
    assert res.seeds == tuple(sorted(ref.seeds)) and res.short == ref.short
    comps = components(nbrs)
    assert res.rounds <= max(round_bound(diameter({i: nbrs[i] for i in c})) for c in comps)
    for comp in comps:   # a component smaller than theta_s selects nobody and has no seed
        if len(comp) < theta:
            assert not (set(comp) & res.selected) and not (set(comp) & set(res.seeds))
    if method == "sggp_connected":
        assert all(connected(res.selected & set(c), nbrs) for c in comps)
        # the rest falls into no more pieces than removing the seeds alone makes (the election picks
        # the seed, which may itself be a cut vertex; every agent the growth adds is not)
        def pieces(gone):
            rest = {i: [j for j in nbrs[i] if j not in gone] for i in nbrs if i not in gone}
            return len(components(rest)) if rest else 0
        assert pieces(res.selected) <= pieces(set(res.seeds) & res.selected)


@settings(max_examples=40, deadline=None)
@given(g=graphs(max_n=10), theta=st.integers(0, 12), method=st.sampled_from(VARIANTS))
def test_the_variants_travel_over_the_wire(g, theta, method):
    """Every round's outbox (Topo and Pick included) through msgpack, the sggp decoder and
    well_formed selects what the direct run selects."""
    nbrs, dists = g
    n_ids = max(nbrs) + 1
    agents = {i: SggpAgent(i, theta, method=method) for i in nbrs}
    inbox = {i: [] for i in agents}
    rounds = 0
    while not all(a.done for a in agents.values()):
        assert rounds < 5 * len(nbrs) + 5
        nxt = {i: [] for i in agents}
        for i, agent in agents.items():
            out, _ = agent.step(rounds, nbrs[i], {"distance_m": dists[i]}, inbox[i])
            wire = proto.decode("sggp", proto.encode(SggpRound(tick=3, id=i, round=rounds, msgs=list(out),
                                                               more=not agent.done)))
            assert wire is not None and wire.msgs == list(out)
            assert all(well_formed(m, i, n_ids) for m in wire.msgs)
            for j in nbrs[i]:
                nxt[j].extend(wire.msgs)
        inbox, rounds = nxt, rounds + 1
    assert {i for i, a in agents.items() if a.joined} == run_sggp(nbrs, dists, theta, method=method).selected


def test_forged_topo_and_pick_are_not_well_formed():
    assert well_formed(Topo(3, 2, ((3, 2, 4),)), 3, 10)
    assert not well_formed(Topo(3, 2, ((3, 12),)), 3, 10)       # an agent outside the swarm
    assert not well_formed(Topo(3, 2, ()), 3, 10)
    assert not well_formed(Topo(4, 2, ((3, 2),)), 3, 10)        # not the round's sender
    assert well_formed(Pick(3, 0, False, (0, 1, 3)), 3, 10)
    assert not well_formed(Pick(3, 0, False, (0, -1)), 3, 10)
    assert not well_formed(Pick(3, -1, False, ()), 3, 10)


# --------------------------------------------------------------------------- where as written fails


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_stragglers_no_longer_inflate_the_group(seed):
    """C3.3 at t = 1.26 s: 61-64 selected instead of 60, each straggler its own seed. Here a
    60-agent flock plus 4 straggler components (5 agents) and Theta_S = 30."""
    positions, nbrs = with_stragglers(seed)
    d = target_distances(positions, [-200.0, 40.0])
    as_written = run_sggp(nbrs, d, 30)
    assert len(as_written.selected) == 30 + 5 and len(as_written.seeds) == 5
    for method in VARIANTS:
        res = run_sggp(nbrs, d, 30, method=method)
        assert len(res.selected) == 30 and res.seeds == (res.seed,) and res.seed < 60
        assert not res.selected & {60, 61, 62, 63, 64} and res.short   # the stragglers say they were short


def test_the_connected_variant_keeps_the_rest_whole_where_as_written_splits_it():
    """200 random geometric graphs (60 agents in 60 x 60 m, r = 13 m, connected), Theta_S = 30:
    as written the 30 left behind are one piece in 74 of them (measured); sggp_connected in every
    one, with exactly 30 selected in 191 (the other 8: no agent could join without splitting the
    rest, the group stays short and says so)."""
    counts = {"sggp": [0, 0], "sggp_connected": [0, 0]}
    graphs_used = 0
    for seed in range(300):
        positions, nbrs = geometric(seed)
        if len(components(nbrs)) != 1:
            continue
        graphs_used += 1
        d = target_distances(positions, [200.0, 30.0])
        for method, c in counts.items():
            ref = sggp_order(nbrs, d, 30, method=method)
            c[0] += connected(set(nbrs) - ref.selected, nbrs)
            c[1] += len(ref.selected) == 30
            assert connected(ref.selected, nbrs) and (len(ref.selected) == 30) != ref.short
    assert graphs_used == 199
    assert counts["sggp"] == [74, 199] and counts["sggp_connected"] == [199, 191]


# --------------------------------------------------------------------------- waiting stragglers


def test_a_waiting_straggler_joins_its_nearest_new_neighbours_group():
    part = Partitioner(7, PartitionConfig("sggp_wait", n_agents=10))
    part.seen = {0}
    assert part.new_target(np.array([True, True])) == 1
    part.start(1, 2, 40.0, [8])                 # a pair {7, 8}: smaller than Theta_S = 5
    peer = SggpAgent(8, 5, method="sggp_wait")
    inbox: list = []
    while not part.agent.done:
        msg = part.outgoing(0)
        out, _ = peer.step(0, [7], {"distance_m": 41.0}, inbox)
        inbox = msg.msgs
        part.incoming({8: SggpRound(0, 8, 0, out, not peer.done)})
    assert part.waiting and not part.joined_events
    assert part.join_when_connected([8], [1.0], [0]) is None            # only its own snapshot peer
    assert part.join_when_connected([8, 3, 2], [1.0, 6.0, 5.0], [0, 1, 0]) == 0  # nearest new one: 2
    assert not part.waiting and part.join_when_connected([3], [1.0], [1]) is None
    as_written = Partitioner(7, PartitionConfig("sggp", n_agents=10))
    assert not as_written.waiting and as_written.join_when_connected([3], [1.0], [1]) is None
