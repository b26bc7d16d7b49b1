"""One OS process of the processes engine: a Zenoh session shared by one or more node actors.

``Host`` holds one subscription per spatial cell its actors listen to and hands each decoded
message to exactly those actors; in lockstep it runs one tick plan over all of them
(hostplan.py ``SharedPlan``), else each actor runs its own (node.py ``Node.run``). ``run_host``
opens the session and serves. Imports run host -> hostplan -> node, never back.
"""

from __future__ import annotations

import asyncio

from agent import protocol as proto
from agent.runtime.hostplan import SharedPlan, can_share
from agent.runtime.node import ROUTE_CACHE_MAX, HandshakeMismatch, Node, NodeSettings
from agent.runtime.transport import Transport, Wake, make_config

__all__ = ["Host", "run_host"]


class Host:
    """One OS process: one Zenoh session shared by one or more node actors.

    The host holds one Zenoh subscription per spatial cell that any of its actors listens
    to and hands each decoded message to exactly those actors: actors in one process share
    the session's inbound work instead of each decoding the same sample.
    """

    def __init__(self, tr: Transport, run: str, shared_plan: bool = True) -> None:
        self.tr = tr
        self.run = run
        self.shared_plan = shared_plan
        """Lockstep: run one tick plan over all the actors (agent/runtime/hostplan.py), not one per actor."""
        self.obs_wake = Wake()
        """Set whenever an actor gets an obs or its stop (the shared plan waits on it)."""
        self.alive: set[int] = set()
        self.stopped = asyncio.Event()
        self.nodes: list[Node] = []
        self._cells: dict[tuple[int, ...], tuple[object, set[Node]]] = {}
        self._global: list[Node] = []
        self._known = range(0)
        self._routes: dict[str, tuple[str, proto.Channel | None, int | None]] = {}
        self._dim: int | None = None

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

    def _route(self, key: str) -> tuple[str, proto.Channel | None, int | None]:
        """``nbr/<cell>/<id>/<channel>`` -> (channel, its decoder or None, id), cached per key."""
        hit = self._routes.get(key)
        if hit is None:
            parsed = proto.parse_nbr_key(key)
            channel = parsed[3] if parsed else "nbr"
            hit = (channel, proto.round_channel(channel), parsed[2] if parsed else -1)
            if len(self._routes) >= ROUTE_CACHE_MAX:
                self._routes.clear()
            self._routes[key] = hit
            if parsed:  # it will come again every tick: let Zenoh route it from a cache
                self.tr.declare_keys((key,))
        return hit

    def _dispatch(self, key: str, payload: bytes, listeners, channel: str | None = None) -> None:
        if channel is None:
            channel, decoder, sender = self._route(key)
        else:
            decoder = proto.round_channel("state" if channel == "all" else channel)
            sender = proto.all_key_id(key)
        if decoder is None:
            for node in listeners:
                node.drops.add(channel, "unknown_channel")
            return
        drops = proto.DropCounter()
        msg = decoder.decode(payload, drops, known_ids=self._known, count_as=channel, dim=self._dim, key_id=sender)
        for node in listeners:
            if msg is None:
                node.drops.add(channel, next(iter(drops.by_reason[channel])))
            else:
                node.file(channel, msg)

    def _on_all(self, key: str, payload: bytes) -> None:
        self._dispatch(key, payload, self._global, "all")

    def _on_alive(self, key: str, alive: bool) -> None:
        j = proto.alive_id(key)
        if j is None:
            return
        (self.alive.add if alive else self.alive.discard)(j)
        if not alive:
            for node in self.nodes:
                node.wake.set()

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
        self._dim = settings[0].dim
        self._global = [node for node in self.nodes if node.s.needs_global_com]
        if self._global:
            self.tr.subscribe(proto.all_sub(self.run, "state"), self._on_all)
            self.tr.declare_keys(proto.all_key(self.run, j, "state") for j in self._known)
        for node in self.nodes:
            node.start()
        if self.shared_plan and can_share(self.nodes):
            await SharedPlan(self.nodes, self.obs_wake).run()
        else:
            async with asyncio.TaskGroup() as tg:
                for node in self.nodes:
                    tg.create_task(node.run())
        await asyncio.sleep(0.2)  # let the stats leave before the session closes
        if refused := [node.refused for node in self.nodes if node.refused]:
            raise HandshakeMismatch(refused[0] + (f" (and {len(refused) - 1} more actors)" if len(refused) > 1 else ""))


async def run_host(connect: list[str], run: str, settings: list[NodeSettings], config=None,
                   shared_plan: bool = True) -> None:
    """``config``: a prepared Zenoh config (TLS, lease); default: a plain client of ``connect``."""
    async with Transport(config if config is not None else make_config("client", connect)) as tr:
        await Host(tr, run, shared_plan).serve(settings)
