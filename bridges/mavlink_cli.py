"""The ``swarm-bridge mavlink`` subcommand: flags, the asyncio main, the exit summary."""

from __future__ import annotations

import asyncio
import json
import signal
import sys
from bridges.config import load_bridge_config
from bridges.link import VehicleLink
from agent.runtime.transport import Transport, make_config
from bridges.mavlink import MavlinkBridge

__all__ = ["add_arguments", "main"]


class _closing:
    def __init__(self, tr) -> None:
        self.tr = tr

    async def __aenter__(self):
        return self.tr

    async def __aexit__(self, *exc) -> None:
        self.tr.close()

VERBS = ("fly", "arm", "takeoff", "land", "hold")


def add_arguments(p) -> None:
    p.add_argument("--id", type=int, required=True, help="the agent id this vehicle is")
    p.add_argument("--vehicle", required=True, metavar="CONN",
                   help="pymavlink connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyUSB0,57600")
    p.add_argument("--config", default=None, metavar="FILE", help="bridge.toml (default: every default)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a bridge config key, e.g. --set vehicle.system_id=3")
    p.add_argument("--verb", choices=VERBS, default="fly",
                   help="fly (default): take off, fly the agent's commands, land at the stop; or one verb "
                        "and exit (arm, takeoff, land, hold)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="fly for S seconds, then stop")


def main(args) -> int:

    cfg = load_bridge_config(args.config, args.overrides)
    if args.id < 0:
        raise ValueError(f"--id: must be >= 0, got {args.id}")
    v = cfg.vehicle
    summary: dict = {}

    async def go() -> None:
        import zenoh


        link = VehicleLink(args.vehicle, sysid=v.system_id, compid=v.component_id, gcs_sysid=v.gcs_system_id,
                           autopilot=v.autopilot, command_timeout_s=v.command_timeout_s)
        link.open()
        try:
            try:
                tr = Transport(make_config("client", args.connect))
                tr.open()
            except zenoh.ZError as exc:
                raise RuntimeError(f"--connect {' '.join(args.connect)}: cannot reach the Zenoh router "
                                   f"({str(exc).split(' at ')[0]})") from None
            async with _closing(tr):
                bridge = MavlinkBridge(cfg, args.id, args.run, link, tr)
                loop = asyncio.get_running_loop()
                task = asyncio.current_task()

                def on_signal() -> None:  # first: land and stop; second: give up at once
                    if bridge._stop.is_set():
                        task.cancel()
                    bridge._stop.set()

                for sig in (signal.SIGINT, signal.SIGTERM):
                    loop.add_signal_handler(sig, on_signal)
                try:
                    if args.verb == "fly":
                        await bridge.run(args.duration)
                    else:
                        await bridge.connect()
                        if args.verb == "arm":
                            await link.arm()
                        elif args.verb == "takeoff":
                            await bridge.take_off()
                        elif args.verb == "land":
                            await link.land()
                        else:
                            await link.hold()
                finally:
                    summary.update(__import__("msgspec").to_builtins(bridge.status()))
        finally:
            link.close()

    try:
        asyncio.run(go())
    except asyncio.CancelledError:
        pass
    finally:
        if summary:
            print(f"swarm-bridge mavlink: summary {json.dumps(summary, sort_keys=True)}", file=sys.stderr)
    return 0
