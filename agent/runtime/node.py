"""The asyncio sensor node: obs in, neighbour exchange, protocol rounds, law, cmd out.

One ``Node`` is one agent. Several nodes may share one OS process and one Zenoh session
(``Host``), but each still talks to the others only through Zenoh key expressions.

In lockstep the host runs ONE tick plan (agent/tick.py) per tick with rows = its actors
(agent/runtime/hostplan.py), each actor still answering each exchange through Zenoh on its own
(``send_*``: it publishes its own message on ``nbr/<cell>/<id>/<channel>``; ``hear_*``: it
gathers its neighbours'), the answers stacked into the plan's multi-row reply (``stack_view``).
In realtime (or ``Host(shared_plan=False)``) each node runs the plan with itself as the only
row (``step``, ``_answer``).

Lockstep (docs/architecture.md, "How one message flows"): for every exchange, round by round, the node waits for the
messages of exactly the ids it expects (the link set for states and dense rounds, the
protocol's peers for sparse ones). A missing message is first asked for from the sender's
history queryable (``hist/<id>/<channel>/<tick>/<round>``) after ``recovery_after_s``; only if
that also fails by ``round_deadline_s`` is the neighbour dropped for that round, and counted.
A neighbour whose liveliness token vanished is dropped at once.

Realtime: the node acts on each ``obs`` with the freshest neighbour states no older than
``stale_ticks``, and in each round with the newest round message it has, never waiting.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from pathlib import Path
from collections import Counter, OrderedDict
from dataclasses import dataclass
from typing import Any, Callable, Literal, Protocol

import numpy as np

from agent import protocol as proto
from agent.control.decide import DecideConfig, Sensed, global_com
from agent.core.graph import Edges
from agent.control.flocking import local_com
from agent.laws import get_law
from agent.control.target_info import TargetBeliefs
from agent.core.delay import delays, source_ticks
from agent.exchange import DenseRound, Exchange, Neighbourhood, SparseRound, States
from agent.partition.runtime import PartitionConfig
from agent.tick import Rows, Sensing, plan, run_async
from agent.runtime.transport import Transport, Wake
from agent.learning.predator import learned_memory
from agent.mapping.params import CellObs

__all__ = ["NodeSettings", "Node", "HandshakeMismatch", "Heard", "stack_view", "ROUTE_CACHE_MAX"]

log = logging.getLogger("swarm.node")

HISTORY_TICKS = 32
"""How many ticks of sent messages a node keeps for recovery queries."""
HISTORY_MAX = 4096
"""Upper bound on the messages in the history ring (many rounds per tick)."""
ROUTE_CACHE_MAX = 65536
"""Keys whose channel the host remembers (a key is one sender in one cell on one channel)."""


@dataclass(frozen=True)
class NodeSettings:
    run: str
    id: int
    n_agents: int
    dim: int
    decide: DecideConfig
    needs_global_com: bool
    cell_side_m: float
    """Side of a spatial cell of ``nbr/<cell>/...`` (>= comm range)."""
    listen_radius_m: float
    """Subscribe to every cell within this distance (comm range plus a margin)."""
    clock: Literal["lockstep", "realtime"] = "lockstep"
    comm_range_m: float = float("inf")
    """Realtime: neighbours are the agents heard recently within this range."""
    recovery_after_s: float = 1.0
    round_deadline_s: float = 10.0
    belief_every: int = 10
    n_targets: int = 1
    partition: PartitionConfig = PartitionConfig()
    stale_ticks: int = 5
    n_predators: int = 0
    """Predators in the scenario (Chapter 5): the size of the node's predator table."""
    q_table: object | None = None
    save_q: str | None = None
    """Directory where the node writes its learned table (``agent-<id>.npy``) when it stops."""
    """Chapter 5: a learned (S, A) Q table the node starts from (``swarm-agent --q-table``)."""
    message_loss: object | None = None
    """Realtime: an ``agent.core.radio.MessageLoss`` applied to inbound neighbour messages (None: none)."""
    config_hash: str = ""
    """Hash of the agent config this node runs (``agent.config.config_hash``), checked against the
    world's at the start-up handshake."""
    config_fields: dict | None = None
    """That config key by key (``agent.config.config_fields``): a mismatch names the keys that differ."""


