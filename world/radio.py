"""Who hears whom: link sets from the communication range (lockstep).

Loss and delay are hooks for the noise issue; with the defaults every link within
range delivers in the same tick.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from agent.control.flocking import Edges

__all__ = ["link_edges", "neighbour_lists"]


def link_edges(q: np.ndarray, range_m: float) -> Edges:
    """Directed edges (i, j), i != j, ||q_i - q_j|| <= range, sorted by (i, j)."""
    pairs = cKDTree(q).query_pairs(range_m, output_type="ndarray")
    if pairs.size == 0:
        empty = np.zeros(0, dtype=np.intp)
        return Edges(empty, empty.copy())
    i = np.concatenate([pairs[:, 0], pairs[:, 1]]).astype(np.intp)
    j = np.concatenate([pairs[:, 1], pairs[:, 0]]).astype(np.intp)
    order = np.lexsort((j, i))
    return Edges(i[order], j[order])


def neighbour_lists(edges: Edges, n: int) -> list[list[int]]:
    """Per-agent sorted neighbour ids from an edge list."""
    bounds = np.searchsorted(edges.i, np.arange(n + 1))
    return [edges.j[bounds[k] : bounds[k + 1]].tolist() for k in range(n)]
