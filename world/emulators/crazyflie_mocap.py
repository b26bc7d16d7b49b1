"""A simulated Crazyflie fleet seen through a motion-capture system, on one machine.

`CrazyflieMocap` reads the fleet's true positions (world/emulators/crazyflie.py, each in its own
Crazyflie frame, mapped to the swarm frame by ``frames[i]``) as rigid bodies ``cf<i>`` at
``rate_hz`` and turns them into what ``swarm-bridge mocap`` publishes: the agents' ``obs`` and,
with ``publish_pose``, each body's 3-D ``BodyPose``, through the mocap bridge's own pure core
(bridges/mocap_track.py `MocapCore`: the same ticks, velocity filter and jump checks). Nothing
of the simulator reaches the agents or the Crazyflie bridges except through Zenoh and cflib.
``paused = True`` stops the frames (a mocap outage) until it is set back; ``hidden`` leaves
single bodies out (lost markers).
"""

from __future__ import annotations

import argparse
import asyncio
import math
import signal
import sys
import time
from pathlib import Path
from collections.abc import Callable, Sequence

import msgspec

from agent import protocol as proto
from agent.runtime.transport import Transport, make_config
from bridges.crazyflie.core import CfFrame
from bridges.mocap_config import MocapConfig, StaticObstacle, TargetBody
from bridges.mocap_track import MocapCore
from world.emulators.crazyflie import CrazyflieFleet

__all__ = ["CrazyflieMocap", "FleetSpec", "FleetTruth", "body_name", "truth_key", "serve_fleet", "main"]

_ENC = msgspec.msgpack.Encoder()


def body_name(i: int) -> str:
    return f"cf{i}"


class CrazyflieMocap:
    def __init__(self, tr: Transport, run: str, fleet: CrazyflieFleet, *, dt_s: float, dim: int,
                 frames: Sequence[CfFrame] | None = None, rate_hz: float = 100.0,
                 targets: Sequence[Callable[[float], Sequence[float] | None]] = (), target_range_m: float = math.inf,
                 obstacles: Sequence[tuple[Sequence[float], float]] = (), obstacle_range_m: float = math.inf,
                 clock: Callable[[], float] = time.time) -> None:
        """``targets[m](t_s)``: target m's position [m; swarm frame, 2 or 3 values] at wall time
        t_s (None: not in the room yet), streamed as rigid body ``target<m>`` (a tracked object
        carried through the room)."""
        self.tr, self.run_id, self.fleet, self.clock = tr, run, fleet, clock
        n = len(fleet.sims)
        self.frames = list(frames) if frames is not None else [CfFrame() for _ in range(n)]
        self.rate_hz = rate_hz
        self.targets = list(targets)
        self.cfg = MocapConfig(type="mock", map={body_name(i): i for i in range(n)}, dt_s=dt_s, dim=dim,
                               publish_pose=True, obstacle_range_m=obstacle_range_m,
                               targets=[TargetBody(body=f"target{m}", index=m, range_m=target_range_m)
                                        for m in range(len(self.targets))],
                               obstacles=[StaticObstacle(center_m=list(c), radius_m=r) for c, r in obstacles])
        self.core = MocapCore(self.cfg)
        self.paused = False
        self.publish_obs = True
        """False: only the poses go out (the bridges need them before take-off), no obs for the agents."""
        self.hidden: set[int] = set()
        """Bodies left out of the frames (occluded, markers lost)."""
        self.frames_sent = 0

    def publish_once(self) -> int:
        """One mocap frame of every body now; the number of obs published."""
        truth = self.fleet.truth()
        t_s = self.clock()
        bodies = []
        for i, p in enumerate(truth):
            if i in self.hidden:
                continue
            w = self.frames[i].pos_to_world(p)
            bodies.append((body_name(i), float(w[0]), float(w[1]), float(w[2]), 1.0, 0.0, 0.0, 0.0))
        for m, where in enumerate(self.targets):
            got = where(t_s)
            if got is None:
                continue
            q = [float(x) for x in got] + [0.0]
            bodies.append((f"target{m}", q[0], q[1], q[2] if len(q) > 3 else 0.0, 1.0, 0.0, 0.0, 0.0))
        obs = self.core.frame(t_s, bodies)
        for o in obs if self.publish_obs else ():
            self.tr.put(proto.obs_key(self.run_id, o.id), proto.encode(o))
        if obs:
            for pose in self.core.poses(t_s):
                self.tr.put(proto.pose_key(self.run_id, pose.id), _ENC.encode(pose))
        self.frames_sent += 1
        return len(obs)

    async def run(self, duration_s: float | None = None, stop: asyncio.Event | None = None) -> None:
        period = 1.0 / self.rate_hz
        start = time.monotonic()
        while (duration_s is None or time.monotonic() - start < duration_s) and not (stop and stop.is_set()):
            t = time.monotonic()
            if not self.paused:
                self.publish_once()
            await asyncio.sleep(max(0.0, period - (time.monotonic() - t)))


