"""Transport over real Zenoh: two client sessions through an in-process Python router."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from agent import protocol as p
from agent.runtime.transport import RecentRing, Transport, make_config

pytestmark = [pytest.mark.integration, pytest.mark.timeout(30)]

RUN = "t"
REPO = Path(__file__).resolve().parents[2]


async def until(cond, timeout_s: float = 5.0, step_s: float = 0.02) -> None:
    """Poll `cond()` (network readiness, not logic) until true or fail."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        await asyncio.sleep(step_s)


async def wait_routed(pub: Transport, key: str, seen) -> None:
    """Put on `key` until the subscriber side has seen something (route is established)."""
    deadline = time.monotonic() + 5.0
    while not seen():
        assert time.monotonic() < deadline, "subscription never became routable"
        pub.put(key, b"ping")
        await asyncio.sleep(0.05)


async def test_put_subscribe_delivers_on_loop_thread(router):
    got: list[tuple[str, bytes, int]] = []
    async with Transport.client([router]) as a, Transport.client([router]) as b:
        b.subscribe(f"swarm/{RUN}/x/**",
                    lambda k, v: got.append((k, v, threading.get_ident())))
        await wait_routed(a, f"swarm/{RUN}/x/warm", lambda: got)
        msg = p.Cmd(tick=1, id=3, accel_mps2=[0.5, -0.5])
        a.put(f"swarm/{RUN}/x/cmd", p.encode(msg))
        await until(lambda: any(k.endswith("/cmd") for k, _, _ in got))
    key, payload, thread = next(g for g in got if g[0].endswith("/cmd"))
    assert key == f"swarm/{RUN}/x/cmd"
    assert p.decode("cmd", payload) == msg
    assert {t for _, _, t in got} == {threading.get_ident()}  # all on the loop thread


async def test_declared_keys_still_deliver_every_sample_and_stay_bounded(router, monkeypatch):
    """`declare_keys` only lets Zenoh cache the route of a key that arrives often: the wildcard
    subscriber still gets every sample under its own key, in order, declared or not, and the
    oldest declarations go once the session holds `_DECLARED_KEYS_MAX`."""
    import agent.runtime.transport as tmod

    monkeypatch.setattr(tmod, "_DECLARED_KEYS_MAX", 8)
    got: list[tuple[str, bytes]] = []
    keys = [f"swarm/{RUN}/d/{i}/cmd" for i in range(12)]
    async with Transport.client([router]) as a, Transport.client([router]) as b:
        b.subscribe(f"swarm/{RUN}/d/*/cmd", lambda k, v: got.append((k, v)))
        b.declare_keys(keys[:6])
        b.declare_keys(keys[:6])  # again: nothing new
        assert list(b._declared) == keys[:6]
        await wait_routed(a, keys[0], lambda: got)
        got.clear()
        b.declare_keys(keys[6:])  # 12 > 8: the first 4 are undeclared
        assert list(b._declared) == keys[4:]
        for rep in range(3):
            for i, k in enumerate(keys):
                a.put(k, bytes([rep, i]))
        await until(lambda: len(got) >= 36)
    assert got == [(k, bytes([rep, i])) for rep in range(3) for i, k in enumerate(keys)]


async def test_burst_of_2000_delivered_in_order_with_block(router):
    n = 2000
    key = p.nbr_key(RUN, (0, -1), 5, "state")
    async with Transport.client([router]) as a, Transport.client([router]) as b:
        q = b.queue_subscribe(p.nbr_cell_sub(RUN, (0, -1), "state"), maxsize=n + 100)
        await wait_routed(a, key, lambda: not q.empty())
        await asyncio.sleep(0.1)
        while not q.empty():
            q.get_nowait()
        for k in range(n):
            a.put(key, p.encode(p.State(tick=k, id=5, pos_m=[float(k), 0.0], vel_mps=[0.0, 0.0])))
        ticks = []
        while len(ticks) < n:
            k_, payload = await asyncio.wait_for(q.get(), 5.0)
            if payload == b"ping":
                continue
            ticks.append(p.decode("state", payload).tick)
        assert ticks == list(range(n))
        assert q.dropped == 0


async def test_queue_policies_bound_and_count():
    async with Transport() as t:  # standalone peer: local delivery, no network needed
        fifo = t.queue_subscribe("swarm/q/fifo", maxsize=3, policy="fifo")
        ring = t.queue_subscribe("swarm/q/ring", maxsize=3, policy="drop_oldest")
        for i in range(5):
            t.put("swarm/q/fifo", bytes([i]))
            t.put("swarm/q/ring", bytes([i]))
        await until(lambda: fifo.dropped + ring.dropped == 4)
        assert [fifo.get_nowait()[1][0] for _ in range(3)] == [0, 1, 2]
        assert [ring.get_nowait()[1][0] for _ in range(3)] == [2, 3, 4]
        assert fifo.dropped == 2 and ring.dropped == 2


async def test_drop_filter_simulates_loss(router):
    got = []
    lost = lambda key: key.endswith("/lost")  # noqa: E731
    async with Transport.client([router]) as a, \
            Transport.client([router], drop_filter=lost) as b:
        b.subscribe(f"swarm/{RUN}/f/*", lambda k, v: got.append(k.rsplit("/", 1)[1]))
        await wait_routed(a, f"swarm/{RUN}/f/warm", lambda: got)
        a.put(f"swarm/{RUN}/f/lost", b"1")
        a.put(f"swarm/{RUN}/f/kept", b"2")
        await until(lambda: "kept" in got)
        assert "lost" not in got and b.filtered == 1


