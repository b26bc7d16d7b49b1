"""Running a partition protocol tick by tick inside an agent (node or batch engine).

One ``Partitioner`` per agent. When a new target appears (the agent senses a target index it
has never sensed), the agent starts a partition event for it with Theta_S = n / (M + 1)
(M + 1 = targets present now):

* ``sggp``: an ``SggpAgent`` over the alpha-neighbours of that tick, one synchronous round per
  tick on channel ``sggp``. Each round message (``SggpRound``) carries the agent's outbox and a
  flag "I send again next round"; a neighbour waits only for peers that said so, so a finished
  agent stops sending without making anyone wait: a protocol whose rounds end on a local stop
  condition, with the round bound of sggp.py.
* ``sggp_wait``, ``sggp_connected``: the corrected variants (reference.py). An agent whose
  component was smaller than Theta_S (a straggler) ends the event *waiting*: it keeps its group
  until it first has an alpha-neighbour outside its protocol snapshot (it has connected), then
  joins the group that neighbour tracks, the nearest such neighbour (ties: smallest id), read
  from the target index in the neighbour's state broadcast (``join_when_connected``).
* ``rs``: random selection (the baseline): every agent draws the same Theta_S ids from a
  generator seeded with (rs_seed, target) - a pre-shared seed, no messages.

When the target of an agent's assigned group disappears, the agent merges into the group of
the lowest-index target still present (with one remaining group this is exactly C3.4's
merge; a balanced merge into several remaining groups is in reference.py but not wired).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.partition.messages import CHANNEL, Message, SggpRound, well_formed
from agent.partition.reference import random_selection
from agent.partition.sggp import SggpAgent

__all__ = ["PartitionConfig", "Partitioner", "CHANNEL", "SggpRound"]


@dataclass(frozen=True)
class PartitionConfig:
    method: str = "none"
    """none | sggp | sggp_wait | sggp_connected | rs"""
    n_agents: int = 1
    rs_seed: int = 0


@dataclass
class Partitioner:
    """One agent's partition state across the run."""

    id: int
    cfg: PartitionConfig
    seen: set[int] = field(default_factory=set)
    event: int = -1
    """Target index of the running (or last) event."""
    agent: SggpAgent | None = None
    peers: set[int] = field(default_factory=set)
    """Protocol neighbours that will send next round."""
    inbox: list[Message] = field(default_factory=list)
    rounds: int = 0
    """Rounds stepped, over all events."""
    messages: int = 0
    """Protocol messages broadcast, over all events."""
    events_started: int = 0
    joined_events: list[int] = field(default_factory=list)
    rejected: int = 0
    """Protocol messages left out as malformed (messages.well_formed), over all events."""
    applied: int = -1
    """The event whose group switch has been applied."""
    waiting: bool = False
    """A straggler of a corrected SGGP variant: waits to connect, then joins a neighbour's group."""

    @property
    def active(self) -> bool:
        return self.agent is not None and not self.agent.done

    def new_target(self, sensed: np.ndarray) -> int | None:
        """Index of a target sensed for the first time this tick (the lowest), else None."""
        fresh = [int(m) for m in np.flatnonzero(sensed) if int(m) not in self.seen]
        self.seen |= set(int(m) for m in np.flatnonzero(sensed))
        return min(fresh) if fresh and len(self.seen) > 1 else None

    def start(self, target: int, n_present: int, distance_m: float, neighbours: list[int]) -> bool:
        """Begin an event; returns whether the agent joins right away (RS)."""
        theta_s = self.cfg.n_agents // max(n_present, 1)
        self.event = target
        self.events_started += 1
        if self.cfg.method == "rs":
            rng = np.random.default_rng([self.cfg.rs_seed, target])
            chosen = random_selection(range(self.cfg.n_agents), theta_s, rng)
            if self.id in chosen:
                self.joined_events.append(target)
            return self.id in chosen
        self.agent = SggpAgent(self.id, theta_s, method=self.cfg.method)
        self.waiting = False
        self._distance, self._nbrs = distance_m, sorted(neighbours)
        self.peers = set(self._nbrs)
        self.inbox = []
        return False

    def outgoing(self, tick: int) -> SggpRound:
        """This round's message (call once per tick while ``active``)."""
        assert self.agent is not None
        out, _ = self.agent.step(tick, self._nbrs, {"distance_m": self._distance}, self.inbox)
        self.rounds += 1
        self.messages += len(out)
        if self.agent.done and self.agent.joined:
            self.joined_events.append(self.event)
        if self.agent.done and self.agent.short and not self.agent.joined and self.cfg.method != "sggp":
            self.waiting = True
        return SggpRound(tick, self.id, 0, list(out), not self.agent.done)

    def join_when_connected(self, nbr_ids: list[int], nbr_dist_m: list[float], nbr_target: list[int]) -> int | None:
        """A waiting straggler's new group: the target tracked by its nearest alpha-neighbour
        outside its protocol snapshot (ties: smallest id), or None while it has none (or is not
        waiting). Ends the wait when it returns a group."""
        if not self.waiting or self.active:
            return None
        snapshot = set(self._nbrs)
        new = [(d, j, g) for j, d, g in zip(nbr_ids, nbr_dist_m, nbr_target) if j not in snapshot and j != self.id]
        if not new:
            return None
        self.waiting = False
        return int(min(new)[2])

    def expected(self) -> list[int]:
        return sorted(self.peers)

    def incoming(self, got: dict[int, SggpRound]) -> None:
        """Messages of this round from the peers, in sender id order (a malformed one is left out
        and counted in ``rejected``: messages.well_formed)."""
        inbox: list[Message] = []
        for j in sorted(got):
            for m in got[j].msgs:
                if well_formed(m, j, self.cfg.n_agents):
                    inbox.append(m)
                else:
                    self.rejected += 1
            if not got[j].more:
                self.peers.discard(j)
        self.inbox = inbox


def alpha_neighbour_lists(q: np.ndarray, edges_i: np.ndarray, edges_j: np.ndarray, n_out: int, r_m: float) -> list[list[int]]:
    """Per controlled row, the view rows within r (the protocol graph), in edge order."""
    z = q[edges_j] - q[edges_i]
    close = np.sqrt(np.einsum("ek,ek->e", z, z)) <= r_m
    out: list[list[int]] = [[] for _ in range(n_out)]
    for i, j in zip(edges_i[close].tolist(), edges_j[close].tolist()):
        out[i].append(j)
    return out


def update_group(part: Partitioner, group: int, assigned: bool, sensed: np.ndarray) -> tuple[int, bool]:
    """Apply a finished event (join the new group) and merging (the group's target is gone)."""
    if part.joined_events and part.joined_events[-1] == part.event and not part.active \
            and part.applied != part.event:
        group, assigned = part.event, True
        part.applied = part.event  # once: a later merge must not be undone
    if assigned and not (0 <= group < len(sensed) and sensed[group]):
        assigned = False  # merge: back to the lowest-index target present (pre_exchange's rule)
    return group, assigned


__all__ += ["alpha_neighbour_lists", "update_group"]
