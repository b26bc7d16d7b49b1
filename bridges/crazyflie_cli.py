"""The ``swarm-bridge crazyflie`` subcommand: flags, the asyncio main, the exit summary."""

from __future__ import annotations

import asyncio
import json
import signal
import sys

__all__ = ["add_arguments", "main"]


def add_arguments(p) -> None:
    p.add_argument("--id", type=int, required=True, help="the agent id this Crazyflie is")
    p.add_argument("--uri", default=None,
                   help="cflib URI (overrides vehicle.uri): radio://0/80/2M/E7E7E7E7E7, usb://0, udp://HOST:PORT")
    p.add_argument("--config", default=None, metavar="FILE", help="crazyflie.toml (default: every default)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set vehicle.setpoint=velocity")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="fly for S seconds, then land")


def main(args) -> int:
    from bridges.crazyflie_config import load_crazyflie_config

    overrides = list(args.overrides)
    if args.uri is not None:
        overrides.append(f"vehicle.uri={json.dumps(args.uri)}")
    cfg = load_crazyflie_config(args.config, overrides)
    if args.id < 0:
        raise ValueError(f"--id: must be >= 0, got {args.id}")
    if not cfg.vehicle.uri:
        raise ValueError("--uri: required (or vehicle.uri in the config)")
    summary: dict = {}

    async def go() -> None:
        import msgspec
        import zenoh

        from agent.runtime.transport import Transport, make_config
        from bridges.cflink import CfLink
        from bridges.crazyflie import CrazyflieBridge

        link = CfLink(cfg.vehicle.uri, cache_dir=cfg.vehicle.cache_dir)
        try:
            try:
                tr = Transport(make_config("client", args.connect))
                tr.open()
            except zenoh.ZError as exc:
                raise RuntimeError(f"--connect {' '.join(args.connect)}: cannot reach the Zenoh router "
                                   f"({str(exc).split(' at ')[0]})") from None
            try:
                bridge = CrazyflieBridge(cfg, args.id, args.run, link, tr)
                loop = asyncio.get_running_loop()
                task = asyncio.current_task()

                def on_signal() -> None:  # first: land; second: give up at once
                    if bridge._stop.is_set():
                        task.cancel()
                    bridge._stop.set()

                for sig in (signal.SIGINT, signal.SIGTERM):
                    loop.add_signal_handler(sig, on_signal)
                try:
                    await bridge.run(args.duration)
                finally:
                    summary.update(msgspec.to_builtins(bridge.status()))
            finally:
                tr.close()
        finally:
            link.close()

    try:
        asyncio.run(go())
    except asyncio.CancelledError:
        pass
    finally:
        if summary:
            print(f"swarm-bridge crazyflie: summary {json.dumps(summary, sort_keys=True)}", file=sys.stderr)
    return 0
