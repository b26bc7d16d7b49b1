"""`swarm-bridge mocap`: rigid bodies from a motion-capture system -> agents' ``obs``.

One bridge serves every body of one mocap system: ``--map body=id`` (repeatable, or a
``[map]`` table) names the bodies that are agents, ``--target body=index`` the ones
published as targets. Each tick (floor(t / dt_s) of the frame's receive time, the shared
wall clock of agent.core.clock) it publishes ``Obs`` on ``swarm/<run>/agent/<id>/obs`` for all
mapped bodies at once: position and velocity (a filtered finite difference) in the swarm
frame, no link set (a realtime node finds its neighbours by range among the states it
hears), the target bodies within range, the configured obstacles. Commands go out through
another path (a MAVLink bridge, a robot's own API): mocap for obs, as in the dissertation's
VICON + Rovio set-up. The pure part is bridges/mocap_track.py; the reader process that keeps
the deadlines is bridges/mocap_source.py.

Exit codes: 0 after a stop (SIGINT/SIGTERM or ``--duration-s``), 1 when the mocap server or
the Zenoh router cannot be reached or the stream stops, 2 for a bad command line or config.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.util
import json
import logging
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import msgspec

from agent import protocol as proto
from agent.runtime.transport import Transport, make_config
from bridges.mocap_config import MOCAP_TYPES, ConfigError, MocapConfig, load_mocap_config, parse_map
from bridges.mocap_source import MocapSource, SourceError
from bridges.mocap_track import MocapCore

__all__ = ["add_parser", "main_mocap", "MocapBridge", "BridgeError"]

log = logging.getLogger("swarm.bridge.mocap")

_POSE_ENC = msgspec.msgpack.Encoder()


class BridgeError(RuntimeError):
    """The bridge cannot go on (server or router unreachable, stream stopped); one line."""


class MocapBridge:
    """Reads frames from a `MocapSource`, turns them into obs (`MocapCore`), publishes them."""

    def __init__(self, cfg: MocapConfig, run: str, clock: Callable[[], float] = time.time) -> None:
        self.cfg, self.run, self.clock = cfg, run, clock
        self.core = MocapCore(cfg)
        self.what = f"{cfg.type} server at {cfg.host}" if cfg.type != "mock" else "mock mocap backend"
        self.source = MocapSource(cfg.type, cfg.connect_options(), what=self.what)
        self.started_s: float | None = None
        self.stopping = False
        """Set by a stop (signal, duration): the loop returns at the next frame."""
        self._end_s: float | None = None

    def summary(self) -> dict:
        out = {"type": self.cfg.type, "host": self.cfg.host, "run": self.run, "dt_s": self.cfg.dt_s,
               "reader_undecodable": self.source.undecodable, "reader_malformed": self.source.malformed,
               "reader_restarts": self.source.restarted, **self.core.summary()}
        return out

    def _mapped_seen(self) -> bool:
        return any(self.core.tracks[b].accepted for b in self.cfg.map)

    async def serve(self, connect: list[str], duration_s: float | None = None) -> None:
        """Connect (deadline ``connect_timeout_s``), then publish until `stopping` is set,
        ``duration_s`` has passed since the start, or the task is cancelled."""
        self._end_s = None if duration_s is None else self.clock() + duration_s
        cfg = self.cfg
        await self.source.start(cfg.connect_timeout_s)
        try:
            try:
                tr = Transport(make_config("client", connect))
                tr.open()
            except Exception as exc:  # zenoh.ZError: the router is not there
                why = str(exc).split("  at ")[0].strip()  # zenoh appends its source location
                raise BridgeError(f"cannot reach the Zenoh router at {', '.join(connect)}: {why}") from None
            try:
                await self._loop(tr)
            finally:
                tr.close()
        finally:
            await self.source.close()

    async def _loop(self, tr: Transport) -> None:
        cfg, core = self.cfg, self.core
        self.started_s = self.clock()
        first_deadline = self.started_s + cfg.connect_timeout_s
        next_stats = self.started_s + cfg.stats_every_s if cfg.stats_every_s > 0 else float("inf")
        while not self.stopping:
            if self._end_s is not None and self.clock() >= self._end_s:
                return
            timeout = cfg.stall_timeout_s
            if self._end_s is not None:
                timeout = max(0.05, min(timeout, self._end_s - self.clock() + 0.05))
            if not self._mapped_seen():
                timeout = max(0.05, min(timeout, first_deadline - self.clock()))
            try:
                t_s, bodies = await self.source.next_frame(timeout)
            except SourceError:
                if self._end_s is not None and self.clock() >= self._end_s:
                    return
                if not self._mapped_seen() and self.clock() >= first_deadline:
                    raise BridgeError(self._none_seen()) from None
                raise
            obs = core.frame(t_s, bodies)
            for o in obs:
                tr.put(proto.obs_key(self.run, o.id), proto.encode(o))
            if obs and cfg.publish_pose:
                for pose in core.poses(t_s):
                    tr.put(proto.pose_key(self.run, pose.id), _POSE_ENC.encode(pose))
            if obs:
                core.published(self.clock() - t_s)
            now = self.clock()
            if not self._mapped_seen() and now >= first_deadline:
                raise BridgeError(self._none_seen())
            if now >= next_stats:
                next_stats = now + cfg.stats_every_s
                log.info("mocap stats: %s", json.dumps(core.summary()["frames"]))

    def _none_seen(self) -> str:
        names = sorted(self.core.stats.unknown_bodies)
        streams = f"it streams {', '.join(names[:10])}{' ...' if len(names) > 10 else ''}" if names \
            else "it streams no rigid body"
        return (f"no mapped body ({', '.join(self.cfg.map)}) seen from the {self.what} within "
                f"{self.cfg.connect_timeout_s:g} s; {streams}")


# --------------------------------------------------------------------------- command line

def _targets(items: list[str]) -> list[dict]:
    out = []
    for item in items:
        body, sep, raw = item.partition("=")
        try:
            index = int(raw) if sep else 0
        except ValueError:
            index = -1
        if not body.strip() or index < 0:
            raise ConfigError(f"--target {item!r}: expected BODY or BODY=INDEX with INDEX a non-negative integer")
        out.append({"body": body.strip(), "index": index})
    return out


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``mocap`` to a ``swarm-bridge`` subparsers object."""
    p = subparsers.add_parser(
        "mocap", help="publish agents' obs from a motion-capture system (libmotioncapture)",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    p.add_argument("--type", choices=MOCAP_TYPES, help="the mocap system (or type = ... in --config)")
    p.add_argument("--host", help="the mocap server's address (default 127.0.0.1)")
    p.add_argument("--map", action="append", default=[], metavar="BODY=ID",
                   help="rigid body BODY is agent ID (repeatable; adds to the config's [map])")
    p.add_argument("--target", action="append", default=[], metavar="BODY[=INDEX]",
                   help="publish rigid body BODY as target INDEX (default 0) to every agent (repeatable)")
    p.add_argument("--config", metavar="FILE", help="bridge config, strict TOML (bridges/mocap_config.py)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set dt_s=0.01 --set frame.yaw_deg=90")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh router, e.g. tcp/127.0.0.1:7447 (repeatable; default that one)")
    p.add_argument("--run", default="default", help="run name: the swarm/<run>/ key prefix")
    p.add_argument("--duration-s", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--stats-out", metavar="FILE", help="write the frame-rate and dropout statistics here (JSON)")
    p.add_argument("--log-level", default="WARNING")
    p.set_defaults(func=main_mocap)
    return p


def _config(args: argparse.Namespace) -> MocapConfig:
    flags: dict = {}
    if args.type is not None:
        flags["type"] = args.type
    if args.host is not None:
        flags["host"] = args.host
    if args.map:
        flags["map"] = parse_map(args.map)
    if args.target:
        flags["targets"] = _targets(args.target)
    cfg = load_mocap_config(args.config, args.overrides, flags)
    cfg.check_complete()
    if args.duration_s is not None and not args.duration_s > 0:
        raise ConfigError("--duration-s: must be > 0")
    proto.obs_key(args.run, 0)  # a bad run name fails here, as a ValueError naming it
    return cfg


def main_mocap(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        cfg = _config(args)
    except ValueError as exc:  # ConfigError, a bad --run
        print(f"swarm-bridge mocap: error: {exc}", file=sys.stderr)
        return 2
    if cfg.type != "mock" and importlib.util.find_spec("motioncapture") is None:
        print("swarm-bridge mocap: error: the motioncapture package is not installed "
              "(pip install 'swarmsense[mocap]')", file=sys.stderr)
        return 2
    bridge = MocapBridge(cfg, args.run)
    connect = args.connect or ["tcp/127.0.0.1:7447"]

    async def main_async() -> int:
        loop = asyncio.get_running_loop()
        task = asyncio.current_task()

        def stop() -> None:
            bridge.stopping = True  # seen at the next frame, even if a cancellation got lost
            task.cancel()

        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop)
        try:
            await bridge.serve(connect, args.duration_s)
        except asyncio.CancelledError:
            return 0
        except (BridgeError, SourceError) as exc:
            print(f"swarm-bridge mocap: error: {exc}", file=sys.stderr)
            return 1
        return 0

    code = asyncio.run(main_async())
    summary = bridge.summary()
    if args.stats_out:
        Path(args.stats_out).write_text(json.dumps(summary, indent=2) + "\n")
    if bridge.started_s is not None:
        f = summary["frames"]
        print(f"swarm-bridge mocap: {f['frames']} frames at {f['rate_hz']} Hz, {f['ticks_published']} ticks published, "
              f"~{f.get('frames_missed_est', 0)} frames missed, obs latency p50 {f.get('latency_p50_ms')} ms",
              file=sys.stderr)
    return code
