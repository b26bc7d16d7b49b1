"""The transport floor: the minimal lockstep exchange over the processes engine's Zenoh set-up.

What the processes engine does per tick, and nothing else: the world publishes one ``obs`` to
each agent (its position, velocity and link set), each agent publishes its ``state``, waits for
the states of exactly its links, sums them and sends a ``cmd`` back; the world waits for all N
commands and starts the next tick. Same configuration as ``swarm run --engine processes``: a
Python router (world/net/router.py), every session a client of it (``agent.runtime.transport.make_config``:
multicast scouting off, explicit loopback endpoints), BLOCK congestion control on every
publisher, the launcher's small Zenoh runtimes, node actors packed ``per`` to an OS process
sharing one session.

Written to be minimal, not to lose: one thread per process drains a ``queue.SimpleQueue`` that
the Zenoh callbacks fill (nothing runs in a callback but the copy), messages are array-like
msgspec structs, an agent subscribes to exactly its links' ``state/<id>`` keys (so it hears
degree messages per tick, not its 3 x 3 cells'), positions do not move (the links are fixed).

**The discovery floor** (``cells=True``, ``--cells``): the same exchange with the engine's own
discovery pattern instead of link keys: each actor publishes its state on the node's cell key
(``swarm/<run>/nbr/<cell>/<id>/state``, agent/protocol.py ``nbr_key``, cells of side the comm
range) and its process subscribes to every cell within the node's listen radius (comm range x
(1 + ``CELL_MARGIN``), ``nbr_cell_sub``), one subscription per cell shared by the actors that
listen to it, as ``Host.hold_cell`` does; each actor still waits for exactly its links' states,
filing every state of its cells as a node does, and declaring each neighbour's key on its
first state as a node's host does (as the world of both floors declares the N cmd keys: a key
that arrives on a wildcard subscription undeclared has its route recomputed at every sample,
docs/benchmarks.md "Routes from a cache"). Same positions and links as the links floor
(one ``layout``). The gap links floor -> discovery floor is what discovery costs (the extra
states a cell brings); discovery floor -> engine is the node runtime's own cost.

``python -m bench.floor --n 120 --per 30 --steps 200 [--cells]``: ticks/s, start-up time, messages.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import secrets
import subprocess
import sys
import time

import msgspec
import numpy as np
from agent import protocol as proto
from agent.config import CELL_MARGIN
from agent.runtime.transport import make_config
from world.engines.spawn import STAGGER_S, child_env, descendants, free_port, reap
from world.net.router import Router
from bench.suite import Row

__all__ = ["run_floor", "layout", "rows", "main", "CONFIGS", "proc_cpu_s", "children_cpu_s"]

ORDER = 15
"""Place in ``swarm bench`` (a part of the suite: ``rows``), before the processes engine's part."""

CONFIGS = [(20, 10, 300), (50, 30, 200), (120, 30, 150), (20, 1, 300), (50, 1, 100), (500, 50, 20)]
"""(N, node actors per process, steps) the processes engine's bench rows are divided by."""

DEGREE = 5.0
"""Mean link degree of the layout: what a flocking run of the bench's scenario settles to (issue 15)."""


class Obs(msgspec.Struct, array_like=True):
    tick: int
    id: int
    pos: list[float]
    vel: list[float]
    links: list[int]


class State(msgspec.Struct, array_like=True):
    tick: int
    id: int
    pos: list[float]
    vel: list[float]


class Cmd(msgspec.Struct, array_like=True):
    tick: int
    id: int
    accel: list[float]


def layout(n: int, seed: int = 1, degree: float = DEGREE) -> tuple[np.ndarray, list[list[int]]]:
    """Positions uniform in a square of side 8.2 sqrt(N) (the bench's ch2_sine density) and each
    agent's link set: every agent within the range that gives ``degree`` links on average."""
    q, links, _ = layout_range(n, seed, degree)
    return q, links


def layout_range(n: int, seed: int = 1, degree: float = DEGREE) -> tuple[np.ndarray, list[list[int]], float]:
    """``layout`` and the comm range [m] that gives its links."""
    from scipy.spatial import cKDTree

    side = 8.2 * n**0.5
    q = np.random.default_rng(seed).uniform(0.0, side, size=(n, 2))
    tree = cKDTree(q)
    lo, hi = 0.0, side * 2.0
    for _ in range(40):  # bisect the range on the mean degree
        r = (lo + hi) / 2.0
        lo, hi = (r, hi) if (tree.query_pairs(r, output_type="ndarray").shape[0] * 2.0 / n) < degree else (lo, r)
    links = [sorted(j for j in js if j != i) for i, js in enumerate(tree.query_ball_point(q, hi))]
    return q, links, hi


def proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds so far of process ``pid`` (/proc; OSError if it is gone)."""
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def children_cpu_s(parent: int | None = None) -> dict[int, float]:
    """User + system CPU seconds so far of every live process below ``parent`` (default: this one):
    its children and theirs (the processes engine's agents are children of its fork server)."""
    out = {}
    for pid in descendants(parent):
        try:
            out[pid] = proc_cpu_s(pid)
        except OSError:
            continue
    return out


def _config(connect: str):

    return make_config("client", [connect])


def _pub(session, key: str):
    import zenoh

    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)


def _callback(box: queue.SimpleQueue, kind: str):
    import zenoh

    def on_sample(sample) -> None:
        box.put((kind, sample.payload.to_bytes()))

    return zenoh.handlers.Callback(on_sample, indirect=False)


# --------------------------------------------------------------------------- agent process

def agent_main(ids: list[int], connect: str, run: str, comm_m: float | None = None) -> None:
    """One OS process: the node actors ``ids`` on one session, until the world says stop.
    ``comm_m``: the discovery floor (cell keys and cell subscriptions, see the module docstring)."""
    if comm_m is not None:
        return _cells_agent_main(ids, connect, run, comm_m)
    import zenoh

    box: queue.SimpleQueue = queue.SimpleQueue()
    root = f"floor/{run}"
    obs_dec, state_dec, enc = msgspec.msgpack.Decoder(Obs), msgspec.msgpack.Decoder(State), msgspec.msgpack.Encoder()
    with zenoh.open(_config(connect)) as s:
        keep = [s.declare_subscriber(f"{root}/obs/{i}", _callback(box, "obs")) for i in ids]
        keep.append(s.declare_subscriber(f"{root}/ctl", _callback(box, "stop")))
        state_pub = {i: _pub(s, f"{root}/state/{i}") for i in ids}
        cmd_pub = {i: _pub(s, f"{root}/cmd/{i}") for i in ids}
        keep += [s.liveliness().declare_token(f"{root}/alive/{i}") for i in ids]
        listeners: dict[int, list[int]] = {}
        """Sender id -> the actors here that wait for its state."""
        pending: dict[int, Obs] = {}
        inbox: dict[int, dict[int, State]] = {}
        """Tick -> sender -> its state (shared by the actors of this process)."""

        def finish(i: int) -> None:
            o = pending[i]
            got = inbox.get(o.tick, {})
            if all(j in got for j in o.links):
                ax = ay = 0.0
                for j in o.links:
                    ax += got[j].pos[0] - o.pos[0]
                    ay += got[j].pos[1] - o.pos[1]
                cmd_pub[i].put(enc.encode(Cmd(o.tick, i, [ax, ay])))
                del pending[i]

        while True:
            kind, payload = box.get()
            if kind == "stop":
                break
            if kind == "obs":
                o = obs_dec.decode(payload)
                if o.tick < 0:  # handshake: subscribe to the links, then ack (declarations stay in order)
                    for j in o.links:
                        if j not in listeners:
                            listeners[j] = []
                            keep.append(s.declare_subscriber(f"{root}/state/{j}", _callback(box, "state")))
                        listeners[j].append(o.id)
                    cmd_pub[o.id].put(enc.encode(Cmd(o.tick, o.id, [0.0, 0.0])))
                    continue
                state_pub[o.id].put(enc.encode(State(o.tick, o.id, o.pos, o.vel)))
                pending[o.id] = o
                for t in [t for t in inbox if t < o.tick - 1]:
                    del inbox[t]
                finish(o.id)
            else:
                m = state_dec.decode(payload)
                inbox.setdefault(m.tick, {})[m.id] = m
                for i in listeners.get(m.id, ()):
                    if i in pending and pending[i].tick == m.tick:
                        finish(i)
        time.sleep(0.1)


