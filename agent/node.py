"""The asyncio sensor node: obs in, neighbour exchange, protocol rounds, law, cmd out.

One ``Node`` is one agent. Several nodes may share one OS process and one Zenoh session
(``Host``), but each still talks to the others only through Zenoh key expressions.

Lockstep (DESIGN.md section 3): on ``obs`` of tick k the node broadcasts its state on
``nbr/<cell>/<id>/state`` and waits for the states of exactly the ids in its link set.
A missing message is first asked for from the sender's history queryable
(``hist/<id>/<channel>/<tick>``) after ``recovery_after_s``; only if that also fails by
``round_deadline_s`` is the neighbour dropped for the tick, and counted. A neighbour whose
liveliness token vanished is dropped at once.

Realtime: the node acts on each ``obs`` with the freshest neighbour states no older than
``stale_ticks``, never waiting.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, field, replace
from typing import Callable, Literal

import numpy as np

from agent import protocol as proto
from agent.control.decide import DecideConfig, Sensed, View, decide, global_com, pre_exchange, round_values
from agent.control.flocking import Edges, local_com
from agent.control.registry import NEEDS_GLOBAL_COM
from agent.partition.runtime import CHANNEL as PARTITION_CHANNEL
from agent.partition.runtime import PartitionConfig, Partitioner, alpha_neighbour_lists, update_group
from agent.control.target_info import TargetBeliefs
from agent.transport import Transport

__all__ = ["NodeSettings", "Node", "Host", "run_host"]

log = logging.getLogger("swarm.node")

HISTORY_TICKS = 32
"""How many ticks of sent messages a node keeps for recovery queries."""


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
    message_loss: object | None = None
    """Realtime: an ``agent.core.radio.MessageLoss`` applied to inbound neighbour messages (None: none)."""


@dataclass
class _Gather:
    """Per-tick inbox of one channel: sender id -> message."""

    msgs: dict[int, proto.Msg] = field(default_factory=dict)


class Node:
    def __init__(self, host: "Host", s: NodeSettings, clock: Callable[[], float] = time.monotonic) -> None:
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
        self._last_obs_tick = -2
        self.beliefs = TargetBeliefs.empty(1, s.dim)
        self.group = np.zeros(1, dtype=np.int64)
        """Index of the target this agent tracks (its group)."""
        self.assigned = np.zeros(1, dtype=bool)
        """Whether the group was assigned by a partition protocol (else: the target it senses)."""
        self.memory: dict[str, np.ndarray] = {}
        self._ids = np.array([s.id])
        self._latest_round: dict[tuple[str, int], proto.Round] = {}
        self.partition = (Partitioner(s.id, s.partition) if s.partition.method != "none" else None)
        self._inbox: dict[tuple[str, int], dict[int, proto.Msg]] = {}
        self._latest: dict[int, proto.State] = {}
        self._history: OrderedDict[tuple[str, int], bytes] = OrderedDict()
        self._wake = asyncio.Event()
        self._cells: dict[tuple[int, ...], proto.Msg] = {}
        self._cells_held: set[tuple[int, ...]] = set()
        self._known = range(s.n_agents)
        self._obs: asyncio.Queue[proto.Obs | None] = asyncio.Queue(maxsize=64)

    # ------------------------------------------------------------------ wiring
    def start(self) -> None:
        s = self.s
        self.tr.subscribe(proto.obs_key(s.run, s.id), self._on_obs)
        self.tr.queryable(proto.hist_queryable(s.run, s.id), self._serve_history)
        self.tr.declare_token(proto.alive_key(s.run, s.id))

    def _on_obs(self, key: str, payload: bytes) -> None:
        msg = proto.decode("obs", payload, self.drops, known_ids=self._known,
                           expect_tick=lambda t: t > self._last_obs_tick)
        if msg is None or msg.id != self.s.id:
            return
        self.received["obs"] += 1
        self._last_obs_tick = msg.tick
        if self._obs.full():
            # Lockstep never gets here (one obs per tick); a slow realtime node acts on the newest.
            self._obs.get_nowait()
            self.drops.add("obs", "overflow")
        self._obs.put_nowait(msg)

    def _file(self, channel: str, msg: proto.Msg) -> None:
        if msg.id == self.s.id:
            return
        if msg.tick < self.tick - 1:
            self.drops.add(channel, "late")
            return
        if self._radio_lost(channel, msg):
            self.drops.add(channel, "radio_loss")
            return
        self.received[channel] += 1
        self._inbox.setdefault((channel, msg.tick), {})[msg.id] = msg
        if isinstance(msg, proto.State):
            prev = self._latest.get(msg.id)
            if prev is None or prev.tick <= msg.tick:
                self._latest[msg.id] = msg
        elif isinstance(msg, proto.Round):
            self._latest_round[(channel, msg.id)] = msg
        self._wake.set()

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
        """Zenoh thread: answer ``hist/<id>/<channel>/<tick>`` from the in-memory ring."""
        parts = key.rsplit("/", 2)
        if len(parts) != 3:
            return None
        try:
            return self._history.get((parts[1], int(parts[2])))
        except ValueError:
            return None

    def _remember(self, channel: str, tick: int, payload: bytes) -> None:
        self._history[(channel, tick)] = payload
        while len(self._history) > HISTORY_TICKS * 4:
            self._history.popitem(last=False)

    def _update_cells(self, pos: list[float]) -> None:
        """Subscribe to every cell within listen radius, before neighbours need it."""
        want = proto.cells_covering(pos, self.s.listen_radius_m, self.s.cell_side_m)
        for cell in want - self._cells_held:
            self.host.hold_cell(cell, self)
        self._cells_held |= want
        # Hysteresis: let go of a cell only once it is well outside the radius.
        keep = proto.cells_covering(pos, self.s.listen_radius_m + self.s.cell_side_m, self.s.cell_side_m)
        for cell in [c for c in self._cells_held if c not in keep]:
            self._cells_held.discard(cell)
            self.host.release_cell(cell, self)

    def _publish(self, channel: str, tick: int, msg: proto.Msg, pos: list[float]) -> bytes:
        payload = proto.encode(msg)
        self._remember(channel, tick, payload)
        cell = proto.cell_of(pos, self.s.cell_side_m)
        self.tr.put(proto.nbr_key(self.s.run, cell, self.s.id, channel), payload)
        self.sent[channel] += 1
        return payload

    # ------------------------------------------------------------------ rounds
    async def _recover(self, channel: str, tick: int, j: int) -> None:
        src = "state" if channel == "all" else channel
        try:
            replies = await self.tr.get(proto.hist_key(self.s.run, j, src, tick), timeout_s=1.0)
        except Exception as exc:  # a failed query is just no reply
            log.debug("recovery query failed: %s", exc)
            return
        for _, payload in replies:
            msg = proto.decode("nbr", payload, self.drops, known_ids=self._known, count_as=channel)
            if msg is not None and msg.id == j and msg.tick == tick:
                if j not in self._inbox.get((channel, tick), {}):
                    self.recovered += 1
                self._file(channel, msg)

    async def gather(self, channel: str, tick: int, expected: list[int]) -> dict[int, proto.Msg]:
        """Wait for the tick-``tick`` messages of exactly ``expected`` (a round).

        Never hangs: dead senders are dropped at once, silent ones are asked for from their
        history queryable, and whoever is still missing at the deadline is dropped.
        """
        start = self.clock()
        asked: set[int] = set()
        tasks: list[asyncio.Task] = []
        dropped: set[int] = set()
        try:
            while True:
                box = self._inbox.get((channel, tick), {})
                missing = [j for j in expected if j not in box and j not in dropped]
                for j in missing:
                    if j not in self.host.alive:
                        dropped.add(j)
                        self.dead_drops += 1
                missing = [j for j in missing if j not in dropped]
                if not missing:
                    return {j: box[j] for j in expected if j in box}
                elapsed = self.clock() - start
                if elapsed >= self.s.round_deadline_s:
                    self.deadline_drops += len(missing)
                    self.drops.add(channel, "deadline")
                    log.warning("node %d tick %d: %s from %s missing at the deadline", self.s.id, tick, channel, missing)
                    return {j: box[j] for j in expected if j in box}
                if elapsed >= self.s.recovery_after_s:
                    for j in missing:
                        if j not in asked:
                            asked.add(j)
                            tasks.append(asyncio.create_task(self._recover(channel, tick, j)))
                    wait = self.s.round_deadline_s - elapsed
                else:
                    wait = self.s.recovery_after_s - elapsed
                self._wake.clear()
                try:
                    await asyncio.wait_for(self._wake.wait(), timeout=min(wait, 0.5))
                except TimeoutError:
                    pass
        finally:
            for t in tasks:
                t.cancel()

    # ------------------------------------------------------------------ tick
    def _sensed(self, obs: proto.Obs) -> Sensed:
        m, dim = self.s.n_targets, self.s.dim
        mask = np.zeros((1, m), dtype=bool)
        pos = np.zeros((1, m, dim))
        vel = np.zeros((1, m, dim))
        for seen in obs.targets:
            if 0 <= seen.target < m:
                mask[0, seen.target] = True
                pos[0, seen.target] = seen.pos_m
                vel[0, seen.target] = seen.vel_mps
        return Sensed(mask, pos, vel)

    @staticmethod
    def _estimate(b: TargetBeliefs, row: int = 0) -> proto.TargetEstimate | None:
        if not b.known[row]:
            return None
        return proto.TargetEstimate(int(b.target[row]), b.pos_m[row].tolist(), b.vel_mps[row].tolist(),
                                    int(b.stamp[row]), int(b.source[row]))

    def _view(self, obs: proto.Obs, sent: TargetBeliefs, nbrs: list[proto.State],
              gcom: tuple[np.ndarray, np.ndarray] | None) -> View:
        n, dim = 1 + len(nbrs), self.s.dim
        q = np.array([obs.pos_m] + [m.pos_m for m in nbrs], dtype=float)
        p = np.array([obs.vel_mps] + [m.vel_mps for m in nbrs], dtype=float)
        rows = TargetBeliefs.empty(n, dim)
        rows.pos_m[0], rows.vel_mps[0] = sent.pos_m[0], sent.vel_mps[0]
        rows.stamp[0], rows.source[0], rows.target[0] = sent.stamp[0], sent.source[0], sent.target[0]
        for k, m in enumerate(nbrs, start=1):
            if m.target is not None:
                rows.pos_m[k], rows.vel_mps[k] = m.target.pos_m, m.target.vel_mps
                rows.stamp[k], rows.source[k], rows.target[k] = m.target.stamp_tick, m.target.source, m.target.target
        if obs.obstacles:
            centers = np.array([o.center_m for o in obs.obstacles], dtype=float)
            radii = np.array([o.radius_m for o in obs.obstacles], dtype=float)
        else:
            centers, radii = np.zeros((0, dim)), np.zeros(0)
        return View(tick=obs.tick, q=q, p=p, edges=Edges.star(len(nbrs)), n_out=1, sent=rows,
                    obstacle_centers=centers, obstacle_radii=radii, global_com=gcom, group=self.group)

    def _com_with_self(self, obs: proto.Obs, others: dict[int, proto.State]) -> tuple[np.ndarray, np.ndarray]:
        """(2.41) over own state and ``others``, rows in id order (as the batch engine sums them)."""
        states = {j: (m.pos_m, m.vel_mps) for j, m in others.items()}
        states[self.s.id] = (obs.pos_m, obs.vel_mps)
        order = sorted(states)
        q = np.array([states[j][0] for j in order], dtype=float)
        p = np.array([states[j][1] for j in order], dtype=float)
        return global_com(q, p)

    async def _global_com(self, obs: proto.Obs) -> tuple[np.ndarray, np.ndarray]:
        others = sorted(j for j in self.host.alive if j != self.s.id)
        return self._com_with_self(obs, await self.gather("all", obs.tick, others))

    async def _rounds(self, obs: proto.Obs, view: View, nbrs: list[proto.State]) -> dict[str, np.ndarray]:
        """One protocol round per channel the law needs: send own values, gather the link set's."""
        own = round_values(self.s.decide, view, self.memory)
        out: dict[str, np.ndarray] = {}
        for channel, values in own.items():
            msg = proto.Round(obs.tick, self.s.id, 0, channel, values[0].tolist(), [])
            self._publish(channel, obs.tick, msg, obs.pos_m)
            if self.s.clock == "lockstep":
                got = await self.gather(channel, obs.tick, [m.id for m in nbrs])
            else:
                got = {m.id: self._latest_round.get((channel, m.id)) for m in nbrs}
            width = values.shape[1]
            rows = [values[0]] + [np.asarray(got[m.id].values, dtype=float) if got.get(m.id) is not None
                                  and len(got[m.id].values) == width else values[0] for m in nbrs]
            out[channel] = np.array(rows, dtype=float)
        return out

    async def _partition_round(self, obs: proto.Obs, nbrs: list[proto.State]) -> None:
        """One round of the partition protocol (channel ``sggp``), as world/batch.py runs it."""
        part = self.partition
        sensed = self._sensed(obs)
        m = part.new_target(sensed.mask[0])
        if m is not None:
            q = np.array([obs.pos_m] + [n.pos_m for n in nbrs], dtype=float)
            star = Edges.star(len(nbrs))
            local = alpha_neighbour_lists(q, star.i, star.j, 1, self.s.decide.params.r_m)[0]
            dist = float(np.linalg.norm(np.asarray(obs.pos_m, dtype=float) - sensed.pos_m[0, m]))
            part.start(m, int(sensed.mask[0].sum()), dist, [nbrs[j - 1].id for j in local])
        if part.active:
            values, ints = part.outgoing(obs.tick)
            self._publish(PARTITION_CHANNEL, obs.tick,
                          proto.Round(obs.tick, self.s.id, 0, PARTITION_CHANNEL, values, ints), obs.pos_m)
            if part.active:
                got = await self.gather(PARTITION_CHANNEL, obs.tick, part.expected())
                part.incoming({j: (msg.values, msg.ints) for j, msg in got.items()})
        g, a = update_group(part, int(self.group[0]), bool(self.assigned[0]), sensed.mask[0])
        self.group[0], self.assigned[0] = g, a

    async def step(self, obs: proto.Obs) -> None:
        s = self.s
        k = self.tick = obs.tick
        self._update_cells(obs.pos_m)
        if s.message_loss is not None:
            s.message_loss.own_pos = np.asarray(obs.pos_m, dtype=float)
        if k < 0:  # start-up handshake: subscriptions are declared before this ack leaves
            self.tr.put(proto.cmd_key(s.run, s.id), proto.encode(proto.Cmd(k, s.id, [0.0] * s.dim)))
            return
        sent, self.group = pre_exchange(k, self._ids, self.beliefs, self.group, self.assigned, self._sensed(obs))
        state = proto.State(k, s.id, obs.pos_m, obs.vel_mps, self._estimate(sent))
        payload = self._publish("state", k, state, obs.pos_m)
        needs_com = s.decide.law_at(k) in NEEDS_GLOBAL_COM
        if needs_com:
            self.tr.put(proto.all_key(s.run, s.id, "state"), payload)
            self.sent["all"] += 1
        if s.clock == "lockstep":
            got = await self.gather("state", k, sorted(obs.links))
            nbrs = [got[j] for j in sorted(got)]
            gcom = await self._global_com(obs) if needs_com else None
        else:
            here = np.asarray(obs.pos_m)
            nbrs = [m for j, m in sorted(self._latest.items())
                    if m.tick >= k - s.stale_ticks and np.linalg.norm(np.asarray(m.pos_m) - here) <= s.comm_range_m]
            gcom = None
            if needs_com:
                gcom = self._com_with_self(obs, {j: m for j, m in self._latest.items()
                                                 if m.tick >= k - s.stale_ticks})
        if self.partition is not None:
            await self._partition_round(obs, nbrs)
        view = self._view(obs, sent, nbrs, gcom)
        rounds = await self._rounds(obs, view, nbrs)
        if rounds:
            view = replace(view, rounds=rounds)
        u, self.beliefs, self.memory = decide(s.decide, view, self.memory)
        cmd = proto.Cmd(k, s.id, u[0].tolist(), int(self.group[0]))
        cmd_payload = proto.encode(cmd)
        self._remember("cmd", k, cmd_payload)
        self.tr.put(proto.cmd_key(s.run, s.id), cmd_payload)
        self.sent["cmd"] += 1
        if k % s.belief_every == 0:
            com_q, _ = local_com(view.q, view.p, view.edges, 1, s.decide.params)
            extra = {"recovered": float(self.recovered), "deadline_drops": float(self.deadline_drops),
                     "group": float(self.group[0])}
            if "agreed" in self.memory:
                extra["d_alpha_i"] = float(self.memory["agreed"][0, 0])
                extra["r_i"] = float(self.memory["agreed"][0, 2])
            self.tr.put(proto.belief_key(s.run, s.id), proto.encode(proto.Belief(
                k, s.id, com_q[0].tolist(), len(nbrs), self._estimate(self.beliefs), self.drops.total, extra)))
        for key in [key for key in self._inbox if key[1] < k - 1]:
            del self._inbox[key]

    def stats(self) -> proto.Stats:
        return proto.Stats(
            id=self.s.id, sent=dict(self.sent), received=dict(self.received),
            dropped={f"{c}:{r}": v for c, per in self.drops.by_reason.items() for r, v in per.items()},
            recovered=self.recovered, deadline_drops=self.deadline_drops, dead_drops=self.dead_drops,
            partition=self._partition_counts(),
        )

    def _partition_counts(self) -> dict[str, int]:
        part = self.partition
        if part is None:
            return {}
        agent = part.agent
        return {"events": part.events_started, "rounds": part.rounds,
                "messages": part.messages,
                "joined": int(bool(part.joined_events)), "seed": int(bool(agent is not None and agent.is_seed))}

    def stop(self) -> None:
        if self._obs.full():
            self._obs.get_nowait()
        self._obs.put_nowait(None)

    async def run(self) -> None:
        while (obs := await self._obs.get()) is not None:
            await self.step(obs)
        self.tr.put(proto.stats_key(self.s.run, self.s.id), proto.encode(self.stats()))


