"""Seed-growing graph partition (SGGP, Section 3.3.1) as a per-agent, message-driven state machine.

Pure: no transport, no clock, no globals. One ``SggpAgent`` per agent and per new-target event;
the caller calls ``step`` once per synchronous round with the messages its neighbours broadcast
in the previous round, and broadcasts the returned outbox to all its neighbours. The same
object runs inside a Zenoh node (its outbox travels as one ``messages.SggpRound``) and,
through ``run_sggp``, inside the batch engine.

Rules (where the dissertation is vague, the choice is written here; ``reference.py`` implements
the same rules centrally):

* **Graph.** The protocol graph is the neighbour list passed at the agent's first step
  (a snapshot of the alpha-neighbours); later lists are ignored, and so are messages from
  agents not in the snapshot. Neighbour relations must be symmetric.
* **Step 1, border.** An agent with <= ``border_max`` (4) neighbours is a border agent.
* **Steps 2-3, seed election.** Every agent floods a candidacy key ``(rank, dist_m, id)``,
  ``rank`` = 0 for border agents, 1 for interior ones; the smallest key wins (so: the border
  agent closest to the target, ties by smaller id). Interior agents are candidates only so that
  a graph without border agents still elects a seed; any border agent beats them. The flood
  goes through all agents (border agents need not be adjacent), as an extinction wave with
  echoes (Tel, "Introduction to Distributed Algorithms", 7.3): an agent forwards a key only when
  it improves on the best it has seen, and acknowledges the wave it ends up in; only the winner's
  wave completes, so the winner knows it is the seed (SS) without a global clock.
* **Step 4, growth.** The seed broadcasts ``Grow(gen=0, theta_s)``; an agent hearing Grow for
  the first time is one generation further (BFS from the seed: all its fathers speak in the
  same round). Remark 2's roles, from the agent's view: *fathers* = neighbours of generation
  gen-1, *direct brothers* {DB} = neighbours of the same generation (their Grow tells), *sons* =
  the rest, generation gen+1 (|S| = |N| - |F| - |DB|). A son shared by several fathers is
  counted only by the father with priority {P} = the smallest id; the son names it in its own
  Grow (``pfather``), so every father knows which sons it counts. The counted-son relation is a
  BFS spanning tree of the component.
* **Counting number CN, exact stop.** Each agent sends its priority father the head count of its
  subtree per generation (``Count``); the seed then knows how many agents each generation holds
  and cuts: generations 0..G-1 join whole, and of generation G only the first k, where
  ``sum(gen < G) < theta_s <= sum(gen <= G)`` and ``k = theta_s - sum(gen < G)``. "First" is the
  counting order of Remark 2: the father with priority counts its sons first, in id order,
  then hands the running count to its next brother; recursively that is the lexicographic order
  of the id paths from the seed. ``Admit`` carries each son's share of the k down the tree;
  it doubles as the final "done" broadcast, so every agent learns whether it switched group.
* **Short component.** If the component holds fewer than theta_s agents, all join and every
  agent's ``short`` flag is set.

Corrected variants (``method``; the rules and why in reference.py and docs/claims.md C3.3):

* ``sggp_wait``: the seed of a component smaller than theta_s learns it from the counts and
  resigns: nobody joins (``Admit`` with cut 0 and ``short``), no seed is reported, every agent
  of it is ``short`` and waits (runtime.py: it joins its nearest new neighbour's group later).
* ``sggp_connected``: the same straggler rule; the counting convergecast carries the subtree's
  graph (``Topo``, each agent's id and its snapshot neighbours) instead of head counts, the seed
  picks the group with ``reference.connected_growth`` (each new member adjacent to the group,
  none splitting the rest) and ``Pick`` carries the members down the same tree.
  Same rounds as the counting, so the same bound.

Bound (lockstep rounds, all agents starting in round 0): with e the seed's eccentricity
(<= hop diameter D) and rounds indexed from 0, the winning wave reaches hop h in round h and
its echo is back at the seed by round 2e+1, where it broadcasts Grow; hop h speaks Grow in round
T+h, knows its sons by T+h+2, the counting numbers reach the seed by T+2e+1, and the Admit wave
reaches the last leaf e rounds later: rounds <= 5e + 3 <= 5D + 3 (``round_bound``, tight on
random graphs). An agent may start late (a few rounds after its neighbours) provided the
messages it was sent before are handed to its first step; the bound then grows by the delay.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum

from agent.partition.messages import (
    NO_ID, Admit, Cand, Count, Echo, Grow, Message, Pick, SggpRound, Topo, kind_name,
)
from agent.partition.reference import (
    PARTITION_METHODS, ReferenceResult, connected_growth, merge_assignment, merge_capacities, merge_choice,
    merge_reference, merge_table, random_selection, sggp_order, sggp_reference, target_distances,
)

__all__ = [
    "SggpAgent", "SggpEvent", "Phase", "SggpResult", "run_sggp", "round_bound",
    "BORDER_MAX_NEIGHBOURS",
    # messages and wire helpers
    "Cand", "Echo", "Grow", "Count", "Admit", "Topo", "Pick", "Message", "SggpRound", "PARTITION_METHODS",
    # central reference, baseline and merging
    "ReferenceResult", "sggp_order", "sggp_reference", "target_distances", "random_selection",
    "merge_table", "merge_capacities", "merge_assignment", "merge_choice", "merge_reference",
]

BORDER_MAX_NEIGHBOURS = 4
"""Step 1: an agent with at most this many neighbours is on the border of the alpha-lattice."""


def round_bound(eccentricity: int) -> int:
    """Rounds ``run_sggp`` needs at most when the seed's eccentricity (or the hop diameter) is this."""
    return 5 * eccentricity + 3


