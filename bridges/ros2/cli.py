"""`swarm-bridge ros2 [--config ros2.toml] [--set KEY=VALUE]... [--hz HZ] [--duration S]`.

Runs until the world's ``ctl`` stop, ``--duration`` or SIGINT/SIGTERM, then prints a one-line
summary (and ``--stats-out FILE``: the whole summary as JSON). A bad config is one line, exit 2.
"""

from __future__ import annotations

import asyncio
import json
import signal
import sys
from pathlib import Path

from agent.runtime.connect import connected
from agent.runtime.transport import make_config
from bridges.ros2.bridge import Ros2Bridge
from bridges.ros2.config import load_ros2_config

__all__ = ["add_arguments", "main"]


def add_arguments(p) -> None:
    p.add_argument("--config", default=None, metavar="ROS2_TOML", help="bridge config (docs/ros2.md; default: every default)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--hz", type=float, default=None, help="ROS 2 updates per second at most (publish.hz)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--stats-out", type=Path, default=None, metavar="FILE", help="write the summary as JSON here")
    p.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                   help="keep retrying (with back-off) to reach the router for up to S seconds (default 30; 0: once)")


def summary_line(s: dict) -> str:
    c = s["counts"]
    lat = s["latency_ms"]
    dropped = sum(s["ros_dropped"].values())
    robots = "; ".join(f"robot {i}: {r['state']}, {r['counts'].get('setpoints', 0)} commands, "
                       f"{sum(r['refused'].values())} refused, {r['counts'].get('failsafes', 0)} failsafes"
                       for i, r in s["robots"].items())
    return (f"swarm-bridge ros2: {c.get('published', 0)} snapshots ({c.get('poses', 0)} poses) published, "
            f"latency p50 {lat.get('p50', float('nan'))} ms p99 {lat.get('p99', float('nan'))} ms, "
            f"{c.get('goals', 0)} goals in, {dropped} ROS samples dropped" + (f"; {robots}" if robots else ""))


def main(args) -> int:
    cfg = load_ros2_config(args.config, args.overrides)  # ConfigError: one line, exit 2 (bridges/cli.py)
    if args.hz is not None and not args.hz > 0:
        raise ValueError("--hz: must be > 0")
    out: dict = {}
    interrupted = [False]

    async def go() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        task = asyncio.current_task()
        up = [False]

        def on_signal() -> None:  # connected: stop cleanly with the summary; still connecting: give up
            interrupted[0] = True
            stop.set()
            if not up[0]:
                task.cancel()

        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, on_signal)
        say = lambda m: print(m, file=sys.stderr)  # noqa: E731
        try:
            async with connected(make_config("client", args.connect), args.connect, args.connect_timeout, say,
                                 "swarm-bridge ros2") as tr:
                up[0] = True
                bridge = Ros2Bridge(cfg, args.run, tr, hz=args.hz)
                try:
                    await bridge.run(args.duration, stop)
                finally:
                    out.update(bridge.summary())
        except asyncio.CancelledError:
            if not interrupted[0]:
                raise

    asyncio.run(go())  # ConnectTimeout / ConnectRefused (RuntimeError): one line, exit 1 (bridges/cli.py)
    if not out:
        print("swarm-bridge ros2: interrupted before reaching the router; nothing published", file=sys.stderr)
        return 130
    print(summary_line(out), file=sys.stderr)
    if args.stats_out is not None:
        args.stats_out.write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0
