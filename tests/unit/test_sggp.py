"""SGGP (Section 3.3.1): distributed state machine vs central reference, exact Theta_S, bounds; RS; merging."""

from __future__ import annotations

from collections import deque

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from agent.partition.sggp import (
    Admit, Cand, Count, Echo, Grow, Phase, SggpAgent, SggpRound, merge_assignment, merge_capacities,
    merge_choice, merge_reference, random_selection, round_bound, run_sggp, sggp_order, sggp_reference,
    target_distances,
)
from agent.partition.reference import merge_table
from agent import protocol as proto

D_M = 7.5
"""Lattice distance d [m] of C3.3; neighbours within r = 1.2 d."""


# --------------------------------------------------------------------------- graphs


def lattice(n: int, rng: np.random.Generator, d: float = D_M):
    """n points of a triangular (alpha-)lattice around a random centre, jittered, ids shuffled."""
    rows = np.arange(-15, 16)
    pts = np.array([((c + 0.5 * (r % 2)) * d, r * d * np.sqrt(3) / 2) for r in rows for c in rows])
    centre = rng.uniform(-d, d, 2)
    keep = np.argsort(np.linalg.norm(pts - centre, axis=1), kind="stable")[:n]
    p = pts[keep] + rng.normal(0.0, 0.02 * d, (n, 2))
    ids = rng.permutation(n)
    tree = cKDTree(p)
    positions = {int(ids[k]): p[k] for k in range(n)}
    nbrs = {int(ids[k]): sorted(int(ids[j]) for j in tree.query_ball_point(p[k], 1.2 * d) if j != k)
            for k in range(n)}
    return positions, nbrs


def hop_dist(nbrs, start):
    dist, queue = {start: 0}, deque([start])
    while queue:
        i = queue.popleft()
        for j in nbrs[i]:
            if j not in dist:
                dist[j] = dist[i] + 1
                queue.append(j)
    return dist


def diameter(nbrs):
    return max(max(hop_dist(nbrs, i).values()) for i in nbrs)


def connected(nodes, nbrs):
    nodes = set(nodes)
    if not nodes:
        return True
    sub = {i: [j for j in nbrs[i] if j in nodes] for i in nodes}
    return len(hop_dist(sub, min(nodes))) == len(nodes)


def random_target(rng):
    ang = rng.uniform(0, 2 * np.pi)
    return rng.uniform(100, 300) * np.array([np.cos(ang), np.sin(ang)])


@st.composite
def graphs(draw, max_n=14):
    """Random symmetric graphs, connected or not, from empty to complete."""
    n = draw(st.integers(1, max_n))
    ids = draw(st.permutations(range(100, 100 + n)))
    pairs = draw(st.sets(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1))))
    nbrs = {i: set() for i in ids}
    for a, b in pairs:
        if a != b:
            nbrs[ids[a]].add(ids[b])
            nbrs[ids[b]].add(ids[a])
    dists = {i: float(draw(st.integers(0, 5))) for i in ids}  # few values: many distance ties
    return {i: sorted(js) for i, js in nbrs.items()}, dists


def run_over_wire(nbrs, dists, theta_s, max_rounds):
    """Like run_sggp, but every round's outbox travels as one SggpRound: msgpack and the sggp decoder."""
    agents = {i: SggpAgent(i, theta_s) for i in nbrs}
    inbox = {i: [] for i in agents}
    rounds = 0
    while not all(a.done for a in agents.values()):
        assert rounds < max_rounds
        nxt = {i: [] for i in agents}
        for i, agent in agents.items():
            out, _ = agent.step(rounds, nbrs[i], {"distance_m": dists[i]}, inbox[i])
            raw = proto.encode(SggpRound(tick=7, id=i, round=rounds, msgs=list(out), more=not agent.done))
            wire = proto.decode("sggp", raw)
            assert wire is not None and wire.msgs == list(out)
            for j in nbrs[i]:
                nxt[j].extend(wire.msgs)
        inbox, rounds = nxt, rounds + 1
    return {i for i, a in agents.items() if a.joined}, agents


