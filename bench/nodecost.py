"""CPU per tick of one node actor's own work, without Zenoh: what the processes engine adds.

One ``agent.runtime.node.Node`` on a transport stub: each tick it gets an ``obs`` (``links`` of them
in range) and the states of ``heard`` agents of its 3 x 3 cells (the links among them), exactly
as the Host would hand them over, and it answers with its ``cmd``. The figure is CPU time per
tick (``time.process_time``), so it is steady on a busy machine, unlike ticks/s.

``--actors K`` (K > 1): K actors in one ``Host`` (a packed process), on a loopback stub that
hands every ``nbr`` put straight to the host's listeners (as the session delivers its own
puts), each actor hearing ``links`` others of a lattice; run twice in one go, with one tick
plan over the K actors (agent/runtime/hostplan.py) and with a one-row plan per actor
(``--per-actor-plan``), and the figure is CPU per tick per agent of each and their ratio.

``python -m bench.nodecost --law multi_com --ticks 2000 [--profile]``;
``python -m bench.nodecost --law multi_com --actors 30 --ticks 300``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from agent import protocol as proto
from agent.config import node_settings
from agent.runtime.host import Host
from agent.runtime.node import Node
from world.scenario import load_scenario
from world.to_agent import agent_config
from agent.runtime.hostplan import SharedPlan, can_share

__all__ = ["node_cost", "host_cost", "main"]


class _Handle:
    def close(self) -> None:
        pass


class _StubTransport:
    """What a Node and Host call on a Transport; puts are kept, nothing is sent."""

    def __init__(self) -> None:
        self.out: list[tuple[str, bytes]] = []

    def put(self, key: str, payload: bytes) -> None:
        self.out.append((key, payload))

    def subscribe(self, key, cb):
        return _Handle()

    def queryable(self, key, handler):
        return _Handle()

    def declare_token(self, key):
        return _Handle()

    def declare_keys(self, keys) -> None:
        pass

    def watch_alive(self, key, cb):
        return _Handle()

    async def get(self, selector, timeout_s=2.0, payload=None):
        return []


def node_cost(law: str = "multi_com", ticks: int = 2000, links: int = 5, heard: int = 15, profile: bool = False) -> dict:
    """CPU milliseconds per tick of node 0 of the bench scenario (ch2_sine, 120 agents)."""

    sc = load_scenario("ch2_sine", [f"control.law={law!r}"])
    cfg = agent_config(sc)
    run = "nodecost"
    settings = node_settings(cfg, run, 0)
    tr = _StubTransport()
    host = Host(tr, run)  # type: ignore[arg-type]
    host.alive = set(range(cfg.n_agents))
    host._known = range(cfg.n_agents)
    node = Node(host, settings)
    host.nodes = [node]
    node.start()
    pos = [40.0, 40.0]
    others = list(range(1, heard + 1))
    link_ids = others[:links]

    async def one(k: int) -> None:
        obs = proto.Obs(k, 0, k * cfg.dt_s, pos, [1.0, 0.5], link_ids, [], [proto.ObstacleSeen([60.0, 40.0], 5.0)],
                        handshake=k < 0)
        node._on_obs(proto.obs_key(run, 0), proto.encode(obs))
        step = asyncio.ensure_future(node.step(await node.obs_queue.get()))
        await asyncio.sleep(0)  # the node publishes its state and waits for its neighbours
        if k >= 0:
            for j in others:
                p = [pos[0] + 3.0 * ((j % 5) - 2), pos[1] + 2.0 * ((j // 5) - 1)]
                st = proto.State(k, j, p, [1.0, 0.4], None)
                cell = proto.cell_of(p, settings.cell_side_m)
                key = proto.nbr_key(run, cell, j, "state")
                entry = host._cells.get(cell)
                if entry is not None:
                    host._dispatch(key, proto.encode(st), entry[1])
        await step
        tr.out.clear()

    async def main_async() -> tuple[float, float]:
        await one(-1)
        for k in range(20):
            await one(k)
        prof = None
        if profile:
            import cProfile

            prof = cProfile.Profile()
            prof.enable()
        c0, w0 = time.process_time(), time.perf_counter()
        for k in range(20, 20 + ticks):
            await one(k)
        c1, w1 = time.process_time(), time.perf_counter()
        if prof is not None:
            import pstats

            prof.disable()
            pstats.Stats(prof, stream=sys.stderr).sort_stats("tottime").print_stats(30)
        return c1 - c0, w1 - w0

    cpu, wall = asyncio.run(main_async())
    return {"what": "one node actor's CPU per tick, transport stubbed", "law": law, "ticks": ticks, "links": links,
            "heard": heard, "cpu_ms_per_tick": round(1e3 * cpu / ticks, 3), "received": dict(node.received)}


class _Loopback(_StubTransport):
    """The stub, plus: an ``nbr`` (and ``all``) put reaches the host's listeners at once, as a
    Zenoh session delivers its own puts; commands are kept by (tick, id)."""

    def __init__(self) -> None:
        super().__init__()
        self.host = None
        self.cmds: dict[tuple[int, int], object] = {}
        self.beliefs: list[bytes] = []

    def put(self, key: str, payload: bytes) -> None:

        if "/cmd" in key:
            cmd = proto.decode("cmd", payload)
            self.cmds[(cmd.tick, cmd.id)] = cmd
            return
        if "/belief" in key:
            self.beliefs.append(payload)
            return
        if self.host is None:
            return
        if "/all/" in key:
            self.host._on_all(key, payload)
            return
        parsed = proto.parse_nbr_key(key)
        if parsed is not None:
            entry = self.host._cells.get(parsed[1])
            if entry is not None:
                self.host._dispatch(key, payload, entry[1])


class PackedHost:
    """Node actors ``0..K-1`` in one ``Host`` on the loopback stub, each hearing ``links`` of
    the others (a lattice of spacing 3 m): the harness of ``host_cost`` and of
    tests/unit/test_hostplan.py. ``shared``: one tick plan over the actors (agent/runtime/hostplan.py)."""

    def __init__(self, law: str, actors: int, links: int, shared: bool, overrides: list[str] = (),
                 settings=None, scenario: str = "ch2_sine") -> None:

        self.proto = proto
        cfg = agent_config(load_scenario(scenario, [f"control.law={law!r}", *overrides]))
        self.cfg, self.run, self.actors, self.shared = cfg, "hostcost", actors, shared
        side = int(actors ** 0.5 + 0.999)
        self.pos = {i: [30.0 + 3.0 * (i % side), 30.0 + 3.0 * (i // side)] for i in range(actors)}
        self.links = {i: sorted(sorted((j for j in self.pos if j != i), key=lambda j, i=i: (
            (self.pos[j][0] - self.pos[i][0]) ** 2 + (self.pos[j][1] - self.pos[i][1]) ** 2, j))[:links])
            for i in self.pos}
        self.tr = _Loopback()
        self.host = host = Host(self.tr, self.run, shared_plan=shared)  # type: ignore[arg-type]
        self.tr.host = host
        host.alive = set(range(actors))
        host._known = range(cfg.n_agents)
        host._dim = cfg.dim
        make = settings or (lambda s: s)
        host.nodes = [Node(host, make(node_settings(cfg, self.run, i))) for i in range(actors)]
        host._global = [n for n in host.nodes if n.s.needs_global_com]
        for node in host.nodes:
            node.start()
        self.loop = None

    def start(self) -> None:

        host = self.host
        if self.shared and can_share(host.nodes):
            self.loop = asyncio.ensure_future(SharedPlan(host.nodes, host.obs_wake).run())
        else:
            self.loop = asyncio.gather(*(node.run() for node in host.nodes))

    async def tick(self, k: int, skip: tuple[int, ...] = (), spin: bool = True,
                   only: tuple[int, ...] | None = None) -> dict[int, object]:
        """Hand every actor (but ``skip``; or just ``only``) its obs of tick ``k``; wait for their commands."""
        proto = self.proto
        if only is not None:
            skip = tuple(i for i in range(self.actors) if i not in only)
        for i in range(self.actors):
            if i in skip:
                continue
            obs = proto.Obs(k, i, k * self.cfg.dt_s, self.pos[i], [1.0, 0.5], self.links[i], [],
                            [proto.ObstacleSeen([60.0, 40.0], 5.0)], handshake=k < 0)
            self.host.nodes[i]._on_obs(proto.obs_key(self.run, i), proto.encode(obs))
        want = [i for i in range(self.actors) if i not in skip]
        while not all((k, i) in self.tr.cmds for i in want):
            await asyncio.sleep(0 if spin else 0.001)
        return {i: self.tr.cmds[(k, i)] for i in want}

    async def stop(self) -> None:
        for node in self.host.nodes:
            node.stop()
        await self.loop


def host_cost(law: str = "multi_com", ticks: int = 300, actors: int = 30, links: int = 8, shared: bool = True) -> dict:
    """CPU milliseconds per tick per agent of ``actors`` node actors in one Host (see the module
    docstring): one plan over the actors (``shared``) or one per actor."""

    async def main_async() -> tuple[float, PackedHost]:
        h = PackedHost(law, actors, links, shared)
        h.start()
        for k in range(-1, 20):
            await h.tick(k)
        c0 = time.process_time()
        for k in range(20, 20 + ticks):
            await h.tick(k)
        c1 = time.process_time()
        await h.stop()
        return c1 - c0, h

    cpu, h = asyncio.run(main_async())
    nodes = h.host.nodes
    return {"law": law, "actors": actors, "links": links, "ticks": ticks, "plan": "shared" if shared else "per actor",
            "cpu_ms_per_agent_tick": round(1e3 * cpu / (ticks * actors), 4),
            "deadline_drops": sum(n.deadline_drops for n in nodes),
            "state_received": sum(n.received["state"] for n in nodes)}


def host_compare(law: str, ticks: int, actors: int, links: int) -> dict:
    """``host_cost`` with one plan over the actors and with one per actor, side by side."""
    old = host_cost(law, ticks, actors, links, shared=False)
    new = host_cost(law, ticks, actors, links, shared=True)
    return {"what": "CPU per tick per agent of node actors packed in one process, transport stubbed (loopback)",
            "law": law, "actors": actors, "links": links, "ticks": ticks,
            "per_actor_plan_cpu_ms_per_agent_tick": old["cpu_ms_per_agent_tick"],
            "shared_plan_cpu_ms_per_agent_tick": new["cpu_ms_per_agent_tick"],
            "shared_over_per_actor": round(new["cpu_ms_per_agent_tick"] / old["cpu_ms_per_agent_tick"], 3),
            "state_received": [old["state_received"], new["state_received"]],
            "deadline_drops": [old["deadline_drops"], new["deadline_drops"]]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench.nodecost", description=__doc__.splitlines()[0])
    ap.add_argument("--law", default="multi_com")
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--links", type=int, default=5)
    ap.add_argument("--heard", type=int, default=15)
    ap.add_argument("--profile", action="store_true", help="cProfile the ticks (to stderr)")
    ap.add_argument("--actors", type=int, default=1,
                    help="K > 1: K actors in one host, one shared plan vs one plan per actor (see above)")
    a = ap.parse_args(argv)
    if a.actors > 1:
        print(json.dumps(host_compare(a.law, a.ticks, a.actors, a.links)))
        return 0
    print(json.dumps(node_cost(a.law, a.ticks, a.links, a.heard, a.profile)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
