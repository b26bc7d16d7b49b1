"""SGGP protocol messages: tagged msgspec Structs that travel as they are.

Every message is a broadcast from ``src`` to all its graph neighbours (the transport delivers
it to every neighbour). Messages meant for one neighbour name it in ``dst``; the others
ignore them. One protocol round of one agent is one ``SggpRound`` on channel ``sggp``
(``nbr/<cell>/<id>/sggp``): its outbox of these messages and the flag "I send again next
round". The channel is registered here, by the feature that owns it.

=========  ===========================================================================
kind       meaning (Section 3.3.1 step / Remark 2)
=========  ===========================================================================
Cand       Steps 2-3: candidate key ``(rank, dist_m, cand)`` flooded hop by hop;
           ``parent`` = neighbour it was adopted from (-1: own candidacy)
Echo       Steps 2-3: "the wave of ``cand`` is complete below me", to ``dst``
Grow       Step 4: "I am in generation ``gen`` of seed ``seed``"; ``pfather`` is the
           father with priority {P} to count me (smallest-id father); the Grow of a
           same-generation neighbour is its {DB} (direct brother) notice
Count      Step 4, counting number CN: per-generation head count of the sender's
           subtree (``counts[j]`` = members ``j`` generations below it), to ``dst``
Admit      Step 4 stop + final "done" broadcast: cut generation ``cut_gen``, whether
           the component is short of Theta_S, and each counted son's share of the
           cut generation as ``(son, share)`` pairs
Topo       ``sggp_connected`` only, instead of Count: the sender's subtree's graph
           (each agent's id and its protocol neighbours), to ``dst``
Pick       ``sggp_connected`` only, instead of Admit: the seed's selection
           ``members`` flowing down the counting tree (and ``short``)
=========  ===========================================================================
"""

from __future__ import annotations

import msgspec

from agent.protocol import RoundMsg, register_round

__all__ = ["Cand", "Echo", "Grow", "Count", "Admit", "Topo", "Pick", "Message", "kind_name", "well_formed", "SggpRound", "CHANNEL",
           "NO_ID"]

NO_ID = -1
"""Placeholder id (no parent / no father / no seed yet)."""


class _Msg(msgspec.Struct, frozen=True, forbid_unknown_fields=True, array_like=True, tag=True):
    src: int
    """Sender id."""


class Cand(_Msg, frozen=True):
    """Seed candidacy flooded through every agent (extinction wave with echoes)."""

    rank: int
    """0 for a border candidate (<= 4 neighbours), 1 otherwise (fallback, see sggp.py)."""
    dist_m: float
    """Candidate's distance to the new target [m]."""
    cand: int
    """Candidate id (the wave's name)."""
    parent: int
    """Neighbour the sender adopted this wave from (NO_ID if it is the sender's own)."""


class Echo(_Msg, frozen=True):
    """Wave ``cand`` is complete in the sender's subtree; addressed to its wave parent."""

    cand: int
    dst: int


class Grow(_Msg, frozen=True):
    """Seed-growing broadcast: sender's generation and its priority father."""

    seed: int
    gen: int
    """Hop distance from the seed (the seed is generation 0)."""
    pfather: int
    """Father that counts the sender (smallest-id neighbour of generation gen-1); NO_ID for the seed."""
    theta_s: int
    """Predetermined size of the new group (Step 4: broadcast to the sons)."""


class Count(_Msg, frozen=True):
    """Counting number of the sender's subtree, per generation below it, to its priority father."""

    dst: int
    counts: tuple[int, ...]
    """counts[0] = 1 (the sender), counts[j] = its counted descendants j generations down."""


class Admit(_Msg, frozen=True):
    """Decision flowing down the counting tree; the final 'done' broadcast."""

    seed: int
    cut_gen: int
    """Every agent of a generation < cut_gen joins; of generation == cut_gen only its share."""
    short: bool
    """The component has fewer than Theta_S agents: all of them join."""
    shares: tuple[tuple[int, int], ...]
    """(son, how many agents of generation cut_gen in the son's subtree join)."""


class Topo(_Msg, frozen=True):
    """``sggp_connected``: the graph of the sender's subtree, to its priority father."""

    dst: int
    adj: tuple[tuple[int, ...], ...]
    """One row per agent of the subtree: (id, its protocol neighbours...)."""


class Pick(_Msg, frozen=True):
    """``sggp_connected``: the seed's decision flowing down the counting tree; the 'done' broadcast."""

    seed: int
    short: bool
    """The group has fewer than Theta_S agents (a straggler component, or the growth stopped)."""
    members: tuple[int, ...]
    """The selected agents, sorted."""


Message = Cand | Echo | Grow | Count | Admit | Topo | Pick



def kind_name(msg: Message) -> str:
    return type(msg).__name__


def well_formed(msg: Message, sender: int, n_agents: int) -> bool:
    """Whether ``msg``, heard in ``sender``'s round, can be a real protocol message of a swarm of
    ``n_agents``: its ``src`` is the sender, every id it names is an agent or NO_ID, generations
    and counts are non-negative and no larger than the swarm. The decoder checks the round's own
    id and tick (agent/protocol.py); this checks what is inside, so a garbled or forged message
    cannot win an election for an agent that does not exist or stall the counting."""
    def agent(i: int) -> bool:
        return NO_ID <= i < n_agents

    if msg.src != sender:
        return False
    if isinstance(msg, Cand):
        return msg.rank in (0, 1) and msg.dist_m >= 0.0 and agent(msg.cand) and msg.cand != NO_ID and agent(msg.parent)
    if isinstance(msg, Echo):
        return agent(msg.cand) and msg.cand != NO_ID and agent(msg.dst)
    if isinstance(msg, Grow):
        return (agent(msg.seed) and msg.seed != NO_ID and 0 <= msg.gen < n_agents and agent(msg.pfather)
                and 0 <= msg.theta_s <= n_agents)
    if isinstance(msg, Count):
        return (agent(msg.dst) and 0 < len(msg.counts) <= n_agents and all(0 <= c <= n_agents for c in msg.counts)
                and sum(msg.counts) <= n_agents)
    if isinstance(msg, Admit):
        return (agent(msg.seed) and msg.seed != NO_ID and 0 <= msg.cut_gen <= n_agents
                and all(agent(son) and son != NO_ID and 0 <= k <= n_agents for son, k in msg.shares))
    if isinstance(msg, Topo):
        return (agent(msg.dst) and 0 < len(msg.adj) <= n_agents
                and all(0 < len(row) <= n_agents and all(0 <= i < n_agents for i in row) for row in msg.adj))
    if isinstance(msg, Pick):
        return (agent(msg.seed) and msg.seed != NO_ID and len(msg.members) <= n_agents
                and all(0 <= i < n_agents for i in msg.members))
    return False


CHANNEL = "sggp"


class SggpRound(RoundMsg):
    """One agent's SGGP round: its outbox and whether it sends again next round."""

    msgs: list[Message]
    more: bool
    """The sender will send in the next round too (a peer waits only for those that said so)."""


register_round(CHANNEL, SggpRound)
