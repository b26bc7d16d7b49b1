"""What a tick plan asks its engine for: the exchanges of one tick, engine-independent.

A tick plan (agent/tick.py) is a generator over the rows an engine controls (every agent in
the batch engine, one agent in a node). It yields one of these requests at each point where
the rows must hear their neighbours, and the engine sends back the reply:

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

from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.control.decide import global_com
from agent.control.flocking import Edges
from agent.control.target_info import TargetBeliefs
from agent.protocol import RoundMsg, Values

__all__ = ["States", "Neighbourhood", "DenseRound", "SparseRound", "Exchange", "answer_batch"]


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