# --------------------------------------------------------------------------- lattice runs


@settings(max_examples=40, deadline=None)
@given(n=st.integers(30, 120), groups=st.integers(1, 3), seed=st.integers(0, 2**32 - 1))
def test_lattice_split_is_exact_connected_seeded_and_matches_the_reference(n, groups, seed):
    rng = np.random.default_rng(seed)
    positions, nbrs = lattice(n, rng)
    target = random_target(rng)
    theta = n // (groups + 1)
    dists = target_distances(positions, target)
    res = run_sggp(nbrs, dists, theta)

    assert len(res.selected) == theta and not res.short
    assert res.seed in res.selected and res.seeds == (res.seed,)
    assert connected(res.selected, nbrs)
    border = [i for i in nbrs if len(nbrs[i]) <= 4]
    assert border and res.seed == min(border, key=lambda i: (dists[i], i))
    assert res.selected == sggp_reference(positions, nbrs, target, theta)
    assert res.rounds <= round_bound(diameter(nbrs))
    assert res.messages == sum(res.by_kind.values()) > 0
    assert res.deliveries > res.messages
    # one Grow per agent, one Count per non-seed; an Echo per non-seed for the winning wave (plus
    # echoes of losing waves that completed locally before being extinguished)
    assert res.by_kind["Grow"] == n and res.by_kind["Count"] == n - 1 and res.by_kind["Echo"] >= n - 1


def test_120_agents_split_60_and_report_cost():
    rng = np.random.default_rng(2024)
    positions, nbrs = lattice(120, rng)
    dists = target_distances(positions, np.array([85.0, -150.0]))
    res = run_sggp(nbrs, dists, 60)
    assert len(res.selected) == 60 and connected(res.selected, nbrs)
    dia = diameter(nbrs)
    assert res.rounds <= round_bound(dia)
    # cost stays linear-ish in n: every agent broadcasts a handful of messages
    assert res.messages < 15 * 120
    print(f"\nSGGP 120 agents: diameter {dia}, rounds {res.rounds} (bound {round_bound(dia)}), "
          f"messages {res.messages}, deliveries {res.deliveries}, by kind {res.by_kind}")


def test_the_selection_grows_generation_by_generation_from_the_seed():
    rng = np.random.default_rng(5)
    positions, nbrs = lattice(90, rng)
    dists = target_distances(positions, np.array([0.0, 200.0]))
    res = run_sggp(nbrs, dists, 30)
    hops = hop_dist(nbrs, res.seed)
    cut = max(hops[i] for i in res.selected)
    assert all(hops[i] <= cut for i in res.selected)
    assert all(i in res.selected for i in nbrs if hops[i] < cut)  # earlier generations join whole


def test_dissertation_figure_size_30_agents_half_split():
    rng = np.random.default_rng(17)
    positions, nbrs = lattice(30, rng)
    target = np.array([-120.0, 40.0])
    res = run_sggp(nbrs, target_distances(positions, target), 15)
    assert res.selected == sggp_reference(positions, nbrs, target, 15) and len(res.selected) == 15


def test_interior_lattice_agents_are_not_border_agents():
    rng = np.random.default_rng(3)
    _, nbrs = lattice(120, rng)
    agents = {i: SggpAgent(i, 60) for i in nbrs}
    for i, a in agents.items():
        a.step(0, nbrs[i], {"distance_m": 1.0}, [])
    assert {len(nbrs[i]) for i in nbrs if not agents[i].is_border} <= {5, 6}
    assert any(not a.is_border for a in agents.values()) and any(a.is_border for a in agents.values())


# --------------------------------------------------------------------------- any graph


