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
from agent.control import kernel
from agent.control.kernel import lower_bound
from agent.core.graph import Edges
from agent.core.radio import LOSS_TAG, MessageLoss, RadioModel, Split, build_radio_model

__all__ = ["link_edges", "warm_link_edges", "neighbour_lists", "RadioModel", "MessageLoss", "radio_model", "LOSS_TAG",
           "Split"]
# RadioModel, Split, MessageLoss and LOSS_TAG live in agent/core/radio.py (a node needs them
# without world/); they are re-exported here for the world's callers.


def link_edges(q: np.ndarray, range_m: float) -> Edges:
    """Directed edges (i, j), i != j, ||q_i - q_j||^2 <= range^2, sorted by (i, j).

    A cell list of side ``range_m`` in a compiled kernel (``_cell_edges``): the 3^dim cells
    around each agent, neighbours of a row emitted in id order, so no sort of the whole edge
    list (the cKDTree + lexsort this replaced cost ~2/3 of a batch tick at N = 120)."""
    q = kernel.f64(q)
    if len(q) < 2 or not range_m > 0.0:
        empty = np.zeros(0, dtype=np.intp)
        return Edges(empty, empty.copy())
    i, j = _cell_edges_kernel()(q, float(range_m))
    return Edges(i, j)


_CELLS_MAX = 1 << 20
"""Cell coordinates are clipped here (per axis): far-out or non-finite agents share the last
cell, which keeps the result exact (two agents within range stay in adjacent cells) and the
cell keys inside int64."""


def _cell_edges(q, r):
    """The directed edges within ``r`` by a cell list, rows in order, each row's neighbours by id."""
    n, dim = q.shape
    r2 = r * r
    lo = np.empty(dim)
    for k in range(dim):
        lo[k] = q[0, k]
        for a in range(n):
            if q[a, k] < lo[k]:
                lo[k] = q[a, k]
    # integer cell coordinates from 1, so that every agent's 3^dim cells lie inside [0, span)
    cell = np.empty((n, dim), np.int64)
    span = np.full(dim, 3, np.int64)
    for a in range(n):
        for k in range(dim):
            c = (q[a, k] - lo[k]) / r
            c = float(_CELLS_MAX) if not c < _CELLS_MAX else (np.floor(c) if c >= 0.0 else 0.0)
            cell[a, k] = np.int64(c) + 1
            span[k] = max(span[k], cell[a, k] + 2)
    key = np.zeros(n, np.int64)
    for a in range(n):
        for k in range(dim):
            key[a] = key[a] * span[k] + cell[a, k]
    n_off = 3 ** dim
    delta = np.zeros(n_off, np.int64)  # key offsets of the 3^dim cells around a cell
    for off in range(n_off):
        rest = off
        for k in range(dim):
            delta[off] = delta[off] * span[k] + (rest % 3) - 1
            rest //= 3
    n_cells = np.int64(1)
    for k in range(dim):
        n_cells *= span[k]
    dense = n_cells <= 8 * n + 4096
    if dense:  # counting sort: first[c] .. first[c + 1] are cell c's agents, in id order
        first = np.zeros(n_cells + 1, np.int64)
        for a in range(n):
            first[key[a] + 1] += 1
        for c in range(n_cells):
            first[c + 1] += first[c]
        order = np.empty(n, np.int64)
        put = first[:-1].copy()
        for a in range(n):
            order[put[key[a]]] = a
            put[key[a]] += 1
        sorted_key = key[:0]
    else:  # sparse cells: agents sorted by cell key, a cell found by bisection
        first = key[:0]
        order = np.argsort(key, kind="mergesort")
        sorted_key = key[order]
    qs = np.empty((n, dim))  # positions in cell order: a cell's candidates are contiguous in memory
    for t in range(n):
        for k in range(dim):
            qs[t, k] = q[order[t], k]
    # Each pair once: an agent's own cell (partners of larger id) and the half of its neighbour
    # cells that come after it (key offset > 0; the other half find it).
    cap = 8 * n + 16
    pa = np.empty(cap, np.intp)
    pb = np.empty(cap, np.intp)
    deg = np.zeros(n + 1, np.int64)
    n_pairs = 0
    for a in range(n):
        for off in range(n_off):
            if delta[off] < 0:
                continue
            nk = key[a] + delta[off]
            if dense:
                start, stop = first[nk], first[nk + 1]
            else:
                start, stop = lower_bound(sorted_key, 0, n, nk), lower_bound(sorted_key, 0, n, nk + 1)
            for t in range(start, stop):
                b = order[t]
                if delta[off] == 0 and b <= a:
                    continue
                d2 = 0.0
                for k in range(dim):
                    z = qs[t, k] - q[a, k]
                    d2 += z * z
                if d2 <= r2:
                    if n_pairs == cap:
                        cap *= 2
                        grown_a, grown_b = np.empty(cap, np.intp), np.empty(cap, np.intp)
                        grown_a[:n_pairs], grown_b[:n_pairs] = pa[:n_pairs], pb[:n_pairs]
                        pa, pb = grown_a, grown_b
                    pa[n_pairs], pb[n_pairs] = a, b
                    n_pairs += 1
                    deg[a + 1] += 1
                    deg[b + 1] += 1
    for a in range(n):
        deg[a + 1] += deg[a]
    ej = np.empty(deg[n], np.intp)
    ei = np.empty(deg[n], np.intp)
    put = deg[:n].copy()
    for e in range(n_pairs):
        a, b = pa[e], pb[e]
        ej[put[a]] = b
        put[a] += 1
        ej[put[b]] = a
        put[b] += 1
    for a in range(n):  # each row's neighbours by id (insertion sort: rows are short)
        lo, hi = deg[a], deg[a + 1]
        ei[lo:hi] = a
        for x in range(lo + 1, hi):
            v = ej[x]
            y = x
            while y > lo and ej[y - 1] > v:
                ej[y] = ej[y - 1]
                y -= 1
            ej[y] = v
    return ei, ej


_compiled_cell_edges = None


def warm_link_edges() -> None:
    """Compile the neighbour search (or load it from numba's cache) now rather than at the first tick."""
    link_edges(np.array([[0.0, 0.0], [1.0, 0.0]]), 2.0)


def _cell_edges_kernel():
    """``_cell_edges`` compiled (numba, cache=True), built on first use."""
    global _compiled_cell_edges
    if _compiled_cell_edges is None:
        import numba

        jit = numba.njit(cache=True, fastmath=False, nogil=True)
        globals()["lower_bound"] = jit(lower_bound)
        _compiled_cell_edges = jit(_cell_edges)
    return _compiled_cell_edges


def neighbour_lists(edges: Edges, n: int) -> list[list[int]]:
    """Per-agent sorted neighbour ids from an edge list."""
    bounds = np.searchsorted(edges.i, np.arange(n + 1))
    return [edges.j[bounds[k] : bounds[k + 1]].tolist() for k in range(n)]


def radio_model(sc) -> RadioModel:
    """The RadioModel of a scenario's ``[radio]`` table."""
    return build_radio_model(sc.radio_range_m, sc.radio, sc.seed)