@dataclass(frozen=True)
class Heard:
    """What one actor heard in a ``States`` exchange."""

    obs: proto.Obs
    nbrs: list[proto.State]
    """Its neighbours' states, in id order."""
    age: np.ndarray | None
    """(len(nbrs),) how many ticks old each is (None: all of this tick)."""
    gcom: tuple[np.ndarray, np.ndarray] | None
    """Its global CoM (when ``everyone`` was asked)."""


def stack_view(ex: States, ids: list[int], heard: list[Heard]) -> Neighbourhood:
    """The ``States`` reply of the actors ``ids`` (one row each, in order) from what each heard:
    their own rows first, then each actor's neighbours as a block of its own, in id order, the
    actor's edges pointing at its block (one actor: the star view [self, neighbours by id])."""
    n, dim = len(heard), ex.q.shape[1]
    counts = [len(h.nbrs) for h in heard]
    nbrs = [m for h in heard for m in h.nbrs]
    rows = TargetBeliefs.empty(n + len(nbrs), dim)
    sent = ex.sent
    rows.pos_m[:n], rows.vel_mps[:n] = sent.pos_m, sent.vel_mps
    rows.stamp[:n], rows.source[:n], rows.target[:n] = sent.stamp, sent.source, sent.target
    for r, m in enumerate(nbrs, start=n):
        if m.target is not None:
            rows.pos_m[r], rows.vel_mps[r] = m.target.pos_m, m.target.vel_mps
            rows.stamp[r], rows.source[r], rows.target[r] = m.target.stamp_tick, m.target.source, m.target.target
    if n == 1:
        edges = Edges.star(counts[0])
    else:
        edges = Edges(np.repeat(np.arange(n, dtype=np.intp), counts), np.arange(n, n + len(nbrs), dtype=np.intp))
    ages = [h.age for h in heard]
    age = None
    if any(a is not None for a in ages):
        age = np.concatenate([np.zeros(n, dtype=np.int64)]
                             + [a if a is not None else np.zeros(c, dtype=np.int64) for a, c in zip(ages, counts)])
    gcom = heard[0].gcom
    if n > 1 and gcom is not None and not all(np.array_equal(h.gcom[0], gcom[0]) and np.array_equal(h.gcom[1], gcom[1])
                                              for h in heard):
        gcom = (np.array([h.gcom[0] for h in heard]), np.array([h.gcom[1] for h in heard]))  # one CoM per row
    return Neighbourhood(
        ids=np.array(ids + [m.id for m in nbrs], dtype=np.int64),
        q=np.array([h.obs.pos_m for h in heard] + [m.pos_m for m in nbrs], dtype=float),
        p=np.array([h.obs.vel_mps for h in heard] + [m.vel_mps for m in nbrs], dtype=float),
        sent=rows, edges=edges, global_com=gcom, age_ticks=age)


class HandshakeMismatch(RuntimeError):
    """The world runs another scenario or protocol version than this node: the node refuses to run."""


class HostSide(Protocol):
    """What a node uses of the process that holds it (host.py ``Host``): its session, the cells it
    listens to, the agents alive, the wake-up of the shared plan. A Protocol, so node.py never
    imports host.py (host -> hostplan -> node)."""

    tr: Transport
    alive: set[int]
    obs_wake: Wake

    def hold_cell(self, cell: tuple[int, ...], node: "Node") -> None: ...

    def release_cell(self, cell: tuple[int, ...], node: "Node") -> None: ...