class Phase(Enum):
    ELECT = "elect"
    """Steps 1-3: flooding candidacies, waiting for echoes."""
    GROW = "grow"
    """Step 4: waiting for Grow from the seed side / for every neighbour's Grow."""
    COUNT = "count"
    """Waiting for the counting numbers of the counted sons."""
    ADMIT = "admit"
    """Counting number sent up; waiting for the decision from the priority father."""
    DONE = "done"


@dataclass(frozen=True)
class SggpEvent:
    """Something an agent's caller may act on (log, switch navigation term)."""

    kind: str
    """"elected": this agent is the seed; "decided": this agent knows whether it joins."""
    agent: int
    seed: int
    joined: bool = False
    short: bool = False


_Key = tuple[int, float, int]


class SggpAgent:
    """One agent's SGGP state machine for one new target."""

    def __init__(self, id: int, theta_s: int, *, border_max: int = BORDER_MAX_NEIGHBOURS,
                 method: str = "sggp") -> None:
        if theta_s < 0:
            raise ValueError(f"theta_s must be >= 0, got {theta_s}")
        if method not in PARTITION_METHODS:
            raise ValueError(f"unknown SGGP method {method!r}")
        self.method = method
        self.id = int(id)
        self.theta_s = int(theta_s)
        self.border_max = int(border_max)
        self.phase = Phase.ELECT
        self.nbrs: tuple[int, ...] | None = None
        """Protocol graph: neighbours at the first step, sorted."""
        self.is_border = False
        self.joined = False
        """Selected for the new group (valid once ``done``)."""
        self.short = False
        """The component was smaller than theta_s (all of it joined)."""
        self.seed_id = NO_ID
        self.is_seed = False
        self.gen = -1
        """Generation (hop distance from the seed)."""
        self.pfather = NO_ID
        self.rounds = 0
        """Rounds stepped until done (steps after done are not counted)."""
        self.sent = 0
        """Messages broadcast (one broadcast = one message)."""
        self.sent_by_kind: dict[str, int] = {}
        # election
        self._best: _Key | None = None
        self._parent = NO_ID
        self._waiting: set[int] = set()
        self._echoed = False
        # growth / counting
        self._nbr_gen: dict[int, int] = {}
        self._sons: list[int] = []
        self._son_counts: dict[int, tuple[int, ...]] = {}
        self._son_topo: dict[int, tuple[tuple[int, ...], ...]] = {}

    # ------------------------------------------------------------------ public
    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    def step(
        self,
        round_no: int,
        neighbours: Sequence[int],
        own_info: Mapping[str, float],
        inbox: Sequence[Message],
    ) -> tuple[list[Message], list[SggpEvent]]:
        """One synchronous round: read last round's messages, return (outbox, events).

        ``own_info["distance_m"]`` (distance to the new target [m]) is read at the first step;
        other keys are ignored. ``neighbours`` is read at the first step (the protocol graph).
        ``round_no`` is informational (the protocol is driven by messages only).
        """
        del round_no
        out: list[Message] = []
        events: list[SggpEvent] = []
        if self.phase is Phase.DONE:
            return out, events
        self.rounds += 1
        if self.nbrs is None:
            self._start(neighbours, float(own_info["distance_m"]), out)
        nbr_set = set(self.nbrs)
        inbox = [m for m in inbox if m.src in nbr_set]
        if self.phase is Phase.ELECT and any(isinstance(m, Grow) for m in inbox):
            self.phase = Phase.GROW  # the seed's wave completed, so mine is settled too
        if self.phase is Phase.ELECT:
            self._elect(inbox, out, events)
        if self.phase is not Phase.ELECT:
            self._grow(inbox, out, events)
        for m in out:
            self.sent += 1
            k = kind_name(m)
            self.sent_by_kind[k] = self.sent_by_kind.get(k, 0) + 1
        return out, events

    # ------------------------------------------------------------------ steps 1-3
    def _start(self, neighbours: Sequence[int], dist_m: float, out: list[Message]) -> None:
        self.nbrs = tuple(sorted({int(j) for j in neighbours if int(j) != self.id}))
        self.is_border = len(self.nbrs) <= self.border_max
        self._best = (0 if self.is_border else 1, dist_m, self.id)
        self._parent = NO_ID
        self._waiting = set(self.nbrs)
        out.append(Cand(self.id, self._best[0], dist_m, self.id, NO_ID))

    def _elect(self, inbox: Sequence[Message], out: list[Message], events: list[SggpEvent]) -> None:
        cands = [m for m in inbox if isinstance(m, Cand)]
        if cands:
            best_in = min((m.rank, m.dist_m, m.cand) for m in cands)
            if best_in < self._best:
                self._best = best_in
                self._parent = min(m.src for m in cands if (m.rank, m.dist_m, m.cand) == best_in)
                self._waiting = set(self.nbrs) - {self._parent}
                self._echoed = False
                out.append(Cand(self.id, best_in[0], best_in[1], best_in[2], self._parent))
        wave = self._best[2]
        for m in inbox:
            if isinstance(m, Cand) and m.cand == wave and m.src != self._parent and m.parent != self.id:
                self._waiting.discard(m.src)  # in my wave, not my child: accounted for
            elif isinstance(m, Echo) and m.cand == wave and m.dst == self.id:
                self._waiting.discard(m.src)  # my child's subtree is complete
        if self._waiting or self._echoed:
            return
        if self._parent == NO_ID:  # own wave complete: the whole component chose me
            self.is_seed = True
            self.seed_id = self.id
            self.gen = 0
            self.phase = Phase.GROW
            events.append(SggpEvent("elected", self.id, self.id))
            out.append(Grow(self.id, self.id, 0, NO_ID, self.theta_s))
        else:
            self._echoed = True
            out.append(Echo(self.id, wave, self._parent))

    # ------------------------------------------------------------------ step 4
    def _grow(self, inbox: Sequence[Message], out: list[Message], events: list[SggpEvent]) -> None:
        grows = [m for m in inbox if isinstance(m, Grow)]
        if self.gen < 0 and grows:  # first Grow heard: one generation below the speakers
            father_gen = min(m.gen for m in grows)
            fathers = [m.src for m in grows if m.gen == father_gen]
            self.seed_id = grows[0].seed
            self.gen = father_gen + 1
            self.pfather = min(fathers)  # {P}: smallest-id father counts me
            self.phase = Phase.GROW
            out.append(Grow(self.id, self.seed_id, self.gen, self.pfather, self.theta_s))
        for m in grows:
            self._nbr_gen[m.src] = m.gen
            if m.pfather == self.id:
                self._sons.append(m.src)
        for m in inbox:
            if isinstance(m, Count) and m.dst == self.id:
                self._son_counts[m.src] = m.counts
            elif isinstance(m, Topo) and m.dst == self.id:
                self._son_topo[m.src] = m.adj
        if self.phase is Phase.GROW and len(self._nbr_gen) == len(self.nbrs):
            self._sons.sort()  # every neighbour has spoken: fathers, {DB} and sons are known
            self.phase = Phase.COUNT
        if self.method == "sggp_connected":
            self._grow_connected(inbox, out, events)
            return
        if self.phase is Phase.COUNT and len(self._son_counts) == len(self._sons):
            counts = self._subtree_counts()
            if self.is_seed:
                self._decide_at_seed(counts, out, events)
            else:
                out.append(Count(self.id, self.pfather, counts))
                self.phase = Phase.ADMIT
        if self.phase is Phase.ADMIT:
            for m in inbox:
                if isinstance(m, Admit) and m.src == self.pfather:
                    share = dict(m.shares).get(self.id, 0)
                    self._finish(m.cut_gen, share, m.short, out, events)
                    break

    def _grow_connected(self, inbox: Sequence[Message], out: list[Message], events: list[SggpEvent]) -> None:
        """``sggp_connected``: the subtree's graph up the counting tree, the seed's pick down it."""
        if self.phase is Phase.COUNT and len(self._son_topo) == len(self._sons):
            adj = ((self.id, *self.nbrs),) + tuple(row for son in self._sons for row in self._son_topo[son])
            if self.is_seed:
                graph = {row[0]: sorted(row[1:]) for row in adj}
                comp = sorted(graph)
                if len(comp) < self.theta_s or any(j not in graph for js in graph.values() for j in js):
                    members: tuple[int, ...] = ()  # a straggler (or a broken report): nobody joins
                    self.is_seed = False
                else:
                    members = tuple(sorted(connected_growth(graph, comp, self.id, self.theta_s)))
                self._finish_pick(members, len(members) < self.theta_s, out, events)
            else:
                out.append(Topo(self.id, self.pfather, adj))
                self.phase = Phase.ADMIT
        if self.phase is Phase.ADMIT:
            for m in inbox:
                if isinstance(m, Pick) and m.src == self.pfather:
                    self._finish_pick(m.members, m.short, out, events)
                    break

    def _finish_pick(self, members: tuple[int, ...], short: bool, out: list[Message],
                     events: list[SggpEvent]) -> None:
        self.short = short
        self.joined = self.id in members
        if self._sons:
            out.append(Pick(self.id, self.seed_id, short, members))
        self.phase = Phase.DONE
        events.append(SggpEvent("decided", self.id, self.seed_id, self.joined, short))

    def _subtree_counts(self) -> tuple[int, ...]:
        depth = 1 + max((len(c) for c in self._son_counts.values()), default=0)
        counts = [1] + [0] * (depth - 1)
        for c in self._son_counts.values():
            for j, x in enumerate(c):
                counts[j + 1] += x
        return tuple(counts)

    def _decide_at_seed(self, counts: tuple[int, ...], out: list[Message], events: list[SggpEvent]) -> None:
        total = sum(counts)
        if total < self.theta_s and self.method != "sggp":
            cut, k, short = 0, 0, True  # a straggler component: the seed resigns, nobody joins
            self.is_seed = False
        elif total < self.theta_s:
            cut, k, short = len(counts), 0, True
        else:
            cut, below = 0, 0
            while below + counts[cut] < self.theta_s:
                below += counts[cut]
                cut += 1
            k, short = self.theta_s - below, False
        self._finish(cut, k, short, out, events)

    def _finish(self, cut: int, share: int, short: bool, out: list[Message], events: list[SggpEvent]) -> None:
        """Join or not, split ``share`` (members of generation ``cut`` in my subtree) among my sons."""
        self.short = short
        self.joined = self.gen < cut or (self.gen == cut and share >= 1)
        if self._sons:
            rel = cut - self.gen - 1  # the cut generation, counted from my sons
            left = share if self.gen < cut else 0
            shares = []
            for son in self._sons:
                c = self._son_counts[son]
                take = min(left, c[rel]) if 0 <= rel < len(c) else 0
                left -= take
                shares.append((son, take))
            out.append(Admit(self.id, self.seed_id, cut, short, tuple(shares)))
        self.phase = Phase.DONE
        events.append(SggpEvent("decided", self.id, self.seed_id, self.joined, short))