async def test_subscription_close_stops_delivery(router):
    got = []
    async with Transport.client([router]) as a, Transport.client([router]) as b:
        sub = b.subscribe(f"swarm/{RUN}/c/*", lambda k, v: got.append(v))
        await wait_routed(a, f"swarm/{RUN}/c/warm", lambda: got)
        sub.close()
        n = len(got)
        a.put(f"swarm/{RUN}/c/after", b"late")
        await asyncio.sleep(0.3)
        assert len(got) == n and sub.closed


async def test_liveliness_token_appears_and_vanishes(router):
    events: list[tuple[int, bool]] = []
    async with Transport.client([router]) as watcher:
        early = Transport.client([router])
        await early.__aenter__()
        early.declare_token(p.alive_key(RUN, 1))
        await asyncio.sleep(0.2)
        watcher.watch_alive(p.alive_sub(RUN), lambda k, alive: events.append((p.alive_id(k), alive)))
        await until(lambda: (1, True) in events)  # history: already-alive token reported
        async with Transport.client([router]) as late:
            late.declare_token(p.alive_key(RUN, 2))
            await until(lambda: (2, True) in events)
        await until(lambda: (2, False) in events)  # session closed -> token gone
        await early.__aexit__(None, None, None)
        await until(lambda: (1, False) in events)


async def test_queryable_get_roundtrip(router):
    ring = RecentRing(maxlen=3)
    async with Transport.client([router]) as a, Transport.client([router]) as b:
        for tick in range(5):  # only the last 3 are kept
            ring.put(p.hist_key(RUN, 7, "state", tick),
                     p.encode(p.State(tick=tick, id=7, pos_m=[0.0, 0.0], vel_mps=[0.0, 0.0])))
        b.queryable(p.hist_queryable(RUN, 7), ring.query)
        b.queryable(f"swarm/{RUN}/echo/*", lambda key: key.encode())
        one: list = []
        deadline = time.monotonic() + 5.0
        while not one:
            assert time.monotonic() < deadline
            one = await a.get(p.hist_key(RUN, 7, "state", 4), timeout_s=1.0)
        assert [p.decode("state", v).tick for _, v in one] == [4]
        allr = await a.get(f"swarm/{RUN}/hist/7/state/*/0", timeout_s=2.0)
        assert sorted(p.decode("state", v).tick for _, v in allr) == [2, 3, 4]
        assert await a.get(p.hist_key(RUN, 7, "state", 0), timeout_s=1.0) == []
        t0 = time.monotonic()
        assert await a.get(f"swarm/{RUN}/echo/hi", timeout_s=2.0) == \
            [(f"swarm/{RUN}/echo/hi", f"swarm/{RUN}/echo/hi".encode())]
        assert time.monotonic() - t0 < 1.5  # finalised on return, no wait for the timeout


async def test_peer_mode_through_router_needs_gossip_and_listen(router):
    got = []
    cfg = lambda: make_config("peer", [router], ["tcp/127.0.0.1:0"])  # noqa: E731
    async with Transport(cfg()) as a, Transport(cfg()) as b:
        b.subscribe(f"swarm/{RUN}/peer/*", lambda k, v: got.append(v))
        await wait_routed(a, f"swarm/{RUN}/peer/x", lambda: got)


CHILD = textwrap.dedent("""
    import asyncio, sys
    from agent.runtime.transport import Transport, RecentRing, make_config
    async def main(ep):
        async with Transport(make_config("client", [ep]) if ep else None) as t:
            t.subscribe("swarm/exit/**", lambda k, v: None)
            t.queue_subscribe("swarm/exit/q", 8)
            t.declare_token("swarm/exit/alive/1")
            t.watch_alive("swarm/exit/alive/*", lambda k, a: None)
            t.queryable("swarm/exit/hist/**", RecentRing(4).query)
            t.put("swarm/exit/x", b"1")
            await t.get("swarm/exit/hist/1", timeout_s=0.5)
        print("closed", flush=True)
    asyncio.run(main(sys.argv[1] if len(sys.argv) > 1 else ""))
""")


@pytest.mark.parametrize("with_router", [True, False])
def test_clean_process_exit(router, with_router):
    args = [sys.executable, "-c", CHILD] + ([router] if with_router else [])
    t0 = time.monotonic()
    out = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=10)
    assert out.returncode == 0, out.stderr
    assert "closed" in out.stdout
    assert time.monotonic() - t0 < 10


def test_router_cli_serves_and_stops_on_sigterm():
    from conftest import free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "world.net.router", "--listen", ep], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"swarm-router listening on {ep}"), line + proc.stderr.read()

        async def probe():
            got = []
            async with Transport.client([ep]) as a, Transport.client([ep]) as b:
                b.subscribe("swarm/cli/*", lambda k, v: got.append(v))
                await wait_routed(a, "swarm/cli/x", lambda: got)

        asyncio.run(probe())
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_client_config_without_endpoint_rejected():
    with pytest.raises(ValueError, match="connect endpoint"):
        make_config("client")