class Host:
    """One OS process: one Zenoh session shared by one or more node actors.

    The host holds one Zenoh subscription per spatial cell that any of its actors listens
    to and hands each decoded message to exactly those actors: actors in one process share
    the session's inbound work instead of each decoding the same sample.
    """

    def __init__(self, tr: Transport, run: str) -> None:
        self.tr = tr
        self.run = run
        self.alive: set[int] = set()
        self.stopped = asyncio.Event()
        self.nodes: list[Node] = []
        self._cells: dict[tuple[int, ...], tuple[object, set[Node]]] = {}
        self._global: list[Node] = []
        self._known = range(0)

    def hold_cell(self, cell: tuple[int, ...], node: Node) -> None:
        entry = self._cells.get(cell)
        if entry is None:
            listeners: set[Node] = set()
            sub = self.tr.subscribe(proto.nbr_cell_sub(self.run, cell, "*"),
                                    lambda key, payload, ls=listeners: self._dispatch(key, payload, ls))
            entry = self._cells[cell] = (sub, listeners)
        entry[1].add(node)

    def release_cell(self, cell: tuple[int, ...], node: Node) -> None:
        entry = self._cells.get(cell)
        if entry is None:
            return
        entry[1].discard(node)
        if not entry[1]:
            entry[0].close()
            del self._cells[cell]

    def _dispatch(self, key: str, payload: bytes, listeners, channel: str | None = None) -> None:
        if channel is None:
            parsed = proto.parse_nbr_key(key)
            channel = parsed[3] if parsed else "nbr"
        drops = proto.DropCounter()
        msg = proto.decode("nbr", payload, drops, known_ids=self._known, count_as=channel)
        for node in listeners:
            if msg is None:
                node.drops.add(channel, next(iter(drops.by_reason[channel])))
            else:
                node._file(channel, msg)

    def _on_all(self, key: str, payload: bytes) -> None:
        self._dispatch(key, payload, self._global, "all")

    def _on_alive(self, key: str, alive: bool) -> None:
        j = proto.alive_id(key)
        if j is None:
            return
        (self.alive.add if alive else self.alive.discard)(j)

    def _on_ctl(self, key: str, payload: bytes) -> None:
        msg = proto.decode("ctl", payload)
        if msg is not None and msg.kind == "stop" and not self.stopped.is_set():
            self.stopped.set()
            for node in self.nodes:
                node.stop()

    async def serve(self, settings: list[NodeSettings]) -> None:
        self.tr.watch_alive(proto.alive_sub(self.run), self._on_alive)
        self.tr.subscribe(proto.ctl_key(self.run), self._on_ctl)
        self.nodes = [Node(self, s) for s in settings]
        self._known = range(max(s.n_agents for s in settings))
        self._global = [node for node in self.nodes if node.s.needs_global_com]
        if self._global:
            self.tr.subscribe(proto.all_sub(self.run, "state"), self._on_all)
        for node in self.nodes:
            node.start()
        async with asyncio.TaskGroup() as tg:
            for node in self.nodes:
                tg.create_task(node.run())
        await asyncio.sleep(0.2)  # let the stats leave before the session closes


async def run_host(connect: list[str], run: str, settings: list[NodeSettings]) -> None:
    from agent.transport import make_config

    async with Transport(make_config("client", connect)) as tr:
        await Host(tr, run).serve(settings)
