"""A simulated fleet seen through an emulated motion-capture system.

`MocapFleet` is the mocap half of "a simulated fleet to test against": n double-integrator
vehicles (q' = p, p' = u, the world's `integrate`) driven in real time by the agents' ``cmd``
(the newest one per agent, zero-order hold; zero once older than ``cmd_timeout_s``), and
streamed as rigid bodies ``agent<i>`` over NatNet by a `world.emulators.natnet.NatNetServer`, with an
optional moving target body. Nothing of the simulator reaches the agents except through the
mocap system, `swarm-bridge mocap` and Zenoh, as on real robots: the deployment path on one
machine. The fleet keeps its own ground truth (min inter-agent distance, distance of the
centre of mass to the target) for the tests.

Positions are streamed in the Motive frame Z-up, the swarm's x, y in its x, y, and z = 0.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import numpy as np

from agent import protocol as proto
from agent.core.clock import wall_tick
from agent.runtime.transport import Transport
from world.emulators.natnet import NatNetServer
from world.sim.physics import integrate

__all__ = ["MocapFleet", "body_name"]


def body_name(i: int) -> str:
    return f"agent{i}"


class MocapFleet:
    """``q0``: (n, dim) start positions [m; swarm frame]; ``target(t_s)``: the target's position
    at t seconds after `run` starts (None: no target body). ``dt_s``: the agents' tick."""

    def __init__(self, tr: Transport, run: str, q0: np.ndarray, dt_s: float, *, rate_hz: float = 100.0,
                 physics_hz: float = 200.0, target: Callable[[float], np.ndarray] | None = None,
                 cmd_timeout_s: float = 0.1, accel_max_mps2: float | None = None,
                 clock: Callable[[], float] = time.time) -> None:
        self.tr, self.run_id, self.dt_s, self.clock = tr, run, dt_s, clock
        self.q = np.array(q0, dtype=float)
        self.p = np.zeros_like(self.q)
        self.n, self.dim = self.q.shape
        bodies = {body_name(i): i + 1 for i in range(self.n)}
        if target is not None:
            bodies["target"] = self.n + 1
        self.server = NatNetServer(bodies, rate_hz)
        self.target = target
        self.physics_hz = physics_hz
        self.cmd_timeout_s = cmd_timeout_s
        self.accel_max_mps2 = accel_max_mps2
        self.drops = proto.DropCounter()
        self.cmds_applied = 0
        self.min_distance_m = float("inf")
        self.track: list[tuple[float, float]] = []
        """(t_s, |CoM - target|) per physics step (target runs only)."""
        self._latest: dict[int, proto.Cmd] = {}

    @property
    def command_port(self) -> int:
        return self.server.command_port

    def _on_cmd(self, key: str, payload: bytes) -> None:
        msg = proto.decode("cmd", payload, self.drops, known_ids=range(self.n))
        if msg is None:
            return
        if len(msg.accel_mps2) != self.dim:
            self.drops.add("cmd", "wrong_dim")
            return
        prev = self._latest.get(msg.id)
        if prev is None or prev.tick <= msg.tick:
            self._latest[msg.id] = msg

    def _publish(self, t_s: float) -> None:
        pad = [0.0] * (3 - self.dim)
        for i in range(self.n):
            self.server.set_pose(body_name(i), [*self.q[i].tolist(), *pad])
        if self.target is not None:
            self.server.set_pose("target", [*np.asarray(self.target(t_s), dtype=float).tolist(), *pad])

    def __enter__(self) -> MocapFleet:
        self._publish(0.0)
        self.server.start()
        self.tr.subscribe(proto.cmd_sub(self.run_id), self._on_cmd)
        return self

    def __exit__(self, *exc) -> None:
        self.server.close()

    async def run(self, duration_s: float) -> None:
        """Integrate in real time for ``duration_s`` [s], streaming every step's poses."""
        start = last = self.clock()
        period = 1.0 / self.physics_hz
        while (now := self.clock()) - start < duration_s:
            h = min(now - last, 0.1)  # a starved loop must not take one huge step
            last = now
            u = np.zeros((self.n, self.dim))
            fresh_tick = wall_tick(self.dt_s, now - self.cmd_timeout_s)
            for i, c in self._latest.items():
                if c.tick >= fresh_tick:
                    u[i] = c.accel_mps2
                    self.cmds_applied += 1
            if self.accel_max_mps2 is not None:
                norm = np.linalg.norm(u, axis=1, keepdims=True)
                u *= np.minimum(1.0, self.accel_max_mps2 / np.maximum(norm, 1e-12))
            self.q, self.p = integrate(self.q, self.p, u, h)
            if self.n > 1:
                diff = self.q[:, None, :] - self.q[None, :, :]
                d = np.linalg.norm(diff, axis=-1)[np.triu_indices(self.n, 1)]
                self.min_distance_m = min(self.min_distance_m, float(d.min()))
            t = now - start
            if self.target is not None:
                self.track.append((t, float(np.linalg.norm(self.q.mean(axis=0) - self.target(t)))))
            self._publish(t)
            await asyncio.sleep(max(0.0, period - (self.clock() - now)))
