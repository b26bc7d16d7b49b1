"""`swarm bench`'s ros2 rows: what `swarm-bridge ros2` republishes, and what it adds to the latency.

Closed loop on one machine, through a Zenoh router on 127.0.0.1: a feeder session puts a
``Truth`` of N agents on ``world/truth`` and waits for the bridge's last ROS 2 message of that
snapshot (PoseArray alone, or the whole set: PoseArray, N Odometry, MarkerArray, /tf,
DiagnosticArray), then puts the next. Snapshots per second x N = poses per second republished;
the loop time is the latency Zenoh in -> ROS 2 out. Side by side, the same loop through a plain
relay on the bridge's session (the Truth bytes forwarded unchanged to another key): the transport
floor. The ratio bridge / relay says what the conversion costs on top of Zenoh.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time

import numpy as np
import zenoh

from agent import protocol as proto
from agent.runtime.transport import Transport, make_config
from bench.suite import Log, Row
from bridges.ros2 import wire
from bridges.ros2.bridge import Ros2Bridge
from bridges.ros2.config import parse_ros2_config
from world.net.router import Router

__all__ = ["measure", "rows"]

RUN = "bench-ros2"


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _truth(n: int, k: int) -> bytes:
    rng = np.random.default_rng(k)
    q = rng.uniform(-50, 50, (n, 2))
    return proto.encode(proto.Truth(k, 0.01 * k, list(range(n)), q.tolist(), rng.normal(size=(n, 2)).tolist(),
                                    [[0.0, 0.0, 1.0, 0.0]], []))


def measure(n: int, mode: str, seconds: float) -> dict:
    """``mode``: ``poses`` (PoseArray only), ``all`` (every message), ``relay`` (no bridge)."""
    ep = f"tcp/127.0.0.1:{_port()}"
    sets = {"poses": ["publish.per_agent='none'", "publish.markers=''", "publish.tf=false", "publish.diagnostics=''"],
            "all": [], "relay": []}[mode]
    cfg = parse_ros2_config("", ["publish.hz=1000000.0", "publish.groups=false", "target.topic=''", *sets])
    last_key = (wire.data_key(0, "/swarm/poses", "geometry_msgs/msg/PoseArray") if mode == "poses" else
                wire.data_key(0, "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray") if mode == "all" else "bench/relay")
    payloads = [_truth(n, k) for k in range(8)]
    done = threading.Event()
    loops: list[float] = []
    stop = threading.Event()

    def feed(sess) -> None:
        k = 0
        while not stop.is_set():
            done.clear()
            t0 = time.perf_counter()
            sess.put(proto.truth_key(RUN), payloads[k % len(payloads)])
            if not done.wait(10.0):
                break
            loops.append(time.perf_counter() - t0)
            k += 1

    with Router([ep]):
        feeder = zenoh.open(make_config("client", [ep]))
        sub = feeder.declare_subscriber(last_key, lambda s: done.set())

        async def main() -> None:
            async with Transport(make_config("client", [ep])) as tr:
                if mode == "relay":
                    tr.subscribe(proto.truth_key(RUN), lambda k, b: tr.put("bench/relay", b))
                    task = None
                else:
                    bridge = Ros2Bridge(cfg, RUN, tr)
                    bridge.start()
                    task = asyncio.create_task(bridge.run())
                await asyncio.sleep(1.0)  # declarations settle
                th = threading.Thread(target=feed, args=(feeder,), daemon=True)
                th.start()
                await asyncio.sleep(seconds)
                stop.set()
                await asyncio.to_thread(th.join, 15.0)
                if task is not None:
                    bridge.stop()
                    await task

        asyncio.run(main())
        sub.undeclare()
        feeder.close()
    lat = np.asarray(loops[1:] or [float("nan")])
    snaps = len(loops) / seconds
    return {"n": n, "mode": mode, "snapshots_per_s": round(snaps, 2), "poses_per_s": round(snaps * n, 1),
            "loop_p50_ms": round(1e3 * float(np.median(lat)), 3), "loop_p99_ms": round(1e3 * float(np.quantile(lat, 0.99)), 3)}


def rows(quick: bool, log: Log) -> list[Row]:
    seconds = 2.0 if quick else 5.0
    out: list[Row] = []
    for n in (120, 1000):
        relay = measure(n, "relay", seconds)
        for mode, what in (("poses", "PoseArray"), ("all", "PoseArray + Odometry x N + markers + /tf + diagnostics")):
            m = measure(n, mode, seconds)
            log(f"  swarm-bridge ros2, N = {n}, {what}: {m['poses_per_s']:.0f} poses/s, loop p50 {m['loop_p50_ms']} ms "
                f"(plain relay {relay['loop_p50_ms']} ms, {relay['snapshots_per_s']:.0f} snapshots/s)")
            out.append(Row(f"ros2/{mode}/poses_per_s/n={n}", f"swarm-bridge ros2, poses/s republished, {what}, N = {n}",
                           m["poses_per_s"], "poses/s", reference=relay["poses_per_s"],
                           reference_name="plain Zenoh relay of the Truth", n=n, series=f"ros2 {mode}", extra=m))
            out.append(Row(f"ros2/{mode}/latency_p50_ms/n={n}", f"swarm-bridge ros2, Zenoh in -> ROS 2 out, p50, {what}, N = {n}",
                           m["loop_p50_ms"], "ms", reference=relay["loop_p50_ms"], reference_name="plain Zenoh relay",
                           n=n, extra={"p99_ms": m["loop_p99_ms"], "relay_p99_ms": relay["loop_p99_ms"]}))
    return out


if __name__ == "__main__":
    for n in (120, 1000):
        for mode in ("relay", "poses", "all"):
            print(measure(n, mode, 3.0))
