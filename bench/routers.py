"""`swarm bench` part ``routers``: the processes engine over three chained routers against the same
run on one router, side by side in one run.

``process.site_routers = 3`` (world/engines/launch.py): the launcher's router is the core (the
world's), three `swarm-router` processes are chained to it, and the agent processes are spread
over them by start position, so every message between two sites crosses three routers (site,
core, site) and every obs and cmd two. Same scenario, seed, packing and positions as the
single-router run; the row's ratio is chained / single (goal >= 0.8), and its extra says whether
the chained run was clean (0 deadline drops, nobody lost, no liveliness blip).

``python -m bench.routers [--n 1000] [--per 50] [--steps 100] [--repeats 1]`` runs it alone.

Part ``routers.hop``: what a router spends on a sample another router forwards to it,
against the same sample sent to it by a client, side by side in one run.

Why the chained-routers row is slow: a router routes a sample from one of its
clients from a cache (once the key is declared, `Transport.declare_keys`), but a sample that
another router forwards is routed afresh each time, by matching its key against the resources
the router holds, at a cost that grows with them (Zenoh 1.10; perf shows
``compute_data_route`` -> ``Resource::get_matches`` for every forwarded sample). In the engine
over chained routers every obs and cmd crosses one router-to-router link, and so does every
state that goes from one site to another.

The set-up is the engine's shape in small: a core router and a site router chained to it
(`world.net.router`, each its own process), a receiving client on the core that holds
``--cells`` wildcard cell subscriptions (``nbr/<cell>/*/*``) and declares the exact keys it
receives, and a sending client with ``--keys`` publishers (one per agent, keys spread over the
cells) that puts for ``--seconds``. Run once with the sender on the core (``direct``: one hop,
client to router) and once on the site (``forwarded``: the core gets every sample from the site
router). The figure is the core router's CPU per sample (its process's user + system time);
the ratio is forwarded / direct.

``python -m bench.routers --hop [--cells 100] [--keys 300] [--seconds 4] [--repeats 1]`` runs it alone.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import msgspec
import zenoh

from bench.batch import scenario as batch_scenario
from bench.floor import proc_cpu_s
from bench.suite import Log, Row
from agent.runtime.transport import make_config
from world.engines.launch import run_processes
from world.engines.spawn import free_port

__all__ = ["measure", "rows", "measure_hop", "hop_rows", "PARTS", "main"]

ORDER = 25
SITES = 3


def measure(n: int, per: int, steps: int, sites: int, law: str = "multi_com") -> dict:
    """One lockstep run of ``law`` at N = ``n`` (``per`` actors per process) over ``sites`` site
    routers chained to a core (1: one router): ticks/s and whether it was clean."""
    sc = batch_scenario(n, steps, law)
    sc = msgspec.structs.replace(sc, process=msgspec.structs.replace(sc.process, site_routers=sites))
    res = run_processes(sc, agents_per_process=per)
    return {"n": n, "agents_per_process": per, "steps": steps, "site_routers": sites, "law": law,
            "ticks_per_s": steps / res.wall_s, "startup_s": res.extra.get("startup_s"),
            "deadline_drops": res.extra.get("deadline_drops"), "lost": len(res.extra.get("lost_agents", {})),
            "blips": sum(res.extra.get("liveliness_blips", {}).values()), "recovered": res.extra.get("recovered")}


def _clean(m: dict) -> bool:
    return m["deadline_drops"] == 0 and m["lost"] == 0 and m["blips"] == 0


def rows(quick: bool, log: Log) -> list[Row]:
    n, per, steps = (120, 30, 60) if quick else (1000, 50, 100)
    one = measure(n, per, steps, 1)
    chained = measure(n, per, steps, SITES)
    log(f"  N={n}, {per} actors/process: one router {one['ticks_per_s']:.2f} ticks/s, {SITES} chained "
        f"{chained['ticks_per_s']:.2f} ticks/s (clean: {_clean(chained)})")
    return [Row(f"routers/chained/n={n}/per={per}", f"processes over {SITES} chained routers / one router, ticks/s, "
                f"N = {n}, {per} actors/process (Multi-CoM)", chained["ticks_per_s"], "ticks/s",
                reference=one["ticks_per_s"], reference_name="one router, same run", goal=">= 0.8", n=n,
                ticks_per_s=chained["ticks_per_s"], extra={"chained": chained, "one_router": one,
                                                           "chained_clean": _clean(chained)})]


PAYLOAD = b"x" * 80
"""About one encoded State."""


def _key(i: int, cells: int) -> str:
    return f"swarm/hops/nbr/{i % cells}/{i}/state"


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def _wait_up(endpoint: str, timeout_s: float = 20.0) -> None:
    """Until a client can open a session on ``endpoint`` (the router is listening)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            zenoh.open(make_config("client", [endpoint])).close()
            return
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise RuntimeError(f"bench.routers: no router on {endpoint} after {timeout_s:g} s") from None
            time.sleep(0.2)


def hop_sink(endpoint: str, cells: int, keys: int) -> None:
    """The receiving client: the cell subscriptions and the declared keys, until killed."""
    s = zenoh.open(make_config("client", [endpoint]))
    keep = [s.declare_subscriber(f"swarm/hops/nbr/{c}/*/*", zenoh.handlers.Callback(lambda _s: None, indirect=False))
            for c in range(cells)]
    keep += [s.declare_keyexpr(_key(i, cells)) for i in range(keys)]
    print("ready", flush=True)
    while True:
        time.sleep(3600)


