"""`swarm-world`: the world simulator as a Zenoh process (world/engines/server.py) for agents started
anywhere; `swarm-world --mavlink`: a scenario's agents as simulated MAVLink vehicles
(world/engines/vehicles.py). Parsing, one call, exit codes."""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from pathlib import Path

import numpy as np
from zenoh import ZError

from agent.runtime.connect import ConnectTimeout
from agent.runtime.transport import TlsError, Transport, make_config, tls_files
from bridges.frames import Frame
from world.emulators.mavsim import Fleet
from world.engines.server import StartupError, serve_world
from world.engines.vehicles import VehicleOptions, VehicleWorld, vehicle_scenario
from world.runs.output import headline_line, metrics_document, write_outputs
from world.runs.partial import Capture, exit_now, save_partial, stop_on_signals
from world.runs.trajectory import TrajectoryRecorder
from world.scenario import Scenario, ScenarioError, load_any_scenario
from world.sim.physics import initial_state
from world.sim.record import RunResult
from world.viz.dashboard import open_dashboard
from world.words import plural
from world.words import seconds as fmt_s

__all__ = ["main", "mavlink_main"]


class TickLines:
    """``swarm-world --progress``: 'swarm-world: tick K/STEPS (P %)' at each 5 % of the run,
    so 20 lines whatever the length (the old rule printed every few ticks of a long run)."""

    def __init__(self, parts: int = 20) -> None:
        self.parts, self.shown = parts, 0

    def __call__(self, done: int, total: int) -> None:
        part = done * self.parts // max(total, 1)
        if part > self.shown:
            self.shown = part
            print(f"swarm-world: tick {done}/{total} ({100 * done // max(total, 1)} %)", file=sys.stderr, flush=True)


def _recording(sc: Scenario, out: str | None):
    """swarm-world --out: the run's Rerun recording in OUT/recording.rrd (file only, no viewer)."""
    if not out:
        return None
    return open_dashboard(sc, Path(out) / "recording.rrd")


