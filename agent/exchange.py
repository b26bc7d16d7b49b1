"""What a tick plan asks its engine for: the exchanges of one tick, engine-independent.

A tick plan (agent/tick.py) is a generator over the rows an engine controls (every agent in
the batch engine; a process's node actors, or one node). It yields one of these requests at
each point where the rows must hear their neighbours, and the engine sends back the reply:

===============  ======================================================  =======================
request          what the rows send                                      reply
===============  ======================================================  =======================
``States``       own state + target estimate on ``state`` (and on        ``Neighbourhood``: the
                 ``all/<id>/state`` when ``everyone``)                   view rows and edges
``DenseRound``   one float row per controlled row on ``channel``,        (n_rows, width) array,
                 round ``round`` (tagged ``type`` on the wire)           rows as the view's
``SparseRound``  per row a typed message or None, and per row the ids    per row {sender id:
                 it waits for (None: it does not wait)                   message}
===============  ======================================================  =======================

The batch engine answers by indexing (the view is every agent, the edges are the radio's
link set); the node answers by publishing on Zenoh and gathering exactly the ids it expects
(lockstep) or taking the newest it has (realtime). Neither keeps a copy of the order of
operations: that is the plan's.

Everything here is pure data: no transport, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from agent.control.decide import global_com
from agent.core.delay import MAX_DELAY_TICKS, delays, source_ticks
from agent.core.graph import Edges
from agent.control.target_info import TargetBeliefs
from agent.protocol import RoundMsg, Values

__all__ = ["States", "Neighbourhood", "DenseRound", "SparseRound", "Exchange", "answer_batch", "DelayedStates",
           "extrapolated"]


@dataclass(frozen=True)
class States:
    """Broadcast the controlled rows' states; hear the link set's (and everyone's, if asked)."""

    q: np.ndarray
    """(n_out, dim) own measured positions [m]."""
    p: np.ndarray
    """(n_out, dim) own measured velocities [m/s]."""
    sent: TargetBeliefs
    """(n_out) the target estimate each row broadcasts."""
    everyone: bool = False
    """Also exchange with every agent (all-to-all channel; Single-CoM only: not scalable)."""


@dataclass(frozen=True)
class Neighbourhood:
    """The reply to ``States``: the view rows (controlled rows first) and who hears whom."""

    ids: np.ndarray
    """(n_rows,) agent id of every view row."""
    q: np.ndarray
    """(n_rows, dim) positions [m] as broadcast."""
    p: np.ndarray
    """(n_rows, dim) velocities [m/s] as broadcast."""
    sent: TargetBeliefs
    """(n_rows) target estimates as broadcast."""
    edges: Edges
    """Directed edges: controlled row i heard view row j this tick, sorted by (i, j)."""
    global_com: tuple[np.ndarray, np.ndarray] | None = None
    """(q_bar, p_bar) over every agent's state (when ``everyone`` was asked)."""
    age_ticks: np.ndarray | None = None
    """(n_rows,) how many ticks old each view row's state is (None: all of this tick)."""


@dataclass(frozen=True)
class DenseRound:
    """One round of a fixed-width float row per agent, exchanged with the view's neighbours."""

    channel: str
    round: int
    values: np.ndarray
    """(n_out, width) what the controlled rows send."""
    type: type[Values]
    """The channel's registered wire type (a ``Values`` subclass)."""


@dataclass(frozen=True)
class SparseRound:
    """One round of typed per-agent messages with explicit per-row expectations."""

    channel: str
    round: int
    out: list[RoundMsg | None]
    """Per controlled row, its message of this round (None: it sends nothing)."""
    expect: list[list[int] | None]
    """Per controlled row, the sender ids it waits for (None: it does not listen)."""


Exchange = States | DenseRound | SparseRound


def answer_batch(ex: Exchange, edges: Edges) -> Any:
    """The reply to ``ex`` when the controlled rows are all agents, in id order.

    Every agent's message reaches exactly the agents whose link set holds it, so the reply is
    the request itself, indexed: no copy of the tick's order of operations lives here.
    """
    match ex:
        case States(q=q, p=p, sent=sent, everyone=everyone):
            gcom = global_com(q, p) if everyone else None
            return Neighbourhood(np.arange(len(q)), q, p, sent, edges, gcom)
        case DenseRound(values=values):
            return values
        case SparseRound(out=out, expect=expect):
            return [{} if want is None else {j: out[j] for j in want if out[j] is not None} for want in expect]
    raise TypeError(f"not an exchange: {ex!r}")


class DelayedStates:
    """The batch engine's ``States`` answer under a lockstep radio delay (agent/core/delay.py).

    It keeps the broadcasts of the last ``delay + jitter`` ticks and builds the view from what
    every edge delivers: the controlled rows' own states of this tick first, then one row per
    (sender, source tick) that some edge delivers, ordered by sender id then age, so that each
    row's edges stay in sender-id order (the order a node sums its neighbours in). A dense
    round's reply has the view's rows: each sender's values of this round (rounds are not
    delayed); sparse rounds are keyed by sender id as without delay.
    """

    def __init__(self, seed: int, delay_ticks: int, jitter_ticks: int, first_tick: int = 0) -> None:
        self.seed, self.base, self.jitter = int(seed), int(delay_ticks), int(jitter_ticks)
        self.first = int(first_tick)
        self.past: dict[int, States] = {}
        self.ids: np.ndarray | None = None
        """The agent id of every row of the tick's view."""

    def answer(self, ex: Exchange, edges: Edges, tick: int) -> Any:
        if isinstance(ex, States):
            nb = self._view(ex, edges, tick)
            self.ids = nb.ids
            return nb
        if isinstance(ex, DenseRound):
            return ex.values[self.ids]
        return answer_batch(ex, edges)

    def _view(self, ex: States, edges: Edges, tick: int) -> Neighbourhood:
        self.past[tick] = ex
        for t in [t for t in self.past if t < tick - self.base - self.jitter]:
            del self.past[t]
        n = len(ex.q)
        src = source_ticks(tick, delays(self.seed, edges.i, edges.j, tick, self.base, self.jitter), self.first)
        age = tick - src
        uniq, inv = np.unique(edges.j.astype(np.int64) * (MAX_DELAY_TICKS + 1) + age, return_inverse=True)
        sender, row_age = uniq // (MAX_DELAY_TICKS + 1), uniq % (MAX_DELAY_TICKS + 1)
        m, dim = len(uniq), ex.q.shape[1]
        q, p = np.zeros((m, dim)), np.zeros((m, dim))
        sent = TargetBeliefs.empty(m, dim)
        for a in np.unique(row_age):
            rows = np.flatnonzero(row_age == a)
            old = self.past[tick - int(a)]
            who = sender[rows]
            q[rows], p[rows] = old.q[who], old.p[who]
            part = old.sent.take(who)
            sent.pos_m[rows], sent.vel_mps[rows] = part.pos_m, part.vel_mps
            sent.stamp[rows], sent.source[rows], sent.target[rows] = part.stamp, part.source, part.target
        own = ex.sent
        view = TargetBeliefs(np.concatenate([own.pos_m, sent.pos_m]), np.concatenate([own.vel_mps, sent.vel_mps]),
                             np.concatenate([own.stamp, sent.stamp]), np.concatenate([own.source, sent.source]),
                             np.concatenate([own.target, sent.target]))
        return Neighbourhood(np.concatenate([np.arange(n), sender]), np.concatenate([ex.q, q]),
                             np.concatenate([ex.p, p]), view, Edges(edges.i, n + inv.reshape(-1)),
                             global_com(ex.q, ex.p) if ex.everyone else None,
                             np.concatenate([np.zeros(n, dtype=np.int64), row_age]))


def extrapolated(nb: Neighbourhood, dt_s: float) -> Neighbourhood:
    """``nb`` with every older view row's position advanced by its velocity over its age."""
    if nb.age_ticks is None or not (nb.age_ticks > 0).any():
        return nb
    old = np.flatnonzero(nb.age_ticks > 0)
    q = nb.q.copy()
    q[old] = q[old] + nb.p[old] * (nb.age_ticks[old, None] * dt_s)
    return replace(nb, q=q)
