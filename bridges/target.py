"""`swarm-bridge target`: a virtual target for hardware runs, fed by arguments or a file. It moves on
its path against the wall clock (t = 0 at ``--start-at``, default: now) and publishes each active
target's pose on ``target/<m>`` at ``--rate-hz``; bridges put it in their agents' obs, where the world
would. A tracked rigid body (the mocap bridge) can publish the same message instead.

Paths: ``--at X,Y[,Z]`` a fixed point (repeatable: one target each), ``--waypoints FILE`` a CSV of
``t_s,x,y[,z]`` rows (straight lines between them, held at the last). A scenario's own
``[[targets]]`` paths are published by ``swarm target SCENARIO`` (world/cli/target.py), which
needs the simulator installed; this module never imports it.
"""

from __future__ import annotations

import asyncio
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from agent import protocol as proto
from agent.core.clock import wall_tick
from agent.runtime.connect import connected
from agent.runtime.transport import Transport, make_config

__all__ = ["TargetPublisher", "WaypointPath", "parse_point", "read_waypoints", "publish", "add_publish_arguments", "add_arguments", "main"]


@dataclass(frozen=True)
class WaypointPath:
    """A target through timed waypoints: straight lines between them, held at the last one."""

    t_s: np.ndarray
    """(k,) increasing times [s from t = 0]."""
    q_m: np.ndarray
    """(k, dim) positions [m; world frame]."""

    def active(self, t: float) -> bool:
        return t >= float(self.t_s[0])

    def position(self, t: float) -> np.ndarray:
        return np.array([np.interp(t, self.t_s, self.q_m[:, d]) for d in range(self.q_m.shape[1])])

    def velocity(self, t: float) -> np.ndarray:
        k = int(np.searchsorted(self.t_s, t, side="right"))
        if k <= 0 or k >= len(self.t_s):
            return np.zeros(self.q_m.shape[1])
        return (self.q_m[k] - self.q_m[k - 1]) / (self.t_s[k] - self.t_s[k - 1])


def parse_point(text: str) -> WaypointPath:
    """``X,Y[,Z]`` -> a fixed target from t = 0."""
    try:
        q = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"--at {text!r}: expected X,Y or X,Y,Z in metres") from None
    if len(q) not in (2, 3) or not np.all(np.isfinite(q)):
        raise ValueError(f"--at {text!r}: expected X,Y or X,Y,Z in metres")
    return WaypointPath(np.array([0.0]), np.array([q]))


def read_waypoints(path: str) -> WaypointPath:
    """A CSV of ``t_s,x,y[,z]`` rows (``#`` comments, blank lines allowed) -> a WaypointPath."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ValueError(f"--waypoints {path}: {exc.strerror}") from None
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            row = [float(v) for v in line.split(",")]
        except ValueError:
            raise ValueError(f"--waypoints {path}:{n}: expected t_s,x,y[,z] numbers, got {line!r}") from None
        if len(row) not in (3, 4) or (rows and len(row) != len(rows[0])) or not np.all(np.isfinite(row)):
            raise ValueError(f"--waypoints {path}:{n}: expected t_s,x,y[,z] (the same width on every row)")
        if rows and row[0] <= rows[-1][0]:
            raise ValueError(f"--waypoints {path}:{n}: times must increase ({row[0]} after {rows[-1][0]})")
        rows.append(row)
    if not rows:
        raise ValueError(f"--waypoints {path}: no waypoint in the file")
    a = np.array(rows)
    return WaypointPath(a[:, 0], a[:, 1:])

class TargetPublisher:
    """Publishes ``paths`` (anything with ``active(t)``, ``position(t)``, ``velocity(t)``: a WaypointPath,
    the simulator's TargetPath) from wall time ``t0`` on."""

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


def publish(connect: list[str], run: str, paths, dt_s: float, rate_hz: float, start_at: float | None,
            duration_s: float | None, connect_timeout_s: float = 30.0) -> int:
    """Publish ``paths`` until ``duration_s`` (None: until interrupted); used by both target verbs.
    A router that cannot be reached within ``connect_timeout_s`` is a RuntimeError (exit 1)."""
    if not rate_hz > 0:
        raise ValueError("--rate-hz: must be > 0")
    t0 = start_at if start_at is not None else time.time()

    async def go() -> int:
        async with connected(make_config("client", connect), connect, connect_timeout_s,
                             lambda m: print(m, file=sys.stderr, flush=True), "swarm target") as tr:
            pub = TargetPublisher(tr, run, paths, t0, dt_s, rate_hz)
            await pub.run(duration_s)
            return pub.sent

    try:
        sent = asyncio.run(go())
    except KeyboardInterrupt:
        print("swarm target: interrupted", file=sys.stderr)
        return 130
    print(f"swarm target: published {sent} target poses", flush=True)
    return 0


def add_publish_arguments(p) -> None:
    """The flags both target verbs share (swarm-bridge target, swarm target)."""
    p.add_argument("--rate-hz", type=float, default=20.0)
    p.add_argument("--start-at", type=float, default=None, metavar="UNIX_S", help="wall time of t = 0 (default now)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                   help="keep retrying to reach the router for up to S seconds (default 30)")


def add_arguments(p) -> None:
    p.add_argument("--at", action="append", default=[], metavar="X,Y[,Z]", help="a fixed target (repeatable)")
    p.add_argument("--waypoints", action="append", default=[], metavar="FILE",
                   help="a target through the CSV's t_s,x,y[,z] rows (repeatable)")
    p.add_argument("--dt", type=float, default=0.01, metavar="S", help="the agents' tick length (stamps the ticks)")
    add_publish_arguments(p)


def main(args) -> int:
    paths = [parse_point(a) for a in args.at] + [read_waypoints(f) for f in args.waypoints]
    if not paths:
        raise ValueError("give --at X,Y[,Z] or --waypoints FILE (a scenario's paths: swarm target SCENARIO)")
    if not args.dt > 0:
        raise ValueError("--dt: must be > 0")
    return publish(args.connect, args.run, paths, args.dt, args.rate_hz, args.start_at, args.duration,
                   max(0.0, args.connect_timeout))