@settings(max_examples=300, deadline=None)
@given(g=graphs(), theta=st.integers(0, 16))
def test_any_graph_terminates_within_the_bound_and_equals_the_reference(g, theta):
    nbrs, dists = g
    res = run_sggp(nbrs, dists, theta)
    ref = sggp_order(nbrs, dists, theta)
    assert res.selected == ref.selected
    assert res.seeds == tuple(sorted(ref.seeds))
    assert res.short == ref.short
    comps = {}
    for seed in ref.seeds:
        comp = ref.order[seed]
        comps[seed] = comp
        chosen = res.selected & set(comp)
        assert len(chosen) == min(theta, len(comp))
        assert connected(chosen, nbrs)
        if theta:
            assert seed in chosen
    worst = max(max(hop_dist(nbrs, s).values()) for s in comps) if comps else 0
    assert res.rounds <= round_bound(worst)


@settings(max_examples=60, deadline=None)
@given(g=graphs(max_n=10), theta=st.integers(0, 12))
def test_the_wire_path_selects_the_same_agents(g, theta):
    nbrs, dists = g
    selected, agents = run_over_wire(nbrs, dists, theta, max_rounds=200)
    assert selected == set(run_sggp(nbrs, dists, theta).selected)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_late_starters_get_the_same_selection(seed):
    """Agents may start a few rounds late (e.g. they learn of the new target later) if the
    messages sent to them meanwhile are handed to their first step."""
    rng = np.random.default_rng(seed)
    positions, nbrs = lattice(int(rng.integers(30, 80)), rng)
    dists = target_distances(positions, random_target(rng))
    start = {i: int(rng.integers(0, 4)) for i in nbrs}
    agents = {i: SggpAgent(i, len(nbrs) // 2) for i in nbrs}
    inbox = {i: [] for i in nbrs}
    rounds = 0
    while not all(a.done for a in agents.values()):
        assert rounds <= round_bound(diameter(nbrs)) + 3
        nxt = {i: [] for i in nbrs}
        for i, a in agents.items():
            if rounds < start[i]:
                nxt[i] += inbox[i]  # not started yet: keep what arrived
                continue
            out, _ = a.step(rounds, nbrs[i], {"distance_m": dists[i]}, inbox[i])
            for m in out:
                for j in nbrs[i]:
                    nxt[j].append(m)
        inbox, rounds = nxt, rounds + 1
    selected = {i for i, a in agents.items() if a.joined}
    assert selected == set(sggp_order(nbrs, dists, len(nbrs) // 2).selected)


def test_small_component_selects_all_and_says_so():
    nbrs = {1: [2], 2: [1, 3], 3: [2]}
    res = run_sggp(nbrs, {1: 3.0, 2: 2.0, 3: 1.0}, theta_s=5)
    assert res.selected == {1, 2, 3} and res.short and res.seed == 3


def test_each_component_runs_its_own_partition():
    nbrs = {1: [2], 2: [1, 3], 3: [2], 7: [8], 8: [7]}
    res = run_sggp(nbrs, {1: 9.0, 2: 1.0, 3: 5.0, 7: 0.5, 8: 4.0}, theta_s=2)
    assert res.seeds == (2, 7) and res.seed == 7
    assert res.selected == {2, 1, 7, 8} and not res.short  # seed 2 counts son 1 before son 3


def test_a_graph_without_border_agents_still_elects_the_closest_agent():
    complete = {i: [j for j in range(7) if j != i] for i in range(7)}  # every agent has 6 neighbours
    dists = {i: float(10 - i) for i in range(7)}
    res = run_sggp(complete, dists, 3)
    assert res.seed == 6 and res.selected == {6, 0, 1}  # the seed's sons counted in id order


def test_isolated_agent_is_its_own_group():
    agent = SggpAgent(4, theta_s=1)
    out, events = agent.step(0, [], {"distance_m": 2.0}, [])
    assert agent.done and agent.joined and agent.is_seed and agent.seed_id == 4
    assert [e.kind for e in events] == ["elected", "decided"] and events[1].short is False
    assert agent.step(1, [], {"distance_m": 2.0}, []) == ([], [])


def test_asymmetric_neighbours_are_rejected():
    with pytest.raises(ValueError, match="symmetric"):
        run_sggp({1: [2], 2: []}, {1: 0.0, 2: 1.0}, 1)


def test_agent_api_counters_and_events():
    rng = np.random.default_rng(11)
    positions, nbrs = lattice(40, rng)
    dists = target_distances(positions, np.array([150.0, 0.0]))
    agents = {i: SggpAgent(i, 20) for i in nbrs}
    inbox = {i: [] for i in nbrs}
    events = []
    for r in range(round_bound(diameter(nbrs))):
        nxt = {i: [] for i in nbrs}
        for i, a in agents.items():
            out, ev = a.step(r, nbrs[i], {"distance_m": dists[i]}, inbox[i])
            events += ev
            for m in out:
                for j in nbrs[i]:
                    nxt[j].append(m)
        inbox = nxt
    assert all(a.done and a.phase is Phase.DONE for a in agents.values())
    seed = run_sggp(nbrs, dists, 20).seed
    assert {a.seed_id for a in agents.values()} == {seed}
    assert [e.agent for e in events if e.kind == "elected"] == [seed]
    decided = [e for e in events if e.kind == "decided"]
    assert sorted(e.agent for e in decided) == sorted(nbrs)
    assert {e.agent for e in decided if e.joined} == {i for i, a in agents.items() if a.joined}
    assert sum(a.joined for a in agents.values()) == 20
    assert all(a.sent == sum(a.sent_by_kind.values()) >= 2 and a.rounds >= 1 for a in agents.values())


# --------------------------------------------------------------------------- wire


@settings(max_examples=200, deadline=None)
@given(
    msg=st.one_of(
        st.builds(Cand, st.integers(0, 10**6), st.integers(0, 1), st.floats(0, 1e6), st.integers(0, 10**6), st.integers(-1, 10**6)),
        st.builds(Echo, st.integers(0, 10**6), st.integers(0, 10**6), st.integers(0, 10**6)),
        st.builds(Grow, st.integers(0, 10**6), st.integers(0, 10**6), st.integers(0, 500), st.integers(-1, 10**6), st.integers(0, 500)),
        st.builds(Count, st.integers(0, 10**6), st.integers(0, 10**6), st.lists(st.integers(0, 500), min_size=1).map(tuple)),
        st.builds(Admit, st.integers(0, 10**6), st.integers(0, 10**6), st.integers(0, 500), st.booleans(),
                  st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 500))).map(tuple)),
    )
)
def test_wire_round_trip(msg):
    """Every SGGP message travels as itself inside an SggpRound, and decodes to an equal one."""
    raw = proto.encode(SggpRound(3, 1, 0, [msg], True))
    assert proto.decode("sggp", raw) == SggpRound(3, 1, 0, [msg], True)


@pytest.mark.parametrize("payload", [
    msgspec.msgpack.encode(["SggpRound", 1, 2, 0, [["Nope", 1]], True]),         # unknown message kind
    msgspec.msgpack.encode(["SggpRound", 1, 2, 0, [["Cand", 1, 0]], True]),       # truncated Cand
    msgspec.msgpack.encode(["SggpRound", 1, 2, 0, [["Cand", 1, 0, float("nan"), 3, -1]], True]),  # NaN distance
    msgspec.msgpack.encode(["SggpRound", 1, 2, 0, [["Echo", 1, 2, 3]], 1]),       # `more` not a bool
    msgspec.msgpack.encode(["Values", 1, 2, 0, [0.5]]),                           # another channel's type
])
def test_malformed_sggp_payloads_are_dropped_and_counted(payload):
    drops = proto.DropCounter()
    assert proto.decode("sggp", payload, drops) is None
    assert drops.total == 1


# --------------------------------------------------------------------------- RS


@settings(max_examples=50, deadline=None)
@given(n=st.integers(0, 150), theta=st.integers(0, 160), seed=st.integers(0, 2**32 - 1))
def test_random_selection_takes_exactly_theta_s(n, theta, seed):
    ids = range(10, 10 + n)
    pick = random_selection(ids, theta, np.random.default_rng(seed))
    assert len(pick) == min(theta, n) and pick <= set(ids)
    assert pick == random_selection(reversed(ids), theta, np.random.default_rng(seed))


# --------------------------------------------------------------------------- merging


@st.composite
def merge_tables(draw):
    groups = draw(st.lists(st.integers(0, 9), min_size=1, max_size=4, unique=True))
    members = draw(st.lists(st.integers(0, 500), min_size=0, max_size=40, unique=True))
    dist = st.integers(0, 20).map(float)  # coarse: ties between members and between groups
    return {i: {g: draw(dist) for g in groups} for i in members}, groups


@settings(max_examples=200, deadline=None)
@given(tg=merge_tables())
def test_merge_splits_into_equal_parts_each_joining_a_remaining_group(tg):
    table, groups = tg
    ref = merge_reference(table)
    assert merge_assignment(table) == ref  # every member's own decision = the central one
    assert set(ref) == set(table) and set(ref.values()) <= set(groups)
    sizes = [sum(1 for g in ref.values() if g == k) for k in groups]
    assert sum(sizes) == len(table) and max(sizes) - min(sizes) <= 1
    assert not table or sizes == [merge_capacities(table)[k] for k in groups]


def test_merge_sends_members_to_the_nearer_target_and_one_group_takes_all():
    # the vanishing group lies on a line between targets of groups 1 (left) and 2 (right)
    positions = {i: (float(i), 0.0) for i in range(10)}
    table = merge_table(positions, range(10), {1: (-50.0, 0.0), 2: (60.0, 0.0)})
    parts = merge_reference(table)
    assert {i for i, g in parts.items() if g == 1} == {0, 1, 2, 3, 4}
    assert merge_choice(9, table) == 2
    assert set(merge_reference(merge_table(positions, range(10), {1: (0.0, 0.0)})).values()) == {1}
    with pytest.raises(ValueError):
        merge_reference({1: {}})


def test_malformed_or_forged_inner_messages_are_left_out_and_counted():
    """A round whose sender is genuine but whose messages name agents outside the swarm (a
    candidacy of agent 10**6 at distance 0 would win the election for nobody and stall it) or
    speak for another sender: left out, counted, and the split is the honest one."""
    from agent.partition.messages import Cand, Count, SggpRound, well_formed
    from agent.partition.runtime import PartitionConfig, Partitioner

    n = 6
    nbrs = {i: [j for j in (i - 1, i + 1) if 0 <= j < n] for i in range(n)}  # a path 0-1-2-3-4-5
    dists = {i: float(n - i) for i in range(n)}
    parts = {i: Partitioner(i, PartitionConfig("sggp", n)) for i in range(n)}
    for i, p in parts.items():
        p.start(1, 2, dists[i], nbrs[i])
    assert not well_formed(Cand(2, 0, 0.0, 10**6, -1), 2, n) and not well_formed(Cand(3, 0, 0.0, 3, -1), 2, n)
    assert not well_formed(Count(2, 1, (1, 99)), 2, n) and well_formed(Cand(2, 0, 1.0, 2, -1), 2, n)
    for k in range(60):
        if not any(p.active for p in parts.values()):
            break
        out = {i: p.outgoing(k) for i, p in parts.items() if p.active}
        if k == 0:  # agent 2's round also carries a forged candidacy and a message in agent 3's name
            r = out[2]
            out[2] = SggpRound(r.tick, r.id, r.round, [*r.msgs, Cand(2, 0, 0.0, 10**6, -1), Cand(3, 0, 0.0, 3, -1)],
                               r.more)
        for i, p in parts.items():
            if p.active:
                p.incoming({j: out[j] for j in p.expected() if j in out})
    assert not any(p.active for p in parts.values())
    selected = {i for i, p in parts.items() if p.joined_events}
    assert selected == set(run_sggp(nbrs, dists, n // 2).selected)
    assert parts[1].rejected == 2 and parts[3].rejected == 2 and sum(p.rejected for p in parts.values()) == 4
