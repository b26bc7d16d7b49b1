"""Q-learning of Chapter 5: state (5.2), reward (5.5.1), update (5.3), the cooperative
updates (5.4) and their sane variants, action selection, and a divergence check.

Pure numpy, no transport and no clock. Written over rows like the laws
(agent/control/flocking.py): ``Q`` holds one table per *controlled* row, shape
``(n_out, n_states, n_actions)`` float64 (all agents in the batch engine, one in a node). The
cooperative functions take what each *view* row sent (rows ``0..n_out-1`` are the controlled
rows themselves, then the others) and the directed edges ``(i, j)``: controlled row ``i``
heard view row ``j``, sorted by (i, j) (a node: ``Edges.star(k)``). Neighbour terms are summed
with ``np.bincount`` in edge order, so both engines add the same floats in the same order.

Units: Q and r are in reward units (neighbours, r <= reward_cap); alpha, gamma are
dimensionless. Nothing here reads a clock: "one step" is one learning update of a row.
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np

from agent.core.graph import Edges, row_sum

__all__ = [
    "QTables", "N_DRAWS", "state_index", "n_states", "reward", "zeros", "q_of_state", "q_of_action",
    "q_update", "learning_rates", "coop_literal", "coop_average", "coop_sum_table", "select_actions", "divergence",
]

QTables: TypeAlias = np.ndarray
"""Per-row Q tables: float64 array (n_rows, n_states, n_actions); Q[i, s, a] = Q_i(s, a)."""

N_DRAWS = 3
"""Columns of ``select_actions``'s draws: 0 explore?, 1 which action, 2 greedy tie-break."""


# --------------------------------------------------------------------------- state, reward


def n_states(max_predators: int, max_neighbours: int) -> int:
    """Size of the state list (5.2): (max_predators + 1)(max_neighbours + 1); 2n for one
    predator and max_neighbours = n - 1."""
    return (int(max_predators) + 1) * (int(max_neighbours) + 1)


def state_index(n_predators: np.ndarray, n_neighbours: np.ndarray, max_predators: int,
                max_neighbours: int) -> np.ndarray:
    """The state s_i = [n_p, |N_i^alpha|] of (5.2) as one index per row.

    n_p (predators in the detection range R_2) is clipped to [0, max_predators] and |N_i^alpha|
    (neighbours within r) to [0, max_neighbours]; s = n_p (max_neighbours + 1) + |N|, in
    [0, n_states(max_predators, max_neighbours)).
    """
    n_p = np.clip(np.asarray(n_predators, dtype=np.int64), 0, int(max_predators))
    n_n = np.clip(np.asarray(n_neighbours, dtype=np.int64), 0, int(max_neighbours))
    return n_p * (int(max_neighbours) + 1) + n_n


def reward(n_neighbours: np.ndarray, cap: int = 6) -> np.ndarray:
    """r_i = min(|N_i^alpha|, cap) (5.5.1; cap 6: the hexagonal lattice), float per row."""
    return np.minimum(np.asarray(n_neighbours, dtype=np.float64), float(cap))


# --------------------------------------------------------------------------- tables


def zeros(n_rows: int, n_states: int, n_actions: int) -> QTables:
    """Fresh tables, all zero (Algorithm 5's "initialises the matrix Q_i")."""
    return np.zeros((int(n_rows), int(n_states), int(n_actions)), dtype=np.float64)


def q_of_state(Q: QTables, s: np.ndarray) -> np.ndarray:
    """(n_rows, n_actions): Q_i(s_i, .), what a row sends for ``coop_sum_table``."""
    return Q[np.arange(Q.shape[0]), np.asarray(s)]


