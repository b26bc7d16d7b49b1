"""`swarm-bridge KIND ...`: hardware bridges, one subcommand per kind.

Each kind is a module with ``add_arguments(parser)`` and ``main(args) -> int``, listed in
``KINDS``; the shared flags (``--connect``, ``--run``, ``--log-level``) are added here for all
of them. Adding a kind is one entry in ``KINDS``. ``mocap`` (bridges/mocap.py) declares its
own parser, flags included (``add_parser``), and handles its own errors and exit codes. A ``ValueError`` from a kind (bad config,
bad flag: ConfigError, ScenarioError) is a one-line error and exit 2; ``RuntimeError`` (a vehicle
or server that cannot be reached) a one-line error and exit 1.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from bridges import mocap

__all__ = ["KINDS", "main"]

KINDS: dict[str, tuple[str, str]] = {
    "mavlink": ("bridges.mavlink_cli", "a MAVLink vehicle (PX4 OFFBOARD, ArduPilot GUIDED) as one agent"),
    "crazyflie": ("bridges.crazyflie.cli", "Crazyflies (cflib: radio, USB, udp:// simulated), one agent each"),
    "ros2": ("bridges.ros2.cli", "the swarm as ROS 2 topics (rmw_zenoh, Jazzy+): RViz2, Foxglove, targets, ROS 2 robots"),
    "target": ("bridges.target", "a virtual target at fixed points or through timed waypoints, for hardware runs"),
}
"""kind -> (module with add_arguments/main, one-line help)."""


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh router to connect to (repeatable; default tcp/127.0.0.1:7447)")
    p.add_argument("--run", default="default", help="run name: the swarm/<run>/ key prefix")
    p.add_argument("--log-level", default="WARNING")


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:  # Ctrl-C while the kinds' modules are still importing (a slow machine)
        print("swarm-bridge: interrupted", file=sys.stderr)
        return 130


def _main(argv: list[str] | None) -> int:
    ap = argparse.ArgumentParser(prog="swarm-bridge", description="swarmsense hardware bridges")
    sub = ap.add_subparsers(dest="kind", required=True)
    for kind, (module, text) in KINDS.items():
        p = sub.add_parser(kind, help=text, description=text)
        _common(p)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)

    mocap.add_parser(sub)
    args = ap.parse_args(argv)
    if getattr(args, "func", None) is not None:  # mocap
        return args.func(args)
    args.connect = args.connect or ["tcp/127.0.0.1:7447"]
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return importlib.import_module(args._module).main(args)
    except ValueError as exc:
        print(f"swarm-bridge {args.kind}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"swarm-bridge {args.kind}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