def main(argv: list[str] | None = None) -> int:
    entry = argv is None  # this is the process (console script, python -m)
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--mavlink" in argv:  # the scenario's agents as simulated MAVLink vehicles (world/engines/vehicles.py)
        return mavlink_main([a for a in argv if a != "--mavlink"])
    ap = argparse.ArgumentParser(prog="swarm-world", description="the swarmsense world simulator as a Zenoh process")
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
    ap.add_argument("--run", default="default")
    ap.add_argument("--out", default=None, help="write metrics.json, timeseries.csv, recording.rrd, plots/ here")
    ap.add_argument("--lease-ms", type=int, default=None, help="Zenoh link lease [ms] (default 10000)")
    ap.add_argument("--tls", metavar="DIR", default=None,
                    help="mutual TLS with DIR/ca.crt and DIR/world.crt/.key (`swarm certs`); tls/ endpoints")
    ap.add_argument("--progress", action="store_true", help="print 'swarm-world: tick K/STEPS (P %%)' at each 5%% of the run (20 lines)")
    ap.add_argument("--identity", default="world", help="with --tls: the certificate to use (world or bridge)")
    ap.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                    help="keep retrying (with back-off) to reach the router for up to S seconds (default 30; 0: once)")
    args = ap.parse_args(argv)
    if not logging.getLogger().handlers:  # warnings (an agent lost, the end summary) as one stderr line each
        logging.basicConfig(level=logging.WARNING, format="swarm-world: %(message)s")

    connect = args.connect or ["tcp/127.0.0.1:7447"]
    try:
        sc = load_any_scenario(args.scenario, args.overrides)
        tls = tls_files(args.tls, args.identity) if args.tls is not None else None
        zconfig = make_config("client", connect, lease_ms=args.lease_ms, tls=tls)
    except (ScenarioError, TlsError) as exc:
        print(f"swarm-world: error: {exc}", file=sys.stderr)
        return 2
    print(f"swarm-world: run {args.run!r}, waiting for {sc.swarm.n} agents on {connect}", file=sys.stderr)
    capture = Capture()
    traj = TrajectoryRecorder()  # trajectory.npz with --out: swarm export --mcap reads it

    dash = None

    def partial(exc: BaseException) -> None:
        if dash is not None:  # flush what the recording has
            dash.close()
        if args.out and capture.res is not None:
            capture.res.extra["overrides"] = list(args.overrides)  # provenance, as swarm run records them
            save_partial(capture, Path(args.out), exc, sc, "processes", "swarm-world")

    try:
        progress = TickLines() if args.progress else None
        dash = _recording(sc, args.out)  # recording.rrd, as every swarm run writes one
        with stop_on_signals(capture):
            res = asyncio.run(serve_world(connect, sc, args.run, capture.checked(progress), config=zconfig,
                                          observers=[capture, traj] + ([dash] if dash is not None else []),
                                          connect_timeout_s=max(0.0, args.connect_timeout)))
    except (StartupError, ConnectTimeout) as exc:  # HandshakeError included
        print(f"swarm-world: error: {exc}", file=sys.stderr)
        return 1
    except ZError as exc:  # the router refused us (TLS) or is not there
        print(f"swarm-world: error: cannot connect to {' '.join(connect)}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        partial(exc)
        code = 143 if capture.signal == "SIGTERM" else 130
        if entry:  # no interpreter teardown after an interruption (world/runs/partial.py exit_now)
            exit_now(code)
        return code
    except RuntimeError as exc:  # a world error (e.g. every agent gone, a restart fault that failed)
        partial(exc)
        print(f"swarm-world: error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: keep what was done, then fail loudly
        partial(exc)
        raise
    res.extra["overrides"] = list(args.overrides)  # provenance, as swarm run records them
    if args.out:
        dash.close()
        doc = write_outputs(res, Path(args.out))
        traj.write(Path(args.out))
    else:
        doc = metrics_document(res)
    print(f"swarm-world: {headline_line(doc)}; {plural(sc.sim.steps, 'tick')} in {fmt_s(res.wall_s)}"
          + (f"; results in {args.out}" if args.out else ""), file=sys.stderr)
    return 0



def mavlink_main(argv: list[str] | None = None) -> int:
    """``swarm-world --mavlink``: the scenario's agents as a simulated MAVLink fleet."""
    ap = argparse.ArgumentParser(prog="swarm-world --mavlink",
                                 description="a scenario's agents as simulated MAVLink vehicles on 127.0.0.1")
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--mavlink-port", type=int, default=14540,
                    help="vehicle i sends to 127.0.0.1:PORT+i, where its bridge or ground station listens")
    ap.add_argument("--mavlink-listen-port", type=int, default=14580, help="vehicle i listens on PORT+i")
    ap.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    ap.add_argument("--heading-deg", type=float, default=90.0, help="compass heading of world +x")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                    help="with a router: run the scenario once the bridges are ready (metrics, truth, target)")
    ap.add_argument("--run", default="default")
    ap.add_argument("--out", default=None, help="with --connect: write metrics.json etc. here")
    ap.add_argument("--duration", type=float, default=None, metavar="S", help="without --connect: stop after S s")
    args = ap.parse_args(argv)
    try:
        sc = vehicle_scenario(load_any_scenario(args.scenario, args.overrides))
    except ScenarioError as exc:
        print(f"swarm-world: error: {exc}", file=sys.stderr)
        return 2
    opts = VehicleOptions(heading_deg=args.heading_deg, autopilot=args.autopilot, gcs_port=args.mavlink_port,
                          listen_port=args.mavlink_listen_port)

    async def fleet_only() -> None:
        q0, _ = initial_state(sc)
        frame = Frame((0.0, 0.0, 0.0), opts.heading_deg)
        starts = [frame.pos_to_ned(np.concatenate([p, np.zeros(3 - len(p))])) for p in q0]
        async with Fleet(np.array(starts), gcs_port=opts.gcs_port, listen_port=opts.listen_port,
                         autopilot=opts.autopilot):
            print(f"swarm-world: {len(starts)} vehicles, system ids 1..{len(starts)}, sending to 127.0.0.1:"
                  f"{opts.gcs_port}.., listening on 127.0.0.1:{opts.listen_port}..", file=sys.stderr)
            await asyncio.sleep(args.duration if args.duration is not None else 1e9)

    async def with_world() -> RunResult:
        async with Transport(make_config("client", args.connect)) as tr:
            return await VehicleWorld(tr, sc, args.run, opts).run_flight()

    try:
        if not args.connect:
            asyncio.run(fleet_only())
            return 0
        res = asyncio.run(with_world())
    except KeyboardInterrupt:
        return 130
    except (RuntimeError, OSError) as exc:
        print(f"swarm-world: error: {exc}", file=sys.stderr)
        return 1
    if args.out:
        write_outputs(res, Path(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