def measure_hop(cells: int, keys: int, seconds: float, forwarded: bool) -> dict:
    """One run: the core's (and the site's) router CPU per sample, the sender on the site
    (``forwarded``) or on the core."""
    core_ep, site_ep = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    procs: list[subprocess.Popen] = []
    session = None
    try:
        core = _start(["world.net.router", "--listen", core_ep])
        procs.append(core)
        _wait_up(core_ep)
        site = _start(["world.net.router", "--listen", site_ep, "--connect", core_ep])
        procs.append(site)
        _wait_up(site_ep)
        recv = subprocess.Popen([sys.executable, "-m", "bench.routers", "--hop-sink", core_ep, "--cells", str(cells),
                                 "--keys", str(keys)], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True)
        procs.append(recv)
        if recv.stdout.readline().strip() != "ready":
            raise RuntimeError("bench.routers: the receiving client did not start")
        session = zenoh.open(make_config("client", [site_ep if forwarded else core_ep]))
        pubs = [session.declare_publisher(session.declare_keyexpr(_key(i, cells)),
                                          congestion_control=zenoh.CongestionControl.BLOCK) for i in range(keys)]
        time.sleep(2.0)  # the subscriptions reach both routers, the routes settle
        c_core, c_site, t0, sent = proc_cpu_s(core.pid), proc_cpu_s(site.pid), time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            for p in pubs:
                p.put(PAYLOAD)
            sent += keys
            time.sleep(0.002)  # bursts, as ticks are
        time.sleep(0.5)  # what is queued reaches the core
        d_core, d_site = proc_cpu_s(core.pid) - c_core, proc_cpu_s(site.pid) - c_site
    finally:
        if session is not None:
            session.close()
        for pr in procs:
            pr.kill()
        for pr in procs:
            pr.wait()
    return {"cells": cells, "keys": keys, "forwarded": forwarded, "samples": sent,
            "core_us_per_sample": round(1e6 * d_core / sent, 2), "site_us_per_sample": round(1e6 * d_site / sent, 2)}


def hop_rows(quick: bool, log: Log) -> list[Row]:
    cells, keys, seconds = (100, 300, 2.0) if quick else (100, 300, 4.0)
    direct = measure_hop(cells, keys, seconds, forwarded=False)
    fwd = measure_hop(cells, keys, seconds, forwarded=True)
    log(f"  {cells} cell subscriptions, {keys} keys: the core router spends {direct['core_us_per_sample']} us on a "
        f"sample from a client, {fwd['core_us_per_sample']} us on one forwarded by the site router")
    return [Row(f"routers/hop/cells={cells}", f"core router CPU per sample forwarded by another router / sent by "
                f"a client, us ({cells} cell subscriptions, {keys} keys)", fwd["core_us_per_sample"], "us",
                reference=direct["core_us_per_sample"], reference_name="the same sample from a client, same run",
                extra={"direct": direct, "forwarded": fwd})]


PARTS = {"hop": hop_rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.routers", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--per", type=int, default=50, help="node actors per OS process")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=1, help="single/chained (or, with --hop, direct/forwarded) pairs")
    ap.add_argument("--hop", action="store_true", help="measure one router-to-router hop instead (part routers.hop)")
    ap.add_argument("--cells", type=int, default=100, help="--hop: wildcard cell subscriptions the receiver holds")
    ap.add_argument("--keys", type=int, default=300, help="--hop: publishers, one key each")
    ap.add_argument("--seconds", type=float, default=4.0, help="--hop: how long the sender puts")
    ap.add_argument("--hop-sink", metavar="ENDPOINT", help=argparse.SUPPRESS)  # the receiving client's process
    args = ap.parse_args(argv)
    if min(args.n, args.per, args.steps, args.repeats, args.cells, args.keys) < 1 or args.seconds <= 0:
        print("python -m bench.routers: error: --n, --per, --steps, --repeats, --cells and --keys must be >= 1, "
              "--seconds > 0", file=sys.stderr)
        return 2
    try:
        if args.hop_sink:
            hop_sink(args.hop_sink, args.cells, args.keys)
            return 0
        for r in range(args.repeats):
            if args.hop:
                direct = measure_hop(args.cells, args.keys, args.seconds, forwarded=False)
                fwd = measure_hop(args.cells, args.keys, args.seconds, forwarded=True)
                print(f"repeat {r + 1}: {args.cells} cell subscriptions, {args.keys} keys: the core router spends "
                      f"{direct['core_us_per_sample']} us per sample from a client, {fwd['core_us_per_sample']} us "
                      f"per sample forwarded by the site router (ratio "
                      f"{fwd['core_us_per_sample'] / max(direct['core_us_per_sample'], 1e-9):.1f}); the site router "
                      f"{fwd['site_us_per_sample']} us per sample it forwards", flush=True)
                continue
            one = measure(args.n, args.per, args.steps, 1)
            chained = measure(args.n, args.per, args.steps, SITES)
            print(f"repeat {r + 1}: N = {args.n}, {args.per} actors/process, {args.steps} ticks: one router "
                  f"{one['ticks_per_s']:.2f} ticks/s (start-up {one['startup_s']} s), {SITES} chained "
                  f"{chained['ticks_per_s']:.2f} ticks/s (start-up {chained['startup_s']} s), ratio "
                  f"{chained['ticks_per_s'] / one['ticks_per_s']:.2f}; chained: {chained['deadline_drops']} deadline "
                  f"drops, {chained['lost']} lost, {chained['blips']} blips; one router: {one['deadline_drops']} "
                  f"deadline drops, {one['lost']} lost", flush=True)
    except KeyboardInterrupt:
        if not args.hop_sink:
            print("python -m bench.routers: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
