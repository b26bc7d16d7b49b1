"""Who hears whom: link sets from the communication range, loss and partitions.

A directed link ``(i, j)`` (agent ``i`` hears agent ``j``'s messages of this tick) exists when
the TRUE distance is within ``radio.range_m``. On top of that (``RadioModel``):

* **loss**: each directed message is lost independently with probability
  ``p(d) = loss * (d / range) ** loss_exponent`` (exponent 0: constant ``loss``), ``d`` the
  true distance; receiver ``i`` losing ``j``'s state does not mean ``j`` loses ``i``'s;
* **partitions** (``[[radio.partitions]]``): while ``start_s <= t < end_s`` no message crosses
  between a set of agents and the rest: the set is ``ids``, or the agents on the positive
  side of a line (``point_m``, ``normal_m``: ``normal . (q - point) > 0``, true positions).

Lockstep (both engines): the world applies loss and partitions by removing directed edges
from the tick's link set (``Sensors.observe``); the loss draws are a pure function of
(seed, tick), so both engines get the same link set. Realtime: the node applies the same
settings to inbound neighbour messages (``MessageLoss``), against its own positions, so they
work on a real network too. Delay (``radio.delay_ticks``, ``radio.delay_jitter_ticks``, lockstep
only) is applied by the receiving agents to neighbour states (agent/core/delay.py).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from agent.control.flocking import Edges
from agent.core.radio import LOSS_TAG, MessageLoss, RadioModel, Split, build_radio_model

__all__ = ["link_edges", "neighbour_lists", "RadioModel", "MessageLoss", "radio_model", "LOSS_TAG", "Split"]
# RadioModel, Split, MessageLoss and LOSS_TAG live in agent/core/radio.py (a node needs them
# without world/); they are re-exported here for the world's callers.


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


def radio_model(sc) -> RadioModel:
    """The RadioModel of a scenario's ``[radio]`` table."""
    return build_radio_model(sc.radio_range_m, sc.radio, sc.seed)
