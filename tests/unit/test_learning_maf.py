"""Majority action following (Algorithm 4): ties, small graphs, the bound, and one round over
the batch edge list equal to each agent's node view (the two-engine equivalence in miniature)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.core.graph import Edges
from agent.learning.maf import maf_reference, maf_round


def graph(adj: np.ndarray) -> tuple[Edges, list[list[int]]]:
    """The batch engine's edges (sorted by (i, j)) and each row's neighbour list."""
    ei, ej = np.nonzero(adj)
    return Edges(ei.astype(np.intp), ej.astype(np.intp)), [list(np.nonzero(row)[0]) for row in adj]


def node_views(nbrs):
    """Per agent: its view [self, neighbours by id] and the star edges a node passes."""
    return [([i] + sorted(nb), Edges.star(len(nb))) for i, nb in enumerate(nbrs)]


@pytest.mark.parametrize("own, nbrs, expect", [
    (0, [1, 2], 0),        # three-way 1-1-1 tie: keep own
    (0, [1, 1, 2, 2], 0),  # 2-2 tie between two other actions: keep own (our reading)
    (0, [1, 1, 0], 0),     # inclusive 2-2 tie with own: keep own
    (0, [1, 1], 1),        # unique majority: follow it
    (2, [], 2),            # no neighbour
    (3, [1, 1, 1, 3], 1),  # 3 against 2
])
def test_maf_ties(own, nbrs, expect):
    new, changed = maf_round(np.array([own] + nbrs), Edges.star(len(nbrs)), 1, 4)
    assert new.tolist() == [expect] and changed.tolist() == [expect != own]


def neighbour_lists(n, pairs):
    nb = [[] for _ in range(n)]
    for i, j in pairs:
        nb[i].append(j)
        nb[j].append(i)
    return [sorted(x) for x in nb]


def test_maf_chain_freezes_into_blocks():
    nb = neighbour_lists(5, [(0, 1), (1, 2), (2, 3), (3, 4)])
    final, used = maf_reference(np.array([1, 0, 1, 0, 0]), nb, 2, 20)
    assert final.tolist() == [1, 1, 0, 0, 0] and used == 1


def test_maf_star_leaves_never_follow():
    nb = neighbour_lists(5, [(0, k) for k in range(1, 5)])  # a leaf only ever sees a 1-1 tie
    final, used = maf_reference(np.array([0, 1, 1, 1, 2]), nb, 3, 20)
    assert final.tolist() == [1, 1, 1, 1, 2] and used == 1


def test_maf_two_clusters_agree_inside_each():
    pairs = [(i, j) for c in (0, 4) for i in range(c, c + 4) for j in range(i + 1, c + 4)] + [(3, 4)]
    final, used = maf_reference(np.array([0, 0, 0, 1, 2, 2, 2, 3]), neighbour_lists(8, pairs), 4, 20)
    assert final.tolist() == [0, 0, 0, 0, 2, 2, 2, 2] and used == 1


def test_maf_bound_reached_on_an_oscillation():
    nb = neighbour_lists(4, [(0, 1), (1, 2), (2, 3), (3, 0)])
    edges, _ = graph(np.array([[j in x for j in range(4)] for x in nb]))
    once, changed = maf_round(np.array([0, 1, 0, 1]), edges, 4, 2)  # each sees 2 of the other
    assert once.tolist() == [1, 0, 1, 0] and changed.all()
    final, used = maf_reference(np.array([0, 1, 0, 1]), nb, 2, 7)
    assert used == 7 and final.tolist() == [1, 0, 1, 0]  # period 2, odd number of rounds
    agreed, used0 = maf_reference(np.array([2, 2, 2, 2]), nb, 3, 7)
    assert used0 == 0 and agreed.tolist() == [2] * 4


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 10).flatmap(lambda n: st.tuples(
    st.lists(st.lists(st.booleans(), min_size=n, max_size=n), min_size=n, max_size=n),
    st.integers(1, 4).flatmap(lambda A: st.tuples(st.just(A), st.lists(st.integers(0, A - 1), min_size=n,
                                                                          max_size=n))))))
def test_maf_batch_equals_node_views_and_reference(data):
    adj_l, (n_actions, acts) = data
    n = len(acts)
    adj = np.array(adj_l, bool) & ~np.eye(n, dtype=bool)  # directed links (lossy radio)
    edges, nbrs = graph(adj)
    acts = np.array(acts)
    new, changed = maf_round(acts, edges, n, n_actions)
    for i, (view, star) in enumerate(node_views(nbrs)):
        one, ch = maf_round(acts[view], star, 1, n_actions)
        assert one[0] == new[i] and ch[0] == changed[i]
    cur, used = acts, 0
    for _ in range(6):
        nxt, ch = maf_round(cur, edges, n, n_actions)
        if not ch.any():
            break
        cur, used = nxt, used + 1
    ref, ref_used = maf_reference(acts, nbrs, n_actions, 6)
    assert ref.tolist() == cur.tolist() and ref_used == used