def _cells_agent_main(ids: list[int], connect: str, run: str, comm_m: float) -> None:
    """The discovery floor's agent process: state on the node's cell key, one subscription per
    cell within the listen radius for all the actors that listen to it, every state of a cell
    filed by each of those actors, each waiting for exactly its links."""
    import zenoh

    box: queue.SimpleQueue = queue.SimpleQueue()
    root = f"floor/{run}"
    side, radius = comm_m, comm_m * (1.0 + CELL_MARGIN)
    obs_dec, state_dec, enc = msgspec.msgpack.Decoder(Obs), msgspec.msgpack.Decoder(State), msgspec.msgpack.Encoder()
    with zenoh.open(_config(connect)) as s:
        keep = [s.declare_subscriber(f"{root}/obs/{i}", _callback(box, "obs")) for i in ids]
        keep.append(s.declare_subscriber(f"{root}/ctl", _callback(box, "stop")))
        cmd_pub = {i: _pub(s, f"{root}/cmd/{i}") for i in ids}
        state_pub: dict[int, object] = {}
        keep += [s.liveliness().declare_token(f"{root}/alive/{i}") for i in ids]
        cells: dict[tuple[int, ...], list[int]] = {}
        """Cell -> the actors here that listen to it (one subscription each)."""
        pending: dict[int, Obs] = {}
        inbox: dict[int, dict[int, dict[int, State]]] = {}
        """Actor -> tick -> sender -> its state: each actor files what its cells bring, as a node."""
        declared: dict[tuple[tuple[int, ...], int], object] = {}
        """(cell, sender) -> its state key, declared on its first state (the engine's Host does the same)."""

        def finish(i: int) -> None:
            o = pending[i]
            got = inbox[i].get(o.tick, {})
            if all(j in got for j in o.links):
                ax = ay = 0.0
                for j in o.links:
                    ax += got[j].pos[0] - o.pos[0]
                    ay += got[j].pos[1] - o.pos[1]
                cmd_pub[i].put(enc.encode(Cmd(o.tick, i, [ax, ay])))
                del pending[i]

        while True:
            kind, payload = box.get()
            if kind == "stop":
                break
            if kind == "obs":
                o = obs_dec.decode(payload)
                if o.tick < 0:  # handshake: the cells around the actor, then ack
                    inbox[o.id] = {}
                    state_pub[o.id] = _pub(s, proto.nbr_key(run, proto.cell_of(o.pos, side), o.id, "state"))
                    for cell in sorted(proto.cells_covering(o.pos, radius, side)):
                        if cell not in cells:
                            cells[cell] = []
                            keep.append(s.declare_subscriber(proto.nbr_cell_sub(run, cell, "*"),
                                                             _callback(box, ("state", cell))))
                        cells[cell].append(o.id)
                    cmd_pub[o.id].put(enc.encode(Cmd(o.tick, o.id, [0.0, 0.0])))
                    continue
                state_pub[o.id].put(enc.encode(State(o.tick, o.id, o.pos, o.vel)))
                pending[o.id] = o
                mine = inbox[o.id]
                for t in [t for t in mine if t < o.tick - 1]:
                    del mine[t]
                finish(o.id)
            else:
                m = state_dec.decode(payload)
                if (kind[1], m.id) not in declared:  # as a node's host does with a new neighbour key
                    declared[(kind[1], m.id)] = s.declare_keyexpr(proto.nbr_key(run, kind[1], m.id, "state"))
                for i in cells[kind[1]]:
                    if m.id != i:
                        inbox[i].setdefault(m.tick, {})[m.id] = m
                        if i in pending and pending[i].tick == m.tick:
                            finish(i)
        time.sleep(0.1)


# --------------------------------------------------------------------------- world

def _world(connect: str, run: str, q: np.ndarray, links: list[list[int]], steps: int, timeout_s: float,
           t_launch: float, inbound: float | None = None) -> dict:
    import zenoh

    n = len(q)
    root = f"floor/{run}"
    box: queue.SimpleQueue = queue.SimpleQueue()
    enc, cmd_dec = msgspec.msgpack.Encoder(), msgspec.msgpack.Decoder(Cmd)
    alive: set[int] = set()
    with zenoh.open(_config(connect)) as s:
        def on_alive(sample) -> None:
            box.put(("alive", (str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)))

        keep = [s.liveliness().declare_subscriber(f"{root}/alive/*", zenoh.handlers.Callback(on_alive, indirect=False),
                                                  history=True),
                s.declare_subscriber(f"{root}/cmd/*", _callback(box, "cmd"))]
        # the cmd keys declared, as the engine's world declares its own (Transport.declare_keys)
        keep += [s.declare_keyexpr(f"{root}/cmd/{i}") for i in range(n)]
        obs_pub = [_pub(s, f"{root}/obs/{i}") for i in range(n)]
        ctl = _pub(s, f"{root}/ctl")
        deadline = time.monotonic() + timeout_s
        while len(alive) < n:
            try:
                kind, item = box.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise RuntimeError(f"floor: {n - len(alive)} of {n} agents did not come up within {timeout_s:g} s")
            if kind == "alive":
                (alive.add if item[1] else alive.discard)(int(item[0].rsplit("/", 1)[1]))
        startup_s = time.perf_counter() - t_launch
        vel = [0.0, 0.0]
        pos = q.tolist()
        t0 = 0.0
        for k in range(-1, steps):
            if k == 0:
                t0, cpu0, agents0 = time.perf_counter(), time.process_time(), children_cpu_s()
            for i in range(n):
                obs_pub[i].put(enc.encode(Obs(k, i, pos[i], vel, links[i])))
            got = 0
            while got < n:
                kind, item = box.get(timeout=30.0)
                if kind == "cmd" and cmd_dec.decode(item).tick == k:
                    got += 1
        wall, world_cpu = time.perf_counter() - t0, time.process_time() - cpu0
        agents1 = children_cpu_s()
        ctl.put(b"stop")
        time.sleep(0.2)
        del keep
    degree = float(np.mean([len(ls) for ls in links])) if inbound is None else inbound
    return {"engine": "floor", "n": n, "steps": steps, "ticks_per_s": round(steps / wall, 2), "wall_s": round(wall, 3),
            "startup_s": round(startup_s, 2), "inbound_state_per_agent_tick": round(degree, 2),
            "world_cpu_ms_per_tick": round(1e3 * world_cpu / steps, 3),
            "agent_cpu_ms_per_agent_tick": round(1e3 * sum(agents1[p] - agents0[p] for p in agents1 if p in agents0)
                                                 / (n * steps), 3)}


