"""`swarm target SCENARIO`: the scenario's own [[targets]] paths as a virtual target for hardware runs.

The publisher is the bridge's (bridges/target.py); this verb only builds the simulator's paths.
"""

from __future__ import annotations

from bridges.target import add_publish_arguments, publish
from world.scenario import load_any_scenario
from world.sim.physics import target_paths

__all__ = ["add_arguments", "main"]


def add_arguments(p) -> None:
    p.add_argument("scenario", help="scenario whose [[targets]] paths the target follows")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh router to connect to (repeatable; default tcp/127.0.0.1:7447)")
    p.add_argument("--run", default="default", help="run name: the swarm/<run>/ key prefix")
    add_publish_arguments(p)


def main(args) -> int:
    sc = load_any_scenario(args.scenario, args.overrides)  # ScenarioError (a ValueError): exit 2
    if not sc.targets:
        raise ValueError(f"{args.scenario!r}: has no [[targets]]")
    return publish(args.connect or ["tcp/127.0.0.1:7447"], args.run, target_paths(sc), sc.sim.dt_s, args.rate_hz,
                   args.start_at, args.duration, max(0.0, args.connect_timeout))
