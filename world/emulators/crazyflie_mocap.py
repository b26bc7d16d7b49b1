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

import asyncio
import math
import time
from collections.abc import Callable, Sequence

import msgspec

from agent import protocol as proto
from agent.runtime.transport import Transport
from bridges.crazyflie.core import CfFrame
from bridges.mocap_config import MocapConfig, StaticObstacle, TargetBody
from bridges.mocap_track import MocapCore
from world.emulators.crazyflie import CrazyflieFleet

__all__ = ["CrazyflieMocap", "body_name"]

_ENC = msgspec.msgpack.Encoder()


def body_name(i: int) -> str:
    return f"cf{i}"


class CrazyflieMocap:
    def __init__(self, tr: Transport, run: str, fleet: CrazyflieFleet, *, dt_s: float, dim: int,
                 frames: Sequence[CfFrame] | None = None, rate_hz: float = 100.0,
                 targets: Sequence[Callable[[float], Sequence[float]]] = (), target_range_m: float = math.inf,
                 obstacles: Sequence[tuple[Sequence[float], float]] = (), obstacle_range_m: float = math.inf,
                 clock: Callable[[], float] = time.time) -> None:
        """``targets[m](t_s)``: target m's position [m; swarm frame, 2 or 3 values] at wall time
        t_s, streamed as rigid body ``target<m>`` (a tracked object carried through the room)."""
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
            q = [float(x) for x in where(t_s)] + [0.0]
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