# ---------------------------------------------------------------------- driver


@dataclass(frozen=True)
class SggpResult:
    """Outcome of a synchronous all-agents run."""

    selected: frozenset[int]
    seed: int
    """Seed of the component with the best key (the only one on a connected graph)."""
    seeds: tuple[int, ...]
    """One seed per connected component, sorted."""
    rounds: int
    """Synchronous rounds until every agent is done (the first round counts 1)."""
    messages: int
    """Broadcasts sent (each reaches every neighbour of its sender)."""
    deliveries: int
    """Messages received, summed over receivers."""
    by_kind: dict[str, int] = field(default_factory=dict)
    short: bool = False
    """Some component had fewer than theta_s agents (all of it was selected)."""


def run_sggp(
    neighbours: Mapping[int, Sequence[int]],
    distances: Mapping[int, float],
    theta_s: int,
    max_rounds: int | None = None,
    *,
    border_max: int = BORDER_MAX_NEIGHBOURS,
    method: str = "sggp",
) -> SggpResult:
    """Step one ``SggpAgent`` per id synchronously, delivering each outbox to the sender's neighbours.

    Each connected component runs its own partition (its own seed, theta_s agents each; with a
    corrected ``method`` a component smaller than theta_s has no seed and selects nobody). Raises
    ValueError on an asymmetric neighbour relation and RuntimeError if the agents are not all
    done within ``max_rounds`` (default: ``round_bound(n - 1)``).
    """
    nbrs = {int(i): sorted({int(j) for j in js if int(j) != int(i)}) for i, js in neighbours.items()}
    for i, js in nbrs.items():
        for j in js:
            if i not in nbrs.get(j, ()):
                raise ValueError(f"neighbour relation is not symmetric: {j} in N({i}) but not {i} in N({j})")
    if max_rounds is None:
        max_rounds = round_bound(max(len(nbrs) - 1, 0))
    agents = {i: SggpAgent(i, theta_s, border_max=border_max, method=method) for i in sorted(nbrs)}
    inbox: dict[int, list[Message]] = {i: [] for i in agents}
    messages = deliveries = 0
    by_kind: dict[str, int] = {}
    rounds = 0
    while not all(a.done for a in agents.values()):
        if rounds >= max_rounds:
            stuck = sorted(i for i, a in agents.items() if not a.done)[:10]
            raise RuntimeError(f"SGGP not done after {max_rounds} rounds; e.g. agents {stuck} are not")
        nxt: dict[int, list[Message]] = {i: [] for i in agents}
        for i, agent in agents.items():
            out, _ = agent.step(rounds, nbrs[i], {"distance_m": float(distances[i])}, inbox[i])
            for m in out:
                messages += 1
                by_kind[kind_name(m)] = by_kind.get(kind_name(m), 0) + 1
                for j in nbrs[i]:
                    nxt[j].append(m)
                    deliveries += 1
        inbox = nxt
        rounds += 1
    seeds = tuple(sorted(i for i, a in agents.items() if a.is_seed))
    best_seed = min(seeds, key=lambda s: agents[s]._best) if seeds else NO_ID
    return SggpResult(
        selected=frozenset(i for i, a in agents.items() if a.joined),
        seed=best_seed,
        seeds=seeds,
        rounds=rounds,
        messages=messages,
        deliveries=deliveries,
        by_kind=by_kind,
        short=any(a.short for a in agents.values()),
    )
