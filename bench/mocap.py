"""`swarm bench`'s mocap row: frame rate, dropout and obs latency of `swarm-bridge mocap`.

An emulated OptiTrack server (world/emulators/natnet.py) streams ``bodies`` rigid bodies at ``rate_hz``
through libmotioncapture's NatNet parser (the bridge's reader process) into the bridge, which
publishes obs over a Zenoh router on 127.0.0.1 to a subscriber in this process. Reported: the
frame rate the bridge saw, frames it estimates the stream missed, per-body dropout, and two
latencies: frame receipt -> obs published (inside the bridge) and frame receipt -> obs received
by the subscriber (through Zenoh). Server, bridge and subscriber share this machine's cores.
"""

from __future__ import annotations

import asyncio
import socket
import time

import msgspec
import numpy as np
from agent import protocol as proto
from agent.runtime.transport import Transport, make_config
from bridges.mocap import MocapBridge
from bridges.mocap_config import MocapConfig
from world.emulators.natnet import NatNetServer
from world.net.router import Router

__all__ = ["measure"]


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(rate_hz: float = 240.0, bodies: int = 10, seconds: float = 5.0, dt_s: float = 0.01) -> dict:

    names = {f"rb{i}": i + 1 for i in range(bodies)}
    ep = f"tcp/127.0.0.1:{_port()}"
    e2e: list[float] = []
    with Router([ep]), NatNetServer(names, rate_hz) as srv:
        for i, name in enumerate(names):
            srv.set_pose(name, (float(i), 0.0, 0.0))
        cfg = msgspec.convert({"type": "optitrack", "host": "127.0.0.1", "dt_s": dt_s,
                               "options": {"port_command": str(srv.command_port)},
                               "map": {n: i for i, n in enumerate(names)}, "stats_every_s": 0.0}, MocapConfig)
        bridge = MocapBridge(cfg, "bench")

        def on_obs(key: str, payload: bytes) -> None:
            msg = proto.decode("obs", payload)
            if msg is not None:
                e2e.append(time.time() - msg.t_s)

        async def main() -> None:
            async with Transport(make_config("client", [ep])) as tr:
                tr.subscribe("swarm/bench/agent/*/obs", on_obs)
                await bridge.serve([ep], seconds)

        asyncio.run(main())
        sent = srv.frames_sent
    s = bridge.summary()
    f = s["frames"]
    lat = np.asarray(e2e)
    missing = sum(b["missing_frames"] for b in s["bodies"].values())
    return {"what": "swarm-bridge mocap, emulated OptiTrack (NatNet 4.1) via libmotioncapture",
            "bodies": bodies, "server_rate_hz": rate_hz, "dt_s": dt_s, "seconds": seconds,
            "server_frames_sent": sent, "frames_seen": f["frames"], "rate_hz": f["rate_hz"],
            "frames_missed_est": f.get("frames_missed_est"), "dropout_fraction_est": f.get("dropout_fraction_est"),
            "interval_p99_ms": f.get("interval_p99_ms"), "body_missing_frames": missing,
            "ticks_published": f["ticks_published"],
            "bridge_latency_p50_ms": f.get("latency_p50_ms"), "bridge_latency_p99_ms": f.get("latency_p99_ms"),
            "obs_latency_p50_ms": round(1e3 * float(np.quantile(lat, 0.5)), 3) if lat.size else None,
            "obs_latency_p99_ms": round(1e3 * float(np.quantile(lat, 0.99)), 3) if lat.size else None}


if __name__ == "__main__":
    import json

    print(json.dumps(measure(), indent=2))