def q_of_action(Q: QTables, s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(n_rows,): Q_i(s_i, a_i), what a row sends for ``coop_literal`` / ``coop_average``."""
    return Q[np.arange(Q.shape[0]), np.asarray(s), np.asarray(a)]


def _mask(mask: np.ndarray | None, n: int) -> np.ndarray:
    return np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)


def learning_rates(visits: np.ndarray, s: np.ndarray, a: np.ndarray, alpha: float, schedule: str,
                   mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-row learning rate of this step's (5.3) update and the visit counts after it.

    ``visits`` (n_rows, S, A) int64: how many (5.3) updates row i has made of Q_i(s, a). The rows
    in ``mask`` (None: all) update Q_i(s_i, a_i) now, so their count goes up by one first; the
    rate is then ``alpha`` (schedule ``constant``) or ``alpha / n_i(s_i, a_i)`` (``visits``:
    sum_n alpha / n diverges, sum_n (alpha / n)^2 converges, the Robbins-Monro conditions).
    Rows outside the mask get the rate their next update would have (unused by ``q_update``).
    Returns (rates (n_rows,), new visits); ``visits`` is not changed.
    """
    rows = np.arange(visits.shape[0])
    s, a = np.asarray(s), np.asarray(a)
    out = visits.copy()
    out[rows, s, a] += _mask(mask, visits.shape[0]).astype(np.int64)
    if schedule == "constant":
        return np.full(visits.shape[0], float(alpha)), out
    if schedule != "visits":
        raise ValueError(f"unknown alpha schedule {schedule!r}")
    return float(alpha) / np.maximum(out[rows, s, a], 1).astype(np.float64), out


def q_update(Q: QTables, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray,
             alpha: float | np.ndarray, gamma: float, mask: np.ndarray | None = None) -> tuple[QTables, np.ndarray]:
    """One Q-learning step (5.3) on the rows in ``mask`` (None: all); ``alpha`` one rate for all
    rows or one per row (``learning_rates``).

    Q_i(s_i, a_i) += alpha (r_i + gamma max_a' Q_i(s_i', a') - Q_i(s_i, a_i)), with the max over
    the table before the update. Returns a new array (``Q`` is not changed) and the per-row
    |Delta Q_i(s_i, a_i)| (0 outside the mask), the quantity of 5.5.3's convergence plot.
    """
    rows = np.arange(Q.shape[0])
    s, a, s_next = np.asarray(s), np.asarray(a), np.asarray(s_next)
    target = np.asarray(r, dtype=np.float64) + gamma * Q[rows, s_next].max(axis=1)
    delta = alpha * (target - Q[rows, s, a])
    delta = np.where(_mask(mask, Q.shape[0]), delta, 0.0)
    out = Q.copy()
    out[rows, s, a] += delta
    return out, np.abs(delta)


# --------------------------------------------------------------------------- cooperation


def _neighbour_sum(vals: np.ndarray, edges: Edges, n_out: int) -> np.ndarray:
    """(n_out,) sum over edges (i, j) of vals[j], sequentially in edge order."""
    return np.bincount(edges.i, weights=vals[edges.j], minlength=n_out)[:n_out]


def _write_back(Q: QTables, s: np.ndarray, a: np.ndarray, new_sa: np.ndarray,
                mask: np.ndarray | None) -> tuple[QTables, np.ndarray]:
    rows = np.arange(Q.shape[0])
    old = Q[rows, s, a]
    new_sa = np.where(_mask(mask, Q.shape[0]), new_sa, old)
    out = Q.copy()
    out[rows, s, a] = new_sa
    return out, np.abs(new_sa - old)


def coop_literal(Q: QTables, s: np.ndarray, a: np.ndarray, q_sa_rows: np.ndarray, edges: Edges,
                 n_out: int, mask: np.ndarray | None = None) -> tuple[QTables, np.ndarray]:
    """Algorithm 5 as printed, (5.4): Q_i(s_i, a_i) <= Q_i(s_i, a_i) + sum_{j in N_i} Q_j(s_j, a_j).

    ``Q`` (n_out, S, A), ``s``/``a`` (n_out,) the controlled rows' state and action;
    ``q_sa_rows`` (n_rows,) each view row's Q_j(s_j, a_j) as sent (after its (5.3) step). The
    sum is written back into Q_i, on the rows in ``mask`` (None: all). This is not a contraction:
    with everyone in one state it multiplies Q by about (1 - alpha (1 - gamma))(1 + lambda_max(A))
    per step (A: adjacency), ~2.85 on a 15-agent lattice at alpha = 0.5, gamma = 0.05 (CLAIMS
    C5.2); ``divergence`` flags it. Returns the new Q and the per-row |change|.
    """
    s, a = np.asarray(s), np.asarray(a)
    own = Q[np.arange(n_out), s, a]
    new_sa = own + _neighbour_sum(np.asarray(q_sa_rows, dtype=np.float64), edges, n_out)
    return _write_back(Q, s, a, new_sa, mask)


def coop_average(Q: QTables, s: np.ndarray, a: np.ndarray, q_sa_rows: np.ndarray, edges: Edges,
                 n_out: int, mask: np.ndarray | None = None) -> tuple[QTables, np.ndarray]:
    """Q_i(s_i, a_i) <- (Q_i(s_i, a_i) + sum_{j in N_i} Q_j(s_j, a_j)) / (1 + |N_i|).

    The mean over {i} u N_i: (5.4) made convex, so with Q_i from (5.3) every entry stays within
    [min r, max r] / (1 - gamma). Arguments and return as ``coop_literal``.
    """
    s, a = np.asarray(s), np.asarray(a)
    own = Q[np.arange(n_out), s, a]
    total = own + _neighbour_sum(np.asarray(q_sa_rows, dtype=np.float64), edges, n_out)
    count = 1.0 + np.bincount(edges.i, minlength=n_out)[:n_out]
    return _write_back(Q, s, a, total / count, mask)


def coop_sum_table(q_row_rows: np.ndarray, edges: Edges, n_out: int) -> np.ndarray:
    """The selection table Q_i(s_i, .) + sum_{j in N_i} Q_j(s_j, .), shape (n_out, n_actions).

    ``q_row_rows`` (n_rows, n_actions): each view row's Q_j(s_j, .) as sent (``q_of_state``).
    Only for choosing the action: nothing is written back, so Q_i stays the (5.3) table, bounded
    by max r / (1 - gamma), and the table by (1 + |N_i|) times that.
    """
    vals = np.asarray(q_row_rows, dtype=np.float64)
    return vals[:n_out] + row_sum(edges.i, vals[edges.j], n_out)


# --------------------------------------------------------------------------- action selection


def _kth_true(flags: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Per row, the column of the k-th (0-based) True in ``flags``."""
    return np.argmax(flags & (np.cumsum(flags, axis=1) == (k + 1)[:, None]), axis=1)


def select_actions(table: np.ndarray, exploration: str, epsilon: float, temperature: float,
                   draws: np.ndarray) -> np.ndarray:
    """One action per row from its table (n_out, A): greedy, epsilon-greedy or Boltzmann.

    Randomness comes only from ``draws``, (n_out, N_DRAWS) uniform numbers in [0, 1) the caller
    supplies (a seeded stream per agent, the same in both engines). Columns:

    * 0, explore?: epsilon-greedy explores when draws[:, 0] < epsilon (unused otherwise);
    * 1, which action: when exploring, action floor(draws[:, 1] A) (uniform over all A);
      Boltzmann samples the inverse CDF of P(a) = exp((Q(a) - max Q) / T) / sum at draws[:, 1];
    * 2, tie-break: greedy (and epsilon-greedy when not exploring) takes the
      floor(draws[:, 2] m)-th of the m actions tied exactly at the maximum (uniform among them,
      not the lowest index).

    Never fails on a diverged table: NaN counts as -inf, a row with no finite-or-+inf maximum
    ties all actions, and Boltzmann with a +inf maximum picks among the +inf entries.
    """
    t = np.asarray(table, dtype=np.float64)
    u = np.asarray(draws, dtype=np.float64)
    n, n_act = t.shape
    if u.shape != (n, N_DRAWS) or np.any(u < 0.0) or np.any(u >= 1.0):
        raise ValueError(f"draws must be ({n}, {N_DRAWS}) uniform numbers in [0, 1), got shape {u.shape}")
    t = np.where(np.isnan(t), -np.inf, t)
    top = t.max(axis=1)
    tied = (t == top[:, None]) | (top == -np.inf)[:, None]
    if exploration == "boltzmann":
        # z <= 0, so exp cannot overflow; inf - inf (at a +inf maximum) is masked by `tied`,
        # and an overflow to -inf or an underflow of exp is a probability of 0, as it should be.
        with np.errstate(invalid="ignore", over="ignore", under="ignore"):
            z = np.where(tied, 0.0, (t - top[:, None]) / float(temperature))
            w = np.exp(z)
        cum = np.cumsum(w, axis=1)
        act = (cum <= (u[:, 1] * cum[:, -1])[:, None]).sum(axis=1)
        last_pos = n_act - 1 - np.argmax((w > 0.0)[:, ::-1], axis=1)
        return np.where(act >= n_act, last_pos, act).astype(np.int64)
    if exploration not in ("greedy", "epsilon"):
        raise ValueError(f"unknown exploration {exploration!r}")
    m = tied.sum(axis=1)
    greedy = _kth_true(tied, np.minimum((u[:, 2] * m).astype(np.int64), m - 1))
    if exploration == "greedy":
        return greedy.astype(np.int64)
    rand = np.minimum((u[:, 1] * n_act).astype(np.int64), n_act - 1)
    return np.where(u[:, 0] < epsilon, rand, greedy).astype(np.int64)


# --------------------------------------------------------------------------- divergence


def divergence(Q: np.ndarray, threshold: float) -> tuple[float, bool]:
    """(max |Q|, diverged): diverged when any |Q| > threshold or any entry is non-finite.

    The learning law passes ``LearningParams.divergence_bound``, k r_max / (1 - gamma): the
    (5.3) table started at zero never exceeds r_max / (1 - gamma).

    max |Q| is inf when an entry is non-finite, 0.0 for an empty table. For the caller to warn
    and flag the run; it never raises.
    """
    q = np.asarray(Q, dtype=np.float64)
    if q.size == 0:
        return 0.0, False
    if not np.all(np.isfinite(q)):
        return float("inf"), True
    q_abs_max = float(np.abs(q).max())
    return q_abs_max, q_abs_max > threshold
