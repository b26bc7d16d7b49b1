"""Chapter 5 learning pieces: numbers computed by hand, the literal (5.4)'s geometric growth,
the cooperative sums in a node's view equal to the batch engine's (bit for bit), the safe
places and the topology measure T. MAF: test_learning_maf.py."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from agent.core.graph import Edges
from agent.learning import qlearning as ql
from agent.learning.params import LearningParams
from agent.learning.safe_places import safe_places
from agent.learning.topology import topology_step

ALPHA, GAMMA = 0.5, 0.05
D_M = 16.0
"""Lattice distance d of 5.5.1 [m]; neighbours within r = 1.2 d = 19.2 m."""


def tri_lattice(rows: int, cols: int, d: float = D_M) -> np.ndarray:
    """A rows x cols patch of the triangular (hexagonal, alpha-) lattice [m]."""
    return np.array([((c + 0.5 * (r % 2)) * d, r * d * math.sqrt(3) / 2) for r in range(rows) for c in range(cols)])


def graph(adj: np.ndarray) -> tuple[Edges, list[list[int]]]:
    """The batch engine's edges (sorted by (i, j)) and each row's neighbour list."""
    ei, ej = np.nonzero(adj)
    return Edges(ei.astype(np.intp), ej.astype(np.intp)), [list(np.nonzero(row)[0]) for row in adj]


def lattice_graph(rows=3, cols=5):
    p = tri_lattice(rows, cols)
    dist = np.linalg.norm(p[:, None] - p[None], axis=2)
    adj = (dist < 1.2 * D_M) & (dist > 0)
    return adj, *graph(adj)


def node_views(nbrs):
    """Per agent: its view [self, neighbours by id] and the star edges a node passes."""
    return [([i] + sorted(nb), Edges.star(len(nb))) for i, nb in enumerate(nbrs)]


# --------------------------------------------------------------------------- params


def test_params_defaults_and_decoding():
    p = LearningParams()
    assert (p.method, p.alpha, p.gamma, p.exploration, p.epsilon, p.temperature) == \
        ("cooperative_sum", 0.5, 0.05, "epsilon", 0.1, 1.0)
    assert (p.reward_cap, p.max_predators, p.maf_max_rounds, p.divergence_k, p.n_actions) == (6, 1, 20, 2.0, 4)
    assert p.alpha_schedule == "constant" and p.divergence_bound == pytest.approx(2 * 6 / 0.95)
    assert p.reset_each_episode is False and p.uses_maf
    assert msgspec.convert({}, LearningParams) == p
    q = msgspec.toml.decode(b'method = "independent"\nalpha = 0.3\nmax_neighbours = 6', type=LearningParams)
    assert q.alpha == 0.3 and not q.uses_maf and q.max_neighbours_for(15) == 6
    assert p.max_neighbours_for(15) == 14


@pytest.mark.parametrize("bad", [
    {"alpha": 0.0}, {"alpha": 1.5}, {"gamma": 1.0}, {"gamma": -0.1}, {"epsilon": 1.1}, {"temperature": 0.0},
    {"max_predators": 0}, {"maf_max_rounds": 0}, {"maf_max_rounds": 1001}, {"divergence_k": 0.5},
    {"divergence_threshold": 1e12}, {"alpha_schedule": "harmonic"},
    {"n_actions": 5}, {"method": "cooperative"}, {"exploration": "softmax"}, {"alpah": 0.1}, {"reward_cap": 1.5},
])
def test_params_reject(bad):
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert(bad, LearningParams)


# --------------------------------------------------------------------------- state, reward, (5.3)


def test_state_index_and_reward():
    assert ql.n_states(1, 14) == 30  # 2n states for n = 15, one predator (5.2)
    s = ql.state_index(np.array([0, 1, 3, 1, -1]), np.array([0, 6, 2, 20, 3]), 1, 14)
    assert s.tolist() == [0, 21, 17, 29, 3]  # n_p clipped to 1, |N| to 14; s = 15 n_p + |N|
    grid = ql.state_index(np.repeat([0, 1], 15), np.tile(np.arange(15), 2), 1, 14)
    assert sorted(grid.tolist()) == list(range(30))
    assert ql.reward(np.array([0, 3, 6, 9])).tolist() == [0.0, 3.0, 6.0, 6.0]
    assert ql.reward(np.array([5]), cap=4).tolist() == [4.0]


def test_q_update_two_agents_by_hand():
    Q = ql.zeros(2, 4, 2)
    Q[0, 0, 1], Q[0, 2] = 1.0, [2.0, -1.0]
    Q[1, 1, 0], Q[1, 3] = 4.0, [0.5, 0.5]
    before = Q.copy()
    s, a, r, s_next = np.array([0, 1]), np.array([1, 0]), np.array([3.0, 2.0]), np.array([2, 3])
    new, dq = ql.q_update(Q, s, a, r, s_next, ALPHA, GAMMA)
    # agent 0: 1 + 0.5 (3 + 0.05 * 2 - 1) = 2.05; agent 1: 4 + 0.5 (2 + 0.05 * 0.5 - 4) = 3.0125
    assert new[0, 0, 1] == pytest.approx(2.05, abs=1e-15) and new[1, 1, 0] == pytest.approx(3.0125, abs=1e-15)
    assert dq == pytest.approx([1.05, 0.9875], abs=1e-15)
    assert np.array_equal(Q, before)  # the input is not changed
    changed = new != before
    assert changed.sum() == 2 and changed[0, 0, 1] and changed[1, 1, 0]
    masked, dq_m = ql.q_update(Q, s, a, r, s_next, ALPHA, GAMMA, mask=np.array([True, False]))
    assert np.array_equal(masked[1], before[1]) and dq_m[1] == 0.0 and masked[0, 0, 1] == new[0, 0, 1]
    # s' = s: the max is over the table before the update: Q(0, .) = [1, 3], a = 0, r = 1
    one = ql.zeros(1, 1, 2)
    one[0, 0] = [1.0, 3.0]
    out, _ = ql.q_update(one, np.array([0]), np.array([0]), np.array([1.0]), np.array([0]), ALPHA, GAMMA)
    assert out[0, 0].tolist() == pytest.approx([1.0 + 0.5 * (1.0 + 0.05 * 3.0 - 1.0), 3.0])


# --------------------------------------------------------------------------- cooperation


def chain3():
    """Chain 0 - 1 - 2 with Q_i(s_i, a_i) = 1, 2, 4 and Q_i(s_i, .) = [0, 1], [2, 0], [0, 4]."""
    adj = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], bool)
    edges, _ = graph(adj)
    Q = ql.zeros(3, 2, 2)
    s, a = np.array([0, 1, 0]), np.array([1, 0, 1])
    Q[0, 0], Q[1, 1], Q[2, 0] = [0.0, 1.0], [2.0, 0.0], [0.0, 4.0]
    return Q, s, a, edges


def test_cooperative_updates_by_hand():
    Q, s, a, edges = chain3()
    before = Q.copy()
    q_sa = ql.q_of_action(Q, s, a)
    assert q_sa.tolist() == [1.0, 2.0, 4.0]
    lit, dq = ql.coop_literal(Q, s, a, q_sa, edges, 3)
    assert ql.q_of_action(lit, s, a).tolist() == [3.0, 7.0, 6.0] and dq.tolist() == [2.0, 5.0, 2.0]
    avg, _ = ql.coop_average(Q, s, a, q_sa, edges, 3)
    assert ql.q_of_action(avg, s, a) == pytest.approx([1.5, 7 / 3, 3.0])
    part, dq_p = ql.coop_literal(Q, s, a, q_sa, edges, 3, mask=np.array([False, True, False]))
    assert ql.q_of_action(part, s, a).tolist() == [1.0, 7.0, 4.0] and dq_p.tolist() == [0.0, 5.0, 0.0]
    table = ql.coop_sum_table(ql.q_of_state(Q, s), edges, 3)
    assert table.tolist() == [[2.0, 1.0], [2.0, 5.0], [2.0, 4.0]]
    assert np.array_equal(Q, before) and (lit != before).sum() == 3


def test_cooperative_node_view_equals_batch_bit_for_bit():
    rng = np.random.default_rng(7)
    for _ in range(20):
        n = int(rng.integers(1, 9))
        adj = (rng.random((n, n)) < 0.5) & ~np.eye(n, dtype=bool)  # directed: radio loss
        edges, nbrs = graph(adj)
        Q = rng.normal(0.0, 3.0, (n, 4, 3))
        s, a = rng.integers(0, 4, n), rng.integers(0, 3, n)
        q_sa, q_row = ql.q_of_action(Q, s, a), ql.q_of_state(Q, s)
        batch = [f(Q, s, a, q_sa, edges, n)[0] for f in (ql.coop_literal, ql.coop_average)]
        table = ql.coop_sum_table(q_row, edges, n)
        for i, (view, star) in enumerate(node_views(nbrs)):
            for f, b in zip((ql.coop_literal, ql.coop_average), batch):
                assert np.array_equal(f(Q[[i]], s[[i]], a[[i]], q_sa[view], star, 1)[0][0], b[i])
            assert np.array_equal(ql.coop_sum_table(q_row[view], star, 1)[0], table[i])


def test_learning_rates_by_hand():
    visits = np.zeros((3, 2, 2), dtype=np.int64)
    visits[0, 1, 0] = 3
    s, a, mask = np.array([1, 1, 0]), np.array([0, 1, 1]), np.array([True, True, False])
    rate, after = ql.learning_rates(visits, s, a, 0.5, "visits", mask)
    assert rate.tolist() == [0.5 / 4, 0.5 / 1, 0.5 / 1] and after[0, 1, 0] == 4 and after[1, 1, 1] == 1
    assert after[2].sum() == 0 and visits[0, 1, 0] == 3           # masked out row not counted; input kept
    const, after_c = ql.learning_rates(visits, s, a, 0.5, "constant", mask)
    assert const.tolist() == [0.5] * 3 and np.array_equal(after_c, after)  # visits are counted either way
    with pytest.raises(ValueError):
        ql.learning_rates(visits, s, a, 0.5, "harmonic")
    Q = ql.zeros(3, 2, 2)
    out, dq = ql.q_update(Q, s, a, np.array([4.0, 4.0, 4.0]), s, rate, GAMMA, mask)
    assert out[0, 1, 0] == 0.5 and out[1, 1, 1] == 2.0 and dq.tolist() == [0.5, 2.0, 0.0]


def test_decaying_rate_converges_where_a_constant_one_plateaus():
    """One state, one action, rewards uniform on {0..6} (the reward's range): with alpha / visits
    (5.3) is a running average, Q -> E r / (1 - gamma) and |Delta Q| -> 0; with a constant alpha
    |Delta Q| stays near alpha E|TD error| (the plateau CLAIMS C5.2 measures)."""
    r = np.random.default_rng(5).integers(0, 7, 20000).astype(float)
    out = {}
    for schedule in ("constant", "visits"):
        Q, visits, dqs = ql.zeros(1, 1, 1), np.zeros((1, 1, 1), dtype=np.int64), []
        zero = np.zeros(1, dtype=np.int64)
        for rk in r:
            rate, visits = ql.learning_rates(visits, zero, zero, ALPHA, schedule)
            Q, dq = ql.q_update(Q, zero, zero, np.array([rk]), zero, rate, GAMMA)
            dqs.append(dq[0])
        out[schedule] = (float(Q[0, 0, 0]), float(np.mean(dqs[:100])), float(np.mean(dqs[-1000:])))
    q_star = 3.0 / (1 - GAMMA)
    q_v, first_v, last_v = out["visits"]
    assert abs(q_v - q_star) < 0.05 and last_v < 1e-3 * first_v
    _, first_c, last_c = out["constant"]
    assert last_c > 0.5 * first_c and last_c > 0.5                # a plateau, no convergence


def test_divergence_bound_flags_the_literal_write_back_early_and_never_a_sane_table():
    """At the bound k r_max / (1 - gamma) (k = 1 here, the tightest) the literal (5.4) is flagged
    in the first rounds, (5.3)-bounded methods never, over 400 rounds; the old 1e12 threshold
    let it grow to ~1e12 first (rounds 20-32, the test above)."""
    adj, edges, _ = lattice_graph()
    bound = LearningParams(divergence_k=1.0).divergence_bound
    assert bound == pytest.approx(6 / (1 - GAMMA))
    peaks, _, _ = run_rounds("literal", 40, adj, edges, epsilon=0.3, threshold=bound)
    flagged = peaks[:, 1].astype(bool).tolist()
    first = flagged.index(True)
    assert first <= 3 and all(flagged[first:])                    # |Q| never comes back under the bound
    assert peaks[first, 0] > bound >= peaks[first - 1, 0] if first else True
    for update in ("none", "average", "sum"):
        peaks, _, _ = run_rounds(update, 400, adj, edges, epsilon=0.3, threshold=bound)
        assert not peaks[:, 1].any()


def run_rounds(update: str, rounds: int, adj, edges, epsilon: float, seed=0, threshold: float = 1e12):
    """Each agent in the state [1, |N_i|]; per round (5.3), the cooperative step, then an
    epsilon-greedy action on the method's table. Returns per round (max |Q|, diverged), the
    last Q and the last selection table."""
    n = adj.shape[0]
    Q, rng = ql.zeros(n, ql.n_states(1, n - 1), 4), np.random.default_rng(seed)
    s, r = ql.state_index(np.ones(n, int), adj.sum(1), 1, n - 1), ql.reward(adj.sum(1))
    a, peaks, table = np.zeros(n, int), [], None
    for _ in range(rounds):
        Q, _ = ql.q_update(Q, s, a, r, s, ALPHA, GAMMA)
        if update in ("literal", "average"):
            step = ql.coop_literal if update == "literal" else ql.coop_average
            Q, _ = step(Q, s, a, ql.q_of_action(Q, s, a), edges, n)
        table = ql.coop_sum_table(ql.q_of_state(Q, s), edges, n) if update == "sum" else ql.q_of_state(Q, s)
        a = ql.select_actions(table, "epsilon", epsilon, 1.0, rng.random((n, ql.N_DRAWS)))
        peaks.append(ql.divergence(Q, threshold))
    return np.array(peaks), Q, table


def test_literal_update_grows_like_the_spectral_radius_and_is_flagged():
    adj, edges, _ = lattice_graph()  # 15 agents, 3 rows of 5, d = 16 m, r = 19.2 m
    growth = (1 - ALPHA * (1 - GAMMA)) * (1 + np.linalg.eigvalsh(adj.astype(float)).max())
    assert growth == pytest.approx(2.85, abs=0.01)  # CLAIMS C5.2 "Checked here"
    # greedy: each agent keeps the action it first took, so Q(s_i, a_i) <- (I + A)(c Q + alpha r)
    peaks, _, _ = run_rounds("literal", 40, adj, edges, epsilon=0.0)
    assert peaks[-1, 0] / peaks[-2, 0] == pytest.approx(growth, rel=1e-6)
    flagged = peaks[:, 1].astype(bool).tolist()
    assert not flagged[0] and flagged[-1] and flagged.index(True) in range(20, 32)
    peaks_eps, _, _ = run_rounds("literal", 40, adj, edges, epsilon=0.3)  # exploring: still geometric
    assert peaks_eps[-1, 1] and peaks_eps[-1, 0] / peaks_eps[-11, 0] > 1.5 ** 10


def test_average_and_sum_table_stay_bounded():
    adj, edges, _ = lattice_graph()
    bound = 6.0 / (1 - GAMMA)  # max r / (1 - gamma)
    for update in ("average", "sum"):
        peaks, Q, table = run_rounds(update, 400, adj, edges, epsilon=0.3)
        assert peaks[:, 0].max() <= bound + 1e-9 and not ql.divergence(Q, 1e12)[1]
    assert np.abs(table).max() <= (1 + adj.sum(1).max()) * bound + 1e-9


# --------------------------------------------------------------------------- action selection


def draws(*rows):
    return np.array(rows, dtype=float)


def test_greedy_breaks_ties_uniformly_by_the_draw():
    t = np.array([[1.0, 3.0, 3.0, 0.0]] * 4)
    got = ql.select_actions(t, "greedy", 0.0, 1.0, draws(*[[0.0, 0.0, u] for u in (0.0, 0.49, 0.5, 0.99)]))
    assert got.tolist() == [1, 1, 2, 2]
    u = (np.arange(1000) + 0.5) / 1000
    many = ql.select_actions(np.tile([5.0, 1.0, 5.0, 5.0], (1000, 1)), "greedy", 0, 1,
                             np.column_stack([u, u, u]))
    assert np.bincount(many, minlength=4).tolist() == [333, 0, 334, 333]  # floor(3u) on a 1000-grid


def test_epsilon_greedy_explores_on_draw_zero():
    t = np.array([[0.0, 0.0, 0.0, 9.0]] * 3)
    d = draws([0.05, 0.7, 0.0], [0.5, 0.7, 0.0], [0.09, 0.1, 0.0])
    assert ql.select_actions(t, "epsilon", 0.1, 1.0, d).tolist() == [2, 3, 0]  # floor(0.7*4) = 2
    assert ql.select_actions(t, "epsilon", 0.0, 1.0, d).tolist() == [3, 3, 3]
    assert ql.select_actions(t, "epsilon", 1.0, 1.0, d).tolist() == [2, 2, 0]


def test_boltzmann_by_hand_and_numerically_stable():
    t = np.array([[0.0, math.log(3.0)]] * 2)  # P = [1/4, 3/4]
    d = draws([0.9, 0.2, 0.9], [0.0, 0.3, 0.0])
    with np.errstate(all="raise"):
        assert ql.select_actions(t, "boltzmann", 0.0, 1.0, d).tolist() == [0, 1]
        assert ql.select_actions(t + 1000.0, "boltzmann", 0.0, 1.0, d).tolist() == [0, 1]
        assert ql.select_actions(t * 1e6, "boltzmann", 0.0, 1e-300, d).tolist() == [1, 1]
    T = 0.7
    q = np.array([0.0, 1.0, 2.0, 3.0])
    u = np.random.default_rng(3).random((40000, 3))
    freq = np.bincount(ql.select_actions(np.tile(q, (40000, 1)), "boltzmann", 0, T, u), minlength=4) / 40000
    assert freq == pytest.approx(np.exp(q / T) / np.exp(q / T).sum(), abs=0.01)


def test_selection_survives_a_diverged_table():
    t = np.array([[np.nan, 1.0, np.inf, np.inf], [np.nan] * 4, [-np.inf] * 4])
    d = draws([0.0, 0.1, 0.9], [0.0, 0.1, 0.9], [0.0, 0.1, 0.9])
    assert ql.select_actions(t, "greedy", 0, 1, d).tolist() == [3, 3, 3]
    assert ql.select_actions(t, "boltzmann", 0, 1, d).tolist() == [2, 0, 0]
    with pytest.raises(ValueError):
        ql.select_actions(t, "greedy", 0, 1, d[:, :2])
    with pytest.raises(ValueError):
        ql.select_actions(t, "greedy", 0, 1, np.ones((3, 3)))


def test_divergence():
    Q = ql.zeros(2, 3, 4)
    assert ql.divergence(Q, 10.0) == (0.0, False)
    Q[1, 2, 3] = -7.0
    assert ql.divergence(Q, 10.0) == (7.0, False) and ql.divergence(Q, 5.0) == (7.0, True)
    for bad in (np.nan, np.inf, -np.inf):
        Q[0, 0, 0] = bad
        assert ql.divergence(Q, 10.0) == (math.inf, True)
    assert ql.divergence(np.zeros((0, 3, 4)), 1.0) == (0.0, False)


# --------------------------------------------------------------------------- safe places


def test_safe_places_2d_geometry():
    c, v = np.array([3.0, -2.0]), np.array([2.0, 2.0])  # a velocity: only its direction counts
    P = safe_places(c, v, 10.0)
    rel = P - c
    h = v / np.linalg.norm(v)
    assert P.shape == (4, 2) and np.linalg.norm(rel, axis=1) == pytest.approx([10.0] * 4)
    ang = np.degrees(np.arctan2(h[0] * rel[:, 1] - h[1] * rel[:, 0], rel @ h))
    assert ang == pytest.approx([-90.0, -30.0, 30.0, 90.0])
    assert np.all(rel @ h >= -1e-9)  # none behind the network, towards the predator
    mirror = 2 * np.outer(rel @ h, h) - rel  # reflection across the predator's trajectory
    assert mirror[::-1] == pytest.approx(rel)
    rows = safe_places(np.zeros((5, 2)) + c, np.tile(v, (5, 1)), 10.0)
    assert rows.shape == (5, 4, 2) and np.array_equal(rows[3], P)


def test_safe_places_3d():
    c = np.array([1.0, 2.0, 5.0])
    P2 = safe_places(c[:2], np.array([0.0, -1.0]), 7.0)
    P3 = safe_places(c, np.array([0.0, -1.0, 0.0]), 7.0)
    assert P3[:, :2] == pytest.approx(P2) and P3[:, 2] == pytest.approx([5.0] * 4)
    v = np.array([1.0, 1.0, -1.0])  # diving predator
    h = v / np.linalg.norm(v)
    rel = safe_places(c, v, 7.0) - c
    assert np.linalg.norm(rel, axis=1) == pytest.approx([7.0] * 4)
    assert np.degrees(np.arccos(rel @ h / 7.0)) == pytest.approx([90.0, 30.0, 30.0, 90.0])
    lat = rel[3] / 7.0  # theta = +90: the lateral direction, horizontal and orthogonal to h
    assert lat @ h == pytest.approx(0.0, abs=1e-12) and lat[2] == pytest.approx(0.0, abs=1e-12)
    vert = safe_places(c, np.array([0.0, 0.0, -3.0]), 7.0) - c
    assert np.linalg.norm(vert, axis=1) == pytest.approx([7.0] * 4)


@pytest.mark.parametrize("center, heading, dist", [
    ([0.0, 0.0], [0.0, 0.0], 1.0), ([0.0, 0.0], [np.nan, 1.0], 1.0), ([0.0, 0.0], [1.0, 0.0], 0.0),
    ([0.0] * 4, [1.0, 0.0, 0.0, 0.0], 1.0), ([0.0, 0.0], [1.0, 0.0, 0.0], 1.0),
])
def test_safe_places_reject(center, heading, dist):
    with pytest.raises(ValueError):
        safe_places(np.array(center), np.array(heading), dist)


# --------------------------------------------------------------------------- topology T


def test_topology_by_hand():
    prev = [{1, 2}, {0, 2}, {0, 1}, set(), {1, 2, 3}, {1, 2}]
    cur = [{1, 2}, {0, 3}, {0, 1, 3}, [1, 2], np.array([1, 4, 5]), {3}]
    T, T_i = topology_step(prev, cur)
    # same; one replaced; size 2 -> 3; size 0 -> 2; two replaced; size 2 -> 1 (only the size counts)
    assert T_i.tolist() == [0, 1, 1, 2, 2, 1] and T == 7
    _, _, nbrs = lattice_graph()
    T0, T0_i = topology_step(nbrs, [list(x) for x in nbrs])  # a frozen lattice: T = 0
    assert T0 == 0 and T0_i.shape == (15,) and not T0_i.any()
    with pytest.raises(ValueError):
        topology_step([{1}], [{1}, {0}])


def test_speed_cap_cuts_only_the_rows_that_would_exceed_it():
    from agent.learning.predator import speed_cap

    p = np.array([[10.0, 0.0], [0.0, 0.0], [20.0, 0.0]])
    u = np.array([[100.0, 0.0], [0.0, 3000.0], [0.0, 0.0]])
    out = speed_cap(u, p, 25.0, 0.01)
    assert out[0].tolist() == [100.0, 0.0]                      # 11 m/s after the step: untouched
    assert np.allclose(out[1], [0.0, 2500.0])                   # 30 -> 25 m/s
    assert out[2].tolist() == [0.0, 0.0]
    v = p + out * 0.01
    assert np.linalg.norm(v, axis=1).max() <= 25.0 + 1e-12
    assert speed_cap(u[:1], p[:1], 25.0, 0.01) is u[:1] or np.array_equal(speed_cap(u[:1], p[:1], 25.0, 0.01), u[:1])


def test_the_learn_summary_says_over_how_many_episodes_it_averages():
    from world.runs.learn import EpisodeRow, summary, summary_line

    def row(e: int, agreement: float) -> EpisodeRow:
        return EpisodeRow(episode=e, agreement=agreement, connectivity_final=0.5, connectivity_min=0.5,
                          largest_group_final=1.0, topology_T=0, reward_final=1.0, dq_mean=0.1, q_abs_max=1.0,
                          diverged=False, maf_rounds=0, episode_s=1.0)

    five = summary([row(e, 0.2 * e) for e in range(1, 6)])
    assert five["last_episodes"] == 5 and five["agreement_last10"] == pytest.approx(0.6)
    assert summary_line(five, "cooperative_sum") == (
        "swarm learn: 5 episodes, method cooperative_sum: agreement (last 5) 0.60, final connectivity (last 5) "
        "0.50, first full agreement at episode 5, Q diverged: no")
    twelve = summary([row(e, 1.0 if e > 2 else 0.0) for e in range(1, 13)])
    assert twelve["last_episodes"] == 10 and twelve["agreement_last10"] == 1.0
    assert "agreement (last 10) 1.00" in summary_line(twelve, "independent")
    assert "agreement (1 episode)" in summary_line(summary([row(1, 1.0)]), "independent")