# --------------------------------------------------------------------------- as its own process

class FleetSpec(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """What `main` runs: the fleet and its mocap view (written by the vehicles engine)."""

    starts_m: list[list[float]]
    """Start positions [m; swarm frame = every Crazyflie's frame, 3 values]."""
    base_port: int
    dt_s: float
    dim: int
    rate_hz: float = 100.0
    n_targets: int = 0
    target_range_m: float = math.inf
    obstacles: list[tuple[list[float], float]] = []
    obstacle_range_m: float = math.inf
    truth_hz: float = 50.0


class FleetTruth(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The simulator's ground truth on ``truth_key(run)`` (for the world's metrics, not the agents)."""

    t_s: float
    pos_m: list[list[float]]
    vel_mps: list[list[float]]
    motors: list[bool]
    crashed: list[bool]
    extpos: int
    malformed: int


def truth_key(run: str) -> str:
    proto.obs_key(run, 0)  # checks the run name
    return f"swarm/{run}/emulator/crazyflies"


def _truth(fleet: CrazyflieFleet) -> FleetTruth:
    with fleet.lock:
        sims = fleet.sims
        return FleetTruth(time.time(), [s.p.tolist() for s in sims], [s.v.tolist() for s in sims],
                          [bool(s.motors) for s in sims], [bool(s.crashed) for s in sims],
                          int(sum(s.extpos_count for s in sims)), int(sum(sum(s.bad.values()) for s in sims)))


async def serve_fleet(spec: FleetSpec, connect: list[str], run: str) -> None:
    """The fleet (its own thread) and its mocap view until cancelled: targets from ``target/<m>``
    (a virtual target carried as a body, extrapolated with its velocity), obs held back until
    every bridge reports ``hold`` (the agents start together), truth at ``truth_hz``."""
    fleet = CrazyflieFleet(spec.starts_m, spec.base_port, physics_hz=200.0).start_thread()
    targets: dict[int, tuple[float, list[float], list[float]]] = {}
    ready: set[int] = set()
    n = len(spec.starts_m)

    def target_at(m: int) -> Callable[[float], list[float] | None]:
        def where(t_s: float) -> list[float] | None:
            got = targets.get(m)
            if got is None:
                return None  # not streamed yet: no body
            at, pos, vel = got
            return [p + v * (t_s - at) for p, v in zip(pos, vel)]
        return where

    def on_target(key: str, payload: bytes) -> None:
        msg = proto.decode("target", payload, None, dim=spec.dim)
        if msg is not None and 0 <= msg.target < spec.n_targets:
            targets[msg.target] = (time.time(), list(msg.pos_m), list(msg.vel_mps))

    def on_status(key: str, payload: bytes) -> None:
        st = proto.decode_bridge_status(payload, None, known_ids=range(n), key_id=proto.bridge_key_id(key))
        if st is not None and st.state in ("hold", "flying"):
            ready.add(st.id)

    try:
        async with Transport(make_config("client", connect)) as tr:
            tr.subscribe(proto.target_sub(run), on_target)
            tr.subscribe(proto.bridge_status_sub(run), on_status)
            mocap = CrazyflieMocap(tr, run, fleet, dt_s=spec.dt_s, dim=spec.dim, rate_hz=spec.rate_hz,
                                   targets=[target_at(m) for m in range(spec.n_targets)],
                                   target_range_m=spec.target_range_m, obstacles=spec.obstacles,
                                   obstacle_range_m=spec.obstacle_range_m)
            mocap.publish_obs = False
            stop = asyncio.Event()
            feed = asyncio.create_task(mocap.run(stop=stop))
            enc = msgspec.msgpack.Encoder()
            key = truth_key(run)
            try:
                while True:
                    if not mocap.publish_obs and len(ready) == n:
                        mocap.publish_obs = True
                    tr.put(key, enc.encode(_truth(fleet)))
                    await asyncio.sleep(1.0 / spec.truth_hz)
            finally:
                stop.set()
                await feed
    finally:
        fleet.stop_thread()


def main(argv: list[str] | None = None) -> int:
    """``python -m world.emulators.crazyflie_mocap --spec FILE --connect EP --run RUN``."""
    ap = argparse.ArgumentParser(prog="crazyflie-mocap", description="simulated Crazyflies and a mocap view of them")
    ap.add_argument("--spec", required=True, help="FleetSpec as msgpack (written by the vehicles engine)")
    ap.add_argument("--connect", action="append", required=True)
    ap.add_argument("--run", required=True)
    args = ap.parse_args(argv)
    try:
        spec = msgspec.msgpack.decode(Path(args.spec).read_bytes(), type=FleetSpec)
    except (OSError, msgspec.DecodeError, msgspec.ValidationError) as exc:
        print(f"crazyflie-mocap: error: --spec: {exc}", file=sys.stderr)
        return 2

    async def go() -> None:
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        await serve_fleet(spec, args.connect, args.run)

    try:
        asyncio.run(go())
    except (asyncio.CancelledError, KeyboardInterrupt):
        pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
