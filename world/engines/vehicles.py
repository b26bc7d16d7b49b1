"""The world as MAVLink vehicles, and ``swarm run SCENARIO --engine vehicles``: the full
deployment path on one machine.

``VehicleWorld`` puts a scenario's agents on the ground as a simulated fleet (world/emulators/mavsim.py) at
their initial positions, waits for one bridge per vehicle to have it airborne and waiting for
commands (``BridgeStatus`` state ``hold``), then starts the run: t = 0, the virtual target
(bridges/target.py) moves on the scenario's path, the world records the metrics from the
vehicles' true positions (the same recorder as the other engines) and publishes ``world/truth``
for the dashboard. After the scenario's duration it broadcasts ``ctl`` stop: the agents stop and
the bridges land their vehicles.

The engine (`run_vehicles`) starts a router, the world in this process, one ``swarm-bridge
mavlink`` process per vehicle and the agents (``swarm-agent``, realtime clock) as processes.
Ticks are wall-clock ticks of ``1 / sim.realtime_hz`` s (agent.core.clock.wall_tick); the run
lasts the scenario's ``sim.steps * sim.dt_s`` seconds of wall time.

``--set vehicles.kind=crazyflie`` (`vehicle_options`): the fleet is simulated Crazyflies
(world/emulators/crazyflie.py, one UDP port each, in a thread of this process) seen through a
motion-capture view (world/emulators/crazyflie_mocap.py: the mocap bridge's own core publishes
the agents' obs and the bodies' 3-D poses), one ``swarm-bridge crazyflie`` per vehicle (cflib
over ``udp://``, extpos from the poses, full-state setpoints). The shared frame is the mocap
frame: every Crazyflie's frame is the swarm frame, z up, each on the ground at its start.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import os
import secrets
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Callable, Literal

import msgspec
import numpy as np

from agent import protocol as proto
from agent.config import convert_strict, override_keys, toml_with_overrides
from agent.runtime.transport import Transport, Wake, make_config
from bridges.frames import Frame
from bridges.target import TargetPublisher
from world.sim.record import RunResult, make_recorder, record
from world.sim.physics import target_paths
from world.emulators.crazyflie_mocap import FleetSpec, FleetTruth
from world.emulators.crazyflie_mocap import truth_key as crazyflie_truth_key
from world.emulators.mavsim import Fleet, VehicleLimits
from world.engines.spawn import Children, free_port, free_udp_block
from world.net.router import Router
from world.to_agent import agent_config
from world.sim.physics import initial_state
from world.scenario import Scenario
from world.words import seconds

__all__ = ["VehicleWorld", "CrazyflieWorld", "VehicleOptions", "VehiclesPart", "vehicle_options", "vehicle_scenario",
           "bridge_config_for", "crazyflie_config_for", "run_vehicles"]

log = logging.getLogger("swarm.vehicles")


@dataclass(frozen=True)
class VehicleOptions:
    heading_deg: float = 90.0
    """Compass heading of world +x in the fleet's shared NED frame."""
    autopilot: str = "px4"
    gcs_port: int = 0
    """Vehicle i sends to 127.0.0.1:gcs_port + i (where its bridge listens; 0: a free block)."""
    listen_port: int = 0
    """Vehicle i listens on listen_port + i (0: a free port each)."""
    takeoff_alt_m: float = 2.5
    max_speed_mps: float = 5.0
    """The bridges' speed limit (the simulated vehicles allow 1.5x that)."""
    max_accel_mps2: float = 5.0
    startup_timeout_s: float = 90.0
    land_timeout_s: float = 40.0
    bridge_overrides: tuple[str, ...] = ()
    """Extra ``--set`` for every bridge config."""
    kind: str = "mavlink"
    """mavlink (simulated PX4/ArduPilot vehicles) | crazyflie (simulated Crazyflies + mocap)."""
    mocap_hz: float = 100.0
    """crazyflie: the motion-capture frame rate."""
    cmd_timeout_s: float = 1.0
    """crazyflie: the bridges' command and pose timeouts (hover, then land) and stale age."""


