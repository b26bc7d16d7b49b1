"""`swarm-agent`: run one sensor node (or, for the launcher, a few node actors) against
any world or bridge reachable over Zenoh."""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from pathlib import Path

__all__ = ["main", "load_any_scenario", "parse_ids"]


def load_any_scenario(spec: str, overrides: list[str]):
    """A scenario by name, .toml path, or the launcher's resolved .msgpack file."""
    import msgspec

    from world.scenario import Scenario, load_scenario

    if spec.endswith(".msgpack"):
        return msgspec.msgpack.decode(Path(spec).read_bytes(), type=Scenario)
    return load_scenario(spec, overrides)


def parse_ids(text: str) -> list[int]:
    """'3' -> [3]; '0-9' -> [0..9]; '1,4,7' -> [1, 4, 7]."""
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            lo, hi = part.split("-", 1)
            out.extend(range(int(lo), int(hi) + 1))
        else:
            out.append(int(part))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="swarm-agent", description="one swarmsense sensor node")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--id", type=int, help="this node's agent id")
    g.add_argument("--ids", help="several node actors in this process, e.g. 0-9 (launcher use)")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                    help="Zenoh router/peer to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    ap.add_argument("--run", default="default", help="run name: the swarm/<run>/ key prefix")
    ap.add_argument("--scenario", required=True, help="scenario name or path (the agent reads its law and gains)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--log-level", default="WARNING")
    args = ap.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")

    from agent.config import node_settings
    from agent.node import run_host
    from world.scenario import ScenarioError
    from world.to_agent import agent_config

    try:
        sc = load_any_scenario(args.scenario, args.overrides)
        ids = [args.id] if args.id is not None else parse_ids(args.ids)
        bad = [i for i in ids if not 0 <= i < sc.swarm.n]
        if bad:
            raise ScenarioError(f"--id: {bad} outside 0..{sc.swarm.n - 1} (swarm.n = {sc.swarm.n})")
    except (ScenarioError, ValueError) as exc:
        print(f"swarm-agent: error: {exc}", file=sys.stderr)
        return 2
    connect = args.connect or ["tcp/127.0.0.1:7447"]
    cfg = agent_config(sc)
    settings = [node_settings(cfg, args.run, i) for i in ids]

    async def main_async() -> None:
        loop = asyncio.get_running_loop()
        task = asyncio.current_task()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        try:
            await run_host(connect, args.run, settings)
        except asyncio.CancelledError:
            pass

    asyncio.run(main_async())
    return 0


if __name__ == "__main__":
    sys.exit(main())
