"""Majority action following, MAF (Algorithm 4 / Step 3 of Algorithm 5).

Each row counts the actions of its inclusive neighbourhood {i} u N_i^alpha (its own and those
of the neighbours it heard) and adopts the most frequent one. One synchronous round is
``maf_round``, written over rows + directed edges like the laws: the batch engine passes every
agent and the radio's edge list sorted by (i, j); a node passes [self, neighbours by id] with
``Edges.star(k)``. Counts are integers, so both engines agree exactly.

Our reading of the tie rule. Algorithm 4 says: "if the number of mobile sensors in the set
{N_i^alpha} selecting the same action are the same then Robot i will keep its own decision;
else goes back to Step 3". We read it as: count over the inclusive set {i} u N_i (Step 3);
if exactly one action has the largest count the row adopts it; if two or more actions share
the largest count the row keeps its own action, *also when its own action is not among the
tied ones* (the text keeps "its own decision" on any tie and names no other choice). The tie
is judged on the same inclusive counts as the majority, although the sentence names {N_i}:
with own 0 and neighbours [1, 1, 0] the inclusive counts tie 2-2 and the row keeps 0, where
exclusive counts would adopt 1. "Goes back
to Step 3" is the next synchronous round; the rounds stop when no row changes or at a bound
(``LearningParams.maf_max_rounds``): a synchronous majority can oscillate with period 2 (a
4-cycle with alternating actions), which the text does not consider.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agent.core.graph import Edges

__all__ = ["maf_round", "maf_reference"]


def maf_round(actions_rows: np.ndarray, edges: Edges, n_out: int, n_actions: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """One synchronous MAF round.

    ``actions_rows`` (n_rows,) int in [0, n_actions): each view row's current action (rows
    0..n_out-1 the controlled rows); ``edges`` (i, j): controlled row i heard view row j.
    Returns the new actions (n_out,) and which of them changed (n_out,) bool.
    """
    act = np.asarray(actions_rows, dtype=np.int64)
    if act.size and (act.min() < 0 or act.max() >= n_actions):
        raise ValueError(f"actions must lie in [0, {n_actions}), got {act.min()}..{act.max()}")
    own = act[:n_out]
    flat = np.concatenate([np.arange(n_out) * n_actions + own,
                           np.asarray(edges.i, dtype=np.int64) * n_actions + act[edges.j]])
    counts = np.bincount(flat, minlength=n_out * n_actions)[: n_out * n_actions].reshape(n_out, n_actions)
    top = counts.max(axis=1, initial=0)
    unique = (counts == top[:, None]).sum(axis=1) == 1
    new = np.where(unique, counts.argmax(axis=1), own)
    return new, new != own


def maf_reference(actions: np.ndarray, neighbour_lists: Sequence[Sequence[int]], n_actions: int,
                  max_rounds: int) -> tuple[np.ndarray, int]:
    """Central reference: synchronous MAF rounds over the whole network, written plainly.

    ``neighbour_lists[i]``: the agents i hears. Runs rounds until one changes no action or
    ``max_rounds`` rounds have run. Returns the final actions and ``rounds_used``, the number
    of rounds that changed at least one action: < max_rounds means a fixed point was reached
    (the round that confirmed it is not counted); == max_rounds means the bound stopped it.
    """
    cur = [int(x) for x in actions]
    for k in range(int(max_rounds)):
        new = []
        for i, own in enumerate(cur):
            counts = [0] * n_actions
            counts[own] += 1
            for j in neighbour_lists[i]:
                counts[cur[j]] += 1
            best = max(counts)
            winners = [b for b in range(n_actions) if counts[b] == best]
            new.append(winners[0] if len(winners) == 1 else own)
        if new == cur:
            return np.array(cur, dtype=np.int64), k
        cur = new
    return np.array(cur, dtype=np.int64), int(max_rounds)