class VehiclesPart(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """``--set vehicles.KEY=VALUE`` of ``swarm run --engine vehicles`` (engine options, not part of
    the scenario: they change the rehearsal, not the swarm)."""

    kind: Literal["mavlink", "crazyflie"] = "mavlink"
    takeoff_alt_m: Annotated[float, msgspec.Meta(gt=0)] | None = None
    """Flight height [m] (default: 2.5 for MAVLink, 0.5 for Crazyflies)."""
    max_speed_mps: Annotated[float, msgspec.Meta(gt=0)] | None = None
    """The bridges' speed limit (default: 5 for MAVLink, 1 for Crazyflies)."""
    max_accel_mps2: Annotated[float, msgspec.Meta(gt=0)] | None = None
    """The bridges' acceleration limit (default: 5 for MAVLink, 2 for Crazyflies)."""
    mocap_hz: Annotated[float, msgspec.Meta(gt=0)] = 100.0
    cmd_timeout_s: Annotated[float, msgspec.Meta(gt=0)] = 1.0
    """crazyflie: the bridges' command timeout and pose timeout (hover, then land); also the age
    beyond which a command is stale. 1 s: on one shared machine the agents' processes stall for a
    few hundred ms under load (a lab's ground station should keep the 0.3 s default)."""


class _VehiclesDoc(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    vehicles: VehiclesPart = msgspec.field(default_factory=VehiclesPart)


def vehicle_options(overrides: list[str]) -> VehicleOptions:
    """The engine options from ``vehicles.*`` overrides; ConfigError (a ValueError) naming the key."""
    part = convert_strict(toml_with_overrides("", list(overrides), "--set vehicles.*"), _VehiclesDoc,
                          override_keys(overrides)).vehicles
    cf = part.kind == "crazyflie"
    return VehicleOptions(kind=part.kind, mocap_hz=part.mocap_hz, cmd_timeout_s=part.cmd_timeout_s,
                          takeoff_alt_m=part.takeoff_alt_m or (0.5 if cf else 2.5),
                          max_speed_mps=part.max_speed_mps or (1.0 if cf else 5.0),
                          max_accel_mps2=part.max_accel_mps2 or (2.0 if cf else 5.0))


def vehicle_scenario(sc: Scenario) -> Scenario:
    """The scenario on the wall clock: realtime, ticks of 1 / realtime_hz, the same duration."""
    hz = sc.sim.realtime_hz
    duration = sc.sim.steps * sc.sim.dt_s
    steps = max(1, round(duration * hz))
    record_every = max(1, round(sc.sim.record_every * sc.sim.dt_s * hz))
    sim = msgspec.structs.replace(sc.sim, clock="realtime", dt_s=1.0 / hz, steps=steps, record_every=record_every)
    return msgspec.structs.replace(sc, sim=sim)


def _fence(sc: Scenario, margin_m: float = 30.0) -> tuple[list[float], list[float]]:
    """A geofence box around the start box and the target paths."""
    pts = [np.asarray(sc.swarm.box_min_m, float), np.asarray(sc.swarm.box_max_m, float)]
    dur = sc.sim.steps * sc.sim.dt_s
    for path in target_paths(sc):
        pts += [path.position(t) for t in np.linspace(0.0, dur, 50)]
    arr = np.array(pts)[:, :sc.sim.dim]
    return (arr.min(axis=0) - margin_m).round(1).tolist(), (arr.max(axis=0) + margin_m).round(1).tolist()


def bridge_config_for(sc: Scenario, i: int, start_ned: np.ndarray, opts: VehicleOptions) -> dict:
    """The bridge.toml (as a dict) of vehicle i of the simulated fleet."""
    lo, hi = _fence(sc)
    return {
        "swarm": {"dt_s": sc.sim.dt_s, "dim": sc.sim.dim, "target_range_m": sc.sensing.target_range_m,
                  "obstacle_range_m": sc.sensing.obstacle_range_m},
        "vehicle": {"autopilot": opts.autopilot, "system_id": i + 1, "takeoff_alt_m": opts.takeoff_alt_m,
                    "setpoint": "accel", "telemetry_hz": sc.sim.realtime_hz},
        "frame": {"origin_ned_m": (-np.asarray(start_ned, float)).tolist(), "x_heading_deg": opts.heading_deg},
        "safety": {"max_speed_mps": opts.max_speed_mps, "max_accel_mps2": opts.max_accel_mps2,
                   "fence_min_m": lo, "fence_max_m": hi},
        "obstacles": [{"center_m": list(o.center_m), "radius_m": o.radius_m} for o in sc.obstacles],
    }


def _toml(data: dict) -> str:
    import tomli_w

    return tomli_w.dumps(data)


@dataclass
class VehicleWorld:
    """The fleet plus the world's bookkeeping; ``sc`` is already `vehicle_scenario`'d."""

    tr: Transport
    sc: Scenario
    run: str
    opts: VehicleOptions = field(default_factory=VehicleOptions)
    progress: Callable[[int, int], None] | None = None
    observers: list = field(default_factory=list)

    def __post_init__(self) -> None:
        q0, _ = initial_state(self.sc)
        self.frame = Frame((0.0, 0.0, 0.0), self.opts.heading_deg)
        w3 = np.zeros((len(q0), 3))
        w3[:, :q0.shape[1]] = q0
        if q0.shape[1] == 3:
            w3[:, 2] = 0.0  # vehicles start on the ground; dim 3 flies relative to the take-off height
        self.starts_ned = np.array([self.frame.pos_to_ned(p) for p in w3])
        lim = VehicleLimits(max_speed_mps=1.5 * self.opts.max_speed_mps, max_accel_mps2=1.5 * self.opts.max_accel_mps2)
        self.fleet = Fleet(self.starts_ned, gcs_port=self.opts.gcs_port, listen_port=self.opts.listen_port,
                           autopilot=self.opts.autopilot, limits=lim)
        self.status: dict[int, proto.BridgeStatus] = {}
        self._wake = Wake()

    def _on_status(self, key: str, payload: bytes) -> None:
        st = proto.decode_bridge_status(payload, None, known_ids=range(self.sc.swarm.n), key_id=proto.bridge_key_id(key))
        if st is None:
            return
        self.status[st.id] = st
        self._wake.set()

    def world_state(self) -> tuple[np.ndarray, np.ndarray]:
        """True positions and velocities in the world frame (sim.dim columns)."""
        d = self.sc.sim.dim
        q = np.array([self.frame.pos_to_world(p) for p in self.fleet.shared_ned()])
        p = np.array([self.frame.vec_to_world(v) for v in self.fleet.velocities_ned()])
        return q[:, :d], p[:, :d]

    async def _wait(self, pred: Callable[[], bool], timeout_s: float, check: Callable[[], None] | None) -> bool:
        return await self._wake.until(pred, timeout_s, check=check)

    async def run_flight(self, check: Callable[[], None] | None = None) -> RunResult:
        sc, n = self.sc, self.sc.swarm.n
        self.tr.subscribe(proto.bridge_status_sub(self.run), self._on_status)
        await self.fleet.start()
        try:
            return await self._flight(sc, n, check)
        finally:
            await self.fleet.close()

    async def _flight(self, sc: Scenario, n: int, check) -> RunResult:
        ready = lambda: all(self.status.get(i) is not None and self.status[i].state in ("hold", "flying")  # noqa: E731
                            for i in range(n))
        if not await self._wait(ready, self.opts.startup_timeout_s, check):
            states = {i: (self.status[i].state if i in self.status else "silent") for i in range(n)}
            raise RuntimeError(f"vehicles engine: not every bridge had its vehicle airborne within "
                               f"{seconds(self.opts.startup_timeout_s)}: {states}")
        paths = target_paths(sc)
        res = RunResult(scenario=sc, engine="vehicles", wall_s=0.0, recorder=make_recorder(sc),
                        observers=self.observers)
        t0 = time.time()
        target = TargetPublisher(self.tr, self.run, paths, t0, sc.sim.dt_s, rate_hz=min(50.0, sc.sim.realtime_hz))
        start = time.perf_counter()
        dt, steps = sc.sim.dt_s, sc.sim.steps
        for k in range(steps):
            await asyncio.sleep(max(0.0, t0 + k * dt - time.time()))
            target.publish_once()
            if k % sc.sim.record_every == 0:
                q, p = self.world_state()
                t = time.time() - t0
                record(res, k, t, q, p, paths)
                self._publish_truth(k, t, q, p, paths)
            if self.progress is not None:
                self.progress(k + 1, steps)
        q, p = self.world_state()
        record(res, steps, time.time() - t0, q, p, paths)
        res.final_q, res.final_p = q, p
        res.wall_s = time.perf_counter() - start
        last_stop = [-math.inf]

        def stop_again() -> None:  # a stop is idempotent: say it again until everyone is down
            if time.monotonic() - last_stop[0] >= 1.0:
                last_stop[0] = time.monotonic()
                self.tr.put(proto.ctl_key(self.run), proto.encode(proto.Control("stop", -1)))

        landed = lambda: all(i in self.status and self.status[i].state in ("landed", "stopped", "gone")  # noqa: E731
                             for i in range(n))
        stop_again()
        if not await self._wait(landed, self.opts.land_timeout_s, stop_again):
            log.warning("vehicles engine: not every vehicle landed within %.0f s", self.opts.land_timeout_s)
        res.extra.update(self.bridge_summary())
        return res

    def _publish_truth(self, k: int, t: float, q: np.ndarray, p: np.ndarray, paths) -> None:
        targets = [np.concatenate([tp.position(t), tp.velocity(t)]).tolist() if tp.active(t) else [] for tp in paths]
        self.tr.put(proto.truth_key(self.run), proto.encode(
            proto.Truth(k, t, list(range(self.sc.swarm.n)), q.tolist(), p.tolist(), targets)))

    def bridge_summary(self) -> dict:
        """What the bridges reported: latency over all of them, refusals, limits, states."""
        sts = [self.status[i] for i in sorted(self.status)]
        refused: dict[str, int] = {}
        limited: dict[str, int] = {}
        for st in sts:
            for k, v in st.refused.items():
                refused[k] = refused.get(k, 0) + v
            for k, v in st.limited.items():
                limited[k] = limited.get(k, 0) + v
        lat = [st.latency_ms for st in sts if st.latency_ms.get("n")]
        return {"bridges": {
            "states": {str(st.id): st.state for st in sts},
            "refused": refused, "limited": limited,
            "failsafes": sum(st.counts.get("failsafes", 0) for st in sts),
            "setpoints": sum(st.counts.get("setpoints", 0) for st in sts),
            "obs": sum(st.counts.get("obs", 0) for st in sts),
            "latency_p50_ms_median": float(np.median([x["p50"] for x in lat])) if lat else None,
            "latency_p99_ms_max": max(x["p99"] for x in lat) if lat else None,
            "internal_p50_ms_median": float(np.median([x["internal_p50"] for x in lat])) if lat else None,
            "internal_p99_ms_max": max(x["internal_p99"] for x in lat) if lat else None,
        }}


def crazyflie_config_for(sc: Scenario, opts: VehicleOptions, cache_dir: str) -> dict:
    """The crazyflie.toml (as a dict) of the simulated fleet's bridge (frame = swarm frame; the URIs
    are given per vehicle on the command line)."""
    lo, hi = _fence(sc, margin_m=3.0)
    return {
        "swarm": {"dt_s": sc.sim.dt_s, "dim": sc.sim.dim, "target_range_m": sc.sensing.target_range_m,
                  "obstacle_range_m": sc.sensing.obstacle_range_m},
        "vehicle": {"position": "mocap", "setpoint": "full_state", "takeoff_alt_m": opts.takeoff_alt_m,
                    "setpoint_hz": max(10.0, sc.sim.realtime_hz), "state_log_ms": 100,
                    "cache_dir": cache_dir, "connect_timeout_s": opts.startup_timeout_s / 2,
                    "takeoff_timeout_s": opts.startup_timeout_s / 2},
        "safety": {"max_speed_mps": opts.max_speed_mps, "max_accel_mps2": opts.max_accel_mps2,
                   "cmd_timeout_s": opts.cmd_timeout_s, "position_timeout_s": opts.cmd_timeout_s,
                   "max_cmd_age_ticks": max(5, math.ceil(opts.cmd_timeout_s / sc.sim.dt_s)), "fence_min_m": lo, "fence_max_m": hi,
                   "alt_max_m": max(2.5, 2 * opts.takeoff_alt_m), "link_timeout_s": 2.0 * opts.cmd_timeout_s,
                   "min_separation_m": sc.metrics.collision_distance_m},
        "obstacles": [{"center_m": list(o.center_m), "radius_m": o.radius_m} for o in sc.obstacles],
    }


@dataclass
class CrazyflieWorld(VehicleWorld):
    """`VehicleWorld` for simulated Crazyflies under mocap. The fleet and its mocap view run in a
    process of their own (world/emulators/crazyflie_mocap.py `main`, started by `run_vehicles`:
    this process keeps the world's clock, recorder and target, the child the physics' and the
    mocap's deadlines); the world records from the fleet's truth (``truth_key``)."""

    def __post_init__(self) -> None:
        q0, _ = initial_state(self.sc)
        w3 = np.zeros((len(q0), 3))
        w3[:, :2] = q0[:, :2]  # on the ground; dim 3 flies relative to the take-off height
        self.starts_w = w3
        self.truth: FleetTruth | None = None
        self.status = {}
        self._wake = Wake()

    def spec(self) -> FleetSpec:
        sc, sn = self.sc, self.sc.sensing
        return FleetSpec(self.starts_w.tolist(), self.opts.gcs_port, sc.sim.dt_s, sc.sim.dim, self.opts.mocap_hz,
                         len(target_paths(sc)), sn.target_range_m, [(list(o.center_m), o.radius_m) for o in sc.obstacles],
                         sn.obstacle_range_m)

    def uri(self, i: int) -> str:
        return f"udp://127.0.0.1:{self.opts.gcs_port + i}"

    def _on_truth(self, key: str, payload: bytes) -> None:
        try:
            self.truth = msgspec.msgpack.decode(payload, type=FleetTruth)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return
        self._wake.set()

    def world_state(self) -> tuple[np.ndarray, np.ndarray]:
        d, t = self.sc.sim.dim, self.truth
        return np.array(t.pos_m)[:, :d], np.array(t.vel_mps)[:, :d]

    async def fleet_up(self, check: Callable[[], None] | None = None) -> None:
        """Wait for the fleet process's first truth: its UDP ports are bound (start the bridges now)."""
        self.tr.subscribe(crazyflie_truth_key(self.run), self._on_truth)
        if not await self._wait(lambda: self.truth is not None, self.opts.startup_timeout_s, check):
            raise RuntimeError("vehicles engine: the simulated Crazyflies did not start")

    async def run_flight(self, check: Callable[[], None] | None = None) -> RunResult:
        self.tr.subscribe(proto.bridge_status_sub(self.run), self._on_status)
        res = await self._flight(self.sc, self.sc.swarm.n, check)
        # the bridges' last stop setpoints may still be on their way
        await self._wait(lambda: not any(self.truth.motors), 5.0, None)
        t = self.truth
        res.extra["crazyflies"] = {"crashes": sum(t.crashed), "extpos": t.extpos, "malformed": t.malformed,
                                   "landed": sum(not m and p[2] < 0.05 for m, p in zip(t.motors, t.pos_m))}
        return res


def run_vehicles(sc: Scenario, opts: VehicleOptions | None = None, progress: Callable[[int, int], None] | None = None,
                 log_fn: Callable[[str], None] | None = None, agents_per_process: int = 5,
                 observers: list | None = None) -> RunResult:
    """``swarm run --engine vehicles``: router, fleet world, one bridge per vehicle, agents."""
    sc = vehicle_scenario(sc)
    opts = opts or VehicleOptions()
    say = log_fn or (lambda _m: None)
    n = sc.swarm.n
    if not opts.gcs_port:
        opts = dataclasses.replace(opts, gcs_port=free_udp_block(n))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run = f"{sc.name}-veh-{secrets.token_hex(3)}"
    with tempfile.TemporaryDirectory(prefix="swarm-veh-") as tmp, Router([endpoint]):
        children = Children(Path(os.environ.get("SWARM_LOG_DIR") or tmp))
        spec = Path(tmp) / "agent.msgpack"
        spec.write_bytes(msgspec.msgpack.encode(agent_config(sc)))
        start = children.start

        def check() -> None:
            children.check(lambda name, code, tail: RuntimeError(
                f"vehicles engine: {name} exited with status {code}:\n{tail}"))

        async def body() -> RunResult:
            async with Transport(make_config("client", [endpoint])) as tr:
                if opts.kind == "crazyflie":
                    world = CrazyflieWorld(tr, sc, run, opts, progress, list(observers or []))
                    fleet_spec = Path(tmp) / "crazyflies.msgpack"
                    fleet_spec.write_bytes(msgspec.msgpack.encode(world.spec()))
                    start("crazyflies", [sys.executable, "-m", "world.emulators.crazyflie_mocap", "--spec",
                                         str(fleet_spec), "--connect", endpoint, "--run", run])
                    await world.fleet_up(check)
                    say(f"swarm: router on {endpoint}; {n} simulated Crazyflies (udp://127.0.0.1:{opts.gcs_port}..) "
                        f"under mocap at {opts.mocap_hz:g} Hz, {n} bridges, {n} agents, run {run!r}")
                    cfg_path = Path(tmp) / "crazyflie.toml"  # one bridge process flies all, as on one radio
                    cfg_path.write_text(_toml(crazyflie_config_for(sc, opts, str(Path(tmp) / "toc"))))
                    start("bridge-crazyflies", [sys.executable, "-m", "bridges.cli", "crazyflie",
                                                *(w for i in range(n) for w in ("--vehicle", f"{i}={world.uri(i)}")),
                                                "--connect", endpoint, "--run", run, "--config", str(cfg_path),
                                                "--log-level", "INFO",
                                                *(w for o in opts.bridge_overrides for w in ("--set", o))])
                else:
                    world = VehicleWorld(tr, sc, run, opts, progress, list(observers or []))
                    say(f"swarm: router on {endpoint}; {n} simulated vehicles (UDP {opts.gcs_port}..), "
                        f"{n} bridges, {n} agents, run {run!r}")
                    for i in range(n):
                        cfg_path = Path(tmp) / f"bridge-{i}.toml"
                        cfg_path.write_text(_toml(bridge_config_for(sc, i, world.starts_ned[i], opts)))
                        start(f"bridge-{i}", [sys.executable, "-m", "bridges.cli", "mavlink", "--id", str(i),
                                              "--vehicle", f"udpin:127.0.0.1:{opts.gcs_port + i}", "--connect", endpoint,
                                              "--run", run, "--config", str(cfg_path), "--log-level", "INFO",
                                              *(w for o in opts.bridge_overrides for w in ("--set", o))])
                for a in range(0, n, agents_per_process):
                    ids = f"{a}-{min(a + agents_per_process, n) - 1}"
                    children.start_agent(f"agent-{a}", ["--ids", ids, "--connect", endpoint, "--run", run,
                                                        "--config", str(spec)])
                return await world.run_flight(check)

        try:
            res = asyncio.run(body())
        finally:
            children.reap(term_s=5.0)
    return res
