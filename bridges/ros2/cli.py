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

__all__ = ["add_arguments", "main"]


def add_arguments(p) -> None:
    p.add_argument("--config", default=None, metavar="ROS2_TOML", help="bridge config (docs/ros2.md; default: every default)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--hz", type=float, default=None, help="ROS 2 updates per second at most (publish.hz)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--stats-out", type=Path, default=None, metavar="FILE", help="write the summary as JSON here")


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
    from agent.runtime.transport import Transport, make_config
    from bridges.ros2.bridge import Ros2Bridge
    from bridges.ros2.config import load_ros2_config

    cfg = load_ros2_config(args.config, args.overrides)  # ConfigError: one line, exit 2 (bridges/cli.py)
    if args.hz is not None and not args.hz > 0:
        raise ValueError("--hz: must be > 0")
    out: dict = {}

    async def go() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        async with Transport(make_config("client", args.connect)) as tr:
            bridge = Ros2Bridge(cfg, args.run, tr, hz=args.hz)
            try:
                await bridge.run(args.duration, stop)
            finally:
                out.update(bridge.summary())

    asyncio.run(go())
    print(summary_line(out), file=sys.stderr)
    if args.stats_out is not None:
        args.stats_out.write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0
