"""`swarm bench`'s Crazyflie rows: command-to-setpoint latency and setpoint rate per Crazyflie,
with 10 (3 with ``--quick``) on one link and with 1, side by side in one run.

One `swarm-bridge crazyflie` process flies every Crazyflie of a simulated fleet
(world/emulators/crazyflie.py) over cflib's ``udp://`` driver, as one Crazyradio would, with
poses from a mocap view of the fleet (world/emulators/crazyflie_mocap.py). This process plays
the agents: every 1 / ``hz`` s a ``Cmd`` for each Crazyflie whose x acceleration encodes a
sequence number ((s + 0.5) mm/s^2, the sign alternating so the vehicles stay put). The fleet
records each full-state setpoint's arrival and feed-forward; the latency of command s is its
publication -> the first setpoint carrying s at the simulated Crazyflie (Zenoh, the bridge,
cflib, UDP). The setpoint rate is what each simulated Crazyflie received per second while
commanded, against the bridge's ``vehicle.setpoint_hz``.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import tomli_w

from agent import protocol as proto
from agent.core.clock import wall_tick
from agent.runtime.transport import Transport, make_config
from bench.suite import Log, Row
from world.emulators.crazyflie import CrazyflieFleet
from world.emulators.crazyflie_mocap import CrazyflieMocap
from world.engines.spawn import child_env, free_port, reap
from world.engines.spawn import free_udp_block
from world.net.router import Router

__all__ = ["measure", "rows"]

ORDER = 60
DT = 0.02


def _config(tmp: Path, hz: float) -> Path:
    cfg = {"swarm": {"dt_s": DT, "dim": 2},
           "vehicle": {"takeoff_alt_m": 0.5, "takeoff_s": 1.0, "setpoint_hz": hz, "state_log_ms": 100,
                       "cache_dir": str(tmp / "toc"), "connect_timeout_s": 60.0, "takeoff_timeout_s": 60.0},
           "safety": {"cmd_timeout_s": 2.0, "position_timeout_s": 2.0, "link_timeout_s": 3.0, "hover_land_s": 5.0,
                      "max_accel_mps2": 3.0, "min_separation_m": 0.0}}
    path = tmp / "crazyflie.toml"
    path.write_text(tomli_w.dumps(cfg))
    return path


def measure(n: int = 10, seconds: float = 10.0, hz: float = 50.0) -> dict:
    """One bridge process, n simulated Crazyflies, ``seconds`` of commands at ``hz``."""
    fleet = CrazyflieFleet([[1.0 * i, 0.0, 0.0] for i in range(n)], free_udp_block(n)).start_thread()
    fleet.trace = {i: [] for i in range(n)}
    ep = f"tcp/127.0.0.1:{free_port()}"
    run = f"bench-cf-{n}"
    sent: dict[int, float] = {}
    status: dict[int, proto.BridgeStatus] = {}
    window: list[float] = []
    procs: list[subprocess.Popen] = []

    def on_status(key: str, payload: bytes) -> None:
        st = proto.decode_bridge_status(payload)
        if st is not None:
            status[st.id] = st

    async def body(tmp: Path) -> None:
        with Router([ep]):
            async with Transport(make_config("client", [ep])) as tr:
                tr.subscribe(proto.bridge_status_sub(run), on_status)
                stop = asyncio.Event()
                feed = asyncio.create_task(CrazyflieMocap(tr, run, fleet, dt_s=DT, dim=2).run(stop=stop))
                log = open(tmp / "bridge.log", "wb")
                procs.append(subprocess.Popen(
                    [sys.executable, "-m", "bridges.cli", "crazyflie",
                     *(w for i in range(n) for w in ("--vehicle", f"{i}={fleet.uri(i)}")),
                     "--connect", ep, "--run", run, "--config", str(_config(tmp, hz))],
                    stdin=subprocess.DEVNULL, stdout=log, stderr=log, env=child_env()))
                end = time.monotonic() + 120.0
                while not all(i in status and status[i].state == "hold" for i in range(n)):
                    if time.monotonic() > end or procs[0].poll() is not None:
                        raise RuntimeError(f"crazyflie bench: bridges not up: "
                                           f"{(tmp / 'bridge.log').read_text(errors='replace')[-600:]}")
                    await asyncio.sleep(0.05)
                tokens = [tr.declare_token(proto.alive_key(run, i)) for i in range(n)]
                t0 = time.monotonic()
                seq = 0
                while (now := time.monotonic()) - t0 < seconds:
                    seq += 1
                    s = seq % 1000 + 1
                    a = (s + 0.5) / 1000.0 * (1 if seq % 2 else -1)
                    k = wall_tick(DT, time.time())
                    sent[int(a * 1000)] = time.monotonic()
                    for i in range(n):
                        tr.put(proto.cmd_key(run, i), proto.encode(proto.Cmd(k, i, [a, 0.0])))
                    await asyncio.sleep(max(0.0, 1.0 / hz - (time.monotonic() - now)))
                window.extend([t0, time.monotonic()])
                tr.put(proto.ctl_key(run), proto.encode(proto.Control("stop", -1)))
                end = time.monotonic() + 30.0
                while not all(status[i].state in ("landed", "landing_timeout") for i in range(n)) \
                        and time.monotonic() < end:
                    await asyncio.sleep(0.05)
                for t in tokens:
                    t.close()
                stop.set()
                await feed

    try:
        with tempfile.TemporaryDirectory(prefix="bench-cf-") as tmp:
            asyncio.run(body(Path(tmp)))
            procs[0].wait(30.0)
    finally:
        reap(procs, term_s=5.0)
        fleet.stop_thread()
    t0, t1 = window
    lat, rates = [], []
    for i in range(n):
        seen: set[int] = set()
        trace = [(t, ax) for t, ax in fleet.trace[i] if t0 <= t <= t1 + 0.2]
        for t, ax in trace:
            if ax in sent and ax not in seen and t >= sent[ax]:
                seen.add(ax)
                lat.append(t - sent[ax])
        rates.append(sum(1 for t, _ax in trace if t <= t1) / (t1 - t0))
    lat_ms = np.asarray(lat) * 1000.0
    return {"n": n, "hz": hz, "seconds": round(t1 - t0, 2), "commands": len(sent),
            "answered": len(lat), "p50_ms": round(float(np.percentile(lat_ms, 50)), 2) if len(lat) else None,
            "p99_ms": round(float(np.percentile(lat_ms, 99)), 2) if len(lat) else None,
            "setpoint_hz_median": round(float(np.median(rates)), 1), "setpoint_hz_min": round(float(min(rates)), 1),
            "bridge_internal_p50_ms": float(np.median([status[i].latency_ms.get("internal_p50", np.nan)
                                                       for i in range(n)]))}


def rows(quick: bool, log: Log) -> list[Row]:
    n, seconds = (3, 4.0) if quick else (10, 10.0)
    one = measure(1, seconds)
    many = measure(n, seconds)
    for m in (one, many):
        log(f"  crazyflie, {m['n']} on one link: cmd -> setpoint p50 {m['p50_ms']} ms, p99 {m['p99_ms']} ms, "
            f"{m['setpoint_hz_median']} setpoints/s per Crazyflie (min {m['setpoint_hz_min']}, asked {m['hz']:g})")
    return [
        Row("crazyflie/cmd_to_setpoint_p50_ms/n=1", "Crazyflie bridge, 1 on one link, cmd -> setpoint at the vehicle, p50",
            one["p50_ms"], "ms", extra=one),
        Row(f"crazyflie/cmd_to_setpoint_p50_ms/n={n}",
            f"Crazyflie bridge, {n} on one link, cmd -> setpoint at the vehicle, p50", many["p50_ms"], "ms",
            reference_key="crazyflie/cmd_to_setpoint_p50_ms/n=1", extra=many),
        Row(f"crazyflie/cmd_to_setpoint_p99_ms/n={n}",
            f"Crazyflie bridge, {n} on one link, cmd -> setpoint at the vehicle, p99", many["p99_ms"], "ms"),
        Row(f"crazyflie/setpoint_hz/n={n}", f"Crazyflie bridge, {n} on one link, setpoints/s per Crazyflie (median)",
            many["setpoint_hz_median"], "Hz", reference=many["hz"], reference_name="vehicle.setpoint_hz",
            goal=">= 0.9"),
    ]
