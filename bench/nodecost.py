"""CPU per tick of one node actor's own work, without Zenoh: what the processes engine adds.

One ``agent.node.Node`` on a transport stub: each tick it gets an ``obs`` (``links`` of them
in range) and the states of ``heard`` agents of its 3 x 3 cells (the links among them), exactly
as the Host would hand them over, and it answers with its ``cmd``. The figure is CPU time per
tick (``time.process_time``), so it is steady on a busy machine, unlike ticks/s.

``python -m bench.nodecost --law multi_com --ticks 2000 [--profile]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time

__all__ = ["node_cost", "main"]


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

    def watch_alive(self, key, cb):
        return _Handle()

    async def get(self, selector, timeout_s=2.0, payload=None):
        return []


def node_cost(law: str = "multi_com", ticks: int = 2000, links: int = 5, heard: int = 15, profile: bool = False) -> dict:
    """CPU milliseconds per tick of node 0 of the bench scenario (ch2_sine, 120 agents)."""
    from agent import protocol as proto
    from agent.config import node_settings
    from agent.node import Host, Node
    from world.scenario import load_scenario
    from world.to_agent import agent_config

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
        step = asyncio.ensure_future(node.step(await node._obs.get()))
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench.nodecost", description=__doc__.splitlines()[0])
    ap.add_argument("--law", default="multi_com")
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--links", type=int, default=5)
    ap.add_argument("--heard", type=int, default=15)
    ap.add_argument("--profile", action="store_true", help="cProfile the ticks (to stderr)")
    a = ap.parse_args(argv)
    print(json.dumps(node_cost(a.law, a.ticks, a.links, a.heard, a.profile)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