class Node:
    def __init__(self, host: HostSide, s: NodeSettings, clock: Callable[[], float] = time.monotonic) -> None:
        self.host = host
        self.tr: Transport = host.tr
        self.s = s
        self.clock = clock
        self.drops = proto.DropCounter()
        self.sent: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.recovered = 0
        self.deadline_drops = 0
        self.dead_drops = 0
        self.tick = -2
        self._cmd_key = proto.cmd_key(s.run, s.id)
        """Built (and checked) once: the tick's cmd goes to it."""
        self._last_obs_tick = -2
        self._id = s.id
        self._lockstep = s.clock == "lockstep"
        self.episode = -1
        """The learning episode of the last tick this node ran (-1: none yet)."""
        self._delayed = s.decide.delay_ticks + s.decide.delay_jitter_ticks
        """Lockstep radio delay: neighbour states of up to this many ticks ago are kept and used."""
        self._first_tick = 0
        """The run's (or learning episode's) first tick: a delayed state is never older."""
        self.rows = Rows.start(np.array([s.id]), s.dim, s.partition)
        self.row = 0
        """This node's row of ``rows`` (a host's shared plan rows put several nodes in one Rows)."""
        if s.q_table is not None:
            self._seed_q_table(np.asarray(s.q_table, dtype=float))
        self._inbox: dict[tuple[str, int, int], dict[int, proto.Msg]] = {}
        """(channel, tick, round) -> sender id -> message."""
        self._latest: dict[int, proto.State] = {}
        self._latest_round: dict[tuple[str, int], proto.RoundMsg] = {}
        """(channel, sender) -> its newest round message (realtime)."""
        self._history: OrderedDict[tuple[str, int, int], bytes] = OrderedDict()
        self._history_lock = threading.Lock()
        """The ring is filled on the loop and read by the queryable on a Zenoh thread."""
        self.nbr_ids: list[int] = []
        """The ids this tick's view holds besides this node (the link set heard)."""
        self.wake = Wake()
        self._waits: dict[tuple[str, int, int], set[int]] = {}
        """(channel, tick, round) a ``gather`` waits on -> the ids still missing (``_file`` wakes it
        when the last comes; a liveliness loss wakes it too, to drop a dead sender at once)."""
        self._cells_held: set[tuple[int, ...]] = set()
        self._span: tuple[int, ...] | None = None
        """The corner cells of the two boxes ``_update_cells`` last computed (None: never)."""
        self._known = range(s.n_agents)
        self.obs_queue: asyncio.Queue[proto.Obs | None] = asyncio.Queue(maxsize=64)
        self.refused = ""
        """Why this node refused to run at the handshake ("" while it runs)."""
        self._keys: dict[tuple[tuple[int, ...], str], str] = {}
        """(cell, channel) -> the key this node publishes on there."""

    def _seed_q_table(self, table: np.ndarray) -> None:
        """Start the learning law from a trained table (its per-episode state starts afresh)."""

        self.rows.memory["predator_avoidance"] = learned_memory(table[None], self.s.dim, self.s.decide.learning,
                                                                self.s.n_agents)

    # ------------------------------------------------------------------ wiring
    def start(self) -> None:
        s = self.s
        self.tr.subscribe(proto.obs_key(s.run, s.id), self._on_obs)
        self.tr.queryable(proto.hist_queryable(s.run, s.id), self._serve_history)
        self.tr.declare_token(proto.alive_key(s.run, s.id))

    def _on_obs(self, key: str, payload: bytes) -> None:
        msg = proto.decode("obs", payload, self.drops, known_ids=self._known, dim=self.s.dim,
                           expect_tick=lambda t: t > self._last_obs_tick, key_id=self.s.id)
        if msg is None:
            return
        self.received["obs"] += 1
        self._last_obs_tick = msg.tick
        if self.obs_queue.full():
            # Lockstep never gets here (one obs per tick); a slow realtime node acts on the newest.
            self.obs_queue.get_nowait()
            self.drops.add("obs", "overflow")
        self.obs_queue.put_nowait(msg)
        self.host.obs_wake.set()

    def file(self, channel: str, msg: proto.Msg) -> None:
        # The hot path of a packed process: every message of a cell, once per actor listening to it.
        if msg.id == self._id:
            return
        tick = msg.tick
        if tick > (max(self.tick, self._last_obs_tick) + 1 if self._lockstep else self._horizon()):
            self.drops.add(channel, "future_tick")
            return
        if tick < self.tick - 1 - (self._delayed if channel == "state" else 0):
            self.drops.add(channel, "late")
            return
        if not self._lockstep and self._radio_lost(channel, msg):
            self.drops.add(channel, "radio_loss")
            return
        self.received[channel] += 1
        is_round = isinstance(msg, proto.RoundMsg)
        slot = (channel, tick, msg.round if is_round else 0)
        box = self._inbox.get(slot)
        if box is None:
            box = self._inbox[slot] = {}
        box[msg.id] = msg
        want = self._waits.get(slot)
        if want is not None and msg.id in want:  # wake a gather once all it waits for is in, not per message
            want.discard(msg.id)
            if not want:
                self.wake.set()
        if not self._lockstep:  # the newest of each sender: what realtime acts on
            if is_round:
                prev = self._latest_round.get((channel, msg.id))
                if prev is None or (prev.tick, prev.round) <= (tick, msg.round):
                    self._latest_round[(channel, msg.id)] = msg
            elif isinstance(msg, proto.State):
                prev = self._latest.get(msg.id)
                if prev is None or prev.tick <= tick:
                    self._latest[msg.id] = msg

    def _horizon(self) -> float:
        """The newest tick a neighbour message may have: lockstep, one past this node's newest
        obs (the world sends tick k + 1 only after every command of k); realtime, ``stale_ticks``
        past it (clocks of different machines differ a little), unbounded before the first obs."""
        ref = max(self.tick, self._last_obs_tick)
        if self.s.clock == "lockstep":
            return ref + 1
        return ref + self.s.stale_ticks if ref >= 0 else float("inf")

    def _radio_lost(self, channel: str, msg: proto.Msg) -> bool:
        """Realtime only: the radio model's loss and partitions (lockstep: the world's link set)."""
        loss = self.s.message_loss
        if loss is None or self.s.clock != "realtime" or channel == "all":
            return False
        pos = getattr(msg, "pos_m", None)
        if pos is None:
            last = self._latest.get(msg.id)
            pos = last.pos_m if last is not None else None
        return pos is not None and loss.drop(msg.id, pos, msg.tick)

    def _serve_history(self, key: str) -> bytes | None:
        """Zenoh thread: answer ``hist/<id>/<channel>/<tick>/<round>`` from the in-memory ring."""
        parsed = proto.parse_hist_key(key)
        if parsed is None:
            return None
        with self._history_lock:
            return self._history.get(parsed)

    def _remember(self, channel: str, tick: int, rnd: int, payload: bytes) -> None:
        with self._history_lock:
            self._history[(channel, tick, rnd)] = payload
            while len(self._history) > HISTORY_MAX or (
                    self._history and next(iter(self._history))[1] < tick - HISTORY_TICKS):
                self._history.popitem(last=False)

    def _update_cells(self, pos: list[float]) -> None:
        """Subscribe to every cell within listen radius, before neighbours need it."""
        # Both boxes below depend on pos only through their corner cells: unchanged corners, nothing to do.
        r, side = self.s.listen_radius_m, self.s.cell_side_m
        span = (*(int((x - r) // side) for x in pos), *(int((x + r) // side) for x in pos),
                *(int((x - (r + side)) // side) for x in pos), *(int((x + (r + side)) // side) for x in pos))
        if span == self._span:
            return
        self._span = span
        want = proto.cells_covering(pos, self.s.listen_radius_m, self.s.cell_side_m)
        for cell in want - self._cells_held:
            self.host.hold_cell(cell, self)
        self._cells_held |= want
        # Hysteresis: let go of a cell only once it is well outside the radius.
        keep = proto.cells_covering(pos, self.s.listen_radius_m + self.s.cell_side_m, self.s.cell_side_m)
        for cell in [c for c in self._cells_held if c not in keep]:
            self._cells_held.discard(cell)
            self.host.release_cell(cell, self)

    def _publish(self, channel: str, tick: int, rnd: int, msg: proto.Msg, pos: list[float]) -> bytes:
        payload = proto.encode(msg)
        self._remember(channel, tick, rnd, payload)
        cell = proto.cell_of(pos, self.s.cell_side_m)
        key = self._keys.get((cell, channel))
        if key is None:  # built (and checked) once per cell and channel, not per message
            if len(self._keys) >= ROUTE_CACHE_MAX:
                self._keys.clear()
            key = self._keys[(cell, channel)] = proto.nbr_key(self.s.run, cell, self.s.id, channel)
        self.tr.put(key, payload)
        self.sent[channel] += 1
        return payload

    # ------------------------------------------------------------------ rounds
    async def _recover(self, channel: str, tick: int, rnd: int, j: int) -> None:
        src = "state" if channel == "all" else channel
        decoder = proto.round_channel(src)
        if decoder is None:
            return
        try:
            replies = await self.tr.get(proto.hist_key(self.s.run, j, src, tick, rnd), timeout_s=1.0)
        except Exception as exc:  # a failed query is just no reply
            log.debug("recovery query failed: %s", exc)
            return
        for _, payload in replies:
            msg = decoder.decode(payload, self.drops, known_ids=self._known, count_as=channel,
                                 dim=self.s.dim, key_id=j)
            if msg is not None and msg.id == j and msg.tick == tick \
                    and (msg.round if isinstance(msg, proto.RoundMsg) else 0) == rnd:
                if j not in self._inbox.get((channel, tick, rnd), {}):
                    self.recovered += 1
                self.file(channel, msg)

    async def gather(self, channel: str, tick: int, expected: list[int], rnd: int = 0) -> dict[int, proto.Msg]:
        """Wait for the (``tick``, ``rnd``) messages of exactly ``expected`` on ``channel`` (a round).

        Never hangs: dead senders are dropped at once, silent ones are asked for from their
        history queryable (again every ``recovery_after_s``: a sender still busy with an earlier
        round has nothing to give yet), and whoever is still missing at the deadline is dropped.
        """
        start = self.clock()
        asked: dict[int, tuple[float, asyncio.Task]] = {}
        dropped: set[int] = set()
        slot = (channel, tick, rnd)
        every = self.s.recovery_after_s
        try:
            while True:
                box = self._inbox.get(slot, {})
                missing = [j for j in expected if j not in box and j not in dropped]
                for j in missing:
                    if j not in self.host.alive:
                        dropped.add(j)
                        self.dead_drops += 1
                missing = [j for j in missing if j not in dropped]
                if not missing:
                    return {j: box[j] for j in expected if j in box}
                now = self.clock()
                elapsed = now - start
                if elapsed >= self.s.round_deadline_s:
                    self.deadline_drops += len(missing)
                    self.drops.add(channel, "deadline")
                    log.warning("node %d tick %d round %d: %s from %s missing at the deadline",
                                self.s.id, tick, rnd, channel, missing)
                    return {j: box[j] for j in expected if j in box}
                if elapsed >= every:
                    for j in missing:
                        last = asked.get(j)
                        if last is None or (last[1].done() and now - last[0] >= every):
                            asked[j] = (now, asyncio.create_task(self._recover(channel, tick, rnd, j)))
                    wait = min(every, self.s.round_deadline_s - elapsed)
                else:
                    wait = every - elapsed
                self._waits[slot] = set(missing)
                await self.wake.wait(min(wait, 0.5))
        finally:
            self._waits.pop(slot, None)
            for _, t in asked.values():
                t.cancel()

    # ------------------------------------------------------------------ answering the tick plan
    def _seen(self, seen: list[proto.TargetSeen], count: int) -> Sensed:
        """One row of a sensed table (targets or predators) from the obs list; indices outside
        0..count-1 are ignored."""
        mask = np.zeros((1, count), dtype=bool)
        pos = np.zeros((1, count, self.s.dim))
        vel = np.zeros((1, count, self.s.dim))
        for one in seen:
            if 0 <= one.target < count:
                mask[0, one.target] = True
                pos[0, one.target] = one.pos_m
                vel[0, one.target] = one.vel_mps
        return Sensed(mask, pos, vel)

    def _sensing(self, obs: proto.Obs) -> Sensing:
        s = self.s
        dim = s.dim
        if obs.obstacles:
            centers = np.array([o.center_m for o in obs.obstacles], dtype=float)
            radii = np.array([o.radius_m for o in obs.obstacles], dtype=float)
        else:
            centers, radii = np.zeros((0, dim)), np.zeros(0)
        predators = self._seen(obs.predators, s.n_predators) if s.n_predators else None
        cells = None
        if s.decide.grid is not None:  # Chapter 6: this agent's cell measurements
            cells = CellObs.from_wire(obs.cells, s.decide.grid.n_cells)
        return Sensing(obs.tick, np.array([obs.pos_m], dtype=float), np.array([obs.vel_mps], dtype=float),
                       self._seen(obs.targets, s.n_targets), centers, radii, predators, obs.episode, cells)

    @staticmethod
    def _estimate(b: TargetBeliefs, row: int = 0) -> proto.TargetEstimate | None:
        if not b.known[row]:
            return None
        return proto.TargetEstimate(int(b.target[row]), b.pos_m[row].tolist(), b.vel_mps[row].tolist(),
                                    int(b.stamp[row]), int(b.source[row]))

    def _com_with_self(self, obs: proto.Obs, others: dict[int, proto.State]) -> tuple[np.ndarray, np.ndarray]:
        """(2.41) over own state and ``others``, rows in id order (as the batch engine sums them)."""
        states = {j: (m.pos_m, m.vel_mps) for j, m in others.items()}
        states[self.s.id] = (obs.pos_m, obs.vel_mps)
        order = sorted(states)
        q = np.array([states[j][0] for j in order], dtype=float)
        p = np.array([states[j][1] for j in order], dtype=float)
        return global_com(q, p)

    def send_state(self, ex: States, row: int, obs: proto.Obs) -> None:
        """Publish row ``row`` of ``ex`` (this node's state and estimate) for tick ``obs.tick``."""
        s, k = self.s, obs.tick
        state = proto.State(k, s.id, obs.pos_m, obs.vel_mps, self._estimate(ex.sent, row))
        payload = self._publish("state", k, 0, state, obs.pos_m)
        if ex.everyone:
            self.tr.put(proto.all_key(s.run, s.id, "state"), payload)
            self.sent["all"] += 1

    async def hear_states(self, everyone: bool, obs: proto.Obs) -> Heard:
        """The neighbour states this node uses at tick ``obs.tick`` (sets ``nbr_ids``)."""
        s, k = self.s, obs.tick
        gcom = None
        age = None
        if s.clock == "lockstep" and self._delayed:
            links = sorted(obs.links)
            d = s.decide
            src = source_ticks(k, delays(d.seed, [s.id] * len(links), links, k, d.delay_ticks, d.delay_jitter_ticks),
                               self._first_tick)
            got = {}
            for t in np.unique(src).tolist():
                got.update(await self.gather("state", t, [j for j, st in zip(links, src.tolist()) if st == t]))
            nbrs = [got[j] for j in sorted(got)]
            age = np.array([k - m.tick for m in nbrs], dtype=np.int64)
            if everyone:
                others = sorted(j for j in self.host.alive if j != s.id)
                gcom = self._com_with_self(obs, await self.gather("all", k, others))
        elif s.clock == "lockstep":
            got = await self.gather("state", k, sorted(obs.links))
            nbrs = [got[j] for j in sorted(got)]
            if everyone:
                others = sorted(j for j in self.host.alive if j != s.id)
                gcom = self._com_with_self(obs, await self.gather("all", k, others))
        else:
            here = np.asarray(obs.pos_m)
            nbrs = [m for j, m in sorted(self._latest.items())
                    if m.tick >= k - s.stale_ticks and np.linalg.norm(np.asarray(m.pos_m) - here) <= s.comm_range_m]
            if everyone:
                gcom = self._com_with_self(obs, {j: m for j, m in self._latest.items()
                                                 if m.tick >= k - s.stale_ticks})
            age = np.array([max(0, k - m.tick) for m in nbrs], dtype=np.int64)
        self.nbr_ids = [m.id for m in nbrs]
        return Heard(obs, nbrs, age, gcom)

    def has(self, channel: str, tick: int, expected: list[int], rnd: int = 0) -> bool:
        """Whether every message ``gather`` would wait for is in already (it then returns at once)."""
        box = self._inbox.get((channel, tick, rnd))
        if box is None:
            return not expected
        return all(j in box for j in expected)

    def has_states(self, everyone: bool, obs: proto.Obs) -> bool:
        """``has`` for ``hear_states`` (lockstep without radio delay; otherwise: False)."""
        if self.s.clock != "lockstep" or self._delayed:
            return False
        if everyone and not self.has("all", obs.tick, [j for j in self.host.alive if j != self.s.id]):
            return False
        return self.has("state", obs.tick, obs.links)

    async def _states(self, ex: States, obs: proto.Obs) -> Neighbourhood:
        self.send_state(ex, 0, obs)
        return stack_view(ex, [self.s.id], [await self.hear_states(ex.everyone, obs)])

    def send_dense(self, ex: DenseRound, row: int, obs: proto.Obs) -> None:
        k = obs.tick
        self._publish(ex.channel, k, ex.round, ex.type(k, self.s.id, ex.round, ex.values[row].tolist()), obs.pos_m)

    async def hear_dense(self, ex: DenseRound, obs: proto.Obs) -> dict[int, Any]:
        """This node's neighbours' values of the round (the ids of ``nbr_ids`` it has)."""
        k = obs.tick
        if self.s.clock == "lockstep":
            return await self.gather(ex.channel, k, self.nbr_ids, ex.round)
        fresh = k - self.s.stale_ticks
        return {j: m for j in self.nbr_ids
                if (m := self._latest_round.get((ex.channel, j))) is not None and m.tick >= fresh}

    def dense_rows(self, ex: DenseRound, own: np.ndarray, got: dict[int, Any]) -> list[np.ndarray]:
        """One reply row per neighbour of ``nbr_ids`` (a missing or wrong-width one: ``own``)."""
        width = len(own)
        rows = []
        for j in self.nbr_ids:
            msg = got.get(j)
            if msg is not None and len(msg.values) != width:
                self.drops.add(ex.channel, "wrong_dim")
                msg = None
            rows.append(np.asarray(msg.values, dtype=float) if msg is not None else own)
        return rows

    async def _dense(self, ex: DenseRound, obs: proto.Obs) -> np.ndarray:
        self.send_dense(ex, 0, obs)
        own = ex.values[0]
        return np.array([own] + self.dense_rows(ex, own, await self.hear_dense(ex, obs)), dtype=float)

    def send_sparse(self, ex: SparseRound, row: int, obs: proto.Obs) -> None:
        if ex.out[row] is not None:
            self._publish(ex.channel, obs.tick, ex.round, ex.out[row], obs.pos_m)

    async def hear_sparse(self, ex: SparseRound, row: int, obs: proto.Obs) -> dict[int, Any]:
        want = ex.expect[row]
        if want is None:
            return {}
        if self.s.clock == "lockstep":
            return await self.gather(ex.channel, obs.tick, want, ex.round)
        box = self._inbox.get((ex.channel, obs.tick, ex.round), {})
        return {j: box[j] for j in want if j in box}

    async def _sparse(self, ex: SparseRound, obs: proto.Obs) -> list[dict[int, Any]]:
        self.send_sparse(ex, 0, obs)
        return [await self.hear_sparse(ex, 0, obs)]

    async def _answer(self, ex: Exchange, obs: proto.Obs) -> Any:
        match ex:
            case States():
                return await self._states(ex, obs)
            case DenseRound():
                return await self._dense(ex, obs)
            case SparseRound():
                return await self._sparse(ex, obs)
        raise TypeError(f"not an exchange: {ex!r}")

    # ------------------------------------------------------------------ tick
    async def step(self, obs: proto.Obs) -> None:
        """One tick of this node alone: its own one-row plan (realtime, or ``Host(shared_plan=False)``)."""
        if self.begin(obs):
            await self.run_plan(obs)

    async def run_plan(self, obs: proto.Obs) -> None:
        """This node's own one-row tick plan for ``obs`` (after ``begin``)."""
        decision = await run_async(plan(self.s.decide, self.rows, self._sensing(obs)), lambda ex: self._answer(ex, obs))
        view = decision.view
        com_q = local_com(view.q, view.p, view.edges, 1, self.s.decide.params)[0][0] \
            if obs.tick % self.s.belief_every == 0 else None
        self.finish(obs.tick, decision.u[0], decision.law, com_q, len(view.ids) - 1)

    def begin(self, obs: proto.Obs) -> bool:
        """The start of tick ``obs.tick``: cells, the radio model's own position, and the start-up
        handshake (answered here). True when the tick's plan is to run."""
        s = self.s
        k = self.tick = obs.tick
        self._update_cells(obs.pos_m)
        if s.message_loss is not None:
            s.message_loss.own_pos = np.asarray(obs.pos_m, dtype=float)
        if k < 0 or obs.handshake:
            # A run's or an episode's start-up handshake: the subscriptions are declared before
            # this ack leaves; the stats before it report the episode that just ended.
            if error := proto.handshake_mismatch(obs.config_hash, obs.protocol, s.config_hash,
                                                 proto.PROTOCOL_VERSION, obs.config, s.config_fields, "at the world"):
                # Tell the world why (its error names this node and, from our config, the keys
                # that differ), ack so it need not wait, and stop. The CLI prints the one line.
                self.tr.put(proto.stats_key(s.run, s.id), proto.encode(self.stats(error, s.config_fields or {})))
                self.tr.put(proto.cmd_key(s.run, s.id), proto.encode(proto.Cmd(k, s.id, [0.0] * s.dim)))
                self.refused = f"agent {s.id}: {error}"
                return False
            self.tr.put(proto.stats_key(s.run, s.id), proto.encode(self.stats()))
            self.tr.put(proto.cmd_key(s.run, s.id), proto.encode(proto.Cmd(k, s.id, [0.0] * s.dim)))
            self._first_tick = k + 1
            return False
        self.episode = obs.episode
        return True

    def finish(self, k: int, u: np.ndarray, law: str, com_q: np.ndarray | None, n_nbrs: int) -> None:
        """The end of tick ``k``: this node's row ``u`` of the plan's command out (zeros if it is not
        finite), its belief every ``belief_every`` ticks (``com_q``: its local CoM then)."""
        s = self.s
        if not (np.abs(u) <= proto.MAX_ABS_PHYS).all():  # NaN fails too; never sent, nobody would take it
            self.drops.add("cmd", "invalid_output")
            log.warning("node %d tick %d: the law gave a non-finite or out-of-bounds command %s; sending zeros",
                        s.id, k, u)
            u = np.zeros_like(u)
        cmd = proto.Cmd(k, s.id, u.tolist(), int(self.rows.group[self.row]))
        cmd_payload = proto.encode(cmd)
        self._remember("cmd", k, 0, cmd_payload)
        self.tr.put(self._cmd_key, cmd_payload)
        self.sent["cmd"] += 1
        if com_q is not None:
            self._publish_belief(k, law, com_q, n_nbrs)
        for key in [key for key in self._inbox if key[1] < k - 1 - (self._delayed if key[0] == "state" else 0)]:
            del self._inbox[key]

    def _publish_belief(self, k: int, law: str, com_q: np.ndarray, n_nbrs: int) -> None:
        s, r = self.s, self.row
        extra = {"recovered": float(self.recovered), "deadline_drops": float(self.deadline_drops),
                 "group": float(self.rows.group[r])}
        extra.update(get_law(law).belief(self.rows.memory.get(law), r))
        self.tr.put(proto.belief_key(s.run, s.id), proto.encode(proto.Belief(
            k, s.id, com_q.tolist(), n_nbrs, self._estimate(self.rows.beliefs, r), self.drops.total, extra)))

    def stats(self, error: str = "", config: dict | None = None) -> proto.Stats:
        return proto.Stats(
            id=self.s.id, sent=dict(self.sent), received=dict(self.received),
            dropped={f"{c}:{r}": v for c, per in self.drops.by_reason.items() for r, v in per.items()},
            recovered=self.recovered, deadline_drops=self.deadline_drops, dead_drops=self.dead_drops,
            partition=self._partition_counts(), episode=self.episode,
            law={k: v for name, mem in self.rows.memory.items() for k, v in get_law(name).belief(mem, self.row).items()},
            config_hash=self.s.config_hash, protocol=proto.PROTOCOL_VERSION, error=error, config=config or {},
        )

    def exit_line(self) -> str:
        """What the node says when its run ends normally, so a person at the robot knows it
        finished: 'agent 3 finished run 'lab1': 2500 ticks, 10,004 messages sent, 24,917
        received, 0 dropped'."""
        ticks = self.tick + 1 if self.tick >= 0 else 0
        return (f"agent {self.s.id} finished run {self.s.run!r}: {ticks:,} ticks, {sum(self.sent.values()):,} "
                f"messages sent, {sum(self.received.values()):,} received, {self.drops.total:,} dropped")

    def _partition_counts(self) -> dict[str, int]:
        if not self.rows.partitioners:
            return {}
        part = self.rows.partitioners[self.row]
        agent = part.agent
        return {"events": part.events_started, "rounds": part.rounds,
                "messages": part.messages,
                "joined": int(bool(part.joined_events)), "seed": int(bool(agent is not None and agent.is_seed)),
                "rejected": part.rejected}

    def stop(self) -> None:
        if self.obs_queue.full():
            self.obs_queue.get_nowait()
        self.obs_queue.put_nowait(None)
        self.host.obs_wake.set()

    async def run(self) -> None:
        while (obs := await self.obs_queue.get()) is not None:
            await self.step(obs)
            if self.refused:
                return
        self.close()

    def close(self) -> None:
        """At the stop: the final stats, and the learned table when asked to save it."""
        self.tr.put(proto.stats_key(self.s.run, self.s.id), proto.encode(self.stats()))
        if self.s.save_q is not None:
            self.save_q_table(self.s.save_q)

    def save_q_table(self, folder: str) -> None:
        """Write the learned table as ``folder/agent-<id>.npy`` (``swarm-agent --q-table`` reads it)."""
        mem = self.rows.memory.get("predator_avoidance")
        if mem is None:
            log.warning("--save-q: agent %d has no learned table (law %s)", self.s.id, self.s.decide.law)
            return
        path = Path(folder)
        path.mkdir(parents=True, exist_ok=True)
        np.save(path / f"agent-{self.s.id}.npy", mem.q[self.row])