def cell_inbound(q: np.ndarray, comm_m: float) -> float:
    """States per agent per tick that the discovery floor's actors file: everyone else standing in
    a cell within the listen radius (what a node's cells bring it, not only its links)."""
    side, radius = comm_m, comm_m * (1.0 + CELL_MARGIN)
    where: dict[tuple[int, ...], int] = {}
    for p in q.tolist():
        c = proto.cell_of(p, side)
        where[c] = where.get(c, 0) + 1
    heard = [sum(where.get(c, 0) for c in proto.cells_covering(p, radius, side)) - 1 for p in q.tolist()]
    return float(np.mean(heard))


def run_floor(n: int, per: int, steps: int, seed: int = 1, timeout_s: float = 120.0,
              degree: float = DEGREE, cells: bool = False) -> dict:
    """Router + ceil(n / per) agent processes + the world here; the world's figures.
    ``cells``: the discovery floor (same positions and links)."""

    q, links, comm_m = layout_range(n, seed, degree)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run = f"floor-{secrets.token_hex(3)}"
    procs: list[subprocess.Popen] = []
    with Router([endpoint]):
        t_launch = time.perf_counter()
        try:
            for a in range(0, n, per):
                ids = f"{a}-{min(a + per, n) - 1}"
                procs.append(subprocess.Popen([sys.executable, "-m", "bench.floor", "agent", "--ids", ids,
                                               "--connect", endpoint, "--run", run,
                                               *(["--comm-m", repr(comm_m)] if cells else [])],
                                              stdin=subprocess.DEVNULL, env=child_env()))
                time.sleep(STAGGER_S)
            row = _world(endpoint, run, q, links, steps, timeout_s, t_launch,
                         cell_inbound(q, comm_m) if cells else None)
        finally:
            reap(procs)
    row["agents_per_process"] = per
    row["pattern"] = "cells" if cells else "links"
    return row


def rows(quick: bool, log) -> list:
    """``swarm bench`` rows ``floor/n=<N>/per=<per>``: the reference of the processes rows."""

    out = []
    for n, per, steps in ([(20, 10, 100), (20, 1, 100)] if quick else CONFIGS):
        r = run_floor(n, per, steps)
        c = run_floor(n, per, steps, cells=True)
        packing = "one OS process per agent" if per == 1 else f"{per} actors/process"
        log(f"  transport floor N={n}, {packing}: {r['ticks_per_s']} ticks/s (discovery pattern "
            f"{c['ticks_per_s']}), start-up {r['startup_s']} s")
        one = ", one process per agent" if per == 1 else ""
        out.append(Row(f"floor/n={n}/per={per}", f"transport floor, ticks/s, N = {n}, {packing}", r["ticks_per_s"],
                       "ticks/s", n=n, series="transport floor" + one, ticks_per_s=r["ticks_per_s"], extra=r))
        out.append(Row(f"floor_cells/n={n}/per={per}", f"discovery floor / links floor, ticks/s, N = {n}, {packing}",
                       c["ticks_per_s"], "ticks/s", reference=r["ticks_per_s"], reference_name="links floor, same run",
                       n=n, series="discovery floor" + one, ticks_per_s=c["ticks_per_s"], extra=c))
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["agent"]:
        ap = argparse.ArgumentParser(prog="bench.floor agent")
        ap.add_argument("--ids", required=True)
        ap.add_argument("--connect", required=True)
        ap.add_argument("--run", required=True)
        ap.add_argument("--comm-m", type=float, default=None)
        a = ap.parse_args(argv[1:])
        lo, hi = (int(x) for x in a.ids.split("-"))
        agent_main(list(range(lo, hi + 1)), a.connect, a.run, a.comm_m)
        return 0
    ap = argparse.ArgumentParser(prog="bench.floor", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--per", type=int, default=1, help="node actors per OS process")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--cells", action="store_true", help="the discovery floor (the engine's cell keys)")
    a = ap.parse_args(argv)
    print(json.dumps(run_floor(a.n, a.per, a.steps, cells=a.cells)))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
