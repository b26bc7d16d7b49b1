"""The ``swarm-bridge crazyflie`` subcommand: flags, the asyncio main, the exit summary.

One process flies one Crazyflie (``--id`` and ``--uri`` / ``vehicle.uri``) or several
(``--vehicle ID=URI``, repeatable: Crazyflies on one Crazyradio, e.g. ``radio://0/80/2M/E7E7E7E701``
.. ``E7E7E7E70A``, share it through cflib), each its own `CrazyflieBridge` on one Zenoh session,
all with the same config. The separation check sees every pair with one of them.
"""

from __future__ import annotations

import asyncio
import json
import re
import signal
import sys

import msgspec
import zenoh

from agent.runtime.transport import Transport, make_config
from bridges.crazyflie.link import CfLink
from bridges.crazyflie.bridge import CrazyflieBridge, SeparationWatch
from bridges.crazyflie.config import URI_PREFIXES, load_crazyflie_config

__all__ = ["add_arguments", "main", "parse_vehicles"]


def add_arguments(p) -> None:
    p.add_argument("--id", type=int, default=None, help="the agent id this Crazyflie is")
    p.add_argument("--uri", default=None,
                   help="cflib URI (overrides vehicle.uri): radio://0/80/2M/E7E7E7E7E7, usb://0, udp://HOST:PORT")
    p.add_argument("--vehicle", action="append", default=[], metavar="ID=URI",
                   help="several Crazyflies in this process (repeatable; instead of --id/--uri)")
    p.add_argument("--config", default=None, metavar="FILE", help="crazyflie.toml (default: every default)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set vehicle.setpoint=velocity")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="fly for S seconds, then land")


def parse_vehicles(items: list[str]) -> dict[int, str]:
    out: dict[int, str] = {}
    for item in items:
        m = re.fullmatch(r"\s*(\d+)\s*=\s*(\S+)\s*", item)
        if m is None:
            raise ValueError(f"--vehicle {item!r}: expected ID=URI, e.g. 3=radio://0/80/2M/E7E7E7E703")
        vid = int(m.group(1))
        if vid in out:
            raise ValueError(f"--vehicle {item!r}: agent {vid} given twice")
        out[vid] = m.group(2)
    return out


def main(args) -> int:
    cfg = load_crazyflie_config(args.config, args.overrides)
    if args.vehicle:
        if args.id is not None or args.uri is not None:
            raise ValueError("--vehicle: give either --vehicle ID=URI (repeatable) or --id/--uri, not both")
        vehicles = parse_vehicles(args.vehicle)
    else:
        if args.id is None:
            raise ValueError("--id: required (or --vehicle ID=URI)")
        if args.id < 0:
            raise ValueError(f"--id: must be >= 0, got {args.id}")
        uri = args.uri if args.uri is not None else cfg.vehicle.uri
        if not uri:
            raise ValueError("--uri: required (or vehicle.uri in the config)")
        vehicles = {args.id: uri}
    for vid, uri in vehicles.items():
        if not uri.startswith(URI_PREFIXES):
            raise ValueError(f"--uri {uri!r}: not a cflib URI ({', '.join(URI_PREFIXES)}...)")
    summary: dict[int, dict] = {}

    async def go() -> None:
        links = {vid: CfLink(uri, cache_dir=cfg.vehicle.cache_dir) for vid, uri in vehicles.items()}
        try:
            try:
                tr = Transport(make_config("client", args.connect))
                tr.open()
            except zenoh.ZError as exc:
                raise RuntimeError(f"--connect {' '.join(args.connect)}: cannot reach the Zenoh router "
                                   f"({str(exc).split(' at ')[0]})") from None
            try:
                lock = asyncio.Lock()
                bridges = {vid: CrazyflieBridge(cfg, vid, args.run, link, tr, connect_lock=lock)
                           for vid, link in links.items()}
                SeparationWatch(cfg.safety.min_separation_m, cfg.swarm.dim, bridges).start(tr, args.run)
                loop = asyncio.get_running_loop()
                task = asyncio.current_task()

                def on_signal() -> None:  # first: land; second: give up at once
                    if all(b._stop.is_set() for b in bridges.values()):
                        task.cancel()
                    for b in bridges.values():
                        b._stop.set()

                for sig in (signal.SIGINT, signal.SIGTERM):
                    loop.add_signal_handler(sig, on_signal)
                try:
                    results = await asyncio.gather(*(b.run(args.duration) for b in bridges.values()),
                                                   return_exceptions=True)
                finally:
                    for vid, b in bridges.items():
                        summary[vid] = msgspec.to_builtins(b.status())
                errors = [r for r in results if isinstance(r, BaseException)]
                for r in errors:
                    if not isinstance(r, (RuntimeError, ValueError)):
                        raise r
                if errors:
                    raise errors[0]
            finally:
                tr.close()
        finally:
            for link in links.values():
                link.close()

    try:
        asyncio.run(go())
    except asyncio.CancelledError:
        pass
    finally:
        for vid in sorted(summary):
            print(f"swarm-bridge crazyflie: summary {json.dumps(summary[vid], sort_keys=True)}", file=sys.stderr)
    return 0
