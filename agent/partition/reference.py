"""Central references for SGGP splitting and merging, and the random-selection (RS) baseline.

``sggp_order`` states the SGGP selection rule of ``sggp.py`` without messages: per connected
component, the seed is the agent with the smallest key ``(0 if border else 1, distance, id)``
(border: <= 4 neighbours); generations are hop distances from the seed; an agent's priority
father is its smallest-id neighbour one generation up; agents are ordered by generation, then
by the lexicographic order of their id path (seed, priority fathers..., agent); the first
theta_s of that order join (all of them if the component is smaller). Written independently of
the state machine (global sort instead of per-subtree counting) so a test can compare the two.

The corrected variants (``method``; docs/claims.md C3.3):

* ``sggp_wait`` (straggler-aware): a component with fewer than theta_s agents (a straggler, cut
  off from the flock when the target appears) selects nobody: its agents wait (keep their group)
  and join the group of their nearest new neighbour once they connect (``runtime.py``). As
  written, every such component elects its own seed and joins whole, so 60 + stragglers join.
* ``sggp_connected``: ``sggp_wait``'s straggler rule, and the growth keeps the remainder
  connected: starting from the seed, the next agent is the first in SGGP order that is
  adjacent to the selection and whose removal does not split the remaining agents (it is not an
  articulation point of the remainder's graph: the number of the remainder's connected pieces
  never grows); growth stops at theta_s or when no agent qualifies (then the group is short).
  The seed itself is the election's (as written) and may be a cut vertex: the rule holds for
  every agent the growth adds.
  ``connected_growth`` is that rule; the state machine's seed applies it to the component's
  graph gathered by the counting convergecast.

Merging (C3.4): when a target disappears, its group's members are split among the R remaining
groups in parts whose sizes differ by at most one. Rule:

1. capacities: every remaining group takes ``m // R`` members; the ``m % R`` extra places go to
   the groups closest to the vanishing group (smallest sum of members' distances to the group's
   target, ties by group id);
2. greedy by distance: over all (distance member->group target, member id, group id) in
   ascending order, a member not yet placed joins the group if it has room.

Every member can decide alone once it knows the group's distance table (each member's distance
to each remaining target: one row per member, gathered with one flood inside the group);
``merge_choice`` is that per-member decision, ``merge_reference`` the central one.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ReferenceResult", "target_distances", "components", "growth_ranks", "articulation_points", "connected_growth",
    "PARTITION_METHODS", "sggp_order", "sggp_reference",
    "random_selection", "merge_table", "merge_capacities", "merge_choice", "merge_assignment",
    "merge_reference",
]


@dataclass(frozen=True)
class ReferenceResult:
    selected: frozenset[int]
    seeds: tuple[int, ...]
    """One seed per connected component, in component order (by smallest member id); the
    corrected variants: none for a component smaller than theta_s."""
    gen: dict[int, int]
    """Generation (hops from the component's seed) of every agent."""
    order: dict[int, list[int]]
    """Per seed: the component's agents in joining order."""
    short: bool
    """Some component had fewer than theta_s agents (or, ``sggp_connected``, the growth stopped
    before theta_s)."""


def target_distances(positions: Mapping[int, Sequence[float]], target_pos_m: Sequence[float]) -> dict[int, float]:
    """Euclidean distance of every agent to the target [m] (the same floats for both runs)."""
    target = np.asarray(target_pos_m, dtype=float)
    return {int(i): float(np.linalg.norm(np.asarray(p, dtype=float) - target)) for i, p in positions.items()}


def components(neighbours: Mapping[int, Sequence[int]]) -> list[list[int]]:
    """Connected components, each sorted, ordered by their smallest id."""
    seen: set[int] = set()
    comps = []
    for start in sorted(neighbours):
        if start in seen:
            continue
        comp, queue = [], deque([start])
        seen.add(start)
        while queue:
            i = queue.popleft()
            comp.append(i)
            for j in neighbours[i]:
                if j not in seen:
                    seen.add(j)
                    queue.append(j)
        comps.append(sorted(comp))
    return comps


PARTITION_METHODS = ("sggp", "sggp_wait", "sggp_connected")
"""SGGP as written and its corrected variants (module docstring)."""


def growth_ranks(nbrs: Mapping[int, Sequence[int]], comp: Sequence[int], seed: int
                 ) -> tuple[dict[int, int], dict[int, tuple[int, ...]]]:
    """(generation, id path from the seed) of every agent of ``comp``: BFS hops from ``seed``; the
    path goes through the priority fathers (smallest-id neighbour one generation up). SGGP's
    order is by (generation, path)."""
    gen = {seed: 0}
    queue = deque([seed])
    while queue:
        i = queue.popleft()
        for j in nbrs[i]:
            if j not in gen:
                gen[j] = gen[i] + 1
                queue.append(j)
    path = {seed: (seed,)}
    for i in sorted(comp, key=lambda i: gen[i]):
        if i != seed:
            father = min(j for j in nbrs[i] if gen.get(j, -2) == gen[i] - 1)
            path[i] = path[father] + (i,)
    return gen, path


def articulation_points(nbrs: Mapping[int, Sequence[int]], nodes: set[int]) -> set[int]:
    """Cut vertices of the graph ``nbrs`` restricted to ``nodes`` (iterative Hopcroft-Tarjan)."""
    disc: dict[int, int] = {}
    low: dict[int, int] = {}
    cut: set[int] = set()
    t = 0
    for root in sorted(nodes):
        if root in disc:
            continue
        disc[root] = low[root] = t
        t += 1
        children = 0
        stack = [(root, -1, iter(nbrs[root]))]
        while stack:
            v, parent, it = stack[-1]
            for w in it:
                if w not in nodes or w == parent:
                    continue
                if w in disc:
                    low[v] = min(low[v], disc[w])
                else:
                    disc[w] = low[w] = t
                    t += 1
                    if v == root:
                        children += 1
                    stack.append((w, v, iter(nbrs[w])))
                    break
            else:
                stack.pop()
                if parent != -1:
                    low[parent] = min(low[parent], low[v])
                    if parent != root and low[v] >= disc[parent]:
                        cut.add(parent)
        if children > 1:
            cut.add(root)
    return cut


def connected_growth(nbrs: Mapping[int, Sequence[int]], comp: Sequence[int], seed: int, theta_s: int) -> list[int]:
    """``sggp_connected``'s selection in joining order (module docstring): grown from ``seed`` one
    agent at a time, each adjacent to the selection and not a cut vertex of the remainder."""
    if theta_s <= 0:
        return []
    _, path = growth_ranks(nbrs, comp, seed)
    gen = {i: len(p) - 1 for i, p in path.items()}
    rank = {i: (gen[i], path[i]) for i in comp}
    chosen, rest = [seed], set(comp) - {seed}
    frontier = {j for j in nbrs[seed] if j in rest}
    while len(chosen) < theta_s and frontier:
        cut = articulation_points(nbrs, rest)
        ok = [j for j in frontier if j not in cut]
        if not ok:
            break
        v = min(ok, key=rank.__getitem__)
        chosen.append(v)
        rest.discard(v)
        frontier.discard(v)
        frontier.update(j for j in nbrs[v] if j in rest)
    return chosen


def sggp_order(
    neighbours: Mapping[int, Sequence[int]],
    distances: Mapping[int, float],
    theta_s: int,
    *,
    border_max: int = 4,
    method: str = "sggp",
) -> ReferenceResult:
    """The SGGP selection computed centrally (same seed, growth order and tie-breaks), as
    written (``method = "sggp"``) or a corrected variant (``PARTITION_METHODS``)."""
    if method not in PARTITION_METHODS:
        raise ValueError(f"unknown SGGP method {method!r}")
    nbrs = {int(i): sorted({int(j) for j in js if int(j) != int(i)}) for i, js in neighbours.items()}
    selected: set[int] = set()
    seeds, gen, order, short = [], {}, {}, False
    for comp in components(nbrs):
        seed = min(comp, key=lambda i: (0 if len(nbrs[i]) <= border_max else 1, float(distances[i]), i))
        g, path = growth_ranks(nbrs, comp, seed)
        gen.update(g)
        ranked = sorted(comp, key=lambda i: (g[i], path[i]))
        short = short or len(comp) < theta_s
        if method != "sggp" and len(comp) < theta_s:
            continue  # a straggler: no seed, nobody joins, they wait
        seeds.append(seed)
        if method == "sggp_connected":
            ranked = connected_growth(nbrs, comp, seed, theta_s)
        order[seed] = ranked
        selected.update(ranked[:theta_s])
        short = short or len(ranked) < theta_s
    return ReferenceResult(frozenset(selected), tuple(seeds), gen, order, short)


def sggp_reference(
    positions: Mapping[int, Sequence[float]],
    neighbours: Mapping[int, Sequence[int]],
    new_target_pos: Sequence[float],
    theta_s: int,
) -> set[int]:
    """Agents SGGP selects for the new target (per connected component)."""
    return set(sggp_order(neighbours, target_distances(positions, new_target_pos), theta_s).selected)


def random_selection(ids: Iterable[int], theta_s: int, rng: np.random.Generator) -> set[int]:
    """RS baseline: theta_s agents drawn uniformly without replacement (all if fewer)."""
    pool = np.array(sorted({int(i) for i in ids}), dtype=np.int64)
    k = min(int(theta_s), pool.size)
    return {int(i) for i in rng.choice(pool, size=k, replace=False)} if k else set()


# ---------------------------------------------------------------------- merging


def merge_table(
    positions: Mapping[int, Sequence[float]], members: Iterable[int], targets: Mapping[int, Sequence[float]]
) -> dict[int, dict[int, float]]:
    """Distance [m] of every member of the vanishing group to every remaining group's target."""
    return {int(i): {int(g): float(np.linalg.norm(np.asarray(positions[i], float) - np.asarray(t, float)))
                     for g, t in targets.items()} for i in members}


def merge_capacities(table: Mapping[int, Mapping[int, float]]) -> dict[int, int]:
    """How many members each remaining group takes (sizes differ by at most one)."""
    if not table:
        return {}
    groups = sorted(next(iter(table.values())))
    if not groups:
        raise ValueError("no remaining group to merge into")
    if any(sorted(row) != groups for row in table.values()):
        raise ValueError("every member's row must name the same remaining groups")
    base, extra = divmod(len(table), len(groups))
    closeness = sorted(groups, key=lambda g: (sum(row[g] for row in table.values()), g))
    return {g: base + (1 if closeness.index(g) < extra else 0) for g in groups}


def merge_choice(member: int, table: Mapping[int, Mapping[int, float]]) -> int:
    """The remaining group ``member`` joins, decided from the group's distance table alone."""
    room = merge_capacities(table)
    heap = [(d, i, g) for i, row in table.items() for g, d in row.items()]
    heapq.heapify(heap)
    placed: set[int] = set()
    while heap:
        _, i, g = heapq.heappop(heap)
        if i in placed or room[g] == 0:
            continue
        if i == member:
            return g
        placed.add(i)
        room[g] -= 1
    raise KeyError(member)


def merge_assignment(table: Mapping[int, Mapping[int, float]]) -> dict[int, int]:
    """Every member's own ``merge_choice`` (what the distributed run ends with)."""
    return {i: merge_choice(i, table) for i in table}


def merge_reference(table: Mapping[int, Mapping[int, float]]) -> dict[int, int]:
    """The merge rule computed centrally in one pass."""
    room = merge_capacities(table)
    out: dict[int, int] = {}
    for d, i, g in sorted((d, i, g) for i, row in table.items() for g, d in row.items()):
        if i not in out and room[g] > 0:
            out[i] = g
            room[g] -= 1
    return out
