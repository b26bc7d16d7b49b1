"""`swarm-bridge target`: a virtual target for hardware runs. It moves on a scenario's target
paths against the wall clock (t = 0 at ``--start-at``, default: now) and publishes each active
target's pose on ``target/<m>`` at ``--rate-hz``; bridges put it in their agents' obs, where
the world would. A tracked rigid body (the mocap bridge) can publish the same message instead.
"""

from __future__ import annotations

import asyncio
import time
from typing import Callable

from agent import protocol as proto
from agent.core.clock import wall_tick
from agent.runtime.transport import Transport

__all__ = ["TargetPublisher", "add_arguments", "main"]


class TargetPublisher:
    """Publishes ``paths`` (world.sim.physics.TargetPath) from wall time ``t0`` on."""

    def __init__(self, tr: Transport, run: str, paths, t0: float, dt_s: float, rate_hz: float = 20.0,
                 wall: Callable[[], float] = time.time) -> None:
        self.tr, self.run_id, self.paths, self.t0, self.dt_s = tr, run, paths, t0, dt_s
        self.rate_hz, self.wall = rate_hz, wall
        self.sent = 0

    def publish_once(self) -> None:
        now = self.wall()
        t = now - self.t0
        if t < 0:
            return
        tick = wall_tick(self.dt_s, now)
        for m, path in enumerate(self.paths):
            if path.active(t):
                msg = proto.TargetPose(tick, m, t, path.position(t).tolist(), path.velocity(t).tolist())
                self.tr.put(proto.target_key(self.run_id, m), proto.encode(msg))
                self.sent += 1

    async def run(self, duration_s: float | None = None) -> None:
        end = None if duration_s is None else self.wall() + duration_s
        while end is None or self.wall() < end:
            self.publish_once()
            await asyncio.sleep(1.0 / self.rate_hz)


def add_arguments(p) -> None:
    p.add_argument("--scenario", required=True, help="scenario whose [[targets]] paths the target follows")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--rate-hz", type=float, default=20.0)
    p.add_argument("--start-at", type=float, default=None, metavar="UNIX_S", help="wall time of t = 0 (default now)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")


def main(args) -> int:
    from world.engines.batch import target_paths
    from world.scenario import load_any_scenario

    sc = load_any_scenario(args.scenario, args.overrides)  # ScenarioError: exit 2 in the CLI
    if not sc.targets:
        raise ValueError(f"--scenario {args.scenario!r}: has no [[targets]]")
    if not args.rate_hz > 0:
        raise ValueError("--rate-hz: must be > 0")
    t0 = args.start_at if args.start_at is not None else time.time()

    async def go() -> None:
        from agent.runtime.transport import make_config

        async with Transport(make_config("client", args.connect)) as tr:
            await TargetPublisher(tr, args.run, target_paths(sc), t0, sc.sim.dt_s, args.rate_hz).run(args.duration)

    asyncio.run(go())
    return 0
